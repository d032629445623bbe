"""Numbers and names as an operator reads them (log lines, the live table, summaries).

:func:`num` formats a number and never shows a negative zero (``-0``, ``-0.0``):
a value that rounds to zero at the precision shown is printed as zero.  Groups
are named by :func:`~gcs_planner.model.group_label` (``3``,
``shared``, ``idle``), re-exported here.
"""

from __future__ import annotations

__all__ = ["group_label", "num", "nums"]

from collections.abc import Iterable

from .model import group_label


def num(x: float, spec: str = ".0f") -> str:
    """``format(x, spec)`` without a negative zero.

    Parameters
    ----------
    x : float
    spec : str
        A format spec for a float (``".0f"``, ``"+.1f"``, ``".3g"``).

    Examples
    --------
    >>> num(-0.3), num(-0.04, ".1f"), num(-0.2, "+.0f"), num(-1.6)
    ('0', '0.0', '+0', '-2')
    """
    text = format(x, spec)
    if text.lstrip().startswith("-"):
        try:
            zero = float(text) == 0.0
        except ValueError:
            return text
        if zero:
            return format(0.0, spec)
    return text


def nums(xs: Iterable[float], spec: str = ".0f", sep: str = ", ") -> str:
    """Several numbers with :func:`num`, joined by ``sep``."""
    return sep.join(num(float(x), spec) for x in xs)
