"""Online learning through the bridge: the DQN learns from whatever simulator is connected.

`OnlineLearner` is one learner shared by every connection of a server (`serve --train`); its
`controller_factory` makes one `OnlineController` per websocket. Per data frame the controller's
`observe` builds the scene; when a decision is due the learner runs the shared decision step
(agent/decision_step.py, the same as the in-process env and `lanechange train`): it closes the
previous decision's transition (reward from the telemetry frames since then, collisions from
positions, never ground truth), stores it in the split replay and learns when due, then picks
the next action epsilon-greedily and hands it to the controller, whose safety check may veto it
(the rule-based DQN). Only the frames differ from the env: they arrive instead of being asked for.

Where "store, maybe learn" runs (`learn_in`): "inline", on the frame's thread (the library
default: deterministic; agent/online_worker.py), "thread", a worker thread of this process
(agent/online_worker.py), or "process", a learner process (agent/online_process.py, what
`serve --train` uses: frames never wait on a gradient step, a checkpoint or the GIL). With a
worker, decisions act with a copy of the network refreshed from the learner between frames.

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
  episode ends (in the worker or the learner process, unless inline).
- With a worker or a learner process, a frame's transitions and episode end are handed over
  once the frame's decision and plan are done, in order (`_flush`): waking the worker's or the
  queue's feeder thread earlier made it compete for the GIL with the decision's own torch calls
  (a decision frame took about 1-4 ms instead of 0.4). Inline, they are stored at once, so the
  action is chosen with the weights after the update, as in `lanechange train`.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch

from agent import checkpoint, model_io
from agent.decision_step import Observation, OpenDecision, Transition, close_decision
from agent.dqn import DQN, DQNConfig, epsilon
from agent.lap_progress import LAP_SLACK_M, MAX_S_JUMP_M, LapProgress
from agent.network import ACTIONS
from agent.online_child import PRIORITIES
from agent.online_process import ProcessLearning, ProcessStart, RemoteError
from agent.online_records import (
    METRIC_FIELDS,
    SAMPLE_RNG,
    TRAIN_FIELDS,
    Episode,
    EpisodeEnd,
    Recorder,
)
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
LEARN_IN = ("inline", "thread", "process")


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
    torch_threads: set torch's intra-op threads (process-wide, and the learner process's)
        when not None.
    learn_in: where to store and learn: "inline" on the frame's thread, deterministic
        (exploration and replay sampling then share one Generator, as in `lanechange train`);
        "thread" in a worker thread; "process" in a learner process (frames never wait on a
        gradient step). A worker samples the replay with its own Generator (seed [seed, 1]).
    learner_priority: the learner process's CPU priority: "idle" (SCHED_IDLE: it learns on
        spare CPU only, so a gradient step never takes a core from a frame) or "normal".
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
    learn_in: Literal["inline", "thread", "process"] = "inline"
    learner_priority: Literal["idle", "normal"] = "idle"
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
    """The DQN, its replay and the episode bookkeeping, shared by all connections.

    With a learner process (`learn_in="process"`), `dqn` is only the start it was handed and
    the learning side's `counters()`, `rows` and checkpoints say where learning stands."""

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
        if config.learn_in not in LEARN_IN:
            raise OnlineError(f"learn_in must be one of {', '.join(LEARN_IN)}")
        if config.learner_priority not in PRIORITIES:
            raise OnlineError(f"learner_priority must be one of {', '.join(PRIORITIES)}")
        self.wall_before_s = 0.0
        self.started = time.perf_counter()
        self._found: Path | None = None  # the checkpoint this run resumes
        self._sample_state: dict[str, Any] | None = None
        self.dqn: DQN
        self.replay: SplitReplayBuffer
        self.rng: np.random.Generator  # exploration (inline: replay sampling too)
        rows = self._setup()
        self.progress = LapProgress(self.track.max_s)
        self.episode = Episode(int(rows[-1]["episode"]) + 1 if rows else 0)
        self._pending: OpenDecision | None = None
        self._period = DecisionPeriod()
        self._active_token = 0
        self._next_token = 1
        self._connection_starts = False
        self.connections = 0
        self.dropped_transitions = 0
        self.episodes_ended = len(rows)  # on the frame side (rows follow on the learning side)
        self._errors: dict[str, int] = {}
        self._errors_lock = threading.Lock()
        self.steps = self.dqn.steps  # transitions handed to the learning side (epsilon's step)
        self.learning_side = self._learning_side(rows)
        self._defer_handover = config.learn_in != "inline"
        self._handover: list[Transition | EpisodeEnd] = []  # this frame's, for the worker

    def _learning_side(self, rows: list[dict[str, Any]]) -> InlineLearning | ProcessLearning:
        cfg = self.config
        paths = (self.root, self.metrics_path, self.model_path)
        recorder = Recorder(rows, self._describe(), paths, self._found)
        if cfg.learn_in == "inline":
            return InlineLearning(self.dqn, self.replay, self.rng, self._learn_error, recorder)
        sample_rng = np.random.default_rng([cfg.seed, 1])
        if self._sample_state is not None:
            sample_rng.bit_generator.state = self._sample_state
        if cfg.learn_in == "thread":
            return BackgroundLearning(
                self.dqn, self.replay, sample_rng, self._learn_error, recorder
            )
        threads = cfg.torch_threads or torch.get_num_threads()
        start = ProcessStart.of(
            self.dqn,
            cfg.seed,
            self._found,
            sample_rng,
            recorder,
            len(self.replay),
            threads,
            cfg.learner_priority,
        )
        self.replay = SplitReplayBuffer(1)  # the learner process holds the replay
        return ProcessLearning(start, self.dqn, self._learn_error)

    @property
    def learning(self) -> bool:
        """False after the DQN diverged (or the learner process died): the car keeps driving
        greedily, no more updates."""
        return self.learning_side.learning

    @property
    def rows(self) -> list[dict[str, Any]]:
        """The metrics rows of the episodes saved so far (a resumed run's included)."""
        return self.learning_side.rows

    @property
    def last_checkpoint(self) -> Path | None:
        return self.learning_side.last_checkpoint

    @property
    def last_save_s(self) -> float | None:
        return self.learning_side.last_save_s

    def close(self) -> None:
        """Finish the queued learning work (a worker's or the learner process's) and stop it."""
        with self._lock:
            self._flush()
        self.learning_side.close()

    # ---- set-up --------------------------------------------------------------------------
    def _setup(self) -> list[dict[str, Any]]:
        """The DQN, replay and exploration Generator, fresh or from the checkpoint to resume;
        returns the rows of the episodes saved so far."""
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
            rows = list(trainer.get("online_metrics") or trainer["metrics"])
            self.wall_before_s = float(trainer["wall_s"])
            self._sample_state = trainer.get(SAMPLE_RNG)
            self._found = found
            log.info("online learning resumes %s (episode %d)", found, len(rows) + 1)
            return rows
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
        return []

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
            try:
                return self._on_frame(conn, telemetry)
            finally:
                self._flush()  # after the frame's decision and plan (module docstring)

    def _on_frame(self, conn: OnlineController, telemetry: Telemetry) -> Control:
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
        self._hand_over(transition)

    # ---- episode ends --------------------------------------------------------------------
    def _end_episode(self, scene: Scene, reason: str, obs: Observation | None = None) -> None:
        if self._pending is not None:
            self._close(obs if obs is not None else encode(scene), terminated=reason == "lap")
        self._period.reset()
        episode = self.episode
        self.episode = Episode(episode.index + 1, connections=1)
        self.episodes_ended += 1
        now = time.perf_counter()
        end = EpisodeEnd(
            episode,
            reason,
            wall_s=now - episode.started_wall,
            run_wall_s=self.wall_before_s + now - self.started,
            rng_state=dict(self.rng.bit_generator.state),  # exploration's state now
        )
        self._hand_over(end)

    def _hand_over(self, item: Transition | EpisodeEnd) -> None:
        """To the learning side: at once inline, after the frame otherwise (`_flush`)."""
        if self._defer_handover:
            self._handover.append(item)
        elif isinstance(item, EpisodeEnd):
            self.learning_side.end_episode(item)
        else:
            self.learning_side.submit(item)

    def _flush(self) -> None:
        """Hand this frame's transitions and episode end to the worker, in order."""
        items, self._handover = self._handover, []
        for item in items:
            try:
                if isinstance(item, EpisodeEnd):
                    self.learning_side.end_episode(item)
                else:
                    self.learning_side.submit(item)
            except Exception as error:  # learning never breaks driving
                self._learn_error(error)

    def _describe(self) -> dict[str, Any]:
        described = asdict(self.config)
        for key in ("out", "map_path", "init_model"):
            described[key] = str(described[key]) if described[key] is not None else None
        described["mode"] = "online"
        return described

    def _learn_error(self, error: Exception) -> None:
        """Count an error of the learning work; log the first of each kind (the learner
        process's come as RemoteError, with the kind and traceback from there)."""
        kind = error.kind if isinstance(error, RemoteError) else type(error).__name__
        with self._errors_lock:
            seen = self._errors.get(kind, 0)
            self._errors[kind] = seen + 1
        if seen == 0 and isinstance(error, RemoteError):
            log.error("online learning error (%s); the car keeps driving\n%s", kind, error.details)
        elif seen == 0:
            log.error("online learning error (%s); the car keeps driving", kind, exc_info=error)

    # ---- figures -------------------------------------------------------------------------
    def health(self) -> dict[str, Any]:
        """The /healthz extra: where learning stands (cheap, never raises)."""
        episode = self.episode
        side = self.learning_side
        updates_ms = list(side.update_ms)
        counters = side.counters()
        return {
            "learning": {
                "active": self.learning,
                "stopped": side.stopped,
                "mode": side.mode,
                "learner_priority": getattr(side, "priority", None),
                "episode": episode.index,
                "episode_decisions": episode.steps,
                "episode_progress_m": round(self.progress.progress_m, 1),
                "lap_m": round(self.track.max_s, 1),
                "episodes_done": self.episodes_ended,
                "episodes_saved": len(self.rows),
                "total_steps": counters["steps"],
                "updates": counters["updates"],
                "epsilon": round(epsilon(self.steps, self.dqn.config), 4),
                "replay_size": counters["replay"],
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
