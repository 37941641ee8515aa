"""The warm-up lap reaches every numba kernel, so none compiles mid-lap in `lanechange serve`."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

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


SETTINGS_PROBE = """
import json, sys
from pathlib import Path
from agent.rollout import make_controller, run_lap
from lanechange.warmup import kernels, warm_kernels
from mock_sim.api import MockSim
from planner.messages import Telemetry

real = Path(sys.argv[1])
warm_kernels()
before = {name: len(kernel.signatures) for name, kernel in kernels().items()}
for policy, map_path, traffic, ticks in (
    ("rule-based", real, "dense", 1),
    ("rule-based", real, "udacity", 3),
    ("adversarial", None, "dense", 1),
):
    run_lap(policy, map_path, traffic, 3, ticks, 20.0)
# The bridge's path: the wire's text, validated by pydantic, on the real map.
sim = MockSim(real, "udacity", 5)
sim.reset(5)
controller = make_controller("random", real, 5)
for _ in range(800):
    control = controller.on_telemetry(Telemetry.model_validate(sim.telemetry()))
    sim.apply_control(control.next_x, control.next_y)
    sim.advance(1)
after = {name: len(kernel.signatures) for name, kernel in kernels().items()}
print(json.dumps({name: [before[name], n] for name, n in after.items() if n != before[name]}))
"""


def test_no_kernel_compiles_again_on_the_real_map_dense_traffic_or_the_wire_path(
    real_map_path: Path,
) -> None:
    """The warm-up lap (generated track, in-process) compiles the signatures that the user's
    settings call: new argument types would compile mid-lap."""
    done = subprocess.run(
        [sys.executable, "-c", SETTINGS_PROBE, str(real_map_path)],
        capture_output=True,
        text=True,
        timeout=600,
        check=True,
    )
    assert json.loads(done.stdout.strip().splitlines()[-1]) == {}
