"""The config: one YAML file -> a validated :class:`~gcs_planner.scenario.Scenario`
(the planning problem) and a :class:`~gcs_planner.config.runtime_config.RuntimeConfig`
(links, tracks, daemon, SITL).  The only package that reads YAML.

:mod:`~gcs_planner.config.loader` (the schema, validation and error messages),
:mod:`~gcs_planner.config.city_io` (mesh files), :mod:`~gcs_planner.config.runtime_config`.
"""

from __future__ import annotations

from .loader import Config, ConfigModel, config_from_mapping, load_config, load_scenario, scenario_from_mapping
from .runtime_config import RuntimeConfig

__all__ = ["Config", "ConfigModel", "RuntimeConfig", "config_from_mapping", "load_config", "load_scenario", "scenario_from_mapping"]
