"""Settings of every planning stage: plain frozen dataclasses, no dependencies.

``config.py`` fills them from the config's ``planner:`` section; the pure
planning modules take them as arguments.  Defaults are the project's
(``planner.preset: paper`` selects the paper's methods, see README).
"""

from __future__ import annotations

__all__ = [
    "AssignmentSettings",
    "DaemonSettings",
    "FenceSettings",
    "GroupingSettings",
    "LinkSettings",
    "Landing",
    "LoiterSettings",
    "MissionSettings",
    "PlannerSettings",
    "SeparationSettings",
    "SigningKeySpec",
    "TrackSettings",
    "WebSettings",
    "TrackerSettings",
    "TransitionSettings",
]

import math
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from .errors import InputError

Method = Literal["dubins", "tree"]
TreeCost = Literal["min_node", "path_sum"]
Flavour = Literal["ardupilot", "px4"]


@dataclass(frozen=True, slots=True, kw_only=True)
class GroupingSettings:
    """Settings of the modularity grouping (paper section 3.1).

    Attributes
    ----------
    refine : bool
        Apply vertex-moving fine-tuning after the spectral bisection (the
        project's default); ``False`` is the paper's plain method.
    tolerance : float
        Power-iteration stop in the paper's method: ``||x_{k+1} - x_k|| <= tolerance``.
    refined_tolerance : float
        The same stop when ``refine`` is on: the vertex moves settle the signs of
        the near-zero components, so a loose tolerance loses no modularity.
    max_iterations : int
        Power-iteration cap per bisection.
    dense_max : int
        Largest graph for which a dense modularity matrix is formed; above it B
        is applied as a sparse operator.
    """

    refine: bool = True
    tolerance: float = 1e-5
    refined_tolerance: float = 1e-2
    max_iterations: int = 3000
    dense_max: int = 400


@dataclass(frozen=True, slots=True, kw_only=True)
class LoiterSettings:
    """Settings of the loiter-circle planner (``planner.loiter`` in the config).

    Attributes
    ----------
    samples : int
        K, circle points in the objective V.
    method : {"optimised", "paper"}
        Which optimiser chooses the circle.
    flight_margin_m : float or None, m
        Circle centres lie in the operational area grown by this on every side;
        None means the circle radius.
    direction : {"ccw", "cw"}
        Direction of flight of every circle.
    report_paper : bool or None
        Also run the paper's method when ``method`` is ``optimised``, to report
        its V and to use its result as a candidate.  None (the default): only
        where a person reads the comparison, ``gcs-planner plan``; the daemon,
        the demo and the Monte Carlo skip it (issue 17: it cost a quarter of
        the circles' time at 5,000 targets).
    screen_candidates : int
        Points of the seeded jittered grid over the flight area in the
        screening batch (one uniform point per cell).
    screen_rings : tuple of float
        Radii of the rings of candidates around the centroid, in units of r.
    screen_ring_points : int
        Candidates per ring.
    screen_targets : int
        Most targets used while screening (a seeded subset).
    screen_stride : int
        Screening uses every ``screen_stride``-th circle point.
    finalists : int
        Screened candidates scored on the full V before the local search.
    local_step_m : float or None, m
        First pattern-search step; None means r / 10.
    local_tolerance_m : float, m
        The pattern search stops when its step falls below this.
    local_max_polls : int
        Cap on pattern-search polls.
    local_stride : int
        The pattern search scores every ``local_stride``-th circle point.
    local_finalists : int
        Best points of the pattern search scored on the full V.
    local_targets : int
        Most targets the pattern search scores on (a seeded subset, the same
        for every centre it polls, so that neighbouring centres are compared
        on common targets); the screen's finalists are ranked on it too, and
        only the best of them and the search's finalists are scored on every
        target.  Bounds
        the search's cost on large groups (issue 17: 500 targets a group at
        5,000 targets and 10 groups); groups of the paper's size are smaller.
    paper_step_m : float, m
        Step of the paper's method along the escape direction.
    paper_batch : int
        Steps of the paper's method scored per line-of-sight batch.
    paper_max_steps : int
        Cap on the paper's steps.
    layout : {"auto", "groups", "shared"}
        The fleet layout (:mod:`gcs_planner.planning.layout`): one circle per
        group, one circle shared by every vehicle (phase-spaced), or whichever
        of the two has the higher fleet visibility ``F``.
    shared_samples : int
        Phase samples of the fleet objective ``F``.
    shared_radius_max_m : float, m
        Largest radius of the shared circle.
    shared_radius_step_m : float, m
        Radius step of the shared circle's grid.
    shared_center_step_m : float, m
        Centre step of the shared circle's grid about the targets' centroid.
    shared_hysteresis : float
        A re-plan keeps the previous shared circle while its ``F`` is within
        this of the best candidate's.
    shared_ground_weight : float
        The shared circle's search maximises ``(1 - w) F + w G``, ``G`` the
        share of the area's free ground in some vehicle's line of sight
        (:func:`~gcs_planner.planning.layout.ground_cover`): fewer places
        for evasive targets to hide; 0 maximises ``F`` alone.
    phase_keeping : bool
        Space the vehicles sharing a circle evenly while they loiter, with
        airspeed demands (:mod:`gcs_planner.planning.phasing`).
    phase_gain_1_s : float, 1/s
        Airspeed change per metre of arc-length error.
    phase_deadband_deg : float, deg
        No airspeed correction while every vehicle is within this of its slot.
    """

    samples: int = 72
    method: Literal["optimised", "paper"] = "optimised"
    flight_margin_m: float | None = None
    direction: Literal["ccw", "cw"] = "ccw"
    report_paper: bool | None = None
    screen_candidates: int = 96
    screen_rings: tuple[float, ...] = (0.25, 0.5, 0.75, 1.0)
    screen_ring_points: int = 8
    screen_targets: int = 24
    screen_stride: int = 6
    finalists: int = 4
    local_step_m: float | None = None
    local_tolerance_m: float = 4.0
    local_max_polls: int = 8
    local_stride: int = 3
    local_finalists: int = 2
    local_targets: int = 200
    paper_step_m: float = 10.0
    paper_batch: int = 2
    paper_max_steps: int = 40
    layout: Literal["auto", "groups", "shared"] = "auto"
    shared_samples: int = 36
    shared_radius_max_m: float = 600.0
    shared_radius_step_m: float = 40.0
    shared_center_step_m: float = 60.0
    shared_hysteresis: float = 0.05
    shared_ground_weight: float = 0.0
    phase_keeping: bool = True
    phase_gain_1_s: float = 0.03
    phase_deadband_deg: float = 5.0

    def __post_init__(self) -> None:
        if self.samples < 3:
            raise InputError(f"loiter samples must be at least 3, got {self.samples}")
        if self.method not in ("optimised", "paper"):
            raise InputError(f"loiter method must be 'optimised' or 'paper', got {self.method!r}")
        if self.direction not in ("ccw", "cw"):
            raise InputError(f"loiter direction must be 'ccw' or 'cw', got {self.direction!r}")
        if self.layout not in ("auto", "groups", "shared"):
            raise InputError(f"loiter layout must be 'auto', 'groups' or 'shared', got {self.layout!r}")
        if self.shared_samples < 3:
            raise InputError(f"loiter shared_samples must be at least 3, got {self.shared_samples}")
        for name in ("shared_radius_max_m", "shared_radius_step_m", "shared_center_step_m"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise InputError(f"loiter {name} must be a positive number, got {getattr(self, name)!r}")
        if not (np.isfinite(self.phase_gain_1_s) and self.phase_gain_1_s >= 0):
            raise InputError(f"loiter phase_gain_1_s must be a non-negative number, got {self.phase_gain_1_s!r}")
        if not (np.isfinite(self.phase_deadband_deg) and 0 <= self.phase_deadband_deg <= 180):
            raise InputError(f"loiter phase_deadband_deg must be in [0, 180], got {self.phase_deadband_deg!r}")
        if not (np.isfinite(self.shared_ground_weight) and 0 <= self.shared_ground_weight <= 1):
            raise InputError(f"loiter shared_ground_weight must be in [0, 1], got {self.shared_ground_weight!r}")
        if not (np.isfinite(self.shared_hysteresis) and 0 <= self.shared_hysteresis <= 1):
            raise InputError(f"loiter shared_hysteresis must be in [0, 1], got {self.shared_hysteresis!r}")
        if self.flight_margin_m is not None and not (np.isfinite(self.flight_margin_m) and self.flight_margin_m >= 0):
            raise InputError(f"loiter flight_margin_m must be a non-negative number, got {self.flight_margin_m!r}")
        for name in ("screen_stride", "finalists", "paper_batch", "local_max_polls", "screen_targets", "local_stride",
                     "local_targets"):
            if getattr(self, name) < 1:
                raise InputError(f"loiter {name} must be at least 1, got {getattr(self, name)}")
        for name in ("paper_step_m", "local_tolerance_m"):
            if not getattr(self, name) > 0:
                raise InputError(f"loiter {name} must be positive, got {getattr(self, name)}")


@dataclass(frozen=True, slots=True, kw_only=True)
class TransitionSettings:
    """Settings of the transition (``planner.transition`` in the config).

    Attributes
    ----------
    method : "dubins" or "tree"
    speed_m_s : float or None
        Flight speed of the transition; ``None`` keeps the vehicle's speed.
        Either way it is clipped into the airframe's speed range.
    sample_period_s : float
        Spacing of the output states.
    on_circle_tolerance_m, on_circle_tolerance_rad : float
        How close to the circle and its tangent counts as already on it.
    tree_branches : int
        ``n_s``, odd, >= 3.
    tree_step_s : float
        ``dt``.
    tree_horizon : int
        ``N``; the tree has ``sum_{k=1..N} n_s^k`` nodes.
    tree_alpha : float
        Direction weight of eq. (17).
    tree_cost : "min_node" or "path_sum"
        Which branch a decision flies: towards the single cheapest node of the
        tree (default; on 1,000 random starts it joins about 25% sooner), or
        the first step of the root-to-leaf path of least summed point cost
        (the "minimum weighted path length" read literally).
    tree_tolerance : float
        Stop when ``||c||`` (eq. 16) at the aircraft is at most this.
    tree_max_time_s : float
        Give up (``converged=False``) after this long.
    """

    method: Method = "dubins"
    speed_m_s: float | None = None
    sample_period_s: float = 1.0
    on_circle_tolerance_m: float = 2.0
    on_circle_tolerance_rad: float = math.radians(2.0)
    tree_branches: int = 3
    tree_step_s: float = 1.0
    tree_horizon: int = 10
    tree_alpha: float = 10.0
    tree_cost: TreeCost = "min_node"
    tree_tolerance: float = 0.05
    tree_max_time_s: float = 600.0


@dataclass(frozen=True, slots=True, kw_only=True)
class AssignmentSettings:
    """Settings of the assignment (``planner.assignment`` in the config).

    Attributes
    ----------
    hysteresis_s : float, s
        Total transition time a re-assignment must save before a vehicle is
        moved off the group continuing its previous one.
    min_overlap : float
        Smallest Jaccard overlap (0..1) of target ids for a new group to count
        as continuing a vehicle's previous group.
    phase_tolerance_rad : float, rad
        Phase error accepted for vehicles sharing a circle before a warning.
    """

    hysteresis_s: float = 30.0
    min_overlap: float = 0.3
    phase_tolerance_rad: float = math.radians(5.0)


@dataclass(frozen=True, slots=True, kw_only=True)
class Landing:
    """Where PX4's landing sequence lands (ENU m about the origin).

    Attributes
    ----------
    position_m : (float, float), ENU m
        Touchdown point.
    approach_m : (float, float), ENU m
        Approach waypoint flown before ``NAV_LAND``.
    approach_alt_m : float, m above home
        PX4 refuses a mission whose glide slope from the approach to the
        touchdown is steeper than ``FW_LND_ANG`` (5 degrees as shipped):
        40 m over 600 m is 3.8 degrees.
    """

    position_m: tuple[float, float] = (0.0, 0.0)
    approach_m: tuple[float, float] = (-600.0, 0.0)
    approach_alt_m: float = 40.0


@dataclass(frozen=True, slots=True, kw_only=True)
class MissionSettings:
    """Settings of the mission builder (``planner.missions`` in the config).

    Attributes
    ----------
    l1_period_s, l1_damping : float
        ArduPlane's ``NAVL1_PERIOD`` and ``NAVL1_DAMPING``, for the spacing rule.
    straight_tolerance_rad : float
        Heading change below which a waypoint on a straight run is dropped.
    acceptance_radius_m : float
        ``param2`` of the waypoints (0: the autopilot's default).
    """

    l1_period_s: float = 17.0
    l1_damping: float = 0.75
    straight_tolerance_rad: float = math.radians(1.0)
    acceptance_radius_m: float = 0.0


@dataclass(frozen=True, slots=True, kw_only=True)
class FenceSettings:
    """What the planner does with a plan that would leave the geofence.

    Attributes
    ----------
    action : "clip" or "refuse"
        ``clip``: move circles inside and drop transition waypoints outside
        (the aircraft flies straight to the next one inside); ``refuse``: no
        mission for a vehicle whose plan breaks the fence.
    """

    action: Literal["clip", "refuse"] = "clip"


@dataclass(frozen=True, slots=True, kw_only=True)
class SeparationSettings:
    """Separation between aircraft (``planner.separation`` in the config).

    Two aircraft are separated while they are at least ``horizontal_m`` apart
    horizontally or at least ``vertical_m`` apart vertically
    (:mod:`gcs_planner.planning.separation`).

    Attributes
    ----------
    horizontal_m, vertical_m : float, m
        The minima.
    layers : bool
        Give every aircraft its own altitude layer, ``vertical_m`` apart from
        the airframe's ``altitude_m`` down to ``altitude_min_m`` (False: every
        aircraft at ``altitude_m``, as the paper flies; for measuring what the
        layers cost: the check still runs and warns).
    climb_rate_m_s : float, m/s
        Rate of climb and descent assumed by the prediction.
    sample_period_s : float, s
        Time step of the predicted paths.
    live_horizon_s : float, s
        The daemon's look-ahead on the reported positions (constant velocity).
    share_layers : bool
        Let two aircraft already loitering on circles of their own share an
        altitude layer while their predicted paths and loiters keep at least
        ``horizontal_m`` plus ``share_layer_margin_m`` apart (False, the
        default: every aircraft a layer of its own while the envelope has
        enough).
    share_circle : bool
        Let aircraft loitering on one shared circle, every aircraft of the
        circle on it and in calm air, share an altitude layer while phase
        keeping keeps them at least ``horizontal_m`` plus
        ``share_layer_margin_m`` apart (True, the default: evenly spaced on a
        circle of 200 m, three aircraft are 346 m apart, and the top layer
        sees most).
    share_layer_margin_m : float, m
        The margin of ``share_layers`` (it covers the autopilots' tracking
        errors), and of the pair the plan lets share a layer when the layers
        run out.
    altitude_tolerance_m : float, m
        Height-keeping error tolerated between aircraft on adjacent layers
        (``vertical_m`` apart, as flight levels one minimum apart, where
        RVSM tolerates a total vertical error of a fifth of the minimum): a
        measured or reported pair is inside the vertical minimum only below
        ``vertical_m - altitude_tolerance_m``.  5 m: three real ArduPlane 4.8
        on adjacent layers, their airspeeds changed by phase keeping, came
        within 15.2 m of each other vertically.  The plan's own prediction
        flies the layers exactly and uses no tolerance.
    """

    horizontal_m: float = 150.0
    vertical_m: float = 20.0
    layers: bool = True
    climb_rate_m_s: float = 3.0
    sample_period_s: float = 1.0
    live_horizon_s: float = 30.0
    altitude_tolerance_m: float = 5.0
    share_layers: bool = False
    share_circle: bool = True
    share_layer_margin_m: float = 100.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.altitude_tolerance_m) and 0 <= self.altitude_tolerance_m < max(self.vertical_m, 1e-9)):
            raise InputError(f"separation altitude_tolerance_m must be in [0, vertical_m), got {self.altitude_tolerance_m!r}")
        for name in ("horizontal_m", "vertical_m", "share_layer_margin_m"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise InputError(f"separation {name} must be a non-negative number, got {v!r}")
        for name in ("climb_rate_m_s", "sample_period_s", "live_horizon_s"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"separation {name} must be a positive number, got {v!r}")


@dataclass(frozen=True, slots=True, kw_only=True)
class PlannerSettings:
    """Planner settings (``planner:`` in the config).

    Attributes
    ----------
    groups : int
        Target groups wanted (normally the number of aircraft).
    regroup_period_s : float
        Re-planning period (the paper: 60 s).
    seed : int
        Seed of the planner's randomness.
    flavour : "ardupilot" or "px4"
        Mission flavour for vehicles whose autopilot is not known from telemetry.
    separation : SeparationSettings
        Separation between aircraft.
    clearance_m : float, m
        Height every planned leg keeps above every building it passes over.
    clearance_lateral_m : float, m
        The footprints are grown by this for the clearance check (the
        autopilots fly their legs tens of metres off the planned path).
    wind_m_s : (east, north) float, m/s
        The wind assumed where an aircraft reports no estimate of its own: the
        velocity of the air mass (the direction it blows TO), ENU.
    threads : int
        Worker threads a plan may use (the groups' loiter circles are scored
        at once, :func:`~gcs_planner.planning.loiter.plan_circles`); the plan
        does not depend on it.  1: none.
    """

    groups: int
    regroup_period_s: float
    seed: int = 0
    flavour: Flavour = "ardupilot"
    grouping: GroupingSettings = field(default_factory=GroupingSettings)
    loiter: LoiterSettings = field(default_factory=LoiterSettings)
    transition: TransitionSettings = field(default_factory=TransitionSettings)
    assignment: AssignmentSettings = field(default_factory=AssignmentSettings)
    missions: MissionSettings = field(default_factory=MissionSettings)
    landing: Landing = field(default_factory=Landing)
    fence: FenceSettings = field(default_factory=FenceSettings)
    separation: SeparationSettings = field(default_factory=SeparationSettings)
    clearance_m: float = 30.0
    clearance_lateral_m: float = 30.0
    wind_m_s: tuple[float, float] = (0.0, 0.0)
    threads: int = 2


class SigningKeySpec:
    """Where the MAVLink 2 signing key is: 64 hex characters inline, or a file holding them.

    A secret: ``repr`` and ``str`` show only the key's fingerprint
    (``<signing key 1a2b3c4d>``, :attr:`gcs_planner.mavlink.signing.SigningKey.fingerprint`),
    never the text; :meth:`reveal` gives the text to the code that loads the
    key (:func:`gcs_planner.mavlink.signing.load_key`).  Not a dataclass, so
    ``dataclasses.asdict`` of the settings holding it does not unpack it, and
    JSON refuses it.

    Parameters
    ----------
    spec : str
        The inline key or the file's path.
    fingerprint : str
        The key's fingerprint, when known (the config loader checks the key and
        passes it); empty otherwise.
    """

    __slots__ = ("_fingerprint", "_spec")

    def __init__(self, spec: str, *, fingerprint: str = "") -> None:
        if not isinstance(spec, str):
            raise TypeError("a signing key spec is a str: 64 hex characters or a file path")
        object.__setattr__(self, "_spec", spec)
        object.__setattr__(self, "_fingerprint", fingerprint)

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError("SigningKeySpec is immutable")

    def __reduce__(self) -> tuple[object, ...]:
        return (_signing_key_spec, (self._spec, self._fingerprint))

    @property
    def fingerprint(self) -> str:
        """8 hex characters identifying the key (a hash, not the key), or empty."""
        return self._fingerprint

    def reveal(self) -> str:
        """The spec itself: the inline key or the file's path.  Never log it."""
        return self._spec

    def __repr__(self) -> str:
        return f"<signing key {self._fingerprint}>" if self._fingerprint else "<signing key>"

    __str__ = __repr__

    def __eq__(self, other: object) -> bool:
        return isinstance(other, SigningKeySpec) and other._spec == self._spec

    def __hash__(self) -> int:
        return hash((SigningKeySpec, self._spec))


def _signing_key_spec(spec: str, fingerprint: str) -> SigningKeySpec:
    return SigningKeySpec(spec, fingerprint=fingerprint)


@dataclass(frozen=True, slots=True, kw_only=True)
class LinkSettings:
    """The ground station's MAVLink identity (``link:`` in the config).

    Attributes
    ----------
    sysid : int
        Our system id (255, as MAVProxy and QGroundControl).
    heartbeat_timeout_s : float
        A vehicle silent this long is lost.
    position_timeout_s : float
        A vehicle whose latest position is older than this while its heartbeats
        arrive (or whose GPS reports less than a 3-D fix) is not planned for until
        fresh 3-D fixes return.
    signing_key : SigningKeySpec or None
        MAVLink 2 signing key: 64 hex characters or the path of a file holding
        them, redacted in every ``repr`` and log line (``.reveal()`` gives it).
    require_signing : bool
        Drop unsigned, wrongly signed and replayed messages.
    """

    sysid: int = 255
    heartbeat_timeout_s: float = 5.0
    position_timeout_s: float = 3.0
    signing_key: SigningKeySpec | None = None
    require_signing: bool = False


@dataclass(frozen=True, slots=True, kw_only=True)
class TrackerSettings:
    """The multi-target tracker (``tracks.tracker:`` in the config; :mod:`gcs_planner.tracks.tracker`).

    Attributes
    ----------
    gate_probability : float
        Probability that a target's own detection falls inside its track's
        gate: the Mahalanobis gate is the chi-square quantile of this
        probability (2 degrees of freedom, 3 with the range rate).
    detection_probability : float
        Probability that the radar detects a target it can see (the
        association's likelihood ratio against a missed detection).
    clutter_per_km2 : float
        Expected false alarms per square kilometre per dwell.
    confirm_m, confirm_n : int
        A tentative track is confirmed with ``confirm_m`` detections within its
        first ``confirm_n`` dwells and a score of at least ``confirm_score``;
        it is deleted once it can no longer reach that.
    confirm_score : float, nats
        The track score (log-likelihood ratio of "a target" against "clutter
        that lined up", summed over the track's dwells: ``ln(pd g / lambda)``
        for a detection of likelihood ``g``, ``ln(1 - pd)`` for a miss;
        Blackman & Popoli 1999, sec. 6.2) a tentative track needs to be
        confirmed: Wald's sequential test confirms clutter with a probability
        of about ``exp(-confirm_score)``.
    coast_s : float, s
        A confirmed track not detected for this long (feed time) is deleted;
        until then it coasts (predicted, its covariance growing) and is reported.
    coast_predict_s : float, s
        A coasting track is reported (:meth:`~gcs_planner.tracks.tracker.MultiTargetTracker.estimates`)
        predicted on its last velocity for at most this long after its last
        detection, then still, where it had got to: a target the radar lost
        has most likely stopped (below the minimum detectable velocity) or
        gone behind a building, where evasive targets hold.  The filter's own
        state coasts on at constant velocity (association and stitching are
        unchanged); None (default) reports the constant-velocity prediction.
    process_noise_m2_s3 : float, m^2/s^3
        Power spectral density of the white-noise acceleration of the
        constant-velocity model.
    maneuver_noise_m2_s3 : float, m^2/s^3
        A second association pass for confirmed tracks the first left without
        a detection: their prediction widened by a white-noise acceleration of
        this spectral density (a turn at a street corner, a dash for cover);
        0 turns it off.
    stop_probability : float
        On a confirmed track's miss, the prior probability that the target
        has stopped (a GMTI radar sees no stopped target) rather than been
        missed: the track's velocity is shrunk by the mixture of the two
        (moment matched), so a target that hides is coasted near where it
        vanished; 0 turns it off.
    stitch_noise_m2_s3 : float, m^2/s^3
        A track confirmed in a dwell continues a coasting track (takes its id;
        the coasting one is deleted) when its position falls in the coasting
        track's gate widened by a white-noise acceleration of this spectral
        density over the time since its last detection (a target that turned
        or dashed off and was picked up again); 0 turns it off.
    initial_speed_sigma_m_s : float, m/s
        One-sigma velocity prior (each axis) of a track started from one detection.
    range_rate : {"update", "gate", "ignore"}
        What a detection's range rate does: a measurement of the Kalman
        update and a term of the gate ("update"), a term of the gate only,
        or nothing.
    feed_position_sigma_m : float, m
        Position sigma (each axis) of an id-bearing report without a covariance.
    feed_velocity_sigma_m_s : float, m/s
        Velocity sigma (each axis) of an id-bearing report that gives a velocity.
    feed_timeout_s : float, s
        An id-bearing track not reported for this long is deleted (the
        config's ``tracks.timeout_s``).
    id_base : int
        First id given to a track the tracker starts (feed ids are kept as they are).
    """

    gate_probability: float = 0.999
    detection_probability: float = 0.9
    clutter_per_km2: float = 100.0
    confirm_m: int = 3
    confirm_n: int = 5
    confirm_score: float = 3.0
    coast_s: float = 30.0
    coast_predict_s: float | None = None
    process_noise_m2_s3: float = 0.1
    maneuver_noise_m2_s3: float = 0.0
    stop_probability: float = 0.0
    stitch_noise_m2_s3: float = 20.0
    initial_speed_sigma_m_s: float = 10.0
    range_rate: Literal["update", "gate", "ignore"] = "update"
    feed_position_sigma_m: float = 5.0
    feed_velocity_sigma_m_s: float = 1.0
    feed_timeout_s: float = 10.0
    id_base: int = 1_000_000_000

    def __post_init__(self) -> None:
        if not 0.0 < self.gate_probability < 1.0:
            raise ValueError(f"gate_probability {self.gate_probability:g} must be in (0, 1)")
        if not 0.0 < self.detection_probability < 1.0:
            raise ValueError(f"detection_probability {self.detection_probability:g} must be in (0, 1)")
        if not 1 <= self.confirm_m <= self.confirm_n:
            raise ValueError(f"confirm_m {self.confirm_m} must be between 1 and confirm_n ({self.confirm_n})")
        if self.coast_predict_s is not None and not self.coast_predict_s >= 0.0:
            raise ValueError(f"coast_predict_s {self.coast_predict_s:g} must not be negative")
        if not 0.0 <= self.stop_probability < 1.0:
            raise ValueError(f"stop_probability {self.stop_probability:g} must be in [0, 1)")
        if self.stitch_noise_m2_s3 < 0.0:
            raise ValueError(f"stitch_noise_m2_s3 {self.stitch_noise_m2_s3:g} must not be negative")
        if self.maneuver_noise_m2_s3 < 0.0:
            raise ValueError(f"maneuver_noise_m2_s3 {self.maneuver_noise_m2_s3:g} must not be negative")
        if self.range_rate not in ("update", "gate", "ignore"):
            raise ValueError(f"range_rate {self.range_rate!r} is not one of update, gate, ignore")


@dataclass(frozen=True, slots=True, kw_only=True)
class TrackSettings:
    """The GMTI feed (``tracks:`` in the config).

    Attributes
    ----------
    timeout_s : float
        Tracks with feed ids not updated for this long are dropped (the
        tracker's ``feed_timeout_s``; tracks the tracker starts coast for its
        ``coast_s``).
    gate_m : float
        No longer used: the tracker gates reports without an id statistically
        (``tracker.gate_probability``); accepted so that configs keep loading.
    allow : tuple of str or None
        Sender addresses or networks accepted (None: any).
    max_datagram_bytes : int
    rate_limit_lines_s : float
    """

    timeout_s: float = 10.0
    gate_m: float = 30.0
    allow: tuple[str, ...] | None = None
    max_datagram_bytes: int = 65_507
    rate_limit_lines_s: float = 20_000.0
    tracker: TrackerSettings = field(default_factory=TrackerSettings)

    def __post_init__(self) -> None:
        # one key for how long a feed id lives: tracks.timeout_s is the tracker's feed_timeout_s
        if self.tracker.feed_timeout_s != self.timeout_s:
            object.__setattr__(self, "tracker", replace(self.tracker, feed_timeout_s=self.timeout_s))


@dataclass(frozen=True, slots=True, kw_only=True)
class DaemonSettings:
    """The planning loop (``daemon:`` in the config); see :class:`gcs_planner.daemon.DaemonOptions`.

    ``take_over``: replace a mission found on an aircraft that this ground
    station did not upload (False: leave that aircraft alone).
    ``radius_correction``: measure the radius each aircraft flies over a lap
    and command a corrected one (:mod:`gcs_planner.planning.radius`).
    ``point_cameras``: aim every aircraft's camera from the tracks (Gimbal
    Protocol v2 or DO_SET_ROI_LOCATION; False: never command a camera).
    ``mission_record``: the file recording what it uploaded
    (:mod:`gcs_planner.app.mission_record`), resolved against the config's
    folder; None: the default, ``$XDG_STATE_HOME/gcs-planner/missions.json``.
    """

    verify_uploads: bool = True
    replan_track_change: float = 0.3
    replan_on_loss: bool = True
    circle_tolerance_m: float = 15.0
    upload_timeout_s: float = 1.5
    upload_retries: int = 5
    upload_attempts: int = 4
    take_over: bool = True
    mission_record: str | None = None
    radius_correction: bool = True
    point_cameras: bool = True


@dataclass(frozen=True, slots=True, kw_only=True)
class WebSettings:
    """The live web map (``web:`` in the config; :mod:`gcs_planner.web`).

    ``tile_url``: a map tile URL template (``https://tile.example/{z}/{x}/{y}.png``)
    drawn under the map for users who have a tile server; None (the default):
    no tiles, the page loads nothing from anywhere but the planner.
    """

    tile_url: str | None = None
