"""Non-penetration for traffic: the braking-distance rule that keeps car boxes apart.

The simulator's cars are rigid bodies: they can bump but never interpenetrate, and a queue's
head, having no leader, drives off. A kinematic mock has no contact solver, so it keeps the
same guarantee by construction (a departure from PROTOCOL.md §8, which has no such rule; the
documented follower law, unit bug included, still decides the speed whenever it is the
stricter one).

The rule (Gipps-style, per 0.2 s control block): a follower may use acceleration `a` over the
block only if, braking at BRAKE_GUARANTEED_MPS2 from the block's end, it stops at least
MIN_GAP_M behind the earliest point where its leader can be at rest when the leader brakes as
hard as any car can (LEADER_BRAKE_MPS2, the full brake plus drag at top speed). Once this holds
it keeps holding: full braking always satisfies it again at the next block (induction on
blocks), so no two cars that respect it can ever touch.

Everything here is pure: plain numpy in, numpy out. Positions are along-track s (m, the
centreline's), lateral positions are the lane offset d (m).
"""

from __future__ import annotations

import math

import numpy as np

DT_S = 0.02
CAR_LENGTH_M = 4.47
CAR_WIDTH_M = 2.43
BRAKE_GUARANTEED_MPS2 = 10.0  # full brake (drag only adds to it)
LEADER_BRAKE_MPS2 = 13.0  # full brake 10 + drag 0.1 x 26.8 m/s (60 MPH), rounded up
MIN_GAP_M = 1.0  # bumper-to-bumper distance kept at rest (covers chord/centreline differences)
LATERAL_MARGIN_M = 0.3  # corridors closer than this count as shared
SAFE_RANGE_M = 60.0  # farther bodies cannot matter: 26.8 m/s stops within 42 m of a block end


# The ego as a follower, for traffic deciding to cut in or spawn ahead of it: unlike a traffic
# car it does not brake fully at once. Its controller reacts within a frame plus the 0.12 s of
# path it keeps, ramps the brake under the jerk limit and brakes firmly at 8 m/s^2 at most
# (planner.config); 0.5 s at its speed, then 6 m/s^2, bounds that from the safe side.
EGO_REACTION_S = 0.5
EGO_BRAKE_MPS2 = 6.0


def ego_can_stop_behind(
    gap_s_m: float, lead_v_mps: float, ego_v_mps: float, lead_scale: float = 1.0
) -> bool:
    """Whether the ego, gap_s_m behind a car (centre to centre, in s), could stop MIN_GAP_M
    behind the car's earliest rest point if the car braked as hard as any car can now."""
    room = gap_s_m - CAR_LENGTH_M - MIN_GAP_M + lead_scale * float(leader_stop_m(lead_v_mps))
    need = ego_v_mps * EGO_REACTION_S + ego_v_mps * ego_v_mps / (2.0 * EGO_BRAKE_MPS2)
    return need <= room


def wrap_m(ds_m: np.ndarray, loop_m: float) -> np.ndarray:
    """ds_m % loop_m for -loop_m < ds_m < loop_m, bit for bit, without numpy's slow float
    modulo (which is fmod, exact here, plus loop_m where the result was negative)."""
    return np.where(ds_m < 0.0, ds_m + loop_m, ds_m)


def leader_stop_m(v_mps: np.ndarray | float) -> np.ndarray | float:
    """A lower bound of how far a leader at v can still travel at the hardest braking (the
    discrete right-Riemann stop distance is at least the integral minus one tick's travel)."""
    return np.maximum(v_mps * v_mps / (2.0 * LEADER_BRAKE_MPS2) - v_mps * DT_S, 0.0)


def max_safe_accel(v_mps: np.ndarray, room_m: np.ndarray, ticks: int) -> np.ndarray:
    """The largest block acceleration (m/s^2) that keeps the braking rule, per follower.

    `room_m` = bumper gap - MIN_GAP_M + leader_stop_m(leader v): how far the follower may still
    travel in all. Over `ticks` ticks at acceleration a the follower covers
    DT * (ticks v + a DT ticks (ticks+1)/2) and ends at v + a T; it then needs (v + aT)^2 / 2B.
    The largest a with total <= room is a root of a quadratic; no root means even full braking
    cannot keep the rule (the caller brakes fully then). Clamped below at -BRAKE_GUARANTEED.
    """
    b = BRAKE_GUARANTEED_MPS2
    t = ticks * DT_S
    qa = t * t / (2.0 * b)
    qb = DT_S * DT_S * ticks * (ticks + 1) / 2.0 + v_mps * t / b
    qc = v_mps * v_mps / (2.0 * b) + DT_S * ticks * v_mps - room_m
    disc = qb * qb - 4.0 * qa * qc
    root = (np.sqrt(np.maximum(disc, 0.0)) - qb) / (2.0 * qa)
    return np.where(disc >= 0.0, np.maximum(root, -b), -b)


def safe_accels_floats(
    v_mps: list[float],
    gap_s_m: list[float],
    lead_v_mps: list[float],
    lead_scale: list[float],
    follower_scale: list[float],
    ticks: int,
) -> list[float]:
    """max_safe_accel(v, room_m(gap, lead_v, lead_scale, follower_scale), ticks) over plain
    floats, bit for bit: the same operations in the same order per follower (IEEE +, -, *, /
    and sqrt round alike in numpy and Python; max(x, c) returns a NaN x as np.maximum does).
    For the few followers with a leader in range, where numpy's per-call cost dominates."""
    b = BRAKE_GUARANTEED_MPS2
    t = ticks * DT_S
    qa = t * t / (2.0 * b)
    qb0 = DT_S * DT_S * ticks * (ticks + 1) / 2.0
    two_b, four_qa, two_qa = 2.0 * b, 4.0 * qa, 2.0 * qa
    dt_ticks = DT_S * ticks
    two_leader = 2.0 * LEADER_BRAKE_MPS2
    sqrt = math.sqrt
    out = []
    rows = zip(v_mps, gap_s_m, lead_v_mps, lead_scale, follower_scale, strict=True)
    for v, gap, lv, ls, fs in rows:
        stop = max(lv * lv / two_leader - lv * DT_S, 0.0)
        room = (gap - CAR_LENGTH_M - MIN_GAP_M + ls * stop) / fs
        qb = qb0 + v * t / b
        qc = v * v / two_b + dt_ticks * v - room
        disc = qb * qb - four_qa * qc
        root = (sqrt(max(disc, 0.0)) - qb) / two_qa
        out.append(max(root, -b) if disc >= 0.0 else -b)
    return out


def room_m(
    gap_s_m: np.ndarray | float,
    lead_v_mps: np.ndarray | float,
    lead_scale: np.ndarray | float = 1.0,
    follower_scale: np.ndarray | float = 1.0,
) -> np.ndarray | float:
    """Travel (m, along its own path) allowed to a follower whose leader is gap_s_m ahead in
    s, centre to centre. A scale is s per metre driven (centreline over lane length: above 1
    on the inside of a bend), so the rule holds in s, where the gap is measured."""
    lead_travel = lead_scale * leader_stop_m(lead_v_mps)
    return (gap_s_m - CAR_LENGTH_M - MIN_GAP_M + lead_travel) / follower_scale


def keeps_rule(
    v_mps: np.ndarray | float,
    accel_mps2: np.ndarray | float,
    room: np.ndarray | float,
    ticks: int,
) -> np.ndarray | bool:
    """Whether a follower at v using accel_mps2 for `ticks` ticks keeps the braking rule."""
    t = ticks * DT_S
    v_end = np.maximum(v_mps + accel_mps2 * t, 0.0)
    travel = DT_S * (ticks * v_mps + accel_mps2 * DT_S * ticks * (ticks + 1) / 2.0)
    travel = np.maximum(travel, 0.0)
    return travel + v_end * v_end / (2.0 * BRAKE_GUARANTEED_MPS2) <= room


def corridor_lo_hi(
    lat_m: np.ndarray, lat_target_m: np.ndarray, half_width_m: float = CAR_WIDTH_M / 2.0
) -> tuple[np.ndarray, np.ndarray]:
    """The lateral band a car occupies: both lanes while it changes lanes."""
    lo = np.minimum(lat_m, lat_target_m) - half_width_m
    hi = np.maximum(lat_m, lat_target_m) + half_width_m
    return lo, hi


def nearest_ahead(
    s_m: np.ndarray,
    lo_m: np.ndarray,
    hi_m: np.ndarray,
    followers: int | np.ndarray,
    loop_m: float,
    range_m: float = SAFE_RANGE_M,
) -> tuple[np.ndarray, np.ndarray]:
    """For each follower (the first `followers` bodies, or those indexed by it), the nearest
    body ahead along the loop whose lateral band overlaps its own: (index, centre gap in s),
    index -1 and gap inf if none is within range_m. Bodies at the same s are ignored (only
    overlapping cars can be there)."""
    # The first `followers` bodies as slices (views), not fancy-indexed copies.
    rows = slice(followers) if isinstance(followers, int) else followers
    ds = wrap_m(s_m[None, :] - s_m[rows, None], loop_m)
    hi_margin = hi_m + LATERAL_MARGIN_M
    shared = (lo_m[None, :] < hi_margin[rows, None]) & (lo_m[rows, None] < hi_margin[None, :])
    ahead = shared & (ds > 0.0) & (ds < range_m)
    gap = np.where(ahead, ds, np.inf)
    j = gap.argmin(axis=1)
    # The value at j (gaps are finite or inf, no NaN); minimum.reduce is what .min calls.
    best = np.minimum.reduce(gap, axis=1)
    return np.where(best < np.inf, j, -1), best


def pairs_ahead_floats(
    s_m: list[float],
    lo_m: list[float],
    hi_m: list[float],
    followers: int,
    loop_m: float,
    range_m: float = SAFE_RANGE_M,
) -> tuple[list[int], list[int], list[float]]:
    """pairs_ahead over plain floats (no NaN in s_m: the caller checks): the same pairs with
    the same gaps, bit for bit, in another order. The bodies are sorted by s once; each
    follower walks the bodies after it (s - s_f, which grows along the walk) and then, across
    the loop's seam, those before it (s - s_f + loop, growing too), each walk stopping at
    range_m: the gaps wrap_m gives. For the few cars where numpy's per-call cost dominates."""
    margin = LATERAL_MARGIN_M
    n = len(s_m)
    order = sorted(range(n), key=s_m.__getitem__)
    where = [0] * n
    for p, b in enumerate(order):
        where[b] = p
    hi_margin = [h + margin for h in hi_m]
    rows: list[int] = []
    cols: list[int] = []
    gaps: list[float] = []
    for f in range(followers):
        s_f, lo_f, hi_f = s_m[f], lo_m[f], hi_margin[f]
        p = where[f]
        for b in order[p + 1 :]:
            ds = s_m[b] - s_f
            if not ds < range_m:
                break
            if ds > 0.0 and lo_m[b] < hi_f and lo_f < hi_margin[b]:
                rows.append(f)
                cols.append(b)
                gaps.append(ds)
        for b in order[:p]:
            ds = s_m[b] - s_f
            if ds < 0.0:
                ds += loop_m
            if not ds < range_m:
                break
            if ds > 0.0 and lo_m[b] < hi_f and lo_f < hi_margin[b]:
                rows.append(f)
                cols.append(b)
                gaps.append(ds)
    return rows, cols, gaps


def _per_body(value: np.ndarray | float, shape: tuple[int, ...]) -> np.ndarray:
    """np.broadcast_to(value, shape), skipped for an array of that shape already (the usual
    case: broadcast_to costs more than the rest of a small slot_safe)."""
    if isinstance(value, np.ndarray) and value.shape == shape:
        return value
    return np.broadcast_to(value, shape)


SMALL_SLOT_BODIES = 48  # up to this many bodies slot_safe loops over plain floats (cheaper)


def slot_safe(
    ahead_m: np.ndarray,
    behind_m: np.ndarray,
    v_mps: np.ndarray,
    can_follow: np.ndarray,
    v_new_fast_mps: float,
    v_new_slow_mps: float,
    new_accel_mps2: float,
    follower_accel_mps2: float | np.ndarray,
    ticks: int,
    scale: np.ndarray | float = 1.0,
    new_scales: tuple[float, float] = (1.0, 1.0),
) -> bool:
    """Whether a car may appear (spawn, or move into a lane) at a spot, given the bodies
    sharing its lane band: their distances ahead of and behind the spot along the loop
    (centre to centre), their speeds, and which of them are traffic that must then stop for
    the new car (`can_follow`). The new car runs at up to v_new_fast and may accelerate at
    new_accel for the block (as a follower) and at least v_new_slow (as a leader); the cars
    behind may accelerate at follower_accel for the block (they learn of it at the next one).
    `scale` (per body, as leaders) and `new_scales` (the new car as follower, as leader) are
    s per metre driven (see room_m).

    The answer of slot_safe_numpy, bit for bit; few bodies (the usual lane-change test) are
    judged over plain floats, which costs a fraction of the numpy calls."""
    args = (v_new_fast_mps, v_new_slow_mps, new_accel_mps2, follower_accel_mps2, ticks)
    if ahead_m.size > SMALL_SLOT_BODIES:
        return slot_safe_numpy(ahead_m, behind_m, v_mps, can_follow, *args, scale, new_scales)
    size = ahead_m.size
    return slot_safe_lists(
        ahead_m.tolist(),
        behind_m.tolist(),
        v_mps.tolist(),
        can_follow.tolist(),
        *args[:3],
        _as_floats(follower_accel_mps2, size),
        ticks,
        _as_floats(scale, size),
        new_scales,
    )


def _as_floats(value: np.ndarray | float, size: int) -> list[float]:
    """One float per body: the array's values, or a scalar repeated (as broadcast_to)."""
    if isinstance(value, np.ndarray) and value.shape == (size,):
        values: list[float] = value.tolist()
        return values
    broadcast: list[float] = np.broadcast_to(value, (size,)).tolist()
    return broadcast


def slot_safe_lists(
    ahead: list[float],
    behind: list[float],
    v: list[float],
    follows: list[bool],
    v_new_fast_mps: float,
    v_new_slow_mps: float,
    new_accel_mps2: float,
    accels: list[float],
    ticks: int,
    lead_scale: list[float],
    new_scales: tuple[float, float],
) -> bool:
    """slot_safe_numpy over plain floats (one value per body in every list): the same
    operations in the same order per body (so the same bits), NaN handled as numpy's
    minimum/maximum do (max(x, 0.0) returns a NaN x)."""
    size = len(ahead)
    if not size:
        return True
    limit = CAR_LENGTH_M + MIN_GAP_M
    # np.minimum(...).min() is NaN when any value is: then nothing is refused here.
    close = has_nan = False
    for a, b in zip(ahead, behind, strict=True):
        if a != a or b != b:
            has_nan = True
        elif a <= limit or b <= limit:
            close = True
    if close and not has_nan:
        return False
    follow_new, lead_new = float(new_scales[0]), float(new_scales[1])
    t = ticks * DT_S
    two_b = 2.0 * BRAKE_GUARANTEED_MPS2
    # The new car as follower: keeps_rule(v_new_fast, new_accel, room): its side is fixed.
    v_end = max(v_new_fast_mps + new_accel_mps2 * t, 0.0)
    travel = DT_S * (ticks * v_new_fast_mps + new_accel_mps2 * DT_S * ticks * (ticks + 1) / 2.0)
    need = max(travel, 0.0) + v_end * v_end / two_b
    for a, vb, sc in zip(ahead, v, lead_scale, strict=True):
        if a < SAFE_RANGE_M:
            stop = max(vb * vb / (2.0 * LEADER_BRAKE_MPS2) - vb * DT_S, 0.0)
            room = (a - CAR_LENGTH_M - MIN_GAP_M + sc * stop) / follow_new
            if not need <= room:
                return False
    # The new car as leader at v_new_slow: its stop distance is the same for every follower.
    vs = v_new_slow_mps
    lead_travel = lead_new * max(vs * vs / (2.0 * LEADER_BRAKE_MPS2) - vs * DT_S, 0.0)
    for b, vb, ok_follow, acc in zip(behind, v, follows, accels, strict=True):
        if b < SAFE_RANGE_M and ok_follow:
            room = (b - CAR_LENGTH_M - MIN_GAP_M + lead_travel) / follow_new
            v_end = max(vb + acc * t, 0.0)
            travel = DT_S * (ticks * vb + acc * DT_S * ticks * (ticks + 1) / 2.0)
            if not max(travel, 0.0) + v_end * v_end / two_b <= room:
                return False
    return True


def slot_safe_numpy(
    ahead_m: np.ndarray,
    behind_m: np.ndarray,
    v_mps: np.ndarray,
    can_follow: np.ndarray,
    v_new_fast_mps: float,
    v_new_slow_mps: float,
    new_accel_mps2: float,
    follower_accel_mps2: float | np.ndarray,
    ticks: int,
    scale: np.ndarray | float = 1.0,
    new_scales: tuple[float, float] = (1.0, 1.0),
) -> bool:
    """slot_safe in numpy: the reference form (and the cheaper one for many bodies)."""
    near = np.minimum(ahead_m, behind_m)
    if near.size and float(near.min()) <= CAR_LENGTH_M + MIN_GAP_M:
        return False
    scale = _per_body(scale, ahead_m.shape)
    front = ahead_m < SAFE_RANGE_M
    if front.any():
        room = room_m(ahead_m[front], v_mps[front], scale[front], new_scales[0])
        if not np.all(keeps_rule(v_new_fast_mps, new_accel_mps2, room, ticks)):
            return False
    back = (behind_m < SAFE_RANGE_M) & can_follow
    if not back.any():
        return True
    accel = _per_body(follower_accel_mps2, back.shape)[back]
    # A follower's own scale is not known here; the body's leader-side bound is the smallest,
    # so dividing by the new car's follower-side bound (the largest) would be wrong: use the
    # follower bound of the spot, which its followers are about to drive through.
    room = room_m(behind_m[back], v_new_slow_mps, new_scales[1], new_scales[0])
    return bool(np.all(keeps_rule(v_mps[back], accel, room, ticks)))


def slots_safe(
    ahead_m: np.ndarray,
    behind_m: np.ndarray,
    band: np.ndarray,
    v_mps: np.ndarray,
    can_follow: np.ndarray,
    v_new_fast_mps: np.ndarray,
    v_new_slow_mps: np.ndarray,
    new_accel_mps2: float,
    follower_accel_mps2: float,
    ticks: int,
    scale: np.ndarray,
    new_scale_follow: np.ndarray,
    new_scale_lead: np.ndarray,
) -> np.ndarray:
    """slot_safe for many spots at once, with the same arithmetic element by element.

    ahead_m, behind_m: (spots, bodies); band: (spots, bodies), which bodies share each spot's
    lane band; v_new_*, new_scale_*: per spot; v_mps, can_follow, scale: per body. Returns a
    (spots,) bool array."""
    near = band & (np.minimum(ahead_m, behind_m) <= CAR_LENGTH_M + MIN_GAP_M)
    ok = ~near.any(axis=1)
    front = band & (ahead_m < SAFE_RANGE_M)
    if front.any():
        room = room_m(ahead_m, v_mps[None, :], scale[None, :], new_scale_follow[:, None])
        fine = keeps_rule(v_new_fast_mps[:, None], new_accel_mps2, room, ticks)
        ok &= ~(front & ~fine).any(axis=1)
    back = band & (behind_m < SAFE_RANGE_M) & can_follow[None, :]
    if back.any():
        room = room_m(
            behind_m, v_new_slow_mps[:, None], new_scale_lead[:, None], new_scale_follow[:, None]
        )
        fine = keeps_rule(v_mps[None, :], follower_accel_mps2, room, ticks)
        ok &= ~(back & ~fine).any(axis=1)
    return ok


def _window_pairs(
    s_m: np.ndarray, followers: int, loop_m: float, range_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols): a superset of the (follower, body) pairs within range_m ahead in s,
    found by sorting s: each follower's window (s - 1, s + range + 1) in the doubled list."""
    n = s_m.size
    order = np.argsort(s_m, kind="stable")
    s_sorted = s_m[order]
    doubled = np.concatenate((s_sorted, s_sorted + loop_m))
    order2 = np.concatenate((order, order))
    s_f = s_m[:followers]
    start = np.searchsorted(doubled, s_f - 1.0, side="left")
    stop = np.searchsorted(doubled, s_f + range_m + 1.0, side="right")
    stop = np.minimum(stop, start + n)
    counts = stop - start
    total = int(counts.sum())
    rows = np.repeat(np.arange(followers), counts)
    offsets = np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
    cols = order2[np.repeat(start, counts) + offsets]
    return rows, cols


def _keep_pairs(
    s_m: np.ndarray,
    lo_m: np.ndarray,
    hi_m: np.ndarray,
    rows: np.ndarray,
    cols: np.ndarray,
    loop_m: float,
    range_m: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The candidate pairs that share a lane band and lie ahead within range: (rows, cols, ds)."""
    ds = wrap_m(s_m[cols] - s_m[rows], loop_m)
    shared = (lo_m[cols] < hi_m[rows] + LATERAL_MARGIN_M) & (
        lo_m[rows] < hi_m[cols] + LATERAL_MARGIN_M
    )
    keep = shared & (ds > 0.0) & (ds < range_m)
    return rows[keep], cols[keep], ds[keep]


def pairs_ahead(
    s_m: np.ndarray,
    lo_m: np.ndarray,
    hi_m: np.ndarray,
    followers: int,
    loop_m: float,
    sorted_search: bool,
    range_m: float = SAFE_RANGE_M,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every (follower, body, centre gap in s) with the body ahead of the follower (one of the
    first `followers` bodies) within range_m, their lane bands overlapping.

    The braking rule is kept against all of them, not only the nearest: a car between lanes
    (changing, or aborting) shares its band with two lanes, and the nearest body in it may be
    a fast car in one lane while a slow one is farther ahead in the other, out of reach of the
    near car's own rule (hypothesis found two such breaches in dense traffic). Many bodies:
    `sorted_search` compares only the pairs close in s (the same pairs)."""
    if sorted_search:
        rows, cols = _window_pairs(s_m, followers, loop_m, range_m)
        return _keep_pairs(s_m, lo_m, hi_m, rows, cols, loop_m, range_m)
    return _all_pairs(s_m, lo_m, hi_m, followers, loop_m, range_m)


def _all_pairs(
    s_m: np.ndarray,
    lo_m: np.ndarray,
    hi_m: np.ndarray,
    followers: int,
    loop_m: float,
    range_m: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """_keep_pairs over every (follower, body) pair, row by row, as (followers, bodies)
    matrices instead of gathered pair lists: the same pairs, gaps and order, bit for bit."""
    f = slice(followers)
    ds = wrap_m(s_m[None, :] - s_m[f, None], loop_m)
    shared = (lo_m[None, :] < hi_m[f, None] + LATERAL_MARGIN_M) & (
        lo_m[f, None] < hi_m[None, :] + LATERAL_MARGIN_M
    )
    keep = shared & (ds > 0.0) & (ds < range_m)
    rows, cols = keep.nonzero()
    return rows, cols, ds[rows, cols]


def min_per_row(rows: np.ndarray, values: np.ndarray, n_rows: int) -> np.ndarray:
    """The smallest value per row index (inf for a row with none)."""
    out = np.full(n_rows, np.inf)
    np.minimum.at(out, rows, values)
    return out
