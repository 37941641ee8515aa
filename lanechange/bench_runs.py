"""Medians over repeated benchmark runs: one figures object from several.

`lanechange bench --runs N` runs the chosen benchmarks N times in turn (round robin, so a slow
spell of a shared machine falls on every benchmark alike) and reports, for every number, the
median of its N values, with the values themselves beside it. Pure functions of the figures.
"""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from typing import Any


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def median_figures(runs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The first run's shape with every numeric leaf replaced by its median over `runs`
    (None where a run lacks it or gave None); lists, strings and flags are the first run's."""
    if not runs:
        raise ValueError("median_figures needs at least one run")
    first = runs[0]
    out: dict[str, Any] = {}
    for key, value in first.items():
        others = [run.get(key) for run in runs]
        if isinstance(value, dict):
            out[key] = median_figures([v if isinstance(v, dict) else {} for v in others])
        elif _is_number(value):
            numbers = [
                float(v) for v in others if isinstance(v, int | float) and not isinstance(v, bool)
            ]
            if len(numbers) < len(runs):
                out[key] = None
            else:
                middle = statistics.median(numbers)
                out[key] = round(middle, 4) if isinstance(value, float) else middle
        else:
            out[key] = value
    return out


def spread(runs: Sequence[dict[str, Any]], prefix: str = "") -> dict[str, list[Any]]:
    """Every numeric leaf's values, run by run, under its dotted path (e.g.
    `plan_ms.p99`): what the medians were taken over."""
    if not runs:
        return {}
    out: dict[str, list[Any]] = {}
    for key, value in runs[0].items():
        path = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(spread([r.get(key) or {} for r in runs], prefix=f"{path}."))
        elif _is_number(value):
            out[path] = [r.get(key) for r in runs]
    return out
