"""A Gymnasium env over the mock simulator's in-process API and the planner's controller.

One step is one decision period: the action goes to the controller as its decision, then the
world advances (K ticks per telemetry cycle, the controller planning each frame) until the
controller next wants a decision. One episode is one lap (terminated) or, if the lap takes too
long, a time cap (truncated). Observations are the paper's state (agent/state.py) as a Dict of
"grid" (the 45x3 grid, flat: 135) and "vector" (3); actions are Discrete(3) (keep, left,
right); rewards are the paper's (agent/reward.py), computed from telemetry only.

Same code path as the bridge: each frame is the telemetry the wire would carry (built without
the text round trip: agent/sim_telemetry.py), fed to the same `LaneChangeController`. Only the
socket is gone.

Ticks per cycle: 10 by default (one telemetry frame every 0.2 s of simulated time, five per
one-second decision period). The planner keeps exact copies of its points and handles 1 to 15
consumed per frame, so the lap is driven the same way (zero incidents in our checks); what the
agent sees is unchanged, and a training lap costs a tenth of the frames of lockstep (K = 1).
The cost: collisions are looked for in every fifth of a second rather than every tick.
Evaluation (agent/rollout.py) drives laps at K = 1, like a fast real simulator.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from agent.decision_step import OpenDecision, close_decision
from agent.reward import PAPER_REWARD, DecisionPeriod, RewardConfig
from agent.rollout import load_track
from agent.sim_telemetry import sim_telemetry
from agent.state import GRID_SHAPE, encode, vector_size
from mock_sim.api import MockSim
from planner.actions import Action
from planner.config import PlannerConfig
from planner.lane_controller import LaneChangeController
from planner.scene import Scene

DEFAULT_TICKS_PER_CYCLE = 10
MAX_LAP_SIM_S = 900.0  # a lap takes about 330 s at 47 MPH; 900 s means the car is stuck


@dataclass(frozen=True)
class EnvConfig:
    """map_path: highway_map.csv (None: the generated track); traffic: mock traffic model;
    ticks_per_cycle: physics ticks between frames; safety_check: the rule-based constraint;
    max_steps: decisions per episode before truncation (None: a whole lap);
    max_sim_s: simulated seconds per episode before truncation;
    state: "paper" (the paper's state) or "lookahead" (adds lane flow up to 200 m ahead)."""

    map_path: Path | None = None
    traffic: str = "udacity"
    ticks_per_cycle: int = DEFAULT_TICKS_PER_CYCLE
    safety_check: bool = True
    max_steps: int | None = None
    max_sim_s: float = MAX_LAP_SIM_S
    reward: RewardConfig = PAPER_REWARD
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    state: str = "paper"


class _NoPolicy:
    """The env decides; the controller must never ask its own policy."""

    def act(self, scene: Scene) -> Action:
        raise RuntimeError("the training env passes every decision to plan()")


class LaneChangeEnv(gym.Env[dict[str, np.ndarray], int]):
    """One lap of the mock simulator, one step per decision (see the module docstring)."""

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 (gymnasium's convention)

    def __init__(self, config: EnvConfig | None = None) -> None:
        super().__init__()
        self.config = config or EnvConfig()
        if self.config.ticks_per_cycle < 1:
            raise ValueError("ticks_per_cycle must be at least 1")
        self.observation_space = spaces.Dict(
            {
                "grid": spaces.Box(-1.0, 1.0, shape=GRID_SHAPE, dtype=np.float32),
                "vector": spaces.Box(
                    0.0, 1.0, shape=(vector_size(self.config.state),), dtype=np.float32
                ),
            }
        )
        self.action_space = spaces.Discrete(3)
        self.track = load_track(self.config.map_path)
        self.sim = MockSim(self.config.map_path, self.config.traffic, 0)
        self.controller: LaneChangeController | None = None
        self._scene: Scene | None = None
        self._obs: dict[str, np.ndarray] | None = None  # the observation of the open decision
        self._period = DecisionPeriod()
        self._steps = 0
        self._counts: dict[str, int] = {}

    # ---- gymnasium API --------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        sim_seed = seed if seed is not None else int(self.np_random.integers(0, 2**31 - 1))
        self.sim.reset(sim_seed)
        self.controller = LaneChangeController(
            self.track, _NoPolicy(), self.config.planner, safety_check=self.config.safety_check
        )
        self._steps = 0
        self._counts = {
            "asked_changes": 0,
            "illegal_changes": 0,
            "vetoes": 0,
            "collision_decisions": 0,
        }
        self._scene = self._observe()
        self._drive_to_decision()
        self._obs = encode(self._scene, self.config.state)
        return self._obs, {"sim_seed": sim_seed, "sim_time_s": self.sim.sim_time_s}

    def step(self, action: int) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        controller, scene, obs = self.controller, self._scene, self._obs
        if controller is None or scene is None or obs is None:
            raise RuntimeError("call reset() before step()")
        asked = Action(int(action))
        opened = OpenDecision.on(obs, int(asked), scene)
        self._apply(controller.plan(asked))
        decision = controller.last_decision
        assert decision is not None and decision.action_asked == asked
        opened.note(decision)
        self._period.reset()
        self._scene = self._observe()
        terminated, truncated = self._drive_to_decision()
        self._steps += 1
        if self.config.max_steps is not None and self._steps >= self.config.max_steps:
            truncated = True
        self._obs = encode(self._scene, self.config.state)
        # The shared decision step (agent/decision_step.py): the caller stores and learns.
        transition = close_decision(opened, self._period, self._obs, terminated, self.config.reward)
        outcome = transition.outcome
        self._counts["asked_changes"] += int(asked != Action.KEEP)
        self._counts["illegal_changes"] += int(decision.illegal)
        self._counts["vetoes"] += int(decision.vetoed)
        self._counts["collision_decisions"] += int(outcome.collision)
        info: dict[str, Any] = {
            "asked": int(asked),
            "taken": int(decision.action_taken),
            "illegal": decision.illegal,
            "vetoed": decision.vetoed,
            "veto_reason": decision.veto_reason,
            "changed": outcome.changed,
            "car_ahead": outcome.car_ahead,
            "collision": outcome.collision,
            "mean_speed_mph": outcome.mean_speed_mph,
            "sim_time_s": self.sim.sim_time_s,
        }
        if terminated or truncated:
            info["episode"] = self.episode_summary()
        return self._obs, transition.reward, terminated, truncated, info

    # ---- internals ------------------------------------------------------------------------
    def _observe(self) -> Scene:
        assert self.controller is not None
        telemetry = sim_telemetry(self.sim)
        self._period.add(telemetry)
        return self.controller.observe(telemetry)

    def _apply(self, control: Any) -> None:
        self.sim.apply_control(control.next_x, control.next_y)
        self.sim.advance(self.config.ticks_per_cycle)

    def _ended(self) -> tuple[bool, bool]:
        return self.sim.lap_completed, self.sim.sim_time_s >= self.config.max_sim_s

    def _drive_to_decision(self) -> tuple[bool, bool]:
        """Plan with no decision, frame after frame, until one is due or the episode ends."""
        assert self.controller is not None
        while True:
            terminated, truncated = self._ended()
            if terminated or truncated:
                return terminated, truncated
            if self.controller.decision_due():
                return False, False
            self._apply(self.controller.plan(None))
            self._scene = self._observe()

    def episode_summary(self) -> dict[str, Any]:
        """The mock's lap summary (ground truth) plus the env's decision counters."""
        lap = self.sim.lap_summary()
        return {
            "avg_speed_mph": lap["avg_speed_mph"],
            "lane_changes": lap["lane_changes"],
            "completed_lap": lap["completed_lap"],
            "sim_time_s": lap["sim_time_s"],
            "distance_m": lap["distance_m"],
            "monitor_collisions": lap["collisions"],
            "monitor_incidents": int(sum(lap["incidents"].values())),
            "incidents": lap["incidents"],
            "steps": self._steps,
            **self._counts,
        }
