"""Table II of the paper, with intervals: run each policy for N laps on evaluation seeds and
summarise average speed, lane changes per lap and safety rate (share of laps without a
collision), plus the monitor incidents and the safety check's vetoes and aborts.

The laps themselves come from `agent.rollout.run_lap` (in-process, the same controller the
bridge uses); this module only chooses seeds (agent/seeds.py: never a training seed) and does
the statistics, the Markdown table and the JSON record.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from agent.seeds import eval_seed
from agent.stats import mean_ci95, wilson_ci95

DEFAULT_POLICIES = ("random", "rule-based", "dqn", "rule-based-dqn")
INCIDENT_KINDS = ("max_accel", "max_jerk", "speed_limit", "out_of_lane", "collision")
PAPER_TABLE_II = {
    "random": (44.59, 152.60, 0.6),
    "rule-based": (45.22, 8.40, 0.6),
    "dqn": (46.16, 37.40, 0.2),
    "rule-based-dqn": (46.99, 8.80, 0.8),
    # The shipped model of `lanechange train --preset paper` under the same safety check.
    "paper-rule-based-dqn": (46.99, 8.80, 0.8),
}

LapRunner = Callable[[str, int], Mapping[str, Any]]
"""(policy name, simulator seed) -> one lap summary: avg_speed_mph, lane_changes,
completed_lap, collisions, incidents {kind: count}, and optionally vetoes."""


def _ci(values: Sequence[float]) -> tuple[float, list[float]]:
    mean, (low, high) = mean_ci95(values)
    return mean, [low, high]


def summarise(laps: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """One policy's Table II row (plus incidents and vetoes) from its lap summaries."""
    n = len(laps)
    speed, speed_ci = _ci([float(lap["avg_speed_mph"]) for lap in laps])
    changes, changes_ci = _ci([float(lap["lane_changes"]) for lap in laps])
    vetoes, vetoes_ci = _ci([float(lap.get("vetoes", 0)) for lap in laps])
    aborts, aborts_ci = _ci([float(lap.get("aborts", 0)) for lap in laps])
    safe = sum(1 for lap in laps if int(lap["collisions"]) == 0)
    safety, safety_ci = wilson_ci95(safe, n)
    incidents = {
        kind: sum(int(lap.get("incidents", {}).get(kind, 0)) for lap in laps)
        for kind in INCIDENT_KINDS
    }
    return {
        "episodes": n,
        "avg_speed_mph": round(speed, 3),
        "avg_speed_mph_ci95": [round(v, 3) for v in speed_ci],
        "avg_lane_changes": round(changes, 3),
        "avg_lane_changes_ci95": [round(v, 3) for v in changes_ci],
        "safety_rate": round(safety, 4),
        "safety_rate_ci95": [round(v, 4) for v in safety_ci],
        "completed_laps": sum(1 for lap in laps if lap["completed_lap"]),
        "incidents": incidents,
        "incidents_total": sum(incidents.values()),
        "avg_vetoes": round(vetoes, 3),
        "avg_vetoes_ci95": [round(v, 3) for v in vetoes_ci],
        "avg_aborts": round(aborts, 3),
        "avg_aborts_ci95": [round(v, 3) for v in aborts_ci],
        "laps": [dict(lap) for lap in laps],
    }


def evaluate(
    policies: Sequence[str],
    episodes: int,
    seed: int,
    run_lap: LapRunner,
    on_lap: Callable[[str, int, Mapping[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Every policy on the same evaluation seeds; returns {"policies": {...}, "seeds": [...]}."""
    seeds = [eval_seed(seed, lap) for lap in range(episodes)]
    results: dict[str, Any] = {}
    for name in policies:
        laps = []
        for sim_seed in seeds:
            lap = dict(run_lap(name, sim_seed))
            lap["sim_seed"] = sim_seed
            laps.append(lap)
            if on_lap is not None:
                on_lap(name, sim_seed, lap)
        results[name] = summarise(laps)
    return {"policies": results, "seeds": seeds}


def _pm(value: float, ci: Sequence[float]) -> str:
    return f"{value:.2f} ± {(ci[1] - ci[0]) / 2:.2f}"


# A checked policy and the same network without the check: the speed the check costs.
UNCHECKED_TWIN = {"rule-based-dqn": "dqn"}


def check_cost_mph(policies: Mapping[str, Mapping[str, Any]], name: str) -> float | None:
    """Average speed of the unchecked twin minus this policy's (None: no twin evaluated)."""
    twin = UNCHECKED_TWIN.get(name)
    if twin is None or twin not in policies:
        return None
    return float(policies[twin]["avg_speed_mph"]) - float(policies[name]["avg_speed_mph"])


def markdown_table(policies: Mapping[str, Mapping[str, Any]], paper: bool = True) -> str:
    """Table II as Markdown: mean ± half-width of the 95% interval; the paper's figures beside.
    The check's cost: vetoes and aborts per lap, and the speed lost against the unchecked
    network (`check cost`, when both rule-based-dqn and dqn were run)."""
    header = (
        "| policy | avg speed (MPH) | lane changes / lap | safety rate | incidents | vetoes / lap |"
        " aborts / lap | check cost (MPH) |"
    )
    if paper:
        header += " paper (MPH / changes / safety) |"
    lines = [header, "|" + "|".join("---" for _ in range(header.count("|") - 1)) + "|"]
    for name, row in policies.items():
        low, high = row["safety_rate_ci95"]
        cells = [
            name,
            _pm(row["avg_speed_mph"], row["avg_speed_mph_ci95"]),
            _pm(row["avg_lane_changes"], row["avg_lane_changes_ci95"]),
            f"{row['safety_rate']:.2f} [{low:.2f}, {high:.2f}]",
            str(row["incidents_total"]),
            _pm(row["avg_vetoes"], row["avg_vetoes_ci95"]),
            _pm(row.get("avg_aborts", 0.0), row.get("avg_aborts_ci95", [0.0, 0.0])),
            "" if (cost := check_cost_mph(policies, name)) is None else f"{cost:.2f}",
        ]
        if paper:
            ref = PAPER_TABLE_II.get(name)
            cells.append(f"{ref[0]:.2f} / {ref[1]:.1f} / {ref[2]:.1f}" if ref else "")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def make_lap_runner(
    map_path: Any = None,
    traffic: str = "udacity",
    ticks_per_cycle: int = 1,
    model_path: Any = None,
    external: Mapping[str, tuple[Callable[[], Any], bool]] | None = None,
) -> LapRunner:
    """In-process laps for the four Table II policies (and keep-lane): the planner's own policies
    through `agent.rollout`, the DQN ones with the model loaded once (the shipped one when
    `model_path` is None); `dqn` runs without the safety check, `rule-based-dqn` with it.
    `external` maps other names (a user's `package.module:Name`, `sb3:PATH`) to a policy
    builder and whether the safety check applies."""
    from agent.model_io import PAPER_MODEL
    from agent.policy import DQNPolicy
    from agent.rollout import load_track, make_controller, run_lap
    from planner.config import PlannerConfig
    from planner.lane_controller import LaneChangeController

    dqn_policy: list[DQNPolicy] = []
    paper_policy: list[DQNPolicy] = []

    def runner(name: str, sim_seed: int) -> Mapping[str, Any]:
        if external and name in external:
            build, safety = external[name]
            controller = LaneChangeController(
                load_track(map_path), build(), PlannerConfig(), safety_check=safety
            )
        elif name == "paper-rule-based-dqn":
            if not paper_policy:
                paper_policy.append(DQNPolicy.from_file(PAPER_MODEL))
            controller = LaneChangeController(
                load_track(map_path), paper_policy[0], PlannerConfig(), safety_check=True
            )
        elif name in ("dqn", "rule-based-dqn"):
            if not dqn_policy:
                dqn_policy.append(DQNPolicy.from_file(model_path))
            controller = LaneChangeController(
                load_track(map_path),
                dqn_policy[0],
                PlannerConfig(),
                safety_check=name == "rule-based-dqn",
            )
        else:
            controller = make_controller(name, map_path, sim_seed)
        return run_lap(controller, map_path, traffic, sim_seed, ticks_per_cycle)

    return runner
