"""The whole simulation: aircraft, their MAVLink endpoints, the city and the GMTI feed.

:class:`Simulation` advances simulated time by a fixed step (``rate_hz``,
at least 50 Hz).  Each step: read every link and dispatch the messages, run
the navigation (``nav_rate_hz``), the guidance and the dynamics, move the
targets (``targets.update_hz``), publish a GMTI scan (``gmti.rate_hz``) and
send what telemetry is due.  Nothing in it reads the wall clock: real time,
speed-up and lock-step are decided by whoever calls :meth:`Simulation.step`
(see :mod:`sitl.clock` and :func:`run`).

Ground truth (:meth:`Simulation.truth`) is for tests and the Monte Carlo,
never for the planner.
"""

from __future__ import annotations

__all__ = ["GroundTruth", "Simulation", "run"]

import logging
import math
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from gcs_planner.errors import SitlError
from gcs_planner.geo import geodetic_to_enu, heading_deg_to_course_rad
from gcs_planner.mavlink.link import Link
from gcs_planner.mavlink.signing import SignatureVerifier, SigningKey, SigningPolicy
from gcs_planner.model import VehicleState
from gcs_planner.scenario import Scenario
from sitl.settings import SitlSettings

from .autopilot import MODE_NAMES, MODES, Autopilot, Kinematics, demands_to_arrays
from .clock import RealTimePacer, SimClock
from .dynamics import G_M_S2, Commands, FleetState, Limits, ground_velocity, step
from .fastgeo import EnuToGeodetic
from .gimbal import GimbalDevice
from .gmti import GmtiSensor, TrackFeed, dwell_records
from .guidance import bank_from_lateral_accel, climb_demand, l1_loiter, l1_waypoint
from .params import ParamStore, default_specs
from .server import Telemetry, VehicleServer
from .world import LosFn, World

if TYPE_CHECKING:
    from .radar import GmtiRadar

_log = logging.getLogger(__name__)
_HEADING_GAIN_1_S = 0.5
_KIND = {"ground": 0, "straight": 1, "waypoint": 2, "loiter": 3}


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class GroundTruth:
    """Everything true at one instant (not for the planner).

    Attributes
    ----------
    time_s : float
    sysids : (n,) int
    aircraft_xyz_m : (n, 3) float, ENU m (z above the origin, not above home)
    course_rad : (n,) float, ground course, rad CCW from east
    airspeed_m_s : (n,) float
    modes : tuple of str
    armed : (n,) bool
    target_ids : (m,) int
    target_xy_m : (m, 2) float
    target_velocity_m_s : (m, 2) float
    target_seen : (m,) bool, seen by a UAV camera at the last world update (the evasion trigger's camera model:
        the mounts' boresights, or straight down with ``sitl.targets.evasion_trigger: nadir``)
    target_track_ids : (m,) int, current GMTI track id (0: none)
    """

    time_s: float
    sysids: np.ndarray
    aircraft_xyz_m: np.ndarray
    course_rad: np.ndarray
    airspeed_m_s: np.ndarray
    modes: tuple[str, ...]
    armed: np.ndarray
    target_ids: np.ndarray
    target_xy_m: np.ndarray
    target_velocity_m_s: np.ndarray
    target_seen: np.ndarray
    target_track_ids: np.ndarray


def _fleet_vehicles(scenario: Scenario, count: int | None) -> tuple[VehicleState, ...]:
    """The configured aircraft; ``count`` takes the first ones, or adds copies of the last."""
    vs = list(scenario.vehicles)
    if not vs:
        raise SitlError("no aircraft to simulate: the scenario has no vehicles (add at least one entry under vehicles)")
    if count is None:
        return tuple(vs)
    if count < 1:
        raise SitlError(f"{count} vehicles asked for: at least one is needed")
    configured = len(vs)
    while len(vs) < count:
        last = vs[-1]
        used = {v.sysid for v in vs}
        sysid = next((s for s in range(1, 255) if s not in used), None)
        if sysid is None:
            raise SitlError(f"{count} vehicles asked for: no free MAVLink sysid for vehicle {len(vs) + 1} (1-254 are taken)")
        vs.append(replace(last, id=max(v.id for v in vs) + 1, sysid=sysid, position_m=(last.position_m[0], last.position_m[1] + 20.0)))
    if count > configured:
        added = vs[configured:count]
        _log.warning("%d vehicle(s) configured, %d asked for: added sysid(s) %s, copies of the last one, each 20 m "
                     "further north", configured, count, ", ".join(str(v.sysid) for v in added))
    return tuple(vs[:count])


class Simulation:
    """N simulated ArduPlanes over the scenario's city (mutable).

    Parameters
    ----------
    scenario : Scenario
    settings : SitlSettings
    vehicles : int, optional
        Fly this many aircraft (the configured ones first, then copies 20 m
        further north with the next free sysids).
    los : LosFn, optional
        Line of sight ``blocked(origins, targets)``; default the scenario's
        city through :class:`gcs_planner.planning.line_of_sight.LineOfSight`.
    world : bool
        Simulate the targets and the GMTI sensor.
    speedup : float
        Only reported (``SIM_SPEEDUP``).
    limit_turn_radius : bool
        Also limit every bank demand so that the turn radius at the current
        airspeed is at least ``airframe.turn_radius_min_m`` (the bank limit
        alone allows tighter turns below the maximum speed), each aircraft its
        own (``VehicleState.airframe``, else the scenario's).  Off by default,
        as in ArduPlane; the Monte Carlo turns it on.

    Raises
    ------
    SitlError
        The scenario has no vehicles (no aircraft is ever invented), or
        ``vehicles`` is below 1 or needs more sysids than 1-254.
    """

    def __init__(
        self,
        scenario: Scenario,
        settings: SitlSettings,
        *,
        vehicles: int | None = None,
        los: LosFn | None = None,
        world: bool = True,
        speedup: float = 1.0,
        limit_turn_radius: bool = False,
    ) -> None:
        self.scenario = scenario
        self.settings = settings
        self.clock = SimClock()
        self.dt_s = 1.0 / settings.rate_hz
        self._nav_every = max(1, round(settings.rate_hz / settings.nav_rate_hz))
        self._steps = 0
        rng = np.random.default_rng(settings.seed)
        self._rng_world, self._rng_gmti = rng.spawn(2)
        a = scenario.airframe
        self.vehicles = _fleet_vehicles(scenario, vehicles)
        n = len(self.vehicles)
        ground = settings.start == "ground"
        # the state's heights are above home, the flat ground of the take-off and landing, which
        # is sitl.home_above_origin_m above the origin; configured altitudes are above the origin
        h = float(settings.home_above_origin_m)
        self._home_above_origin_m = h
        if not ground:
            low = [v for v in self.vehicles if v.alt_m - h <= 0.0]
            if low:
                raise SitlError(
                    f"vehicle {low[0].id} starts airborne at {low[0].alt_m:g} m above the origin, not above its home "
                    f"(sitl.home_above_origin_m {h:g}): raise vehicles[].alt_m or airframe.altitude_m, or use sitl.start: ground"
                )
        self.state = FleetState(
            x_m=np.array([v.position_m[0] for v in self.vehicles], float),
            y_m=np.array([v.position_m[1] for v in self.vehicles], float),
            alt_m=np.array([0.0 if ground else v.alt_m - h for v in self.vehicles], float),
            psi_rad=np.array([v.course_rad for v in self.vehicles], float),
            airspeed_m_s=np.array([0.0 if ground else v.speed_m_s for v in self.vehicles], float),
            roll_rad=np.zeros(n),
            climb_m_s=np.zeros(n),
            on_ground=np.full(n, ground),
        )
        o = scenario.origin
        self._origin = o
        self._geodetic = EnuToGeodetic(o.lat_deg, o.lon_deg, o.alt_m)
        initial = settings.initial_mode or ("MANUAL" if ground else "LOITER")
        self.params: list[ParamStore] = []
        self.autopilots: list[Autopilot] = []
        self.servers: list[VehicleServer] = []
        for i, v in enumerate(self.vehicles):
            ps = ParamStore(default_specs(v.airframe or a, sysid=v.sysid, speedup=speedup))  # a mixed fleet: its own envelope
            ps.set("SIM_WIND_SPD", settings.wind_speed_m_s)
            ps.set("SIM_WIND_DIR", settings.wind_from_heading_deg)
            ap = Autopilot(
                params=ps,
                origin=o,
                home_m=(float(v.position_m[0]), float(v.position_m[1])),
                home_above_origin_m=h,
                mode=MODES[initial],
                armed=not ground,
                gps_fix=self._gps_fix,
                loiter_scaling=settings.loiter_radius_scaling,
            )
            srv = VehicleServer(
                sysid=v.sysid,
                autopilot=ap,
                params=ps,
                links=[],
                telemetry=lambda i=i: self._telemetry(i),
                to_enu=self._to_enu,
                request_int=settings.mission_request_int,
                gimbal=GimbalDevice(scenario.camera.gimbal),
            )
            self.params.append(ps)
            self.autopilots.append(ap)
            self.servers.append(srv)
        own = [v.airframe or a for v in self.vehicles]  # each aircraft flies its own envelope (VehicleState.airframe)
        self._limits = Limits(
            speed_min_m_s=np.array([f.speed_min_m_s for f in own], float),
            speed_max_m_s=np.array([f.speed_max_m_s for f in own], float),
            roll_max_rad=np.radians([p["ROLL_LIMIT_DEG"] for p in self.params]),
        )
        self._nav = demands_to_arrays([])
        self._turn_radius_limit_m = np.array([f.turn_radius_min_m for f in own], float) if limit_turn_radius else None
        self._roll_override = np.full(n, np.nan)
        self._wind_key: tuple[float, float] | None = None
        self._wind_m_s = np.zeros(2)
        self._touchdown = np.zeros(n, bool)
        self._inputs: list[tuple[Link, list[VehicleServer]]] = []
        self._feeds: list[TrackFeed] = []
        self._tlm_cache: dict[int, Telemetry] = {}
        self.world: World | None = None
        self.gmti: GmtiSensor | None = None  # sitl.gmti.model: legacy
        self.radar: GmtiRadar | None = None  # sitl.gmti.model: radar
        if world:
            if los is None:
                from gcs_planner.planning.line_of_sight import LineOfSight

                los = LineOfSight.from_buildings(scenario.buildings).blocked
            self.world = World(
                buildings=scenario.buildings,
                area=scenario.area,
                camera=scenario.camera,
                tracks=scenario.targets,
                settings=settings.targets,
                los=los,
                rng=self._rng_world,
            )
            if settings.gmti.model == "radar":
                from .radar import GmtiRadar

                self.radar = GmtiRadar(settings=settings.gmti, area=scenario.area, los=los)
            else:
                self.gmti = GmtiSensor(settings.gmti, scenario.area, o)
        self._world_every = max(1, round(settings.rate_hz / settings.targets.update_hz))
        self._gmti_period_s = settings.gmti.scan_period_s
        self._scan_no = 0
        self._next_scan_s = 0.0
        self._lock = threading.Lock()
        self._signing_key: SigningKey | None = None

    # ------------------------------------------------------------------ wiring

    @property
    def now_s(self) -> float:
        return self.clock.now_s()

    def sysids(self) -> list[int]:
        return [v.sysid for v in self.vehicles]

    def attach(self, link: Link, vehicles: Sequence[int] | None = None) -> None:
        """Serve ``link``: vehicles (indices; default all) send on it and read from it."""
        idx = range(len(self.servers)) if vehicles is None else vehicles
        servers = [self.servers[i] for i in idx]
        if self._signing_key is not None:
            self._screen(link)
        for s in servers:
            s.links.append(link)
        self._inputs.append((link, servers))

    def command_roll(self, roll_rad: np.ndarray) -> None:
        """Direct bank demands (rad, positive right; NaN: the autopilot's own), per vehicle.

        They replace the lateral guidance from the next navigation tick on
        (speed and altitude are still held by the autopilot), within the bank
        limits.  For guidance laws computed outside the autopilot, such as the
        paper's tree search in the Monte Carlo.
        """
        roll = np.asarray(roll_rad, dtype=float).reshape(-1)
        if roll.shape != self._roll_override.shape:
            raise ValueError(f"expected {len(self._roll_override)} bank demands, got {roll.shape}")
        self._roll_override = roll.copy()

    def enable_signing(self, key: SigningKey) -> None:
        """MAVLink 2 signing for every vehicle and link, attached or to come.

        Vehicles sign what they send and reject commanding messages that are
        not validly signed (see :mod:`sitl.server`).
        """
        self._signing_key = key
        self._verifier = SignatureVerifier(key)
        for srv in self.servers:
            srv.enable_signing(key)
        for link, _ in self._inputs:
            self._screen(link)

    def _screen(self, link: Link) -> None:
        assert self._signing_key is not None
        enable = getattr(link, "enable_signing", None)
        if enable is None:
            raise TypeError(f"{type(link).__name__} cannot verify signatures")
        # the link verifies and marks msg.get_signed(), the vehicles decide per type; one
        # verifier for every link, so a frame captured on one is a replay on all
        enable(SigningPolicy(key=self._signing_key, require=False), verifier=self._verifier)

    def add_feed(self, feed: TrackFeed) -> None:
        """Publish GMTI records to ``feed``."""
        self._feeds.append(feed)

    def close(self) -> None:
        """Close every link and feed."""
        for link, _ in self._inputs:
            link.close()
        for feed in self._feeds:
            feed.close()

    # ------------------------------------------------------------------ helpers

    def _gps_fix(self) -> bool:
        return self.clock.now_s() >= self.settings.gps_fix_delay_s

    def _to_enu(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        o = self._origin
        e, n, _ = geodetic_to_enu(lat_deg, lon_deg, o.alt_m, lat0_deg=o.lat_deg, lon0_deg=o.lon_deg, alt0_m=o.alt_m)
        return float(e), float(n)

    @property
    def wind_m_s(self) -> np.ndarray:
        """(2,) float, ENU m/s: the simulated wind (the air mass's velocity, from SIM_WIND_SPD / SIM_WIND_DIR)."""
        return self._wind().copy()

    def _wind(self) -> np.ndarray:
        ps = self.params[0]
        key = (ps["SIM_WIND_SPD"], ps["SIM_WIND_DIR"])
        if key != self._wind_key:
            course = float(heading_deg_to_course_rad(key[1] + 180.0))
            self._wind_key = key
            self._wind_m_s = key[0] * np.array([math.cos(course), math.sin(course)])
        return self._wind_m_s

    def _telemetry(self, i: int) -> Telemetry:
        cached = self._tlm_cache.get(i)
        if cached is not None:
            return cached
        s = self.state
        fix = self._gps_fix()
        v_air = float(s.airspeed_m_s[i])
        psi = float(s.psi_rad[i])
        w = self._wind() if not s.on_ground[i] else (0.0, 0.0)
        vel = (v_air * math.cos(psi) + w[0], v_air * math.sin(psi) + w[1])
        if fix:
            height = float(s.alt_m[i])  # above home
            lat, lon, _ = self._geodetic(float(s.x_m[i]), float(s.y_m[i]), height + self._home_above_origin_m)
            # AMSL as ArduPilot reports it: home's altitude plus the height (flat earth)
            lat_e7, lon_e7, alt_amsl = round(lat * 1e7), round(lon * 1e7), self._origin.alt_m + self._home_above_origin_m + height
        else:
            lat_e7 = lon_e7 = 0
            alt_amsl = 0.0
        v = float(s.airspeed_m_s[i])
        yaw = math.pi / 2 - float(s.psi_rad[i])
        yaw = math.remainder(yaw, 2 * math.pi)
        g = 9.80665
        tlm = Telemetry(
            lat_e7=lat_e7,
            lon_e7=lon_e7,
            alt_amsl_m=alt_amsl,
            rel_alt_m=float(s.alt_m[i]) if fix else 0.0,
            vn_m_s=float(vel[1]),
            ve_m_s=float(vel[0]),
            vd_m_s=-float(s.climb_m_s[i]),
            roll_rad=float(s.roll_rad[i]),
            pitch_rad=math.asin(max(-1.0, min(1.0, float(s.climb_m_s[i]) / max(v, 1.0)))),
            yaw_rad=yaw,
            yaw_rate_rad_s=g * math.tan(float(s.roll_rad[i])) / max(v, 1.0) if not s.on_ground[i] else 0.0,
            airspeed_m_s=v,
            groundspeed_m_s=float(math.hypot(vel[0], vel[1])),
            climb_m_s=float(s.climb_m_s[i]),
            throttle_pct=0 if not self.autopilots[i].armed else 60,
            gps_fix=fix,
            wind_from_deg=float(self.params[0]["SIM_WIND_DIR"]) % 360.0,
            wind_speed_m_s=float(self.params[0]["SIM_WIND_SPD"]),
        )
        self._tlm_cache[i] = tlm
        return tlm

    # ------------------------------------------------------------------ stepping

    def _read_links(self, now_s: float) -> None:
        for link, servers in self._inputs:
            for _ in range(1000):
                msg = link.recv(0.0)
                if msg is None:
                    break
                for srv in servers:
                    srv.handle(msg, link, now_s)

    def _navigate(self, now_s: float) -> None:
        s = self.state
        vel = ground_velocity(s, self._wind())
        demands = []
        for i, ap in enumerate(self.autopilots):
            kin = Kinematics(
                x_m=float(s.x_m[i]),
                y_m=float(s.y_m[i]),
                alt_m=float(s.alt_m[i]),
                vx_m_s=float(vel[i, 0]),
                vy_m_s=float(vel[i, 1]),
                psi_rad=float(s.psi_rad[i]),
                on_ground=bool(s.on_ground[i]),
            )
            demands.append(ap.navigate(kin, now_s))
        arr = demands_to_arrays(demands)
        arr["kind"] = np.array([_KIND[d.kind] for d in demands])
        self._touchdown = np.array([d.touchdown for d in demands], bool)
        pos = np.column_stack([s.x_m, s.y_m])
        ps = self.params
        period = np.array([p["NAVL1_PERIOD"] for p in ps])
        damping = np.array([p["NAVL1_DAMPING"] for p in ps])
        kind = arr["kind"]
        lat = np.zeros(len(kind))
        wp = kind == 2
        if wp.any():
            lat[wp] = l1_waypoint(pos[wp], vel[wp], arr["a"][wp], arr["b"][wp], period[wp], damping[wp])
        lo = kind == 3
        if lo.any():
            lat[lo] = l1_loiter(pos[lo], vel[lo], arr["b"][lo], arr["radius"][lo], arr["direction"][lo], period[lo], damping[lo])
        st = kind == 1
        if st.any():
            err = np.mod(arr["heading"][st] - s.psi_rad[st] + np.pi, 2 * np.pi) - np.pi
            lat[st] = _HEADING_GAIN_1_S * err * np.maximum(s.airspeed_m_s[st], 1.0)
        roll_max = np.radians([p["ROLL_LIMIT_DEG"] for p in ps])
        if self._turn_radius_limit_m is not None:
            # at the speed it flies or, slowing down to a lower demand, at that one: the bank lags its command, and a
            # bank held while the speed falls turns tighter
            v = np.maximum(np.minimum(s.airspeed_m_s, np.where(np.isfinite(arr["speed"]), arr["speed"], np.inf)), 1.0)
            roll_max = np.minimum(roll_max, np.arctan(v * v / (G_M_S2 * self._turn_radius_limit_m)))
        roll = bank_from_lateral_accel(lat, math.pi / 2)
        override = np.isfinite(self._roll_override)
        if override.any():
            roll = np.where(override, self._roll_override, roll)
        arr["roll"] = np.clip(roll, -roll_max, roll_max)
        speed_lo = np.array([p["AIRSPEED_MIN"] for p in ps])
        speed_hi = np.array([p["AIRSPEED_MAX"] for p in ps])
        arr["speed"] = np.clip(arr["speed"], speed_lo, speed_hi)
        self._nav = arr

    def step(self) -> None:
        """Advance the simulation by one fixed step."""
        with self._lock:
            now = self.clock.now_s()
            self._tlm_cache.clear()
            self._read_links(now)
            if self._steps % self._nav_every == 0:
                self._navigate(now)
            nav = self._nav
            s = self.state
            climb = climb_demand(s.alt_m, nav["alt"], climb_max_m_s=self._limits.climb_max_m_s, sink_max_m_s=self._limits.sink_max_m_s)
            cmd = Commands(roll_rad=nav["roll"], airspeed_m_s=nav["speed"], climb_m_s=climb, throttle=nav["throttle"])
            new = step(s, cmd, self._limits, self._wind(), self.dt_s)
            if self._touchdown.any():
                down = self._touchdown & ~new.on_ground
                if down.any():
                    new = replace(
                        new,
                        on_ground=new.on_ground | down,
                        airspeed_m_s=np.where(down, 0.0, new.airspeed_m_s),
                        alt_m=np.where(down, 0.0, new.alt_m),
                        climb_m_s=np.where(down, 0.0, new.climb_m_s),
                    )
            self.state = new
            self._steps += 1
            now = self.clock.advance(self.dt_s)
            self._tlm_cache.clear()
            if self._steps % self._nav_every == 0:  # the mounts at the navigation rate (10 Hz), as ArduPilot's mount loop
                self._step_gimbals(new, self.dt_s * self._nav_every)
            if self.world is not None and self._steps % self._world_every == 0:
                uav = np.column_stack([new.x_m, new.y_m, new.alt_m + self._home_above_origin_m])[~new.on_ground]
                bore = self._camera_boresights() if self.settings.targets.evasion_trigger == "camera" else None
                self.world.step(uav, now, self.dt_s * self._world_every, boresight=bore)
            if self.world is not None and (self.gmti is not None or self.radar is not None) and now >= self._next_scan_s:
                self._next_scan_s += self._gmti_period_s
                if self._feeds:
                    t = self.world.targets
                    dwell = None
                    if self.radar is not None:
                        dwell = self.radar.dwell(now, t.positions_m, t.velocities_m_s, self._rng_gmti)
                        records = dwell_records(dwell, self._scan_no, self._origin)
                        self._scan_no += 1
                    else:
                        assert self.gmti is not None
                        records = self.gmti.scan(now, t.ids, t.positions_m, t.velocities_m_s, self._rng_gmti)
                    for feed in self._feeds:
                        # a feed of dwells (STANAG 4607) takes the radar's own; the JSON feed its records
                        publish_dwell = getattr(feed, "publish_dwell", None)
                        if dwell is not None and publish_dwell is not None:
                            publish_dwell(dwell)
                        else:
                            feed.publish(records)
            for srv in self.servers:
                srv.tick(now)

    def _step_gimbals(self, s: FleetState, dt_s: float) -> None:
        """Turn every commanded mount for ``dt_s`` (the others rest, straight down)."""
        h = self._home_above_origin_m
        for i, srv in enumerate(self.servers):
            g = srv.gimbal
            if g.command is None and g.roi is None:
                continue
            heading = 90.0 - math.degrees(float(s.psi_rad[i]))
            g.step(dt_s, heading_deg=heading, uav_xyz=(float(s.x_m[i]), float(s.y_m[i]), float(s.alt_m[i]) + h))

    def _camera_boresights(self) -> np.ndarray:
        """(a, 3) unit ENU boresights the airborne aircraft's mounts have reached (at rest: straight down, or the nearest pitch limit)."""
        s = self.state
        rows = [srv.gimbal.boresight(90.0 - math.degrees(float(s.psi_rad[i])))
                for i, srv in enumerate(self.servers) if not s.on_ground[i]]
        return np.array(rows).reshape(-1, 3)

    def advance(self, seconds: float) -> None:
        """Lock-step: run ``seconds`` of simulated time as fast as possible."""
        for _ in range(max(0, round(seconds / self.dt_s))):
            self.step()

    def run_until(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Step until ``predicate()`` holds or ``timeout_s`` simulated seconds pass."""
        end = self.now_s + timeout_s
        while self.now_s < end:
            self.step()
            if predicate():
                return True
        return False

    # ------------------------------------------------------------------ truth

    def truth(self) -> GroundTruth:
        """Ground truth now (for tests and the Monte Carlo only)."""
        s = self.state
        vel = ground_velocity(s, self._wind())
        if self.world is not None:
            t = self.world.targets
            ids, xy, v, seen = t.ids.copy(), t.positions_m.copy(), t.velocities_m_s.copy(), self.world.seen.copy()
            tracks = self.gmti.track_of(ids) if self.gmti is not None else np.zeros(len(ids), np.int64)
        else:
            ids, xy, v, seen, tracks = np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, bool), np.zeros(0, np.int64)
        return GroundTruth(
            time_s=self.now_s,
            sysids=np.array(self.sysids()),
            aircraft_xyz_m=np.column_stack([s.x_m, s.y_m, s.alt_m + self._home_above_origin_m]),
            course_rad=np.arctan2(vel[:, 1], vel[:, 0]),
            airspeed_m_s=s.airspeed_m_s.copy(),
            modes=tuple(MODE_NAMES.get(ap.mode, str(ap.mode)) for ap in self.autopilots),
            armed=np.array([ap.armed for ap in self.autopilots]),
            target_ids=ids,
            target_xy_m=xy,
            target_velocity_m_s=v,
            target_seen=seen,
            target_track_ids=tracks,
        )


def run(sim: Simulation, *, speedup: float = 1.0, stop: threading.Event, on_second: Callable[[Simulation], None] | None = None) -> None:
    """Run ``sim`` paced at ``speedup`` times real time until ``stop`` is set.

    ``on_second`` is called about once per simulated second (status lines).
    """
    pacer = RealTimePacer(speedup)
    next_report = sim.now_s
    while not stop.is_set():
        sim.step()
        pacer.wait(sim.now_s)
        if on_second is not None and sim.now_s >= next_report:
            next_report = sim.now_s + 1.0
            on_second(sim)
