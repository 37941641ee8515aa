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
per-car Python loop; parked cars (never spawned) keep fixed off-road positions.

Lazy per-tick state: `_plan` computes every car's speed and position for each tick up to the
end of the aligned block at once; `step` only moves the column pointer `_col`. `x`, `y`, `v`
and `j_next` are properties reading that column (views: writing through them, as `_place`
does after `_interrupt_plan`, edits the state the next plan starts from). `_commit` turns the
column into chord state (k, f, lat) and leaves `_col` pointing at it, so x, y, v keep their
values until the next plan; `j_next` reads all False once committed (the next chord has become
the current one).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from mock_sim import raycast
from mock_sim import traffic_safety as safety
from mock_sim.rng_skip import skip_failed_tries
from mock_sim.track import Track

DT_S = 0.02
MPS_TO_MPH = 2.23693629
SENSE_TICKS = 10  # sensing/throttle cadence (0.2 s): a modelling choice for speed; the
# simulator senses every tick
SENSOR_AHEAD_M = raycast.SENSOR_AHEAD_M
RAY_LENGTH_M = raycast.RAY_LENGTH_M
HALF_LENGTH_M = raycast.HALF_LENGTH_M
HALF_WIDTH_M = 2.43 / 2.0
# Throttle 1 ~ this acceleration, brake 1 ~ this deceleration (WheelCollider, 2000 N m, 1000 kg:
# [UNCONF] values; with drag 0.1 they settle near 0.88 * MaxSpeed when unobstructed).
ACCEL_FULL_MPS2 = 8.0
BRAKE_FULL_MPS2 = 10.0
DRAG_PER_S = 0.1
PARKED_LENGTH_M = 1e12
SLACK_M = 8.0  # how far the ego may move before collision candidates are recomputed (about
# one 10-tick plan at full speed: one broad phase per plan)
LANE_CHANGE_RATE_MPS = 1.6  # lateral speed while changing lanes [UNCONF]
EGO_HALF_WIDTH_M = HALF_WIDTH_M + 0.5  # the ego's lateral band (it may be yawed)
SORTED_SEARCH_CARS = 80  # from this many active cars the sorted band search is the cheaper one

# Parking area of the first frame (PROTOCOL.md §3.1): cars 0, 1 and 11 as observed; the others
# on the line between car 1 and car 11.
_PARK_FIRST = ((775.99, 1421.6), (775.8, 1425.2))
_PARK_LAST = (762.1, 1441.7)


@dataclass(frozen=True)
class TrafficConfig:
    """A traffic profile. `udacity` is the faithful one; `dense` is harder."""

    name: str = "udacity"
    n_cars: int = 12
    check_frames: tuple[int, int] = (20, 60)  # Random.Range(20, 60): 20..59 ticks
    respawn_count: tuple[int, int] = (1, 4)  # Random.Range(1, 4): 1..3 cars
    max_distance_m: float = 200.0
    behind_offsets: tuple[int, ...] = (-3, -2)
    ahead_offsets: tuple[int, ...] = (4, 5)
    spawn_clearance_m: float = 6.0
    spawn_tries: int = 500
    lane_clear_gap_m: float = 20.0  # s gap to other cars for a lane to count as clear
    ego_clear_gap_m: float = 20.0  # s gap to the ego (its own test, d within 3 m)
    lane_clear_steps: int = 50
    lane_change_min_steps: int = 100
    waypoint_zone_m: float = 15.0
    min_change_speed_mph: float = 15.0
    spontaneous_lane_changes: bool = False  # a raycast miss counted as blocked (UNCONF)
    unit_bug: bool = True  # leader's m/s compared as MPH (CODE, derived)
    start: str = "parked"  # "parked" like the simulator, or "scattered" on the road


TRAFFIC_PROFILES: dict[str, TrafficConfig] = {
    "udacity": TrafficConfig(),
    "dense": TrafficConfig(
        name="dense",
        n_cars=24,
        check_frames=(10, 30),
        respawn_count=(2, 5),
        max_distance_m=150.0,
        behind_offsets=(-2, -1),
        ahead_offsets=(2, 3),
        lane_clear_gap_m=10.0,
        lane_clear_steps=20,
        lane_change_min_steps=60,
        waypoint_zone_m=30.0,
        spontaneous_lane_changes=True,
    ),
}


def traffic_config(traffic: str | TrafficConfig, n_cars: int | None = None) -> TrafficConfig:
    """Resolve a profile name (or config) and an optional car-count override."""
    if isinstance(traffic, TrafficConfig):
        config = traffic
    else:
        if traffic not in TRAFFIC_PROFILES:
            names = ", ".join(sorted(TRAFFIC_PROFILES))
            raise ValueError(f"unknown traffic profile {traffic!r} (choose from {names})")
        config = TRAFFIC_PROFILES[traffic]
    if n_cars is not None:
        if n_cars < 1:
            raise ValueError(f"n_cars must be >= 1, got {n_cars}")
        config = replace(config, n_cars=n_cars)
    return config


def parking_positions(n: int) -> tuple[np.ndarray, np.ndarray]:
    xs, ys = [], []
    for i in range(n):
        if i < 2:
            x, y = _PARK_FIRST[i]
        else:
            t = (i - 1) / max(n - 2, 1) if n > 2 else 1.0
            x = _PARK_FIRST[1][0] + t * (_PARK_LAST[0] - _PARK_FIRST[1][0])
            y = _PARK_FIRST[1][1] + t * (_PARK_LAST[1] - _PARK_FIRST[1][1])
            if i == n - 1:
                x, y = _PARK_LAST
        xs.append(x)
        ys.append(y)
    return np.array(xs), np.array(ys)


def _scale_bounds(track: Track) -> tuple[float, float]:
    """The largest and the smallest s per metre driven over every lane chord of the track (a
    chord between lane centres bounds a car between them: it changes lanes linearly).

    One pair for the whole track, not per chord: the braking rule is kept by induction over
    control blocks, which needs the bound a car is judged by to stay the same from one block to
    the next. A window moving with the car could grow under it (a tighter bend coming into
    reach) and put a car that braked correctly in breach (hypothesis found one, 0.23 m). The
    cost is a little more headway on gentle bends: at most 6 % of a stop on the real map."""
    n = track.n
    nxt = (np.arange(n) + 1) % n
    hi, lo = -math.inf, math.inf
    for lat in (2.0, 6.0, 10.0):
        dx = track.x[nxt] + track.nx[nxt] * lat - track.x - track.nx * lat
        dy = track.y[nxt] + track.ny[nxt] * lat - track.y - track.ny * lat
        per_m = track.seg_len / np.hypot(dx, dy)
        hi, lo = max(hi, float(per_m.max())), min(lo, float(per_m.min()))
    return hi, lo


def lane_index(lat_m: np.ndarray) -> np.ndarray:
    """Lane 0..2 nearest to each lateral offset: np.clip(np.rint((lat - 2) / 4), 0, 2) as ints,
    by two comparisons: (lat - 2) / 4 is exact near the boundaries, and rint rounds halves to
    even, so lat = 4 is lane 0 and lat = 8 lane 2 (tests/mock_sim/test_traffic.py compares)."""
    return (lat_m > 4.0).astype(np.int64) + (lat_m >= 8.0)


def _append1(values: np.ndarray, last: float | bool) -> np.ndarray:
    """np.append(values, last) for a 1-D array (the same result, without np.append's
    Python-level overhead)."""
    return np.concatenate((values, (last,)))


class Traffic:
    """The traffic state; `step` advances one tick, `sense` refreshes decisions."""

    def __init__(self, track: Track, config: TrafficConfig, rng: np.random.Generator) -> None:
        self.track = track
        self.config = config
        self.rng = rng
        n = config.n_cars
        self.n = n
        self.n_wp = track.n  # waypoint count (Track.n is a property; this is read per sense)
        self.active = np.zeros(n, dtype=bool)
        self.k = np.ones(n, dtype=np.int64)  # target waypoint (chord from k-1 to k)
        self.f = np.zeros(n)  # fraction along the chord
        self.lat = np.full(n, 6.0)
        self.lat_target = np.full(n, 6.0)
        self.vmax = np.zeros(n)
        self.vmax_mph = np.zeros(n)
        self.desired_mph = np.zeros(n)
        self.noise_phase = np.zeros(n)
        self.last_change_tick = np.full(n, -(10**9), dtype=np.int64)
        self.clear_steps = np.zeros(n, dtype=np.int64)
        self.flagged = np.zeros(n, dtype=bool)
        self.queue: list[int] = []
        # Chord geometry cache: the current chord (k-1 -> k): start A, unit direction U, length
        # L; the next chord (k -> k+1) likewise (A2, U2, L2). Parked cars: A = A2 = parking
        # spot, U = 0, L = PARKED_LENGTH_M (never reached): every position formula gives the spot.
        # Stored as (2, n) arrays (row 0 x, row 1 y) so one numpy call serves both axes; the
        # per-axis names are row views of them.
        self.px, self.py = parking_positions(n)
        parked = np.stack((self.px, self.py))
        self._a, self._a2 = parked.copy(), parked.copy()
        self._u, self._u2 = np.zeros((2, n)), np.zeros((2, n))
        self.ax, self.ay = self._a
        self.ax2, self.ay2 = self._a2
        self.ux, self.uy = self._u
        self.ux2, self.uy2 = self._u2
        self.length = np.full(n, PARKED_LENGTH_M)
        self.length2 = np.full(n, PARKED_LENGTH_M)
        self._track_xy = np.stack((track.x, track.y))
        self._track_nxy = np.stack((track.nx, track.ny))
        self._rows = np.arange(n)
        self.scale_hi, self.scale_lo = _scale_bounds(track)
        self._scales = (np.full(n, self.scale_hi), np.full(n, self.scale_lo))
        self.changing = False
        self.next_check_tick = 0
        self._accel_gain = np.full(n, ACCEL_FULL_MPS2)
        # The braking rule's cap on each car's block acceleration (traffic_safety); inf: free.
        self.safe_accel = np.full(n, np.inf)
        self._cols = DT_S * np.arange(1, SENSE_TICKS + 1, dtype=np.float64)
        # The current plan: states after each tick from plan_start (see _plan). Before the
        # first plan, a one-column plan holding the start state (parked, at rest).
        self.plan_start = 0
        self.plan_len = 0
        self.plan_j = -1  # column of the last tick taken from the plan
        self._col = 0  # column of the current tick (kept after the plan is committed)
        self._pv = np.zeros((n, 1))
        self._pd = np.zeros((n, 1))
        self._pxy = parked[:, :, None].copy()
        self._px, self._py = self._pxy
        self._pnext = np.zeros((n, 1), dtype=bool)
        self._plat = np.zeros((n, 1))
        self._no_next = np.zeros(n, dtype=bool)
        self.candidates = np.zeros(0, dtype=np.int64)
        self.candidate_list: list[int] = []  # the same, as Python ints
        self._candidate_rows: list[tuple[int, list[float], list[float]]] = []
        self.candidates_ref: tuple[float, float] | None = None

    # -- the current tick's state: views of the plan's current column --------------------------

    @property
    def v(self) -> np.ndarray:
        """Speed of each car (m/s) at the current tick (writable view)."""
        return self._pv[:, self._col]

    @property
    def _xy(self) -> np.ndarray:
        """Positions (2, n) at the current tick (writable view); x and y are its rows."""
        return self._pxy[:, :, self._col]

    @property
    def x(self) -> np.ndarray:
        return self._pxy[0, :, self._col]

    @property
    def y(self) -> np.ndarray:
        return self._pxy[1, :, self._col]

    @property
    def j_next(self) -> np.ndarray:
        """Whether each car is on its next chord at the current tick (none once committed: the
        commit makes the next chord the current one)."""
        return self._pnext[:, self._col] if self.plan_len else self._no_next

    # -- geometry ---------------------------------------------------------------------------

    def _chord(self, j: np.ndarray, k: np.ndarray, lat: np.ndarray) -> tuple[np.ndarray, ...]:
        t = self.track
        ax = t.x[j] + t.nx[j] * lat
        ay = t.y[j] + t.ny[j] * lat
        dx = t.x[k] + t.nx[k] * lat - ax
        dy = t.y[k] + t.ny[k] * lat - ay
        length = np.hypot(dx, dy)
        return ax, ay, dx / length, dy / length, length

    def _refresh_chords(self, idx: np.ndarray) -> None:
        # The same arithmetic as _chord, on stacked (2, len(idx)) arrays; the end of the current
        # chord is the start of the next one.
        n_wp = self.n_wp
        k = self.k[idx] % n_wp
        lat = self.lat[idx]
        txy, tnxy = self._track_xy, self._track_nxy
        prev_k, next_k = (k - 1) % n_wp, (k + 1) % n_wp
        p0 = txy[:, prev_k] + tnxy[:, prev_k] * lat
        p1 = txy[:, k] + tnxy[:, k] * lat
        p2 = txy[:, next_k] + tnxy[:, next_k] * lat
        d1 = p1 - p0
        d2 = p2 - p1
        length = np.hypot(d1[0], d1[1])
        length2 = np.hypot(d2[0], d2[1])
        self._a[:, idx] = p0
        self._u[:, idx] = d1 / length
        self.length[idx] = length
        self._a2[:, idx] = p1
        self._u2[:, idx] = d2 / length2
        self.length2[idx] = length2

    def _next_chords(self, idx: np.ndarray) -> None:
        """_refresh_chords after k += 1 for idx: the old next chord (computed from the same
        waypoints and lat) becomes the current one, so only the new next chord is computed."""
        n_wp = self.n_wp
        self._a[:, idx] = self._a2[:, idx]
        self._u[:, idx] = self._u2[:, idx]
        self.length[idx] = self.length2[idx]
        k = self.k[idx] % n_wp
        next_k = (k + 1) % n_wp
        lat = self.lat[idx]
        txy, tnxy = self._track_xy, self._track_nxy
        p1 = txy[:, k] + tnxy[:, k] * lat
        d2 = txy[:, next_k] + tnxy[:, next_k] * lat - p1
        length2 = np.hypot(d2[0], d2[1])
        self._a2[:, idx] = p1
        self._u2[:, idx] = d2 / length2
        self.length2[idx] = length2

    def current_s_lat(self) -> tuple[np.ndarray, np.ndarray]:
        """Centreline s (m) and lateral offset (m) of every car at the current tick, read from
        the plan without committing it (parked cars: meaningless values; mask with active)."""
        t = self.track
        if self.plan_len:
            col = self._col
            d = self._pd[:, col]
            nxt = self._pnext[:, col]
            chord = np.where(nxt, self.k, self.k - 1) % self.n_wp
            frac = np.where(nxt, (d - self.length) / self.length2, d / self.length)
            lat = self.lat
            if self.changing and self._plat.shape[0] == self.n:
                lat = lat + self._plat[:, col]
        else:
            chord = (self.k - 1) % self.n_wp
            frac, lat = self.f, self.lat
        return t.s_cum[chord] + frac * t.seg_len[chord], lat

    def s_scales(self) -> tuple[np.ndarray, np.ndarray]:
        """(as follower, as leader) per car: bounds of s per metre driven (the centreline
        segment length over the lane chord's, traffic_safety), the largest for its own travel
        and the smallest for a leader's; the same for every car (see _scale_bounds)."""
        return self._scales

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
        self._refresh_chords(np.array([i]))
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
        lo, hi = safety.corridor_lo_hi(_append1(lat, ego_d_m), _append1(lat, ego_d_m))
        _, gap = safety.nearest_ahead(_append1(s_all, ego_s_m), lo, hi, self.n, t.max_s)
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
        # rng.choice(seq) draws exactly integers(0, len(seq)); the cheaper call keeps the stream.
        for _ in range(cfg.spawn_tries):
            lane = int(integers(3))
            if random() < 0.5:
                row = int(integers(0, n_behind))
                vmax_mph = 50.0 + 10.0 * float(random())
            else:
                row = n_behind + int(integers(0, n_ahead))
                vmax_mph = 50.0 - 10.0 * float(random())
            if not clear[row][lane]:
                continue
            self._place(i, int(wps[row]), 2.0 + 4.0 * lane, vmax_mph)
            return True
        return False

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
            s_b = _append1(s_b, ego_s)
            lo_b = _append1(lo_b, ego_d - EGO_HALF_WIDTH_M)
            hi_b = _append1(hi_b, ego_d + EGO_HALF_WIDTH_M)
            v_b = _append1(v_b, ego_v)
            sc_b = _append1(sc_b, 1.0)
        is_traffic = np.arange(s_b.size) < n_traffic
        # Spots as rows r * 3 + lane: every row's waypoint in each lane.
        n_rows = wps.size
        spot_wp = np.repeat(wps, 3)
        spot_lane = np.tile(np.arange(3), n_rows)
        spot_lat = lats[spot_lane]
        spot_s = t.s_cum[spot_wp]
        # Top speeds a row can draw (m/s): behind 50-60 MPH, ahead 40-50 MPH.
        behind_row = np.repeat(np.arange(n_rows) < n_behind, 3)
        v_fast = np.where(behind_row, 60.0, 50.0) / MPS_TO_MPH
        v_slow = np.where(behind_row, 50.0, 40.0) / MPS_TO_MPH
        m = safety.LATERAL_MARGIN_M
        band = (lo_b[None, :] < spot_lat[:, None] + HALF_WIDTH_M + m) & (
            spot_lat[:, None] - HALF_WIDTH_M < hi_b[None, :] + m
        )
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
            in_band = (ego_d - EGO_HALF_WIDTH_M < spot_lat + HALF_WIDTH_M + m) & (
                spot_lat - HALF_WIDTH_M < ego_d + EGO_HALF_WIDTH_M + m
            )
            behind_m = safety.wrap_m(spot_s - ego_s, t.max_s)
            for k in np.flatnonzero(in_band & (behind_m < safety.SAFE_RANGE_M)):
                ok[k] &= safety.ego_can_stop_behind(
                    float(behind_m[k]), float(v_slow[k]), ego_v, self.scale_lo
                )
        rows: list[list[bool]] = ok.reshape(n_rows, 3).tolist()
        return rows

    # -- per tick ---------------------------------------------------------------------------

    def step(self, tick: int) -> None:
        """One 0.02 s physics step of every car: read from the block plan, replanning at each
        SENSE_TICKS-aligned block (or after a spawn changed a car)."""
        if self.plan_j + 1 >= self.plan_len or tick != self.plan_start + self.plan_j + 1:
            self._plan(tick)
        j = self.plan_j + 1
        self.plan_j = self._col = j
        if j == self.plan_len - 1:
            self._commit(j)

    def _plan(self, tick: int) -> None:
        """States after each tick up to the end of the aligned block, in one vectorised pass.
        Within a block the acceleration is the one the throttle/brake law gives at its start
        (a 10 Hz controller; a modelling choice), the lateral drift of a lane change is linear."""
        m = SENSE_TICKS - tick % SENSE_TICKS
        v0 = self.v
        err = self.desired_mph - v0 * MPS_TO_MPH
        # Throttle gain 0.04 per MPH speeding up, 1 per MPH braking; clamped to [-1, 1].
        accel = np.where(err > 0.0, np.minimum(err * 0.04, 1.0) * self._accel_gain, 0.0)
        accel += np.maximum(np.minimum(err, 0.0), -1.0) * BRAKE_FULL_MPS2
        accel -= DRAG_PER_S * v0
        np.minimum(accel, self.safe_accel, out=accel)  # the braking rule (traffic_safety)
        cols = self._cols[:m]
        pv = v0[:, None] + accel[:, None] * cols[None, :]
        np.minimum(pv, self.vmax[:, None], out=pv)  # parked cars: vmax 0, so they stay
        np.maximum(pv, 0.0, out=pv)
        pd = (self.f * self.length)[:, None] + pv.cumsum(axis=1) * DT_S
        over = pd - self.length[:, None]
        on_next = over >= 0.0
        # Positions as (2, n, m): x and y in one pass.
        pxy = self._a[:, :, None] + self._u[:, :, None] * pd
        if on_next.any():
            pxy = np.where(on_next, self._a2[:, :, None] + self._u2[:, :, None] * over, pxy)
        plat = np.zeros((1, 1))
        if self.changing:
            gap = self.lat_target - self.lat
            reach = LANE_CHANGE_RATE_MPS * cols
            plat = np.minimum(np.maximum(gap[:, None], -reach[None, :]), reach[None, :])  # clip
            # Shift right of the chord direction (ux, uy) -> (uy, -ux).
            pxy[0] += plat * self.uy[:, None]
            pxy[1] -= plat * self.ux[:, None]
        self.plan_start, self.plan_len, self.plan_j = tick, m, -1
        self.candidates_ref = None
        self._pv, self._pd, self._pxy = pv, pd, pxy
        self._px, self._py = pxy
        self._pnext, self._plat = on_next, plat

    def near_candidates(self, x: float, y: float, radius_m: float) -> np.ndarray:
        """Cars that may come within radius_m of (x, y) during the rest of the current plan,
        provided (x, y) stays within SLACK_M of where it was at the first call for this plan."""
        ref = self.candidates_ref
        if ref is None or (ref[0] - x) ** 2 + (ref[1] - y) ** 2 > SLACK_M * SLACK_M:
            r = radius_m + SLACK_M
            dx = self._px - x
            dy = self._py - y
            near = (dx * dx + dy * dy).min(axis=1) <= r * r
            self.candidates = (near & self.active).nonzero()[0]
            self.candidate_list = self.candidates.tolist()
            # Each candidate's planned positions as plain floats, for cars_within.
            self._candidate_rows = [
                (i, self._px[i].tolist(), self._py[i].tolist()) for i in self.candidate_list
            ]
            self.candidates_ref = (x, y)
        return self.candidates

    def cars_within(self, x: float, y: float, radius_m: float) -> list[tuple[int, float, float]]:
        """(id, x, y) at the current tick of the active cars within radius_m of (x, y), which
        must stay within SLACK_M of the first point asked for during the current plan."""
        self.near_candidates(x, y, radius_m)
        rows = self._candidate_rows
        if not rows:
            return []
        col = self._col
        r2 = radius_m * radius_m
        out = []
        for i, xs, ys in rows:
            cx, cy = xs[col], ys[col]
            if not (cx - x) ** 2 + (cy - y) ** 2 > r2:
                out.append((i, cx, cy))
        return out

    def _commit(self, j: int) -> None:
        """Make the plan's column j the car state (f, k, lat, v) and drop the plan."""
        d = self._pd[:, j]
        self.f = d / self.length
        crossed = self._pnext[:, j].nonzero()[0]
        if crossed.size:
            over = d[crossed] - self.length[crossed]
            self.k[crossed] = (self.k[crossed] + 1) % self.n_wp
            self._next_chords(crossed)
            self.f[crossed] = over / self.length[crossed]
        if self.changing:
            shift = self._plat[:, j] if self._plat.shape[0] == self.n else np.zeros(self.n)
            moving = (np.abs(shift) > 0.0).nonzero()[0]
            if moving.size:
                dist = self.f[moving] * self.length[moving]
                self.lat[moving] += shift[moving]
                self._refresh_chords(moving)
                self.f[moving] = np.minimum(dist / self.length[moving], 0.999999)
            if (np.abs(self.lat_target - self.lat) < 1e-9).all():
                self.changing = False
        # v, x, y stay the views of column j (see the properties); j_next reads all False.
        self._col = j
        self.plan_len = 0
        self.plan_j = -1

    def _interrupt_plan(self) -> None:
        """Before a car is changed mid-block: commit the last tick taken from the plan."""
        if self.plan_len and 0 <= self.plan_j < self.plan_len - 1:
            self._commit(self.plan_j)
        self.plan_len, self.plan_j = 0, -1

    # -- sensing ----------------------------------------------------------------------------

    def sense(
        self, tick: int, ego_x: float, ego_y: float, ego_v: float, ego_s: float, ego_d: float
    ) -> None:
        """Forward raycast to the nearest body ahead, desired speeds and lane-change decisions."""
        act = self.active.nonzero()[0]
        na = act.size
        if na == 0:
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
        self.safe_accel = np.full(self.n, np.inf)
        s_all, lat_all = self.current_s_lat()
        s_b = np.empty(na + 1)
        s_b[:na] = s_all if every else s_all[act]
        s_b[na] = ego_s
        lo_b, hi_b = np.empty(na + 1), np.empty(na + 1)
        lat_target = self.lat_target if every else self.lat_target[act]
        lo_b[:na], hi_b[:na] = safety.corridor_lo_hi(lat_all if every else lat_all[act], lat_target)
        lo_b[na], hi_b[na] = ego_d - EGO_HALF_WIDTH_M, ego_d + EGO_HALF_WIDTH_M
        # The rule against every body ahead in the car's band (traffic_safety.pairs_ahead).
        rows_p, cols_p, gap_p = safety.pairs_ahead(
            s_b, lo_b, hi_b, na, self.track.max_s, na >= SORTED_SEARCH_CARS
        )
        scales: tuple[np.ndarray, np.ndarray] | None = None
        if rows_p.size:
            scales = self.s_scales()
            follow_scale, lead_scale = scales
            scale = np.ones(na + 1)
            scale[:na] = lead_scale if every else lead_scale[act]
            room = np.asarray(
                safety.room_m(gap_p, bv[cols_p], scale[cols_p], follow_scale[act[rows_p]])
            )
            limit = safety.max_safe_accel(bv[rows_p], room, SENSE_TICKS)
            self.safe_accel[act] = safety.min_per_row(rows_p, limit, na)
        blocked = follow | (~has_hit if cfg.spontaneous_lane_changes else False)
        any_blocked = bool(blocked.any())
        if any_blocked:
            ego = (ego_s, ego_d, ego_v)
            self._lane_decisions(tick, act, blocked, ego, s_all, lat_all, scales)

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
        cfg, t = self.config, self.track
        ego_s, ego_d, _ = ego
        to_wp = (1.0 - self.f[act]) * self.length[act]
        settled = np.abs(self.lat_target[act] - self.lat[act]) < 1e-9
        cand = (
            blocked
            & settled
            & (self.v[act] * MPS_TO_MPH > cfg.min_change_speed_mph)
            & (tick - self.last_change_tick[act] >= cfg.lane_change_min_steps)
            & (to_wp < cfg.waypoint_zone_m)
        )
        if not cand.any():
            return
        if scales is None:
            scales = self.s_scales()
        # Frenet of every active car, approximated on its chord (the lane test needs s and d).
        j = (self.k - 1) % self.n_wp
        car_s = t.s_cum[j] + self.f * t.seg_len[j]
        car_d = self.lat
        bodies = self._bodies(ego, s_all, lat_all, scales[1])
        # The cars in each lane, once: no car's lat changes in this loop (only lat_target).
        in_lane = {c: self.active & (np.abs(car_d - c) <= 2.0) for c in (2.0, 6.0, 10.0)}
        gap_m, ego_gap_m = cfg.lane_clear_gap_m, cfg.ego_clear_gap_m
        for i in act[cand]:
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
                if clear and not self._target_lane_safe(int(i), centre, bodies, scales):
                    clear = False
                if clear:
                    chosen = centre
                    break
            if chosen is None:
                self.clear_steps[i] = 0
                continue
            self.clear_steps[i] += SENSE_TICKS
            if self.clear_steps[i] > cfg.lane_clear_steps:
                self.lat_target[i] = chosen
                self.last_change_tick[i] = tick
                self.clear_steps[i] = 0
                self.changing = True
                lo, hi = bodies[1], bodies[2]
                lo[i] = min(lat_all[i], chosen) - HALF_WIDTH_M  # it now holds both lanes
                hi[i] = max(lat_all[i], chosen) + HALF_WIDTH_M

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
            ego_behind_m = float(safety.wrap_m(np.array(s_i - s_b[ego]), loop))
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

    # -- reporting --------------------------------------------------------------------------

    def directions(self) -> tuple[np.ndarray, np.ndarray]:
        """Unit heading of each car at the current tick (0 for parked cars)."""
        nxt = self.j_next
        return np.where(nxt, self.ux2, self.ux), np.where(nxt, self.uy2, self.uy)

    def velocities(self) -> tuple[np.ndarray, np.ndarray]:
        ux, uy = self.directions()
        return ux * self.v, uy * self.v

    def headings(self) -> np.ndarray:
        ux, uy = self.directions()
        return np.arctan2(uy, ux)
