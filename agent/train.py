"""The training loop, CleanRL style: one visible loop over episodes and decisions, driven by
one documented arguments object.

Per decision t: the epsilon-greedy action on obs_t (with the weights after every finished
update), then the update that decision t-1 made due runs in the learner (agent/learner.py)
beside the env step (one decision period) and the bookkeeping after it: the transition into the
split replay, the step counted (epsilon; the target synced every C steps, after the running
update) and, when an update is due, its half-keep/half-change batch sampled and its target-net
values computed. So acting lags the newest update by one; replay, rng order, target syncs and
losses follow the same rules as a strictly sequential loop (`learner="sequential"`, round nine's
schedule). Per episode (one lap): the pending update, a metrics row, an atomic checkpoint, the
exported model. Resume restores everything a straight run would have in memory at that episode
boundary, so on CPU a resumed run gives bit-identical weights, with any learner.
"""

from __future__ import annotations

import csv
import io
import logging
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agent import checkpoint, model_io, plots
from agent.decision_step import Transition, store, update_due
from agent.dqn import DQN, DQNConfig
from agent.env import EnvConfig, LaneChangeEnv
from agent.learner import Learner, open_learner, resolve
from agent.replay import NStepAccumulator, SplitReplayBuffer
from agent.seeds import MAX_EPISODES, train_seed
from agent.state import vector_size

log = logging.getLogger(__name__)

METRICS = "metrics.csv"
MODEL = "model.safetensors"
FIGURE = "training.png"
CHECKPOINTS = "checkpoints"
METRIC_FIELDS = (
    "episode",
    "sim_seed",
    "steps",
    "total_steps",
    "epsilon",
    "reward_sum",
    "avg_speed_mph",
    "lane_changes",
    "asked_changes",
    "illegal_changes",
    "vetoes",
    "collision_decisions",
    "monitor_collisions",
    "monitor_incidents",
    "completed_lap",
    "sim_time_s",
    "loss_mean",
    "nonfinite_skipped",
    "wall_s",
)


class TrainError(ValueError):
    """A training run that cannot start as asked (the CLI prints it in one line)."""


@dataclass(frozen=True)
class TrainArgs:
    """Everything a training run depends on.

    episodes: laps to train in total (a resumed run continues up to this number).
    seed: run seed (0..999): network init, exploration and replay sampling, and the episodes'
        simulator seeds (agent/seeds.py keeps them apart from evaluation's).
    out: run folder: checkpoints/, metrics.csv, model.safetensors (+ .json), training.png.
    resume: continue from out/checkpoints/latest.json.
    device: "cpu" or "cuda".
    learner: who takes the gradient steps (agent/learner.py): "process" (a child process,
        beside the env step: both cores busy), "inline" (the same schedule and bits in this
        process), "sequential" (round nine's schedule: acting on the newest update, slower),
        "auto" (process on CPU, inline on CUDA).
    env: the training env (map, traffic, ticks per cycle, safety check, caps).
    dqn: the DQN hyper-parameters.
    """

    episodes: int = 100
    seed: int = 0
    out: Path = Path("runs/train")
    resume: bool = False
    device: str = "cpu"
    learner: str = "auto"
    env: EnvConfig = field(default_factory=EnvConfig)
    dqn: DQNConfig = field(default_factory=DQNConfig)


@dataclass
class TrainResult:
    episodes_done: int
    rows: list[dict[str, Any]]
    model_path: Path
    figure_path: Path | None
    wall_s: float
    dqn: DQN


def _write_metrics(path: Path, rows: list[dict[str, Any]]) -> None:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=METRIC_FIELDS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    checkpoint.atomic_write_bytes(path, buffer.getvalue().encode())


def _describe(args: TrainArgs) -> dict[str, Any]:
    described = asdict(args)
    described["out"] = str(args.out)
    described["env"]["map_path"] = str(args.env.map_path) if args.env.map_path else None
    return described


def metric_row(
    episode: int,
    sim_seed: int,
    steps: int,
    dqn: DQN,
    reward_sum: float,
    summary: dict[str, Any],
    losses: list[float],
    wall_s: float,
    epsilon: float | None = None,
) -> dict[str, Any]:
    """One row of metrics.csv (METRIC_FIELDS) for a finished episode; `epsilon` defaults to
    the learner's own (an Ape-X actor explores at its own rate)."""
    return {
        "episode": episode,
        "sim_seed": sim_seed,
        "steps": steps,
        "total_steps": dqn.steps,
        "epsilon": round(dqn.epsilon if epsilon is None else epsilon, 6),
        "reward_sum": round(reward_sum, 4),
        "avg_speed_mph": round(float(summary["avg_speed_mph"]), 3),
        "lane_changes": int(summary["lane_changes"]),
        "asked_changes": int(summary["asked_changes"]),
        "illegal_changes": int(summary["illegal_changes"]),
        "vetoes": int(summary["vetoes"]),
        "collision_decisions": int(summary["collision_decisions"]),
        "monitor_collisions": int(summary["monitor_collisions"]),
        "monitor_incidents": int(summary["monitor_incidents"]),
        "completed_lap": bool(summary["completed_lap"]),
        "sim_time_s": round(float(summary["sim_time_s"]), 2),
        "loss_mean": round(float(np.mean(losses)), 6) if losses else "",
        "nonfinite_skipped": dqn.nonfinite_skipped,
        "wall_s": round(wall_s, 3),
    }


def traffic_names(traffic: str) -> list[str]:
    """The profile names of a `--traffic` value: one ("udacity") or a comma-separated
    curriculum ("udacity,dense"), stripped, empty names kept (for the caller to refuse)."""
    return [name.strip() for name in traffic.split(",")]


def traffic_cycle(env: EnvConfig) -> list[str]:
    """The traffic profiles a run trains on, one lap each in turn: `env.traffic` is one profile
    ("udacity") or a comma-separated curriculum ("udacity,dense": even laps udacity, odd dense)."""
    names = traffic_names(env.traffic)
    if not all(names):
        raise TrainError(f"--traffic {env.traffic!r} has an empty profile name")
    return names


def train(
    args: TrainArgs,
    progress: bool = True,
    on_episode: Callable[[dict[str, Any]], None] | None = None,
) -> TrainResult:
    """Run (or resume) a training run; returns its per-episode metrics and the model path."""
    if not 1 <= args.episodes <= MAX_EPISODES:
        raise TrainError(f"--episodes must be between 1 and {MAX_EPISODES}")
    train_seed(args.seed, 0)  # validates the run seed
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        raise TrainError("--device cuda asked but torch sees no CUDA device; use --device cpu")
    try:  # the run records the learner it used
        args = replace(args, learner=resolve(args.learner, args.device.split(":")[0]))
    except ValueError as error:
        raise TrainError(str(error)) from None
    root = args.out / CHECKPOINTS
    checkpoint.clean_stale(root)
    found = checkpoint.latest(root)
    if found is not None and not args.resume:
        raise TrainError(f"{args.out} already holds a run; pass --resume or choose another --out")

    # Determinism (RELIABILITY §8): bitwise on CPU; on CUDA as close as torch allows, which
    # needs the cuBLAS workspace setting before CUDA initialises.
    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
    torch.backends.cudnn.benchmark = False
    torch.use_deterministic_algorithms(True)
    if found is not None:
        dqn, replay, state = checkpoint.load(found, device=args.device)
        rng = checkpoint.restore_rng(state)
        trainer = state["trainer"]
        if "distributed" in trainer:  # its rows carry actor columns; its lap seeds differ
            actors = trainer["distributed"].get("actors", "N")
            raise TrainError(
                f"{args.out} was trained with --actors {actors}; resume it with --actors {actors}"
            )
        start = int(trainer["episode"]) + 1
        rows: list[dict[str, Any]] = list(trainer["metrics"])
        wall_before = float(trainer["wall_s"])
        log.info("resuming %s at episode %d", found, start + 1)
    else:
        dqn = DQN(args.dqn, device=args.device, seed=args.seed)
        replay = SplitReplayBuffer(args.dqn.replay_capacity, vector_size(args.dqn.state))
        rng = np.random.default_rng(args.seed)
        start, rows, wall_before = 0, [], 0.0
    config = dqn.config
    if config.state != args.env.state:
        raise TrainError(
            f"the network takes the {config.state!r} state, the env gives {args.env.state!r}"
        )
    envs = [LaneChangeEnv(replace(args.env, traffic=name)) for name in traffic_cycle(args.env)]
    nstep = NStepAccumulator(config.n_step, config.gamma)
    model_path = args.out / MODEL
    started = time.perf_counter()

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=args.episodes, initial=start, unit="lap", dynamic_ncols=True)
    learner: Learner | None = None
    try:
        learner = open_learner(args.learner, dqn)
        for episode in range(start, args.episodes):
            episode_started = time.perf_counter()
            sim_seed = train_seed(args.seed, episode)
            env = envs[episode % len(envs)]  # a curriculum cycles its profiles lap by lap
            obs, info = env.reset(seed=sim_seed)
            steps, reward_sum = 0, 0.0
            losses: list[float] = []
            done = False
            while not done:
                action = dqn.act(obs, rng)  # the learner is idle here (agent/learner.py)
                learner.start()  # the update sampled at the last decision, beside env.step
                next_obs, reward, terminated, truncated, info = env.step(action)
                # The shared decision step's parts (agent/decision_step.py).
                transition = Transition(
                    obs, action, float(reward), next_obs, terminated, truncated=truncated
                )
                store(replay, transition, nstep)
                if dqn.count_step():  # the copy takes the online net after every update so far
                    _collect(losses, learner.finish())
                    dqn.sync_target()
                if update_due(dqn, replay):  # sampled (and its target values) beside the update
                    learner.load(replay.sample(config.batch_size, rng))
                _collect(losses, learner.finish())
                steps += 1
                reward_sum += float(reward)
                obs = next_obs
                done = terminated or truncated
            learner.start()  # the lap's last update, before its checkpoint
            _collect(losses, learner.finish())
            learner.pull()  # Adam's state and the update counters, for the checkpoint
            summary = info["episode"]
            row = metric_row(
                episode,
                sim_seed,
                steps,
                dqn,
                reward_sum,
                summary,
                losses,
                time.perf_counter() - episode_started,
            )
            rows.append(row)
            wall_s = wall_before + time.perf_counter() - started
            trainer = {
                "episode": episode,
                "metrics": rows,
                "wall_s": wall_s,
                "args": _describe(args),
            }
            checkpoint.save(root, f"ep-{episode:06d}", dqn, replay, rng, trainer)
            _write_metrics(args.out / METRICS, rows)
            model_io.export(
                dqn.online,
                model_path,
                {
                    "episodes": episode + 1,
                    "train_wall_s": round(wall_s, 1),
                    "args": _describe(args),
                },
            )
            if bar is not None:
                bar.set_postfix(
                    mph=row["avg_speed_mph"], changes=row["lane_changes"], eps=f"{dqn.epsilon:.2f}"
                )
                bar.update(1)
            if on_episode is not None:
                on_episode(row)
    finally:
        if learner is not None:
            learner.close()
        if bar is not None:
            bar.close()
        for env in envs:
            env.close()
    cycle = traffic_cycle(args.env)
    series = [cycle[int(r["episode"]) % len(cycle)] for r in rows] if len(cycle) > 1 else None
    figure = plots.plot_training(rows, args.out / FIGURE, series) if rows else None
    return TrainResult(
        episodes_done=len(rows),
        rows=rows,
        model_path=model_path,
        figure_path=figure,
        wall_s=wall_before + time.perf_counter() - started,
        dqn=dqn,
    )


def _collect(losses: list[float], loss: float | None) -> None:
    if loss is not None:
        losses.append(loss)


def with_overrides(args: TrainArgs, **env_overrides: Any) -> TrainArgs:
    """A copy of `args` with some env fields replaced (handy for tests and the CLI)."""
    return replace(args, env=replace(args.env, **env_overrides))
