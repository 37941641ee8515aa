"""`lanechange evaluate --ray`: every lap of the evaluation is one Ray task, all sent at once.

`RayLapRunner` is a drop-in `agent.evaluate.LapRunner`: built with the full list of (policy,
simulator seed) jobs, it submits them all on construction and hands each result back when
`agent.evaluate.evaluate` asks for it, in the same order as the local run. Each task builds
the same in-process runner (`agent.evaluate.make_lap_runner`) on its worker, so a lap's figures
do not depend on where it ran: the JSON matches the local run's apart from wall times.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agent.distributed.cluster import (
    ShippedFile,
    connect,
    materialise,
    quiet_worker,
    require_ray,
    ship,
)
from agent.seeds import eval_seed


@dataclass(frozen=True)
class LapSettings:
    """What every lap task needs besides its policy and seed."""

    map_file: ShippedFile | None
    traffic: str
    ticks_per_cycle: int
    model_file: ShippedFile | None

    @property
    def key(self) -> tuple[Any, ...]:
        return (
            self.map_file.digest if self.map_file else None,
            self.traffic,
            self.ticks_per_cycle,
            self.model_file.digest if self.model_file else None,
        )


def eval_jobs(policies: Sequence[str], episodes: int, seed: int) -> list[tuple[str, int]]:
    """(policy, simulator seed) in the order `agent.evaluate.evaluate` runs them."""
    seeds = [eval_seed(seed, lap) for lap in range(episodes)]
    return [(name, sim_seed) for name in policies for sim_seed in seeds]


_RUNNERS: dict[tuple[Any, ...], Any] = {}  # per worker process: maps, tracks and models load once


def run_lap_task(settings: LapSettings, policy: str, sim_seed: int) -> dict[str, Any]:
    """One evaluation lap on a Ray worker (also callable in-process, for tests)."""
    from agent.evaluate import make_lap_runner

    quiet_worker()
    runner = _RUNNERS.get(settings.key)
    if runner is None:
        runner = make_lap_runner(
            materialise(settings.map_file),
            settings.traffic,
            settings.ticks_per_cycle,
            materialise(settings.model_file),
        )
        _RUNNERS[settings.key] = runner
    return dict(runner(policy, sim_seed))


class RayLapRunner:
    """A LapRunner whose laps run as Ray tasks, submitted up front (see the module docstring)."""

    def __init__(
        self,
        jobs: Sequence[tuple[str, int]],
        map_path: Path | None = None,
        traffic: str = "udacity",
        ticks_per_cycle: int = 1,
        model_path: Path | None = None,
        address: str | None = None,
    ) -> None:
        self._ray = connect(address)
        # A worker drives a copy of the map (materialise); its laps name the caller's file.
        self._map_label = str(map_path) if map_path is not None else None
        settings = LapSettings(
            ship(map_path), traffic, ticks_per_cycle, ship(model_path, (".json",))
        )
        self._task = self._ray.remote(num_cpus=1, max_retries=2)(run_lap_task)
        self._settings = self._ray.put(settings)
        self._pending: dict[tuple[str, int], Any] = {}
        for job in jobs:
            self._pending.setdefault(job, self._submit(*job))

    def _submit(self, policy: str, sim_seed: int) -> Any:
        return self._task.remote(self._settings, policy, sim_seed)

    def __call__(self, policy: str, sim_seed: int) -> Mapping[str, Any]:
        ref = self._pending.pop((policy, sim_seed), None)
        if ref is None:  # a job the caller did not announce: run it now
            ref = self._submit(policy, sim_seed)
        try:
            lap = dict(self._ray.get(ref))
        except self._ray.exceptions.RayTaskError as error:
            cause = getattr(error, "cause", None)
            if isinstance(cause, Exception):
                raise cause from None  # the worker's own error (a bad model, a bad map)
            raise
        if self._map_label is not None and "map" in lap:
            lap["map"] = self._map_label
        return lap

    def cancel(self) -> None:
        """Drop the laps nobody asked for (after an error or an interrupt)."""
        for ref in self._pending.values():
            self._ray.cancel(ref)
        self._pending.clear()


def ray_lap_runner(
    policies: Sequence[str],
    episodes: int,
    seed: int,
    map_path: Path | None,
    traffic: str,
    ticks_per_cycle: int,
    model_path: Path | None,
    address: str | None = None,
) -> RayLapRunner:
    """The runner for `evaluate(policies, episodes, seed, ...)`, every lap already submitted."""
    require_ray()
    return RayLapRunner(
        eval_jobs(policies, episodes, seed), map_path, traffic, ticks_per_cycle, model_path, address
    )
