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
  the cars behind it.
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
TRAFFIC_MIN_CRUISE_MPS = 40.0 * MPH_TO_MPS  # slower than this, a traffic car is held up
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
STRADDLE_BANDS_M = ((3.15, 4.85), (7.15, 8.85))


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
        if (3.15 < d < 4.85) or (7.15 < d < 8.85):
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


def _car_d(car: SceneCar, rate: float, times_s: FloatArray) -> FloatArray:
    dest = lateral_destination_m(car.d_m, rate)
    moved = car.d_m + rate * times_s
    out: FloatArray = np.clip(moved, min(car.d_m, dest), max(car.d_m, dest))
    return out


def _margins(
    ego: EgoPrediction,
    ego_v: FloatArray,
    car: SceneCar,
    rate: float,
    uncertain: bool,
    threshold_m: float,
    followers_only: bool,
    contact_only: bool,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(margin, distance, required) per time for one car against one ego trajectory."""
    t = ego.times_s
    behind0 = car.gap_m < 0.0
    pos = follower_offsets_m(car.speed_mps, t, uncertain and behind0)
    v_car = follower_speeds_mps(car.speed_mps, t, uncertain and behind0)
    along = car.gap_m + pos - ego.ds_m
    across = np.abs(_car_d(car, rate, t) - ego.d_m)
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
    run = 0
    for k, flag in enumerate(sees.tolist()):
        run = run + 1 if flag else 0
        if run > react:
            margin[k:] = np.where(behind[k:], np.inf, margin[k:])
            break
    if followers_only:
        margin = np.where(behind, margin, np.inf)
    if contact_only:
        margin = np.where(across < LATERAL_CONFLICT_M, margin, np.inf)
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
) -> Assessment:
    """Margin of the ego trajectories against `cars`.

    `scenarios`: (name, ego prediction, ego speeds) with the nominal one first; every further
    one (leaders braking) is judged against the cars behind only (the ego follows the cars
    ahead in every scenario, by construction of its speed profile). Cars in
    `contact_only_ids` (those of the lane being left) count only where they could touch us.
    `destination_m`: the d the move ends at; a nominal prediction that stops (under 0.5 m/s)
    further than 0.3 m from it is refused by the straddle rule (stopped mid-move, the car
    sits astride or half out of its lane, where traffic behind cannot see it).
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
    for index, (name, ego, ego_v) in enumerate(scenarios):
        for car in cars:
            margin, dist, required = _margins(
                ego,
                ego_v,
                car,
                vd.get(car.id, 0.0),
                car.id in uncertain_ids,
                threshold_m,
                followers_only=index > 0,
                contact_only=car.id in contact_only_ids,
            )
            k = int(np.argmin(margin))
            if margin[k] < best[0]:
                best = (
                    float(margin[k]),
                    car.id,
                    float(ego.times_s[k]),
                    float(dist[k]),
                    float(required[k]),
                    name,
                )
    _, nominal, nominal_v = scenarios[0]
    sample = max(1, round(float(nominal.times_s[1] - nominal.times_s[0]) / DT_S))
    straddle = straddle_run(nominal.d_m, spent_straddle_steps, sample)
    stops_at = None
    if destination_m is not None:
        stuck = (nominal_v < STOPPED_MPS) & (np.abs(nominal.d_m - destination_m) > 0.3)
        if stuck.any():
            stops_at = float(nominal.d_m[int(np.argmax(stuck))])
    return Assessment(best[0], best[1], best[2], best[3], best[4], best[5], straddle, stops_at)
