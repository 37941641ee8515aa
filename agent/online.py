"""Online learning through the bridge: the DQN learns from whatever simulator is connected.

`OnlineLearner` is one learner shared by every connection of a server (`serve --train`); its
`controller_factory` makes one `OnlineController` per websocket. Per data frame the controller's
`observe` builds the scene; when a decision is due the learner runs the shared decision step
(agent/decision_step.py, the same as the in-process env and `lanechange train`): it closes the
previous decision's transition (reward from the telemetry frames since then, collisions from
positions, never ground truth), stores it in the split replay and learns when due, then picks
the next action epsilon-greedily and hands it to the controller, whose safety check may veto it
(the rule-based DQN). Only the frames differ from the env: they arrive instead of being asked for.

Where "store, maybe learn" runs (agent/online_worker.py): inline, on the frame's thread (the
library default: deterministic), or in a background worker thread (`background=True`, what
`serve --train` uses), so a frame never waits on a gradient step or a checkpoint; decisions then
act with a copy of the network refreshed from the learner between frames.

One episode is one lap: the ego's telemetry s is unwrapped frame by frame (agent/lap_progress.py)
and a lap ends when the car has driven max_s (less 10 m of slack) since the episode began; a
decision cap or a time cap truncates it instead, and so does a reconnect that finds the car
elsewhere than where the last connection left it (a restarted simulator starts at the start
line): "car moved". After every episode: an atomic checkpoint (the same layout and trainer
record as `lanechange train`, so either can resume the other), a metrics row in metrics.csv and
the exported greedy model (model.safetensors, for `serve --model`): agent/online_records.py.

Invariants:
- A new connection continues the same learner (weights, replay, epsilon, episode, lap
  progress); the transition left open by the previous connection is dropped, never stored with
  a reward that mixes two connections. Only the newest connection learns; an older one still
  open keeps driving greedily.
- Learning never breaks driving: an error in the learning work is logged (once per kind) and
  the frame is still answered by the controller.
- The per-frame work is the controller's plus an s difference; the DQN forward pass and the
  decision step happen only at decisions (about one per simulated second), the checkpoint at
  episode ends (in the worker, with `background`).
"""

from __future__ import annotations

import copy
import logging
import threading
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agent import checkpoint, model_io
from agent.decision_step import Observation, OpenDecision, close_decision
from agent.dqn import DQN, DQNConfig, epsilon
from agent.lap_progress import LAP_SLACK_M, MAX_S_JUMP_M, LapProgress
from agent.network import ACTIONS
from agent.online_records import METRIC_FIELDS, TRAIN_FIELDS, Episode, episode_row, save_run
from agent.online_worker import BackgroundLearning, InlineLearning
from agent.replay import SplitReplayBuffer
from agent.reward import PAPER_REWARD, DecisionPeriod, RewardConfig
from agent.rollout import load_track
from agent.state import encode
from planner.actions import Action
from planner.config import PlannerConfig
from planner.lane_controller import Decision, LaneChangeController
from planner.messages import Control, Telemetry
from planner.scene import Scene
from planner.track import Track

__all__ = [
    "LAP_SLACK_M",
    "MAX_S_JUMP_M",
    "METRIC_FIELDS",
    "TRAIN_FIELDS",
    "LapProgress",
    "OnlineConfig",
    "OnlineController",
    "OnlineError",
    "OnlineLearner",
]

log = logging.getLogger("agent.online")

METRICS = "metrics.csv"
MODEL = "model.safetensors"
CHECKPOINTS = "checkpoints"
MAX_EPISODE_SIM_S = 900.0  # a lap takes about 330 s at 47 MPH; 900 s means the car is stuck
SAMPLE_RNG = "sample_rng"  # trainer-record key of the background worker's sampling Generator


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
    background: store and learn in a worker thread (frames never wait on a gradient step);
        False: on the frame's thread, deterministic (exploration and replay sampling then share
        one Generator, as in `lanechange train`).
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
    background: bool = False
    dqn: DQNConfig = field(default_factory=DQNConfig)
    reward: RewardConfig = PAPER_REWARD
    planner: PlannerConfig = field(default_factory=PlannerConfig)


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
        self._sample_state: dict[str, Any] | None = None
        self._setup()
        self.progress = LapProgress(self.track.max_s)
        self.episode = Episode(int(self.rows[-1]["episode"]) + 1 if self.rows else 0)
        self._pending: OpenDecision | None = None
        self._period = DecisionPeriod()
        self._active_token = 0
        self._next_token = 1
        self._connection_starts = False
        self.connections = 0
        self.dropped_transitions = 0
        self.episodes_ended = len(self.rows)  # on the frame side (rows follow in the worker)
        self._errors: dict[str, int] = {}
        self._errors_lock = threading.Lock()
        self.steps = self.dqn.steps  # transitions handed to the learning side (epsilon's step)
        if config.background:
            sample_rng = np.random.default_rng([config.seed, 1])
            if self._sample_state is not None:
                sample_rng.bit_generator.state = self._sample_state
            self.learning_side: InlineLearning = BackgroundLearning(
                self.dqn, self.replay, sample_rng, self._learn_error
            )
        else:
            self.learning_side = InlineLearning(self.dqn, self.replay, self.rng, self._learn_error)

    @property
    def learning(self) -> bool:
        """False after the DQN diverged: the car keeps driving greedily, no more updates."""
        return self.learning_side.learning

    def close(self) -> None:
        """Finish the queued learning work (the background worker) and stop it."""
        self.learning_side.close()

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
            self._sample_state = trainer.get(SAMPLE_RNG)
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
        action = self._act(obs)
        self._pending = OpenDecision.on(obs, action, scene)
        self._period.reset()
        return Action(action)

    def _act(self, obs: Observation) -> int:
        """Epsilon-greedy at the current step's epsilon (greedy once learning has stopped);
        the same rule and Generator use as DQN.act."""
        side = self.learning_side
        side.refresh()
        if side.learning and self.rng.random() < epsilon(self.steps, self.dqn.config):
            return int(self.rng.integers(0, ACTIONS))
        return side.greedy(obs)

    def _greedy(self, scene: Scene) -> Action:
        self.learning_side.refresh()
        return Action(self.learning_side.greedy(encode(scene)))

    def _note_decision(self, decision: Decision | None) -> None:
        pending = self._pending
        if decision is None or pending is None:
            return
        episode = self.episode
        pending.note(decision)
        episode.asked_changes += int(decision.action_asked != Action.KEEP)
        episode.illegal_changes += int(decision.illegal)
        episode.vetoes += int(decision.vetoed)
        episode.lane_changes += int(pending.changed)

    def _close(self, next_obs: Observation, terminated: bool) -> None:
        """The shared decision step: the open transition with the reward of the frames since its
        decision, handed to the learning side to store and learn."""
        pending, self._pending = self._pending, None
        assert pending is not None
        transition = close_decision(pending, self._period, next_obs, terminated, self.config.reward)
        episode = self.episode
        episode.steps += 1
        episode.reward_sum += transition.reward
        assert transition.outcome is not None
        episode.collision_decisions += int(transition.outcome.collision)
        self.steps += 1
        self.learning_side.submit(transition, episode.losses)

    # ---- episode ends --------------------------------------------------------------------
    def _end_episode(self, scene: Scene, reason: str, obs: Observation | None = None) -> None:
        if self._pending is not None:
            self._close(obs if obs is not None else encode(scene), terminated=reason == "lap")
        self._period.reset()
        episode = self.episode
        wall_s = time.perf_counter() - episode.started_wall
        self.episode = Episode(episode.index + 1, connections=1)
        self.episodes_ended += 1
        rng = copy.deepcopy(self.rng)  # exploration's state now, for the checkpoint
        self.learning_side.call(lambda: self._record(episode, reason, wall_s, rng))

    def _record(
        self, episode: Episode, reason: str, wall_s: float, rng: np.random.Generator
    ) -> None:
        """Episode-end job of the learning side: the row, the checkpoint, the log line."""
        row = episode_row(episode, reason, wall_s, self.dqn, self.replay)
        self.rows.append(row)
        saved = time.perf_counter()
        try:
            self._save(rng)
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

    def _save(self, rng: np.random.Generator) -> None:
        extra: dict[str, Any] = {}
        if self.config.background:
            extra[SAMPLE_RNG] = self.learning_side.sample_rng.bit_generator.state
        self.last_checkpoint = save_run(
            self.rows,
            self.dqn,
            self.replay,
            rng,
            self.wall_before_s + time.perf_counter() - self.started,
            self._describe(),
            extra,
            (self.root, self.metrics_path, self.model_path),
        )

    def _describe(self) -> dict[str, Any]:
        described = asdict(self.config)
        for key in ("out", "map_path", "init_model"):
            described[key] = str(described[key]) if described[key] is not None else None
        described["mode"] = "online"
        return described

    def _learn_error(self, error: Exception) -> None:
        kind = type(error).__name__
        with self._errors_lock:
            seen = self._errors.get(kind, 0)
            self._errors[kind] = seen + 1
        if seen == 0:
            log.exception("online learning error (%s); the car keeps driving", kind)

    # ---- figures -------------------------------------------------------------------------
    def health(self) -> dict[str, Any]:
        """The /healthz extra: where learning stands (cheap, never raises)."""
        episode = self.episode
        side = self.learning_side
        updates_ms = list(side.update_ms)
        return {
            "learning": {
                "active": self.learning,
                "mode": side.mode,
                "episode": episode.index,
                "episode_decisions": episode.steps,
                "episode_progress_m": round(self.progress.progress_m, 1),
                "lap_m": round(self.track.max_s, 1),
                "episodes_done": self.episodes_ended,
                "episodes_saved": len(self.rows),
                "total_steps": self.dqn.steps,
                "updates": self.dqn.updates,
                "epsilon": round(epsilon(self.steps, self.dqn.config), 4),
                "replay_size": len(self.replay),
                "queued": side.queue_size(),
                "update_ms_p50": _percentile(updates_ms, 50),
                "update_ms_p99": _percentile(updates_ms, 99),
                "connections": self.connections,
                "dropped_transitions": self.dropped_transitions,
                "errors": dict(self._errors),
                "last_checkpoint": str(self.last_checkpoint) if self.last_checkpoint else None,
                "last_save_s": self.last_save_s,
            }
        }


def _percentile(values: list[float], q: float) -> float | None:
    return round(float(np.percentile(values, q)), 3) if values else None
