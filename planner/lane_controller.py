"""LaneChangeController: the per-connection state machine from telemetry to a path.

One call per data telemetry frame: `on_telemetry` = `observe` (sync with what the simulator
consumed, build the scene) + ask the policy when a decision is due + `plan` (decide, then
extend the path). The training env uses the split API so that one env step is one decision.

Invariants:
- We keep exact float64 copies of every point we sent (with their s, d, speed, acceleration)
  and re-send the first unconsumed ones unchanged; consumed = len(sent) - len(previous_path).
  The simulator's rounded `previous_path` is only used to check that count.
- Every new point continues the last kept point with continuous speed and acceleration
  (jerk-limited) and a C2 lateral plan, so the simulator's monitors see a smooth path whatever
  the number of points consumed between frames.
- Simulated time advances by 0.02 s per consumed point; decisions happen every
  `decision_period_s` of it, only while the ego is settled in a lane (never mid-change).
"""

from __future__ import annotations

import logging
import math
import weakref
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from planner.actions import Action, Policy
from planner.config import PlannerConfig
from planner.lateral import LateralPlan
from planner.manoeuvre import (
    SPEED_CHANGE_MPS2,
    TRAFFIC_MIN_CRUISE_MPS,
    Assessment,
    assess,
    in_straddle_band,
)
from planner.messages import Control, Telemetry
from planner.observer import Publisher
from planner.safety import EgoPrediction, SafetyVerdict, cars_to_check, predict_ego
from planner.scene import LANE_COUNT, Scene, build_scene, lane_centre_m, lane_of
from planner.speed import curve_speed_envelope, speed_profile
from planner.track import MAP_MISMATCH_M, Track
from planner.view_snapshot import decision_snapshot, safety_snapshot

log = logging.getLogger("planner")

DT_S = 0.02
MPH_TO_MPS = 0.44704
LANE_CHANGE_PEAK_FACTOR = 10.0 / math.sqrt(3.0)  # quintic: peak d'' = 5.77 * width / T^2
MATCH_TOLERANCE_M = 0.05  # previous_path[0] vs our copy (float32 + 7 digits is ~1 mm)
MAP_CHECK_EVERY = 10
MISMATCH_FRAMES = 3  # consecutive checks off the map before MapMismatchError (glitch proof)
PREDICTION_STEP_S = 0.1  # the check's time step (the path's is 0.02 s)
RECHECK_S = 0.1  # a move under way is re-checked this often (traffic senses every 0.2 s)
LEADER_BRAKE_FACTOR = 0.8  # the "leaders brake" scenario: cars ahead at this share of speed
SWITCH_GAIN_M = 1.0  # both ways out unsafe: switch only for this much more predicted margin
SWITCH_GAIN_STEPS = 10  # (or, both collision-safe, this many fewer steps astride)
MAX_LENGTHEN_S = 0.5  # the most a plan is lengthened for its lateral acceleration
CUT_IN_MIN_LATERAL_MPS = 0.4  # a car in the next lane moving sideways faster than this
CUT_IN_LOOKAHEAD_S = 2.0  # and heading into our corridor within this time is followed
ABORT_MIN_S = 1.5  # shortest plan back across a line (a full change takes lane_change_min_s)
ARRIVED_M = 0.8  # this close to the destination centre, a move is no longer watched
CLOSE_FOLLOWER_M = 25.0  # a car this close behind, in our way, limits our braking
HARD_BRAKING_MPS2 = 2.0  # a car slowing harder than this (over the speed window) is braking
BRAKING_LEADER_M = 60.0  # a braking car this close ahead lifts that limit
FloatArray = NDArray[np.float64]

_ENVELOPES: weakref.WeakKeyDictionary[Track, dict[PlannerConfig, FloatArray]] = (
    weakref.WeakKeyDictionary()
)


def _envelope(track: Track, config: PlannerConfig) -> FloatArray:
    per_track = _ENVELOPES.setdefault(track, {})
    if config not in per_track:
        per_track[config] = curve_speed_envelope(track, config)
    return per_track[config]


@dataclass(frozen=True, slots=True)
class Decision:
    """What happened to one policy decision."""

    sim_time_s: float
    lane: int  # the lane the ego was settled in
    action_asked: Action
    action_taken: Action
    illegal: bool  # LEFT from lane 0 or RIGHT from the last lane: the car stays
    vetoed: bool  # cancelled by the safety check, the straddle rule, or too slow to change
    veto_reason: str = ""
    target_lane: int = -1


@dataclass(slots=True)
class ControllerStats:
    frames: int = 0
    decisions: int = 0
    lane_changes: int = 0  # lane changes started
    vetoes: int = 0
    illegal: int = 0
    resets: int = 0  # path restarted from telemetry (first frame, lost sync)
    aborts: int = 0  # lane changes turned back to the origin lane (a car came into the way)


@dataclass(slots=True)
class _Path:
    """Points sent and not yet consumed, with the state we planned for each."""

    x: FloatArray
    y: FloatArray
    s: FloatArray  # unwrapped s (keeps growing past max_s)
    d: FloatArray
    v: FloatArray
    a: FloatArray

    def __len__(self) -> int:
        return len(self.x)

    def tail(self, start: int, stop: int | None = None) -> _Path:
        sl = slice(start, stop)
        return _Path(self.x[sl], self.y[sl], self.s[sl], self.d[sl], self.v[sl], self.a[sl])


def _empty_path() -> _Path:
    e = np.zeros(0)
    return _Path(e, e, e, e, e, e)


@dataclass(slots=True)
class _PointState:
    x: float
    y: float
    s: float
    d: float
    v: float
    a: float


@dataclass
class LaneChangeController:
    """Controller (planner.controller.Controller) with the paper's low level.

    `policy` is asked at decision points; `safety_check` switches the rule-based constraint.
    """

    track: Track
    policy: Policy
    config: PlannerConfig = field(default_factory=PlannerConfig)
    safety_check: bool = True

    stats: ControllerStats = field(default_factory=ControllerStats, init=False)
    last_decision: Decision | None = field(default=None, init=False)
    scene: Scene | None = field(default=None, init=False)
    sim_time_s: float = field(default=0.0, init=False)
    # Live view: "decision" and "safety" snapshots, built only while somebody subscribes.
    observers: Publisher = field(default_factory=Publisher, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self._env = _envelope(self.track, self.config)
        self._kappa = np.abs(self.track.curvature(np.arange(len(self._env), dtype=np.float64)))
        self._plan_peak_curvature = 0.0
        self._sent: _Path | None = None
        self._remaining = _empty_path()
        self._car = _PointState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._plan = LateralPlan.hold(lane_centre_m(1), 0.0)
        self._lane = 1
        self._target_lane = 1
        self._lane_change_active = False
        self._last_decision_time_s: float | None = None
        self._change_end_s = 0.0  # sim time by which the active change should be done
        # Other cars' lateral speeds from their d over a short window: id -> (t, s, d) sampled.
        self._lateral_ref: dict[int, tuple[float, float, float]] = {}
        self._lateral_speed: dict[int, float] = {}
        # Other cars' speeds at the last window, and the ids whose speed is uncertain.
        self._speed_ref: dict[int, float] = {}
        self._uncertain: set[int] = set()
        self._braking: set[int] = set()  # cars slowing harder than HARD_BRAKING_MPS2
        self._straddle_steps = 0  # consecutive consumed points astride a lane line
        self._change_lanes = (1, 1)  # (origin, target) of the active change, as first asked
        self._last_check_s = -math.inf  # sim time of the last check of the move under way
        self._mismatch_frames = 0
        self._observed = False

    # ---- public state -------------------------------------------------------------------
    @property
    def lane(self) -> int:
        """The lane the ego is in (the origin lane during a change)."""
        return self._lane

    @property
    def target_lane(self) -> int:
        return self._target_lane

    @property
    def lane_change_active(self) -> bool:
        return self._lane_change_active

    @property
    def settled(self) -> bool:
        """In a lane, not changing, on the lane centre."""
        return (
            not self._lane_change_active
            and self._plan.done_at(self._car.s)
            and abs(self._car.d - lane_centre_m(self._lane)) < self.config.settle_tolerance_m
        )

    # ---- Controller protocol ------------------------------------------------------------
    def on_telemetry(self, telemetry: Telemetry) -> Control:
        scene = self.observe(telemetry)
        action = self.policy.act(scene) if self.decision_due() else None
        return self.plan(action)

    # ---- split API ----------------------------------------------------------------------
    def observe(self, telemetry: Telemetry) -> Scene:
        """Take one frame: check the map, sync with the consumed points, build the scene."""
        self._check_map(telemetry)
        self._sync(telemetry)
        self.stats.frames += 1
        if self._lane_change_active and self._plan.done_at(self._car.s):
            self._lane_change_active = False
            self._lane = self._target_lane
        self.scene = build_scene(
            telemetry,
            self.track,
            target_lane=self._target_lane,
            lane_change_active=self._lane_change_active,
            range_m=self.config.scene_range_m,
        )
        self._track_lateral_speeds(self.scene)
        if self._lane_change_active:
            self._watch_lane_change()
        self._observed = True
        return self.scene

    def decision_due(self) -> bool:
        """True when the policy should be asked now: settled and a period has passed."""
        if not self.settled:
            return False
        last = self._last_decision_time_s
        return last is None or self.sim_time_s - last >= self.config.decision_period_s - 1e-9

    def plan(self, action: Action | None) -> Control:
        """Apply a decision (None: none this frame), then answer the path to send."""
        if not self._observed:
            raise RuntimeError("plan() needs observe(telemetry) first")
        self._observed = False
        if action is not None:
            self._decide(Action(action))
        return self._extend()

    # ---- observing ----------------------------------------------------------------------
    def _check_map(self, t: Telemetry) -> None:
        # Checked on the first frame and every MAP_CHECK_EVERY frames after (it is not free).
        if self.stats.frames % MAP_CHECK_EVERY:
            return
        if self.track.mismatch_m(t.x_m, t.y_m, t.s_m, t.d_m) <= MAP_MISMATCH_M:
            self._mismatch_frames = 0
            return
        self._mismatch_frames += 1
        # The first frame of a connection is trusted at once; later, only a persistent
        # mismatch counts (the simulator glitches s, d near the start/finish line).
        if self.stats.frames == 0 or self._mismatch_frames >= MISMATCH_FRAMES:
            self.track.check_fits(t.x_m, t.y_m, t.s_m, t.d_m)

    def _sync(self, t: Telemetry) -> None:
        sent = self._sent
        n_prev = len(t.previous_path_x)
        if sent is None:
            self._reset(t)
            return
        n = len(sent)
        consumed = n - n_prev
        if not self._matches(sent, consumed, t):
            consumed = self._search_match(sent, t)
        if consumed < 0:
            log.warning("previous_path does not continue the points we sent: restarting the path")
            self._reset(t)
            return
        self.sim_time_s += consumed * DT_S
        for d in sent.d[: max(consumed, 0)].tolist():
            self._straddle_steps = self._straddle_steps + 1 if in_straddle_band(d) else 0
        if n_prev == 0:
            # Everything used: the car stops short of the last point (it is never driven to).
            car = n - 2 if n >= 2 else n - 1
            self._remaining = _empty_path()
        else:
            car = consumed - 1
            self._remaining = sent.tail(consumed)
        if car >= 0:
            self._car = _PointState(
                float(sent.x[car]),
                float(sent.y[car]),
                float(sent.s[car]),
                float(sent.d[car]),
                float(sent.v[car]),
                float(sent.a[car]),
            )

    @staticmethod
    def _matches(sent: _Path, consumed: int, t: Telemetry) -> bool:
        n_prev = len(t.previous_path_x)
        if consumed < 0 or consumed > len(sent):
            return False
        if n_prev == 0:
            return True
        return (
            abs(sent.x[consumed] - t.previous_path_x[0]) < MATCH_TOLERANCE_M
            and abs(sent.y[consumed] - t.previous_path_y[0]) < MATCH_TOLERANCE_M
        )

    @staticmethod
    def _search_match(sent: _Path, t: Telemetry) -> int:
        """Index of previous_path[0] among the sent points, or -1."""
        if not t.previous_path_x or len(sent) == 0:
            return -1
        dist = np.hypot(sent.x - t.previous_path_x[0], sent.y - t.previous_path_y[0])
        j = int(np.argmin(dist))
        if dist[j] < MATCH_TOLERANCE_M and len(sent) - j >= len(t.previous_path_x):
            return j
        return -1

    def _reset(self, t: Telemetry) -> None:
        """Start the path from the telemetry pose (first frame, or sync lost)."""
        s_arr, d_arr = self.track.to_frenet(t.x_m, t.y_m)
        s = float(s_arr[0])
        d = float(d_arr[0])
        self._car = _PointState(t.x_m, t.y_m, s, d, t.speed_mph * MPH_TO_MPS, 0.0)
        self._remaining = _empty_path()
        self._lane = lane_of(d)
        self._target_lane = self._lane
        self._lane_change_active = False
        self._straddle_steps = 1 if in_straddle_band(d) else 0
        centre = lane_centre_m(self._lane)
        if abs(d - centre) < 1e-3:
            self._plan = LateralPlan.hold(centre, s)
        else:
            self._plan = LateralPlan.between(
                s, d, 0.0, 0.0, s + self.config.recentre_distance_m, centre
            )
        self._plan_peak_curvature = self._plan.peak_curvature_per_m
        self.stats.resets += 1

    def _track_lateral_speeds(self, scene: Scene) -> None:
        """d' of every car, as its d change over at least `lateral_speed_window_s` of sim time."""
        now = self.sim_time_s
        window = self.config.lateral_speed_window_s
        refs = self._lateral_ref
        seen = set()
        for c in scene.cars:
            seen.add(c.id)
            ref = refs.get(c.id)
            if ref is None:
                refs[c.id] = (now, c.s_m, c.d_m)
                self._lateral_speed[c.id] = 0.0
                self._speed_ref[c.id] = c.speed_mps
                self._uncertain.add(c.id)  # new: its speed has no history yet
                continue
            dt = now - ref[0]
            if dt < window - 1e-9:
                continue
            accel = (c.speed_mps - self._speed_ref.get(c.id, c.speed_mps)) / dt
            if accel < -HARD_BRAKING_MPS2:
                self._braking.add(c.id)
            else:
                self._braking.discard(c.id)
            dv = abs(accel)
            if dv > SPEED_CHANGE_MPS2 or c.speed_mps < TRAFFIC_MIN_CRUISE_MPS:
                self._uncertain.add(c.id)
            else:
                self._uncertain.discard(c.id)
            self._speed_ref[c.id] = c.speed_mps
            ds = abs(self.track.wrap_gap(np.array([c.s_m - ref[1]]))[0])
            vd = (c.d_m - ref[2]) / dt
            if ds > c.speed_mps * dt + 10.0 or abs(vd) > 5.0:  # respawned elsewhere
                vd = 0.0
            self._lateral_speed[c.id] = vd
            refs[c.id] = (now, c.s_m, c.d_m)
        for gone in [i for i in refs if i not in seen]:
            del refs[gone]
            self._lateral_speed.pop(gone, None)
            self._speed_ref.pop(gone, None)
            self._uncertain.discard(gone)
            self._braking.discard(gone)

    def _assess(
        self, plan: LateralPlan, target: int, threshold_m: float, leaving: int | None = None
    ) -> Assessment:
        """The whole-manoeuvre check (planner/manoeuvre.py) of `plan` toward `target`: the cars
        in or cutting into `target` lane, and (mid-change) those of the lane being left where
        they could touch us. Without the safety check only the straddle rule is judged."""
        assert self.scene is not None
        scenarios = self._predict_scenarios(plan, target)
        cars = []
        side: set[int] = set()
        if self.safety_check:
            speeds = self._lateral_speed
            corridor = self.config.follow_corridor_m
            cars = cars_to_check(self.scene, target, corridor, speeds)
            if leaving is not None and leaving != target:
                ids = {c.id for c in cars}
                cars += [
                    c
                    for c in cars_to_check(self.scene, leaving, corridor, speeds)
                    if c.id not in ids
                ]
                side = {c.id for c in cars} - ids
        assessment = assess(
            scenarios,
            cars,
            threshold_m,
            self._lateral_speed,
            self._uncertain,
            self._straddle_steps,
            side,
            plan.d_end_m,
        )
        self.observers.publish(
            "safety",
            lambda: safety_snapshot(
                self.track,
                sim_time_s=self.sim_time_s,
                ego_s_m=self._car.s,
                target_lane=target,
                threshold_m=threshold_m,
                ego=scenarios[0][1],
                cars=cars,
                lateral_speeds=self._lateral_speed,
                verdict=_as_verdict(assessment),
            ),
        )
        return assessment

    def _watch_lane_change(self) -> None:
        """Every frame of a change (or of its abort): keep going while the move is safe;
        otherwise judge the other way out (back, or on again after an abort) by the same
        prediction and take it when it is safe, or clearly less dangerous."""
        cfg = self.config
        heading = self._target_lane
        first, second = self._change_lanes
        other = first if heading == second else second
        arrived = abs(self._car.d - lane_centre_m(heading)) < ARRIVED_M
        # In the lane now, seen by its traffic, what is left is lane keeping; otherwise the
        # move is re-checked every RECHECK_S of sim time.
        if arrived or self.sim_time_s - self._last_check_s < RECHECK_S - 1e-9:
            self._bound_change_time()
            return
        self._last_check_s = self.sim_time_s
        current = self._assess(self._plan, heading, cfg.abort_distance_m, leaving=other)
        if not current.safe:
            alt_plan = self._lane_change_plan(other, min_duration_s=ABORT_MIN_S)
            # Going on again after an abort is a fresh change: the start threshold applies.
            resume = other == second
            threshold = cfg.safety_distance_m if resume else cfg.abort_distance_m
            alt = self._assess(alt_plan, other, threshold, leaving=heading)
            if _less_dangerous(alt, current):
                self._plan = alt_plan
                self._plan_peak_curvature = alt_plan.peak_curvature_per_m
                self._target_lane = other
                self._change_end_s = self.sim_time_s + cfg.lane_change_max_s
                self.stats.aborts += 1
                log.info(
                    "lane change to lane %d aborted at t=%.2f s (d %.2f m), heading for lane "
                    "%d: %s; the way back: %s",
                    heading,
                    self.sim_time_s,
                    self._car.d,
                    other,
                    current.reason(),
                    alt.reason() or "safe",
                )
        self._bound_change_time()

    def _bound_change_time(self) -> None:
        """Keep an active change on time: braking stretches a plan in s, and a car that lingers
        across the lane line at low speed trips the straddle monitor and is invisible to the
        traffic behind it. The remaining change is re-planned over a shorter distance, never
        shorter than the lateral acceleration budget allows."""
        cfg = self.config
        anchor, keep = self._anchor()
        remaining_m = self._plan.s1_m - anchor.s
        if remaining_m <= 0.0:
            return
        d0, slope, curv = self._plan.derivatives(anchor.s)
        width = abs(self._plan.d_end_m - d0)
        quickest = math.sqrt(LANE_CHANGE_PEAK_FACTOR * width / cfg.lane_change_lateral_budget_mps2)
        time_left = max(self._change_end_s - (self.sim_time_s + keep * DT_S), quickest, 0.3)
        v = max(anchor.v, 0.5)
        if remaining_m <= 1.2 * v * time_left:
            return
        # Never shorter than the budget allows at the fastest the car may reach meanwhile.
        v_peak = min(max(cfg.cruise_speed_mps, v), v + cfg.max_accel_mps2 * time_left)
        length = min(remaining_m, max(v * time_left, v_peak * quickest, 1.0))
        self._plan = LateralPlan.between(
            anchor.s, d0, slope, curv, anchor.s + length, self._plan.d_end_m
        )
        self._plan_peak_curvature = self._plan.peak_curvature_per_m

    # ---- deciding -----------------------------------------------------------------------
    def _anchor(self) -> tuple[_PointState, int]:
        """The last point kept from the previous path (the car itself if none) and how many."""
        keep = min(len(self._remaining), self.config.keep_points)
        if keep == 0:
            return self._car, 0
        r = self._remaining
        i = keep - 1
        return (
            _PointState(
                float(r.x[i]),
                float(r.y[i]),
                float(r.s[i]),
                float(r.d[i]),
                float(r.v[i]),
                float(r.a[i]),
            ),
            keep,
        )

    def _decide(self, asked: Action) -> None:
        cfg = self.config
        self.stats.decisions += 1
        self._last_decision_time_s = self.sim_time_s
        lane = self._lane
        step = {Action.KEEP: 0, Action.LEFT: -1, Action.RIGHT: 1}[asked]
        target = lane + step
        illegal = not 0 <= target < LANE_COUNT
        vetoed = False
        reason = ""
        taken = Action.KEEP
        if illegal:
            self.stats.illegal += 1
            reason = f"no lane to the {'left' if step < 0 else 'right'} of lane {lane}"
        elif step != 0 and not self.settled:
            reason = "lane change in progress"
        elif step != 0:
            candidate = self._lane_change_plan(target)
            if self._car.v < cfg.lane_change_min_speed_mps:
                vetoed = True
                reason = f"speed {self._car.v:.1f} m/s below {cfg.lane_change_min_speed_mps} m/s"
            elif self.scene is not None:
                verdict = self._assess(candidate, target, cfg.safety_distance_m)
                if not verdict.safe:
                    vetoed = True
                    reason = verdict.reason()
            if vetoed:
                self.stats.vetoes += 1
                # Debug only: the serve command's ops log already writes one line per decision.
                log.debug(
                    "lane change %s vetoed at t=%.2f s: %s", asked.name, self.sim_time_s, reason
                )
            else:
                taken = asked
                self._plan = candidate
                self._plan_peak_curvature = candidate.peak_curvature_per_m
                self._target_lane = target
                self._change_lanes = (lane, target)
                self._last_check_s = self.sim_time_s
                self._lane_change_active = True
                v_start = max(self._car.v, cfg.lane_change_min_speed_mps)
                self._change_end_s = (
                    self.sim_time_s + candidate.length_m / v_start + cfg.lane_change_slack_s
                )
                self.stats.lane_changes += 1
        self.last_decision = Decision(
            sim_time_s=self.sim_time_s,
            lane=lane,
            action_asked=asked,
            action_taken=taken,
            illegal=illegal,
            vetoed=vetoed,
            veto_reason=reason,
            target_lane=target if taken != Action.KEEP else lane,
        )
        decision = self.last_decision
        self.observers.publish("decision", lambda: decision_snapshot(decision))

    def _predict_scenarios(
        self, plan: LateralPlan, target: int
    ) -> list[tuple[str, EgoPrediction, FloatArray]]:
        """The ego's predicted trajectories along `plan`: driven with the speed the controller
        would plan behind the cars ahead in both lanes, as they go now and as they brake."""
        cfg = self.config
        n = max(1, round(cfg.safety_horizon_s / PREDICTION_STEP_S))
        car = self._car
        saved = self._target_lane
        self._target_lane = target  # leaders in both lanes, as during the change
        leaders = self._leaders(car.s, 0.0)
        self._target_lane = saved
        env_idx = int(math.fmod(car.s, self.track.max_s)) % len(self._env)
        v_cap = min(cfg.cruise_speed_mps, float(self._env[env_idx]))
        times = np.arange(n + 1, dtype=np.float64) * PREDICTION_STEP_S
        close = self._close_follower()
        out = []
        braking = [(gap, v * LEADER_BRAKE_FACTOR) for gap, v in leaders]
        for name, ahead in (("nominal", leaders), ("leaders brake", braking)):
            v, _, dist = speed_profile(
                car.v, car.a, n, ahead, v_cap, cfg, close_follower=close, step_s=PREDICTION_STEP_S
            )
            ds = np.concatenate([[0.0], dist])
            speeds = np.concatenate([[car.v], v])
            out.append((name, predict_ego(plan, car.s, times, ds), speeds))
            if not leaders:
                break  # nobody ahead to brake
        return out

    def _close_follower(self) -> bool:
        """A car close behind, laterally in our way (it would hit us if we braked hard), and
        no car ahead in our way braking hard: the limit on our braking assumes leaders hold
        their speed, and a leader braking at a simulator car's 10 m/s^2 (PROTOCOL.md §8's
        unit bug) must be answered at once (a dense lap hit one with the limit on)."""
        if self.scene is None:
            return False
        limit = self.config.follow_corridor_m
        cars = self.scene.cars
        if any(
            0.0 < c.gap_m < BRAKING_LEADER_M
            and c.id in self._braking
            and abs(c.d_m - self._car.d) < limit
            for c in cars
        ):
            return False
        return any(
            -CLOSE_FOLLOWER_M < c.gap_m < 0.0 and abs(c.d_m - self._car.d) < limit for c in cars
        )

    def _lane_change_plan(self, target: int, min_duration_s: float | None = None) -> LateralPlan:
        """Quintic from the anchor to the target centre, long enough for the lateral budget."""
        cfg = self.config
        anchor, _ = self._anchor()
        # The plan is in s, so its lateral acceleration grows with v^2: size it for the fastest
        # the car may go during the change (it may be accelerating), not only today's speed.
        # A way back (min_duration_s given) is sized for today's speed: a long plan at low
        # speed would carry the car further across the line before it turns.
        floor_v = cfg.lane_change_min_speed_mps if min_duration_s is None else 3.0
        v = min(
            max(cfg.cruise_speed_mps, anchor.v),
            max(anchor.v, floor_v) + cfg.max_accel_mps2 * cfg.lane_change_min_s,
        )
        if min_duration_s is not None:
            v = min(v, max(anchor.v, floor_v) + 0.5 * cfg.max_accel_mps2 * min_duration_s)
        # Worst road curvature over the longest change, at this speed.
        s_probe = anchor.s + np.linspace(0.0, v * cfg.lane_change_max_s, 24)
        a_road = float(np.abs(self.track.curvature(s_probe)).max()) * v * v * 1.1
        budget = max(cfg.lane_change_lateral_budget_mps2 - a_road, 0.8)
        # A way back may use the whole monitor budget less the rounding noise (not comfort).
        ceiling = budget
        if min_duration_s is not None:
            ceiling = max(cfg.accel_budget_mps2 - cfg.accel_noise_mps2 - a_road, budget)
        width = abs(lane_centre_m(target) - anchor.d)
        duration = math.sqrt(LANE_CHANGE_PEAK_FACTOR * width / budget)
        shortest = cfg.lane_change_min_s if min_duration_s is None else min_duration_s
        duration = min(cfg.lane_change_max_s, max(shortest, duration))
        d0, slope, curv = self._plan.derivatives(anchor.s)
        plan = LateralPlan.between(
            anchor.s, d0, slope, curv, anchor.s + v * duration, lane_centre_m(target)
        )
        # The duration above ignores the lateral speed the car already has: turning back
        # mid-change needs more room. Lengthen until the plan's own peak fits the budget.
        # Not much longer, though: a long plan carries the car further the wrong way first.
        longest = min(cfg.lane_change_max_s, shortest + MAX_LENGTHEN_S)
        while plan.peak_curvature_per_m * v * v > ceiling and duration < longest:
            duration = min(longest, duration + 0.25)
            plan = LateralPlan.between(
                anchor.s, d0, slope, curv, anchor.s + v * duration, lane_centre_m(target)
            )
        return plan

    # ---- planning -----------------------------------------------------------------------
    def _road_curvature_ahead(self, s: float, v: float) -> float:
        """Worst |curvature| of the road over the next second (from a 1 m table)."""
        n = len(self._kappa)
        i = int(math.fmod(s, self.track.max_s)) % n
        span = int(v) + 2
        if i + span <= n:
            return float(self._kappa[i : i + span].max())
        return float(max(self._kappa[i:].max(), self._kappa[: i + span - n].max()))

    def _leaders(self, anchor_s: float, t_anchor_s: float) -> list[tuple[float, float]]:
        """(gap from the anchor, speed) of the cars in our corridor ahead, nearest first."""
        scene = self.scene
        if scene is None:
            return []
        cfg = self.config
        centres = {lane_centre_m(self._lane), lane_centre_m(self._target_lane)}
        ahead = self._car.s - anchor_s  # <= 0: the anchor is ahead of the car
        out = []
        for c in scene.cars:
            if c.gap_m <= 0.0:
                continue
            near_us = abs(c.d_m - self._car.d) < cfg.follow_corridor_m
            if (
                not near_us
                and min(abs(c.d_m - x) for x in centres) >= cfg.follow_corridor_m
                and not self._cutting_in(c.id, c.d_m)
            ):
                continue
            out.append((c.gap_m + c.speed_mps * t_anchor_s + ahead, c.speed_mps))
        out.sort()
        return out[:3]

    def _cutting_in(self, car_id: int, d_m: float) -> bool:
        """A car moving sideways toward our corridor (a cut-in from the next lane): follow it
        from the moment its lateral speed shows, not once it is already in our way (a car
        merging a few metres ahead is too close to stop for by then)."""
        vd = self._lateral_speed.get(car_id, 0.0)
        if abs(vd) < CUT_IN_MIN_LATERAL_MPS:
            return False
        d_pred = d_m + vd * CUT_IN_LOOKAHEAD_S
        return abs(d_pred - self._car.d) < self.config.follow_corridor_m

    def _extend(self) -> Control:
        cfg = self.config
        anchor, keep = self._anchor()
        kept = self._remaining.tail(0, keep)
        n_new = cfg.horizon_points - keep
        env_idx = int(math.fmod(anchor.s, self.track.max_s)) % len(self._env)
        v_cap = min(cfg.cruise_speed_mps, float(self._env[env_idx]))
        leaders = self._leaders(anchor.s, keep * DT_S)
        kappa = self._road_curvature_ahead(anchor.s, anchor.v)
        if not self._plan.done_at(anchor.s):
            kappa += self._plan_peak_curvature
            # The plan is in s: its lateral acceleration grows with v^2. A change sized for a
            # low speed (a way back at 2 m/s) must not be driven faster than its budget allows
            # while the car speeds up (hypothesis: 11.4 m/s^2 on a way back at 7 m/s).
            if self._plan_peak_curvature > 0.0:
                lateral_room = cfg.accel_budget_mps2 - cfg.accel_noise_mps2
                v_cap = min(v_cap, math.sqrt(lateral_room / self._plan_peak_curvature))
        close = self._close_follower()
        v, a, dist = speed_profile(anchor.v, anchor.a, n_new, leaders, v_cap, cfg, kappa, close)
        # Geometry: a fine grid along the lateral plan, then points at the planned distances.
        span = float(dist[-1]) * 1.15 + 1.0
        s_grid = anchor.s + np.linspace(0.0, span, max(8, int(span / 0.5) + 2))
        xg, yg = self.track.to_xy(s_grid, self._plan.d(s_grid))
        xg[0] = anchor.x
        yg[0] = anchor.y
        cum = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(xg), np.diff(yg)))])
        s_new = np.interp(dist, cum, s_grid)
        d_new = self._plan.d(s_new)
        x_new, y_new = self.track.to_xy(s_new, d_new)
        self._sent = _Path(
            np.concatenate([kept.x, x_new]),
            np.concatenate([kept.y, y_new]),
            np.concatenate([kept.s, s_new]),
            np.concatenate([kept.d, d_new]),
            np.concatenate([kept.v, v]),
            np.concatenate([kept.a, a]),
        )
        return Control(tuple(self._sent.x.tolist()), tuple(self._sent.y.tolist()))


def _less_dangerous(alt: Assessment, current: Assessment) -> bool:
    """Take the other way out when it is safe, or clearly less dangerous: first by the
    predicted collision margin, then (both collision-safe) by the time astride."""
    if alt.safe:
        return True
    if not current.collision_safe or not alt.collision_safe:
        return alt.margin_m > current.margin_m + SWITCH_GAIN_M
    return alt.straddle_steps < current.straddle_steps - SWITCH_GAIN_STEPS


def _as_verdict(assessment: Assessment) -> SafetyVerdict:
    """The live view's form of a whole-manoeuvre assessment (planner/view_snapshot.py)."""
    return SafetyVerdict(
        safe=assessment.safe,
        min_distance_m=assessment.distance_m,
        car_id=assessment.car_id,
        at_time_s=assessment.at_time_s,
        reason="" if assessment.safe else assessment.reason(),
    )
