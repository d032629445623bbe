"""The exception tree of gcs-planner.

Every error the project raises on purpose derives from :class:`GcsPlannerError`,
so the CLI can turn any of them into a one-line message and exit status 2
instead of a traceback::

    GcsPlannerError
    ├── ConfigError          a config file is missing, unreadable or invalid
    ├── InputError           bad data handed to a pure function (NaN, wrong shape)
    ├── PlanningError        the planner cannot produce a plan from valid input
    ├── LinkError            a MAVLink link cannot be opened or used
    │   └── SigningKeyError  a MAVLink 2 signing key cannot be loaded
    ├── ControlError         an operator's control request cannot be carried out
    ├── WebError             the live web map cannot start (address in use, a bad --web-token file)
    └── SitlError            the built-in simulator cannot start or run
"""

from __future__ import annotations

__all__ = [
    "ConfigError",
    "ConfigProblem",
    "ControlError",
    "GcsPlannerError",
    "InputError",
    "LinkError",
    "PlanningError",
    "SigningKeyError",
    "SitlError",
    "WebError",
]

from dataclasses import dataclass


class GcsPlannerError(Exception):
    """Base of every error gcs-planner raises deliberately."""


@dataclass(frozen=True, slots=True, kw_only=True)
class ConfigProblem:
    """One problem found in a config file.

    Attributes
    ----------
    path : str
        Key path inside the document, e.g. ``vehicles[1].speed_m_s``; empty for
        problems with the whole file.
    message : str
        What is wrong, e.g. ``45 is above airframe.speed_max_m_s (30)``.
    line : int or None
        1-based line of the offending key in the file, when known.
    """

    path: str
    message: str
    line: int | None = None

    def render(self, source: str) -> str:
        where = f"{source}: {self.path}: " if self.path else f"{source}: "
        suffix = f" (line {self.line})" if self.line is not None else ""
        return f"{where}{self.message}{suffix}"


class ConfigError(GcsPlannerError):
    """A config file cannot be used.

    Parameters
    ----------
    source : str
        The file name as the user gave it.
    problems : sequence of ConfigProblem
        Every problem found; the message lists them one per line.
    """

    def __init__(self, source: str, problems: list[ConfigProblem] | tuple[ConfigProblem, ...]):
        self.source = source
        self.problems = tuple(problems)
        super().__init__("\n".join(p.render(source) for p in self.problems))


class InputError(GcsPlannerError, ValueError):
    """Arrays or values handed to a pure function are unusable (NaN, wrong shape)."""


class PlanningError(GcsPlannerError):
    """A plan cannot be built from otherwise valid input."""


class LinkError(GcsPlannerError):
    """A MAVLink link cannot be opened or used (bad connection string, socket error)."""


class SigningKeyError(LinkError):
    """A MAVLink 2 signing key cannot be loaded (missing file, wrong length, not hex).

    The message names the file or the problem, never the key's characters.
    """


class SitlError(GcsPlannerError):
    """The built-in simulator cannot start or run (bad settings, ports in use)."""


class ControlError(GcsPlannerError):
    """An operator's control request (the web page's controls) names no such aircraft or track, or is not allowed."""


class WebError(GcsPlannerError):
    """The live web map cannot start: its address cannot be bound, or its token file is missing or empty."""
