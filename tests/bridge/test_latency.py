"""The event loop's thread asks for a short CPU time slice (bridge/latency.py): Linux 6.12+."""

from __future__ import annotations

import os
import platform
import sys
import threading
from pathlib import Path

import pytest

from bridge.latency import FRAME_SLICE_US, current_slice_us, request_short_slice
from bridge.server import BackgroundServer
from bridge.settings import BridgeSettings
from planner.messages import Control, Telemetry


def _kernel_has_custom_slices() -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        major, minor = (int(part) for part in platform.release().split(".")[:2])
    except ValueError:
        return False
    return (major, minor) >= (6, 12) and platform.machine().lower() in ("x86_64", "aarch64")


needs_slices = pytest.mark.skipif(
    not _kernel_has_custom_slices(), reason="custom time slices need Linux 6.12+"
)


def in_new_thread(work):  # type: ignore[no-untyped-def]
    """Run `work` in a fresh thread (a slice set there does not leak into the test runner)."""
    result: list[object] = []
    thread = threading.Thread(target=lambda: result.append(work()))
    thread.start()
    thread.join(10)
    return result[0]


def thread_slice_us(native_id: int) -> float:
    """A thread's slice from /proc (the kernel's own account, not our syscall's)."""
    for line in Path(f"/proc/self/task/{native_id}/sched").read_text().splitlines():
        if line.startswith("se.slice"):
            return int(line.split(":")[1]) / 1000.0
    raise AssertionError("no se.slice in /proc")


class Fixed:
    def on_telemetry(self, telemetry: Telemetry) -> Control:
        return Control(next_x=(), next_y=())


@needs_slices
def test_a_thread_gets_the_slice_it_asks_for_and_keeps_its_nice_value() -> None:
    def ask() -> tuple[bool, float | None, float, bool]:
        nice = os.getpriority(os.PRIO_PROCESS, 0)
        default = current_slice_us()
        done = request_short_slice(250.0)
        same_nice = os.getpriority(os.PRIO_PROCESS, 0) == nice
        return done, default, thread_slice_us(threading.get_native_id()), same_nice

    done, default, now_us, same_nice = in_new_thread(ask)
    assert done and now_us == 250.0 and same_nice
    assert default is not None and default != 250.0
    assert current_slice_us() == default  # the test runner's own thread is untouched


@needs_slices
def test_the_servers_event_loop_thread_runs_with_the_short_slice_by_default() -> None:
    assert BridgeSettings().frame_slice_us == FRAME_SLICE_US
    with BackgroundServer(BridgeSettings(port=0), Fixed) as server:
        assert server._thread is not None and server._thread.native_id is not None
        assert thread_slice_us(server._thread.native_id) == FRAME_SLICE_US
    default = current_slice_us()
    with BackgroundServer(BridgeSettings(port=0, frame_slice_us=None), Fixed) as server:
        assert server._thread is not None and server._thread.native_id is not None
        assert thread_slice_us(server._thread.native_id) == default


def test_no_slice_asked_leaves_the_thread_as_it_is() -> None:
    before = current_slice_us()
    assert request_short_slice(None) is False and request_short_slice(0) is False
    assert current_slice_us() == before


def test_a_slice_outside_the_kernels_range_is_refused_by_the_settings() -> None:
    with pytest.raises(ValueError):
        BridgeSettings(frame_slice_us=50.0)
    with pytest.raises(ValueError):
        BridgeSettings(frame_slice_us=200_000.0)
