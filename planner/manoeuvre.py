"""The whole-manoeuvre check: is a lateral move (a change, or its abort) safe, and how safe.

Invariant: the controller never starts or keeps a lateral move that this check calls unsafe
while a safer way out exists. It extends the paper's distance check (planner/safety.py) with
what made laps crash:

- Cars behind: predicted at their own speed; a car whose speed is uncertain (new in the scene,
  speeding up or slowing down, or slower than any traffic car cruises: it is held up) is
  predicted to speed up to the simulator's traffic maximum, 60 MPH. Behind us and laterally
  overlapping, a car must stay the threshold plus its braking distance to our speed away, so
  that it could still stop if it saw us then. Traffic sees a car ahead only when that car is
  nearly centred in its lane (its raycast); once it has seen us for a reaction time it brakes
  for us, so the follower check ends there.
- The ego's own deceleration: the ego is also predicted behind leaders that brake, against
  the cars behind it (at their own speed).
- The time astride: the straddle monitor allows 150 consecutive steps across a lane line;
  a move whose predicted time astride (counted on from the steps already spent) is above the
  budget is refused whatever the policy (the `dqn` row keeps this rule).

`assess` returns a margin in metres (negative: unsafe) so that, when completing and aborting
both look dangerous, the controller picks the less dangerous by the same prediction.
Pure functions over arrays; no controller state.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from planner.safety import CHANGING_LANES_MPS, EgoPrediction, lateral_destination_m
from planner.scene import SceneCar

FloatArray = NDArray[np.float64]
MPH_TO_MPS = 0.44704
DT_S = 0.02

TRAFFIC_MAX_SPEED_MPS = 60.0 * MPH_TO_MPS  # PROTOCOL.md §8: max speeds 40-60 MPH
# Unobstructed traffic settles near 0.88 of its 40-60 MPH max speed (35+ MPH, PROTOCOL.md §8):
# a car slower than this is held up, and may speed up as soon as its way clears.
TRAFFIC_MIN_CRUISE_MPS = 30.0 * MPH_TO_MPS
FOLLOWER_ACCEL_MPS2 = 6.0  # an uncertain follower speeding up (traffic seen at 6.3 m/s²)
FOLLOWER_BRAKE_MPS2 = 6.0  # a follower that sees us brakes at least this hard (traffic ~10)
FOLLOWER_REACTION_S = 0.5  # traffic senses every 0.2 s; then it needs to react
FOLLOWER_SEES_M = 1.5  # traffic's raycast half-width: |d difference| under which it sees us
LATERAL_CONFLICT_M = 3.0  # |d difference| under which two cars can touch (2.43 m wide)
STOPPED_MPS = 0.5  # a predicted speed below this is a stop
SPEED_CHANGE_MPS2 = 0.5  # |dv/dt| above which a car's speed is uncertain

# The simulator's straddle monitor (PROTOCOL.md §7): counter > 150 steps flags. Our d and the
# simulator's differ by centimetres: keep a margin, and a wider band.
STRADDLE_LIMIT_STEPS = 150
STRADDLE_BUDGET_STEPS = 130
# The monitor's bands (3.2-4.8, 7.2-8.8), widened by the error of our estimate of its d
# (planner/monitor_frenet.py: within 0.13 m on the real map), so a run is never cut short.
STRADDLE_BANDS_M = ((3.05, 4.95), (7.05, 8.95))


@dataclass(frozen=True, slots=True)
class Assessment:
    """How one predicted ego trajectory fares against the cars."""

    margin_m: float  # min over cars and times of (distance - required); inf if no car
    car_id: int | None
    at_time_s: float | None
    distance_m: float  # the predicted distance at that moment
    required_m: float  # what was required there
    scenario: str  # "nominal" or "leaders brake"
    straddle_steps: int  # longest predicted run astride a lane line, spent steps included
    stops_at_m: float | None = None  # d where the ego is predicted to stop short of its lane
    # The earliest predicted time of any margin below zero (inf: none): how soon it bites.
    first_conflict_s: float = math.inf

    @property
    def straddle_ok(self) -> bool:
        return self.straddle_steps <= STRADDLE_BUDGET_STEPS and self.stops_at_m is None

    @property
    def trips_straddle_monitor(self) -> bool:
        """The nominal prediction itself stays astride past the simulator's limit (or stops
        mid-move): an out_of_lane incident unless the world differs from the prediction."""
        return self.straddle_steps > STRADDLE_LIMIT_STEPS or self.stops_at_m is not None

    @property
    def collision_safe(self) -> bool:
        return self.margin_m >= 0.0

    @property
    def safe(self) -> bool:
        return self.collision_safe and self.straddle_ok

    def reason(self) -> str:
        """One line: the car, the predicted gap, the time; or the straddle time."""
        parts = []
        if not self.collision_safe:
            parts.append(
                f"car {self.car_id} predicted {self.distance_m:.1f} m away at "
                f"t+{self.at_time_s:.2f} s (needs {self.required_m:.1f} m, {self.scenario})"
            )
        if self.stops_at_m is not None:
            parts.append(f"predicted to stop mid-move at d {self.stops_at_m:.2f} m")
        elif not self.straddle_ok:
            parts.append(
                f"predicted {self.straddle_steps} steps astride a lane line "
                f"(budget {STRADDLE_BUDGET_STEPS}, monitor {STRADDLE_LIMIT_STEPS})"
            )
        return "; ".join(parts)


# The two bands unpacked: in_straddle_band runs every frame, and a generator in any() cost
# more than the comparisons.
(_BAND0_LO, _BAND0_HI), (_BAND1_LO, _BAND1_HI) = STRADDLE_BANDS_M


def in_straddle_band(d_m: float) -> bool:
    return _BAND0_LO < d_m < _BAND0_HI or _BAND1_LO < d_m < _BAND1_HI


def straddle_run(
    d_m: Sequence[float] | FloatArray, spent_steps: int = 0, steps_per_sample: int = 1
) -> int:
    """Longest run of simulator steps astride a lane line over samples `steps_per_sample`
    steps apart, the first run starting from `spent_steps` (steps already spent astride)."""
    d = np.ascontiguousarray(d_m, dtype=np.float64).reshape(-1)
    return int(_straddle_kernel(d, int(spent_steps), int(steps_per_sample)))


@numba.njit(cache=True)
def _straddle_kernel(d_m: FloatArray, spent_steps: int, steps_per_sample: int) -> int:
    """straddle_run's loop, compiled."""
    run = spent_steps
    longest = 0  # a run already over when the prediction starts is history, not a risk
    for k in range(d_m.shape[0]):
        d = d_m[k]
        if (3.05 < d < 4.95) or (7.05 < d < 8.95):  # STRADDLE_BANDS_M
            run += steps_per_sample
            if run > longest:
                longest = run
        else:
            run = 0
    return longest


@numba.njit(cache=True)
def _stop_index_kernel(v_mps: FloatArray, d_m: FloatArray, destination_m: float) -> int:
    """The first sample predicted stopped (under STOPPED_MPS) further than 0.3 m from the
    destination d, or -1."""
    if v_mps.shape[0] != d_m.shape[0]:
        raise ValueError("the nominal speeds and d differ in length")
    for k in range(d_m.shape[0]):
        if v_mps[k] < STOPPED_MPS and abs(d_m[k] - destination_m) > 0.3:
            return k
    return -1


def follower_offsets_m(v0_mps: float, times_s: FloatArray, uncertain: bool) -> FloatArray:
    """Distance a car drives by each time: its own speed, or (uncertain) speeding up at
    FOLLOWER_ACCEL_MPS2 to 60 MPH."""
    if not uncertain or v0_mps >= TRAFFIC_MAX_SPEED_MPS:
        result: FloatArray = v0_mps * times_s
        return result
    t_up = (TRAFFIC_MAX_SPEED_MPS - v0_mps) / FOLLOWER_ACCEL_MPS2
    early = v0_mps * times_s + 0.5 * FOLLOWER_ACCEL_MPS2 * times_s * times_s
    at_up = v0_mps * t_up + 0.5 * FOLLOWER_ACCEL_MPS2 * t_up * t_up
    late = at_up + TRAFFIC_MAX_SPEED_MPS * (times_s - t_up)
    out: FloatArray = np.where(times_s < t_up, early, late)
    return out


def follower_speeds_mps(v0_mps: float, times_s: FloatArray, uncertain: bool) -> FloatArray:
    if not uncertain or v0_mps >= TRAFFIC_MAX_SPEED_MPS:
        return np.full(times_s.shape, v0_mps)
    out: FloatArray = np.minimum(TRAFFIC_MAX_SPEED_MPS, v0_mps + FOLLOWER_ACCEL_MPS2 * times_s)
    return out


def _car_table(
    cars: Sequence[SceneCar],
    lateral_speeds: Mapping[int, float],
    uncertain_ids: Collection[int],
    contact_only_ids: Collection[int],
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """The checked cars as rows, built once per assessment: (n, 6) floats gap, speed, d now,
    lateral speed, and the band [d_lo, d_hi] its d is predicted within (now .. destination);
    (n, 2) flags: uncertain speed and behind us now (speeds up, scenario 0), contact only."""
    rows = []
    flags = []
    for c in cars:
        rate = lateral_speeds.get(c.id, 0.0)
        d = c.d_m
        if abs(rate) < CHANGING_LANES_MPS:  # lateral_destination_m: its own d
            rows.append((c.gap_m, c.speed_mps, d, rate, d, d))
        else:
            dest = lateral_destination_m(d, rate)
            rows.append((c.gap_m, c.speed_mps, d, rate, min(d, dest), max(d, dest)))
        flags.append((c.id in uncertain_ids and c.gap_m < 0.0, c.id in contact_only_ids))
    return np.array(rows, dtype=np.float64), np.array(flags, dtype=np.bool_)


@numba.njit(cache=True)
def _worst_kernel(
    times_s: FloatArray,
    ego_ds_m: FloatArray,
    ego_d_m: FloatArray,
    ego_v: FloatArray,
    cars: FloatArray,
    flags: NDArray[np.bool_],
    uncertain: bool,
    threshold_m: float,
    followers_only: bool,
    window: int,
    best_m: float,
) -> tuple[float, int, int, float, float, int]:
    """Every car (rows of `_car_table`) against one ego trajectory, car by car, time by time:
    margin = distance - required, the rules of `follower_offsets_m`, `follower_speeds_mps`,
    a car's clipped lateral motion and its reaction (a follower that has seen us on `window`
    samples in a row brakes for us: nothing after is its prediction's to judge).

    Returns (margin, car row, time index, distance, required) at the worst moment of the
    worst car, if its margin is below `best_m` (the best so far; row -1 otherwise), ties
    going to the first car and the first moment, as numpy's argmin, then the first time
    index with any margin below zero (-1: none). Plain float64 arithmetic in the order of
    the numpy form it replaced (numpy's maximum/minimum/clip, NaN included; np.hypot calls
    the C library's hypot, as numpy does)."""
    m = times_s.shape[0]
    if ego_ds_m.shape[0] != m or ego_d_m.shape[0] != m or ego_v.shape[0] != m:
        raise ValueError("an ego prediction's arrays differ in length")
    half_accel = 0.5 * FOLLOWER_ACCEL_MPS2
    best_row = -1
    best_k = -1
    best_dist = 0.0
    best_required = 0.0
    first_k = -1
    for j in range(cars.shape[0]):
        gap = cars[j, 0]
        v0 = cars[j, 1]
        d0 = cars[j, 2]
        rate = cars[j, 3]
        d_lo = cars[j, 4]
        d_hi = cars[j, 5]
        speeds_up = uncertain and flags[j, 0] and v0 < TRAFFIC_MAX_SPEED_MPS
        contact_only = flags[j, 1]
        t_up = 0.0
        at_up = 0.0
        if speeds_up:
            t_up = (TRAFFIC_MAX_SPEED_MPS - v0) / FOLLOWER_ACCEL_MPS2
            at_up = v0 * t_up + half_accel * t_up * t_up
        run = 0
        after = False
        worst = math.inf
        worst_k = -1
        worst_dist = 0.0
        worst_required = 0.0
        for k in range(m):
            t = times_s[k]
            if speeds_up:
                if t < t_up:
                    pos = v0 * t + half_accel * t * t
                else:
                    pos = at_up + TRAFFIC_MAX_SPEED_MPS * (t - t_up)
                v_up = v0 + FOLLOWER_ACCEL_MPS2 * t
                # np.minimum(TRAFFIC_MAX_SPEED_MPS, v_up)
                nan_or_below = math.isnan(v_up) or v_up < TRAFFIC_MAX_SPEED_MPS
                v_car = v_up if nan_or_below else TRAFFIC_MAX_SPEED_MPS
            else:
                pos = v0 * t
                v_car = v0
            along = gap + pos - ego_ds_m[k]
            car_d = d0 + rate * t
            if not math.isnan(car_d) and not car_d > d_lo:  # np.clip's max, then min
                car_d = d_lo
            if not math.isnan(car_d) and not car_d < d_hi:
                car_d = d_hi
            across = abs(car_d - ego_d_m[k])
            dist = np.hypot(along, across)
            behind = along < 0.0
            closing = v_car - ego_v[k]
            if not (closing >= 0.0 or math.isnan(closing)):  # np.maximum(closing, 0.0)
                closing = 0.0
            extra = closing * closing / (2.0 * FOLLOWER_BRAKE_MPS2)
            if behind and across < LATERAL_CONFLICT_M:
                required = threshold_m + extra
            else:
                required = threshold_m + 0.0
            margin = dist - required
            run = run + 1 if (behind and across < FOLLOWER_SEES_M) else 0
            if run >= window:
                after = True
            if (after and behind) or (followers_only and not behind):
                margin = math.inf
            if contact_only and not across < LATERAL_CONFLICT_M:
                margin = math.inf
            if margin < 0.0 and (first_k < 0 or k < first_k):
                first_k = k
            # np.argmin: the first minimum, or the first NaN.
            if worst_k < 0 or (not math.isnan(worst) and (margin < worst or math.isnan(margin))):
                worst = margin
                worst_k = k
                worst_dist = dist
                worst_required = required
        if worst_k >= 0 and worst < best_m:
            best_m = worst
            best_row = j
            best_k = worst_k
            best_dist = worst_dist
            best_required = worst_required
    return best_m, best_row, best_k, best_dist, best_required, first_k


def assess(
    scenarios: Sequence[tuple[str, EgoPrediction, FloatArray]],
    cars: Sequence[SceneCar],
    threshold_m: float,
    lateral_speeds: Mapping[int, float] | None = None,
    uncertain_ids: Collection[int] = (),
    spent_straddle_steps: int = 0,
    contact_only_ids: Collection[int] = (),
    destination_m: float | None = None,
    straddle_d_m: FloatArray | None = None,
) -> Assessment:
    """Margin of the ego trajectories against `cars`.

    `scenarios`: (name, ego prediction, ego speeds) with the nominal one first; every further
    one (leaders braking) is judged against the cars behind only (the ego follows the cars
    ahead in every scenario, by construction of its speed profile), at their own speed: worst
    cases are combined in pairs (our braking, their speeding up), not all at once. Cars in
    `contact_only_ids` (those of the lane being left) count only where they could touch us.
    `destination_m`: the d the move ends at; a nominal prediction that stops (under 0.5 m/s)
    further than 0.3 m from it is refused by the straddle rule (stopped mid-move, the car
    sits astride or half out of its lane, where traffic behind cannot see it).
    `straddle_d_m`: the nominal d as the simulator's lane monitor will measure it (its own
    Frenet, planner/monitor_frenet.py), for the straddle rule; the nominal d if None.
    """
    vd = lateral_speeds or {}
    best_m = math.inf
    best: tuple[int | None, float | None, float, float, str] = (
        None,
        None,
        math.inf,
        threshold_m,
        scenarios[0][0],
    )
    first_conflict = math.inf
    if cars:
        table, flags = _car_table(cars, vd, uncertain_ids, contact_only_ids)
        for index, (name, ego, ego_v) in enumerate(scenarios):
            t = _floats(ego.times_s)
            react = round(FOLLOWER_REACTION_S / max(float(t[1] - t[0]), 1e-3)) if len(t) > 1 else 0
            best_m, row, k, dist, required, first_k = _worst_kernel(
                t,
                _floats(ego.ds_m),
                _floats(ego.d_m),
                _floats(ego_v),
                table,
                flags,
                index == 0,
                float(threshold_m),
                index > 0,
                react + 1,
                best_m,
            )
            if first_k >= 0:
                first_conflict = min(first_conflict, float(t[first_k]))
            if row >= 0:
                best = (cars[row].id, float(t[k]), dist, required, name)
    _, nominal, nominal_v = scenarios[0]
    sample = max(1, round(float(nominal.times_s[1] - nominal.times_s[0]) / DT_S))
    nominal_d = _floats(nominal.d_m)
    monitor_d = nominal_d if straddle_d_m is None else _floats(straddle_d_m)
    straddle = int(_straddle_kernel(monitor_d, int(spent_straddle_steps), sample))
    stops_at = None
    if destination_m is not None:
        stop = _stop_index_kernel(_floats(nominal_v), nominal_d, float(destination_m))
        if stop >= 0:
            stops_at = float(nominal_d[stop])
    return Assessment(best_m, *best, straddle, stops_at, first_conflict)


def _floats(values: FloatArray) -> FloatArray:
    """A contiguous float64 array (the kernels' one signature), without a copy when it is."""
    return np.ascontiguousarray(values, dtype=np.float64)
