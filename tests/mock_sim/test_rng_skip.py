"""The spawn draws skip (mock_sim.rng_skip) leaves the Generator exactly where the draws would."""

from __future__ import annotations

import numpy as np

from mock_sim.rng_skip import skip_failed_tries


def _made(rng: np.random.Generator, tries: int) -> None:
    for _ in range(tries):
        rng.integers(3)
        rng.random()
        rng.integers(0, 2)
        rng.random()


def test_skip_matches_the_draws_from_either_cache_state() -> None:
    for seed in range(60):
        for warm in (0, 1, 2, 3):  # odd counts of 32-bit draws leave a cached half
            for tries in (1, 2, 7, 500):
                a, b = np.random.default_rng(seed), np.random.default_rng(seed)
                for rng in (a, b):
                    for _ in range(warm):
                        rng.integers(5)
                _made(a, tries)
                assert skip_failed_tries(b, tries)
                assert a.bit_generator.state == b.bit_generator.state
                assert a.random() == b.random() and a.integers(7) == b.integers(7)


def test_skip_declines_where_integers_would_redraw() -> None:
    rng = np.random.default_rng(0)
    state = rng.bit_generator.state
    state["has_uint32"], state["uinteger"] = 1, 0  # the next integers(3) sees the value 0
    rng.bit_generator.state = state
    assert not skip_failed_tries(rng, 3)
    assert rng.bit_generator.state == state


def test_skip_declines_other_bit_generators() -> None:
    rng, twin = np.random.Generator(np.random.MT19937(1)), np.random.Generator(np.random.MT19937(1))
    assert not skip_failed_tries(rng, 3)
    assert rng.random() == twin.random()
