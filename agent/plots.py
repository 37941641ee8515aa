"""PNG charts: the paper's Fig. 5 (training) and a Table II bar chart (evaluation).

matplotlib is imported inside each function with the Agg backend, so importing this module
costs nothing and never needs a display.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any


def _pyplot() -> Any:
    from agent.mplconfig import ensure_config_dir

    ensure_config_dir()  # a read-only HOME (the container's root) would make matplotlib warn
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_training(
    rows: Sequence[Mapping[str, Any]], path: Path, series: Sequence[str] | None = None
) -> Path:
    """Mean speed and lane changes per training episode (Fig. 5 of the paper). `series` names
    each row's group (a curriculum's traffic profile): one line per group, with a legend."""
    plt = _pyplot()
    labels = list(series) if series is not None else [""] * len(rows)
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    groups = list(dict.fromkeys(labels))
    colours = ("tab:red", "tab:blue") if len(groups) == 1 else (None, None)
    for group in groups:
        mine = [r for r, label in zip(rows, labels, strict=True) if label == group]
        episodes = [int(r["episode"]) + 1 for r in mine]
        top.plot(episodes, [float(r["avg_speed_mph"]) for r in mine], color=colours[0], label=group)
        bottom.plot(episodes, [int(r["lane_changes"]) for r in mine], color=colours[1], label=group)
    if len(groups) > 1:
        top.legend(title="traffic", fontsize="small")
    top.set_ylabel("average speed (MPH)")
    top.grid(alpha=0.3)
    bottom.set_ylabel("lane changes")
    bottom.set_xlabel("episode")
    bottom.grid(alpha=0.3)
    fig.suptitle("Rule-based DQN during training")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_evaluation(policies: Mapping[str, Mapping[str, Any]], path: Path) -> Path:
    """Average speed, lane changes and safety rate per policy, with 95% intervals."""
    plt = _pyplot()
    names = list(policies)
    panels = (
        ("avg_speed_mph", "average speed (MPH)"),
        ("avg_lane_changes", "lane changes per lap"),
        ("safety_rate", "safety rate"),
    )
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.6))
    for axis, (key, label) in zip(axes, panels, strict=True):
        values = [float(policies[n][key]) for n in names]
        low = [values[i] - float(policies[n][f"{key}_ci95"][0]) for i, n in enumerate(names)]
        high = [float(policies[n][f"{key}_ci95"][1]) - values[i] for i, n in enumerate(names)]
        axis.bar(names, values, yerr=[low, high], capsize=4, color="tab:gray")
        axis.set_title(label)
        axis.tick_params(axis="x", rotation=30)
        if key == "avg_speed_mph":
            axis.set_ylim(min(values) - 3, 50)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
