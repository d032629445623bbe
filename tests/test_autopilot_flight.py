"""Real ArduPlane and PX4 SITL flown by ``gcs-planner --connect --takeoff``, as a user runs it.

One aircraft per autopilot flies through the whole module (the module-scoped ``flight``
fixture, tests/autopilot_flight.py): the tests run in file order on it, each waiting for
what it asserts, so each also works alone (``-k``), only slower. Every test judges in the
autopilot's time (GLOBAL_POSITION_INT.time_boot_ms seen by an observer link that neither
the proxy nor the ground station touches); wall timeouts are generous for a loaded machine.

Order of the flight (other helpers add their test functions at the marked places, each
leaving the aircraft flying its circle in AUTO, with the link up and one ground station):

1. takeoff and transition onto the first circle (test 2 of issue 14)
2. the radius flown over a full lap, closed loop (test 3)
   -> helper "altitude": the altitude flown (here, once the aircraft is on its circle)
   -> helper "speed": DO_CHANGE_SPEED and VFR_HUD
3. a re-plan moves the circle, flown without leaving AUTO (test 4)
   -> helper "linkloss": the link silenced for 10 s, then a restarted ground station (last)
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from autopilot_flight import AUTOPILOTS, HOME_ABOVE_ORIGIN_M, Flight, flown_radius_m, flying

pytestmark = [pytest.mark.autopilot, pytest.mark.integration, pytest.mark.slow]

TAKEOFF_TIMEOUT_S = 150.0  # wall: boot, discovery, upload, takeoff and the transition on a loaded machine
LAP_TIMEOUT_S = 120.0


@pytest.fixture(scope="module", params=AUTOPILOTS)
def flight(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Flight]:
    yield from flying(request.param, Path(tmp_path_factory.mktemp(f"flight-{request.param}")))


def _first_upload_plan(flight: Flight) -> tuple[dict[str, Any], dict[str, Any]]:
    """The first verified upload's record and the plan document it uploaded."""
    def ready() -> tuple[dict[str, Any], dict[str, Any]] | None:
        ups = [r for r in flight.events("upload", run=0) if r.get("ok") and r.get("sysid") == flight.ap.sysid]
        plans = [r for r in flight.events("plan", run=0) if r.get("uploads", 0) >= 1]
        docs = flight.plans(run=0)
        if not ups or not plans or len(docs) < plans[0]["plan"]:
            return None
        return ups[0], docs[plans[0]["plan"] - 1]
    return flight.wait_for(ready, TAKEOFF_TIMEOUT_S, "the first verified mission upload")


def _on_circle_since(flight: Flight, center: tuple[float, float], radius_m: float, since_s: float) -> float | None:
    """Autopilot time at which the aircraft came within 10% of the circle's radius (after ``since_s``), or None."""
    for p in flight.positions(since_s):
        if abs(math.hypot(p.e_m - center[0], p.n_m - center[1]) - radius_m) <= 0.10 * radius_m and p.rel_alt_m > 20.0:
            return p.t_s
    return None


# ----------------------------------------------------------------------------- 1. takeoff and transition


def test_takes_off_and_flies_the_transition_onto_its_circle_in_auto(flight: Flight) -> None:
    upload, plan = _first_upload_plan(flight)
    assert upload["verified"], (upload, flight.context())
    circle = flight.circle(plan)
    center = (float(circle["center_m"][0]), float(circle["center_m"][1]))
    radius = float(circle["radius_m"])
    # the circle is where the targets are, away from the runway: the transition is a real one
    assert math.hypot(*center) > radius + 100.0, (circle, flight.context())

    arrived = flight.wait_for(lambda: _on_circle_since(flight, center, radius, 0.0), TAKEOFF_TIMEOUT_S,
                              f"the aircraft on its circle at ({center[0]:.0f}, {center[1]:.0f}) r {radius:.0f} m")
    wall_s = time.monotonic() - flight.connect_wall_s
    # armed and in AUTO from the first HEARTBEAT in AUTO until it reached the circle: never out of it
    beats = flight.heartbeats()
    first_auto = next((i for i, h in enumerate(beats) if flight.in_auto(h) and h.armed), None)
    assert first_auto is not None, ([(h.t_s, h.custom_mode, h.base_mode) for h in beats[-10:]], flight.context())
    auto_at_s = beats[first_auto].t_s
    between = [h for h in beats[first_auto:] if h.t_s <= arrived]
    left = [(h.t_s, h.custom_mode, h.armed) for h in between if not (flight.in_auto(h) and h.armed)]
    assert not left, (left, flight.context())
    assert len(between) >= 5, (len(between), flight.context())  # HEARTBEATs at 1 Hz autopilot time were seen

    # it took off: from the ground to the circle's altitude band, climbing before it got there
    flown = flight.positions(auto_at_s)
    assert flown[0].rel_alt_m < 5.0, (flown[0], flight.context())
    assert max(p.rel_alt_m for p in flown if p.t_s <= arrived) > 20.0, flight.context()
    # it approached the circle along the planned transition: the distance to the circle
    # shrank, and it got there within the planned join time plus the takeoff and a margin
    dist = [abs(math.hypot(p.e_m - center[0], p.n_m - center[1]) - radius) for p in flown if p.t_s <= arrived]
    third = max(1, len(dist) // 3)
    assert min(dist[-third:]) < 0.5 * min(dist[:third]), (dist[:3], dist[-3:], flight.context())
    join_s = max(t["join_time_s"] for t in plan["transitions"] if t["vehicle"] == flight.ap.sysid)
    assert arrived - auto_at_s < join_s + 120.0, (arrived - auto_at_s, join_s, flight.context())
    print(f"{flight.flavour}: upload {upload['upload_ms']:.0f} ms ({upload['items']} items, verified); "
          f"AUTO at autopilot {auto_at_s:.1f} s, on the circle {arrived - auto_at_s:.1f} s later (planned join "
          f"{join_s:.1f} s after the takeoff); --connect to AUTO on the circle {wall_s:.1f} s wall")


# ----------------------------------------------------------------------------- 2. the radius flown

def test_flies_the_planned_radius_within_3_percent_over_a_lap(flight: Flight) -> None:
    _, plan = _first_upload_plan(flight)
    circle = flight.circle(plan)
    center = (float(circle["center_m"][0]), float(circle["center_m"][1]))
    planned = float(circle["radius_m"])
    sysid = flight.ap.sysid

    # the ground station's closed loop: a lap measured, the radius corrected if need be, until a lap keeps it
    def kept() -> list[dict[str, Any]]:
        return [r for r in flight.events("radius_correction") if r["sysid"] == sysid and r["action"] == "kept"]
    flight.wait_for(kept, 3 * LAP_TIMEOUT_S, "a lap flown within 1% of the planned radius (the daemon's closed loop)")
    laps = [r for r in flight.events("radius_correction") if r["sysid"] == sysid]
    assert all(abs(r["planned_m"] - planned) < 1.0 for r in laps), (laps, flight.context())
    assert len(laps) <= 4, (laps, flight.context())  # converges in a lap or two, never oscillates

    # the test's own measurement, from the observer: a full lap after the last upload (the corrected loiter)
    last_upload = max(r["t"] for r in flight.events("upload") if r.get("ok") and r["sysid"] == sysid)
    def lap() -> tuple[float, float] | None:
        pos = [p for p in flight.positions() if p.wall_s > last_upload + 1.0]
        return flown_radius_m(pos, center)
    flown, lap_s = flight.wait_for(lap, LAP_TIMEOUT_S, "a full lap after the last upload")
    assert abs(flown - planned) <= 0.03 * planned, (flown, planned, laps, flight.context())
    first = laps[0]
    print(f"{flight.flavour}: planned r {planned:.0f} m; first lap (commanded {first['commanded_m']:.0f} m) flown "
          f"{first['flown_m']:.1f} m; after {len(laps) - 1} correction(s) commanded {laps[-1]['commanded_m']:.0f} m, "
          f"flown {flown:.1f} m over a {lap_s:.0f} s lap ({100 * (flown / planned - 1):+.1f}%)")


# ----------------------------------------------------------------------------- the altitude flown (helper "altitude")

ALT_SETTLE_S = 10.0  # autopilot s on the circle before the altitude is judged: the end of the climb-out
ALT_WINDOW_S = 20.0  # at least this much autopilot time of samples on the circle is judged
# How far the altitude flown may be from the planned one. Measured on the circle with this build:
# ArduPlane's TECS holds it within 0.3 m (3 m allowed, for the radius corrections and a loaded
# machine); PX4's (SIH airframe 10041) holds the loiter 1 to 4.4 m below its setpoint, the same in
# MAV_FRAME_GLOBAL_RELATIVE_ALT_INT as in MAV_FRAME_GLOBAL_INT (so the controller's, not the
# frame's). An altitude read in the wrong frame is off by the home's 40 m, far outside either band.
ALT_TOLERANCE_M = {"arduplane": 3.0, "px4": 6.0}


def test_flies_origin_alt_plus_the_planned_altitude_from_a_home_40_m_above_the_origin(flight: Flight) -> None:
    """GLOBAL_POSITION_INT.alt on the circle is origin.alt_m + the planned altitude (AMSL), and
    relative_alt 40 m less: the mission's MAV_FRAME_GLOBAL_INT altitudes do not depend on home."""
    _, plan = _first_upload_plan(flight)
    circle = flight.circle(plan)
    center = (float(circle["center_m"][0]), float(circle["center_m"][1]))
    radius = float(circle["radius_m"])
    origin_alt = flight.origin[2]
    expected = origin_alt + float(circle["altitude_m"])
    assert circle["altitude_amsl_m"] == pytest.approx(expected), circle  # what the plan JSON says was uploaded
    arrived = flight.wait_for(lambda: _on_circle_since(flight, center, radius, 0.0), TAKEOFF_TIMEOUT_S,
                              f"the aircraft on its circle at ({center[0]:.0f}, {center[1]:.0f}) r {radius:.0f} m")

    def on_circle() -> list[Any] | None:
        pos = [p for p in flight.positions(arrived + ALT_SETTLE_S)
               if abs(math.hypot(p.e_m - center[0], p.n_m - center[1]) - radius) <= 0.15 * radius]
        return pos if len(pos) > 10 and pos[-1].t_s - pos[0].t_s >= ALT_WINDOW_S else None
    pos = flight.wait_for(on_circle, LAP_TIMEOUT_S, f"{ALT_WINDOW_S:.0f} s on the circle")
    alt = [p.alt_amsl_m for p in pos]
    rel = [p.rel_alt_m for p in pos]
    home = [a - r for a, r in zip(alt, rel, strict=True)]  # the autopilot's home altitude, AMSL
    print(f"{flight.flavour}: on the circle {pos[-1].t_s - pos[0].t_s:.0f} s: alt {min(alt):.2f}..{max(alt):.2f} m "
          f"AMSL (planned {expected:.2f} = origin {origin_alt:.2f} + {expected - origin_alt:.0f}), relative_alt "
          f"{min(rel):.2f}..{max(rel):.2f} m, home {min(home):.2f} m (origin + {min(home) - origin_alt:.2f})")
    # the SITL's home is 40 m above the config's origin, as the harness started it
    assert all(abs(h - (origin_alt + HOME_ABOVE_ORIGIN_M)) < 1.0 for h in home), (min(home), max(home), flight.context())
    tol = ALT_TOLERANCE_M[flight.flavour]
    assert all(abs(a - expected) <= tol for a in alt), (min(alt), max(alt), expected, flight.context())
    want_rel = expected - origin_alt - HOME_ABOVE_ORIGIN_M  # the same height, above the home 40 m up
    assert all(abs(r - want_rel) <= tol + 1.0 for r in rel), (min(rel), max(rel), want_rel, flight.context())


# ---- helper "speed": DO_CHANGE_SPEED / VFR_HUD (README "Phase keeping") ----

SPEED_DEMAND_M_S = {"arduplane": 27.0, "px4": 11.0}  # cruise 22 / the SIH airframe's 13-14 m/s at full throttle


def _speed_link(flight: Flight) -> Any:
    """A third link of the autopilot for commands: ArduPlane SERIAL2 (TCP 5763 + 10 N), PX4's payload link (UDP 14030 + N)."""
    from gcs_planner.mavlink.link import open_link
    n = flight.ap.instance
    spec = f"tcp:127.0.0.1:{5763 + 10 * n}" if flight.flavour == "arduplane" else f"udpin:127.0.0.1:{14030 + n}"
    return open_link(spec, source_system=253)


def test_do_change_speed_is_accepted_flown_and_lapses_on_a_mode_change(flight: Flight) -> None:
    from gcs_planner.mavlink.link import mavlink2 as mav2
    from gcs_planner.mavlink.vehicle import CommandMachine, set_mode_command

    _, plan = _first_upload_plan(flight)
    circle = flight.circle(plan)
    center = (float(circle["center_m"][0]), float(circle["center_m"][1]))
    flight.wait_for(lambda: _on_circle_since(flight, center, float(circle["radius_m"]), 0.0), TAKEOFF_TIMEOUT_S,
                    "the aircraft on its circle")
    sysid, flavour = flight.ap.sysid, flight.flavour
    flav = "px4" if flavour == "px4" else "ardupilot"
    link = _speed_link(flight)
    hud: list[tuple[float, float]] = []  # (autopilot time s, VFR_HUD airspeed)

    def pump(machine: Any = None, until: Any = None, autopilot_s: float = 30.0) -> bool:
        """Read the link (VFR_HUD, the machine's answers) until ``until()`` or ``autopilot_s`` of autopilot time."""
        end_wall, t0 = time.monotonic() + 60.0, flight.now_s()
        last_hb = 0.0
        while time.monotonic() < end_wall and flight.now_s() - t0 < autopilot_s:
            now = time.monotonic()
            if now - last_hb > 0.5:  # a GCS heartbeat: PX4 answers links that send one
                link.send(mav2.MAVLink_heartbeat_message(mav2.MAV_TYPE_GCS, mav2.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3))
                last_hb = now
            msg = link.recv(0.02)
            if machine is not None and not machine.done:
                for out in machine.on_tick(time.monotonic()):
                    link.send(out)
            if msg is not None and msg.get_srcSystem() == sysid:
                if msg.get_type() == "VFR_HUD":
                    hud.append((flight.now_s(), float(msg.airspeed)))
                if machine is not None and not machine.done:
                    for out in machine.on_message(msg, time.monotonic()):
                        link.send(out)
            if machine is not None and machine.done and until is None:
                return True
            if until is not None and until():
                return True
        return False

    def command(cmd: int, params: tuple[float, ...]) -> Any:
        m = CommandMachine(cmd, params, target_system=sysid, target_component=1, own_system=253)
        for out in m.start(time.monotonic()):
            link.send(out)
        assert pump(m), (cmd, params, flight.context())
        return m.result

    def airspeed(since_s: float) -> float | None:
        got = [a for t, a in hud if t >= since_s]
        return sum(got[-4:]) / len(got[-4:]) if len(got) >= 4 else None

    try:
        command(mav2.MAV_CMD_SET_MESSAGE_INTERVAL, (float(mav2.MAVLINK_MSG_ID_VFR_HUD), 250_000.0, 0, 0, 0, 0, 0))
        t0 = flight.now_s()
        assert pump(until=lambda: airspeed(t0) is not None, autopilot_s=10.0), ("no VFR_HUD", flight.context())
        base = airspeed(t0)
        demand = SPEED_DEMAND_M_S[flavour]
        # exactly what phase keeping sends: speed type 0 (airspeed), the speed, throttle -1
        res = command(mav2.MAV_CMD_DO_CHANGE_SPEED, (0.0, demand, -1.0, 0.0, 0.0, 0.0, 0.0))
        assert res.ok, (res, flight.context())
        t1 = flight.now_s()
        toward = (lambda: (a := airspeed(t1)) is not None and abs(a - demand) <= 1.0) if flavour == "arduplane" else \
                 (lambda: (a := airspeed(t1)) is not None and a <= min(base - 1.0, demand + 1.0))
        assert pump(until=toward, autopilot_s=40.0), (base, demand, hud[-6:], flight.context())
        held = airspeed(t1)
        t_flown = flight.now_s() - t1

        # the lapse: a mode change away and back (ArduPlane LOITER, PX4 Hold), the demand not sent again
        away, back = ("LOITER", "AUTO") if flavour == "arduplane" else ("AUTO.LOITER", "AUTO.MISSION")
        wall_away = time.time()
        assert command(*set_mode_command(flav, away)).ok, flight.context()
        if flavour == "arduplane":  # refused outside AUTO and GUIDED
            refused = command(mav2.MAV_CMD_DO_CHANGE_SPEED, (0.0, demand, -1.0, 0.0, 0.0, 0.0, 0.0))
            assert not refused.ok and refused.result == mav2.MAV_RESULT_FAILED, (refused, flight.context())
        # an operator's override (README "Operator overrides"): this link is another ground station's, so the
        # planner sets the aircraft aside within 2 s of the mode change ...
        aside = flight.wait_for(lambda: [r for r in flight.events("operator_set_aside") if r["t"] >= wall_away
                                         and r["sysid"] == sysid], 10.0, "the aircraft set aside")[0]
        assert aside["t"] - wall_away <= 2.0 and away in aside["why"], (aside, flight.context())
        wall_back = time.time()
        assert command(*set_mode_command(flav, back)).ok, flight.context()
        # ... and takes it back when it flies the planner's mission in the planner's mode again: read, matched
        released = flight.wait_for(lambda: [r for r in flight.events("operator_release") if r["t"] >= wall_back
                                            and r["sysid"] == sysid], 20.0, "the aircraft released")[0]
        uploads = [r for r in flight.events("upload") if r["t"] >= wall_away]
        assert not uploads, (uploads, flight.context())
        t2 = flight.now_s()
        lapsed = (lambda: (a := airspeed(t2)) is not None and abs(a - base) <= 1.0) if flavour == "arduplane" else \
                 (lambda: (a := airspeed(t2)) is not None and a >= (held + base) / 2.0 + 0.2)
        assert pump(until=lapsed, autopilot_s=40.0), (base, demand, hud[-6:], flight.context())
        print(f"{flavour}: VFR_HUD {base:.1f} m/s; DO_CHANGE_SPEED {demand:.0f} accepted, {held:.1f} m/s after "
              f"{t_flown:.1f} s; {away} and back to {back}: {airspeed(t2):.1f} m/s after {flight.now_s() - t2:.1f} s (lapsed); "
              f"set aside {aside['t'] - wall_away:.2f} s after {away}, released {released['t'] - wall_back:.2f} s after {back}")
    finally:
        link.close()
    flight.wait_for(lambda: flight.heartbeats() and flight.in_auto(flight.heartbeats()[-1]), 30.0, "back in AUTO")


# ----------------------------------------------------------------------------- 3. a re-plan moves the circle

MOVED_TARGETS_M = ((380.0, -250.0), (410.0, -220.0))


def test_a_replan_moves_the_circle_uploaded_verified_and_flown_without_leaving_auto(flight: Flight) -> None:
    _, plan = _first_upload_plan(flight)
    old = flight.circle(plan)
    sysid = flight.ap.sysid
    flight.wait_for(lambda: _on_circle_since(flight, tuple(old["center_m"]), old["radius_m"], flight.now_s() - 1.0),
                    TAKEOFF_TIMEOUT_S, "the aircraft on its first circle")
    t0_s, wall0 = flight.now_s(), time.time()
    flight.set_targets(MOVED_TARGETS_M)
    want = (sum(p[0] for p in MOVED_TARGETS_M) / 2, sum(p[1] for p in MOVED_TARGETS_M) / 2)

    def moved() -> tuple[dict[str, Any], dict[str, Any]] | None:
        run = len(flight.runs) - 1
        docs = flight.plans(run=run)
        for rec in flight.events("plan", run=run):
            if rec["t"] < wall0 or rec["uploads"] < 1 or len(docs) < rec["plan"]:
                continue
            c = flight.circle(docs[rec["plan"] - 1])
            if math.hypot(c["center_m"][0] - want[0], c["center_m"][1] - want[1]) < 60.0:
                return rec, c
        return None
    plan_rec, new = flight.wait_for(moved, 90.0, "a plan whose circle follows the moved targets, with an upload")
    assert math.hypot(new["center_m"][0] - old["center_m"][0], new["center_m"][1] - old["center_m"][1]) > 300.0, new
    upload = flight.wait_for(lambda: [r for r in flight.events("upload") if r["sysid"] == sysid and r["t"] >= plan_rec["t"]],
                             60.0, "the re-planned mission's upload")[0]
    assert upload["ok"] and upload["verified"], (upload, flight.context())
    center = (float(new["center_m"][0]), float(new["center_m"][1]))
    arrived = flight.wait_for(lambda: _on_circle_since(flight, center, float(new["radius_m"]), t0_s), TAKEOFF_TIMEOUT_S,
                              f"the aircraft on the moved circle at ({center[0]:.0f}, {center[1]:.0f})")
    # every HEARTBEAT from the moment the targets moved until it flew the new circle: AUTO, armed
    beats = [h for h in flight.heartbeats(t0_s) if h.t_s <= arrived]
    left = [(h.t_s, h.custom_mode, h.armed) for h in beats if not (flight.in_auto(h) and h.armed)]
    assert len(beats) >= 5 and not left, (len(beats), left, flight.context())
    print(f"{flight.flavour}: re-plan moved the circle {math.dist(center, old['center_m']):.0f} m; upload "
          f"{upload['upload_ms']:.0f} ms ({upload['items']} items, verified); on the new circle "
          f"{arrived - t0_s:.0f} s (autopilot time) after the targets moved, {len(beats)} HEARTBEATs all in AUTO")


# ---- helper "linkloss": add the link-loss and restarted-daemon tests here, last in the file ----

SILENCE_S = 10.0  # wall s: twice the ground station's heartbeat timeout (link.heartbeat_timeout_s, wall time)


def _on_latest_circle(flight: Flight, tolerance: float, settled_s: float | None = None,
                      ) -> Callable[[], tuple[tuple[float, float], float] | None]:
    """A predicate for :meth:`Flight.wait_for`: the newest plan's circle once the aircraft flies it.

    The circle is read again on every poll: a plan made while the aircraft is on its way may move
    the circle (and upload it), and the aircraft then settles on the new one, not on the one first read.
    ``settled_s`` asks for every position of that many seconds inside the band, not just the newest.
    """
    def predicate() -> tuple[tuple[float, float], float] | None:
        docs = flight.plans(run=-1)
        if not docs:
            return None
        c = flight.circle(docs[-1])
        center, radius = (float(c["center_m"][0]), float(c["center_m"][1])), float(c["radius_m"])
        ok = (flight.on_circle(center, radius, tolerance) if settled_s is None
              else flight.settled_on_circle(center, radius, tolerance, settled_s))
        return (center, radius) if ok else None
    return predicate


def test_the_operators_mission_found_at_start_was_replaced_and_logged(flight: Flight) -> None:
    """Take over what is not ours: the takeoff and 120 m loiter another ground station left on board."""
    sysid, n = flight.ap.sysid, flight.operator_items
    upload, _ = _first_upload_plan(flight)
    found = [r for r in flight.events("foreign_mission", run=0) if r["sysid"] == sysid]
    taken = [r for r in flight.events("take_over", run=0) if r["sysid"] == sysid]
    assert [(r["items"], r["take_over"]) for r in found] == [(n, True)], (found, flight.context())
    assert [(r["level"], r["message"]) for r in taken] == [("warning", f"sys {sysid}: replacing the operator's mission of {n} items")], \
        (taken, flight.context())
    # not adopted before it was replaced (later ones are the planner's own mission, read back after an override)
    adopted = [r for r in flight.events("adopted", run=0) if r["t"] <= upload["t"]]
    assert found[0]["t"] <= taken[0]["t"] <= upload["t"] and not adopted, flight.context()


def test_a_link_silenced_for_10_s_is_lost_then_recovered_and_nothing_is_uploaded_again(flight: Flight) -> None:
    from gcs_planner.tools.faultproxy import Faults

    sysid = flight.ap.sysid
    # settled on it: not in the band on the way from a radius the radius loop just corrected (ArduPlane, 166 m to 150 m)
    center, radius = flight.wait_for(_on_latest_circle(flight, 0.10, settled_s=20.0), TAKEOFF_TIMEOUT_S,
                                     "the aircraft settled on its newest circle")
    run = len(flight.runs) - 1
    wall0, t0_s = time.time(), flight.now_s()
    flight.proxy.set_faults(to_target=Faults(loss=1.0), to_client=Faults(loss=1.0))
    try:
        lost = flight.wait_for(lambda: [r for r in flight.events("lost", run=run) if r["t"] >= wall0 and r["sysid"] == sysid],
                               SILENCE_S + 10.0, "the ground station marking the aircraft lost")
        time.sleep(max(0.0, wall0 + SILENCE_S - time.time()))
    finally:
        flight.proxy.set_faults(to_target=Faults(), to_client=Faults())
    t1_s = flight.now_s()
    recovered = flight.wait_for(lambda: [r for r in flight.events("recovered", run=run) if r["t"] >= wall0 and r["sysid"] == sysid],
                                30.0, "the ground station recovering the aircraft")
    # the plan that the recovery triggers keeps the mission: the circle did not change
    replan = flight.wait_for(lambda: [r for r in flight.events("plan", run=run) if r["t"] >= recovered[0]["t"]
                                      and r["reason"] == f"sys {sysid} recovered"], 60.0, "the plan after the recovery")[0]
    uploads = [r for r in flight.events("upload", run=run) if r["t"] >= wall0]
    assert replan["uploads"] == 0 and not uploads, (replan, uploads, flight.context())
    assert lost[0]["t"] - wall0 < SILENCE_S, (lost, flight.context())
    # the observer's link was never silenced: the aircraft flew its circle, in AUTO, all along
    during = flight.positions(t0_s)
    off = max(abs(math.hypot(p.e_m - center[0], p.n_m - center[1]) - radius) for p in during if p.t_s <= t1_s)
    beats = [h for h in flight.heartbeats(t0_s) if h.t_s <= t1_s]
    assert off < 0.15 * radius and beats and all(flight.in_auto(h) and h.armed for h in beats), (off, flight.context())
    print(f"{flight.flavour}: link silenced {SILENCE_S:.0f} s wall ({t1_s - t0_s:.0f} s autopilot time): lost after "
          f"{lost[0]['t'] - wall0:.1f} s, recovered {recovered[0]['t'] - wall0 - SILENCE_S:.1f} s after the link came back; "
          f"at most {off:.0f} m off the {radius:.0f} m circle; no upload")


def test_a_restarted_ground_station_adopts_the_mission_it_finds(flight: Flight) -> None:
    """Last in the module: a new gcs-planner process recognises its predecessor's mission from the mission record."""
    sysid = flight.ap.sysid
    center, radius = flight.wait_for(_on_latest_circle(flight, 0.15), TAKEOFF_TIMEOUT_S, "the aircraft on its newest circle")
    t0_s = flight.now_s()
    flight.restart_daemon()
    run = len(flight.runs) - 1
    adopted = flight.wait_for(lambda: [r for r in flight.events("adopted", run=run) if r["sysid"] == sysid], 60.0,
                              "the restarted ground station adopting the mission on board")
    first = flight.wait_for(lambda: flight.events("plan", run=run), 60.0, "the restarted ground station's first plan")[0]
    assert first["uploads"] == 0 and not flight.events("upload", run=run), (first, flight.context())
    assert not flight.events("foreign_mission", run=run) and not flight.events("take_over", run=run), flight.context()
    beats = flight.heartbeats(t0_s)
    assert flight.on_circle(center, radius, 0.15) and all(flight.in_auto(h) for h in beats), flight.context()
    print(f"{flight.flavour}: restarted ground station adopted the mission of {adopted[0]['items']} items "
          f"(uploaded {adopted[0]['uploaded_utc']}); its first plan uploaded nothing")
