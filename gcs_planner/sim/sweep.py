"""``gcs-planner montecarlo --sweep KEY=V1,V2,...``: the Monte Carlo over a grid of cells (issue 17).

Every cell of the cross product of the swept keys' values is run twice on the
same maps (the same seed and map indices): in paper mode (``planner.preset:
paper``, flown with guidance ``tree``, as README's paper-mode comparison) and
with the defaults (the config as written, guidance ``mission``).  All cells'
maps go to the workers (local or Dask) together.  This module parses the
keys, lays out the cells and writes the documents (``sweep.json``,
``sweep.md``); :func:`gcs_planner.sim.plots.plot_sweep` draws ``sweep.png``.
"""

from __future__ import annotations

__all__ = [
    "MODES",
    "SWEEP_KEYS",
    "SweepAction",
    "SweepRun",
    "cell_pairs",
    "parse_sweep",
    "run_sweep",
    "sweep_cells",
    "sweep_document",
    "sweep_markdown",
]

import argparse
import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from gcs_planner.cli_args import bounded_float, bounded_int
from gcs_planner.scenario import Scenario
from gcs_planner.text import num

from .fleet import MAX_AIRCRAFT
from .metrics import summarise
from .montecarlo import MapResult
from .runner import MapJob, run_jobs
from .settings import MonteCarloSettings

Mode = Literal["paper", "defaults"]

MODES: dict[Mode, str] = {
    "paper": "tree",  # planner.preset: paper, flown by the paper's tree law
    "defaults": "mission",  # the config as written, its missions flown in AUTO
}
"""The two modes of every cell and the guidance each is flown with."""


def _choice(*names: str) -> Callable[[str], str]:
    def parse(text: str) -> str:
        if text not in names:
            raise argparse.ArgumentTypeError(f"must be one of {', '.join(names)}, got {text!r}")
        return text

    return parse


SWEEP_KEYS: dict[str, tuple[str, Callable[[str], Any]]] = {
    "buildings": ("buildings", bounded_int(0)),
    "fov": ("fov", bounded_float(0.0, 180.0)),
    "evasion": ("evasion_trigger", _choice("none", "nadir", "camera")),
    "sensor": ("sensor", _choice("legacy", "radar")),
    "gimbal": ("gimbal", _choice("slew", "ideal")),
    "aircraft": ("aircraft", bounded_int(1, MAX_AIRCRAFT)),
    "targets": ("targets", bounded_int(1)),
}
"""Swept key: (the ``montecarlo`` option it replaces, as ``argparse.Namespace`` attribute; its value parser)."""


def parse_sweep(text: str) -> tuple[str, tuple[Any, ...]]:
    """One ``--sweep`` argument, ``KEY=V1,V2,...``: the key and its values (an ``argparse`` type).

    Raises
    ------
    argparse.ArgumentTypeError
        No ``=``, an unknown key, an empty or repeated value, or a value its key refuses (named in the message).
    """
    key, sep, rest = text.partition("=")
    key = key.strip()
    if not sep:
        raise argparse.ArgumentTypeError(f"expected KEY=V1,V2,..., got {text!r}")
    if key not in SWEEP_KEYS:
        raise argparse.ArgumentTypeError(f"unknown key {key!r} in {text!r} (keys: {', '.join(SWEEP_KEYS)})")
    parse = SWEEP_KEYS[key][1]
    values: list[Any] = []
    for item in rest.split(","):
        item = item.strip()
        if not item:
            raise argparse.ArgumentTypeError(f"{key}: empty value in {text!r}")
        try:
            value = parse(item)
        except argparse.ArgumentTypeError as exc:
            raise argparse.ArgumentTypeError(f"{key}={item}: {exc}") from None
        if value in values:
            raise argparse.ArgumentTypeError(f"{key}: {item} given twice in {text!r}")
        values.append(value)
    return key, tuple(values)


class SweepAction(argparse.Action):
    """``--sweep``, repeatable: collects ``(key, values)`` and refuses a key swept twice."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        sweeps = list(getattr(namespace, self.dest, None) or [])
        key, vals = values
        if any(k == key for k, _ in sweeps):
            parser.error(f"argument --sweep: key {key!r} swept twice (give all its values in one --sweep {key}=V1,V2,...)")
        sweeps.append((key, vals))
        setattr(namespace, self.dest, sweeps)


def sweep_cells(sweeps: Sequence[tuple[str, Sequence[Any]]]) -> list[dict[str, Any]]:
    """The cells: the cross product of the keys' values, the first key varying slowest."""
    keys = [k for k, _ in sweeps]
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*(v for _, v in sweeps))]


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class SweepRun:
    """One cell in one mode: what runs its maps.

    Attributes
    ----------
    values : dict of str to value
        The cell's value of every swept key.
    mode : "paper" or "defaults"
    scenario : Scenario
    settings : MonteCarloSettings
        Its ``guidance`` is the mode's (:data:`MODES`).
    """

    values: dict[str, Any]
    mode: Mode
    scenario: Scenario
    settings: MonteCarloSettings


def run_sweep(
    runs: Sequence[SweepRun], *, workers: int | None = None, scheduler: str | None = None,
    on_result: Callable[[MapResult], None] | None = None,
) -> list[list[MapResult]]:
    """Every run's maps, all submitted together; returns each run's results in map order."""
    jobs = [MapJob(base=r.scenario, settings=r.settings, index=i) for r in runs for i in range(r.settings.maps)]
    flat = run_jobs(jobs, workers=workers, scheduler=scheduler,
                    on_result=None if on_result is None else (lambda _, res: on_result(res)))
    out, k = [], 0
    for r in runs:
        out.append(flat[k:k + r.settings.maps])
        k += r.settings.maps
    return out


def _finite(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def _cell_record(run: SweepRun, results: list[MapResult]) -> dict[str, Any]:
    s = run.settings
    summary = summarise(results[0].t_s, np.stack([r.fraction for r in results]))
    losses = [r.separation.separation_losses if r.separation else 0 for r in results]
    minima = [r.separation.min_separation_m for r in results if r.separation and r.separation.min_separation_m is not None]
    return {
        "values": dict(run.values),
        "mode": run.mode,
        "guidance": s.guidance,
        "maps": len(results),
        "map_indices": [r.index for r in results],
        "minutes": s.minutes,
        "seed": s.seed,
        "mean": _finite(summary.mean),
        "std": _finite(summary.std),
        "lower_3sigma": _finite(summary.lower_3sigma),
        "per_map_mean": [_finite(v) for v in summary.per_map_mean],
        "built_fraction": float(np.mean([r.built_fraction for r in results])),
        "targets_inside": float(np.mean([np.mean(r.n_inside) for r in results])),
        "aircraft": len(run.scenario.vehicles),
        "groups": run.scenario.planner.groups,
        "fov_deg": run.scenario.camera.fov_deg,
        "buildings": s.city.count,
        "evasion": "none" if s.sitl.targets.evasion == "none" else s.evasion_trigger,
        "sensor": s.sitl.gmti.model,
        "plans": sum(r.plans for r in results),
        "plan_failures": sum(r.plan_failures for r in results),
        "separation_losses": int(sum(losses)),
        "min_separation_m": min(minima) if minima else None,
        "cpu_s": float(sum(sum(r.timing_s.values()) for r in results)),
    }


def sweep_document(
    sweeps: Sequence[tuple[str, Sequence[Any]]], runs: Sequence[SweepRun], results: Sequence[list[MapResult]], *,
    config: str, wall_s: float, versions: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The ``sweep.json`` document (README, "Sweeps"): one record per cell and mode, in cell order."""
    first = runs[0].settings
    return {
        "keys": [k for k, _ in sweeps],
        "values": {k: list(v) for k, v in sweeps},
        "maps": first.maps,
        "minutes": first.minutes,
        "seed": first.seed,
        "config": config,
        "modes": {"paper": "planner.preset: paper (the preset's keys taken out of the config), guidance tree",
                  "defaults": "the config as written, guidance mission"},
        "lower_3sigma": "mean - 3 std over every (map, second) sample, as summary.json's",
        "cells": [_cell_record(r, res) for r, res in zip(runs, results, strict=True)],
        "wall_s": wall_s,
        **({"versions": versions} if versions is not None else {}),
    }


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x + 0.0:.1f}%".replace("-0.0%", "0.0%")


def _value(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def cell_pairs(doc: dict[str, Any]) -> list[tuple[dict[str, Any], dict[str, Any], dict[str, Any]]]:
    """``(values, paper record, defaults record)`` per cell of a ``sweep.json`` document, in cell order."""
    by: dict[tuple[Any, ...], dict[str, dict[str, Any]]] = {}
    for rec in doc["cells"]:
        key = tuple(rec["values"][k] for k in doc["keys"])
        by.setdefault(key, {"values": rec["values"]})[rec["mode"]] = rec
    return [(d["values"], d["paper"], d["defaults"]) for d in by.values()]


def sweep_markdown(doc: dict[str, Any]) -> str:
    """``sweep.md``: one row per cell; paper mode's and the defaults' mean and 3-sigma lower bound and the gain."""
    keys = doc["keys"]
    head = [*keys, "built up", "paper mode (tree) mean", "3-sigma", "defaults (mission) mean", "3-sigma", "gain"]
    lines = [
        f"{doc['maps']} maps x {doc['minutes']:g} min per cell and mode, seed {doc['seed']}, the same maps for both "
        f"modes; {doc['config']}; 3-sigma: the lower bound mean - 3 std; gain: defaults - paper mode on the mean, points.",
        "",
        "| " + " | ".join(head) + " |",
        "| " + " | ".join("---" for _ in head) + " |",
    ]
    for values, p, d in cell_pairs(doc):
        gain = "-" if p["mean"] is None or d["mean"] is None else num(100 * (d['mean'] - p['mean']), '+.1f')
        row = [*(_value(values[k]) for k in keys), _pct(d["built_fraction"]), _pct(p["mean"]), _pct(p["lower_3sigma"]),
               _pct(d["mean"]), _pct(d["lower_3sigma"]), gain]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"
