"""Named bundles of the one training config (`agent.train.TrainArgs`).

- "paper": the paper's setup exactly as far as it is stated (Sec. III-IV): the 45x3 grid + 3-vector
  state, Eq. 7 reward, the two-input CNN of Fig. 4, the split keep/change replay with half of
  each batch from each side, epsilon = max(0.99985^step, 0.03), 100 laps. What the paper leaves
  open (gamma, learning rate, batch, target period) is ours, in `agent.dqn.DQNConfig`.
- "default": the paper's setup plus the levers that paid in our ablation (README "## Learning"),
  with a budget that trains in under 30 minutes on 2 cores.

A CLI flag overrides one field of the chosen preset; every run records the full config it used.
"""

from __future__ import annotations

from dataclasses import replace

from agent.dqn import DQNConfig
from agent.env import EnvConfig
from agent.train import TrainArgs

PAPER = TrainArgs(episodes=100, env=EnvConfig(), dqn=DQNConfig())

DEFAULT = replace(
    PAPER,
    episodes=200,
    env=replace(PAPER.env, state="lookahead"),
    dqn=replace(PAPER.dqn, double=True, n_step=3, state="lookahead"),
)

PRESETS: dict[str, TrainArgs] = {"paper": PAPER, "default": DEFAULT}


def preset(name: str) -> TrainArgs:
    """The named preset; ValueError naming the choices when there is no such preset."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose from {', '.join(PRESETS)}")
    return PRESETS[name]


def with_levers(
    args: TrainArgs,
    *,
    double: bool | None = None,
    dueling: bool | None = None,
    n_step: int | None = None,
    state: str | None = None,
    gamma: float | None = None,
) -> TrainArgs:
    """`args` with the given levers changed (None: keep the preset's); the state goes to both
    the env and the network so that they always agree."""
    dqn = args.dqn
    env = args.env
    if double is not None:
        dqn = replace(dqn, double=double)
    if dueling is not None:
        dqn = replace(dqn, dueling=dueling)
    if n_step is not None:
        if n_step < 1:
            raise ValueError("--n-step must be at least 1")
        dqn = replace(dqn, n_step=n_step)
    if gamma is not None:
        if not 0.0 < gamma < 1.0:
            raise ValueError("--gamma must lie in (0, 1)")
        dqn = replace(dqn, gamma=gamma)
    if state is not None:
        dqn = replace(dqn, state=state)
        env = replace(env, state=state)
    return replace(args, dqn=dqn, env=env)
