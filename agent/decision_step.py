"""The decision step: what happens when a decision period ends. Shared by the in-process env
(agent/env.py with the training loop of agent/train.py) and online learning through the bridge
(agent/online.py), so both learn exactly the same thing from the same frames.

A decision opens a period (`OpenDecision`: the observation it was made on, the action asked,
whether a car was ahead, then what the controller did with it). Frames of the period go into a
`DecisionPeriod` (agent/reward.py). At the next decision, or at the episode's end, the period
closes:
1. observe and reward: `close_decision` turns the open decision, the period and the next
   observation into a `Transition` with the paper's reward (Eq. 7);
2. store and maybe learn: `store_and_learn` puts it in the split replay (`store`), counts the
   step (epsilon, target sync) and takes a gradient step when one is due (`update_due`).
The env does 1 inside `step()` (Gymnasium hands the transition to the caller); online learning
does 1 and 2 in that order; the training loop does 2's parts with what `step()` returned, its
gradient step overlapping the next env step (agent/train.py, agent/learner.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agent.dqn import DQN
from agent.replay import NStepAccumulator, SplitReplayBuffer
from agent.reward import DecisionOutcome, DecisionPeriod, RewardConfig, car_ahead
from agent.reward import reward as paper_reward
from planner.actions import Action
from planner.lane_controller import Decision
from planner.scene import Scene

Observation = dict[str, np.ndarray]


@dataclass
class OpenDecision:
    """A decision whose transition closes at the next decision (or the episode's end)."""

    obs: Observation
    action: int
    car_ahead: bool
    illegal: bool = False
    changed: bool = False
    vetoed: bool = False

    @classmethod
    def on(cls, obs: Observation, action: int, scene: Scene) -> OpenDecision:
        """The decision `action` made on `scene` (observed as `obs`)."""
        return cls(obs, int(action), car_ahead(scene))

    def note(self, decision: Decision) -> None:
        """What the controller did with the request (illegal, vetoed, or a change started)."""
        self.illegal = decision.illegal
        self.vetoed = decision.vetoed
        self.changed = decision.action_taken != Action.KEEP


@dataclass(frozen=True)
class Transition:
    """One closed decision period, as it goes into the replay."""

    obs: Observation
    action: int
    reward: float
    next_obs: Observation
    terminated: bool
    outcome: DecisionOutcome | None = None  # None where the caller only has the reward
    truncated: bool = False  # the episode was cut here (pending n-step sums are dropped)


def close_decision(
    decision: OpenDecision,
    period: DecisionPeriod,
    next_obs: Observation,
    terminated: bool,
    config: RewardConfig,
) -> Transition:
    """The transition of a period that just ended, with its reward from telemetry only."""
    outcome = DecisionOutcome(
        asked=Action(decision.action),
        illegal=decision.illegal,
        changed=decision.changed,
        car_ahead=decision.car_ahead,
        collision=period.collision,
        mean_speed_mph=period.mean_speed_mph,
    )
    reward = float(paper_reward(outcome, config))
    return Transition(decision.obs, decision.action, reward, next_obs, terminated, outcome)


def store(
    replay: SplitReplayBuffer, transition: Transition, nstep: NStepAccumulator | None = None
) -> None:
    """Put the transition into the replay, through `nstep` (which turns 1-step transitions
    into the n-step ones the DQN's config asks for) when given."""
    t = transition
    if nstep is None:
        ready = [(t.obs, t.action, t.reward, t.next_obs, t.terminated)]
    else:
        ready = nstep.add(t.obs, t.action, t.reward, t.next_obs, t.terminated, t.truncated)
    for item in ready:
        replay.add(*item)


def update_due(dqn: DQN, replay: SplitReplayBuffer, learning: bool = True) -> bool:
    """Whether a gradient step is due after the step just counted: enough transitions stored
    and every `train_every` steps."""
    config = dqn.config
    return (
        learning and len(replay) >= config.learning_starts and dqn.steps % config.train_every == 0
    )


def store_and_learn(
    dqn: DQN,
    replay: SplitReplayBuffer,
    rng: np.random.Generator,
    transition: Transition,
    learning: bool = True,
    nstep: NStepAccumulator | None = None,
) -> float | None:
    """Store the transition, count the step (epsilon, target sync) and take one gradient step
    when due, all at once (online learning); returns the loss (None: no step, or a skipped
    non-finite one). May raise TrainingDiverged. The training loop runs the same parts with
    the gradient step pipelined (agent/train.py)."""
    store(replay, transition, nstep)
    dqn.on_step()
    if update_due(dqn, replay, learning):
        return dqn.update(replay.sample(dqn.config.batch_size, rng))
    return None
