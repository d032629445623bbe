"""Argument types of the command lines (``gcs-planner``, ``gcs-planner montecarlo``, ``gcs-sitl``).

Every numeric option is parsed by one of these, so a negative seed, a zero
speed-up or a NaN duration is refused while the arguments are read, with exit
status 2 and one line naming the option, the value and what it must be; never
a traceback from deep inside the simulator or numpy.  :class:`OneLineParser`
prints argparse's errors as that one line (and where ``--help`` is).
"""

from __future__ import annotations

__all__ = [
    "OneLineParser",
    "bounded_float",
    "bounded_int",
    "positive_float",
    "seed",
]

import argparse
import math
import sys
from collections.abc import Callable
from typing import NoReturn


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line on stderr and exit status 2.

    ``PROG: error: MESSAGE (see PROG --help)``; sub-parsers made with
    ``add_subparsers().add_parser`` are of this class too.
    """

    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f"{self.prog}: error: {message} (see {self.prog} --help)\n")
        raise SystemExit(2)


def _number(text: str, kind: type[int] | type[float]) -> int | float:
    try:
        value = kind(text)
    except ValueError:
        word = "a whole number" if kind is int else "a number"
        raise argparse.ArgumentTypeError(f"must be {word}, got {text!r}") from None
    if isinstance(value, float) and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def seed(text: str) -> int:
    """A random seed: a whole number >= 0 (what ``numpy.random.default_rng`` accepts)."""
    value = int(_number(text, int))
    if value < 0:
        raise argparse.ArgumentTypeError(f"a seed must be a whole number >= 0, got {text}")
    return value


def bounded_int(low: int, high: int | None = None) -> Callable[[str], int]:
    """A parser of whole numbers in ``[low, high]`` (no upper bound when ``high`` is None)."""

    def parse(text: str) -> int:
        value = int(_number(text, int))
        if value < low or (high is not None and value > high):
            span = f">= {low}" if high is None else f"in {low}..{high}"
            raise argparse.ArgumentTypeError(f"must be a whole number {span}, got {text}")
        return value

    parse.__name__ = "whole number"
    return parse


def positive_float() -> Callable[[str], float]:
    """A parser of finite numbers > 0."""

    def parse(text: str) -> float:
        value = float(_number(text, float))
        if value <= 0:
            raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
        return value

    parse.__name__ = "number"
    return parse


def bounded_float(low: float, high: float, *, low_open: bool = True) -> Callable[[str], float]:
    """A parser of finite numbers in ``(low, high]`` (``[low, high]`` with ``low_open=False``)."""

    def parse(text: str) -> float:
        value = float(_number(text, float))
        if value > high or value < low or (low_open and value == low):
            span = f"{'(' if low_open else '['}{low:g}, {high:g}]"
            raise argparse.ArgumentTypeError(f"must be a number in {span}, got {text}")
        return value

    parse.__name__ = "number"
    return parse
