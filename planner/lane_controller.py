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

The jobs around the state machine live beside it: planner/sent_path.py (the points sent, sync),
planner/traffic_history.py (other cars' lateral speeds and speed uncertainty),
planner/lane_change_plan.py (the lateral plans of a change), planner/trajectory.py (where the
new points fall), planner/map_tables.py (per-map tables), planner/records.py (Decision, stats),
planner/following.py (the leaders followed and the path's limits), planner/ego_prediction.py
(the check's predictions of the ego, and the room-to-stop start rule of planner/stop_room.py),
planner/cut_ins.py (far-lane cars that may start cutting in).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass, field

from planner.actions import Action, Policy
from planner.config import PlannerConfig
from planner.cut_ins import potential_cut_ins
from planner.ego_prediction import (
    predict_scenarios,
    stop_risk,
    with_stop_risk,
)
from planner.extend_kernel import extend_block, extend_constants
from planner.following import close_follower, leaders_ahead, path_limits
from planner.lane_change_plan import (
    flight_trips_monitor,
    shortened_change,
    take_other_way,
    would_flee,
)
from planner.lane_change_plan import lane_change_plan as _plan_change
from planner.lateral import LateralPlan
from planner.manoeuvre import Assessment, assess, in_straddle_band
from planner.map_tables import map_tables
from planner.messages import Control, Telemetry
from planner.observer import Publisher
from planner.records import ControllerStats, Decision
from planner.safety import SafetyVerdict, cars_to_check
from planner.scene import LANE_COUNT, Scene, build_scene, lane_centre_m, lane_of
from planner.sent_path import MATCH_TOLERANCE_M, PointState, SentPath, matches, search_match
from planner.track import MAP_MISMATCH_M, Track
from planner.traffic_history import TrafficHistory
from planner.view_snapshot import decision_snapshot, safety_snapshot

__all__ = ["ControllerStats", "Decision", "LaneChangeController"]

log = logging.getLogger("planner")

DT_S = 0.02
MPH_TO_MPS = 0.44704
MAP_CHECK_EVERY = 10
MISMATCH_FRAMES = 3  # consecutive checks off the map before MapMismatchError (glitch proof)
RECHECK_S = 0.1  # a move under way is re-checked this often (traffic senses every 0.2 s)
ABORT_MIN_S = 1.5  # shortest plan back across a line (a full change takes lane_change_min_s)
ARRIVED_M = 0.8  # this close to the destination centre, a move is no longer watched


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
        self._tables = map_tables(self.track, self.config)
        # The config's numbers as the path's kernel takes them (planner/extend_kernel.py).
        self._extend_numbers = extend_constants(self.config)
        self._sent: SentPath | None = None
        self._remaining = SentPath.empty()
        self._car = PointState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._plan = LateralPlan.hold(lane_centre_m(1), 0.0)
        self._lane = 1
        self._target_lane = 1
        self._lane_change_active = False
        self._last_decision_time_s: float | None = None
        self._change_end_s = 0.0  # sim time by which the active change should be done
        # Other cars' lateral speeds, the ids whose speed is uncertain and those braking hard
        # (updated in place).
        self._traffic = TrafficHistory()
        self._lateral_speed = self._traffic.lateral_speed
        self._uncertain = self._traffic.uncertain
        self._braking = self._traffic.braking
        self._straddle_steps = 0  # consecutive consumed points astride a lane line
        self._change_lanes = (1, 1)  # (origin, target) of the active change, as first asked
        self._turns = 0  # times the active change has turned round (aborts, then resumes)
        self._last_check_s = -math.inf  # sim time of the last check of the move under way
        self._mismatch_frames = 0
        self._observed = False
        self._driven_since_plan = 0  # points consumed since the last plan (replan_points)
        self._held: Telemetry | None = None  # this frame's telemetry, when it is held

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
        """Take one frame: check the map, sync with the consumed points, build the scene. A
        frame too soon after the last plan (PlannerConfig.replan_points) is held: the scene
        stays the last one, no decision is due, and `plan` answers the points left."""
        self._check_map(telemetry)
        self._sync(telemetry)
        self.stats.frames += 1
        if self.scene is not None and self._may_hold(self._driven_since_plan, len(self._remaining)):
            self._held = telemetry
            self._observed = True
            return self.scene
        return self._observe_scene(telemetry)

    def answer_held_frame(self, n_prev: int, first_x_m: float, first_y_m: float) -> Control | None:
        """`on_telemetry` for a frame that is held, from the only numbers such a frame reads:
        previous_path's length and first point, as the telemetry gives them. None, with
        nothing changed, unless the frame is held for sure (and the map check is not due):
        then the caller passes the whole frame to `on_telemetry`. So an in-process lap skips
        building the telemetry on two frames in three at 1 tick a frame (agent/rollout.py)."""
        sent = self._sent
        if sent is None or self.scene is None or not self.stats.frames % MAP_CHECK_EVERY:
            return None
        n_sent = len(sent)
        consumed = n_sent - n_prev
        # `_sync`'s usual frame, then `_may_hold` as it will stand after that sync.
        if not (
            0 < consumed < n_sent
            and self._may_hold(self._driven_since_plan + consumed, n_prev)
            and self._sync_driven(sent, consumed, first_x_m, first_y_m)
        ):
            return None
        self.stats.frames += 1
        return self._answer_held()

    def _may_hold(self, driven_since_plan: int, points_left: int) -> bool:
        """Whether a synced frame with these counts is held (PlannerConfig.replan_points)."""
        # Never during a change: a move under way is re-judged, and braked for, every frame
        # (random sweep lap 10500074, dense, 1 tick a frame, held mid-way back: it braked too
        # late for a car that braked fully ahead in the lane it returned to).
        config = self.config
        return (
            config.replan_points > 1
            and not self._lane_change_active
            and driven_since_plan < config.replan_points
            and points_left > config.keep_points
        )

    def _observe_scene(self, telemetry: Telemetry) -> Scene:
        self._held = None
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
        self._traffic.update(
            self.scene, self.sim_time_s, self.config.lateral_speed_window_s, self.track
        )
        if self._lane_change_active:
            self._watch_lane_change()
        self._observed = True
        return self.scene

    def decision_due(self) -> bool:
        """True when the policy should be asked now: settled and a period has passed."""
        if self._held is not None or not self.settled:
            return False
        last = self._last_decision_time_s
        return last is None or self.sim_time_s - last >= self.config.decision_period_s - 1e-9

    def plan(self, action: Action | None) -> Control:
        """Apply a decision (None: none this frame), then answer the path to send."""
        if not self._observed:
            raise RuntimeError("plan() needs observe(telemetry) first")
        self._observed = False
        held = self._held
        if held is not None:
            if action is None:
                return self._answer_held()
            self._observe_scene(held)  # a caller that decides anyway gets a fresh scene
        if action is not None:
            self._decide(Action(action))
        return self._extend()

    def _answer_held(self) -> Control:
        """The points left, unchanged: what the simulator would drive without an answer."""
        self._held = None
        self.stats.held_frames += 1
        self._sent = left = self._remaining
        if left.xy is not None:  # the sent control's tuples, sliced (planner/sent_path.py)
            return Control(*left.xy)
        next_x, next_y = left.block[:2].tolist()
        return Control(tuple(next_x), tuple(next_y))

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
        n = sent.block.shape[1]
        consumed = n - n_prev
        if 0 < consumed < n and self._sync_driven(
            sent, consumed, t.previous_path_x[0], t.previous_path_y[0]
        ):
            return
        if not matches(sent, consumed, t):
            consumed = search_match(sent, t)
        if consumed < 0:
            log.warning("previous_path does not continue the points we sent: restarting the path")
            self._reset(t)
            return
        self.sim_time_s += consumed * DT_S
        self._driven_since_plan += consumed
        # Counted in the d the simulator's lane monitor measures (planner/monitor_frenet.py).
        monitor_d = self._tables.monitor_d
        used = max(consumed, 0)
        s_used, d_used = sent.block[2:4, :used].tolist()  # rows s and d, in one call
        for s, d in zip(s_used, d_used, strict=True):
            inside = in_straddle_band(monitor_d(s, d))
            self._straddle_steps = self._straddle_steps + 1 if inside else 0
        if n_prev == 0:
            # Everything used: the car stops short of the last point (it is never driven to).
            car = n - 2 if n >= 2 else n - 1
            self._remaining = SentPath.empty()
        else:
            car = consumed - 1
            self._remaining = sent.tail(consumed)
        if car >= 0:
            self._car = sent.point(car)

    def _sync_driven(
        self, sent: SentPath, consumed: int, first_x_m: float, first_y_m: float
    ) -> bool:
        """`_sync`'s usual frame, 0 < consumed < len(sent), with one list of the points
        concerned (the consumed ones, the first unconsumed one that previous_path must start
        with, at first_x_m, first_y_m): False, with nothing changed, when previous_path does
        not start there (planner/sent_path.py `matches`; `_sync` then searches)."""
        points = sent.block[:, : consumed + 1].T.tolist()
        x, y = points[consumed][:2]
        if not (abs(x - first_x_m) < MATCH_TOLERANCE_M and abs(y - first_y_m) < MATCH_TOLERANCE_M):
            return False
        self.sim_time_s += consumed * DT_S
        self._driven_since_plan += consumed
        # Counted in the d the simulator's lane monitor measures (planner/monitor_frenet.py).
        monitor_d = self._tables.monitor_d
        steps = self._straddle_steps
        for point in points[:consumed]:
            steps = steps + 1 if in_straddle_band(monitor_d(point[2], point[3])) else 0
        self._straddle_steps = steps
        self._remaining = sent.tail(consumed)
        self._car = PointState(*points[consumed - 1])
        return True

    def _reset(self, t: Telemetry) -> None:
        """Start the path from the telemetry pose (first frame, or sync lost)."""
        s_arr, d_arr = self.track.to_frenet(t.x_m, t.y_m)
        s = float(s_arr[0])
        d = float(d_arr[0])
        # Floats, whatever the JSON numbers were: the path kernels take one signature.
        speed = float(t.speed_mph) * MPH_TO_MPS
        self._car = PointState(float(t.x_m), float(t.y_m), s, d, speed, 0.0)
        self._remaining = SentPath.empty()
        self._lane = lane_of(d)
        self._target_lane = self._lane
        self._lane_change_active = False
        self._straddle_steps = 1 if in_straddle_band(t.d_m) else 0  # the simulator's own d
        centre = lane_centre_m(self._lane)
        if abs(d - centre) < 1e-3:
            self._plan = LateralPlan.hold(centre, s)
        else:
            self._plan = LateralPlan.between(
                s, d, 0.0, 0.0, s + self.config.recentre_distance_m, centre
            )
        self.stats.resets += 1

    def _assess(
        self, plan: LateralPlan, target: int, threshold_m: float, leaving: int | None = None
    ) -> Assessment:
        """The whole-manoeuvre check (planner/manoeuvre.py) of `plan` toward `target`: the cars
        in or cutting into `target` lane, and (mid-change) those of the lane being left where
        they could touch us. Without the safety check only the straddle rule is judged."""
        assert self.scene is not None
        leaders, kappa, v_cap, close = self._ego_limits(plan, target)
        scenarios = predict_scenarios(plan, self._car, leaders, kappa, v_cap, close, self.config)
        cars = []
        side: set[int] = set()
        speeds: dict[int, float] = self._lateral_speed
        starts: dict[int, float] = {}
        if self.safety_check:
            # Cars that may start cutting in before they see us count as cutting in already.
            starts = potential_cut_ins(self.scene, target, self._car.d, speeds)
            if starts:
                speeds = {**speeds, **starts}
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
        nominal = scenarios[0][1]
        assessment = assess(
            scenarios,
            cars,
            threshold_m,
            speeds,
            self._uncertain,
            self._straddle_steps,
            side,
            plan.d_end_m,
            self._tables.monitor_d_many(self._car.s + nominal.ds_m, nominal.d_m),
        )
        if self.safety_check:
            # The move's room to stop behind a car ahead that may brake fully: at the start,
            # and for every way out (a way back into a lane behind such a car too).
            lanes = [target] if leaving is None or leaving == target else [target, leaving]
            risk = stop_risk(
                plan,
                lanes,
                self.scene,
                self._car,
                leaders,
                kappa,
                v_cap,
                close,
                self._braking,
                self._lateral_speed,
                self.config,
                # The same cars as above when no car was taken to start cutting in.
                None if starts else cars,
            )
            assessment = with_stop_risk(assessment, risk)
        if assessment.car_id in starts and not assessment.collision_safe:
            # Say why a car that is not moving sideways was predicted to: it may cut in.
            named = f"{assessment.scenario}, may cut in"
            assessment = dataclasses.replace(assessment, scenario=named)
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
                lateral_speeds=speeds,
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
            into_own_lane = lane_of(self._car.d) == other
            if take_other_way(alt, current, self._turns, into_own_lane):
                self._turns += 1
                self._plan = alt_plan
                self._target_lane = other
                self._change_end_s = self.sim_time_s + cfg.lane_change_max_s
                self.stats.aborts += 1
                log.info(
                    "lane change to lane %d aborted at t=%.2f s (d %.2f m), heading for lane "
                    "%d: %s; the way back: %s (first conflicts t+%.2f s / t+%.2f s)",
                    heading,
                    self.sim_time_s,
                    self._car.d,
                    other,
                    current.reason(),
                    alt.reason() or "safe",
                    current.first_conflict_s,
                    alt.first_conflict_s,
                )
            elif would_flee(alt, current, self._turns, into_own_lane) and flight_trips_monitor(
                alt, current
            ):
                self.stats.flights_refused += 1
                log.info(
                    "lane change to lane %d at t=%.2f s (d %.2f m) goes on: %s (first conflict "
                    "t+%.2f s); fleeing to lane %d would trip the straddle monitor: %s",
                    heading,
                    self.sim_time_s,
                    self._car.d,
                    current.reason(),
                    current.first_conflict_s,
                    other,
                    alt.reason(),
                )
        self._bound_change_time()

    def _bound_change_time(self) -> None:
        """Keep an active change on time (planner/lane_change_plan.py `shortened_change`)."""
        anchor, keep = self._anchor()
        plan = shortened_change(
            self.config, anchor, keep, self._plan, self._change_end_s, self.sim_time_s
        )
        if plan is not None:
            self._plan = plan

    # ---- deciding -----------------------------------------------------------------------
    def _anchor(self) -> tuple[PointState, int]:
        """The last point kept from the previous path (the car itself if none) and how many."""
        block = self._remaining.block
        keep = min(block.shape[1], self.config.keep_points)
        if keep == 0:
            return self._car, 0
        return PointState(*block[:, keep - 1].tolist()), keep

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
            candidate: LateralPlan | None = None  # planned only when it may be taken
            if self._car.v < cfg.lane_change_min_speed_mps:
                vetoed = True
                reason = f"speed {self._car.v:.1f} m/s below {cfg.lane_change_min_speed_mps} m/s"
            else:
                candidate = self._lane_change_plan(target)
                if self.scene is not None:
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
                assert candidate is not None
                taken = asked
                self._plan = candidate
                self._target_lane = target
                self._change_lanes = (lane, target)
                self._turns = 0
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

    def _ego_limits(
        self, plan: LateralPlan, target: int
    ) -> tuple[list[tuple[float, float]], float, float, bool]:
        """What the speed controller would drive `plan` toward `target` under, from the car
        now: the leaders in both lanes, the path's curvature and speed cap, a close follower.
        The check's predictions share them (computed once per assessment)."""
        car = self._car
        leaders = []
        if self.scene is not None:
            centres = {lane_centre_m(self._lane), lane_centre_m(target)}
            leaders = leaders_ahead(
                self.scene,
                car,
                centres,
                self._braking,
                self._lateral_speed,
                self.config,
                car.s,
                0.0,
            )
        kappa, v_cap = self._path_limits(plan, car)
        return leaders, kappa, v_cap, self._close_follower()

    def _close_follower(self) -> bool:
        """A close follower limits our braking (planner/following.py `close_follower`)."""
        return close_follower(self.scene, self._car.d, self._braking, self.config)

    def _lane_change_plan(self, target: int, min_duration_s: float | None = None) -> LateralPlan:
        """Quintic from the anchor to the target centre (planner/lane_change_plan.py)."""
        anchor, _ = self._anchor()
        return _plan_change(self.track, self.config, anchor, self._plan, target, min_duration_s)

    # ---- planning -----------------------------------------------------------------------
    def _leaders(self, anchor_s: float, t_anchor_s: float) -> list[tuple[float, float]]:
        """(gap from the anchor, speed) of the cars in our corridor ahead, nearest first
        (planner/following.py `leaders_ahead`)."""
        if self.scene is None:
            return []
        centres = {lane_centre_m(self._lane), lane_centre_m(self._target_lane)}
        return leaders_ahead(
            self.scene,
            self._car,
            centres,
            self._braking,
            self._lateral_speed,
            self.config,
            anchor_s,
            t_anchor_s,
        )

    def _path_limits(self, plan: LateralPlan, at: PointState) -> tuple[float, float]:
        """(worst curvature ahead, speed cap) for driving `plan` from `at`."""
        return path_limits(self._tables, plan, at, self.config)

    def _extend(self) -> Control:
        cfg = self.config
        anchor, keep = self._anchor()
        n_new = cfg.horizon_points - keep
        leaders = self._leaders(anchor.s, keep * DT_S)
        kappa, v_cap = self._path_limits(self._plan, anchor)
        close = self._close_follower()
        # Kept points unchanged, then the new ones: one (6, n) block (planner/sent_path.py),
        # speed profile and placement in one compiled call (planner/extend_kernel.py).
        kept = self._remaining.block[:, :keep]
        block = extend_block(
            self.track,
            self._plan,
            anchor,
            kept,
            n_new,
            leaders,
            v_cap,
            kappa,
            close,
            self._extend_numbers,
        )
        self._driven_since_plan = 0
        next_x, next_y = block[:2].tolist()
        control = Control(tuple(next_x), tuple(next_y))
        self._sent = SentPath(block, (control.next_x, control.next_y))
        return control


def _as_verdict(assessment: Assessment) -> SafetyVerdict:
    """The live view's form of a whole-manoeuvre assessment (planner/view_snapshot.py)."""
    return SafetyVerdict(
        safe=assessment.safe,
        min_distance_m=assessment.distance_m,
        car_id=assessment.car_id,
        at_time_s=assessment.at_time_s,
        reason="" if assessment.safe else assessment.reason(),
    )
