"""A short CPU time slice for the thread that answers frames (Linux 6.12 and later).

Why: on a machine with more runnable threads than free cores (the shared 2-core machine, or a
simulator and a learner beside the server), a frame that wakes the event loop can wait for the
running thread's slice to end, and that wait is rounded up to the scheduler tick (4 ms at
HZ=250): the 4, 8, 12 ms steps in a lock-step client's frame-time tail. Since Linux 6.12 a
normal (SCHED_OTHER) thread may ask for a shorter slice, `sched_attr.sched_runtime` between
0.1 and 100 ms, without privileges; the scheduler (EEVDF) then lets it preempt the running
thread when it wakes. Its nice value and its share of the CPU stay what they were: only when
it runs changes, and it runs in shorter pieces. Kernels before 6.12 accept and ignore the
field; elsewhere (not Linux, or no such syscall) `request_short_slice` does nothing.

The slice is per thread and inherited by threads the caller starts afterwards.
"""

from __future__ import annotations

import ctypes
import logging
import os
import platform
import sys

log = logging.getLogger("bridge")

FRAME_SLICE_US = 100.0  # the kernel's minimum: a frame's work is 0.1-1 ms
_SCHED_OTHER = 0
# sched_setattr's syscall number per machine (the C library has no wrapper on older glibc).
_SYSCALL = {"x86_64": 314, "aarch64": 274, "arm64": 274}


class _SchedAttr(ctypes.Structure):
    """`struct sched_attr` (linux/sched/types.h), SCHED_ATTR_SIZE_VER1."""

    _fields_ = [
        ("size", ctypes.c_uint32),
        ("sched_policy", ctypes.c_uint32),
        ("sched_flags", ctypes.c_uint64),
        ("sched_nice", ctypes.c_int32),
        ("sched_priority", ctypes.c_uint32),
        ("sched_runtime", ctypes.c_uint64),
        ("sched_deadline", ctypes.c_uint64),
        ("sched_period", ctypes.c_uint64),
        ("sched_util_min", ctypes.c_uint32),
        ("sched_util_max", ctypes.c_uint32),
    ]


def _syscall_number() -> int | None:
    if not sys.platform.startswith("linux"):
        return None
    return _SYSCALL.get(platform.machine().lower())


def request_short_slice(slice_us: float | None = FRAME_SLICE_US) -> bool:
    """Ask for a `slice_us` time slice for the calling thread, keeping its policy (normal) and
    nice value. Returns whether the kernel took the request (True on Linux even where a kernel
    before 6.12 ignores it); never raises. None or 0: leave the thread as it is."""
    number = _syscall_number()
    if not slice_us or number is None:
        return False
    attr = _SchedAttr(
        size=ctypes.sizeof(_SchedAttr),
        sched_policy=_SCHED_OTHER,
        sched_nice=os.getpriority(os.PRIO_PROCESS, 0),
        sched_runtime=round(slice_us * 1000),
    )
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        done = libc.syscall(number, 0, ctypes.byref(attr), 0) == 0
    except (OSError, AttributeError):
        return False
    if not done:
        log.debug("short time slice refused (errno %d)", ctypes.get_errno())
    return bool(done)


def current_slice_us() -> float | None:
    """The calling thread's time slice in microseconds (Linux; None where unknown)."""
    number = _syscall_number()
    if number is None:
        return None
    attr = _SchedAttr()
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.syscall(number + 1, 0, ctypes.byref(attr), ctypes.sizeof(attr), 0) != 0:
            return None
    except (OSError, AttributeError):
        return None
    return attr.sched_runtime / 1000.0
