"""`lanechange train --actors N`: Ape-X style training on Ray.

N rollout actors (agent/distributed/actor.py) drive laps of the mock simulator with a recent
copy of the network, each at its own exploration rate; this process is the learner. It owns the
DQN, the split replay buffer, the checkpoints and the metrics: every chunk of transitions an
actor returns goes into the replay, then the learner takes one gradient step per `train_every`
transitions (the single-process run's replay ratio), and pushes its weights to every actor
after `push_every` gradient steps. When a lap ends the learner writes a metrics row, a
checkpoint and the exported model, exactly the files `agent.train.train` writes, so resume,
`evaluate --model` and the Fig. 5 plot work unchanged.

An actor that dies (its node lost, the process killed) is replaced by a fresh one; its lap in
progress is lost (its transitions so far stay in the replay), the run goes on.

Laps are numbered in the order they are handed out (simulator seed `train_seed(seed, lap)`),
metrics rows in the order laps finish. Actors run concurrently, so a run is reproducible in its
settings but not bit for bit; the single-process path (no --actors) is unchanged and is.
"""

from __future__ import annotations

import csv
import io
import logging
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np
import torch

from agent import checkpoint, model_io, plots
from agent.distributed.actor import RolloutWorker, actor_epsilon, transitions
from agent.distributed.cluster import connect, ship
from agent.dqn import DQN
from agent.replay import SplitReplayBuffer
from agent.seeds import MAX_EPISODES, train_seed
from agent.train import (
    CHECKPOINTS,
    FIGURE,
    METRIC_FIELDS,
    METRICS,
    MODEL,
    TrainArgs,
    TrainError,
    TrainResult,
    metric_row,
)

log = logging.getLogger(__name__)

EXTRA_FIELDS = ("actor", "lap")  # which actor drove the row's lap, and the lap's number


@dataclass(frozen=True)
class ApexArgs:
    """actors: rollout actors (one CPU each); address: Ray address (None: a local Ray);
    chunk_steps: decisions per actor call (weights reach an actor between calls);
    push_every: learner gradient steps between weight pushes; alpha: exploration spread."""

    actors: int = 2
    address: str | None = None
    chunk_steps: int = 25
    push_every: int = 25
    alpha: float = 7.0


@dataclass
class _Lap:
    lap: int
    sim_seed: int
    started: float = field(default_factory=time.perf_counter)
    steps: int = 0
    reward_sum: float = 0.0
    losses: list[float] = field(default_factory=list)
    epsilon: float = 1.0


def _describe(args: TrainArgs, apex: ApexArgs) -> dict[str, Any]:
    described = asdict(args)
    described["out"] = str(args.out)
    described["env"]["map_path"] = str(args.env.map_path) if args.env.map_path else None
    described["apex"] = asdict(apex)
    return described


def _write_metrics(path: Any, rows: list[dict[str, Any]]) -> None:
    buffer = io.StringIO()
    fields = (*METRIC_FIELDS, *EXTRA_FIELDS)
    writer = csv.DictWriter(buffer, fieldnames=fields, lineterminator="\n", extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    checkpoint.atomic_write_bytes(path, buffer.getvalue().encode())


class ApexTrainer:
    """The learner (see the module docstring). `run()` trains; the attributes let callers (and
    tests) watch it: `actors` (Ray handles), `restarts`, `lost_laps`, `laps` in progress."""

    def __init__(
        self,
        args: TrainArgs,
        apex: ApexArgs,
        progress: bool = True,
        on_episode: Callable[[dict[str, Any]], None] | None = None,
        on_chunk: Callable[[ApexTrainer, int], None] | None = None,
    ) -> None:
        if not 1 <= args.episodes <= MAX_EPISODES:
            raise TrainError(f"--episodes must be between 1 and {MAX_EPISODES}")
        if not 1 <= apex.actors <= 1024:
            raise TrainError("--actors must be between 1 and 1024")
        train_seed(args.seed, 0)  # validates the run seed
        if args.device.startswith("cuda") and not torch.cuda.is_available():
            raise TrainError("--device cuda asked but torch sees no CUDA device; use --device cpu")
        self.args, self.apex = args, apex
        self.progress, self.on_episode, self.on_chunk = progress, on_episode, on_chunk
        self.actors: list[Any] = []
        self.laps: list[_Lap | None] = []
        self.restarts = 0
        self.lost_laps = 0
        self.updates_timed_s = 0.0
        self.transitions_seen = 0

    # ---- set-up ---------------------------------------------------------------------------
    def _open(self) -> None:
        args = self.args
        self.root = args.out / CHECKPOINTS
        checkpoint.clean_stale(self.root)
        found = checkpoint.latest(self.root)
        if found is not None and not args.resume:
            raise TrainError(
                f"{args.out} already holds a run; pass --resume or choose another --out"
            )
        if found is not None:
            self.dqn, self.replay, state = checkpoint.load(found, device=args.device)
            self.rng = checkpoint.restore_rng(state)
            trainer = state["trainer"]
            self.rows: list[dict[str, Any]] = list(trainer["metrics"])
            self.wall_before = float(trainer["wall_s"])
            distributed = trainer.get("distributed", {})
            self.next_lap = int(distributed.get("next_lap", len(self.rows)))
            self.restarts = int(distributed.get("restarts", 0))
            self.lost_laps = int(distributed.get("lost_laps", 0))
            log.info("resuming %s after %d laps", found, len(self.rows))
        else:
            self.dqn = DQN(args.dqn, device=args.device, seed=args.seed)
            self.replay = SplitReplayBuffer(args.dqn.replay_capacity)
            self.rng = np.random.default_rng(args.seed)
            self.rows, self.wall_before, self.next_lap = [], 0.0, 0

    def _spawn(self, index: int) -> Any:
        env = replace(self.args.env, map_path=None)
        return self._actor_class.remote(env, self._map_file, index, self.args.seed)

    def _push_weights(self, only: int | None = None) -> None:
        state = {k: v.detach().cpu().clone() for k, v in self.dqn.online.state_dict().items()}
        ref = self.ray.put(state)
        self.weights_version += 1
        targets = range(len(self.actors)) if only is None else [only]
        for index in targets:
            self.actors[index].set_weights.remote(ref, self.weights_version)
        self.updates_since_push = 0

    def _submit(self, index: int) -> None:
        lap = self.laps[index]
        if lap is None:
            if self.next_lap >= MAX_EPISODES:
                raise TrainError(
                    f"ran out of lap seeds ({MAX_EPISODES} per run seed, {self.lost_laps} lost); "
                    "use fewer --episodes or another --seed"
                )
            lap = _Lap(self.next_lap, train_seed(self.args.seed, self.next_lap))
            self.next_lap += 1
            self.laps[index] = lap
        lap.epsilon = actor_epsilon(self.dqn.epsilon, index, self.apex.actors, self.apex.alpha)
        ref = self.actors[index].collect.remote(lap.sim_seed, self.apex.chunk_steps, lap.epsilon)
        self.pending[ref] = index

    # ---- the learner loop -----------------------------------------------------------------
    def run(self) -> TrainResult:
        self._open()
        self.ray = connect(self.apex.address)
        self._actor_class = self.ray.remote(num_cpus=1, max_restarts=0)(RolloutWorker)
        self._map_file = ship(self.args.env.map_path)
        self.actors = [self._spawn(i) for i in range(self.apex.actors)]
        self.laps = [None] * self.apex.actors
        self.pending: dict[Any, int] = {}
        self.weights_version = 0
        self._push_weights()
        started = time.perf_counter()
        bar = None
        if self.progress:
            from tqdm import tqdm

            bar = tqdm(
                total=self.args.episodes, initial=len(self.rows), unit="lap", dynamic_ncols=True
            )
        try:
            for index in range(self.apex.actors):
                self._submit(index)
            while len(self.rows) < self.args.episodes:
                (ref,), _ = self.ray.wait(list(self.pending), num_returns=1)
                index = self.pending.pop(ref)
                try:
                    chunk = self.ray.get(ref)
                except self.ray.exceptions.RayActorError as error:
                    self._replace_actor(index, error)
                    continue
                row = self._learn(index, chunk, started)
                if row is not None:
                    if bar is not None:
                        bar.set_postfix(
                            mph=row["avg_speed_mph"], changes=row["lane_changes"], actor=index
                        )
                        bar.update(1)
                    if self.on_episode is not None:
                        self.on_episode(row)
                if len(self.rows) < self.args.episodes:
                    self._submit(index)
                if self.on_chunk is not None:
                    self.on_chunk(self, index)
        finally:
            if bar is not None:
                bar.close()
            for actor in self.actors:
                self.ray.kill(actor)
        figure = plots.plot_training(self.rows, self.args.out / FIGURE) if self.rows else None
        return TrainResult(
            episodes_done=len(self.rows),
            rows=self.rows,
            model_path=self.args.out / MODEL,
            figure_path=figure,
            wall_s=self.wall_before + time.perf_counter() - started,
            dqn=self.dqn,
        )

    def _replace_actor(self, index: int, error: Exception) -> None:
        lap = self.laps[index]
        log.warning(
            "actor %d died (%s); lap %s lost, starting a new actor",
            index,
            type(error).__name__,
            lap.lap if lap else "-",
        )
        self.restarts += 1
        self.lost_laps += int(lap is not None)
        self.laps[index] = None
        self.actors[index] = self._spawn(index)
        self._push_weights(only=index)
        self._submit(index)

    def _learn(self, index: int, chunk: dict[str, Any], started: float) -> dict[str, Any] | None:
        """Chunk into the replay, gradient steps at the replay ratio; a row if the lap ended."""
        lap = self.laps[index]
        assert lap is not None
        dqn, config = self.dqn, self.dqn.config
        for obs, action, reward, next_obs, done in transitions(chunk):
            self.replay.add(obs, action, reward, next_obs, done)
            dqn.on_step()
            self.transitions_seen += 1
            lap.steps += 1
            lap.reward_sum += reward
            if len(self.replay) >= config.learning_starts and dqn.steps % config.train_every == 0:
                update_started = time.perf_counter()
                loss = dqn.update(self.replay.sample(config.batch_size, self.rng))
                self.updates_timed_s += time.perf_counter() - update_started
                self.updates_since_push += 1
                if loss is not None:
                    lap.losses.append(loss)
        if self.updates_since_push >= self.apex.push_every:
            self._push_weights()
        summary = chunk["episode"]
        if summary is None:
            return None
        self.laps[index] = None
        row = metric_row(
            len(self.rows),
            lap.sim_seed,
            lap.steps,
            dqn,
            lap.reward_sum,
            summary,
            lap.losses,
            time.perf_counter() - lap.started,
            epsilon=lap.epsilon,
        )
        row.update(actor=index, lap=lap.lap)
        self.rows.append(row)
        self._save(started)
        return row

    def _save(self, started: float) -> None:
        args = self.args
        wall_s = self.wall_before + time.perf_counter() - started
        described = _describe(args, self.apex)
        trainer = {
            "episode": len(self.rows) - 1,
            "metrics": self.rows,
            "wall_s": wall_s,
            "args": described,
            "distributed": {
                "actors": self.apex.actors,
                "next_lap": self.next_lap,
                "restarts": self.restarts,
                "lost_laps": self.lost_laps,
            },
        }
        tag = f"ep-{len(self.rows) - 1:06d}"
        checkpoint.save(self.root, tag, self.dqn, self.replay, self.rng, trainer)
        _write_metrics(args.out / METRICS, self.rows)
        model_io.export(
            self.dqn.online,
            args.out / MODEL,
            {"episodes": len(self.rows), "train_wall_s": round(wall_s, 1), "args": described},
        )


def train_apex(
    args: TrainArgs,
    apex: ApexArgs,
    progress: bool = True,
    on_episode: Callable[[dict[str, Any]], None] | None = None,
) -> TrainResult:
    """Train with `apex.actors` rollout actors on Ray (see the module docstring)."""
    return ApexTrainer(args, apex, progress=progress, on_episode=on_episode).run()
