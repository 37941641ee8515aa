"""Traffic `sense` compiled (numba): the raycast, the follower law and the braking rule.

One kernel, `sense_kernel`, does what mock_sim.traffic's sense did in numpy and plain floats
for the active cars: raycast.nearest_hit (the nearest body ahead, the lowest body index on
ties), the desired speed and the throttle gain of the follower law, current_s_lat of a
committed state, the lane-change candidates (traffic_lanes._lane_decisions), and the braking
caps of traffic_safety.pairs_ahead_floats + safe_accels_floats with the NaN-sticky
minimum per follower. The same operations in the same order, so the same bits
(tests/mock_sim/test_compiled_kernels.py compares it with its own source and the wrapper with
the numpy/float path it replaces). Python's max(x, c) is spelled out (`x if not c > x else c`:
a NaN x is returned, as max and np.maximum do). The noise term (np.sin) stays in numpy.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba.extending import register_jitable

from mock_sim.raycast import HALF_LENGTH_M, RAY_HALF_WIDTH_M, RAY_LENGTH_M, SENSOR_AHEAD_M
from mock_sim.traffic_config import ACCEL_FULL_MPS2, EGO_HALF_WIDTH_M, MPS_TO_MPH, SENSE_TICKS
from mock_sim.traffic_safety import (
    BRAKE_GUARANTEED_MPS2,
    CAR_LENGTH_M,
    CAR_WIDTH_M,
    DT_S,
    LATERAL_MARGIN_M,
    LEADER_BRAKE_MPS2,
    MIN_GAP_M,
    SAFE_RANGE_M,
)

_HALF_WIDTH_M = CAR_WIDTH_M / 2.0  # traffic_safety.corridor_lo_hi's default half width

# Status of a sense_kernel call.
SENSED = 0  # every output filled
NEEDS_NUMPY = 1  # the s values hold what the float search cannot sort (NaN): use numpy


@register_jitable  # compiled into the kernels that call it
def _max0(x: float) -> float:
    """Python's max(x, 0.0): x unless 0.0 > x (a NaN x is returned)."""
    return x if not x < 0.0 else 0.0


@numba.njit(cache=True)
def sense_kernel(
    act: np.ndarray,
    sin_phase: np.ndarray,
    pxy: np.ndarray,
    pv: np.ndarray,
    col: int,
    u: np.ndarray,
    car_f: np.ndarray,
    k: np.ndarray,
    lat: np.ndarray,
    lat_target: np.ndarray,
    vmax_mph: np.ndarray,
    length: np.ndarray,
    last_change: np.ndarray,
    tick: int,
    min_change_steps: int,
    track_tables: np.ndarray,
    prev_wp: np.ndarray,
    ego: np.ndarray,
    flags: np.ndarray,
) -> tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """sense for the active cars `act` of a committed state (no plan in progress).

    sin_phase (na): the sine of each active car's noise phase (numpy's, computed outside);
    pxy (2, n, m), pv (n, m): the plan arrays, column `col` the current state; u (2, n): the
    chord directions; car_f, k, length: chord fraction, target waypoint and chord length; lat,
    lat_target: lane offsets now and aimed at; vmax_mph: top speeds; last_change: each car's
    last lane-change tick; tick, min_change_steps: now and the ticks between lane changes;
    track_tables (2, n_wp): s_cum and seg_len; prev_wp: each waypoint's predecessor; ego: x, y,
    v, s, d, loop length, follower scale, leader scale, the lowest speed (MPH) and the longest
    distance to the next waypoint for a lane change; flags: unit_bug, spontaneous lane
    changes, floats_rule (the old float search's NaN test: a NaN sum of s, else any
    non-finite s).

    Returns (status, desired_mph (na), the accel gain (na), cand (na): the lane-change
    candidates, safe_accel (n), s_all (n)). With status NEEDS_NUMPY the other outputs are
    meaningless."""
    n = pv.shape[0]
    na = act.size
    ego_x, ego_y, ego_v, ego_s, ego_d = ego[0], ego[1], ego[2], ego[3], ego[4]
    loop_m, follow_scale, lead_scale = ego[5], ego[6], ego[7]
    min_change_mph, waypoint_zone_m = ego[8], ego[9]
    unit_bug, spontaneous, floats_rule = flags[0], flags[1], flags[2]
    s_cum, seg_len = track_tables[0], track_tables[1]
    desired = np.empty(na)
    gain = np.empty(na)
    for c in range(na):
        gain[c] = ACCEL_FULL_MPS2 * (0.9 + 0.1 * (0.5 + 0.5 * sin_phase[c]))
    cand = np.zeros(na, dtype=np.bool_)
    safe = np.full(n, np.inf)
    # current_s_lat, committed: s = s_cum[chord] + f * seg_len[chord], chord = k - 1 (wrapped).
    s_all = np.empty(n)
    for i in range(n):
        chord = prev_wp[k[i]]
        s_all[i] = s_cum[chord] + car_f[i] * seg_len[chord]
    # Bodies: the active cars, then the ego (the search's input, as the lists were built).
    s_b = np.empty(na + 1)
    lo_b = np.empty(na + 1)
    hi_b = np.empty(na + 1)
    total = 0.0
    finite = True
    for c in range(na):
        i = act[c]
        s_b[c] = s_all[i]
        a, b = lat[i], lat_target[i]
        # np.minimum / np.maximum: NaN if either is.
        lo = math.nan if (a != a or b != b) else (a if a <= b else b)
        hi = math.nan if (a != a or b != b) else (a if a >= b else b)
        lo_b[c] = lo - _HALF_WIDTH_M
        hi_b[c] = hi + _HALF_WIDTH_M
    s_b[na] = ego_s
    lo_b[na] = ego_d - EGO_HALF_WIDTH_M
    hi_b[na] = ego_d + EGO_HALF_WIDTH_M
    for c in range(na + 1):
        total += s_b[c]
        if not math.isfinite(s_b[c]):
            finite = False
    if (floats_rule and math.isnan(total)) or (not floats_rule and not finite):
        return NEEDS_NUMPY, desired, gain, cand, safe, s_all
    # The raycast (raycast.nearest_hit) over the bodies: cars then the ego.
    bx = np.empty(na + 1)
    by = np.empty(na + 1)
    bv = np.empty(na + 1)
    for c in range(na):
        i = act[c]
        bx[c] = pxy[0, i, col]
        by[c] = pxy[1, i, col]
        bv[c] = pv[i, col]
    bx[na], by[na], bv[na] = ego_x, ego_y, ego_v
    for c in range(na):
        i = act[c]
        ux, uy = u[0, i], u[1, i]
        sx = bx[c] + ux * SENSOR_AHEAD_M
        sy = by[c] + uy * SENSOR_AHEAD_M
        best = np.inf
        lead = 0
        for b in range(na + 1):
            if b == c:
                continue
            rx = bx[b] - sx
            ry = by[b] - sy
            lon = rx * ux + ry * uy
            side = abs(rx * uy - ry * ux)
            if side < RAY_HALF_WIDTH_M and lon > -HALF_LENGTH_M and lon < RAY_LENGTH_M:
                dist = _max0(lon - HALF_LENGTH_M)
                if dist < best:  # the first index wins on ties (argmin)
                    best, lead = dist, b
        has_hit = best < np.inf
        lead_v = bv[lead]
        vmax = vmax_mph[i]
        avoid_range = (vmax - lead_v) / 2.0 if has_hit else 10.0
        follow = has_hit and best < avoid_range
        lead_mph = lead_v if unit_bug else lead_v * MPS_TO_MPH
        desired[c] = lead_mph if follow else vmax
        # A lane-change candidate (traffic_lanes._lane_decisions): blocked, settled, fast
        # enough, not changed lately, near its next waypoint.
        cand[c] = (
            (follow or (spontaneous and not has_hit))
            and abs(lat_target[i] - lat[i]) < 1e-9
            and bv[c] * MPS_TO_MPH > min_change_mph
            and tick - last_change[i] >= min_change_steps
            and (1.0 - car_f[i]) * length[i] < waypoint_zone_m
        )
    # The braking rule: traffic_safety.pairs_ahead_floats, then safe_accels_floats.
    order = np.argsort(s_b, kind="mergesort")  # stable, as Python's sorted
    where = np.empty(na + 1, dtype=np.int64)
    for p in range(na + 1):
        where[order[p]] = p
    hi_margin = np.empty(na + 1)
    for c in range(na + 1):
        hi_margin[c] = hi_b[c] + LATERAL_MARGIN_M
    bk = BRAKE_GUARANTEED_MPS2
    ticks = SENSE_TICKS
    t = ticks * DT_S
    qa = t * t / (2.0 * bk)
    qb0 = DT_S * DT_S * ticks * (ticks + 1) / 2.0
    two_b, four_qa, two_qa = 2.0 * bk, 4.0 * qa, 2.0 * qa
    dt_ticks = DT_S * ticks
    two_leader = 2.0 * LEADER_BRAKE_MPS2
    for f in range(na):
        s_f, lo_f, hi_f = s_b[f], lo_b[f], hi_margin[f]
        p = where[f]
        v = bv[f]
        cap_best = np.inf
        for half in range(2):
            q0, q1 = (p + 1, na + 1) if half == 0 else (0, p)
            for q in range(q0, q1):
                b = order[q]
                ds = s_b[b] - s_f
                if half == 1 and ds < 0.0:
                    ds += loop_m
                if not ds < SAFE_RANGE_M:
                    break
                if ds > 0.0 and lo_b[b] < hi_f and lo_f < hi_margin[b]:
                    lv = bv[b]
                    ls = lead_scale if b < na else 1.0
                    stop = _max0(lv * lv / two_leader - lv * DT_S)
                    room = (ds - CAR_LENGTH_M - MIN_GAP_M + ls * stop) / follow_scale
                    qb = qb0 + v * t / bk
                    qc = v * v / two_b + dt_ticks * v - room
                    disc = qb * qb - four_qa * qc
                    root = (math.sqrt(_max0(disc)) - qb) / two_qa
                    # max(root, -bk) where the quadratic has a root, else full braking.
                    cap = (root if not root < -bk else -bk) if disc >= 0.0 else -bk
                    # The smallest per follower; a NaN, once there, stays.
                    if cap < cap_best or cap != cap:
                        cap_best = cap
        safe[act[f]] = cap_best
    return SENSED, desired, gain, cand, safe, s_all
