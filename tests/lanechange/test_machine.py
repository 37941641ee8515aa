"""The bench's `machine` block: what ran the figures, and the calibration that scales them."""

from __future__ import annotations

from pathlib import Path

import pytest

from lanechange.machine import (
    cpu_model,
    cpu_model_from_cpuinfo,
    host_speed,
    machine_info,
    python_loop_ms,
    unsteady_warning,
)

CPUINFO = """processor\t: 0
vendor_id\t: AuthenticAMD
model name\t: AMD EPYC 7B13
flags\t\t: fpu vme avx2

processor\t: 1
model name\t: AMD EPYC 7B13
"""


def test_the_model_name_is_the_first_one_and_absent_without_one() -> None:
    assert cpu_model_from_cpuinfo(CPUINFO) == "AMD EPYC 7B13"
    assert cpu_model_from_cpuinfo("processor\t: 0\nflags\t: sse\n") is None
    assert cpu_model_from_cpuinfo("model name\t:   \n") is None


def test_a_missing_cpuinfo_falls_back_to_platform(tmp_path: Path) -> None:
    assert cpu_model(tmp_path / "no-such-file")  # a name, never an error


def test_the_machine_block_names_the_cpu_and_times_the_calibration() -> None:
    info = machine_info()
    assert set(info) == {
        "python",
        "cpu",
        "cpu_model",
        "logical_cpus",
        "numpy_simd",
        "python_loop_ms",
    }
    assert isinstance(info["cpu_model"], str) and info["cpu_model"]
    assert isinstance(info["numpy_simd"], list)
    assert all(isinstance(name, str) for name in info["numpy_simd"])
    assert isinstance(info["python_loop_ms"], float) and info["python_loop_ms"] > 0.0
    assert python_loop_ms(loops=10, repeats=1) > 0.0


def test_host_speed_is_steady_within_the_ratio_and_says_its_spread() -> None:
    steady = host_speed([12.0, 12.6, 13.0], steady_ratio=1.25)
    assert steady == {
        "python_loop_ms": [12.0, 12.6, 13.0],
        "slowest_over_fastest": 1.083,
        "steady": True,
    }
    assert unsteady_warning(steady) is None
    # Round fourteen's host: 11-13 ms and 18-24 ms a few seconds apart.
    unsteady = host_speed([12.3, 21.9, 12.8], steady_ratio=1.25)
    assert unsteady["steady"] is False and unsteady["slowest_over_fastest"] == 1.78
    line = unsteady_warning(unsteady)
    assert line is not None and "\n" not in line
    assert "12.3 to 21.9 ms" in line and "1.78x" in line


def test_host_speed_refuses_no_samples_or_a_non_positive_one() -> None:
    for bad in ([], [12.0, 0.0]):
        with pytest.raises(ValueError, match="positive"):
            host_speed(bad)
