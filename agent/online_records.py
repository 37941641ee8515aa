"""Online learning's records: one episode's counters, its metrics row, and what is saved after
it (an atomic checkpoint in `lanechange train`'s layout, metrics.csv, the exported model).

The row and the save run as one episode-end job of the learning side (agent/online_worker.py),
after every transition of the episode has been stored, so the DQN counters in the row and the
checkpoint's weights and replay belong to the same moment.
"""

from __future__ import annotations

import csv
import io
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agent import checkpoint, model_io
from agent.dqn import DQN
from agent.replay import SplitReplayBuffer
from agent.train import METRIC_FIELDS as TRAIN_METRIC_FIELDS

MPS_TO_MPH = 2.23693629
# The columns shared with `lanechange train` (its resume rewrites these): all of train's but the
# ones only a mock simulator can know.
SIMULATOR_ONLY_FIELDS = ("sim_seed", "monitor_collisions", "monitor_incidents")
TRAIN_FIELDS = tuple(f for f in TRAIN_METRIC_FIELDS if f not in SIMULATOR_ONLY_FIELDS)
METRIC_FIELDS = (
    *TRAIN_FIELDS,
    "end_reason",
    "distance_m",
    "updates",
    "replay_size",
    "connections",
    "dropped_transitions",
)


@dataclass
class Episode:
    """One lap's counters, kept by the frame side (losses: by the learning side)."""

    index: int
    started_wall: float = field(default_factory=time.perf_counter)
    steps: int = 0
    reward_sum: float = 0.0
    sim_time_s: float = 0.0
    distance_m: float = 0.0
    lane_changes: int = 0
    asked_changes: int = 0
    illegal_changes: int = 0
    vetoes: int = 0
    collision_decisions: int = 0
    connections: int = 0
    dropped_transitions: int = 0
    losses: list[float] = field(default_factory=list)


def episode_row(
    episode: Episode, reason: str, wall_s: float, dqn: DQN, replay: SplitReplayBuffer
) -> dict[str, Any]:
    """The metrics row of an ended episode (DQN counters as of its last transition)."""
    sim_s = episode.sim_time_s
    return {
        "episode": episode.index,
        "steps": episode.steps,
        "total_steps": dqn.steps,
        "epsilon": round(dqn.epsilon, 6),
        "reward_sum": round(episode.reward_sum, 4),
        "avg_speed_mph": round(episode.distance_m / sim_s * MPS_TO_MPH, 3) if sim_s else 0.0,
        "lane_changes": episode.lane_changes,
        "asked_changes": episode.asked_changes,
        "illegal_changes": episode.illegal_changes,
        "vetoes": episode.vetoes,
        "collision_decisions": episode.collision_decisions,
        "completed_lap": reason == "lap",
        "sim_time_s": round(sim_s, 2),
        "loss_mean": round(float(np.mean(episode.losses)), 6) if episode.losses else "",
        "nonfinite_skipped": dqn.nonfinite_skipped,
        "wall_s": round(wall_s, 3),
        "end_reason": reason,
        "distance_m": round(episode.distance_m, 1),
        "updates": dqn.updates,
        "replay_size": len(replay),
        "connections": episode.connections,
        "dropped_transitions": episode.dropped_transitions,
    }


def write_metrics(path: Path, rows: list[dict[str, Any]]) -> None:
    buffer = io.StringIO()
    writer = csv.DictWriter(
        buffer, fieldnames=METRIC_FIELDS, lineterminator="\n", extrasaction="ignore"
    )
    writer.writeheader()
    writer.writerows(rows)
    checkpoint.atomic_write_bytes(path, buffer.getvalue().encode())


def save_run(
    rows: list[dict[str, Any]],
    dqn: DQN,
    replay: SplitReplayBuffer,
    rng: np.random.Generator,
    wall_s: float,
    described: dict[str, Any],
    extra: dict[str, Any],
    paths: tuple[Path, Path, Path],
) -> Path:
    """Checkpoint, metrics.csv and the exported model after the last row; returns the
    checkpoint folder. `paths` = (checkpoints root, metrics.csv, model file)."""
    root, metrics_path, model_path = paths
    row = rows[-1]
    trainer = {
        "episode": row["episode"],
        "metrics": [{k: r[k] for k in TRAIN_FIELDS if k in r} for r in rows],
        "online_metrics": rows,
        "wall_s": wall_s,
        "args": described,
        "mode": "online",
        **extra,
    }
    folder = checkpoint.save(root, f"ep-{row['episode']:06d}", dqn, replay, rng, trainer)
    write_metrics(metrics_path, rows)
    model_io.export(
        dqn.online,
        model_path,
        {"episodes": len(rows), "train_wall_s": round(wall_s, 1), "args": described},
    )
    return folder
