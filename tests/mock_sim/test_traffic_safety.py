"""The braking rule's pure maths (mock_sim.traffic_safety), and its fast forms against the
straightforward ones they replace."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mock_sim import traffic_safety as sf

speeds = st.floats(0.0, 27.0)
rooms = st.floats(0.0, 80.0)


@settings(max_examples=200, deadline=None)
@given(v=speeds, room=rooms)
def test_max_safe_accel_is_the_largest_that_keeps_the_rule(v: float, room: float) -> None:
    a = float(sf.max_safe_accel(np.array([v]), np.array([room]), 10)[0])
    assert a >= -sf.BRAKE_GUARANTEED_MPS2
    if a > -sf.BRAKE_GUARANTEED_MPS2 and v + a * 0.2 >= 0.0:
        # Feasible: the cap keeps the rule, and a little more acceleration would break it.
        assert sf.keeps_rule(v, a - 1e-6, room, 10)
        assert not sf.keeps_rule(v, a + 1e-3, room, 10)


@settings(max_examples=100, deadline=None)
@given(values=st.lists(st.floats(-6900.0, 6900.0), min_size=1, max_size=20))
def test_wrap_is_the_float_modulo_bit_for_bit(values: list[float]) -> None:
    ds = np.array(values)
    assert np.array_equal(sf.wrap_m(ds, 6945.5), ds % 6945.5)


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 10**6), n=st.integers(0, 30), spots=st.integers(1, 12))
def test_slots_safe_equals_slot_safe_spot_by_spot(seed: int, n: int, spots: int) -> None:
    rng = np.random.default_rng(seed)
    ahead = rng.uniform(0.0, 120.0, (spots, n))
    behind = rng.uniform(0.0, 120.0, (spots, n))
    band = rng.random((spots, n)) < 0.5
    v = rng.uniform(0.0, 27.0, n)
    can_follow = rng.random(n) < 0.9
    scale = rng.uniform(0.95, 1.05, n)
    v_fast = rng.uniform(17.0, 27.0, spots)
    v_slow = v_fast - 4.0
    s_follow = rng.uniform(1.0, 1.06, spots)
    s_lead = rng.uniform(0.94, 1.0, spots)
    fast = sf.slots_safe(
        ahead, behind, band, v, can_follow, v_fast, v_slow, 0.0, 8.0, 10, scale, s_follow, s_lead
    )
    for r in range(spots):
        m = band[r]
        ref = sf.slot_safe(
            ahead[r, m],
            behind[r, m],
            v[m],
            can_follow[m],
            float(v_fast[r]),
            float(v_slow[r]),
            0.0,
            8.0,
            10,
            scale[m],
            (float(s_follow[r]), float(s_lead[r])),
        )
        assert bool(fast[r]) == ref


def test_nearest_ahead_respects_bands_and_the_loop() -> None:
    # Car 0 at s 6940 (lane 1) sees car 2 across the loop's seam, not car 1 in lane 0.
    s = np.array([6940.0, 6950.0 - 6945.5 + 2.0, 10.0])
    lat = np.array([6.0, 2.0, 6.0])
    lo, hi = sf.corridor_lo_hi(lat, lat)
    lead, gap = sf.nearest_ahead(s, lo, hi, 1, 6945.5)
    assert lead[0] == 2 and abs(gap[0] - 15.5) < 1e-9
    # A car changing from lane 0 to lane 1 holds both: now car 1 shares car 0's band.
    lo, hi = sf.corridor_lo_hi(lat, np.array([6.0, 6.0, 6.0]))
    lead, _ = sf.nearest_ahead(s, lo, hi, 1, 6945.5)
    assert lead[0] == 1


@settings(max_examples=300, deadline=None)
@given(
    seed=st.integers(0, 10**6),
    n=st.integers(0, 12),
    nan_at=st.integers(-1, 30),
    scalar_scale=st.booleans(),
    accel=st.sampled_from([0.0, 8.0, -3.0]),
)
def test_slot_safe_over_floats_equals_the_numpy_one(
    seed: int, n: int, nan_at: int, scalar_scale: bool, accel: float
) -> None:
    rng = np.random.default_rng(seed)
    # Distances near the thresholds too (the close test, the safe range), and NaN anywhere.
    values = rng.choice([0.0, 5.47, 59.99, 60.0, 300.0], 2 * n) * (rng.random(2 * n) < 0.2)
    values = np.where(values == 0.0, rng.uniform(0.0, 90.0, 2 * n), values)
    ahead, behind = values[:n], values[n:]
    v = rng.uniform(0.0, 27.0, n)
    for arr in (ahead, behind, v):
        if 0 <= nan_at < arr.size and rng.random() < 0.5:
            arr[nan_at] = np.nan
    can_follow = rng.random(n) < 0.8
    scale: np.ndarray | float = 1.02 if scalar_scale else rng.uniform(0.95, 1.05, n)
    follower_accel = np.where(rng.random(n) < 0.5, 8.0, 0.0)
    v_fast = float(rng.uniform(0.0, 27.0))
    args = (ahead, behind, v, can_follow, v_fast, v_fast - 2.0, accel, follower_accel, 10, scale)
    scales = (float(rng.uniform(1.0, 1.06)), float(rng.uniform(0.94, 1.0)))
    assert sf.slot_safe(*args, scales) == sf.slot_safe_numpy(*args, scales)


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 10**6), n=st.integers(0, 20), nan_at=st.integers(-1, 20))
def test_safe_accels_over_floats_equal_the_numpy_caps(seed: int, n: int, nan_at: int) -> None:
    rng = np.random.default_rng(seed)
    v = rng.uniform(0.0, 27.0, n)
    gap = rng.uniform(0.0, 70.0, n)  # from touching (no root: full brake) to free
    lead_v = np.where(rng.random(n) < 0.3, 0.0, rng.uniform(0.0, 27.0, n))
    lead_scale = rng.uniform(0.94, 1.0, n)
    follow_scale = rng.uniform(1.0, 1.06, n)
    if 0 <= nan_at < n:
        v[nan_at] = np.nan
    room = sf.room_m(gap, lead_v, lead_scale, follow_scale)
    ref = sf.max_safe_accel(v, np.asarray(room), 10)
    fast = sf.safe_accels_floats(
        v.tolist(), gap.tolist(), lead_v.tolist(), lead_scale.tolist(), follow_scale.tolist(), 10
    )
    assert np.array_equal(np.array(fast, dtype=np.float64), ref, equal_nan=True)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(1, 250),
    spread=st.sampled_from([6945.5, 600.0, 60.0, 5.0]),
)
def test_sorted_pairs_ahead_are_the_pairwise_ones(seed: int, n: int, spread: float) -> None:
    rng = np.random.default_rng(seed)
    s = rng.uniform(6900.0, 6900.0 + spread, n) % 6945.5
    lat = rng.choice([2.0, 6.0, 10.0], n)
    target = np.where(rng.random(n) < 0.2, rng.choice([2.0, 6.0, 10.0], n), lat)
    lo, hi = sf.corridor_lo_hi(lat, target)
    followers = max(n - 1, 1)
    ref = sf.pairs_ahead(s, lo, hi, followers, 6945.5, sorted_search=False)
    fast = sf.pairs_ahead(s, lo, hi, followers, 6945.5, sorted_search=True)

    def triples(pairs: tuple[np.ndarray, ...]) -> list[tuple[float, ...]]:
        rows, cols, gaps = (a.tolist() for a in pairs)
        return sorted(zip(rows, cols, gaps, strict=True))

    assert triples(ref) == triples(fast)
    # The nearest of each follower's pairs is nearest_ahead's answer.
    lead, gap = sf.nearest_ahead(s, lo, hi, followers, 6945.5)
    nearest = sf.min_per_row(ref[0], ref[2], followers)
    assert np.array_equal(np.where(lead >= 0, gap, np.inf), nearest)


def test_a_car_between_lanes_is_held_by_the_slow_car_beyond_the_near_one() -> None:
    # Car 0 moves from lane 2 (d 10) to lane 1 (d 6): a fast car 20 m ahead in lane 2 is the
    # nearest body in its corridor, a slow one 28 m ahead in lane 1 is the one that binds.
    s = np.array([100.0, 120.0, 128.0])
    lat, target = np.array([9.0, 10.0, 6.0]), np.array([6.0, 10.0, 6.0])
    v = np.array([22.0, 22.0, 3.0])
    lo, hi = sf.corridor_lo_hi(lat, target)
    rows, cols, gaps = sf.pairs_ahead(s, lo, hi, 1, 6945.5, sorted_search=False)
    assert sorted(cols.tolist()) == [1, 2]
    limits = sf.max_safe_accel(v[rows], np.asarray(sf.room_m(gaps, v[cols])), 10)
    binding = sf.min_per_row(rows, limits, 1)[0]
    nearest_only = float(limits[cols == 1][0])
    assert binding < 0.0 < nearest_only  # it must brake, though its nearest body would let it go


@settings(max_examples=200, deadline=None)
@given(gap=st.floats(5.0, 80.0), lead_v=speeds, ego_v=speeds)
def test_ego_stop_check_is_stricter_than_the_traffic_rule(
    gap: float, lead_v: float, ego_v: float
) -> None:
    # What the ego is allowed to be behind a cut-in, a traffic car at the same speed is too
    # (it brakes harder and at once); and the check is monotone in the gap.
    if sf.ego_can_stop_behind(gap, lead_v, ego_v):
        assert sf.keeps_rule(ego_v, 0.0, sf.room_m(gap, lead_v), 1)
        assert sf.ego_can_stop_behind(gap + 1.0, lead_v, ego_v)
    # Standing still, the ego only needs the bumper gap.
    assert sf.ego_can_stop_behind(sf.CAR_LENGTH_M + sf.MIN_GAP_M, lead_v, 0.0)


@settings(max_examples=200, deadline=None)
@given(
    seed=st.integers(0, 10**6),
    n=st.integers(1, 60),
    spread=st.sampled_from([6945.5, 600.0, 60.0, 5.0]),
    coarse=st.booleans(),
    edge=st.booleans(),
)
def test_pairs_ahead_over_floats_are_the_numpy_ones(
    seed: int, n: int, spread: float, coarse: bool, edge: bool
) -> None:
    rng = np.random.default_rng(seed)
    s = (rng.uniform(6900.0, 6900.0 + spread, n)) % 6945.5
    if (
        coarse
    ):  # many equal s values (and gaps of exactly the range): equal gaps, gaps of exactly the range
        s = np.round(s / 5.0) * 5.0 % 6945.5
    if edge:  # values on and past the loop's ends (an ego s may sit there)
        s[0] = 6945.5
        s[-1] = -0.5 if n > 1 else s[-1]
    lat = rng.choice([2.0, 6.0, 10.0], n)
    target = np.where(rng.random(n) < 0.2, rng.choice([2.0, 6.0, 10.0], n), lat)
    lo, hi = sf.corridor_lo_hi(lat, target)
    followers = max(n - 1, 1)
    ref = sf.pairs_ahead(s, lo, hi, followers, 6945.5, sorted_search=False)
    fast = sf.pairs_ahead_floats(s.tolist(), lo.tolist(), hi.tolist(), followers, 6945.5)
    ref_triples = sorted(zip(*(a.tolist() for a in ref), strict=True))
    # The same pairs with the same gaps, bit for bit (== on floats; none is NaN).
    assert ref_triples == sorted(zip(*fast, strict=True))


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 10**6), n=st.integers(1, 40), edge=st.booleans())
def test_all_pairs_are_the_gathered_pairs_in_order(seed: int, n: int, edge: bool) -> None:
    # pairs_ahead's matrix form against every pair gathered then filtered (_keep_pairs).
    rng = np.random.default_rng(seed)
    s = rng.uniform(6800.0, 7000.0, n) % 6945.5
    if edge:
        s[0] = 6945.5
        s[-1] = -0.5 if n > 1 else s[-1]
    lat = rng.choice([2.0, 6.0, 10.0], n)
    lo, hi = sf.corridor_lo_hi(lat, np.where(rng.random(n) < 0.3, 6.0, lat))
    followers = max(n - 1, 1)
    rows, cols = np.nonzero(np.ones((followers, n), dtype=bool))
    ref = sf._keep_pairs(s, lo, hi, rows, cols, 6945.5, sf.SAFE_RANGE_M)
    fast = sf.pairs_ahead(s, lo, hi, followers, 6945.5, sorted_search=False)
    for a, b in zip(ref, fast, strict=True):
        assert a.tobytes() == b.tobytes()
