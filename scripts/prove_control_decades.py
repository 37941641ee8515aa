"""Check, on this machine, that `mock_sim.control_parse.parse_trim_kernel` gives numpy's bits for
every float32 magnitude the control parse can meet (a one-off proof, about a minute; not in CI).

The reference's scale is `10.0 ** (6.0 - np.floor(np.log10(a)))` in numpy; the kernel takes it
from `decade_tables` (the decade by exact float32 thresholds, the scale numpy computed at each
threshold). Three checks:

1. every float32 a in (0, 1e6), in chunks of 2**24 (numpy's vector loops): numpy's scale equals
   the table's entry for a's decade, bit for bit, and the kernel's parsed value equals the
   reference's rint(v s) / s through float32, for a and for -a;
2. position independence of numpy's answer near the thresholds (the only magnitudes where a
   logarithm a few ulps off could change the floor): each float32 within 64 ulps of every
   threshold, at every position of arrays of 1..40, 96..104 and 200 values, at 8 memory offsets
   (vector body, masked or scalar tail, unaligned loads);
3. the table's 51 exponents through numpy's power at every position of such arrays.

Usage: PYTHONPATH=$PWD python scripts/prove_control_decades.py   (exit status 1 on a difference)
"""

from __future__ import annotations

import sys
import time

import numpy as np

from mock_sim.control_parse import _TABLES, _TABLES_TRUSTED, parse_trim_kernel

CHUNK = 1 << 24
WINDOW_ULPS = 64
LENGTHS = [*range(1, 41), *range(96, 105), 200]


def reference_scale(a: np.ndarray) -> np.ndarray:
    """The reference's expression (mock_sim.control_parse.parse_control_pair)."""
    return 10.0 ** (6.0 - np.floor(np.log10(a)))


def table_index(a: np.ndarray) -> np.ndarray:
    """The kernel's lookup: the last threshold at or below a."""
    return np.searchsorted(_TABLES[0], a, side="right") - 1


def check_every_float32() -> int:
    """Check 1; returns how many values were compared."""
    end = int(np.array(1e6, dtype=np.float32).view(np.uint32))  # 1e6 itself is excluded
    compared = 0
    for lo in range(1, end, CHUNK):
        bits = np.arange(lo, min(lo + CHUNK, end), dtype=np.uint32)
        v32 = bits.view(np.float32)
        a = v32.astype(np.float64)
        want = reference_scale(a)
        got = _TABLES[1][table_index(a)]
        if not np.array_equal(want.view(np.int64), got.view(np.int64)):
            bad = np.flatnonzero(want.view(np.int64) != got.view(np.int64))[:5]
            print("scale differs at", a[bad].tolist(), want[bad].tolist(), got[bad].tolist())
            return -1
        for sign in (1.0, -1.0):
            v = sign * a
            ref = (np.rint(v * want) / want).astype(np.float32).astype(np.float64)
            out, _, usual = parse_trim_kernel((sign * v32).astype(np.float32), 0, 0.0, 0.0, _TABLES)
            if not usual or not np.array_equal(out.view(np.int64), ref.view(np.int64)):
                print("kernel differs in the chunk from bits", lo, "sign", sign)
                return -1
        compared += bits.size
    return compared


def near_thresholds() -> np.ndarray:
    """Every float32 within WINDOW_ULPS of a threshold, in (0, 1e6)."""
    centres = _TABLES[0].astype(np.float32).view(np.uint32).astype(np.int64)
    offsets = np.arange(-WINDOW_ULPS, WINDOW_ULPS + 1)
    bits = np.unique((centres[:, None] + offsets[None, :]).ravel())
    bits = bits[(bits > 0) & (bits < int(np.array(1e6, dtype=np.float32).view(np.uint32)))]
    return bits.astype(np.uint32).view(np.float32).astype(np.float64)


def check_positions(values: np.ndarray, expr: object, want: np.ndarray) -> int:
    """Every value at every position of arrays of each length in LENGTHS, 8 memory offsets."""
    m = values.size
    calls = 0
    buf = np.empty(max(LENGTHS) + 8)
    for length in LENGTHS:
        spots = np.arange(length)
        for r in range(m):
            idx = (r + spots) % m
            off = r % 8
            arr = buf[off : off + length]
            arr[:] = values[idx]
            got = expr(arr)  # type: ignore[operator]
            if not np.array_equal(got.view(np.int64), want[idx].view(np.int64)):
                print("position-dependent answer: length", length, "offset", off, "rotation", r)
                return -1
            calls += 1
    return calls


def main() -> int:
    started = time.perf_counter()
    print("numpy", np.__version__, "| tables trusted by the import-time check:", _TABLES_TRUSTED)
    if not _TABLES_TRUSTED:
        return 1
    near = near_thresholds()
    calls = check_positions(near, reference_scale, _TABLES[1][table_index(near)])
    print(f"2. {near.size} float32 near the thresholds, {calls} numpy calls: ", end="")
    print("position-independent" if calls > 0 else "DIFFERENT")
    exponents = 6.0 - np.arange(-45, 6, dtype=np.float64)
    calls3 = check_positions(exponents, lambda e: 10.0**e, _TABLES[1].copy())
    print(f"3. the 51 exponents, {calls3} numpy calls: ", end="")
    print("position-independent" if calls3 > 0 else "DIFFERENT")
    compared = check_every_float32()
    print(f"1. every float32 in (0, 1e6): {compared} values (each also negated): ", end="")
    print("equal" if compared > 0 else "DIFFERENT")
    print(f"{time.perf_counter() - started:.0f} s")
    return 0 if min(calls, calls3, compared) > 0 else 1


if __name__ == "__main__":
    sys.exit(main())
