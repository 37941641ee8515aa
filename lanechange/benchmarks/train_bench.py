"""`train_episode_s`: wall seconds per training lap (env + DQN updates + checkpoint), in-process.

Runs `agent.train.train` (with its default learner: a child process beside the env step on
CPU, agent/learner.py) for a few full laps (quick: one lap) in a temporary folder and reports
the median per-episode wall time, plus the projected time of the paper's 100 episodes. The
first episode includes the replay warm-up (no updates before `learning_starts`), so with more
than one lap the figure is the median of the rest.
"""

from __future__ import annotations

import logging
import statistics
import tempfile
from pathlib import Path
from typing import Any


def run(quick: bool = False) -> dict[str, Any]:
    from agent.dqn import configure_threads
    from agent.train import TrainArgs, train

    configure_threads(1)
    logging.getLogger("planner").setLevel(logging.WARNING)
    episodes = 1 if quick else 3
    with tempfile.TemporaryDirectory() as folder:
        result = train(TrainArgs(episodes=episodes, seed=0, out=Path(folder)), progress=False)
    walls = [float(r["wall_s"]) for r in result.rows]
    per_lap = statistics.median(walls[1:] if len(walls) > 1 else walls)
    return {
        "train_episode_s": round(per_lap, 3),
        "train_episode_s_all": walls,
        "train_100_episodes_projected_min": round(per_lap * 100 / 60, 2),
        "train_decisions_per_episode": [int(r["steps"]) for r in result.rows],
    }
