"""The config's ``sitl:`` section: settings of the built-in simulator.

Every key has a default, so a config without ``sitl:`` runs the paper's
set-up: aircraft airborne at their configured position, heading and speed,
50 Hz, no wind, evasive targets, the stand-off GMTI radar (a scan every 5 s, no ids).

Example::

    sitl:
      start: airborne            # airborne | ground
      rate_hz: 50                # dynamics step (>= 50)
      nav_rate_hz: 10            # guidance update, as ArduPlane's navigation loop
      initial_mode: null         # a mode name; default LOITER airborne, MANUAL on the ground
      gps_fix_delay_s: 0         # ArduPlane SITL: a 3-D fix after about 11 s, position and home after 20 s
      home_above_origin_m: 0     # every home (and the ground it takes off from) this far above origin.alt_m
      mission_request_int: false # true: request items with MISSION_REQUEST_INT (PX4-like)
      loiter_radius_scaling: true # loiters flown wider with altitude (EAS2TAS squared), as ArduPlane
      seed: 0
      wind: {speed_m_s: 0, from_heading_deg: 0}
      targets: {evasion: hide, evasion_trigger: camera, hide_from: visible, speed_max_m_s: 20, update_hz: 10,
                hide_search_m: 200, hide_candidates: 24, hide_hold_s: 30}
      gmti: {model: radar, rate_hz: 1, sigma_m: 5, sigma_v_m_s: 0.5, pd: 0.9, clutter_per_scan: 2,
             id_renew_prob: 0.005, drop_after_misses: 3,
             # model: radar (sitl/radar.py) reads these instead of rate_hz .. drop_after_misses (pd is shared)
             revisit_s: 5, standoff_m: 20000, standoff_bearing_deg: 180, platform_alt_m: 8000,
             orbit: racetrack, orbit_radius_m: 8000, orbit_leg_m: 30000, platform_speed_m_s: 200,
             mdv_m_s: 1.5, sigma_range_m: 10, sigma_azimuth_mrad: 1, sigma_range_rate_m_s: 0.5,
             false_alarms_per_km2: 1, false_alarm_speed_max_m_s: 20}
"""

from __future__ import annotations

__all__ = [
    "GmtiModel",
    "GmtiSettings",
    "SitlModel",
    "SitlSettings",
    "TargetsModel",
    "TargetSettings",
    "WindModel",
    "settings_from_model",
]

from dataclasses import dataclass, field
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictBool, model_validator

_PosReal = Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0)]
_NonNeg = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0)]
_Prob = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0, le=1)]

ModeName = Literal["MANUAL", "CIRCLE", "STABILIZE", "FBWA", "FBWB", "CRUISE", "AUTO", "RTL", "LOITER", "TAKEOFF", "GUIDED"]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class WindModel(_Section):
    speed_m_s: _NonNeg = 0.0
    from_heading_deg: Annotated[float, Field(allow_inf_nan=False, ge=0, le=360)] = 0.0


class TargetsModel(_Section):
    evasion: Literal["none", "hide"] = "hide"
    evasion_trigger: Literal["camera", "nadir"] = "camera"
    hide_from: Literal["visible", "nearest"] = "visible"
    speed_max_m_s: _NonNeg = 20.0
    update_hz: _PosReal = 10.0
    hide_search_m: _PosReal = 200.0
    hide_candidates: Annotated[int, Field(strict=True, ge=1, le=1000)] = 24
    hide_hold_s: _NonNeg = 30.0


class GmtiModel(_Section):
    model: Literal["legacy", "radar"] = "radar"
    rate_hz: _PosReal = 1.0
    sigma_m: _NonNeg = 5.0
    sigma_v_m_s: _NonNeg = 0.5
    pd: _Prob = 0.9
    clutter_per_scan: _NonNeg = 2.0
    id_renew_prob: _Prob = 0.005
    drop_after_misses: Annotated[int, Field(ge=1)] = 3
    revisit_s: _PosReal = 5.0
    standoff_m: _NonNeg = 20_000.0
    standoff_bearing_deg: Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0, le=360)] = 180.0
    platform_alt_m: Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0, le=30_000)] = 8_000.0
    orbit: Literal["racetrack", "circle"] = "racetrack"
    orbit_radius_m: _PosReal = 8_000.0
    orbit_leg_m: _NonNeg = 30_000.0
    platform_speed_m_s: _PosReal = 200.0
    mdv_m_s: _NonNeg = 1.5
    sigma_range_m: _NonNeg = 10.0
    sigma_azimuth_mrad: _NonNeg = 1.0
    sigma_range_rate_m_s: _NonNeg = 0.5
    false_alarms_per_km2: _NonNeg = 1.0
    false_alarm_speed_max_m_s: _PosReal = 20.0

    @model_validator(mode="after")
    def _false_alarm_speeds(self) -> GmtiModel:
        if self.false_alarm_speed_max_m_s < self.mdv_m_s:
            raise ValueError(
                f"false_alarm_speed_max_m_s ({self.false_alarm_speed_max_m_s:g}) must be at least mdv_m_s ({self.mdv_m_s:g}): "
                "false alarms have range rates between the two"
            )
        return self


class SitlModel(_Section):
    """Schema of the ``sitl:`` section (every key optional)."""

    start: Literal["airborne", "ground"] = "airborne"
    rate_hz: Annotated[float, Field(allow_inf_nan=False, ge=50, le=1000)] = 50.0
    nav_rate_hz: Annotated[float, Field(allow_inf_nan=False, gt=0, le=1000)] = 10.0
    initial_mode: ModeName | None = None
    gps_fix_delay_s: _NonNeg = 0.0
    home_above_origin_m: Annotated[float, Field(strict=True, allow_inf_nan=False, ge=-1000, le=9000)] = 0.0
    mission_request_int: StrictBool = False
    loiter_radius_scaling: StrictBool = True
    seed: Annotated[int, Field(ge=0)] = 0  # numpy.random.default_rng refuses negative seeds
    wind: WindModel = WindModel()
    targets: TargetsModel = TargetsModel()
    gmti: GmtiModel = GmtiModel()


@dataclass(frozen=True, slots=True, kw_only=True)
class TargetSettings:
    """Ground-target motion and evasion (see :mod:`sitl.world`).

    Attributes
    ----------
    evasion : "hide" or "none"
        ``hide``: a target a camera sees flees to a hiding place; ``none``: targets only wander.
    evasion_trigger : "camera" or "nadir"
        What makes a target flee: being inside some aircraft's camera field of
        view as pointed (the boresight its gimbal reached, range and line of
        sight), or as if every camera looked straight down.
    hide_from : "visible" or "nearest"
        A hiding place is out of the line of sight of every aircraft the target
        can see (``visible``), or of the nearest aircraft only (``nearest``,
        the model before issue 16).
    speed_max_m_s : float, m/s
    update_hz : float, Hz
    hide_search_m : float, m
        Hiding places are looked for within this distance.
    hide_candidates : int
        Random places within ``hide_search_m`` a fleeing target considers.
    hide_hold_s : float, s
        Time a target holds at its hiding place before wandering again.
    """

    evasion: Literal["none", "hide"] = "hide"
    evasion_trigger: Literal["camera", "nadir"] = "camera"
    hide_from: Literal["visible", "nearest"] = "visible"
    speed_max_m_s: float = 20.0
    update_hz: float = 10.0
    hide_search_m: float = 200.0
    hide_candidates: int = 24
    hide_hold_s: float = 30.0


@dataclass(frozen=True, slots=True, kw_only=True)
class GmtiSettings:
    """GMTI sensor emulation.

    ``model`` picks the sensor (default ``radar``): ``legacy`` (:class:`sitl.gmti.GmtiSensor`: track ids,
    full velocities, sees through buildings; reads ``rate_hz`` to
    ``drop_after_misses``) or ``radar`` (:class:`sitl.radar.GmtiRadar`: a stand-off
    platform on its own orbit, line of sight, a minimum detectable velocity, noise in
    range, azimuth and range rate, no ids; reads ``revisit_s`` onwards).  ``pd`` is
    both models' probability of detection.  README, "``sitl:`` config keys", gives
    every key's meaning, default and source.
    """

    model: Literal["legacy", "radar"] = "radar"
    rate_hz: float = 1.0
    sigma_m: float = 5.0
    sigma_v_m_s: float = 0.5
    pd: float = 0.9
    clutter_per_scan: float = 2.0
    id_renew_prob: float = 0.005
    drop_after_misses: int = 3
    revisit_s: float = 5.0
    standoff_m: float = 20_000.0
    standoff_bearing_deg: float = 180.0
    platform_alt_m: float = 8_000.0
    orbit: Literal["racetrack", "circle"] = "racetrack"
    orbit_radius_m: float = 8_000.0
    orbit_leg_m: float = 30_000.0
    platform_speed_m_s: float = 200.0
    mdv_m_s: float = 1.5
    sigma_range_m: float = 10.0
    sigma_azimuth_mrad: float = 1.0
    sigma_range_rate_m_s: float = 0.5
    false_alarms_per_km2: float = 1.0
    false_alarm_speed_max_m_s: float = 20.0

    @property
    def scan_period_s(self) -> float:
        """Seconds between scans of the chosen model."""
        return self.revisit_s if self.model == "radar" else 1.0 / self.rate_hz


@dataclass(frozen=True, slots=True, kw_only=True)
class SitlSettings:
    """Validated simulator settings.

    Attributes
    ----------
    start : "airborne" or "ground"
    rate_hz : float
        Dynamics step rate of simulated time.
    nav_rate_hz : float
        Guidance update rate.
    initial_mode : str or None
    gps_fix_delay_s : float
        Simulated seconds until the GPS fix.
    home_above_origin_m : float
        Height of every aircraft's home, and of the flat ground it takes off from and
        lands on, above the config's origin (``origin.alt_m``), m: HOME_POSITION and
        GLOBAL_POSITION_INT.alt report ``origin.alt_m`` plus this (plus the height),
        ``relative_alt`` the height above it.  The city and the targets stay on the
        origin's ground.
    mission_request_int : bool
    loiter_radius_scaling : bool
        Fly loiter radii scaled by EAS2TAS squared (the ISA density ratio at the
        altitude above mean sea level), as ArduPlane's L1 controller does.
    seed : int
        Seeds the world and the GMTI noise.
    wind_speed_m_s, wind_from_heading_deg : float
    targets : TargetSettings
    gmti : GmtiSettings
    """

    start: Literal["airborne", "ground"] = "airborne"
    rate_hz: float = 50.0
    nav_rate_hz: float = 10.0
    initial_mode: str | None = None
    gps_fix_delay_s: float = 0.0
    home_above_origin_m: float = 0.0
    mission_request_int: bool = False
    loiter_radius_scaling: bool = True
    seed: int = 0
    wind_speed_m_s: float = 0.0
    wind_from_heading_deg: float = 0.0
    targets: TargetSettings = field(default_factory=TargetSettings)
    gmti: GmtiSettings = field(default_factory=GmtiSettings)


def settings_from_model(model: SitlModel) -> SitlSettings:
    """The frozen settings of a validated ``sitl:`` section."""
    return SitlSettings(
        **model.model_dump(exclude={"nav_rate_hz", "wind", "targets", "gmti"}),  # the keys named as the fields
        nav_rate_hz=min(model.nav_rate_hz, model.rate_hz),  # guidance no faster than the dynamics
        wind_speed_m_s=model.wind.speed_m_s,
        wind_from_heading_deg=model.wind.from_heading_deg,
        targets=TargetSettings(**model.targets.model_dump()),
        gmti=GmtiSettings(**model.gmti.model_dump()),
    )
