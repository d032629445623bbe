"""The simulated aircraft's gimbal: a gimbal manager and its device, as ArduPilot's ``AP_Mount`` behaves.

One :class:`GimbalDevice` per aircraft, limits and slew rate from the config's
``camera.gimbal`` (:class:`gcs_planner.model.Gimbal`), moved by
:func:`gcs_planner.planning.gimbal.slew` (the one mount model, the Monte
Carlo's too).  What a ground station sees, as from ArduPlane 4.8 with a mount
(measured against its SITL with a servo mount, ``MNT1_TYPE`` 1):

* Everything comes from the autopilot's component (1); the device is
  ``gimbal_device_id`` 1.  GIMBAL_MANAGER_INFORMATION only on request
  (MAV_CMD_REQUEST_MESSAGE), with the config's limits (unlimited yaw as
  -180..180 degrees).
* MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE: ``-1`` leave, ``-2`` the sender, ``-3``
  release if the sender holds it, else the given ids; ACCEPTED;
  GIMBAL_MANAGER_STATUS sent when control changes.  As ArduPilot, pointing
  commands are accepted from anyone, in control or not.
* MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW (COMMAND_LONG: flags param5, device
  param7; COMMAND_INT: x, z) and GIMBAL_MANAGER_SET_PITCHYAW (radians, no
  ack): angles, the yaw earth frame with GIMBAL_MANAGER_FLAGS_YAW_LOCK, else
  relative to the nose; RETRACT and NEUTRAL flags: back to rest; a device id
  other than 0 or 1: FAILED; rates only (angles NaN): ACCEPTED and held (the
  simulator does not turn at commanded rates).
* MAV_CMD_DO_SET_ROI_LOCATION: the mount tracks the point (re-aimed every
  step as the aircraft moves, yaw-locked); COMMAND_INT in its frame,
  COMMAND_LONG as ArduPilot converts it (degrees in param5/6, altitude above
  home).  MAV_CMD_DO_SET_ROI_NONE: back to rest.
* GIMBAL_DEVICE_ATTITUDE_STATUS streamed at 1 Hz (and on request): roll and
  pitch from the horizon, yaw relative to the nose (flags ROLL_LOCK |
  PITCH_LOCK | YAW_IN_VEHICLE_FRAME, and YAW_LOCK while yaw-locked), delta_yaw
  and angular velocities NaN, as ArduPilot sends them.

At rest the mount looks straight down (or the pitch limit nearest to it); the
SITL's camera (what its world counts as seen, and what makes its targets flee
with ``sitl.targets.evasion_trigger: camera``) looks along the reached
boresight.
"""

from __future__ import annotations

__all__ = ["GimbalDevice", "RoiTarget"]

import math
from dataclasses import dataclass

import numpy as np

from gcs_planner.model import Gimbal
from gcs_planner.planning.gimbal import (
    GimbalAttitude,
    GimbalCommand,
    attitude_boresight,
    initial_attitude,
    pitch_yaw_from_vectors,
    slew,
)

DEVICE_ID = 1


@dataclass(frozen=True, slots=True, kw_only=True)
class RoiTarget:
    """A region of interest, ENU metres above the origin."""

    x_m: float
    y_m: float
    z_m: float


class GimbalDevice:
    """One aircraft's mount and its manager's state (mutable).

    Parameters
    ----------
    gimbal : Gimbal
        Limits and slew rate (``camera.gimbal``).
    """

    def __init__(self, gimbal: Gimbal) -> None:
        self.gimbal = gimbal
        self.attitude: GimbalAttitude = initial_attitude(1, gimbal)
        self.command: GimbalCommand | None = None
        self.roi: RoiTarget | None = None
        self.primary: tuple[int, int] = (0, 0)
        self.commanded = False  # any pointing command or ROI ever

    @property
    def yaw_lock(self) -> bool:
        if self.roi is not None:
            return True
        return self.command is not None and bool(self.command.yaw_lock[0])

    def configure(self, param1: float, param2: float, sender: tuple[int, int]) -> tuple[int, bool]:
        """MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE (params 1 and 2): (MAV_RESULT, control changed)."""
        if not (math.isfinite(param1) and math.isfinite(param2)) or not (-3 <= param1 <= 255 and -3 <= param2 <= 255):
            return 4, False  # MAV_RESULT_FAILED, as ArduPilot's range check
        before = self.primary
        code = int(param1)
        if code == -2:
            self.primary = sender
        elif code == -3:
            if self.primary == sender:
                self.primary = (0, 0)
        elif code != -1:
            self.primary = (int(param1), int(param2))
        return 0, self.primary != before

    def point(self, pitch_deg: float, yaw_deg: float, *, yaw_lock: bool) -> None:
        """Angle targets (degrees; NaN holds that axis)."""
        self.roi = None
        self.commanded = True
        self.command = GimbalCommand(pitch_deg=np.array([pitch_deg], float), yaw_deg=np.array([yaw_deg], float),
                                     yaw_lock=np.array([yaw_lock]))

    def hold(self) -> None:
        """Rate targets (not simulated): keep the attitude reached."""
        self.point(math.nan, math.nan, yaw_lock=False)

    def set_roi(self, target: RoiTarget) -> None:
        self.roi = target
        self.commanded = True

    def rest(self) -> None:
        """RETRACT, NEUTRAL, ROI_NONE: back to the rest attitude (straight down, facing the nose)."""
        self.roi = None
        rest = initial_attitude(1, self.gimbal)
        self.command = GimbalCommand(pitch_deg=rest.pitch_deg, yaw_deg=rest.yaw_deg, yaw_lock=np.array([False]))

    def step(self, dt_s: float, *, heading_deg: float, uav_xyz: tuple[float, float, float]) -> None:
        """Turn towards the held command (or the ROI, aimed from ``uav_xyz`` now) for ``dt_s``."""
        cmd = self.command
        if self.roi is not None:
            r = self.roi
            v = np.array([[r.x_m - uav_xyz[0], r.y_m - uav_xyz[1], r.z_m - uav_xyz[2]]])
            if np.linalg.norm(v) > 0:
                pitch, yaw = pitch_yaw_from_vectors(v, yaw_fallback_deg=[self.attitude.yaw_deg[0] + heading_deg])
                cmd = GimbalCommand(pitch_deg=pitch, yaw_deg=yaw, yaw_lock=np.array([True]))
        if cmd is None:
            return
        self.attitude = slew(self.attitude, cmd, heading_deg=np.array([heading_deg]), gimbal=self.gimbal, dt_s=dt_s)

    def boresight(self, heading_deg: float) -> np.ndarray:
        """(3,) unit ENU boresight of the reached attitude."""
        return attitude_boresight(self.attitude, np.array([heading_deg]))[0]
