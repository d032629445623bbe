"""Mission config: YAML -> validated :class:`Config`: the planning problem
(:class:`~gcs_planner.scenario.Scenario`) and the runtime configuration
(:class:`~gcs_planner.runtime_config.RuntimeConfig`).

The only module that reads YAML.  Every problem is reported as
``FILE: key.path: problem (line N)``, all of them at once, through
:class:`~gcs_planner.errors.ConfigError`; the CLI prints them and exits 2.

The key names are a contract (see README, "Config format"): add keys, never
rename them.
"""

from __future__ import annotations

__all__ = [
    "Config",
    "ConfigModel",
    "config_from_mapping",
    "load_config",
    "load_scenario",
    "paper_mode_mapping",
    "scenario_from_mapping",
]

import dataclasses
import difflib
import ipaddress
import json
import logging
import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal, NotRequired, Required, get_origin

import numpy as np
import shapely
import shapely.geometry
import shapely.ops
import yaml
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    StrictBool,
    ValidationError,
    field_validator,
    model_validator,
)
from typing_extensions import TypedDict, is_typeddict  # pydantic needs typing_extensions' TypedDict before Python 3.12

from ..errors import ConfigError, ConfigProblem, GcsPlannerError, InputError
from ..mavlink.signing import load_key
from ..geo import geodetic_to_enu, heading_deg_to_course_rad
from ..model import Airframe, Area, Building, Camera, Geofence, Gimbal, Origin, Tracks, VehicleState
from ..settings import (
    AssignmentSettings,
    DaemonSettings,
    FenceSettings,
    GroupingSettings,
    LinkSettings,
    TrackSettings,
    TrackerSettings,
    WebSettings,
    Landing,
    LoiterSettings,
    MissionSettings,
    PlannerSettings,
    SeparationSettings,
    SigningKeySpec,
    TransitionSettings,
)
from .city_io import load_mesh_file
from sitl.settings import SitlModel, SitlSettings, settings_from_model
from ..planning.geofence import fence_shape
from .runtime_config import Config, RuntimeConfig
from ..scenario import Scenario
from ..planning.city import buildings_containing, footprint_problem, mesh_problems, random_buildings, sample_free_ground

_log = logging.getLogger("gcs_planner.config.loader")

# --------------------------------------------------------------------------- schema
#
# A settings section is validated straight into its frozen dataclass
# (:func:`_settings`): each key is listed once, with its YAML check; a key left
# out takes the dataclass's default.  Keys named or measured otherwise (degrees
# in YAML, radians inside) are mapped explicitly (``renamed``).  The other
# sections (city, vehicles, targets, geofence, link) are assembled in :func:`_build`.

Real = Annotated[float, Field(strict=True, allow_inf_nan=False)]
PositiveReal = Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0)]
NonNegReal = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0)]
Int = Annotated[int, Field(strict=True)]
Seed = Annotated[int, Field(strict=True, ge=0)]  # numpy.random.default_rng refuses negative seeds
Point2 = tuple[Real, Real]
Range2 = tuple[Real, Real]


def _section(title: str, keys: Mapping[str, Any], into: Callable[[dict[str, Any]], Any]) -> Any:
    """A YAML mapping of exactly ``keys`` (pydantic types; those in ``Required`` must be written).

    pydantic validates it as a ``TypedDict`` named ``title`` and hands the dict
    of the keys written to ``into``, whose result is the section's value.
    """
    fields = {k: t if get_origin(t) in (Required, NotRequired) else NotRequired[t] for k, t in keys.items()}
    schema = TypedDict(title, fields)  # type: ignore[misc]
    schema.__pydantic_config__ = ConfigDict(extra="forbid")  # type: ignore[attr-defined]
    return Annotated[schema, AfterValidator(into)]


def _settings(cls: type, /, *, renamed: Mapping[str, Callable[[Any], dict[str, Any]]] | None = None, **keys: Any) -> Any:
    """The YAML section of the frozen dataclass ``cls``, validated straight into it.

    Parameters
    ----------
    cls : dataclass type
    renamed : mapping of str to callable, optional
        Keys that are not fields of ``cls``: each function turns the key's
        validated value into the fields it sets (``{"x_min_m": ..., ...}``).
    **keys
        The section's keys and their pydantic types, in the order problems are
        reported.  A key not in ``renamed`` is a field of ``cls``, required when
        the field has no default.
    """
    fields = {f.name: f for f in dataclasses.fields(cls)}
    renamed = dict(renamed or {})
    stray = [k for k in keys if k not in fields and k not in renamed]
    if stray or set(renamed) - set(keys):
        raise TypeError(f"{cls.__name__}: keys {stray or sorted(set(renamed) - set(keys))} map to no field")
    for k, f in fields.items():
        if k in keys and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            keys[k] = Required[keys[k]]

    def into(written: dict[str, Any]) -> Any:
        kwargs: dict[str, Any] = {}
        for k, v in written.items():
            kwargs.update(renamed[k](v) if k in renamed else {k: v})
        return cls(**kwargs)

    return _section(f"{cls.__name__}Keys", keys, into)


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _positive_extent(v: tuple[float, float]) -> tuple[float, float]:
    if v[1] <= v[0]:
        raise ValueError(f"[{v[0]:g}, {v[1]:g}] has no positive extent (the second value must exceed the first)")
    return v


_Extent = Annotated[Range2, AfterValidator(_positive_extent)]

_Origin = _settings(
    Origin,
    lat_deg=Annotated[float, Field(strict=True, allow_inf_nan=False, ge=-90, le=90)],
    lon_deg=Annotated[float, Field(strict=True, allow_inf_nan=False, ge=-180, le=180)],
    alt_m=Real,
)
_Area = _settings(
    Area,
    x_m=Required[_Extent],
    y_m=Required[_Extent],
    renamed={"x_m": lambda v: {"x_min_m": v[0], "x_max_m": v[1]}, "y_m": lambda v: {"y_min_m": v[0], "y_max_m": v[1]}},
)


class BuildingModel(_Section):
    footprint_m: list[Point2]
    height_m: PositiveReal

    @field_validator("footprint_m")
    @classmethod
    def _simple_polygon(cls, v: list[tuple[float, float]]) -> list[tuple[float, float]]:
        problem = footprint_problem(v)
        if problem:
            raise ValueError(f"footprint {problem}")
        return v


class RandomCityModel(_Section):
    count: Annotated[int, Field(strict=True, ge=0, le=10_000)]
    height_m: Range2 = (5.0, 50.0)
    size_m: Range2 = (10.0, 60.0)
    street_m: NonNegReal = 8.0
    seed: Seed = 0

    @field_validator("height_m", "size_m")
    @classmethod
    def _ordered_positive(cls, v: tuple[float, float]) -> tuple[float, float]:
        if v[0] <= 0 or v[1] < v[0]:
            raise ValueError(f"[{v[0]:g}, {v[1]:g}] must be positive and ascending")
        return v


class CityModel(_Section):
    buildings: list[BuildingModel] = []
    geojson: str | None = None
    mesh: str | None = None
    random: RandomCityModel | None = None


#: the keys of ``airframe`` and of a vehicle's own ``vehicles[].airframe``
_AIRFRAME_KEYS: dict[str, Any] = {
    "speed_min_m_s": PositiveReal,
    "speed_max_m_s": PositiveReal,
    "turn_radius_min_m": PositiveReal,
    "altitude_m": PositiveReal,
    "altitude_min_m": NonNegReal,
}
_ALTITUDE_MIN_DEFAULT_M = next(f.default for f in dataclasses.fields(Airframe) if f.name == "altitude_min_m")


def _airframe(written: dict[str, Any]) -> Airframe:
    """``airframe:``; ``altitude_min_m`` left out is its default, or ``altitude_m`` when that is lower."""
    if "altitude_min_m" not in written:
        written = {**written, "altitude_min_m": min(_ALTITUDE_MIN_DEFAULT_M, written["altitude_m"])}
    a = Airframe(**written)
    if a.altitude_min_m > a.altitude_m:
        raise _CrossFieldError("airframe.altitude_min_m", f"{a.altitude_min_m:g} is above airframe.altitude_m ({a.altitude_m:g})")
    return a


_Airframe = _section(
    "AirframeKeys",
    {k: t if k == "altitude_min_m" else Required[t] for k, t in _AIRFRAME_KEYS.items()},
    _airframe,
)
#: ``vehicles[].airframe``: any of the keys, each overriding the scenario's (checked in :func:`_vehicle_airframes`)
_VehicleAirframe = _section("VehicleAirframeKeys", dict(_AIRFRAME_KEYS), dict)


def _gimbal_limits(g: Gimbal) -> Gimbal:
    """Cross-field checks of ``camera.gimbal``, each naming its key."""
    if g.pitch_max_deg <= g.pitch_min_deg:
        raise _CrossFieldError(
            "camera.gimbal.pitch_max_deg", f"{g.pitch_max_deg:g} must exceed camera.gimbal.pitch_min_deg ({g.pitch_min_deg:g})"
        )
    if (g.yaw_min_deg is None) != (g.yaw_max_deg is None):
        given, missing = ("yaw_min_deg", "yaw_max_deg") if g.yaw_max_deg is None else ("yaw_max_deg", "yaw_min_deg")
        raise _CrossFieldError(
            f"camera.gimbal.{missing}", f"is not set while camera.gimbal.{given} is: give both yaw limits, or neither (null: unlimited yaw)"
        )
    if g.yaw_limited and g.yaw_max_deg <= g.yaw_min_deg:  # type: ignore[operator]
        raise _CrossFieldError(
            "camera.gimbal.yaw_max_deg", f"{g.yaw_max_deg:g} must exceed camera.gimbal.yaw_min_deg ({g.yaw_min_deg:g})"
        )
    return g


_Angle90 = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=-90, le=90)]
_Angle180 = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=-180, le=180)]
_Gimbal = Annotated[
    _settings(
        Gimbal,
        model=Literal["slew", "ideal"],
        pitch_min_deg=_Angle90,
        pitch_max_deg=_Angle90,
        yaw_min_deg=_Angle180 | None,
        yaw_max_deg=_Angle180 | None,
        slew_rate_deg_s=PositiveReal,
        command_rate_hz=Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0, le=100)],
    ),
    AfterValidator(_gimbal_limits),
]
_Camera = _settings(
    Camera,
    fov_deg=Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0, le=180)],
    range_max_m=PositiveReal,
    boresight=Literal["centroid", "max_coverage"],
    gimbal=_Gimbal,
    search_weight=NonNegReal,
    search_spacing_m=Annotated[float, Field(strict=True, allow_inf_nan=False, ge=5, le=1000)],
    aim_candidates=Annotated[int, Field(strict=True, ge=1, le=100_000)],
)


class VehicleModel(_Section):
    id: Int
    sysid: Annotated[int, Field(strict=True, ge=1, le=255)]
    position_m: Point2
    heading_deg: Real = 0.0
    speed_m_s: PositiveReal
    alt_m: PositiveReal | None = None
    autopilot: Literal["ardupilot", "px4"] | None = None
    airframe: _VehicleAirframe | None = None

    @field_validator("heading_deg")
    @classmethod
    def _compass(cls, v: float) -> float:
        if not 0.0 <= v <= 360.0:  # 360 is north, as pilots say it
            raise ValueError(f"{v:g} is outside [0, 360] (compass degrees clockwise from north)")
        return v


class TargetModel(_Section):
    id: Int
    position_m: Point2
    velocity_m_s: Point2 = (0.0, 0.0)


class RandomTargetsModel(_Section):
    count: Annotated[int, Field(strict=True, ge=0, le=1_000_000)]
    seed: Seed = 0
    speed_max_m_s: NonNegReal = 20.0
    margin_m: Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0, le=100_000)] = 0.0  # beyond: no area


_Grouping = _settings(
    GroupingSettings,
    refine=StrictBool,
    tolerance=PositiveReal,
    refined_tolerance=PositiveReal,
    max_iterations=Annotated[int, Field(strict=True, ge=1)],
    dense_max=Annotated[int, Field(strict=True, ge=0)],
)
_Loiter = _settings(
    LoiterSettings,
    samples=Annotated[int, Field(strict=True, ge=3, le=3600)],
    method=Literal["optimised", "paper"],
    flight_margin_m=NonNegReal | None,
    direction=Literal["ccw", "cw"],
    report_paper=StrictBool | None,
    local_targets=Annotated[int, Field(strict=True, ge=1)],
    layout=Literal["auto", "groups", "shared"],
    shared_radius_max_m=PositiveReal,
    shared_radius_step_m=PositiveReal,
    shared_center_step_m=PositiveReal,
    shared_hysteresis=Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0, le=1)],
    shared_ground_weight=Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0, le=1)],
    phase_keeping=StrictBool,
    phase_gain_1_s=NonNegReal,
    phase_deadband_deg=Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0, le=180)],
)


def _odd(v: int) -> int:
    if v % 2 == 0:
        raise ValueError(f"{v} must be odd (straight, plus pairs of left and right turns)")
    return v


_Tree = _section(  # planner.transition.tree: TransitionSettings' tree_* fields
    "TreeKeys",
    {
        "branches": Annotated[int, Field(strict=True, ge=3, le=9), AfterValidator(_odd)],
        "step_s": PositiveReal,
        "horizon": Annotated[int, Field(strict=True, ge=1, le=12)],
        "alpha": NonNegReal,
        "cost": Literal["min_node", "path_sum"],
        "tolerance": PositiveReal,
        "max_time_s": PositiveReal,
    },
    dict,
)
_Transition = _settings(
    TransitionSettings,
    method=Literal["dubins", "tree"],
    speed_m_s=PositiveReal | None,
    sample_period_s=PositiveReal,
    on_circle_tolerance_m=NonNegReal,
    on_circle_tolerance_deg=NonNegReal,
    tree=_Tree,
    renamed={
        "on_circle_tolerance_deg": lambda deg: {"on_circle_tolerance_rad": math.radians(deg)},
        "tree": lambda tree: {f"tree_{k}": v for k, v in tree.items()},
    },
)
_Assignment = _settings(
    AssignmentSettings,
    hysteresis_s=NonNegReal,
    min_overlap=Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0, le=1)],
    phase_tolerance_deg=NonNegReal,
    renamed={"phase_tolerance_deg": lambda deg: {"phase_tolerance_rad": math.radians(deg)}},
)
_Landing = _settings(Landing, position_m=Point2, approach_m=Point2, approach_alt_m=PositiveReal)
_Separation = _settings(
    SeparationSettings,
    horizontal_m=NonNegReal,
    vertical_m=NonNegReal,
    layers=StrictBool,
    climb_rate_m_s=PositiveReal,
    sample_period_s=PositiveReal,
    live_horizon_s=PositiveReal,
    altitude_tolerance_m=NonNegReal,
    share_layers=StrictBool,
    share_circle=StrictBool,
    share_layer_margin_m=NonNegReal,
)


@dataclass(frozen=True, slots=True, kw_only=True)
class _Missions:
    """``planner.missions``: the default mission flavour, the builder's settings and PX4's landing."""

    flavour: Literal["ardupilot", "px4"] = "ardupilot"
    settings: MissionSettings = field(default_factory=MissionSettings)
    landing: Landing = field(default_factory=Landing)


def _missions(written: dict[str, Any]) -> _Missions:
    rest = {k: v for k, v in written.items() if k not in ("flavour", "landing")}
    return _Missions(**{k: written[k] for k in ("flavour", "landing") if k in written}, settings=MissionSettings(**rest))


_MissionsSection = _section(
    "MissionsKeys",
    {
        "flavour": Literal["ardupilot", "px4"],
        "l1_period_s": PositiveReal,
        "l1_damping": PositiveReal,
        "acceptance_radius_m": NonNegReal,
        "landing": _Landing,
    },
    _missions,
)


class GeofenceModel(_Section):
    polygon_m: list[Point2] | None = None
    grow_m: NonNegReal | None = None
    alt_min_m: NonNegReal | None = None
    alt_max_m: PositiveReal | None = None
    margin_m: NonNegReal = 20.0
    action: Literal["clip", "refuse"] = "clip"


_WIND_MAX_M_S = 60.0


def _wind_vector(v: tuple[float, float]) -> tuple[float, float]:
    """``planner.wind_m_s``: [east, north] m/s, the velocity of the air mass (where it blows TO)."""
    speed = math.hypot(v[0], v[1])
    if speed > _WIND_MAX_M_S:
        raise ValueError(
            f"wind of {speed:.1f} m/s is more than {_WIND_MAX_M_S:g} m/s: give [east, north] in m/s, "
            "the velocity of the air mass (the direction it blows to), not a heading"
        )
    return (float(v[0]), float(v[1]))


class PlannerModel(_Section):
    groups: Annotated[int, Field(strict=True, ge=1)]
    regroup_period_s: PositiveReal = 60.0
    seed: Seed = 0
    preset: Literal["default", "paper"] = "default"
    line_of_sight: Literal["auto", "embree", "numpy", "trimesh"] = "auto"
    grouping: _Grouping = GroupingSettings()
    loiter: _Loiter = LoiterSettings()
    transition: _Transition = TransitionSettings()
    assignment: _Assignment = AssignmentSettings()
    missions: _MissionsSection = _Missions()
    geofence: GeofenceModel = GeofenceModel()
    separation: _Separation = SeparationSettings()
    clearance_m: NonNegReal = 30.0
    clearance_lateral_m: NonNegReal = 30.0
    wind_m_s: Annotated[Point2, AfterValidator(_wind_vector)] = (0.0, 0.0)
    threads: Annotated[int, Field(strict=True, ge=1, le=64)] = 2


class LinkModel(_Section):
    sysid: Annotated[int, Field(strict=True, ge=1, le=255)] = 255
    heartbeat_timeout_s: PositiveReal = 5.0
    position_timeout_s: PositiveReal = 3.0
    signing_key: str | None = None
    require_signing: StrictBool = False


def _networks(v: tuple[str, ...] | None) -> tuple[str, ...] | None:
    for entry in v or ():
        try:
            ipaddress.ip_network(entry, strict=False)
        except ValueError:
            raise ValueError(f"{entry!r} is not an IP address or network") from None
    return v


def _tile_url(v: str) -> str:
    if not v.startswith(("http://", "https://")) or not all(k in v for k in ("{z}", "{x}", "{y}")):
        raise ValueError(f"{v!r} is not a tile URL template (http:// or https://, with {{z}}, {{x}} and {{y}})")
    return v


_Probability = Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0, lt=1)]


_Tracker = _settings(
    TrackerSettings,
    gate_probability=_Probability,
    detection_probability=_Probability,
    clutter_per_km2=NonNegReal,
    confirm_m=Annotated[int, Field(strict=True, ge=1, le=50)],
    confirm_n=Annotated[int, Field(strict=True, ge=1, le=50)],
    confirm_score=Real,
    coast_s=NonNegReal,
    coast_predict_s=Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0)] | None,
    process_noise_m2_s3=PositiveReal,
    maneuver_noise_m2_s3=NonNegReal,
    stop_probability=Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0, lt=1)],
    stitch_noise_m2_s3=NonNegReal,
    initial_speed_sigma_m_s=PositiveReal,
    range_rate=Literal["update", "gate", "ignore"],
    feed_position_sigma_m=PositiveReal,
    feed_velocity_sigma_m_s=PositiveReal,
)
_Tracks = _settings(
    TrackSettings,
    timeout_s=PositiveReal,
    gate_m=PositiveReal,
    allow=Annotated[tuple[str, ...] | None, AfterValidator(_networks)],
    max_datagram_bytes=Annotated[int, Field(strict=True, ge=64, le=65_507)],
    rate_limit_lines_s=PositiveReal,
    tracker=_Tracker,
)
_Daemon = _settings(
    DaemonSettings,
    verify_uploads=StrictBool,
    replan_track_change=NonNegReal,
    replan_on_loss=StrictBool,
    circle_tolerance_m=NonNegReal,
    upload_timeout_s=PositiveReal,
    upload_retries=Annotated[int, Field(strict=True, ge=0, le=50)],
    upload_attempts=Annotated[int, Field(strict=True, ge=1, le=50)],
    take_over=StrictBool,
    radius_correction=StrictBool,
    point_cameras=StrictBool,
    mission_record=Annotated[str, Field(strict=True, min_length=1)] | None,
)
_Web = _settings(
    WebSettings,
    tile_url=Annotated[str, Field(strict=True, min_length=1), AfterValidator(_tile_url)] | None,
)
_Sitl = Annotated[SitlModel, AfterValidator(settings_from_model)]

# planner.preset: paper selects the paper's methods for every one of these keys not written out
_PAPER_PRESET: dict[tuple[str, ...], object] = {
    ("planner", "grouping", "refine"): False,
    ("planner", "loiter", "method"): "paper",
    ("planner", "loiter", "layout"): "groups",
    ("planner", "transition", "method"): "tree",
    ("camera", "boresight"): "centroid",  # each camera stares at its group's centroid
}


class ConfigModel(_Section):
    """The whole config file, as validated by pydantic: the settings sections come out as their dataclasses."""

    name: str = "unnamed"
    origin: _Origin
    area: _Area
    city: CityModel = CityModel()
    airframe: _Airframe
    camera: _Camera
    vehicles: list[VehicleModel] = []
    targets: list[TargetModel] = []
    targets_random: RandomTargetsModel | None = None
    planner: PlannerModel
    sitl: _Sitl = SitlSettings()
    link: LinkModel = LinkModel()
    tracks: _Tracks = TrackSettings()
    daemon: _Daemon = DaemonSettings()
    web: _Web = WebSettings()

    @model_validator(mode="before")
    @classmethod
    def _paper_preset(cls, data: Any) -> Any:
        """Write the paper's value of every preset key left out (into the sections that are mappings)."""
        planner = data.get("planner") if isinstance(data, Mapping) else None
        if not (isinstance(planner, Mapping) and planner.get("preset") == "paper"):
            return data
        data = dict(data)
        for path, value in _PAPER_PRESET.items():
            node = data
            for depth, key in enumerate(path[:-1]):
                child = node.get(key, {} if depth else None)  # a missing top-level section stays missing
                if not isinstance(child, Mapping):
                    break
                node[key] = child = dict(child)
                node = child
            else:
                node.setdefault(path[-1], value)
        return data

    @model_validator(mode="after")
    def _envelope(self) -> ConfigModel:
        a = self.airframe
        if a.speed_max_m_s < a.speed_min_m_s:
            raise _CrossFieldError(
                "airframe.speed_max_m_s",
                f"{a.speed_max_m_s:g} is below airframe.speed_min_m_s ({a.speed_min_m_s:g})",
            )
        return self


class _CrossFieldError(ValueError):
    def __init__(self, path: str, message: str):
        super().__init__(message)
        self.path = path


# --------------------------------------------------------------------------- loading


def load_scenario(path: str | Path, *, require_vehicles: bool = False) -> Scenario:
    """The planning problem of a config file: :func:`load_config`'s ``scenario``.

    Same parameters, same errors as :func:`load_config`.
    """
    return load_config(path, require_vehicles=require_vehicles).scenario


def load_config(path: str | Path, *, require_vehicles: bool = False, paper_mode: bool = False) -> Config:
    """Read, validate and build a config file: its scenario and its runtime configuration.

    Parameters
    ----------
    path : str or Path
        The YAML file; relative paths inside it (``city.geojson``, ``city.mesh``)
        are resolved against its folder.
    require_vehicles : bool
        An empty ``vehicles`` list is a problem (the simulators: no aircraft to
        fly); a plan without vehicles is a legitimate preview.
    paper_mode : bool
        Load it as paper mode (:func:`paper_mode_mapping`): ``planner.preset:
        paper`` with every key the preset sets taken out of the file, so each
        takes the paper's value (``gcs-planner montecarlo --sweep``).

    Returns
    -------
    Config
        ``scenario``: the planning problem (targets inside buildings are
        dropped, with a warning in ``Scenario.warnings``); ``runtime``: the
        ``link``, ``tracks``, ``daemon`` and ``sitl`` sections.

    Raises
    ------
    ConfigError
        Every problem, one per line, as ``FILE: key.path: problem``.
    """
    source = str(path)
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(source, [ConfigProblem(path="", message="no such file")]) from None
    except IsADirectoryError:
        raise ConfigError(source, [ConfigProblem(path="", message="is a directory, not a config file")]) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(source, [ConfigProblem(path="", message=f"cannot be read: {exc}")]) from None
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
        data = yaml.safe_load(text)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else None
        what = exc.problem or "invalid YAML"
        raise ConfigError(source, [ConfigProblem(path="", message=f"YAML syntax error: {what}", line=line)]) from None
    except yaml.YAMLError as exc:
        raise ConfigError(source, [ConfigProblem(path="", message=f"YAML error: {exc}")]) from None
    lines = _key_lines(node)
    if paper_mode and isinstance(data, Mapping):
        data = paper_mode_mapping(data)
    return config_from_mapping(data, source=source, base_dir=p.parent, lines=lines, require_vehicles=require_vehicles)


def paper_mode_mapping(data: Mapping[str, Any]) -> dict[str, Any]:
    """A parsed config document in paper mode: ``planner.preset: paper`` and every preset key written out dropped.

    README's paper-mode comparison: ``configs/paper.yaml`` with ``planner.preset: paper`` and ``grouping: {}``
    (its ``refine: true`` dropped); every other preset key (``planner.loiter.method``, ``layout``,
    ``planner.transition.method``, ``camera.boresight``) is dropped the same way when a config writes it.
    """
    out = dict(data)
    planner = out.get("planner")
    if isinstance(planner, Mapping):
        out["planner"] = {**planner, "preset": "paper"}
    for path in _PAPER_PRESET:
        node: Any = out
        for key in path[:-1]:
            child = node.get(key) if isinstance(node, Mapping) else None
            if not isinstance(child, Mapping):
                break
            node[key] = dict(child)
            node = node[key]
        else:
            if isinstance(node, dict):
                node.pop(path[-1], None)
    return out


def scenario_from_mapping(
    data: Any,
    *,
    source: str = "<config>",
    base_dir: Path | None = None,
    lines: Mapping[tuple[str | int, ...], int] | None = None,
    require_vehicles: bool = False,
) -> Scenario:
    """The planning problem of an already-parsed config document: :func:`config_from_mapping`'s ``scenario``."""
    return config_from_mapping(data, source=source, base_dir=base_dir, lines=lines, require_vehicles=require_vehicles).scenario


def config_from_mapping(
    data: Any,
    *,
    source: str = "<config>",
    base_dir: Path | None = None,
    lines: Mapping[tuple[str | int, ...], int] | None = None,
    require_vehicles: bool = False,
) -> Config:
    """Validate an already-parsed config document and build its scenario and runtime configuration.

    Parameters
    ----------
    data : Any
        What the YAML document parsed to (a mapping for a valid config).
    source : str
        Name used in messages.
    base_dir : Path, optional
        Folder that relative file paths in the config are resolved against.
    lines : mapping of key path to line number, optional
    require_vehicles : bool
        As for :func:`load_scenario`.

    Raises
    ------
    ConfigError
    """
    lines = lines or {}
    if not isinstance(data, Mapping):
        kind = "empty" if data is None else f"a {type(data).__name__}"
        raise ConfigError(source, [ConfigProblem(path="", message=f"must be a mapping of keys (got {kind})")])
    try:
        cfg = ConfigModel.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(source, _problems_from_pydantic(exc, data, lines)) from None
    problems: list[ConfigProblem] = []
    warnings: list[str] = []
    _check_consistency(cfg, problems, lines)
    if require_vehicles and not cfg.vehicles:
        problems.append(ConfigProblem(path="vehicles", message="no aircraft to simulate: add at least one entry under vehicles",
                                      line=_line_of(lines, ("vehicles",)) if ("vehicles",) in lines else None))
    if problems:
        raise ConfigError(source, problems)
    config = _build(cfg, base_dir or Path("."), problems, warnings, lines)
    if problems:
        raise ConfigError(source, problems)
    assert config is not None
    return config


def _key_lines(node: yaml.Node | None) -> dict[tuple[str | int, ...], int]:
    """Map every key path in a composed YAML document to its 1-based line."""
    out: dict[tuple[str | int, ...], int] = {}

    def walk(n: yaml.Node, path: tuple[str | int, ...]) -> None:
        out.setdefault(path, n.start_mark.line + 1)
        if isinstance(n, yaml.MappingNode):
            for k, v in n.value:
                key = k.value if isinstance(k, yaml.ScalarNode) else str(k.value)
                out[(*path, key)] = k.start_mark.line + 1
                walk(v, (*path, key))
        elif isinstance(n, yaml.SequenceNode):
            for i, v in enumerate(n.value):
                walk(v, (*path, i))

    if node is not None:
        walk(node, ())
    return out


def _fmt_path(loc: tuple[str | int, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out


def _line_of(lines: Mapping[tuple[str | int, ...], int], loc: tuple[str | int, ...]) -> int | None:
    for cut in range(len(loc), -1, -1):
        if loc[:cut] in lines:
            return lines[loc[:cut]]
    return None


def _known_keys(loc: tuple[str | int, ...]) -> list[str]:
    """The keys the schema knows in the mapping at ``loc`` (a model's fields or a section's keys)."""
    node: Any = ConfigModel
    for part in loc:
        if isinstance(part, int):
            continue
        node = _inner_schema(_schema_keys(node).get(part))
        if node is None:
            return []
    return sorted(_schema_keys(node))


def _schema_keys(node: Any) -> dict[str, Any]:
    """Key -> annotation of a pydantic model or a section's ``TypedDict``."""
    if isinstance(node, type) and issubclass(node, BaseModel):
        return {k: f.annotation for k, f in node.model_fields.items()}
    return dict(node.__annotations__) if is_typeddict(node) else {}


def _inner_schema(annotation: Any) -> Any:
    """The model or ``TypedDict`` inside an annotation (``list[...]``, ``... | None``, ``Annotated``, ``Required``)."""
    if (isinstance(annotation, type) and issubclass(annotation, BaseModel)) or is_typeddict(annotation):
        return annotation
    for arg in getattr(annotation, "__args__", ()) or ():
        found = _inner_schema(arg)
        if found is not None:
            return found
    return None


#: a run of hex digits as long as a signing key's half or more: never echoed in a message
_KEY_LIKE = re.compile(r"[0-9A-Fa-f]{32,}")


def _describe(value: Any) -> str:
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    text = json.dumps(value, default=str) if not isinstance(value, str) else repr(value)
    text = _KEY_LIKE.sub("<hex not shown>", text)  # a signing key in the wrong place or of the wrong type
    return text if len(text) <= 60 else text[:57] + "..."


_TYPE_WORDS = {
    "float_type": "a number",
    "float_parsing": "a number",
    "int_type": "a whole number",
    "int_parsing": "a whole number",
    "int_from_float": "a whole number",
    "bool_type": "true or false",
    "string_type": "a string",
    "list_type": "a list",
    "tuple_type": "a list",
    "dict_type": "a mapping of keys",
    "model_type": "a mapping of keys",
    "model_attributes_type": "a mapping of keys",
}


def _problems_from_pydantic(
    exc: ValidationError, data: Any, lines: Mapping[tuple[str | int, ...], int]
) -> list[ConfigProblem]:
    problems: list[ConfigProblem] = []
    seen: set[tuple[str, str]] = set()
    for err in exc.errors(include_url=False):
        loc = tuple(p for p in err["loc"] if not (isinstance(p, str) and p.startswith(("function-", "union["))))
        etype = err["type"]
        value = err.get("input")
        ctx = err.get("ctx") or {}
        if etype == "extra_forbidden":
            known = _known_keys(loc[:-1])
            hint = difflib.get_close_matches(str(loc[-1]), known, n=1)
            msg = "unknown key" + (f" (did you mean {hint[0]}?)" if hint else f" (known keys: {', '.join(known)})")
        elif etype == "missing":
            msg = "required key is missing"
        elif etype == "finite_number":
            msg = f"must be a finite number, got {_describe(value)}"
        elif etype in _TYPE_WORDS:
            msg = f"must be {_TYPE_WORDS[etype]}, got {_describe(value)}"
        elif etype in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
            words = {
                "greater_than": f"above {ctx.get('gt')}",
                "greater_than_equal": f"at least {ctx.get('ge')}",
                "less_than": f"below {ctx.get('lt')}",
                "less_than_equal": f"at most {ctx.get('le')}",
            }
            msg = f"{_describe(value)} must be {words[etype]}"
        elif etype in ("too_short", "too_long"):
            n = len(value) if hasattr(value, "__len__") else "?"
            want = ctx.get("min_length") if etype == "too_short" else ctx.get("max_length")
            msg = f"has {n} items, expected {'at least' if etype == 'too_short' else 'at most'} {want}"
        elif etype == "value_error":
            cause = ctx.get("error")
            if isinstance(cause, _CrossFieldError):
                loc = tuple(cause.path.split("."))
                msg = str(cause)
            else:
                msg = str(cause) if cause is not None else err["msg"]
        else:
            msg = err["msg"][0].lower() + err["msg"][1:]
        key = (_fmt_path(loc), msg)
        if key in seen:
            continue
        seen.add(key)
        # a missing key has no line of its own: point at its parent mapping, unless that is the whole file
        line = _line_of(lines, loc[:-1]) if etype == "missing" and len(loc) > 1 else None if etype == "missing" else _line_of(lines, loc)
        problems.append(ConfigProblem(path=_fmt_path(loc), message=msg, line=line))
    return problems


def _check_consistency(
    cfg: ConfigModel, problems: list[ConfigProblem], lines: Mapping[tuple[str | int, ...], int]
) -> None:
    def add(loc: tuple[str | int, ...], msg: str) -> None:
        problems.append(ConfigProblem(path=_fmt_path(loc), message=msg, line=_line_of(lines, loc)))

    a = cfg.airframe
    for label, items, attr in (("vehicles", cfg.vehicles, "id"), ("vehicles", cfg.vehicles, "sysid"), ("targets", cfg.targets, "id")):
        first: dict[int, int] = {}
        for i, item in enumerate(items):
            value = getattr(item, attr)
            if value in first:
                add((label, i, attr), f"duplicate {attr} {value} (also {label}[{first[value]}].{attr})")
            else:
                first[value] = i
    for i, v in enumerate(cfg.vehicles):
        own, own_problems = _vehicle_airframe(a, v.airframe, i)
        for loc, msg in own_problems:
            add(loc, msg)
        if own_problems:
            continue
        env = own or a

        def key(name: str, i: int = i, v: VehicleModel = v) -> str:
            return f"vehicles[{i}].airframe.{name}" if v.airframe and name in v.airframe else f"airframe.{name}"

        if v.speed_m_s > env.speed_max_m_s:
            add(("vehicles", i, "speed_m_s"), f"{v.speed_m_s:g} is above {key('speed_max_m_s')} ({env.speed_max_m_s:g})")
        elif v.speed_m_s < env.speed_min_m_s:
            add(("vehicles", i, "speed_m_s"), f"{v.speed_m_s:g} is below {key('speed_min_m_s')} ({env.speed_min_m_s:g})")


def _vehicle_airframe(
    base: Airframe, written: Mapping[str, float] | None, index: int
) -> tuple[Airframe | None, list[tuple[tuple[str | int, ...], str]]]:
    """``vehicles[index].airframe``: the scenario's ``base`` with the keys written replaced, and its problems.

    Returns
    -------
    airframe : Airframe or None
        None when the vehicle writes no airframe key (it flies the scenario's).
    problems : list of (key path, message)
        An envelope upside down (a minimum above its maximum), each naming the
        key written and the one it contradicts.
    """
    if not written:
        return None, []
    own = dataclasses.replace(base, **written)
    here = ("vehicles", index, "airframe")

    def name(k: str) -> str:
        return f"vehicles[{index}].airframe.{k}" if k in written else f"airframe.{k}"

    problems: list[tuple[tuple[str | int, ...], str]] = []
    for lo, hi in (("speed_min_m_s", "speed_max_m_s"), ("altitude_min_m", "altitude_m")):
        lo_v, hi_v = getattr(own, lo), getattr(own, hi)
        if lo_v <= hi_v:
            continue
        if hi in written:
            hint = "" if lo in written else f": write vehicles[{index}].airframe.{lo} as well"
            problems.append(((*here, hi), f"{hi_v:g} is below {name(lo)} ({lo_v:g}){hint}"))
        else:
            problems.append(((*here, lo), f"{lo_v:g} is above {name(hi)} ({hi_v:g})"))
    return own, problems


def _build(
    cfg: ConfigModel,
    base_dir: Path,
    problems: list[ConfigProblem],
    warnings: list[str],
    lines: Mapping[tuple[str | int, ...], int],
) -> Config | None:
    def add(loc: tuple[str | int, ...], msg: str) -> None:
        problems.append(ConfigProblem(path=_fmt_path(loc), message=msg, line=_line_of(lines, loc)))

    origin, area = cfg.origin, cfg.area
    buildings: list[Building] = [
        Building(footprint_m=np.array(b.footprint_m), height_m=b.height_m, name=f"city.buildings[{i}]")
        for i, b in enumerate(cfg.city.buildings)
    ]
    if cfg.city.geojson:
        buildings.extend(_geojson_buildings(base_dir / cfg.city.geojson, origin, add, warnings.append))
    mesh = None
    if cfg.city.mesh:
        try:
            mesh = load_mesh_file(base_dir / cfg.city.mesh)
        except InputError as exc:
            add(("city", "mesh"), str(exc))
        else:
            warnings.extend(f"city.mesh: {w}" for w in mesh_problems(mesh))
    if cfg.city.random is not None and cfg.city.random.count:
        r = cfg.city.random
        try:
            buildings.extend(
                random_buildings(
                    area,
                    count=r.count,
                    height_m=r.height_m,
                    size_m=r.size_m,
                    street_m=r.street_m,
                    rng=np.random.default_rng(r.seed),
                )
            )
        except InputError as exc:
            add(("city", "random", "count"), str(exc))
    if problems:
        return None

    own_airframes = [_vehicle_airframe(cfg.airframe, v.airframe, i)[0] for i, v in enumerate(cfg.vehicles)]
    alt = cfg.airframe.altitude_m
    alt_lowest = min([alt, *(o.altitude_m for o in own_airframes if o is not None)])  # a mixed fleet: its lowest flies lowest
    tall = [b.name for b in buildings if b.height_m >= alt_lowest]
    if tall:
        shown = ", ".join(tall[:5]) + (f" and {len(tall) - 5} more" if len(tall) > 5 else "")
        warnings.append(f"{len(tall)} building(s) reach the flight altitude of {alt_lowest:g} m: {shown}")

    vehicles = tuple(
        VehicleState(
            id=v.id,
            sysid=v.sysid,
            position_m=(v.position_m[0], v.position_m[1]),
            course_rad=float(heading_deg_to_course_rad(v.heading_deg)),
            speed_m_s=v.speed_m_s,
            alt_m=v.alt_m if v.alt_m is not None else (own or cfg.airframe).altitude_m,
            flavour=v.autopilot or cfg.planner.missions.flavour,
            altitude_request_m=v.alt_m,
            airframe=own,
        )
        for v, own in zip(cfg.vehicles, own_airframes, strict=True)
    )
    targets = _targets(cfg, area, buildings, warnings)
    planner = _planner_settings(cfg.planner)
    wind = math.hypot(*cfg.planner.wind_m_s)
    if wind >= cfg.airframe.speed_min_m_s:
        add(("planner", "wind_m_s"), f"a wind of {wind:.1f} m/s is not below airframe.speed_min_m_s "
            f"({cfg.airframe.speed_min_m_s:g} m/s): an aircraft could not hold its circle upwind")
    fence = _geofence(cfg, area, add)
    if problems:
        return None
    signing_key = _signing_key(cfg.link.signing_key, base_dir, add)  # its problem is raised by the caller
    scenario = Scenario(
        name=cfg.name,
        origin=origin,
        area=area,
        buildings=tuple(buildings),
        airframe=cfg.airframe,
        camera=cfg.camera,
        vehicles=vehicles,
        targets=targets,
        planner=planner,
        warnings=tuple(warnings),
        city_mesh=mesh,
        line_of_sight_backend=cfg.planner.line_of_sight,
        geofence=fence,
    )
    runtime = RuntimeConfig(
        sitl=cfg.sitl,
        link=LinkSettings(
            sysid=cfg.link.sysid,
            heartbeat_timeout_s=cfg.link.heartbeat_timeout_s,
            position_timeout_s=cfg.link.position_timeout_s,
            signing_key=signing_key,
            require_signing=cfg.link.require_signing,
        ),
        tracks=cfg.tracks,
        daemon=_daemon_settings(cfg.daemon, base_dir),
        web=cfg.web,
    )
    return Config(scenario=scenario, runtime=runtime)


def _daemon_settings(d: DaemonSettings, base_dir: Path) -> DaemonSettings:
    """``daemon:``, its ``mission_record`` (``~`` expanded) resolved against the config's folder."""
    if d.mission_record is None:
        return d
    path = Path(d.mission_record).expanduser()
    return dataclasses.replace(d, mission_record=str(path if path.is_absolute() else base_dir / path))


def _geofence(cfg: ConfigModel, area: Area, add: Any) -> Geofence | None:
    """``planner.geofence``: a polygon, or the area grown so every circle fits (the default)."""
    g = cfg.planner.geofence
    own = [dict(v.airframe or {}) for v in cfg.vehicles]  # a mixed fleet: the default fence holds every aircraft's
    r = max([cfg.airframe.turn_radius_min_m, *(o["turn_radius_min_m"] for o in own if "turn_radius_min_m" in o)])
    alt = cfg.airframe.altitude_m
    alts = [alt, *(o["altitude_m"] for o in own if "altitude_m" in o)]
    lo = g.alt_min_m if g.alt_min_m is not None else min(30.0, *alts)
    hi = g.alt_max_m if g.alt_max_m is not None else max(120.0, *alts)
    loc = ("planner", "geofence")
    try:
        if g.polygon_m is not None:
            fence = Geofence(polygon_m=np.array(g.polygon_m), alt_min_m=lo, alt_max_m=hi, margin_m=g.margin_m)
        else:
            flight = cfg.planner.loiter.flight_margin_m if cfg.planner.loiter.flight_margin_m is not None else r
            grow = g.grow_m if g.grow_m is not None else flight + r + g.margin_m
            fence = Geofence.from_area(area, grow_m=grow, alt_min_m=lo, alt_max_m=hi, margin_m=g.margin_m)
        fence_shape(fence)  # refuse a bad fence now, with the stage's message
    except InputError as exc:
        add((*loc, "polygon_m" if g.polygon_m is not None else "alt_max_m"), str(exc))
        return None
    if not lo <= alt <= hi:
        add(("airframe", "altitude_m"), f"{alt:g} is outside planner.geofence's altitudes [{lo:g}, {hi:g}]")
    for i, v in enumerate(cfg.vehicles):
        if v.alt_m is not None and not lo <= v.alt_m <= hi:
            add(("vehicles", i, "alt_m"), f"{v.alt_m:g} is outside planner.geofence's altitudes [{lo:g}, {hi:g}]")
        top = own[i].get("altitude_m")
        if top is not None and not lo <= top <= hi:
            add(("vehicles", i, "airframe", "altitude_m"), f"{top:g} is outside planner.geofence's altitudes [{lo:g}, {hi:g}]")
    return fence


def _signing_key(spec: str | None, base_dir: Path, add: Any) -> SigningKeySpec | None:
    """Check the signing key now (64 hex characters or a readable file), keep the spec, redacted."""
    if spec is None:
        return None
    candidate = spec if len(spec) == 64 or Path(spec).is_absolute() else str(base_dir / spec)
    try:
        key = load_key(candidate if Path(candidate).exists() else spec)
    except GcsPlannerError as exc:
        add(("link", "signing_key"), str(exc))
        return None
    return SigningKeySpec(candidate if Path(candidate).exists() else spec, fingerprint=key.fingerprint)


def _planner_settings(p: PlannerModel) -> PlannerSettings:
    """``planner:``'s settings: its sections as validated, and the keys that sit elsewhere in the YAML."""
    return PlannerSettings(
        groups=p.groups,
        regroup_period_s=p.regroup_period_s,
        seed=p.seed,
        grouping=p.grouping,
        loiter=p.loiter,
        transition=p.transition,
        assignment=p.assignment,
        flavour=p.missions.flavour,
        missions=p.missions.settings,
        landing=p.missions.landing,
        fence=FenceSettings(action=p.geofence.action),
        separation=p.separation,
        clearance_m=p.clearance_m,
        clearance_lateral_m=p.clearance_lateral_m,
        wind_m_s=p.wind_m_s,
        threads=p.threads,
    )


def _targets(cfg: ConfigModel, area: Area, buildings: list[Building], warnings: list[str]) -> Tracks:
    ids = [t.id for t in cfg.targets]
    pos = [t.position_m for t in cfg.targets]
    vel = [t.velocity_m_s for t in cfg.targets]
    tracks = Tracks(ids=np.array(ids, dtype=np.int64), positions_m=np.array(pos).reshape(-1, 2), velocities_m_s=np.array(vel).reshape(-1, 2))
    inside = buildings_containing(buildings, tracks.positions_m)
    bad = inside >= 0
    if bad.any():
        shown = ", ".join(f"{int(t)} ({buildings[int(b)].name})" for t, b in zip(tracks.ids[bad][:5], inside[bad][:5], strict=True))
        more = f" and {int(bad.sum()) - 5} more" if bad.sum() > 5 else ""
        warnings.append(f"dropped {int(bad.sum())} target(s) inside buildings: {shown}{more}")
        tracks = tracks.subset(~bad)
    r = cfg.targets_random
    if r is None or r.count == 0:
        return tracks
    rng = np.random.default_rng(r.seed)
    p = sample_free_ground(buildings, area.grown(r.margin_m), r.count, rng=rng)
    speed = rng.uniform(0.0, r.speed_max_m_s, r.count)
    heading = rng.uniform(-np.pi, np.pi, r.count)
    v = np.stack([speed * np.cos(heading), speed * np.sin(heading)], axis=1)
    start = int(tracks.ids.max()) + 1 if len(tracks) else 1
    return Tracks(
        ids=np.concatenate([tracks.ids, np.arange(start, start + r.count)]),
        positions_m=np.vstack([tracks.positions_m, p]),
        velocities_m_s=np.vstack([tracks.velocities_m_s, v]),
    )


def _geojson_buildings(path: Path, origin: Origin, add: Any, warn: Any) -> list[Building]:
    """Buildings of a GeoJSON FeatureCollection (lon/lat through the origin).

    A feature is a building when its ``kind`` property is ``"building"`` or
    absent (third-party GeoJSON); the other layers of ``gcs-planner plan
    --geojson`` (``kind`` target, centroid, circle, ...) are skipped and counted
    in one INFO line.  A building is a Polygon or MultiPolygon (read with
    :func:`shapely.geometry.shape`) with a positive ``height`` property in
    metres (``height_m`` when there is no ``height``).  Holes are kept: a
    polygon with holes (a courtyard) becomes hole-free pieces, cut through each
    hole, that cover the same ground.  Features that are not polygons (points
    of interest, roads) are skipped with one warning; a polygon with an
    unusable height or geometry is an error.
    """
    loc: tuple[str | int, ...] = ("city", "geojson")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        add(loc, f"no such file: {path}")
        return []
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        add(loc, f"{path}: not readable GeoJSON ({exc})")
        return []
    features = doc.get("features") if isinstance(doc, dict) else None
    if not isinstance(features, list):
        add(loc, f"{path}: expected a FeatureCollection with a 'features' list")
        return []
    out: list[Building] = []
    skipped: list[str] = []
    not_polygons = 0
    other_kinds: dict[str, int] = {}
    for i, feat in enumerate(features):
        where = f"features[{i}]"
        geom = feat.get("geometry") if isinstance(feat, dict) else None
        props = feat.get("properties") if isinstance(feat, dict) else None
        props = props if isinstance(props, dict) else {}
        kind = props.get("kind")
        if kind is not None and kind != "building":
            name = kind if isinstance(kind, str) else _describe(kind)
            other_kinds[name] = other_kinds.get(name, 0) + 1
            continue
        if not isinstance(geom, dict) or geom.get("type") not in ("Polygon", "MultiPolygon"):
            not_polygons += 1
            continue
        height = props.get("height", props.get("height_m"))
        if isinstance(height, bool) or not isinstance(height, (int, float)) or not math.isfinite(height) or height <= 0:
            skipped.append(f"{where}: properties.height must be a positive number, got {_describe(height)}")
            continue
        try:
            shp = shapely.geometry.shape(geom)
            if not np.isfinite(shapely.get_coordinates(shp)).all():
                raise ValueError("non-finite coordinates")
        except (TypeError, ValueError, IndexError, KeyError, AttributeError, shapely.errors.ShapelyError) as exc:
            skipped.append(f"{where}: unusable coordinates ({exc})")
            continue
        polys = list(shp.geoms) if isinstance(shp, shapely.geometry.MultiPolygon) else [shp]
        for j, poly in enumerate(polys):
            name = f"geojson {where}" + (f"[{j}]" if len(polys) > 1 else "")
            if poly.is_empty:
                skipped.append(f"{name.removeprefix('geojson ')}: empty polygon")
                continue
            enu = shapely.transform(poly, lambda lonlat: _lonlat_to_enu(lonlat, origin))
            if enu.interiors and not enu.is_valid:  # a hole outside, or a crossed shell: cutting would hide it
                why = re.fullmatch(r"(.*)\[(\S+) (\S+)\]", shapely.is_valid_reason(enu))
                at = f"{why[1]} at ENU ({float(why[2]):.1f}, {float(why[3]):.1f}) m" if why else shapely.is_valid_reason(enu)
                skipped.append(f"{name.removeprefix('geojson ')}: not a valid polygon with holes ({at})")
                continue
            pieces = _hole_free(enu)
            for k, piece in enumerate(pieces):
                fp = np.asarray(piece.exterior.coords, dtype=float)[:, :2]
                if len(fp) > 1 and np.allclose(fp[0], fp[-1]):
                    fp = fp[:-1]
                problem = footprint_problem(fp)
                if problem:
                    skipped.append(f"{name.removeprefix('geojson ')}: footprint {problem}")
                    continue
                part = f" part {k + 1}/{len(pieces)}" if len(pieces) > 1 else ""
                out.append(Building(footprint_m=fp, height_m=float(height), name=name + part))
    if other_kinds:
        counts = ", ".join(f"{n} {k}" for k, n in sorted(other_kinds.items()))
        _log.info("%s: skipped %d feature(s) that are not buildings (kind: %s)", path, sum(other_kinds.values()), counts)
    if not_polygons:
        warn(f"{path}: skipped {not_polygons} feature(s) that are not a Polygon or MultiPolygon")
    if skipped:
        add(loc, f"{path}: " + "; ".join(skipped[:5]) + (f"; and {len(skipped) - 5} more" if len(skipped) > 5 else ""))
    elif not out:
        add(loc, f"{path}: no usable Polygon or MultiPolygon feature")
    return out


def _lonlat_to_enu(lonlat: np.ndarray, origin: Origin) -> np.ndarray:
    """(n, 2) ``[lon, lat]`` degrees to (n, 2) ENU m about the origin."""
    e, n, _ = geodetic_to_enu(
        lonlat[:, 1], lonlat[:, 0], np.zeros(len(lonlat)), lat0_deg=origin.lat_deg, lon0_deg=origin.lon_deg, alt0_m=origin.alt_m
    )
    return np.column_stack([e, n])


def _hole_free(poly: shapely.geometry.Polygon) -> list[shapely.geometry.Polygon]:
    """Hole-free polygons covering ``poly``: cut north-south through a point of each hole in turn."""
    todo, out = [poly], []
    while todo:
        p = todo.pop()
        if not p.interiors:
            out.append(p)
            continue
        x = shapely.geometry.Polygon(p.interiors[0]).representative_point().x
        _, y0, _, y1 = p.bounds
        parts = [q for q in shapely.ops.split(p, shapely.geometry.LineString([(x, y0 - 1.0), (x, y1 + 1.0)])).geoms
                 if isinstance(q, shapely.geometry.Polygon) and not q.is_empty]
        if len(parts) < 2:  # a cut that did not divide it (cannot happen through a hole's interior point)
            out.append(shapely.geometry.Polygon(p.exterior))
            continue
        todo.extend(parts)
    return sorted(out, key=lambda q: (q.bounds[0], q.bounds[1]))
