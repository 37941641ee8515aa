"""Same-direction traffic (PROTOCOL.md §8) as a vectorised numpy state.

Model: each car drives the straight chord between two lane-shifted waypoints (wp + n*lat), as
the simulator's waypoint-seeking cars do (they cut chords, so d deviates a little on curves).
Per tick: first-order speed tracking with the simulator's throttle/brake gains, capped at
MaxSpeed, plus Unity drag. Every SENSE_TICKS ticks: the forward "raycast" to the nearest body
ahead (traffic or ego) with the unit bug (leader's m/s taken as the desired MPH), and the
blocked-car lane-change rule. Spawn/respawn cadence and placement as §8, seeded by an explicit
numpy Generator.

Invariant: arrays have one entry per reported car (ids 0..n-1); the hot path (`step`) has no
per-car Python loop; parked cars (never spawned) keep fixed off-road positions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from mock_sim.track import Track

DT_S = 0.02
MPS_TO_MPH = 2.23693629
SENSE_TICKS = 5  # sensing cadence; a modelling choice (the simulator senses every tick)
SENSOR_AHEAD_M = 2.03
RAY_LENGTH_M = 50.0  # [UNCONF] the scene's ray length is not readable
HALF_LENGTH_M = 4.47 / 2.0
HALF_WIDTH_M = 2.43 / 2.0
# Throttle 1 ~ this acceleration, brake 1 ~ this deceleration (WheelCollider, 2000 N m, 1000 kg:
# [UNCONF] values; with drag 0.1 they settle near 0.88 * MaxSpeed when unobstructed).
ACCEL_FULL_MPS2 = 8.0
BRAKE_FULL_MPS2 = 10.0
DRAG_PER_S = 0.1
LANE_CHANGE_RATE_MPS = 1.6  # lateral speed while changing lanes [UNCONF]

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
    lane_clear_gap_m: float = 20.0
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
        ahead_offsets=(2, 3, 4),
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


class Traffic:
    """The traffic state; `step` advances one tick, `sense` refreshes decisions."""

    def __init__(self, track: Track, config: TrafficConfig, rng: np.random.Generator) -> None:
        self.track = track
        self.config = config
        self.rng = rng
        n = config.n_cars
        self.n = n
        self.active = np.zeros(n, dtype=bool)
        self.k = np.ones(n, dtype=np.int64)  # target waypoint (chord from k-1 to k)
        self.f = np.zeros(n)  # fraction along the chord
        self.lat = np.full(n, 6.0)
        self.lat_target = np.full(n, 6.0)
        self.v = np.zeros(n)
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
        # spot, U = 0, L = inf, so every position formula gives the spot.
        self.px, self.py = parking_positions(n)
        self.ax, self.ay = self.px.copy(), self.py.copy()
        self.ax2, self.ay2 = self.px.copy(), self.py.copy()
        self.ux, self.uy = np.zeros(n), np.zeros(n)
        self.ux2, self.uy2 = np.zeros(n), np.zeros(n)
        self.length = np.full(n, np.inf)
        self.length2 = np.full(n, np.inf)
        self.x = self.px.copy()
        self.y = self.py.copy()
        self.changing = False
        self.next_check_tick = 0
        self._accel_gain = np.full(n, ACCEL_FULL_MPS2)
        self._cols = DT_S * np.arange(1, SENSE_TICKS + 1, dtype=np.float64)
        # The current plan: states after each tick from plan_start (see _plan).
        self.plan_start = 0
        self.plan_len = 0
        self.plan_j = -1  # column of the last tick taken from the plan
        self._pv = np.zeros((n, 1))
        self._pd = np.zeros((n, 1))
        self._px = self.x[:, None].copy()
        self._py = self.y[:, None].copy()
        self._pnext = np.zeros((n, 1), dtype=bool)
        self._plat = np.zeros((n, 1))
        self.j_next = np.zeros(n, dtype=bool)  # car is on its next chord at the current tick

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
        n_wp = self.track.n
        k = self.k[idx] % n_wp
        lat = self.lat[idx]
        ax, ay, ux, uy, length = self._chord((k - 1) % n_wp, k, lat)
        self.ax[idx], self.ay[idx], self.ux[idx], self.uy[idx] = ax, ay, ux, uy
        self.length[idx] = length
        ax, ay, ux, uy, length = self._chord(k, (k + 1) % n_wp, lat)
        self.ax2[idx], self.ay2[idx], self.ux2[idx], self.uy2[idx] = ax, ay, ux, uy
        self.length2[idx] = length

    def _place(self, i: int, waypoint: int, lat: float, vmax_mph: float) -> None:
        self._interrupt_plan()
        self.k[i] = (waypoint + 1) % self.track.n
        self.f[i] = 0.0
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
        self._refresh_chords(np.array([i]))
        self.x[i], self.y[i] = self.ax[i], self.ay[i]

    def scatter(self, ego_s_m: float) -> None:
        """Put every car on the road, spread evenly round the loop (benchmarks, RL resets)."""
        t = self.track
        order = self.rng.permutation(self.n)
        for rank, i in enumerate(order):
            s = (ego_s_m + 60.0 + rank * t.max_s / self.n) % t.max_s
            wp = int(np.searchsorted(t.s_cum, s, side="right") - 1)
            lane = int(self.rng.integers(3))
            self._place(int(i), wp, 2.0 + 4.0 * lane, 40.0 + 20.0 * float(self.rng.random()))
            self.v[i] = self.vmax[i] * 0.85

    # -- spawning ---------------------------------------------------------------------------

    def spawn_check(self, tick: int, ego_x: float, ego_y: float, ego_wp: int) -> None:
        """CarTraffic.Update at its random cadence: flag far cars, respawn 1-3 of the queue."""
        cfg = self.config
        far = np.hypot(self.x - ego_x, self.y - ego_y) > cfg.max_distance_m
        new_flags = np.flatnonzero(far & ~self.flagged)
        self.flagged[new_flags] = True
        self.queue.extend(int(i) for i in new_flags)
        count = int(self.rng.integers(*cfg.respawn_count))
        for _ in range(count):
            if not self.queue:
                break
            i = self.queue[0]
            if self._spawn(i, ego_wp):
                self.queue.pop(0)
            else:
                break
        self.next_check_tick = tick + int(self.rng.integers(*cfg.check_frames))

    def _spawn(self, i: int, ego_wp: int) -> bool:
        cfg, t, rng = self.config, self.track, self.rng
        others = self.active.copy()
        others[i] = False
        ox, oy = self.x[others], self.y[others]
        for _ in range(cfg.spawn_tries):
            lane = int(rng.integers(3))
            if rng.random() < 0.5:
                offset = int(rng.choice(cfg.behind_offsets))
                vmax_mph = 50.0 + 10.0 * float(rng.random())
            else:
                offset = int(rng.choice(cfg.ahead_offsets))
                vmax_mph = 50.0 - 10.0 * float(rng.random())
            wp = (ego_wp + offset) % t.n
            lat = 2.0 + 4.0 * lane
            sx, sy = t.x[wp] + t.nx[wp] * lat, t.y[wp] + t.ny[wp] * lat
            if ox.size and np.min(np.hypot(ox - sx, oy - sy)) <= cfg.spawn_clearance_m:
                continue
            self._place(i, wp, lat, vmax_mph)
            return True
        return False

    # -- per tick ---------------------------------------------------------------------------

    def step(self, tick: int) -> None:
        """One 0.02 s physics step of every car: read from the block plan, replanning at each
        SENSE_TICKS-aligned block (or after a spawn changed a car)."""
        if self.plan_j + 1 >= self.plan_len or tick != self.plan_start + self.plan_j + 1:
            self._plan(tick)
        j = self.plan_j + 1
        self.plan_j = j
        self.x = self._px[:, j]
        self.y = self._py[:, j]
        self.v = self._pv[:, j]
        self.j_next = self._pnext[:, j]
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
        cols = self._cols[:m]
        pv = v0[:, None] + accel[:, None] * cols[None, :]
        np.minimum(pv, self.vmax[:, None], out=pv)  # parked cars: vmax 0, so they stay
        np.maximum(pv, 0.0, out=pv)
        pd = (self.f * np.where(np.isfinite(self.length), self.length, 0.0))[:, None] + np.cumsum(
            pv, axis=1
        ) * DT_S
        over = pd - self.length[:, None]
        on_next = over >= 0.0
        if on_next.any():
            px = np.where(
                on_next,
                self.ax2[:, None] + self.ux2[:, None] * over,
                self.ax[:, None] + self.ux[:, None] * pd,
            )
            py = np.where(
                on_next,
                self.ay2[:, None] + self.uy2[:, None] * over,
                self.ay[:, None] + self.uy[:, None] * pd,
            )
        else:
            px = self.ax[:, None] + self.ux[:, None] * pd
            py = self.ay[:, None] + self.uy[:, None] * pd
        plat = np.zeros((1, 1))
        if self.changing:
            gap = self.lat_target - self.lat
            reach = LANE_CHANGE_RATE_MPS * cols
            plat = np.clip(gap[:, None], -reach[None, :], reach[None, :])
            # Shift right of the chord direction (ux, uy) -> (uy, -ux).
            px = px + plat * self.uy[:, None]
            py = py - plat * self.ux[:, None]
        self.plan_start, self.plan_len, self.plan_j = tick, m, -1
        self._pv, self._pd, self._px, self._py = pv, pd, px, py
        self._pnext, self._plat = on_next, plat

    def _commit(self, j: int) -> None:
        """Make the plan's column j the car state (f, k, lat, v) and drop the plan."""
        d = self._pd[:, j]
        self.v = self._pv[:, j].copy()
        finite = np.isfinite(self.length)
        self.f = np.where(finite, d / np.where(finite, self.length, 1.0), 0.0)
        crossed = np.flatnonzero(self._pnext[:, j])
        if crossed.size:
            over = d[crossed] - self.length[crossed]
            self.k[crossed] = (self.k[crossed] + 1) % self.track.n
            self._refresh_chords(crossed)
            self.f[crossed] = over / self.length[crossed]
        if self.changing:
            shift = self._plat[:, j] if self._plat.shape[0] == self.n else np.zeros(self.n)
            moving = np.flatnonzero(np.abs(shift) > 0.0)
            if moving.size:
                dist = self.f[moving] * self.length[moving]
                self.lat[moving] += shift[moving]
                self._refresh_chords(moving)
                self.f[moving] = np.minimum(dist / self.length[moving], 0.999999)
            if np.all(np.abs(self.lat_target - self.lat) < 1e-9):
                self.changing = False
        self.x = self._px[:, j].copy()
        self.y = self._py[:, j].copy()
        self.j_next = np.zeros(self.n, dtype=bool)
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
        act = np.flatnonzero(self.active)
        if act.size == 0:
            return
        cfg = self.config
        # Bodies: active cars plus the ego (last column).
        bx = np.append(self.x[act], ego_x)
        by = np.append(self.y[act], ego_y)
        bv = np.append(self.v[act], ego_v)
        ux, uy = self.ux[act], self.uy[act]
        sx = self.x[act] + ux * SENSOR_AHEAD_M
        sy = self.y[act] + uy * SENSOR_AHEAD_M
        rx = bx[None, :] - sx[:, None]
        ry = by[None, :] - sy[:, None]
        lon = rx * ux[:, None] + ry * uy[:, None]
        side = np.abs(rx * uy[:, None] - ry * ux[:, None])
        hit = (side < HALF_WIDTH_M + 0.3) & (lon > -HALF_LENGTH_M) & (lon < RAY_LENGTH_M)
        hit[np.arange(act.size), np.arange(act.size)] = False
        dist = np.where(hit, np.maximum(lon - HALF_LENGTH_M, 0.0), np.inf)
        j = np.argmin(dist, axis=1)
        hit_dist = dist[np.arange(act.size), j]
        has_hit = np.isfinite(hit_dist)
        lead_v = bv[j]
        avoid_range = np.where(has_hit, (self.vmax_mph[act] - lead_v) / 2.0, 10.0)
        follow = has_hit & (hit_dist < avoid_range)
        # The unit bug: the leader's m/s becomes the desired speed in MPH.
        lead_mph = lead_v if cfg.unit_bug else lead_v * MPS_TO_MPH
        self.desired_mph[act] = np.where(follow, lead_mph, self.vmax_mph[act])
        phase = self.noise_phase[act] + tick * DT_S * 0.7
        self._accel_gain[act] = ACCEL_FULL_MPS2 * (0.9 + 0.1 * (0.5 + 0.5 * np.sin(phase)))
        blocked = follow | (~has_hit if cfg.spontaneous_lane_changes else False)
        self._lane_decisions(tick, act, blocked, ego_s, ego_d)

    def _lane_decisions(
        self, tick: int, act: np.ndarray, blocked: np.ndarray, ego_s: float, ego_d: float
    ) -> None:
        cfg, t = self.config, self.track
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
        # Frenet of every active car, approximated on its chord (the lane test needs s and d).
        j = (self.k - 1) % t.n
        car_s = t.s_cum[j] + self.f * t.seg_len[j]
        car_d = self.lat
        for i in act[cand]:
            lane = round(float(self.lat[i] - 2.0) / 4.0)
            options = (1,) if lane in (0, 2) else (0, 2)
            chosen = None
            for target in options:
                centre = 2.0 + 4.0 * target
                near = self.active & (np.abs(car_d - centre) <= 2.0)
                near[i] = False
                clear = bool(np.all(np.abs(car_s[near] - car_s[i]) > cfg.lane_clear_gap_m))
                if abs(ego_d - centre) <= 3.0 and abs(ego_s - car_s[i]) <= cfg.lane_clear_gap_m:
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
