"""Same-direction traffic (PROTOCOL.md §8) as a vectorised numpy state.

Model: each car drives the straight chord between two lane-shifted waypoints (wp + n*lat), as
the simulator's waypoint-seeking cars do (they cut chords, so d deviates a little on curves).
Per tick: first-order speed tracking with the simulator's throttle/brake gains, capped at
MaxSpeed, plus Unity drag. Every SENSE_TICKS ticks: the forward "raycast" to the nearest body
ahead (traffic or ego) with the unit bug (leader's m/s taken as the desired MPH), and the
blocked-car lane-change rule. Spawn/respawn cadence and placement as §8, seeded by an explicit
numpy Generator.

Physical under any load (issue 9; mock_sim.traffic_safety, checked by traffic_invariants):
every car also keeps a braking rule against every body ahead sharing its lane band (it can
always stop behind each of them), so boxes never overlap and a queue's head, having no leader,
drives off. Departures from PROTOCOL.md §8, each only where the invariants need it: the block
acceleration is capped by the rule (the follower law, unit bug included, still decides
whenever it is stricter); a spawn spot is refused when the new car could not stop behind a
body ahead, the ego included (§8 checks only 6 m to other cars), or a car behind could not
stop for it, the ego included as its controller brakes (after a reaction time, at 6 m/s²:
traffic_safety.ego_can_stop_behind); a lane change is refused on the same grounds, on top of
§8's clear test (20 m to the ego in both profiles, as §8; dense narrows only the gap to other
cars); and a car changing lanes holds both lanes until it has settled.

Invariant: arrays have one entry per reported car (ids 0..n-1); the hot path (`step`) has no
per-car Python loop (a block's end moves the few cars that reach a waypoint or drift across
lanes one by one); parked cars (never spawned) keep fixed off-road positions. Wherever few
cars make numpy's per-call cost dominate, a plain-float form does the same arithmetic in the
same order (the same bits: tests/mock_sim/test_traffic_state.py runs both forms).

The state and its per-tick plan live in mock_sim.traffic_state, spawning in
mock_sim.traffic_spawn, lane changes in mock_sim.traffic_lanes, the profiles in
mock_sim.traffic_config; this module senses (raycast, braking caps) and is the public face:
Traffic, TrafficConfig, TRAFFIC_PROFILES and traffic_config are imported from here.
"""

from __future__ import annotations

import math

import numpy as np

from mock_sim import raycast
from mock_sim import traffic_safety as safety
from mock_sim.sense_kernel import SENSED, sense_kernel
from mock_sim.traffic_config import (
    ACCEL_FULL_MPS2,
    BRAKE_FULL_MPS2,
    DRAG_PER_S,
    DT_S,
    EGO_HALF_WIDTH_M,
    FLOAT_SEARCH_CARS,
    HALF_LENGTH_M,
    HALF_WIDTH_M,
    LANE_CHANGE_RATE_MPS,
    MPS_TO_MPH,
    PARKED_LENGTH_M,
    RAY_LENGTH_M,
    SENSE_TICKS,
    SENSOR_AHEAD_M,
    SLACK_M,
    SMALL_BRAKE_PAIRS,
    SORTED_SEARCH_CARS,
    TRAFFIC_PROFILES,
    TrafficConfig,
    parking_positions,
    traffic_config,
)
from mock_sim.traffic_lanes import TrafficLanes
from mock_sim.traffic_state import append1 as _append1
from mock_sim.traffic_state import lane_index

__all__ = [
    "ACCEL_FULL_MPS2",
    "BRAKE_FULL_MPS2",
    "DRAG_PER_S",
    "DT_S",
    "EGO_HALF_WIDTH_M",
    "HALF_LENGTH_M",
    "HALF_WIDTH_M",
    "LANE_CHANGE_RATE_MPS",
    "MPS_TO_MPH",
    "PARKED_LENGTH_M",
    "RAY_LENGTH_M",
    "SENSE_TICKS",
    "SENSOR_AHEAD_M",
    "SLACK_M",
    "SORTED_SEARCH_CARS",
    "TRAFFIC_PROFILES",
    "Traffic",
    "TrafficConfig",
    "lane_index",
    "parking_positions",
    "traffic_config",
]


class Traffic(TrafficLanes):
    """The traffic state; `step` advances one tick, `sense` refreshes decisions."""

    # -- sensing ----------------------------------------------------------------------------

    def sense(
        self, tick: int, ego_x: float, ego_y: float, ego_v: float, ego_s: float, ego_d: float
    ) -> None:
        """Forward raycast to the nearest body ahead, desired speeds and lane-change decisions."""
        act = self.active.nonzero()[0]
        na = act.size
        if na == 0:
            return
        if not self.plan_len and self._sense_compiled(tick, act, ego_x, ego_y, ego_v, ego_s, ego_d):
            return
        cfg = self.config
        # With every car active (the usual case) plain rows replace the fancy-indexed copies.
        every = na == self.n
        xy = self._xy if every else self._xy[:, act]
        u = self._u if every else self._u[:, act]
        # Bodies: active cars plus the ego (last column), x and y stacked.
        body = np.empty((2, na + 1))
        body[:, :na] = xy
        body[0, na] = ego_x
        body[1, na] = ego_y
        bv = np.empty(na + 1)
        bv[:na] = self.v if every else self.v[act]
        bv[na] = ego_v
        sensor = xy + u * SENSOR_AHEAD_M
        # Many cars: only the pairs close in x are compared (the same result, bit for bit).
        ray = raycast.nearest_hit_sorted if na >= SORTED_SEARCH_CARS else raycast.nearest_hit
        j, hit_dist = ray(sensor, u, body)
        has_hit = hit_dist < np.inf
        lead_v = bv[j]
        vmax_mph = self.vmax_mph if every else self.vmax_mph[act]
        avoid_range = np.where(has_hit, (vmax_mph - lead_v) / 2.0, 10.0)
        follow = has_hit & (hit_dist < avoid_range)
        # The unit bug: the leader's m/s becomes the desired speed in MPH.
        lead_mph = lead_v if cfg.unit_bug else lead_v * MPS_TO_MPH
        phase = (self.noise_phase if every else self.noise_phase[act]) + tick * DT_S * 0.7
        gain = ACCEL_FULL_MPS2 * (0.9 + 0.1 * (0.5 + 0.5 * np.sin(phase)))
        if every:
            self.desired_mph = np.where(follow, lead_mph, vmax_mph)
            self._accel_gain = gain
        else:
            self.desired_mph[act] = np.where(follow, lead_mph, vmax_mph)
            self._accel_gain[act] = gain
        # The braking rule against the bodies sharing each car's lane band (ego last).
        self.safe_accel = safe = np.empty(self.n)  # np.full without its Python-level wrapper
        safe.fill(np.inf)
        s_all, lat_all = self.current_s_lat()
        scales = self._brake_rule(act, every, s_all, lat_all, bv, ego_s, ego_d)
        blocked = follow | (~has_hit if cfg.spontaneous_lane_changes else False)
        any_blocked = bool(blocked.any())
        if any_blocked:
            ego = (ego_s, ego_d, ego_v)
            self._lane_decisions(tick, act, blocked, ego, s_all, lat_all, scales)

    def _sense_compiled(
        self,
        tick: int,
        act: np.ndarray,
        ego_x: float,
        ego_y: float,
        ego_v: float,
        ego_s: float,
        ego_d: float,
    ) -> bool:
        """sense of a committed state by mock_sim.sense_kernel (the same bits as the numpy and
        float forms below); False, having changed nothing, where the kernel cannot judge."""
        na = act.size
        flags = self._sense_flags
        if flags is None:
            cfg = self.config
            flags = self._sense_flags = (
                np.array([cfg.unit_bug, cfg.spontaneous_lane_changes, False]),
                np.array([cfg.unit_bug, cfg.spontaneous_lane_changes, True]),
                np.stack((self.track.s_cum, self.track.seg_len)),
            )
        cfg = self.config
        ego = np.array(
            [
                ego_x,
                ego_y,
                ego_v,
                ego_s,
                ego_d,
                self.track.max_s,
                self.scale_hi,
                self.scale_lo,
                cfg.min_change_speed_mph,
                cfg.waypoint_zone_m,
            ]
        )
        every = na == self.n
        phase = (self.noise_phase if every else self.noise_phase[act]) + tick * DT_S * 0.7
        status, desired, gain, cand, safe, s_all = sense_kernel(
            act,
            np.sin(phase),  # numpy's sine (numba's may differ in the last bit)
            self._pxy,
            self._pv,
            self._col,
            self._u,
            self.f,
            self.k,
            self.lat,
            self.lat_target,
            self.vmax_mph,
            self.length,
            self.last_change_tick,
            tick,
            cfg.lane_change_min_steps,
            flags[2],
            self._prev_wp,
            ego,
            flags[1] if na < FLOAT_SEARCH_CARS else flags[0],
        )
        if status != SENSED:
            return False
        if every:
            self.desired_mph = desired
            self._accel_gain = gain
        else:
            self.desired_mph[act] = desired
            self._accel_gain[act] = gain
        self.safe_accel = safe
        if np.count_nonzero(cand):  # cand.any() without the ufunc reduction's ~1 us
            ego_sdv = (ego_s, ego_d, ego_v)
            self._lane_choices(tick, act, cand, ego_sdv, s_all, self.lat, self.s_scales())
        return True

    def _brake_rule(
        self,
        act: np.ndarray,
        every: bool,
        s_all: np.ndarray,
        lat_all: np.ndarray,
        bv: np.ndarray,
        ego_s: float,
        ego_d: float,
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """safe_accel of every active car with a body ahead in its lane band (the ego last in
        the bodies), kept against every such body (traffic_safety.pairs_ahead); returns the s
        scales when it needed them (None: no car has a body ahead)."""
        na = act.size
        lat_target = self.lat_target if every else self.lat_target[act]
        lo, hi = safety.corridor_lo_hi(lat_all if every else lat_all[act], lat_target)
        s_act = s_all if every else s_all[act]
        ego_lo, ego_hi = ego_d - EGO_HALF_WIDTH_M, ego_d + EGO_HALF_WIDTH_M
        s_list: list[float] = s_act.tolist()
        s_list.append(ego_s)
        # Few cars: the search over plain floats (it sorts by s, so no NaN may be there).
        if na < FLOAT_SEARCH_CARS and not math.isnan(sum(s_list)):
            lo_list, hi_list = lo.tolist(), hi.tolist()
            lo_list.append(ego_lo)
            hi_list.append(ego_hi)
            rows, cols, gaps = safety.pairs_ahead_floats(
                s_list, lo_list, hi_list, na, self.track.max_s
            )
            if not rows:
                return None
            scales = self.s_scales()
            self._brake_caps_floats(act, every, rows, cols, gaps, bv)
            return scales
        # Many cars: the sorted search compares only the pairs within range in s (the same).
        rows_p, cols_p, gap_p = safety.pairs_ahead(
            _append1(s_act, ego_s),
            _append1(lo, ego_lo),
            _append1(hi, ego_hi),
            na,
            self.track.max_s,
            na >= SORTED_SEARCH_CARS,
        )
        if not rows_p.size:
            return None
        scales = self.s_scales()
        if rows_p.size <= SMALL_BRAKE_PAIRS:
            self._brake_caps_floats(
                act, every, rows_p.tolist(), cols_p.tolist(), gap_p.tolist(), bv
            )
            return scales
        follow_scale, lead_scale = scales
        scale = np.ones(na + 1)
        scale[:na] = lead_scale if every else lead_scale[act]
        room = np.asarray(
            safety.room_m(gap_p, bv[cols_p], scale[cols_p], follow_scale[act[rows_p]])
        )
        limit = safety.max_safe_accel(bv[rows_p], room, SENSE_TICKS)
        self.safe_accel[act] = safety.min_per_row(rows_p, limit, na)
        return scales

    def _brake_caps_floats(
        self,
        act: np.ndarray,
        every: bool,
        rows: list[int],
        cols: list[int],
        gaps: list[float],
        bv: np.ndarray,
    ) -> None:
        """safe_accel from the (follower row of act, body, gap in s) pairs over plain floats:
        the numpy path's room_m, max_safe_accel and min_per_row with the same arithmetic in
        the same order (safety.safe_accels_floats), the minimum NaN-sticky as np.minimum's.
        bv: speeds of the active cars then the ego (the last body, s per metre 1)."""
        na = act.size
        follow_scale, lead_scale = self.scale_hi, self.scale_lo
        v_b = bv.tolist()
        caps = safety.safe_accels_floats(
            [v_b[r] for r in rows],
            gaps,
            [v_b[j] for j in cols],
            [lead_scale if j < na else 1.0 for j in cols],
            [follow_scale] * len(rows),
            SENSE_TICKS,
        )
        best: dict[int, float] = {}
        inf = math.inf
        for r, cap in zip(rows, caps, strict=True):
            if cap < best.get(r, inf) or cap != cap:  # a NaN, once there, stays
                best[r] = cap
        safe = self.safe_accel
        cars = act.tolist() if not every else None
        for r, cap in best.items():
            safe[r if cars is None else cars[r]] = cap
