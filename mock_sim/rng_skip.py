"""Advance a numpy Generator past draws whose values are not needed, without making them.

A spawn attempt (mock_sim.traffic, PROTOCOL.md §8) makes up to `spawn_tries` (500) tries of
four draws each: integers(3), random(), integers(2), random(). When no spot can be taken,
every try fails whatever it draws, yet the stream must advance exactly as if the draws were
made (the world is a function of the seed). Made one by one, they are most of a dense
profile's spawn cost; here they are skipped in one vectorised step.

How the draws consume PCG64's 64-bit words (numpy's Generator, checked against the real calls
in tests/mock_sim/test_rng_skip.py): random() takes one word; integers(3) and integers(2)
each take one 32-bit half (the low half of a fresh word, whose high half is cached in the
bit generator's `uinteger` and served to the next 32-bit draw), bounded by Lemire's method.
integers(2) never rejects; integers(3) rejects only the 32-bit value 0 (then it draws again):
where that would happen the skip declines and the caller makes the draws itself.
"""

from __future__ import annotations

import numpy as np

_LOW32 = np.uint64(0xFFFFFFFF)
_SHIFT32 = np.uint64(32)


def skip_failed_tries(rng: np.random.Generator, tries: int) -> bool:
    """Advance rng as `tries` rounds of (integers(3), random(), integers(2), random()) would.

    Returns False, with rng untouched, where the skip is not exact (another bit generator
    than PCG64, or an integers(3) draw that would be rejected and redrawn)."""
    bitgen = rng.bit_generator
    if type(bitgen) is not np.random.PCG64 or tries < 1:
        return False
    before = bitgen.state
    words = bitgen.random_raw(3 * tries)  # random_raw leaves the 32-bit cache alone
    if before["has_uint32"]:
        # Round r: integers(3) takes the cached half (round 0: the state's; later: the high
        # half of round r-1's second word), random() word 0, integers(2) the low half of
        # word 1 (its high half is cached), random() word 2.
        first3 = np.uint64(before["uinteger"])
        later3 = words[1:-3:3] >> _SHIFT32
        values3 = np.concatenate(((first3,), later3))
        has, cached = 1, int(words[-2] >> _SHIFT32)
    else:
        # Round r: integers(3) the low half of word 0 (high half cached), random() word 1,
        # integers(2) the cached half, random() word 2.
        values3 = words[0::3] & _LOW32
        has, cached = 0, int(words[-3] >> _SHIFT32)
    if (values3 == 0).any():
        bitgen.state = before
        return False
    after = bitgen.state
    after["has_uint32"], after["uinteger"] = has, cached
    bitgen.state = after
    return True
