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

import numpy as np
from numpy.typing import NDArray

from planner.safety import EgoPrediction, lateral_destination_m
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


def in_straddle_band(d_m: float) -> bool:
    return any(lo < d_m < hi for lo, hi in STRADDLE_BANDS_M)


def straddle_run(
    d_m: Sequence[float] | FloatArray, spent_steps: int = 0, steps_per_sample: int = 1
) -> int:
    """Longest run of simulator steps astride a lane line over samples `steps_per_sample`
    steps apart, the first run starting from `spent_steps` (steps already spent astride)."""
    run = spent_steps
    longest = 0  # a run already over when the prediction starts is history, not a risk
    for d in np.asarray(d_m, dtype=np.float64).tolist():
        if (3.05 < d < 4.95) or (7.05 < d < 8.95):  # STRADDLE_BANDS_M
            run += steps_per_sample
            if run > longest:
                longest = run
        else:
            run = 0
    return longest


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


@dataclass(frozen=True, slots=True)
class _Cars:
    """The checked cars as columns (one row per car), built once per assessment."""

    ids: list[int]
    gap_m: FloatArray  # (n, 1)
    speed_mps: FloatArray  # (n, 1)
    d_m: FloatArray  # (n, 1): the car's d now
    rate_mps: FloatArray  # (n, 1): its lateral speed
    d_lo_m: FloatArray  # (n, 1): its d is predicted within [d_lo, d_hi] (now .. destination)
    d_hi_m: FloatArray
    uncertain_behind: list[bool]  # uncertain speed and behind us now (speeds up, scenario 0)
    contact_only: list[bool]

    @classmethod
    def of(
        cls,
        cars: Sequence[SceneCar],
        lateral_speeds: Mapping[int, float],
        uncertain_ids: Collection[int],
        contact_only_ids: Collection[int],
    ) -> _Cars:
        rates = [lateral_speeds.get(c.id, 0.0) for c in cars]
        dests = [lateral_destination_m(c.d_m, r) for c, r in zip(cars, rates, strict=True)]
        d_now = [c.d_m for c in cars]

        def col(values: list[float]) -> FloatArray:
            return np.array(values, dtype=np.float64)[:, None]

        return cls(
            ids=[c.id for c in cars],
            gap_m=col([c.gap_m for c in cars]),
            speed_mps=col([c.speed_mps for c in cars]),
            d_m=col(d_now),
            rate_mps=col(rates),
            d_lo_m=col([min(d, e) for d, e in zip(d_now, dests, strict=True)]),
            d_hi_m=col([max(d, e) for d, e in zip(d_now, dests, strict=True)]),
            uncertain_behind=[c.id in uncertain_ids and c.gap_m < 0.0 for c in cars],
            contact_only=[c.id in contact_only_ids for c in cars],
        )


def _margins(
    ego: EgoPrediction,
    ego_v: FloatArray,
    cars: _Cars,
    uncertain: bool,
    threshold_m: float,
    followers_only: bool,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(margin, distance, required), cars x times, of every car against one ego trajectory.
    Element by element the operations of `follower_offsets_m`, `follower_speeds_mps` and a
    car's clipped lateral motion, for all cars at once (`uncertain`: the speeding-up rule
    applies to the cars flagged uncertain_behind)."""
    t = ego.times_s
    v0 = cars.speed_mps
    pos = v0 * t
    v_car = np.repeat(v0, len(t), axis=1)
    if uncertain:
        rows = [
            j
            for j, flag in enumerate(cars.uncertain_behind)
            if flag and float(v0[j, 0]) < TRAFFIC_MAX_SPEED_MPS
        ]
        if rows:
            v = v0[rows]
            t_up = (TRAFFIC_MAX_SPEED_MPS - v) / FOLLOWER_ACCEL_MPS2
            early = v * t + 0.5 * FOLLOWER_ACCEL_MPS2 * t * t
            at_up = v * t_up + 0.5 * FOLLOWER_ACCEL_MPS2 * t_up * t_up
            late = at_up + TRAFFIC_MAX_SPEED_MPS * (t - t_up)
            pos[rows] = np.where(t < t_up, early, late)
            v_car[rows] = np.minimum(TRAFFIC_MAX_SPEED_MPS, v + FOLLOWER_ACCEL_MPS2 * t)
    along = cars.gap_m + pos - ego.ds_m
    car_d = np.clip(cars.d_m + cars.rate_mps * t, cars.d_lo_m, cars.d_hi_m)
    across = np.abs(car_d - ego.d_m)
    dist = np.hypot(along, across)
    behind = along < 0.0
    conflict = behind & (across < LATERAL_CONFLICT_M)
    closing = np.maximum(v_car - ego_v, 0.0)
    extra = closing * closing / (2.0 * FOLLOWER_BRAKE_MPS2)
    required = threshold_m + np.where(conflict, extra, 0.0)
    margin = dist - required
    # A follower that has seen us (nearly in its lane) for its reaction time brakes for us:
    # nothing after that moment is its prediction's to judge.
    sees = behind & (across < FOLLOWER_SEES_M)
    react = round(FOLLOWER_REACTION_S / max(float(t[1] - t[0]), 1e-3)) if len(t) > 1 else 0
    # From the first time it has seen us on react + 1 samples in a row (a full window).
    window = react + 1
    seen = np.cumsum(sees, axis=1, dtype=np.int64)
    seen[:, window:] -= seen[:, :-window].copy()
    full = seen >= window
    after = np.logical_or.accumulate(full, axis=1)
    margin = np.where(after & behind, np.inf, margin)
    if followers_only:
        margin = np.where(behind, margin, np.inf)
    contact = [j for j, flag in enumerate(cars.contact_only) if flag]
    if contact:
        margin[contact] = np.where(across[contact] < LATERAL_CONFLICT_M, margin[contact], np.inf)
    return margin, dist, required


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
    best: tuple[float, int | None, float | None, float, float, str] = (
        math.inf,
        None,
        None,
        math.inf,
        threshold_m,
        scenarios[0][0],
    )
    table = _Cars.of(cars, vd, uncertain_ids, contact_only_ids) if cars else None
    first_conflict = math.inf
    for index, (name, ego, ego_v) in enumerate(scenarios):
        if table is None:
            break
        margin, dist, required = _margins(
            ego, ego_v, table, index == 0, threshold_m, followers_only=index > 0
        )
        bites = np.flatnonzero((margin < 0.0).any(axis=0))
        if len(bites):
            first_conflict = min(first_conflict, float(ego.times_s[int(bites[0])]))
        # Each car's worst moment, then the worst car (the first one on ties, as car by car).
        worst = np.argmin(margin, axis=1).tolist()
        for j, k in enumerate(worst):
            if margin[j, k] < best[0]:
                best = (
                    float(margin[j, k]),
                    table.ids[j],
                    float(ego.times_s[k]),
                    float(dist[j, k]),
                    float(required[j, k]),
                    name,
                )
    _, nominal, nominal_v = scenarios[0]
    sample = max(1, round(float(nominal.times_s[1] - nominal.times_s[0]) / DT_S))
    monitor_d = nominal.d_m if straddle_d_m is None else straddle_d_m
    straddle = straddle_run(monitor_d, spent_straddle_steps, sample)
    stops_at = None
    if destination_m is not None:
        stuck = (nominal_v < STOPPED_MPS) & (np.abs(nominal.d_m - destination_m) > 0.3)
        if stuck.any():
            stops_at = float(nominal.d_m[int(np.argmax(stuck))])
    return Assessment(
        best[0], best[1], best[2], best[3], best[4], best[5], straddle, stops_at, first_conflict
    )
