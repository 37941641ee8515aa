"""Ray scale-out figures: evaluation laps and training laps per minute, 1 vs 2 workers.

`eval_laps_per_min`: a lap is one whole in-process evaluation lap of the generated track
(rule-based policy, udacity traffic, 10 physics ticks per frame to keep the bench short), the
work `lanechange evaluate` does per lap. Measured for one local process (laps in a row) and for
Ray with 2 workers (`evaluate --ray`), both after one warm-up lap per process, so worker start-up
is not counted. Target: Ray with 2 workers >= 1.7x one process.

`train_laps_per_min`: a lap is a short training episode of `train --actors N` (40 decisions,
10 ticks per frame, one gradient step per transition once the replay holds 64), timed from the
first finished lap to the last (actor start-up not counted), for --actors 1 and --actors 2.
With it the learner's `learner_updates_per_s` (gradient steps per second of update time) and
`transitions_per_s` (what the actors delivered): the README's scaling estimate uses both.

Skipped with a note when Ray is not installed.
"""

from __future__ import annotations

import logging
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

WORKERS = 2


def _hold_worker(seconds: float) -> int:
    """Import what a lap needs, then keep this worker busy a moment; its pid."""
    import os

    from agent.evaluate import make_lap_runner  # noqa: F401 (the import is the warm-up)
    from agent.rollout import load_track

    load_track(None)
    time.sleep(seconds)
    return os.getpid()


def _warm_workers(rounds: int = 10) -> None:
    """Ray starts workers lazily: until WORKERS tasks held at once land on WORKERS distinct
    processes, a timed lap could include a worker's start-up (torch import and all)."""
    import ray

    task = ray.remote(num_cpus=1)(_hold_worker)
    for _ in range(rounds):
        if len(set(ray.get([task.remote(1.0) for _ in range(WORKERS)]))) == WORKERS:
            return


def _eval_figures(laps: int) -> dict[str, Any]:
    from agent.distributed.evaluate import RayLapRunner
    from agent.evaluate import make_lap_runner
    from agent.seeds import eval_seed

    ticks = 10
    seeds = [eval_seed(0, j) for j in range(laps + WORKERS)]
    local = make_lap_runner(None, "udacity", ticks)
    local("rule-based", seeds[0])  # warm-up: track and imports
    started = time.perf_counter()
    for sim_seed in seeds[WORKERS:]:
        local("rule-based", sim_seed)
    local_s = time.perf_counter() - started

    _warm_workers()
    warm = RayLapRunner([("rule-based", s) for s in seeds[:WORKERS]], None, "udacity", ticks)
    for sim_seed in seeds[:WORKERS]:
        warm("rule-based", sim_seed)  # one lap per worker: track and runner cached
    started = time.perf_counter()
    jobs = [("rule-based", s) for s in seeds[WORKERS:]]
    runner = RayLapRunner(jobs, None, "udacity", ticks)
    for job in jobs:
        runner(*job)
    ray_s = time.perf_counter() - started
    local_rate, ray_rate = laps * 60 / local_s, laps * 60 / ray_s
    return {
        "eval_laps": laps,
        "eval_laps_per_min_1_process": round(local_rate, 2),
        f"eval_laps_per_min_ray_{WORKERS}_workers": round(ray_rate, 2),
        "eval_ray_speedup": round(ray_rate / local_rate, 2),
        "eval_ray_speedup_target": 1.7,
    }


def _train_figures(actors: int, laps: int) -> dict[str, Any]:
    from agent.distributed.apex import ApexArgs, ApexTrainer
    from agent.dqn import DQNConfig
    from agent.env import EnvConfig
    from agent.train import TrainArgs

    finished: list[float] = []
    with tempfile.TemporaryDirectory() as folder:
        args = TrainArgs(
            episodes=laps,
            seed=0,
            out=Path(folder),
            env=replace(EnvConfig(), max_steps=40),
            dqn=replace(DQNConfig(), learning_starts=64),
        )
        trainer = ApexTrainer(
            args,
            ApexArgs(actors=actors),
            progress=False,
            on_episode=lambda row: finished.append(time.perf_counter()),
        )
        started = time.perf_counter()
        result = trainer.run()
        wall = time.perf_counter() - started
    span = finished[-1] - finished[0]
    updates = result.dqn.updates
    return {
        f"train_laps_per_min_actors_{actors}": round((len(finished) - 1) * 60 / span, 2),
        f"train_learner_updates_per_s_actors_{actors}": round(updates / trainer.updates_timed_s, 1)
        if updates
        else None,
        f"train_transitions_per_s_actors_{actors}": round(trainer.transitions_seen / wall, 1),
        f"train_update_share_of_wall_actors_{actors}": round(trainer.updates_timed_s / wall, 3),
    }


def run(quick: bool = False) -> dict[str, Any]:
    from agent.distributed.cluster import RayMissing, connect, require_ray
    from agent.dqn import configure_threads

    try:
        ray = require_ray()
    except RayMissing as error:
        return {"ray_bench": f"skipped: {error}"}
    configure_threads(1)
    logging.getLogger("planner").setLevel(logging.WARNING)
    connect(None, num_cpus=WORKERS)
    try:
        figures: dict[str, Any] = {}
        rounds = 1 if quick else 3
        evals = [_eval_figures(2 if quick else 4) for _ in range(rounds)]
        for key in evals[0]:
            values = [e[key] for e in evals]
            figures[key] = statistics.median(values) if isinstance(values[0], float) else values[0]
        figures["eval_ray_speedup_all"] = [e["eval_ray_speedup"] for e in evals]
        laps = 4 if quick else 8
        for actors in (1, 2):
            figures.update(_train_figures(actors, laps))
        figures["train_lap_decisions"] = 40
        return figures
    finally:
        ray.shutdown()
