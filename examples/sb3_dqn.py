"""Train Stable-Baselines3's DQN on our Gymnasium env, unchanged, and save it for `--policy sb3:`.

    pip install 'lanechange[sb3]'
    python examples/sb3_dqn.py --steps 20000 --out runs/sb3/dqn.zip
    lanechange evaluate --policies rule-based,sb3:runs/sb3/dqn.zip --episodes 5
    lanechange serve --policy sb3:runs/sb3/dqn.zip      # drives the real simulator

The env (agent.env.LaneChangeEnv) gives a Dict observation {"grid": 45x3, "vector": 3}, so SB3's
"MultiInputPolicy" applies; one step is one decision period of about a second, one episode one
lap. The safety check is on in training and when the model drives (the paper's rule-based DQN).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000, help="env steps (decisions)")
    parser.add_argument("--out", type=Path, default=Path("runs/sb3/dqn.zip"))
    parser.add_argument("--map", type=Path, default=None, help="highway_map.csv (default: ours)")
    parser.add_argument("--traffic", default="udacity")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    from stable_baselines3 import DQN
    from stable_baselines3.common.logger import HumanOutputFormat, Logger

    from agent.env import EnvConfig, LaneChangeEnv

    env = LaneChangeEnv(EnvConfig(map_path=args.map, traffic=args.traffic))
    model = DQN(
        "MultiInputPolicy",
        env,
        learning_rate=2.5e-4,
        buffer_size=50_000,
        learning_starts=200,
        batch_size=64,
        gamma=0.95,
        target_update_interval=1000,
        exploration_fraction=0.5,
        exploration_final_eps=0.03,
        seed=args.seed,
        verbose=1,
    )
    # Progress to stdout only: SB3's default logger also leaves an empty folder in /tmp per run.
    model.set_logger(Logger(folder=None, output_formats=[HumanOutputFormat(sys.stdout)]))
    model.learn(total_timesteps=args.steps, progress_bar=False)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    model.save(str(args.out))
    print(f"saved {args.out}; drive it with: lanechange evaluate --policies sb3:{args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
