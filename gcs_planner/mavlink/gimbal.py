"""Commanding one aircraft's camera: the Gimbal Protocol v2, or a region of interest.

:class:`CameraControl` is a protocol machine like the mission ones (the fleet
routes the vehicle's messages to it and ticks it), one per aircraft, that
never finishes:

1. **Discovery.** It asks for GIMBAL_MANAGER_INFORMATION with
   MAV_CMD_REQUEST_MESSAGE (again after 1 s, three times at most).  The
   message arriving within ``probe_timeout_s`` means a gimbal manager
   (ArduPilot with a mount, PX4 with ``MNT_MODE_IN`` 4): the camera is
   commanded with the Gimbal Protocol v2.  No answer in time, or a refusal:
   MAV_CMD_DO_SET_ROI_LOCATION instead (the autopilot points whatever it has).
2. **Gimbal v2.** Before the first pointing command, and again whenever a
   pointing command is DENIED (PX4 answers so to anyone not in control),
   MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE takes primary control, naming the
   ground station's own system and component explicitly (PX4 reads ``-2``,
   "myself" in the spec, as the autopilot itself).  Each
   :meth:`CameraControl.point_gimbal` then sends
   MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW: pitch from the horizon (negative down)
   and an **earth-frame** yaw, clockwise from north, with
   ``GIMBAL_MANAGER_FLAGS_ROLL_LOCK | PITCH_LOCK | YAW_LOCK``: both ArduPilot
   (``AP_Mount``: yaw is earth frame when YAW_LOCK is set) and PX4 (YAW_LOCK:
   absolute frame) then hold the heading on the ground as the aircraft turns,
   so the daemon needs no knowledge of the aircraft's yaw.
3. **ROI.** :meth:`CameraControl.point_roi` sends
   MAV_CMD_DO_SET_ROI_LOCATION as COMMAND_INT in MAV_FRAME_GLOBAL_INT (the
   aim point's altitude above mean sea level, so it means the config's ground
   whatever the home's elevation).

A pointing command is not retried: the next one follows about half a second
later.  Its COMMAND_ACK is recorded (:attr:`CameraControl.last_ack`) and a
refusal is logged once per kind.  GIMBAL_DEVICE_ATTITUDE_STATUS gives the
attitude the mount reached (:attr:`CameraControl.reached`), in the frame its
flags name (ArduPilot: yaw in the vehicle frame, ``YAW_IN_VEHICLE_FRAME``);
GIMBAL_MANAGER_STATUS who is in control.
"""

from __future__ import annotations

__all__ = ["CameraControl", "Reached", "GIMBAL_V2_FLAGS"]

import logging
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..planning.gimbal import pitch_yaw_from_quaternion
from ..text import num
from .link import MavMessage, mavlink2

M = mavlink2
_log = logging.getLogger(__name__)

Method = Literal["probing", "gimbal_v2", "roi"]

GIMBAL_V2_FLAGS = M.GIMBAL_MANAGER_FLAGS_ROLL_LOCK | M.GIMBAL_MANAGER_FLAGS_PITCH_LOCK | M.GIMBAL_MANAGER_FLAGS_YAW_LOCK
"""Flags of every pitch/yaw command: roll and pitch from the horizon, yaw from north (earth frame)."""

_PROBE_EVERY_S = 1.0
_PROBE_SENDS = 3
_RECONFIGURE_S = 5.0  # at most one CONFIGURE per this, after a DENIED pointing command


@dataclass(frozen=True, slots=True, kw_only=True)
class Reached:
    """The attitude a gimbal device reports (GIMBAL_DEVICE_ATTITUDE_STATUS).

    Attributes
    ----------
    pitch_deg : float, deg
        From the horizon, negative down.
    yaw_deg : float, deg
        In ``yaw_frame``.
    yaw_frame : ``"vehicle"`` or ``"earth"``
        From the flags: YAW_IN_VEHICLE_FRAME / YAW_IN_EARTH_FRAME, else (older
        senders) YAW_LOCK means earth frame, as the MAVLink spec says.
    time_boot_ms : int
        The autopilot's time of the report.
    """

    pitch_deg: float
    yaw_deg: float
    yaw_frame: str
    time_boot_ms: int


class CameraControl:
    """One aircraft's camera commanding (module docstring); mutable, never done.

    Parameters
    ----------
    target_system, target_component : int
        The aircraft (its autopilot component: the gimbal manager of ArduPilot and PX4).
    own_system, own_component : int
        The ground station's identity on its link (who takes gimbal control).
    probe_timeout_s : float
        Without GIMBAL_MANAGER_INFORMATION this long after the first request: ROI.
    """

    done = False

    def __init__(
        self,
        *,
        target_system: int,
        target_component: int = 1,
        own_system: int = 255,
        own_component: int = 190,
        probe_timeout_s: float = 3.0,
    ) -> None:
        self.target_system = target_system
        self.target_component = target_component
        self.own_system = own_system
        self.own_component = own_component
        self.probe_timeout_s = probe_timeout_s
        self.method: Method = "probing"
        self.device_id = 0  # 0: all gimbals (until the manager names its device)
        self.limits_deg: tuple[float, float, float, float] | None = None  # pitch min/max, yaw min/max
        self.reached: Reached | None = None
        self.primary_control: tuple[int, int] | None = None
        self.last_ack: str = ""
        self.commands_sent = 0
        self.commands_accepted = 0
        self.last_command: tuple[float, ...] | None = None  # (pitch_deg, yaw_deg) or (lat_deg, lon_deg, alt_m)
        self.heading_deg: float | None = None  # VFR_HUD's: turns a vehicle-frame yaw the mount reports into earth frame
        self._probe_started_s: float | None = None
        self._probes = 0
        self._next_probe_s = 0.0
        self._configured = False
        self._configure_at_s = -math.inf
        self._refusals_logged: set[tuple[int, int]] = set()

    # ------------------------------------------------------------------ machine

    @property
    def next_deadline_s(self) -> float:
        return self._next_probe_s if self.method == "probing" else math.inf

    def restart(self, now_s: float) -> list[MavMessage]:
        """Discover again (after a reboot: the autopilot forgot who is in control)."""
        self.method = "probing"
        self._configured = False
        self._probes = 0
        self._probe_started_s = None
        self.reached = None
        return self.start(now_s)

    def start(self, now_s: float) -> list[MavMessage]:
        self._probe_started_s = now_s
        return self._probe(now_s)

    def _probe(self, now_s: float) -> list[MavMessage]:
        self._probes += 1
        self._next_probe_s = now_s + _PROBE_EVERY_S
        return [M.MAVLink_command_long_message(
            self.target_system, self.target_component, M.MAV_CMD_REQUEST_MESSAGE, self._probes - 1,
            float(M.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION), 0, 0, 0, 0, 0, 0,
        )]

    def _fall_back(self, why: str) -> None:
        self.method = "roi"
        _log.info("sys %d: no gimbal manager (%s): the camera is pointed with MAV_CMD_DO_SET_ROI_LOCATION",
                  self.target_system, why,
                  extra={"fields": {"event": "camera", "sysid": self.target_system, "method": "roi", "reason": why}})

    def on_tick(self, now_s: float) -> list[MavMessage]:
        if self.method != "probing" or self._probe_started_s is None or now_s < self._next_probe_s:
            return []
        if now_s - self._probe_started_s >= self.probe_timeout_s:
            self._fall_back(f"no GIMBAL_MANAGER_INFORMATION within {self.probe_timeout_s:g} s")
            return []
        return self._probe(now_s) if self._probes < _PROBE_SENDS else []

    def on_message(self, msg: MavMessage, now_s: float) -> list[MavMessage]:
        if msg.get_srcSystem() != self.target_system:
            return []
        kind = msg.get_type()
        if kind == "GIMBAL_MANAGER_INFORMATION":
            self._on_information(msg)
        elif kind == "GIMBAL_DEVICE_ATTITUDE_STATUS":
            self._on_attitude(msg)
        elif kind == "GIMBAL_MANAGER_STATUS":
            self._on_status(msg)
        elif kind == "VFR_HUD":
            self.heading_deg = float(msg.heading)
        elif kind == "COMMAND_ACK" and getattr(msg, "target_system", 0) in (0, self.own_system):
            self._on_ack(msg, now_s)
        return []

    def _on_information(self, msg: MavMessage) -> None:
        self.device_id = int(msg.gimbal_device_id)
        self.limits_deg = tuple(math.degrees(float(v)) for v in (msg.pitch_min, msg.pitch_max, msg.yaw_min, msg.yaw_max))  # type: ignore[assignment]
        if self.method == "gimbal_v2":
            return
        was = self.method
        self.method = "gimbal_v2"
        p0, p1, y0, y1 = self.limits_deg  # type: ignore[misc]
        _log.info("sys %d: gimbal manager found (device %d, pitch %.0f..%.0f deg, yaw %.0f..%.0f deg): "
                  "the camera is commanded with the Gimbal Protocol v2%s", self.target_system, self.device_id, p0, p1, y0, y1,
                  " (it answered late: no longer ROI)" if was == "roi" else "",
                  extra={"fields": {"event": "camera", "sysid": self.target_system, "method": "gimbal_v2",
                                    "gimbal_device_id": self.device_id}})

    def _on_attitude(self, msg: MavMessage) -> None:
        q = np.asarray(msg.q, dtype=float)
        if not np.isfinite(q).all() or not q.any():
            return
        pitch, yaw = pitch_yaw_from_quaternion(q[None, :])
        flags = int(msg.flags)
        if flags & M.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME:
            frame = "vehicle"
        elif flags & M.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME:
            frame = "earth"
        else:
            frame = "earth" if flags & M.GIMBAL_DEVICE_FLAGS_YAW_LOCK else "vehicle"
        self.reached = Reached(pitch_deg=float(pitch[0]), yaw_deg=float(yaw[0]), yaw_frame=frame,
                               time_boot_ms=int(msg.time_boot_ms))

    def _on_status(self, msg: MavMessage) -> None:
        primary = (int(msg.primary_control_sysid), int(msg.primary_control_compid))
        if primary != self.primary_control and self._configured and primary != (self.own_system, self.own_component):
            _log.warning("sys %d: gimbal control is now with %d/%d, not this ground station: it takes it back on its next refusal",
                         self.target_system, *primary)
        self.primary_control = primary

    def _on_ack(self, msg: MavMessage, now_s: float) -> None:
        cmd, code = int(msg.command), int(msg.result)
        if cmd == M.MAV_CMD_REQUEST_MESSAGE and self.method == "probing" and code != M.MAV_RESULT_ACCEPTED \
                and code != M.MAV_RESULT_IN_PROGRESS:
            self._fall_back(f"GIMBAL_MANAGER_INFORMATION request answered {_result_name(code)}")
            return
        if cmd not in (M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, M.MAV_CMD_DO_SET_ROI_LOCATION, M.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE):
            return
        name = _result_name(code)
        if cmd != M.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE:
            self.last_ack = name
            if code == M.MAV_RESULT_ACCEPTED:
                self.commands_accepted += 1
        if code == M.MAV_RESULT_ACCEPTED:
            return
        if cmd == M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW and code == M.MAV_RESULT_DENIED:
            self._configured = False  # not in control (PX4): take it again, at most every _RECONFIGURE_S
        if (cmd, code) not in self._refusals_logged:
            self._refusals_logged.add((cmd, code))
            _log.warning("sys %d: %s answered %s", self.target_system, _command_name(cmd), name,
                         extra={"fields": {"event": "camera_refused", "sysid": self.target_system, "command": cmd, "result": name}})

    # ------------------------------------------------------------------ pointing

    def point_gimbal(self, pitch_deg: float, yaw_deg: float, now_s: float) -> list[MavMessage]:
        """MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW (earth-frame yaw), after taking control when needed.

        Parameters
        ----------
        pitch_deg : float, deg
            From the horizon, negative down.
        yaw_deg : float, deg
            Clockwise from north.
        now_s : float
            Protocol clock.
        """
        out: list[MavMessage] = []
        if not self._configured and now_s - self._configure_at_s >= _RECONFIGURE_S:
            self._configured = True
            self._configure_at_s = now_s
            out.append(M.MAVLink_command_long_message(
                self.target_system, self.target_component, M.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, 0,
                float(self.own_system), float(self.own_component), -1.0, -1.0, 0.0, 0.0, float(self.device_id),
            ))
        out.append(M.MAVLink_command_long_message(
            self.target_system, self.target_component, M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, 0,
            float(pitch_deg), float(yaw_deg), math.nan, math.nan, float(GIMBAL_V2_FLAGS), 0.0, float(self.device_id),
        ))
        self.commands_sent += 1
        self.last_command = (float(pitch_deg), float(yaw_deg))
        return out

    def point_roi(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> list[MavMessage]:
        """MAV_CMD_DO_SET_ROI_LOCATION at a point (COMMAND_INT, MAV_FRAME_GLOBAL_INT: altitude above mean sea level)."""
        self.commands_sent += 1
        self.last_command = (float(lat_deg), float(lon_deg), float(alt_amsl_m))
        return [M.MAVLink_command_int_message(
            self.target_system, self.target_component, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_DO_SET_ROI_LOCATION, 0, 0,
            0.0, 0.0, 0.0, 0.0, int(round(lat_deg * 1e7)), int(round(lon_deg * 1e7)), float(alt_amsl_m),
        )]

    def reached_earth_yaw_deg(self) -> float | None:
        """The reported yaw clockwise from north, in [0, 360) (None: no report, or vehicle frame and no heading yet)."""
        r = self.reached
        if r is None:
            return None
        if r.yaw_frame == "earth":
            return r.yaw_deg % 360.0
        return None if self.heading_deg is None else (r.yaw_deg + self.heading_deg) % 360.0

    def describe(self) -> str:
        """One short line for the live status: method, last command, what the mount reports."""
        if self.method == "probing":
            return "probing"
        if self.method == "roi":
            text = "ROI"
        else:
            text = "gimbal v2"
            if self.last_command is not None:
                text += f" p{num(self.last_command[0], '+.0f')} y{num(self.last_command[1] % 360.0)}"
        earth = self.reached_earth_yaw_deg()
        if self.reached is not None and earth is not None:
            text += f" at p{num(self.reached.pitch_deg, '+.0f')} y{num(earth)}"
        elif self.reached is not None:
            text += f" at p{num(self.reached.pitch_deg, '+.0f')} y{num(self.reached.yaw_deg, '+.0f')} (body)"
        if self.last_ack and self.last_ack != "ACCEPTED":
            text += f" {self.last_ack}"
        return text


def _result_name(code: int) -> str:
    e = M.enums["MAV_RESULT"]
    return e[code].name.replace("MAV_RESULT_", "") if code in e else str(code)


def _command_name(cmd: int) -> str:
    e = M.enums["MAV_CMD"]
    return e[cmd].name if cmd in e else f"command {cmd}"
