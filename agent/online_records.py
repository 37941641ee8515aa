"""Online learning's records: one episode's counters, its metrics row, and what is saved after
it (an atomic checkpoint in `lanechange train`'s layout, metrics.csv, the exported model).

The row and the save run as one episode-end job of the learning side (agent/online_worker.py,
agent/online_process.py), after every transition of the episode has been stored, so the DQN
counters in the row and the checkpoint's weights and replay belong to the same moment. The job
is plain data (`EpisodeEnd`) handed to a `Recorder`, so it can cross a process boundary.
"""

from __future__ import annotations

import csv
import io
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agent import checkpoint, model_io
from agent.dqn import DQN
from agent.replay import SplitReplayBuffer
from agent.train import METRIC_FIELDS as TRAIN_METRIC_FIELDS

log = logging.getLogger("agent.online")

MPS_TO_MPH = 2.23693629
SAMPLE_RNG = "sample_rng"  # trainer-record key of a learning worker's own sampling Generator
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


@dataclass(frozen=True)
class EpisodeEnd:
    """An ended episode, as the frame side hands it to the learning side (plain data).

    wall_s: the episode's wall time; run_wall_s: the run's (previous sessions included) when it
    ended; rng_state: the exploration Generator's state then (the checkpoint's numpy_rng)."""

    episode: Episode
    reason: str
    wall_s: float
    run_wall_s: float
    rng_state: dict[str, Any]


@dataclass(frozen=True)
class Saved:
    """What an episode-end job leaves for the frame side to show (/healthz)."""

    row: dict[str, Any]
    checkpoint: Path | None
    save_s: float
    error: Exception | None = None  # the save failed (reported by the caller)


class Recorder:
    """The episode-end job: the metrics row, then the checkpoint, metrics.csv and the model.

    rows: the run's rows so far (a resumed run's included); described: the run's arguments for
    the checkpoint; paths = (checkpoints root, metrics.csv, model file)."""

    def __init__(
        self,
        rows: list[dict[str, Any]],
        described: dict[str, Any],
        paths: tuple[Path, Path, Path],
        last_checkpoint: Path | None = None,
    ) -> None:
        self.rows = rows
        self.described = described
        self.paths = paths
        self.last_checkpoint = last_checkpoint
        self.last_save_s: float | None = None

    def record(
        self, end: EpisodeEnd, dqn: DQN, replay: SplitReplayBuffer, extra: dict[str, Any]
    ) -> Saved:
        """Append the row and save. A failed save (a full disk) must not stop the car: the
        row is kept and the error comes back in `Saved.error` for the caller to report."""
        row = episode_row(end.episode, end.reason, end.wall_s, dqn, replay)
        self.rows.append(row)
        started = time.perf_counter()
        rng = np.random.Generator(np.random.PCG64())
        rng.bit_generator.state = end.rng_state
        error: Exception | None = None
        try:
            self.last_checkpoint = save_run(
                self.rows, dqn, replay, rng, end.run_wall_s, self.described, extra, self.paths
            )
        except Exception as failed:
            error = failed
        self.last_save_s = round(time.perf_counter() - started, 3)
        return Saved(row, self.last_checkpoint, self.last_save_s, error)


def log_episode(row: dict[str, Any], save_s: float | None) -> None:
    """The log line of an ended episode."""
    log.info(
        "episode %d ended (%s): %d decisions, reward %.2f, %.1f MPH over %.0f m, "
        "%d lane changes, %d vetoes, %d collision decisions, epsilon %.3f, loss %s, "
        "%d updates; saved in %s s",
        row["episode"],
        row["end_reason"],
        row["steps"],
        row["reward_sum"],
        row["avg_speed_mph"],
        row["distance_m"],
        row["lane_changes"],
        row["vetoes"],
        row["collision_decisions"],
        row["epsilon"],
        row["loss_mean"] if row["loss_mean"] != "" else "-",
        row["updates"],
        f"{save_s:.2f}" if save_s is not None else "-",
    )
