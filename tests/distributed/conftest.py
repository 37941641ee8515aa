"""One local Ray (2 CPUs, no dashboard) for every Ray test of the session."""

from __future__ import annotations

import logging
from collections.abc import Iterator
from typing import Any

import pytest


@pytest.fixture(scope="session")
def ray_local() -> Iterator[Any]:
    ray = pytest.importorskip("ray", reason="Ray tests need the extra: pip install '.[ray]'")
    if not ray.is_initialized():
        ray.init(
            num_cpus=2,
            include_dashboard=False,
            log_to_driver=False,
            logging_level=logging.WARNING,
            object_store_memory=256 * 1024**2,
            _system_config={"worker_niceness": 0},  # as agent.distributed.cluster.connect
        )
    yield ray
    ray.shutdown()
