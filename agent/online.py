"""Online learning through the bridge: the DQN learns from whatever simulator is connected.

`OnlineLearner` is one learner shared by every connection of a server (`serve --train`); its
`controller_factory` makes one `OnlineController` per websocket. Per data frame the controller's
`observe` builds the scene; when a decision is due the learner closes the previous decision's
transition (reward from the telemetry frames since then: agent/reward.py, collisions from
positions, never ground truth), stores it in the split replay, takes one gradient step, then
picks the next action epsilon-greedily and hands it to the controller, whose safety check may
veto it (the rule-based DQN). It is the same decision/reward bookkeeping as agent/env.py, driven
by frames that arrive instead of frames it asks for.

One episode is one lap: the ego's telemetry s is unwrapped frame by frame (`LapProgress`) and a
lap ends when the car has driven max_s (less 10 m of slack) since the episode began; a decision
cap or a time cap truncates it instead, and so does a reconnect that finds the car elsewhere
than where the last connection left it (a restarted simulator starts at the start line): "car
moved". After every episode: an atomic checkpoint (agent/checkpoint.py, the same layout and
trainer record as `lanechange train`, so either can resume the other), a metrics row in
metrics.csv and the exported greedy model (model.safetensors, for `serve --model`).

Invariants:
- A new connection continues the same learner (weights, replay, epsilon, episode, lap
  progress); the transition left open by the previous connection is dropped, never stored with
  a reward that mixes two connections. Only the newest connection learns; an older one still
  open keeps driving greedily.
- Learning never breaks driving: an error in the learning work is logged (once per kind) and
  the frame is still answered by the controller.
- The per-frame work is the controller's plus an s difference; the DQN forward pass, the
  gradient step and the checkpoint happen only at decisions (about one per simulated second)
  and episode ends.
"""

from __future__ import annotations

import csv
import io
import logging
import math
import threading
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agent import checkpoint, model_io
from agent.dqn import DQN, DQNConfig, TrainingDiverged
from agent.replay import SplitReplayBuffer
from agent.reward import PAPER_REWARD, DecisionOutcome, DecisionPeriod, RewardConfig, car_ahead
from agent.reward import reward as paper_reward
from agent.rollout import load_track
from agent.state import encode
from agent.train import METRIC_FIELDS as TRAIN_METRIC_FIELDS
from planner.actions import Action
from planner.config import PlannerConfig
from planner.lane_controller import Decision, LaneChangeController
from planner.messages import Control, Telemetry
from planner.scene import Scene
from planner.track import Track

log = logging.getLogger("agent.online")

METRICS = "metrics.csv"
MODEL = "model.safetensors"
CHECKPOINTS = "checkpoints"
MAX_EPISODE_SIM_S = 900.0  # a lap takes about 330 s at 47 MPH; 900 s means the car is stuck
MAX_S_JUMP_M = 30.0  # a bigger s step between frames is a glitch or a teleport, not driving
# A simulator that stops at the line (`lanechange sim --laps N` does) never shows the server the
# frame past it: the last one is up to 16 ticks (7 m) short. Within this of a loop, a lap is done.
LAP_SLACK_M = 10.0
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


class OnlineError(ValueError):
    """An online run that cannot start as asked (the CLI prints it in one line)."""


@dataclass(frozen=True)
class OnlineConfig:
    """Everything an online run depends on.

    out: run folder (checkpoints/, metrics.csv, model.safetensors + .json).
    seed: network init, exploration and replay sampling.
    init_model: exported model whose weights the online and target nets start from.
    resume: continue from out/checkpoints (a fresh run when there is none yet).
    max_steps: decisions per episode before it is truncated (None: a whole lap).
    max_sim_s: simulated seconds per episode before it is truncated.
    epsilon_start: None: the DQN config's (1.0), or 0.1 when starting from init_model.
    torch_threads: set torch's intra-op threads (process-wide) when not None.
    """

    out: Path
    seed: int = 0
    map_path: Path | None = None
    init_model: Path | None = None
    resume: bool = False
    max_steps: int | None = None
    max_sim_s: float = MAX_EPISODE_SIM_S
    epsilon_start: float | None = None
    safety_check: bool = True
    device: str = "cpu"
    torch_threads: int | None = None  # the network is tiny: 1 is fastest beside a server
    dqn: DQNConfig = field(default_factory=DQNConfig)
    reward: RewardConfig = PAPER_REWARD
    planner: PlannerConfig = field(default_factory=PlannerConfig)


@dataclass
class LapProgress:
    """Distance driven along the track, from telemetry s (which wraps at max_s).

    Each frame adds the wrapped s difference to the previous frame; a step larger than `jump_m`
    either way (the simulator's s glitches near the start/finish line, a car put back at the
    start) is not counted. Carries over across connections, so a reconnect continues the lap.
    """

    max_s: float
    jump_m: float = MAX_S_JUMP_M
    progress_m: float = 0.0
    last_s: float | None = None
    ignored_jumps: int = 0

    def add(self, s_m: float) -> float:
        """Take one frame's s; returns the distance counted for it."""
        last, self.last_s = self.last_s, s_m
        if last is None or not math.isfinite(s_m):
            return 0.0
        half = self.max_s / 2.0
        ds = (s_m - last + half) % self.max_s - half
        if abs(ds) > self.jump_m:
            self.ignored_jumps += 1
            return 0.0
        self.progress_m += ds
        return ds

    def jumped(self, s_m: float) -> bool:
        """Would `s_m` be a jump from the last frame (not a step of driving)?"""
        if self.last_s is None:
            return False
        half = self.max_s / 2.0
        return not abs((s_m - self.last_s + half) % self.max_s - half) <= self.jump_m

    def restart(self) -> None:
        """Count from the next frame on, as at the start of a lap."""
        self.progress_m = 0.0
        self.last_s = None

    @property
    def lap_done(self) -> bool:
        return self.progress_m >= self.max_s - LAP_SLACK_M

    def next_lap(self) -> None:
        self.progress_m -= self.max_s


@dataclass
class _Pending:
    """A decision whose transition closes at the next decision (or the episode's end)."""

    obs: dict[str, np.ndarray]
    action: int
    car_ahead: bool
    illegal: bool = False
    changed: bool = False


@dataclass
class _Episode:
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


class _LearnerDecides:
    """The learner hands every decision to plan(); the controller must never ask its policy."""

    def act(self, scene: Scene) -> Action:
        raise RuntimeError("the online learner passes every decision to plan()")


class OnlineController:
    """One connection's controller: a LaneChangeController whose decisions the learner makes.

    Exposes `last_decision`, `stats` and `sim_time_s` of the inner controller (bridge/ops.py
    logs them)."""

    def __init__(self, learner: OnlineLearner, token: int) -> None:
        self.learner = learner
        self.token = token
        self.inner = LaneChangeController(
            learner.track,
            _LearnerDecides(),
            learner.config.planner,
            safety_check=learner.config.safety_check,
        )

    @property
    def last_decision(self) -> Decision | None:
        return self.inner.last_decision

    @property
    def stats(self) -> Any:
        return self.inner.stats

    @property
    def sim_time_s(self) -> float:
        return self.inner.sim_time_s

    def on_telemetry(self, telemetry: Telemetry) -> Control:
        return self.learner.on_frame(self, telemetry)


class OnlineLearner:
    """The DQN, its replay and the episode bookkeeping, shared by all connections."""

    def __init__(self, config: OnlineConfig, track: Track | None = None) -> None:
        self.config = config
        if config.max_steps is not None and config.max_steps < 1:
            raise OnlineError("--max-steps must be at least 1")
        if config.resume and config.init_model is not None:
            raise OnlineError("pass either --resume (continue the run) or --model, not both")
        if config.map_path is not None and not Path(config.map_path).is_file():
            raise OnlineError(f"map file {config.map_path} not found; pass a highway_map.csv")
        if config.torch_threads is not None:
            torch.set_num_threads(config.torch_threads)
        self.track = track if track is not None else load_track(config.map_path)
        self.root = config.out / CHECKPOINTS
        self.metrics_path = config.out / METRICS
        self.model_path = config.out / MODEL
        self._lock = threading.Lock()
        self.rows: list[dict[str, Any]] = []
        self.wall_before_s = 0.0
        self.started = time.perf_counter()
        self.last_checkpoint: Path | None = None
        self.last_save_s: float | None = None
        self._setup()
        self.progress = LapProgress(self.track.max_s)
        self.episode = _Episode(int(self.rows[-1]["episode"]) + 1 if self.rows else 0)
        self._pending: _Pending | None = None
        self._period = DecisionPeriod()
        self._active_token = 0
        self._next_token = 1
        self._connection_starts = False
        self.connections = 0
        self.dropped_transitions = 0
        self.learning = True  # False after the DQN diverged: keep driving, stop updating
        self._errors: dict[str, int] = {}

    # ---- set-up --------------------------------------------------------------------------
    def _setup(self) -> None:
        cfg = self.config
        try:
            checkpoint.clean_stale(self.root)
            found = checkpoint.latest(self.root)
        except OSError as error:
            raise OnlineError(f"cannot use {cfg.out}: {error.strerror or error}") from error
        if found is not None and not cfg.resume:
            raise OnlineError(
                f"{cfg.out} already holds a run; pass --resume or choose another --out"
            )
        if found is not None:
            dqn, replay, state = checkpoint.load(found, device=cfg.device)
            self.dqn, self.replay = dqn, replay
            self.rng = checkpoint.restore_rng(state)
            trainer = state["trainer"]
            self.rows = list(trainer.get("online_metrics") or trainer["metrics"])
            self.wall_before_s = float(trainer["wall_s"])
            self.last_checkpoint = found
            log.info("online learning resumes %s (episode %d)", found, len(self.rows) + 1)
            return
        dqn_config = cfg.dqn
        epsilon_start = cfg.epsilon_start
        if epsilon_start is None and cfg.init_model is not None:
            epsilon_start = 0.1  # fine-tuning a trained policy: explore a little, not at random
        if epsilon_start is not None:
            if not 0.0 <= epsilon_start <= 1.0:
                raise OnlineError("--epsilon-start must be between 0 and 1")
            dqn_config = replace(dqn_config, epsilon_start=epsilon_start)
        self.dqn = DQN(dqn_config, device=cfg.device, seed=cfg.seed)
        if cfg.init_model is not None:
            try:
                network = model_io.load(cfg.init_model)
            except model_io.ModelError as error:
                raise OnlineError(str(error)) from error
            self.dqn.online.load_state_dict(network.state_dict())
            self.dqn.target.load_state_dict(network.state_dict())
            log.info("online learning starts from %s", cfg.init_model)
        self.replay = SplitReplayBuffer(dqn_config.replay_capacity)
        self.rng = np.random.default_rng(cfg.seed)
        try:
            cfg.out.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise OnlineError(f"cannot create {cfg.out}: {error.strerror or error}") from error

    # ---- connections ---------------------------------------------------------------------
    def controller_factory(self) -> OnlineController:
        """A ControllerFactory: each new connection continues this learner (see the module
        docstring); the transition the previous connection left open is dropped."""
        with self._lock:
            token = self._next_token
            self._next_token += 1
            self._active_token = token
            self.connections += 1
            self.episode.connections += 1
            if self._pending is not None:
                self._pending = None
                self.dropped_transitions += 1
                self.episode.dropped_transitions += 1
                log.info("new connection: dropped the open transition of the previous one")
            self._period.reset()
            self._connection_starts = True
        return OnlineController(self, token)

    # ---- per frame -----------------------------------------------------------------------
    def on_frame(self, conn: OnlineController, telemetry: Telemetry) -> Control:
        with self._lock:
            inner = conn.inner
            before_s = inner.sim_time_s
            scene = inner.observe(telemetry)  # may raise MapMismatchError: nothing learned yet
            if conn.token != self._active_token:  # superseded by a newer connection
                return inner.plan(self._greedy(scene) if inner.decision_due() else None)
            action: Action | None = None
            try:
                self._account_frame(telemetry, inner.sim_time_s - before_s, scene)
                if inner.decision_due():
                    action = self._decide(scene)
            except Exception as error:
                self._learn_error(error)
                if inner.decision_due():
                    action = Action.KEEP
            control = inner.plan(action)
            if action is not None and self._pending is not None:
                self._note_decision(inner.last_decision)
            return control

    def _account_frame(self, telemetry: Telemetry, dt_s: float, scene: Scene) -> None:
        if self._connection_starts:
            self._connection_starts = False
            if self.progress.jumped(telemetry.s_m):
                # Not where the last connection left the car (a restarted simulator puts it
                # back at the start): that lap is over, as far as it went.
                if self.episode.steps or self.episode.distance_m:
                    self._end_episode(scene, "car moved")
                self.progress.restart()
        episode = self.episode
        episode.sim_time_s += dt_s
        episode.distance_m += self.progress.add(telemetry.s_m)
        self._period.add(telemetry)
        if self.progress.lap_done:
            self.progress.next_lap()
            self._end_episode(scene, "lap")
        elif episode.sim_time_s >= self.config.max_sim_s:
            self._end_episode(scene, "time cap")

    def _decide(self, scene: Scene) -> Action:
        obs = encode(scene)
        if self._pending is not None:
            self._close(obs, terminated=False)
            cap = self.config.max_steps
            if cap is not None and self.episode.steps >= cap:
                self._end_episode(scene, "decision cap", obs=obs)
        action = self.dqn.act(obs, self.rng) if self.learning else self.dqn.greedy(obs)
        self._pending = _Pending(obs, int(action), car_ahead(scene))
        self._period.reset()
        return Action(action)

    def _greedy(self, scene: Scene) -> Action:
        return Action(self.dqn.greedy(encode(scene)))

    def _note_decision(self, decision: Decision | None) -> None:
        pending = self._pending
        if decision is None or pending is None:
            return
        episode = self.episode
        pending.illegal = decision.illegal
        pending.changed = decision.action_taken != Action.KEEP
        episode.asked_changes += int(decision.action_asked != Action.KEEP)
        episode.illegal_changes += int(decision.illegal)
        episode.vetoes += int(decision.vetoed)
        episode.lane_changes += int(pending.changed)

    def _close(self, next_obs: dict[str, np.ndarray], terminated: bool) -> None:
        """Store the open transition with the reward of the frames since its decision, then
        learn one step."""
        pending, self._pending = self._pending, None
        assert pending is not None
        outcome = DecisionOutcome(
            asked=Action(pending.action),
            illegal=pending.illegal,
            changed=pending.changed,
            car_ahead=pending.car_ahead,
            collision=self._period.collision,
            mean_speed_mph=self._period.mean_speed_mph,
        )
        reward = paper_reward(outcome, self.config.reward)
        self.replay.add(pending.obs, pending.action, float(reward), next_obs, terminated)
        self.dqn.on_step()
        episode = self.episode
        episode.steps += 1
        episode.reward_sum += float(reward)
        episode.collision_decisions += int(outcome.collision)
        config = self.dqn.config
        if (
            self.learning
            and len(self.replay) >= config.learning_starts
            and self.dqn.steps % config.train_every == 0
        ):
            try:
                loss = self.dqn.update(self.replay.sample(config.batch_size, self.rng))
            except TrainingDiverged as error:
                self.learning = False
                log.error("online learning stopped: %s; still driving greedily", error)
                return
            if loss is not None:
                episode.losses.append(loss)

    # ---- episode ends --------------------------------------------------------------------
    def _end_episode(
        self, scene: Scene, reason: str, obs: dict[str, np.ndarray] | None = None
    ) -> None:
        if self._pending is not None:
            self._close(obs if obs is not None else encode(scene), terminated=reason == "lap")
        self._period.reset()
        episode = self.episode
        sim_s = episode.sim_time_s
        row: dict[str, Any] = {
            "episode": episode.index,
            "steps": episode.steps,
            "total_steps": self.dqn.steps,
            "epsilon": round(self.dqn.epsilon, 6),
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
            "nonfinite_skipped": self.dqn.nonfinite_skipped,
            "wall_s": round(time.perf_counter() - episode.started_wall, 3),
            "end_reason": reason,
            "distance_m": round(episode.distance_m, 1),
            "updates": self.dqn.updates,
            "replay_size": len(self.replay),
            "connections": episode.connections,
            "dropped_transitions": episode.dropped_transitions,
        }
        self.rows.append(row)
        self.episode = _Episode(episode.index + 1, connections=1)
        saved = time.perf_counter()
        try:
            self._save(row)
        except Exception as error:  # a full disk must not stop the car
            self._learn_error(error)
        self.last_save_s = round(time.perf_counter() - saved, 3)
        log.info(
            "episode %d ended (%s): %d decisions, reward %.2f, %.1f MPH over %.0f m, "
            "%d lane changes, %d vetoes, %d collision decisions, epsilon %.3f, loss %s, "
            "%d updates; saved in %.2f s",
            row["episode"],
            reason,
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
            self.last_save_s,
        )

    def _save(self, row: dict[str, Any]) -> None:
        wall_s = self.wall_before_s + time.perf_counter() - self.started
        described = self._describe()
        trainer = {
            "episode": row["episode"],
            "metrics": [{k: r[k] for k in TRAIN_FIELDS if k in r} for r in self.rows],
            "online_metrics": self.rows,
            "wall_s": wall_s,
            "args": described,
            "mode": "online",
        }
        tag = f"ep-{row['episode']:06d}"
        self.last_checkpoint = checkpoint.save(
            self.root, tag, self.dqn, self.replay, self.rng, trainer
        )
        self._write_metrics()
        model_io.export(
            self.dqn.online,
            self.model_path,
            {"episodes": len(self.rows), "train_wall_s": round(wall_s, 1), "args": described},
        )

    def _write_metrics(self) -> None:
        buffer = io.StringIO()
        writer = csv.DictWriter(
            buffer, fieldnames=METRIC_FIELDS, lineterminator="\n", extrasaction="ignore"
        )
        writer.writeheader()
        writer.writerows(self.rows)
        checkpoint.atomic_write_bytes(self.metrics_path, buffer.getvalue().encode())

    def _describe(self) -> dict[str, Any]:
        described = asdict(self.config)
        for key in ("out", "map_path", "init_model"):
            described[key] = str(described[key]) if described[key] is not None else None
        described["mode"] = "online"
        return described

    def _learn_error(self, error: Exception) -> None:
        kind = type(error).__name__
        seen = self._errors.get(kind, 0)
        self._errors[kind] = seen + 1
        if seen == 0:
            log.exception("online learning error (%s); the car keeps driving", kind)

    # ---- figures -------------------------------------------------------------------------
    def health(self) -> dict[str, Any]:
        """The /healthz extra: where learning stands (cheap, never raises)."""
        episode = self.episode
        return {
            "learning": {
                "active": self.learning,
                "episode": episode.index,
                "episode_decisions": episode.steps,
                "episode_progress_m": round(self.progress.progress_m, 1),
                "lap_m": round(self.track.max_s, 1),
                "episodes_done": len(self.rows),
                "total_steps": self.dqn.steps,
                "updates": self.dqn.updates,
                "epsilon": round(self.dqn.epsilon, 4),
                "replay_size": len(self.replay),
                "connections": self.connections,
                "dropped_transitions": self.dropped_transitions,
                "errors": dict(self._errors),
                "last_checkpoint": str(self.last_checkpoint) if self.last_checkpoint else None,
                "last_save_s": self.last_save_s,
            }
        }
