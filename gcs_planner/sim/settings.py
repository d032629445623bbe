"""Settings of the closed-loop Monte Carlo (frozen).

The headline scenario is fixed by issue 7: random cities of at least 40
buildings (footprints 10 to 60 m across, heights uniform in 5 to 50 m, streets
of at least 8 m), the camera of the config (120 degrees, 800 m in
``configs/paper.yaml``) and the aircraft at the configured altitude.
"""

from __future__ import annotations

__all__ = ["EvasionTrigger", "Guidance", "MonteCarloSettings", "RandomCitySpec"]

from dataclasses import dataclass, field
from typing import Literal

from gcs_planner.settings import DaemonSettings, TrackerSettings
from sitl.settings import SitlSettings

Guidance = Literal["mission", "tree"]
EvasionTrigger = Literal["nadir", "camera"]


@dataclass(frozen=True, slots=True, kw_only=True)
class RandomCitySpec:
    """A seeded random city per map (as the config's ``city.random``).

    Attributes
    ----------
    count : int
        Buildings per map.
    height_m, size_m : (lo, hi) float, m
    street_m : float, m
    """

    count: int = 40
    height_m: tuple[float, float] = (5.0, 50.0)
    size_m: tuple[float, float] = (10.0, 60.0)
    street_m: float = 8.0


@dataclass(frozen=True, slots=True, kw_only=True)
class MonteCarloSettings:
    """What one Monte Carlo run does.

    Attributes
    ----------
    maps : int
        Number of random maps.
    minutes : float
        Simulated time per map.
    seed : int
        Run seed; map ``k`` draws everything from ``SeedSequence(seed, spawn_key=(k,))``.
    guidance : "mission" or "tree"
        ``mission``: the planner's missions are uploaded and flown in AUTO by
        the SITL autopilot (ArduPlane-like L1 guidance); ``tree``: the paper's
        tree-search law towards the assigned circle, applied every ``dt``.
    city : RandomCitySpec
    targets_inside : int
        Targets inside the operational area on average (the paper: about 200).
    population_margin_m : float
        Targets live on free ground in the area grown by this margin and move
        in and out of it.
    inside_share : float
        The share of the population inside the area on average, so that the
        population is ``targets_inside / inside_share``.  Calibrated on the
        headline scenario: 0.64 (uniform spread would give 0.40 at a 150 m
        margin, but evasive targets hide behind the buildings, which stand
        inside the area, and wandering targets avoid crossing the city).
    evasion_trigger : "nadir" or "camera"
        What makes an evasive target flee (it replaces ``sitl.targets.evasion_trigger``
        in the run; :func:`gcs_planner.sim.cli.montecarlo_settings` takes the
        config's unless ``--evasion-trigger`` is given): ``camera``, being inside
        a camera's field of view as really pointed (the boresight the gimbal
        reached), or ``nadir``, as if every camera looked straight down (the
        model before issue 16).
    targets_update_hz : float
        Target motion rate (the world's step).
    random_headings : bool
        Start every aircraft with a random heading (the paper's section 4).
    snapshots : int
        Maps (the first ones) that get a ``maps/map-NNN.png`` snapshot.
    sitl : SitlSettings
        The config's ``sitl:`` section: the simulated aircraft, the targets'
        motion and the GMTI sensor (the runtime configuration's ``sitl``; the
        link settings and the signing key never reach the workers).
    circle_tolerance_m : float, m
        The config's ``daemon.circle_tolerance_m``: a new plan's circle this
        close to the flown one is not uploaded again (as the daemon does).
    tracker : TrackerSettings
        The config's ``tracks.tracker``: the multi-target tracker between the
        GMTI feed and the planner, as in the daemon.
    """

    maps: int = 100
    minutes: float = 10.0
    seed: int = 1
    guidance: Guidance = "mission"
    city: RandomCitySpec = field(default_factory=RandomCitySpec)
    targets_inside: int = 200
    population_margin_m: float = 150.0
    inside_share: float = 0.64
    evasion_trigger: EvasionTrigger = "camera"
    targets_update_hz: float = 2.0
    random_headings: bool = True
    snapshots: int = 3
    sitl: SitlSettings = field(default_factory=SitlSettings)
    circle_tolerance_m: float = DaemonSettings().circle_tolerance_m
    tracker: TrackerSettings = field(default_factory=TrackerSettings)

    @property
    def seconds(self) -> int:
        """Whole simulated seconds per map."""
        return int(round(60.0 * self.minutes))
