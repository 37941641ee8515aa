"""Spawning (PROTOCOL.md §8) and placing traffic cars: the respawn cadence, the spot search
with the braking rule's refusals (mock_sim.traffic_safety), and the scattered start."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from mock_sim import traffic_safety as safety
from mock_sim.rng_skip import skip_failed_tries
from mock_sim.traffic_config import (
    ACCEL_FULL_MPS2,
    DT_S,
    EGO_HALF_WIDTH_M,
    FLOAT_SPAWN_CARS,
    HALF_WIDTH_M,
    MPS_TO_MPH,
    SENSE_TICKS,
)
from mock_sim.traffic_state import TrafficState, append1

# Failed tries after which _try_spots_lazily judges every clear spot (to skip the rest when
# none is free): a try costs a fraction of a spot's judgement.
_JUDGE_ALL_AFTER = 5


class TrafficSpawning(TrafficState):
    """TrafficState plus putting cars on the road."""

    def _place(self, i: int, waypoint: int, lat: float, vmax_mph: float, frac: float = 0.0) -> None:
        """Put car i on the chord waypoint -> waypoint + 1 (at fraction frac of it)."""
        self._interrupt_plan()
        self.k[i] = (waypoint + 1) % self.n_wp
        self.f[i] = frac
        self.lat[i] = self.lat_target[i] = lat
        self.vmax_mph[i] = vmax_mph
        self.vmax[i] = vmax_mph / MPS_TO_MPH
        # Initial velocity forward * MaxSpeed (MPH as m/s), clamped to MaxSpeed by the next step.
        self.v[i] = self.vmax[i]
        self.desired_mph[i] = vmax_mph
        self.noise_phase[i] = self.rng.random() * 2.0 * math.pi
        self.active[i] = True
        self.flagged[i] = False
        self.clear_steps[i] = 0
        self.safe_accel[i] = np.inf  # the spawn test made its first block safe at top speed
        self._refresh_chord_one(i)
        along = frac * self.length[i]
        self.x[i] = self.ax[i] + self.ux[i] * along
        self.y[i] = self.ay[i] + self.uy[i] * along

    def scatter(self, ego_s_m: float, ego_d_m: float = 6.0) -> None:
        """Put every car on the road, spread evenly round the loop (benchmarks, RL resets).

        Each car sits at its own s (not snapped to a waypoint, so two cars never share a
        spot), never in the ego's lane within two car lengths of it, and starts at 0.85 of
        its top speed or slower, so that it can stop behind whatever is ahead of it (the
        braking rule, with the body ahead taken as stopped)."""
        t = self.track
        spacing = t.max_s / self.n
        if spacing <= 2.0 * safety.CAR_LENGTH_M:
            raise ValueError(f"{self.n} cars do not fit on a {t.max_s:.0f} m loop")
        order = self.rng.permutation(self.n)
        for rank, i in enumerate(order):
            s = (ego_s_m + 60.0 + rank * spacing) % t.max_s
            wp = int(np.searchsorted(t.s_cum, s, side="right") - 1)
            lane = int(self.rng.integers(3))
            ego_gap = abs((s - ego_s_m + t.max_s / 2.0) % t.max_s - t.max_s / 2.0)
            if ego_gap < 2.0 * safety.CAR_LENGTH_M and abs(2.0 + 4.0 * lane - ego_d_m) < 4.0:
                lane = (lane + 1) % 3
            vmax_mph = 40.0 + 20.0 * float(self.rng.random())
            frac = (s - t.s_cum[wp]) / t.seg_len[wp]
            self._place(int(i), wp, 2.0 + 4.0 * lane, vmax_mph, frac)
        s_all, lat = self.current_s_lat()
        lo, hi = safety.corridor_lo_hi(append1(lat, ego_d_m), append1(lat, ego_d_m))
        _, gap = safety.nearest_ahead(append1(s_all, ego_s_m), lo, hi, self.n, t.max_s)
        # Largest v with tau v + v^2 / 2B <= room (a stopped leader, no acceleration).
        b, tau = safety.BRAKE_GUARANTEED_MPS2, SENSE_TICKS * DT_S
        room = np.maximum(np.minimum(gap, 1e6) - safety.CAR_LENGTH_M - safety.MIN_GAP_M, 0.0)
        v_stop = b * (np.sqrt(tau * tau + 2.0 * room / b) - tau)
        self.v[:] = np.minimum(self.vmax * 0.85, v_stop)

    # -- spawning ---------------------------------------------------------------------------

    def spawn_check(
        self,
        tick: int,
        ego_x: float,
        ego_y: float,
        ego_wp: int,
        ego_s: float = math.nan,
        ego_d: float = math.nan,
        ego_v: float = 0.0,
    ) -> None:
        """CarTraffic.Update at its random cadence: flag far cars, respawn 1-3 of the queue.
        The ego's Frenet position and speed (if given) let a spawn keep clear of it."""
        cfg = self.config
        far = np.hypot(self.x - ego_x, self.y - ego_y) > cfg.max_distance_m
        new_flags = (far & ~self.flagged).nonzero()[0]
        self.flagged[new_flags] = True
        self.queue.extend(int(i) for i in new_flags)
        count = int(self.rng.integers(*cfg.respawn_count))
        for _ in range(count):
            if not self.queue:
                break
            i = self.queue[0]
            if self._spawn(i, ego_wp, (ego_s, ego_d, ego_v)):
                self.queue.pop(0)
            else:
                break
        self.next_check_tick = tick + int(self.rng.integers(*cfg.check_frames))

    def _spawn(
        self, i: int, ego_wp: int, ego: tuple[float, float, float] = (math.nan, math.nan, 0.0)
    ) -> bool:
        cfg, t, rng = self.config, self.track, self.rng
        others = self.active.copy()
        others[i] = False
        ox, oy = self.x[others], self.y[others]
        behind, ahead = cfg.behind_offsets, cfg.ahead_offsets
        n_behind, n_ahead = len(behind), len(ahead)
        # Every spot a try can pick (offset x lane) is judged once, with the same arithmetic.
        offsets = (*behind, *ahead)
        wps = np.array([(ego_wp + o) % self.n_wp for o in offsets])
        lats = np.array([2.0, 6.0, 10.0])
        sx = t.x[wps][:, None] + t.nx[wps][:, None] * lats[None, :]
        sy = t.y[wps][:, None] + t.ny[wps][:, None] * lats[None, :]
        if ox.size:
            gap = np.hypot(ox[None, None, :] - sx[:, :, None], oy[None, None, :] - sy[:, :, None])
            clear = (gap.min(axis=2) > cfg.spawn_clearance_m).tolist()
        else:
            clear = [[True] * 3 for _ in offsets]
        # Departure from PROTOCOL.md §8 ("rejected if any other car is within 6 m; the ego is
        # not checked"): a spot is also refused when the new car (at its top speed) could not
        # stop behind a body ahead of it, ego included, or a car behind could not stop for it.
        if ox.size < FLOAT_SPAWN_CARS:
            return self._try_spots_lazily(i, wps, clear, others, n_behind, n_ahead, ego)
        safe = self._spawn_spots_safe(others, wps, lats, n_behind, ego)
        clear = [
            [c and ok for c, ok in zip(row_c, row_ok, strict=True)]
            for row_c, row_ok in zip(clear, safe, strict=True)
        ]
        integers, random = rng.integers, rng.random
        # No spot free: every try fails, so only the draws' effect on the stream matters
        # (skipped in one step where that is exact: two offsets each side, mock_sim.rng_skip).
        none_free = not any(any(row) for row in clear)
        if none_free and n_behind == n_ahead == 2 and skip_failed_tries(rng, cfg.spawn_tries):
            return False
        for _ in range(cfg.spawn_tries):
            lane, row, vmax_mph = _draw_try(integers, random, n_behind, n_ahead)
            if not clear[row][lane]:
                continue
            self._place(i, int(wps[row]), 2.0 + 4.0 * lane, vmax_mph)
            return True
        return False

    def _try_spots_lazily(
        self,
        i: int,
        wps: np.ndarray,
        clear: list[list[bool]],
        others: np.ndarray,
        n_behind: int,
        n_ahead: int,
        ego: tuple[float, float, float],
    ) -> bool:
        """The tries of _spawn with each spot's braking-rule test made only when a try picks
        it (over plain floats, _spot_safe_floats): the same draws, the same spot taken. After a
        few failed tries every clear spot is judged: if none is free, the rest of the tries
        are skipped as _spawn skips them (their draws' effect on the stream only)."""
        cfg, rng = self.config, self.rng
        skippable = n_behind == n_ahead == 2
        spots = [(r, lane) for r, row in enumerate(clear) for lane, c in enumerate(row) if c]
        if not spots and skippable and skip_failed_tries(rng, cfg.spawn_tries):
            return False
        wp_list: list[int] = wps.tolist()
        bodies: tuple[list[float], ...] = ()
        known: dict[tuple[int, int], bool] = {}

        def free(row: int, lane: int) -> bool:
            nonlocal bodies
            found = known.get((row, lane))
            if found is None:
                if not bodies:
                    bodies = self._spot_bodies(others, ego)
                found = self._spot_safe_floats(bodies, wp_list[row], lane, row < n_behind, ego)
                known[(row, lane)] = found
            return found

        judged_all = False
        integers, random = rng.integers, rng.random
        for k in range(cfg.spawn_tries):
            lane, row, vmax_mph = _draw_try(integers, random, n_behind, n_ahead)
            if clear[row][lane] and free(row, lane):
                self._place(i, wp_list[row], 2.0 + 4.0 * lane, vmax_mph)
                return True
            if not judged_all and (k >= _JUDGE_ALL_AFTER or len(known) == len(spots)):
                judged_all = True
                left = cfg.spawn_tries - k - 1
                none_free = not any(free(r, la) for r, la in spots)
                if none_free and skippable and (left == 0 or skip_failed_tries(rng, left)):
                    return False
        return False

    def _spot_bodies(
        self, others: np.ndarray, ego: tuple[float, float, float]
    ) -> tuple[list[float], ...]:
        """The bodies of _spawn_spots_safe as plain floats: (s, band lo, band hi, v, s per
        metre as leader, 1.0 for traffic / 0.0 for the ego), the ego last if it is known."""
        s_all, lat_all = self.current_s_lat()
        lo, hi = safety.corridor_lo_hi(lat_all[others], self.lat_target[others])
        s_b: list[float] = s_all[others].tolist()
        lo_b: list[float] = lo.tolist()
        hi_b: list[float] = hi.tolist()
        v_b: list[float] = self.v[others].tolist()
        sc_b: list[float] = self.s_scales()[1][others].tolist()
        traffic = [1.0] * len(s_b)
        ego_s, ego_d, ego_v = ego
        if math.isfinite(ego_s) and math.isfinite(ego_d):
            s_b.append(ego_s)
            lo_b.append(ego_d - EGO_HALF_WIDTH_M)
            hi_b.append(ego_d + EGO_HALF_WIDTH_M)
            v_b.append(ego_v)
            sc_b.append(1.0)
            traffic.append(0.0)
        return s_b, lo_b, hi_b, v_b, sc_b, traffic

    def _spot_safe_floats(
        self,
        bodies: tuple[list[float], ...],
        wp: int,
        lane: int,
        behind_row: bool,
        ego: tuple[float, float, float],
    ) -> bool:
        """One spot's answer of _spawn_spots_safe (waypoint wp, lane 0..2, behind_row: one of
        the offsets behind the ego), over plain floats: the bodies in its band, those with a
        NaN or 60 m or more away both ways left out (slots_safe ignores them), judged by
        safety.slot_safe_lists (slots_safe's arithmetic), then the ego's own test."""
        t = self.track
        loop = t.max_s
        spot_s = t.s_cum_l[wp]
        spot_lat = 2.0 + 4.0 * lane
        m = safety.LATERAL_MARGIN_M
        spot_hi = spot_lat + HALF_WIDTH_M + m
        spot_lo = spot_lat - HALF_WIDTH_M
        v_fast = (60.0 if behind_row else 50.0) / MPS_TO_MPH
        v_slow = (50.0 if behind_row else 40.0) / MPS_TO_MPH
        far = safety.SAFE_RANGE_M
        ahead: list[float] = []
        behind: list[float] = []
        v_near: list[float] = []
        sc_near: list[float] = []
        follows: list[bool] = []
        for s_k, lo_k, hi_k, v_k, sc_k, traffic_k in zip(*bodies, strict=True):
            if not (lo_k < spot_hi and spot_lo < hi_k + m):
                continue
            a = s_k - spot_s
            if a < 0.0:
                a += loop
            b = spot_s - s_k
            if b < 0.0:
                b += loop
            if not (a < far or b < far):  # far both ways, or NaN
                continue
            ahead.append(a)
            behind.append(b)
            v_near.append(v_k)
            sc_near.append(sc_k)
            follows.append(traffic_k == 1.0)
        ok = safety.slot_safe_lists(
            ahead,
            behind,
            v_near,
            follows,
            v_fast,
            v_slow,
            0.0,  # spawned at top speed: it cannot speed up
            [ACCEL_FULL_MPS2] * len(ahead),
            SENSE_TICKS,
            sc_near,
            (self.scale_hi, self.scale_lo),
        )
        ego_s, ego_d, ego_v = ego
        if ok and math.isfinite(ego_s) and math.isfinite(ego_d):
            # As in _spawn_spots_safe: the ego behind the spot in its band must be able to stop.
            in_band = ego_d - EGO_HALF_WIDTH_M < spot_hi and spot_lo < ego_d + EGO_HALF_WIDTH_M + m
            behind_m = spot_s - ego_s
            if behind_m < 0.0:
                behind_m += loop
            if in_band and behind_m < safety.SAFE_RANGE_M:
                ok = safety.ego_can_stop_behind(behind_m, v_slow, ego_v, self.scale_lo)
        return ok

    def _spawn_spots_safe(
        self,
        others: np.ndarray,
        wps: np.ndarray,
        lats: np.ndarray,
        n_behind: int,
        ego: tuple[float, float, float],
    ) -> list[list[bool]]:
        """Per spot (offset row x lane): whether a car spawned there keeps the braking rule
        with every body around it (traffic_safety), for any max speed its row can draw."""
        t = self.track
        s_all, lat_all = self.current_s_lat()
        s_b = s_all[others]
        lo_b, hi_b = safety.corridor_lo_hi(lat_all[others], self.lat_target[others])
        v_b = self.v[others]
        sc_b = self.s_scales()[1][others]
        n_traffic = s_b.size
        ego_s, ego_d, ego_v = ego
        if math.isfinite(ego_s) and math.isfinite(ego_d):
            s_b = append1(s_b, ego_s)
            lo_b = append1(lo_b, ego_d - EGO_HALF_WIDTH_M)
            hi_b = append1(hi_b, ego_d + EGO_HALF_WIDTH_M)
            v_b = append1(v_b, ego_v)
            sc_b = append1(sc_b, 1.0)
        is_traffic = np.arange(s_b.size) < n_traffic
        # Spots as rows r * 3 + lane: every row's waypoint in each lane.
        n_rows = wps.size
        spot_wp = np.repeat(wps, 3)
        spot_hi, spot_lo, v_fast, v_slow = self._spot_constants(n_rows, n_behind, lats)
        spot_s = t.s_cum[spot_wp]
        m = safety.LATERAL_MARGIN_M
        band = (lo_b[None, :] < spot_hi) & (spot_lo < hi_b[None, :] + m)
        ok = safety.slots_safe(
            safety.wrap_m(s_b[None, :] - spot_s[:, None], t.max_s),
            safety.wrap_m(spot_s[:, None] - s_b[None, :], t.max_s),
            band,
            v_b,
            is_traffic,
            v_fast,
            v_slow,
            0.0,  # spawned at top speed: it cannot speed up
            ACCEL_FULL_MPS2,
            SENSE_TICKS,
            sc_b,
            np.full(spot_wp.size, self.scale_hi),
            np.full(spot_wp.size, self.scale_lo),
        )
        if math.isfinite(ego_s) and math.isfinite(ego_d):
            # The ego behind a spot in its band must be able to stop for the new car as its
            # controller brakes (traffic_safety.ego_can_stop_behind), at the car's slowest.
            in_band = (ego_d - EGO_HALF_WIDTH_M < spot_hi) & (
                spot_lo < ego_d + EGO_HALF_WIDTH_M + m
            )
            behind_m = safety.wrap_m(spot_s - ego_s, t.max_s)
            for k in np.flatnonzero(in_band[:, 0] & (behind_m < safety.SAFE_RANGE_M)):
                ok[k] &= safety.ego_can_stop_behind(
                    float(behind_m[k]), float(v_slow[k]), ego_v, self.scale_lo
                )
        rows: list[list[bool]] = ok.reshape(n_rows, 3).tolist()
        return rows

    def _spot_constants(
        self, n_rows: int, n_behind: int, lats: np.ndarray
    ) -> tuple[np.ndarray, ...]:
        """What _spawn_spots_safe needs of the spot layout alone, computed once per layout:
        each spot's band edges as columns (spot_lat + HALF_WIDTH_M + margin,
        spot_lat - HALF_WIDTH_M), and the top speeds its row can draw (m/s): behind 50-60 MPH,
        ahead 40-50 MPH."""
        key = (n_rows, n_behind, tuple(lats.tolist()))
        found = self._spot_cache.get(key)
        if found is None:
            spot_lane = np.tile(np.arange(3), n_rows)
            spot_lat = lats[spot_lane]
            behind_row = np.repeat(np.arange(n_rows) < n_behind, 3)
            found = (
                spot_lat[:, None] + HALF_WIDTH_M + safety.LATERAL_MARGIN_M,
                spot_lat[:, None] - HALF_WIDTH_M,
                np.where(behind_row, 60.0, 50.0) / MPS_TO_MPH,
                np.where(behind_row, 50.0, 40.0) / MPS_TO_MPH,
            )
            self._spot_cache[key] = found
        return found


def _draw_try(
    integers: Callable[..., Any], random: Callable[[], float], n_behind: int, n_ahead: int
) -> tuple[int, int, float]:
    """One spawn try's draws, in the simulator's order (PROTOCOL.md §8): the lane, then behind
    or ahead of the ego, the offset row and the max speed (MPH; faster behind, slower ahead).
    rng.choice(seq) draws exactly integers(0, len(seq)); the cheaper call keeps the stream."""
    lane = int(integers(3))
    if random() < 0.5:
        return lane, int(integers(0, n_behind)), 50.0 + 10.0 * float(random())
    return lane, n_behind + int(integers(0, n_ahead)), 50.0 - 10.0 * float(random())
