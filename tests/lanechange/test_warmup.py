"""The warm-up lap reaches every numba kernel, so none compiles mid-lap in `lanechange serve`."""

from __future__ import annotations

import json
import subprocess
import sys

PROBE = """
import json
from lanechange.warmup import kernels, uncompiled_kernels, warm_kernels
before = uncompiled_kernels()
warm_kernels()
print(json.dumps({"all": sorted(kernels()), "before": before, "after": uncompiled_kernels()}))
"""


def test_the_warm_up_lap_compiles_every_kernel_in_a_fresh_process() -> None:
    done = subprocess.run(
        [sys.executable, "-c", PROBE], capture_output=True, text=True, timeout=300, check=True
    )
    found = json.loads(done.stdout.strip().splitlines()[-1])
    assert "planner.speed._profile_kernel" in found["all"]
    assert found["before"] == found["all"]  # a fresh process has compiled none of them
    assert found["after"] == []
