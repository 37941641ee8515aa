"""Rule-based longitudinal control: cruise just under 50 MPH, follow a leader, brake for cut-ins.

The acceleration rule is IDM+ (Treiber's Intelligent Driver Model in its min() form) with a
proportional free-road term, so the car reaches its cruise speed promptly:
    a = min(k (v_cap - v), a_max (1 - (s* / s)^2)),  s* = s0 + v T + v (v - v_l) / (2 sqrt(a_max b))
clipped to [-max_decel, a_max] and rate-limited (jerk) before it is integrated every 0.02 s.
Leaders are predicted at constant speed over the planned horizon. `v_cap` is the cruise speed
lowered, where the road curves, so that lateral acceleration stays under a budget.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numba
import numpy as np
from numba.extending import register_jitable
from numpy.typing import NDArray

from planner.config import PlannerConfig
from planner.track import Track

DT_S = 0.02
STOP_SNAP_STEPS = 3  # braking that would stop within this many steps stops now
# A planned speed is 0 or at least this: 5 mm a step, five times the 1 mm that the simulator's
# 7-digit rounding leaves of a coordinate above 1000 m (both maps reach 3100 m).
MIN_MOVING_MPS = 0.25
NEEDED_GAP_M = 1.0  # with a close follower: brake to stop this short of a leader, not IDM's s0
NEEDED_MARGIN = 1.3  # and this much harder than that kinematic need
FloatArray = NDArray[np.float64]


def curve_speed_envelope(track: Track, config: PlannerConfig, step_m: float = 1.0) -> FloatArray:
    """Allowed speed every `step_m` of s: curvature cap for the worst lane, with braking lead-in.

    Index i is s = i * step_m. The cap at each s is sqrt(a_lat / |kappa|) at the most curved of
    the lane offsets 0..12 m; a backward pass then lowers the speed before each curve so that
    it can be reached at the comfortable deceleration.
    """
    s = np.arange(0.0, track.max_s, step_m)
    kappa = track.curvature(s)
    worst = np.zeros_like(kappa)
    for d in (0.0, 6.0, 12.0):
        worst = np.maximum(worst, np.abs(kappa / np.maximum(1.0 + kappa * d, 0.1)))
    cap = np.minimum(
        config.cruise_speed_mps, np.sqrt(config.lateral_accel_max_mps2 / np.maximum(worst, 1e-9))
    )
    env = cap.copy()
    two_b_ds = 2.0 * 0.5 * config.comfort_decel_mps2 * step_m
    n = len(env)
    for _ in range(2):  # twice around the loop handles the wrap
        for i in range(n - 1, -1, -1):
            nxt = env[(i + 1) % n]
            env[i] = min(env[i], math.sqrt(nxt * nxt + two_b_ds))
    return env


def follow_accel(
    v: float, gap_net_m: float, v_leader: float, v_cap: float, config: PlannerConfig
) -> float:
    """IDM interaction term for one leader at bumper-to-bumper gap `gap_net_m`."""
    a_max = config.max_accel_mps2
    s_star = config.min_gap_m + max(
        0.0,
        v * config.time_gap_s
        + v * (v - v_leader) / (2.0 * math.sqrt(a_max * config.comfort_decel_mps2)),
    )
    ratio = s_star / max(gap_net_m, 0.1)
    return a_max * (1.0 - ratio * ratio)


@register_jitable  # compiled into the kernels that call it, plain Python in speed_profile
def braking_floor(a_n: float, budget_sq: float, max_decel: float, comfort: float) -> float:
    """The hardest braking allowed beside a lateral acceleration a_n: the budget left, at most
    max_decel, never less than the comfortable rate (negative: an acceleration). That is
    -max(comfort, min(max_decel, sqrt(max(budget_sq - a_n^2, 0)))) with Python's max and min
    spelled out as conditionals (the same values, NaN and -0 included), so the kernels and the
    interpreter agree without the calls."""
    room_sq = budget_sq - a_n * a_n
    if room_sq < 0.0:
        room_sq = 0.0
    room = math.sqrt(room_sq)
    if not room < max_decel:
        room = max_decel
    return -(room if room > comfort else comfort)


def speed_profile(
    v0: float,
    a0: float,
    n: int,
    leaders: Sequence[tuple[float, float]],
    v_cap: float,
    config: PlannerConfig,
    path_curvature_per_m: float = 0.0,
    close_follower: bool = False,
    step_s: float = DT_S,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Speeds, accelerations and cumulative distances for n steps of `step_s` from (v0, a0).
    Paths use the simulator's 0.02 s; predictions may take coarser steps (same rules).

    `leaders` are (centre-to-centre gap at the start in m, speed in m/s) of cars in our way.
    `path_curvature_per_m` (road plus lane change, the worst ahead) lowers the deceleration
    allowed, so that sqrt(a_T^2 + a_N^2) stays within the budget.
    `close_follower`: a car is close behind us, so never brake harder than the leaders need
    (the constant deceleration that matches a leader's speed before the standstill gap, with
    a margin, and at least the comfortable one): being rear-ended is a collision too.
    """
    leaders = list(leaders)
    gaps_m = np.array([gap for gap, _ in leaders], dtype=np.float64)
    leader_speeds_mps = np.array([v_l for _, v_l in leaders], dtype=np.float64)
    budget_sq = config.accel_budget_mps2**2
    noise = config.accel_noise_mps2
    a_min = braking_floor(
        v0 * v0 * path_curvature_per_m + noise,
        budget_sq,
        config.max_decel_mps2,
        config.comfort_decel_mps2,
    )
    return _profile_kernel(
        float(v0),
        float(a0),
        max(int(n), 0),
        gaps_m,
        leader_speeds_mps,
        float(v_cap),
        float(path_curvature_per_m),
        bool(close_follower),
        float(step_s),
        a_min,
        *profile_constants(config, step_s),
    )


def profile_constants(config: PlannerConfig, step_s: float = DT_S) -> tuple[float, ...]:
    """The config's numbers `_profile_kernel` takes after a_min, in its order (k, a_max,
    budget_sq, noise, max_decel, comfort, s0, t_gap, inv_2sqrt_ab, length, jerk_normal,
    jerk_emergency): the per-step jerks for steps of `step_s`. The path's are built once per
    controller (planner/extend_kernel.py)."""
    a_max = config.max_accel_mps2
    return (
        config.speed_gain_per_s,
        a_max,
        config.accel_budget_mps2**2,
        config.accel_noise_mps2,
        config.max_decel_mps2,
        config.comfort_decel_mps2,
        config.min_gap_m,
        config.time_gap_s,
        1.0 / (2.0 * math.sqrt(a_max * config.comfort_decel_mps2)),
        config.car_length_m,
        config.max_jerk_mps3 * step_s,
        config.emergency_jerk_mps3 * step_s,
    )


@numba.njit(cache=True)
def _profile_kernel(
    v0: float,
    a0: float,
    n: int,
    gaps_m: FloatArray,
    leader_speeds_mps: FloatArray,
    v_cap: float,
    path_curvature_per_m: float,
    close_follower: bool,
    dt: float,
    a_min: float,
    k: float,
    a_max: float,
    budget_sq: float,
    noise: float,
    max_decel: float,
    comfort: float,
    s0: float,
    t_gap: float,
    inv_2sqrt_ab: float,
    length: float,
    jerk_normal: float,
    jerk_emergency: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """speed_profile's loop, compiled (numba): plain IEEE float arithmetic in the order the
    Python source gives, so the compiled and the interpreted kernel agree bit for bit
    (tests/planner/test_speed_kernel.py; NUMBA_DISABLE_JIT=1 runs the source itself)."""
    vs = np.empty(n)
    accs = np.empty(n)
    dist = np.empty(n)
    v = v0
    a = a0
    travelled = 0.0
    neg_comfort = -comfort
    bend = path_curvature_per_m > 0.0
    a_needed = 0.0
    for i in range(n):
        t = i * dt
        # min(a_max, max(-comfort, k (v_cap - v))), without the calls.
        a_cmd = k * (v_cap - v)
        if not a_cmd > neg_comfort:
            a_cmd = neg_comfort
        if a_max < a_cmd:
            a_cmd = a_max
        v_t_gap = v * t_gap  # the same for every leader
        for j in range(gaps_m.shape[0]):
            v_l = leader_speeds_mps[j]
            # IDM interaction term (see follow_accel), inlined: this loop is the hot path.
            gap_net = gaps_m[j] + v_l * t - travelled - length
            closing = v_t_gap + v * (v - v_l) * inv_2sqrt_ab
            s_star = s0 + (closing if closing > 0.0 else 0.0)
            ratio = s_star / (gap_net if gap_net > 0.1 else 0.1)
            a_follow = a_max * (1.0 - ratio * ratio)
            if a_follow < a_cmd:
                a_cmd = a_follow
            if close_follower and v > v_l:
                room = gap_net - NEEDED_GAP_M
                need = (v - v_l) * (v - v_l) / (2.0 * room) if room > 0.1 else math.inf
                if need > a_needed:
                    a_needed = need
        if close_follower:
            floor = -max(comfort, NEEDED_MARGIN * a_needed)
            if a_cmd < floor:
                a_cmd = floor
            a_needed = 0.0
        # Urgency is judged before the curvature limit: braking that a bend or a lane change
        # caps at the comfortable rate is still wanted at once, not ramped in at 3 m/s^3.
        urgent = a_cmd < neg_comfort or a < neg_comfort
        if bend and i:
            a_min = braking_floor(
                v * v * path_curvature_per_m + noise, budget_sq, max_decel, comfort
            )
        if a_cmd < a_min:
            a_cmd = a_min
        jerk = jerk_emergency if urgent else jerk_normal
        da = a_cmd - a
        a += jerk if da > jerk else (-jerk if da < -jerk else da)
        v_next = v + a * dt
        if v_next > v_cap and a > 0.0:
            # Reach the cap exactly, never pass it; ease the acceleration off.
            v_next = v if v > v_cap else v_cap
            a = 0.0 if v >= v_cap else (v_next - v) / dt
        if v_next < 0.0 or (a < 0.0 and v_next < -a * STOP_SNAP_STEPS * DT_S):
            # Stop in one step rather than creep in: steps of a few mm are the size of the
            # simulator's 7-digit rounding, and their direction noise reads as huge curvature.
            v_next = 0.0
            a = 0.0
        elif v_next < MIN_MOVING_MPS:
            # Neither creep off nor crawl: moving off from rest at a jerk-limited rate plans
            # steps of 0.02-1 mm, which the simulator's rounding and closest-point trim turn
            # into 1 mm jumps off the heading. Its acceleration monitor read 10.1 m/s^2 over
            # one such start (sweep lap adversarial 15000010, real map, dense, 1 tick a frame).
            if a > 0.0 and v_cap >= MIN_MOVING_MPS:
                v_next = MIN_MOVING_MPS
            else:
                v_next = 0.0
                a = 0.0
        travelled += v_next * dt
        v = v_next
        vs[i] = v
        accs[i] = a
        dist[i] = travelled
    return vs, accs, dist
