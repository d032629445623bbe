"""Coverage-guided fuzzing of the SITL's MAVLink receive path with atheris (optional).

    pip install atheris
    python tests/atheris_mavlink.py -runs=100000 [-max_len=2048] [CORPUS_DIR]

Not collected by pytest (the hypothesis fuzz in tests/test_fuzz_mavlink.py
is the suite's).  Each input is written into a live simulated aircraft
(pymavlink's parser, signature screening, the vehicle's handlers, the
mission server), followed by the resynchronisation pad and one valid
command; a crash, or the valid command left unanswered, is a finding.
Half the inputs go to a vehicle with signing on.
"""

from __future__ import annotations

import sys

import atheris

with atheris.instrument_imports():
    from gcs_planner.config.loader import load_scenario
    from gcs_planner.mavlink.link import MemoryLink
    from gcs_planner.mavlink.link import mavlink2 as m
    from gcs_planner.mavlink.signing import SigningKey, SigningPolicy
    from sitl.settings import SitlSettings
    from sitl.sim import Simulation

_RESYNC = bytes(280)
_KEY = SigningKey(secret=bytes(range(32)))


def _vehicle(signing: bool) -> tuple[Simulation, MemoryLink]:
    sim = Simulation(load_scenario("configs/paper.yaml"), SitlSettings(), vehicles=1, world=False)
    gcs, veh = MemoryLink.pair()
    sim.attach(veh)
    if signing:
        sim.enable_signing(_KEY)
        gcs.enable_signing(SigningPolicy(key=_KEY, require=False))
    sim.advance(1.2)
    return sim, gcs


_VEHICLES = [_vehicle(False), _vehicle(True)]


def test_one_input(data: bytes) -> None:
    if not data:
        return
    sim, gcs = _VEHICLES[data[0] & 1]
    probe = m.MAVLink_command_long_message(1, 1, m.MAV_CMD_REQUEST_MESSAGE, 0, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
    gcs.write(data[1:] + _RESYNC + probe.pack(gcs.mav))
    answered = False
    for _ in range(5):
        sim.step()
        while (msg := gcs.recv(0.0)) is not None:
            answered |= msg.get_type() == "COMMAND_ACK" and msg.command == m.MAV_CMD_REQUEST_MESSAGE
    if not answered:
        raise RuntimeError("valid command after garbage left unanswered")


def main() -> None:
    atheris.Setup(sys.argv, test_one_input)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
