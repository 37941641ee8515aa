"""The CLI's side of Ray: `--ray ADDRESS` parsing and one-line errors when Ray is missing.

Imports nothing from Ray until a command asks for it (agent.distributed does, lazily).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from lanechange.errors import CliError

LOCAL = "local"


def ray_address(value: str | None) -> str | None:
    """`--ray` with no value (or 'local'): None, a local Ray; otherwise the address as given."""
    if value is None or value.strip() in ("", LOCAL):
        return None
    return value.strip()


def connect_or_fail(value: str | None) -> Any:
    """Connect to Ray for a command, or raise `CliError` naming the install command."""
    from agent.distributed.cluster import RayMissing, cluster_cpus, connect

    try:
        ray = connect(ray_address(value))
    except RayMissing as error:
        raise CliError(str(error)) from None
    where = ray_address(value) or "a local Ray"
    print(f"ray: connected to {where} ({cluster_cpus()} CPUs)", file=sys.stderr, flush=True)
    return ray


def ray_eval_runner(args: argparse.Namespace, names: list[str]) -> Any:
    """The evaluate command's lap runner on Ray (every lap submitted at once)."""
    connect_or_fail(args.ray)
    from agent.distributed.evaluate import ray_lap_runner

    return ray_lap_runner(
        names,
        args.episodes,
        args.seed,
        args.map,
        args.traffic,
        args.ticks_per_cycle,
        args.model,
        ray_address(args.ray),
    )


def ray_train(train_args: Any, args: argparse.Namespace) -> Any:
    """The train command's `--actors N [--ray ADDRESS]` path (Ape-X on Ray)."""
    if not 1 <= args.actors <= 1024:
        raise CliError("--actors must be between 1 and 1024")
    connect_or_fail(args.ray)
    from agent.distributed.apex import ApexArgs, train_apex

    apex = ApexArgs(actors=args.actors, address=ray_address(args.ray))
    return train_apex(train_args, apex, progress=not args.no_progress)
