"""The traffic state (mock_sim.traffic): per-car arrays, chord geometry and the block plan.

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

import numpy as np

from mock_sim.plan_kernel import commit_kernel, near_kernel, plan_kernel
from mock_sim.track import Track
from mock_sim.traffic_config import (
    ACCEL_FULL_MPS2,
    FEW_CROSSINGS,
    PARKED_LENGTH_M,
    SENSE_TICKS,
    SLACK_M,
    TrafficConfig,
    parking_positions,
)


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


def append1(values: np.ndarray, last: float | bool) -> np.ndarray:
    """np.append(values, last) for a 1-D float64 or bool array (the same result, without the
    Python-level overhead of np.append or of turning `last` into an array)."""
    if values.dtype == np.float64 or (values.dtype == np.bool_ and isinstance(last, bool)):
        out = np.empty(values.size + 1, dtype=values.dtype)
        out[:-1] = values
        out[-1] = last
        return out
    return np.concatenate((values, (last,)))


class TrafficState:
    """The traffic state: per-car arrays, chord geometry and the block plan (`step`)."""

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
        # Each waypoint's neighbours on the loop ((i - 1) % n_wp, (i + 1) % n_wp) for lookups.
        self._prev_wp = np.roll(np.arange(track.n), 1)
        self._next_wp = np.roll(np.arange(track.n), -1)
        self._next_wp_l: list[int] = self._next_wp.tolist()
        self._prev_wp_l: list[int] = self._prev_wp.tolist()
        self.scale_hi, self.scale_lo = _scale_bounds(track)
        self._scales = (np.full(n, self.scale_hi), np.full(n, self.scale_lo))
        self.changing = False
        self.next_check_tick = 0
        self._accel_gain = np.full(n, ACCEL_FULL_MPS2)
        # The braking rule's cap on each car's block acceleration (traffic_safety); inf: free.
        self.safe_accel = np.full(n, np.inf)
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
        self._spot_cache: dict[tuple[int, int, tuple[float, ...]], tuple[np.ndarray, ...]] = {}
        # mock_sim.traffic's constant inputs of sense_kernel, made at the first sense.
        self._sense_flags: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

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

    def frame_arrays(
        self,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, bool, np.ndarray, np.ndarray]:
        """What x, y, v, j_next and the chord directions read, for a compiled reader
        (mock_sim.frame_kernel): the plan's positions (2, n, columns) and speeds (n, columns),
        its next-chord flags, the current column, whether those flags apply (a plan is
        current; else j_next is all False), and the unit directions (2, n) of each car's
        chord and of its next one (rows: ux, uy and ux2, uy2)."""
        return self._pxy, self._pv, self._pnext, self._col, bool(self.plan_len), self._u, self._u2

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
        # chord is the start of the next one. The three waypoints of every car are gathered in
        # one pass (k is always in 0..n_wp-1).
        m = idx.size
        k = self.k[idx]
        lat = self.lat[idx]
        wps = np.concatenate((self._prev_wp[k], k, self._next_wp[k]))
        p = self._track_xy[:, wps] + self._track_nxy[:, wps] * np.concatenate((lat, lat, lat))
        d = p[:, m:] - p[:, : 2 * m]  # (p1 - p0, p2 - p1)
        length = np.hypot(d[0], d[1])
        u = d / length
        self._a[:, idx] = p[:, :m]
        self._u[:, idx] = u[:, :m]
        self.length[idx] = length[:m]
        self._a2[:, idx] = p[:, m : 2 * m]
        self._u2[:, idx] = u[:, m:]
        self.length2[idx] = length[m:]

    def _refresh_chord_one(self, i: int) -> None:
        """_refresh_chords for the single car i over plain floats: the same operations in the
        same order (np.hypot on two floats runs the loop it runs on arrays)."""
        t = self.track
        tx, ty, tnx, tny = t.xl, t.yl, t.nxl, t.nyl
        k = int(self.k[i])
        pk, nk = self._prev_wp_l[k], self._next_wp_l[k]
        lat = float(self.lat[i])
        p0x, p0y = tx[pk] + tnx[pk] * lat, ty[pk] + tny[pk] * lat
        p1x, p1y = tx[k] + tnx[k] * lat, ty[k] + tny[k] * lat
        p2x, p2y = tx[nk] + tnx[nk] * lat, ty[nk] + tny[nk] * lat
        d1x, d1y = p1x - p0x, p1y - p0y
        d2x, d2y = p2x - p1x, p2y - p1y
        length = float(np.hypot(d1x, d1y))
        length2 = float(np.hypot(d2x, d2y))
        a, u, a2, u2 = self._a, self._u, self._a2, self._u2
        a[0, i], a[1, i] = p0x, p0y
        u[0, i], u[1, i] = d1x / length, d1y / length
        self.length[i] = length
        a2[0, i], a2[1, i] = p1x, p1y
        u2[0, i], u2[1, i] = d2x / length2, d2y / length2
        self.length2[i] = length2

    def _next_chords(self, idx: np.ndarray) -> None:
        """_refresh_chords after k += 1 for idx: the old next chord (computed from the same
        waypoints and lat) becomes the current one, so only the new next chord is computed."""
        self._a[:, idx] = self._a2[:, idx]
        self._u[:, idx] = self._u2[:, idx]
        self.length[idx] = self.length2[idx]
        m = idx.size
        k = self.k[idx]
        lat = self.lat[idx]
        wps = np.concatenate((k, self._next_wp[k]))
        p = self._track_xy[:, wps] + self._track_nxy[:, wps] * np.concatenate((lat, lat))
        p1 = p[:, :m]
        d2 = p[:, m:] - p1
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
            chord = np.where(nxt, self.k, self._prev_wp[self.k])
            frac = np.where(nxt, (d - self.length) / self.length2, d / self.length)
            lat = self.lat
            if self.changing and self._plat.shape[0] == self.n:
                lat = lat + self._plat[:, col]
        else:
            chord = self._prev_wp[self.k]
            frac, lat = self.f, self.lat
        return t.s_cum[chord] + frac * t.seg_len[chord], lat

    def s_scales(self) -> tuple[np.ndarray, np.ndarray]:
        """(as follower, as leader) per car: bounds of s per metre driven (the centreline
        segment length over the lane chord's, traffic_safety), the largest for its own travel
        and the smallest for a leader's; the same for every car (see _scale_bounds)."""
        return self._scales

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
        pv, pd, on_next, pxy, plat = self._plan_arrays(tick)
        self.plan_start, self.plan_len, self.plan_j = tick, m, -1
        self.candidates_ref = None
        self._pv, self._pd, self._pxy = pv, pd, pxy
        self._px, self._py = pxy
        self._pnext, self._plat = on_next, plat

    def _plan_arrays(self, tick: int) -> tuple[np.ndarray, ...]:
        """_plan's arrays (pv, pd, on_next, pxy, plat) by mock_sim.plan_kernel."""
        return plan_kernel(
            self._pv,
            self._col,
            self.desired_mph,
            self._accel_gain,
            self.safe_accel,
            self.vmax,
            self.f,
            self.length,
            self._a,
            self._u,
            self._a2,
            self._u2,
            self.lat,
            self.lat_target,
            SENSE_TICKS - tick % SENSE_TICKS,
            self.changing,
        )

    def _near(self, x: float, y: float, r2: float) -> np.ndarray:
        """The active cars that come within sqrt(r2) of (x, y) during the plan (near_kernel)."""
        candidates: np.ndarray = near_kernel(self._pxy, self.active, x, y, r2)
        return candidates

    def near_candidates(self, x: float, y: float, radius_m: float) -> np.ndarray:
        """Cars that may come within radius_m of (x, y) during the rest of the current plan,
        provided (x, y) stays within SLACK_M of where it was at the first call for this plan."""
        ref = self.candidates_ref
        if ref is None or (ref[0] - x) ** 2 + (ref[1] - y) ** 2 > SLACK_M * SLACK_M:
            r = radius_m + SLACK_M
            self.candidates = self._near(x, y, r * r)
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
        ref = self.candidates_ref
        if ref is None or (ref[0] - x) ** 2 + (ref[1] - y) ** 2 > SLACK_M * SLACK_M:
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
        # The crossings by mock_sim.plan_kernel.commit_kernel; the numpy form where it declines
        # (a zero length, never on a real track).
        f, done = commit_kernel(
            self._pd,
            self._pnext,
            j,
            self.length,
            self.length2,
            self.k,
            self._next_wp,
            self._a,
            self._a2,
            self._u,
            self._u2,
            self.lat,
            self._track_xy,
            self._track_nxy,
        )
        if done:
            self.f = f
        else:
            self._commit_chords(j)
        if self.changing:
            shift = self._plat[:, j] if self._plat.shape[0] == self.n else np.zeros(self.n)
            moving = (np.abs(shift) > 0.0).nonzero()[0]
            if 0 < moving.size <= FEW_CROSSINGS:
                f, length, lat = self.f, self.length, self.lat
                for i in moving.tolist():  # the branch below, car by car (same arithmetic)
                    dist = float(f[i]) * float(length[i])
                    lat[i] = float(lat[i]) + float(shift[i])
                    self._refresh_chord_one(i)
                    f[i] = min(dist / float(length[i]), 0.999999)
            elif moving.size:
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

    def _commit_chords(self, j: int) -> None:
        """commit_kernel's work in numpy (the form it replaced): f, and the cars that crossed
        onto their next chord moved to it."""
        d = self._pd[:, j]
        self.f = d / self.length
        crossed = self._pnext[:, j].nonzero()[0]
        if 0 < crossed.size <= FEW_CROSSINGS:
            self._cross_few(crossed.tolist(), d)
        elif crossed.size:
            over = d[crossed] - self.length[crossed]
            self.k[crossed] = self._next_wp[self.k[crossed]]
            self._next_chords(crossed)
            self.f[crossed] = over / self.length[crossed]

    def _cross_few(self, cars: list[int], d: np.ndarray) -> None:
        """The crossing branch of _commit (k += 1, _next_chords, f from the overshoot) for a
        few cars, element by element: the same operations in the same order; np.hypot on two
        floats runs the loop it runs on arrays (tests/mock_sim/test_traffic_state.py)."""
        a, a2, u, u2 = self._a, self._a2, self._u, self._u2
        length, length2, k_all, f, lat_all = self.length, self.length2, self.k, self.f, self.lat
        t = self.track
        tx, ty, tnx, tny = t.xl, t.yl, t.nxl, t.nyl
        nxt = self._next_wp_l
        hypot = np.hypot
        for i in cars:
            over = float(d[i]) - float(length[i])
            k = nxt[int(k_all[i])]
            k_all[i] = k
            # The old next chord becomes the current one.
            a[0, i], a[1, i] = a2[0, i], a2[1, i]
            u[0, i], u[1, i] = u2[0, i], u2[1, i]
            new_length = float(length2[i])
            length[i] = new_length
            # The new next chord, k -> k + 1, at the car's lane offset.
            lat = float(lat_all[i])
            k2 = nxt[k]
            p1x, p1y = tx[k] + tnx[k] * lat, ty[k] + tny[k] * lat
            dx, dy = tx[k2] + tnx[k2] * lat - p1x, ty[k2] + tny[k2] * lat - p1y
            chord = float(hypot(dx, dy))
            a2[0, i], a2[1, i] = p1x, p1y
            u2[0, i], u2[1, i] = dx / chord, dy / chord
            length2[i] = chord
            f[i] = over / new_length

    def _interrupt_plan(self) -> None:
        """Before a car is changed mid-block: commit the last tick taken from the plan."""
        if self.plan_len and 0 <= self.plan_j < self.plan_len - 1:
            self._commit(self.plan_j)
        self.plan_len, self.plan_j = 0, -1

    # -- reporting --------------------------------------------------------------------------

    def directions(self) -> tuple[np.ndarray, np.ndarray]:
        """Unit heading of each car at the current tick (0 for parked cars)."""
        nxt = self.j_next
        return np.where(nxt, self.ux2, self.ux), np.where(nxt, self.uy2, self.uy)

    def velocity_rows(self) -> np.ndarray:
        """velocities() as one (2, n) array (rows vx, vy): the same products."""
        return np.where(self.j_next, self._u2, self._u) * self.v

    def velocities(self) -> tuple[np.ndarray, np.ndarray]:
        ux, uy = self.directions()
        return ux * self.v, uy * self.v

    def headings(self) -> np.ndarray:
        ux, uy = self.directions()
        return np.arctan2(uy, ux)
