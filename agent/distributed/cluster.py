"""Connecting to Ray and moving local files to its workers.

`require_ray()` imports Ray or raises `RayMissing` with the install command; `connect(address)`
starts a local Ray (address None: this machine's CPUs) or joins a cluster (`auto`,
`ray://HOST:PORT`, `HOST:PORT`). A cluster's workers may not share the driver's disk, so a map
or a model given by path travels with the task as a `ShippedFile` and is written out once per
worker (`materialise`).
"""

from __future__ import annotations

import hashlib
import logging
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

INSTALL_HINT = "pip install 'lanechange[ray]'"
LOCAL_OBJECT_STORE_BYTES = 256 * 1024**2  # laps and transitions are small; leave memory to others


class RayMissing(RuntimeError):
    """Ray is not installed; the message names the install command."""


def require_ray() -> Any:
    """The `ray` module, or `RayMissing` (one line naming the install command)."""
    try:
        import ray
    except ImportError:
        raise RayMissing(f"Ray is not installed; install the extra: {INSTALL_HINT}") from None
    return ray


def connect(address: str | None = None, num_cpus: int | None = None) -> Any:
    """Join (or start) Ray once per process; reuses a session that is already up."""
    ray = require_ray()
    if ray.is_initialized():
        return ray
    options: dict[str, Any] = {"log_to_driver": False, "logging_level": logging.WARNING}
    if address is None:
        options.update(
            num_cpus=num_cpus or os.cpu_count() or 1,
            include_dashboard=False,
            object_store_memory=LOCAL_OBJECT_STORE_BYTES,
            # Ray renices its workers by 15 by default; laps on Ray should run at the priority
            # the same laps get in this process, or a busy machine starves them.
            _system_config={"worker_niceness": 0},
        )
    else:
        options["address"] = address
    try:
        ray.init(**options)
    except (ConnectionError, RuntimeError, ValueError) as error:
        where = address or "a local Ray"
        first = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise RayMissing(f"cannot connect to {where}: {first}") from error
    return ray


def cluster_cpus() -> int:
    """CPUs the connected Ray offers (at least 1)."""
    ray = require_ray()
    return max(1, int(ray.cluster_resources().get("CPU", 1)))


@dataclass(frozen=True)
class ShippedFile:
    """A file's name and bytes, sent with a task so that a worker on another disk can read it.
    `companions` are files that must sit beside it (a model's .json manifest)."""

    name: str
    data: bytes
    companions: tuple[tuple[str, bytes], ...] = ()

    @property
    def digest(self) -> str:
        digest = hashlib.sha256(self.data)
        for name, data in self.companions:
            digest.update(name.encode() + data)
        return digest.hexdigest()[:16]


def ship(path: Path | None, companion_suffixes: tuple[str, ...] = ()) -> ShippedFile | None:
    """Read `path` (and its companions) for shipping; None stays None (a packaged default)."""
    if path is None:
        return None
    path = Path(path)
    companions = tuple(
        (path.with_suffix(suffix).name, path.with_suffix(suffix).read_bytes())
        for suffix in companion_suffixes
        if path.with_suffix(suffix).is_file()
    )
    return ShippedFile(path.name, path.read_bytes(), companions)


def materialise(shipped: ShippedFile | None) -> Path | None:
    """Write a shipped file under this machine's temp folder (once per content); its path."""
    if shipped is None:
        return None
    folder = Path(tempfile.gettempdir()) / "lanechange-shipped" / shipped.digest
    target = folder / shipped.name
    if not target.is_file():
        folder.mkdir(parents=True, exist_ok=True)
        for name, data in shipped.companions:
            _write_once(folder / name, data)
        _write_once(target, shipped.data)
    return target


def _write_once(path: Path, data: bytes) -> None:
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)  # concurrent workers write the same bytes; the rename is atomic


def quiet_worker() -> None:
    """In a Ray worker: one torch thread (the net is tiny) and no per-decision planner logs."""
    from agent.dqn import configure_threads

    configure_threads(1)
    logging.getLogger("planner").setLevel(logging.WARNING)
