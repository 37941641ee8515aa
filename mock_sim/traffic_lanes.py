"""Lane changes of traffic cars (PROTOCOL.md §8, with issue 9's refusals): which blocked car
may move to which lane, judged every sense (mock_sim.traffic).

The decision per candidate car: the ego's 20 m test, §8's clear test (no other car in the
target lane within the profile's gap in s), then the braking rule's refusals
(_target_lane_safe). Two forms of the last two tests: numpy arrays (the reference) and plain
floats (below FLOAT_LANE_CARS active cars, the usual case: numpy's per-call cost dominates a
lane test, and the float form leaves out the bodies too far away to matter), with the same
arithmetic in the same order, so the same answers (tests/mock_sim/test_traffic_lanes.py).
"""

from __future__ import annotations

import numpy as np

from mock_sim import traffic_safety as safety
from mock_sim.traffic_config import (
    ACCEL_FULL_MPS2,
    EGO_HALF_WIDTH_M,
    FLOAT_LANE_CARS,
    HALF_WIDTH_M,
    MPS_TO_MPH,
    SENSE_TICKS,
)
from mock_sim.traffic_spawn import TrafficSpawning
from mock_sim.traffic_state import append1 as _append1

LANE_CENTRES_M = (2.0, 6.0, 10.0)


class TrafficLanes(TrafficSpawning):
    """TrafficSpawning plus the blocked cars' lane-change decisions."""

    def _lane_decisions(
        self,
        tick: int,
        act: np.ndarray,
        blocked: np.ndarray,
        ego: tuple[float, float, float],
        s_all: np.ndarray,
        lat_all: np.ndarray,
        scales: tuple[np.ndarray, np.ndarray] | None,
    ) -> None:
        cfg = self.config
        # With every car active (the usual case) plain rows replace the fancy-indexed copies.
        every = act.size == self.n
        f, length, lat, lat_target = self.f, self.length, self.lat, self.lat_target
        v, last_change = self.v, self.last_change_tick
        if not every:
            f, length, lat, lat_target = f[act], length[act], lat[act], lat_target[act]
            v, last_change = v[act], last_change[act]
        to_wp = (1.0 - f) * length
        settled = np.abs(lat_target - lat) < 1e-9
        cand = (
            blocked
            & settled
            & (v * MPS_TO_MPH > cfg.min_change_speed_mph)
            & (tick - last_change >= cfg.lane_change_min_steps)
            & (to_wp < cfg.waypoint_zone_m)
        )
        if not cand.any():
            return
        scales = scales if scales is not None else self.s_scales()
        self._lane_choices(tick, act, cand, ego, s_all, lat_all, scales)

    def _lane_choices(
        self,
        tick: int,
        act: np.ndarray,
        cand: np.ndarray,
        ego: tuple[float, float, float],
        s_all: np.ndarray,
        lat_all: np.ndarray,
        scales: tuple[np.ndarray, np.ndarray],
    ) -> None:
        """The lane choice of the candidate cars (`cand`, over act: blocked, settled, fast
        enough, not changed lately and near their next waypoint; at least one)."""
        cfg, t = self.config, self.track
        ego_s, ego_d, _ = ego
        if act.size < FLOAT_LANE_CARS:
            self._decide_floats(tick, act[cand].tolist(), ego, s_all, lat_all, scales)
            return
        # Frenet of every active car, approximated on its chord (the lane test needs s and d).
        j = (self.k - 1) % self.n_wp
        car_s = t.s_cum[j] + self.f * t.seg_len[j]
        car_d = self.lat
        bodies = self._bodies(ego, s_all, lat_all, scales[1])
        # The cars in each lane, once: no car's lat changes in this loop (only lat_target).
        in_lane = {c: self.active & (np.abs(car_d - c) <= 2.0) for c in LANE_CENTRES_M}
        gap_m, ego_gap_m = cfg.lane_clear_gap_m, cfg.ego_clear_gap_m
        for i in act[cand].tolist():
            lane = round(float(self.lat[i] - 2.0) / 4.0)
            options = (1,) if lane in (0, 2) else (0, 2)
            chosen = None
            s_i = car_s[i]
            for target in options:
                centre = 2.0 + 4.0 * target
                # The ego's 20 m test first: it is the cheap one (the result is their "and").
                if abs(ego_d - centre) <= 3.0 and abs(ego_s - s_i) <= ego_gap_m:
                    continue
                near = in_lane[centre].copy()
                near[i] = False
                clear = bool((np.abs(car_s[near] - s_i) > gap_m).all())
                if clear and not self._target_lane_safe(i, centre, bodies, scales):
                    clear = False
                if clear:
                    chosen = centre
                    break
            if self._count_clear(tick, i, chosen):
                assert chosen is not None
                lo, hi = bodies[1], bodies[2]
                lo[i] = min(lat_all[i], chosen) - HALF_WIDTH_M  # it now holds both lanes
                hi[i] = max(lat_all[i], chosen) + HALF_WIDTH_M

    def _count_clear(self, tick: int, i: int, chosen: float | None) -> bool:
        """§8's clear count of car i: reset when no lane is clear, else counted up; once it
        passes lane_clear_steps car i starts moving to `chosen` (returns True)."""
        cfg = self.config
        if chosen is None:
            self.clear_steps[i] = 0
            return False
        self.clear_steps[i] += SENSE_TICKS
        if self.clear_steps[i] > cfg.lane_clear_steps:
            self.lat_target[i] = chosen
            self.last_change_tick[i] = tick
            self.clear_steps[i] = 0
            self.changing = True
            return True
        return False

    def _decide_floats(
        self,
        tick: int,
        cands: list[int],
        ego: tuple[float, float, float],
        s_all: np.ndarray,
        lat_all: np.ndarray,
        scales: tuple[np.ndarray, np.ndarray],
    ) -> None:
        """The loop of _lane_decisions over plain floats, for few cars: the same tests in the
        same order, the lane lists, bodies and bands built only when first needed."""
        cfg, t = self.config, self.track
        ego_s, ego_d, _ = ego
        j = self._prev_wp[self.k]  # (k - 1) % n_wp
        car_s: list[float] = (t.s_cum[j] + self.f * t.seg_len[j]).tolist()
        car_d: list[float] = self.lat.tolist()
        active: list[bool] = self.active.tolist()
        lane_cars: dict[float, list[int]] = {}
        bands: dict[float, list[int]] = {}
        bodies: tuple[list[float], ...] = ()
        gap_m, ego_gap_m = cfg.lane_clear_gap_m, cfg.ego_clear_gap_m
        for i in cands:
            lane = round((car_d[i] - 2.0) / 4.0)
            options = (1,) if lane in (0, 2) else (0, 2)
            chosen = None
            s_i = car_s[i]
            for target in options:
                centre = 2.0 + 4.0 * target
                # The ego's 20 m test first: it is the cheap one (the result is their "and").
                if abs(ego_d - centre) <= 3.0 and abs(ego_s - s_i) <= ego_gap_m:
                    continue
                members = lane_cars.get(centre)
                if members is None:
                    members = lane_cars[centre] = [
                        k
                        for k, (on, d) in enumerate(zip(active, car_d, strict=True))
                        if on and abs(d - centre) <= 2.0
                    ]
                # All of (|s_k - s_i| > gap) for the other cars in the lane (NaN: not clear).
                if not all(abs(car_s[k] - s_i) > gap_m for k in members if k != i):
                    continue
                if not bodies:
                    bodies = self._bodies_floats(ego, s_all, lat_all, scales[1])
                band = bands.get(centre)
                if band is None:
                    band = bands[centre] = self._band_floats(centre, bodies)
                if self._target_lane_safe_floats(i, centre, bodies, scales, band):
                    chosen = centre
                    break
            if self._count_clear(tick, i, chosen):
                assert chosen is not None
                if not bodies:
                    bodies = self._bodies_floats(ego, s_all, lat_all, scales[1])
                # It now holds both lanes (as in _lane_decisions); the bands change with it.
                bodies[1][i] = float(min(lat_all[i], chosen) - HALF_WIDTH_M)
                bodies[2][i] = float(max(lat_all[i], chosen) + HALF_WIDTH_M)
                bands.clear()

    def _bodies(
        self,
        ego: tuple[float, float, float],
        s_all: np.ndarray,
        lat_all: np.ndarray,
        lead_scale: np.ndarray,
    ) -> tuple[np.ndarray, ...]:
        """Every car then the ego as bodies for _target_lane_safe: (present, band lo, band hi,
        s, v, s per metre as leader, acceleration as follower)."""
        ego_s, ego_d, ego_v = ego
        lo, hi = safety.corridor_lo_hi(lat_all, self.lat_target)
        # Traffic behind may speed up for the block; the ego is taken to hold its speed.
        follower_accel = np.full(self.n + 1, ACCEL_FULL_MPS2)
        follower_accel[-1] = 0.0
        return (
            _append1(self.active, True),
            _append1(lo, ego_d - EGO_HALF_WIDTH_M),
            _append1(hi, ego_d + EGO_HALF_WIDTH_M),
            _append1(s_all, ego_s),
            _append1(self.v, ego_v),
            _append1(lead_scale, 1.0),
            follower_accel,
        )

    def _bodies_floats(
        self,
        ego: tuple[float, float, float],
        s_all: np.ndarray,
        lat_all: np.ndarray,
        lead_scale: np.ndarray,
    ) -> tuple[list[float], ...]:
        """_bodies as lists of plain floats (present as 1.0 or 0.0), for
        _target_lane_safe_floats."""
        ego_s, ego_d, ego_v = ego
        lo, hi = safety.corridor_lo_hi(lat_all, self.lat_target)
        present: list[float] = self.active.astype(np.float64).tolist()
        lo_l: list[float] = lo.tolist()
        hi_l: list[float] = hi.tolist()
        s_l: list[float] = s_all.tolist()
        v_l: list[float] = self.v.tolist()
        sc_l: list[float] = lead_scale.tolist()
        present.append(1.0)
        lo_l.append(ego_d - EGO_HALF_WIDTH_M)
        hi_l.append(ego_d + EGO_HALF_WIDTH_M)
        s_l.append(ego_s)
        v_l.append(ego_v)
        sc_l.append(1.0)
        follower_accel = [ACCEL_FULL_MPS2] * self.n
        follower_accel.append(0.0)
        return present, lo_l, hi_l, s_l, v_l, sc_l, follower_accel

    def _target_lane_safe(
        self,
        i: int,
        centre: float,
        bodies: tuple[np.ndarray, ...],
        scales: tuple[np.ndarray, np.ndarray],
    ) -> bool:
        """Departure from PROTOCOL.md §8 (whose clear test is a fixed 20 m gap in s): the lane
        is also refused when car i, moving in, could not stop behind a body ahead in it, or a
        body behind in it, the ego included, could not stop for car i (traffic_safety): a car
        never cuts in where the ego, braking as its controller can (after a reaction time, not
        at once: traffic_safety.ego_can_stop_behind), would hit it. Bands use lat_target, so a
        car already changing lanes holds both of its lanes."""
        present, lo, hi, s_b, v_b, sc_b, follower_accel = bodies
        m = safety.LATERAL_MARGIN_M
        band = present & (lo < centre + HALF_WIDTH_M + m) & (centre - HALF_WIDTH_M < hi + m)
        band[i] = False
        loop = self.track.max_s
        s_i = float(s_b[i])
        v_i = float(self.v[i])
        follow_scale, lead_scale = scales
        ego = s_b.size - 1  # the ego is the last body
        if band[ego]:
            ego_behind_m = s_i - float(s_b[ego])  # wrap_m on one float (the same bits)
            if ego_behind_m < 0.0:
                ego_behind_m += loop
            if ego_behind_m < safety.SAFE_RANGE_M and not safety.ego_can_stop_behind(
                ego_behind_m, v_i, float(v_b[ego]), float(lead_scale[i])
            ):
                return False
        return safety.slot_safe(
            safety.wrap_m(s_b[band] - s_i, loop),
            safety.wrap_m(s_i - s_b[band], loop),
            v_b[band],
            np.ones(int(band.sum()), dtype=bool),
            v_i,
            v_i,
            ACCEL_FULL_MPS2,
            follower_accel[band],
            SENSE_TICKS,
            sc_b[band],
            (float(follow_scale[i]), float(lead_scale[i])),
        )

    @staticmethod
    def _band_floats(centre: float, bodies: tuple[list[float], ...]) -> list[int]:
        """The bodies whose lateral band meets lane `centre`'s (the band of _target_lane_safe,
        car i not yet left out), in body order: the ego, if there, last."""
        present, lo, hi = bodies[0], bodies[1], bodies[2]
        m = safety.LATERAL_MARGIN_M
        lo_limit = centre + HALF_WIDTH_M + m
        hi_limit = centre - HALF_WIDTH_M
        return [
            k for k in range(len(lo)) if present[k] and lo[k] < lo_limit and hi_limit < hi[k] + m
        ]

    def _target_lane_safe_floats(
        self,
        i: int,
        centre: float,
        bodies: tuple[list[float], ...],
        scales: tuple[np.ndarray, np.ndarray],
        band: list[int] | None = None,
    ) -> bool:
        """_target_lane_safe over the plain floats of _bodies_floats (band: _band_floats of
        centre): the same ego test and the same slot_safe arithmetic (safety.slot_safe_lists),
        body by body. Bodies 60 m or more away both ways are left out: slot_safe ignores them
        (only a NaN distance, which is kept, could matter)."""
        _, _, _, s_b, v_b, sc_b, follower_accel = bodies
        if band is None:
            band = self._band_floats(centre, bodies)
        loop = self.track.max_s
        s_i = s_b[i]
        v_i = v_b[i]
        follow_scale, lead_scale = scales
        ego = len(s_b) - 1  # the ego is the last body
        if band and band[-1] == ego:
            ego_behind_m = s_i - s_b[ego]
            if ego_behind_m < 0.0:
                ego_behind_m += loop
            if ego_behind_m < safety.SAFE_RANGE_M and not safety.ego_can_stop_behind(
                ego_behind_m, v_i, v_b[ego], float(lead_scale[i])
            ):
                return False
        far = safety.SAFE_RANGE_M
        ahead: list[float] = []
        behind: list[float] = []
        v_near: list[float] = []
        accels: list[float] = []
        sc_near: list[float] = []
        for k in band:
            if k == i:
                continue
            s_k = s_b[k]
            a = s_k - s_i
            if a < 0.0:
                a += loop
            b = s_i - s_k
            if b < 0.0:
                b += loop
            if a >= far and b >= far:
                continue
            ahead.append(a)
            behind.append(b)
            v_near.append(v_b[k])
            accels.append(follower_accel[k])
            sc_near.append(sc_b[k])
        new_scales = (float(follow_scale[i]), float(lead_scale[i]))
        return safety.slot_safe_lists(
            ahead,
            behind,
            v_near,
            [True] * len(ahead),
            v_i,
            v_i,
            ACCEL_FULL_MPS2,
            accels,
            SENSE_TICKS,
            sc_near,
            new_scales,
        )
