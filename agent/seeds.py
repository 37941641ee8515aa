"""Which simulator seeds training and evaluation use, so that they never overlap.

Training run seed S (0 <= S < 1000), episode i (0 <= i < 1000): simulator seed 1000 S + i,
all below 1 000 000. Evaluation seed E, lap j: simulator seed 1 000 000 + 1000 E + j, all at
or above 1 000 000. So an evaluation lap never replays a traffic draw the agent trained on.
"""

from __future__ import annotations

MAX_RUN_SEED = 1000
MAX_EPISODES = 1000
EVAL_OFFSET = 1_000_000


def train_seed(run_seed: int, episode: int) -> int:
    if not 0 <= run_seed < MAX_RUN_SEED:
        raise ValueError(f"training seed must be in [0, {MAX_RUN_SEED}), got {run_seed}")
    if not 0 <= episode < MAX_EPISODES:
        raise ValueError(f"episode must be in [0, {MAX_EPISODES}), got {episode}")
    return MAX_EPISODES * run_seed + episode


def eval_seed(eval_run_seed: int, lap: int) -> int:
    if not 0 <= eval_run_seed < MAX_RUN_SEED:
        raise ValueError(f"evaluation seed must be in [0, {MAX_RUN_SEED}), got {eval_run_seed}")
    if not 0 <= lap < MAX_EPISODES:
        raise ValueError(f"lap must be in [0, {MAX_EPISODES}), got {lap}")
    return EVAL_OFFSET + MAX_EPISODES * eval_run_seed + lap
