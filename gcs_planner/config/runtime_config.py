"""The runtime configuration: links and signing, track feed, daemon loop, SITL.

What a config file says beside the planning problem
(:class:`~gcs_planner.scenario.Scenario`).  :func:`gcs_planner.config.load_config`
returns both as a :class:`Config`; the runtime assembly
(:func:`gcs_planner.runtime.build_daemon`), ``gcs-sitl``, the demo and the
Monte Carlo take the parts they need explicitly.  The Monte Carlo ships only
the scenario and the SITL's world settings to its workers, never the link
settings or the signing key.
"""

from __future__ import annotations

__all__ = ["Config", "RuntimeConfig"]

from dataclasses import dataclass, field

from ..scenario import Scenario
from ..settings import DaemonSettings, LinkSettings, TrackSettings, WebSettings
from sitl.settings import SitlSettings


@dataclass(frozen=True, slots=True, kw_only=True)
class RuntimeConfig:
    """The runtime sections of a config.

    Attributes
    ----------
    link : LinkSettings
        ``link:``, with the signing key (redacted in every ``repr``).
    tracks : TrackSettings
        ``tracks:``.
    daemon : DaemonSettings
        ``daemon:``.
    sitl : SitlSettings
        ``sitl:`` (start states, targets, GMTI sensor of the built-in SITL).
    web : WebSettings
        ``web:`` (the live web map).
    """

    link: LinkSettings = field(default_factory=LinkSettings)
    tracks: TrackSettings = field(default_factory=TrackSettings)
    daemon: DaemonSettings = field(default_factory=DaemonSettings)
    sitl: SitlSettings = field(default_factory=SitlSettings)
    web: WebSettings = field(default_factory=WebSettings)


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Config:
    """A loaded config file: the planning problem and the runtime configuration."""

    scenario: Scenario
    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)
