"""Closed-loop Monte Carlo of the planner (issue 7): maps, metrics, exports, plots and runners.

The same planner (:func:`gcs_planner.planning.pipeline.build_plan`), the same
SITL aircraft (:class:`sitl.sim.Simulation`), world and GMTI sensor as the
daemon and ``gcs-sitl``; no MAVLink sockets.
"""

from .metrics import Summary, summarise, visible_fraction
from .montecarlo import STAGES, MapResult, run_map
from .runner import run_maps
from .settings import MonteCarloSettings, RandomCitySpec

__all__ = ["STAGES", "MapResult", "MonteCarloSettings", "RandomCitySpec", "Summary", "run_map", "run_maps", "summarise", "visible_fraction"]
