"""What must hold of the traffic at every tick, as pure functions of state snapshots.

These are the checks of issue 9 ("traffic stays physical under any load"), written
independently of the model's own vectorised code (plain loops over the real boxes and a
geometric look-ahead strip), so the property tests compare the model against them:

1. `overlapping_pairs`: no two traffic cars' 4.47 x 2.43 m boxes overlap.
2. `braking_rule_breaches`: every traffic car can still stop behind each traffic car sharing
   its lane band ahead of it, braking fully while the car ahead brakes as hard as any car
   can. A spawn or lane change into space another car occupies or will soon occupy would
   break it, so this is how "refused into occupied space" is observed.
3. `free_cars` + `StopWatch.heads_not_speeding_up`: a car with nothing ahead of it within
   range (no body sharing its band within SAFE_RANGE_M and nothing in its look-ahead strip)
   that is below 0.7 of its top speed speeds up over the next control block (unless it has
   something ahead by the block's end: a car may respawn just ahead of it).
4. `StopWatch.unexplained_stops`: a car stopped longer than STOP_LIMIT_S must be queued
   (through a chain of stopped-or-slow leaders) behind the ego; and a stopped car whose leader
   has been moving for LEADER_MOVING_S must have started too.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mock_sim.monitors import car_corners, corners_overlap
from mock_sim.traffic import HALF_WIDTH_M, RAY_LENGTH_M, SENSE_TICKS, Traffic
from mock_sim.traffic_safety import (
    BRAKE_GUARANTEED_MPS2,
    LATERAL_MARGIN_M,
    SAFE_RANGE_M,
    room_m,
)

STOPPED_MPS = 0.05
STOP_LIMIT_S = 10.0
LEADER_MOVING_S = 2.0
DT_S = 0.02
RULE_TOLERANCE_M = 0.05  # discrete-time slack of the braking rule (well under MIN_GAP_M)
EGO_HALF_WIDTH_M = HALF_WIDTH_M + 0.5


@dataclass(frozen=True)
class Snapshot:
    """The traffic and the ego at one tick (active cars only; ids index the full arrays)."""

    tick: int
    ids: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    v: np.ndarray
    vmax: np.ndarray
    s: np.ndarray
    scale_follow: np.ndarray  # s per metre driven, bounds (Traffic.s_scales)
    scale_lead: np.ndarray
    lo: np.ndarray  # lateral band (both lanes while changing lanes)
    hi: np.ndarray
    ego_x: float
    ego_y: float
    ego_s: float
    ego_d: float
    ego_v: float
    loop_m: float


def snapshot(
    traffic: Traffic, tick: int, ego: tuple[float, float, float, float, float]
) -> Snapshot:
    """Read a Snapshot from a Traffic; ego = (x, y, s, d, speed)."""
    act = np.flatnonzero(traffic.active)
    s_all, lat_all = traffic.current_s_lat()
    target = traffic.lat_target
    lo = np.minimum(lat_all, target) - HALF_WIDTH_M
    hi = np.maximum(lat_all, target) + HALF_WIDTH_M
    return Snapshot(
        tick=tick,
        ids=act,
        x=traffic.x[act].copy(),
        y=traffic.y[act].copy(),
        heading=traffic.headings()[act],
        v=traffic.v[act].copy(),
        vmax=traffic.vmax[act].copy(),
        s=s_all[act],
        scale_follow=traffic.s_scales()[0][act],
        scale_lead=traffic.s_scales()[1][act],
        lo=lo[act],
        hi=hi[act],
        ego_x=ego[0],
        ego_y=ego[1],
        ego_s=ego[2],
        ego_d=ego[3],
        ego_v=ego[4],
        loop_m=traffic.track.max_s,
    )


def overlapping_pairs(snap: Snapshot) -> list[tuple[int, int]]:
    """Pairs of car ids whose boxes overlap (separating-axis test on the real boxes)."""
    out = []
    n = snap.ids.size
    boxes = [
        car_corners(float(snap.x[a]), float(snap.y[a]), float(snap.heading[a])) for a in range(n)
    ]
    for a in range(n):
        dx = snap.x[a + 1 :] - snap.x[a]
        dy = snap.y[a + 1 :] - snap.y[a]
        for off in np.flatnonzero(dx * dx + dy * dy < 6.0**2):
            b = a + 1 + int(off)
            if corners_overlap(boxes[a], boxes[b]):
                out.append((int(snap.ids[a]), int(snap.ids[b])))
    return out


def _pairs(snap: Snapshot) -> tuple[np.ndarray, np.ndarray]:
    """(shared, ahead): shared[a, b] when cars a and b share a lane band; ahead[a, b] the s
    distance from a forward to b along the loop."""
    m = LATERAL_MARGIN_M
    shared = (snap.lo[None, :] < snap.hi[:, None] + m) & (snap.lo[:, None] < snap.hi[None, :] + m)
    np.fill_diagonal(shared, False)
    ahead = (snap.s[None, :] - snap.s[:, None]) % snap.loop_m
    return shared, ahead


def braking_rule_breaches(snap: Snapshot) -> list[tuple[int, int, float]]:
    """(follower id, leader id, shortfall m) for every traffic pair sharing a band where the
    follower, braking fully, would stop past the leader's earliest possible rest point."""
    shared, ahead = _pairs(snap)
    near = shared & (ahead > 0.0) & (ahead < SAFE_RANGE_M)
    stop = snap.v**2 / (2.0 * BRAKE_GUARANTEED_MPS2)
    shortfall = stop[:, None] - room_m(
        ahead, snap.v[None, :], snap.scale_lead[None, :], snap.scale_follow[:, None]
    )
    bad = near & (shortfall > RULE_TOLERANCE_M)
    return [
        (int(snap.ids[a]), int(snap.ids[b]), float(shortfall[a, b])) for a, b in np.argwhere(bad)
    ]


def leaders(snap: Snapshot) -> tuple[np.ndarray, np.ndarray]:
    """Per car: index (in the snapshot) of the nearest body sharing its band ahead within
    SAFE_RANGE_M (-1 the ego, -2 nothing), and that body's speed."""
    shared, ahead = _pairs(snap)
    n = snap.ids.size
    m = LATERAL_MARGIN_M
    ego_lo, ego_hi = snap.ego_d - EGO_HALF_WIDTH_M, snap.ego_d + EGO_HALF_WIDTH_M
    ego_shared = (ego_lo < snap.hi + m) & (snap.lo < ego_hi + m)
    ego_ahead = (snap.ego_s - snap.s) % snap.loop_m
    gaps = np.where(shared & (ahead > 0.0), ahead, np.inf)
    gaps = np.concatenate(
        [gaps, np.where(ego_shared & (ego_ahead > 0.0), ego_ahead, np.inf)[:, None]], axis=1
    )
    j = np.argmin(gaps, axis=1) if n else np.zeros(0, dtype=np.int64)
    best = gaps[np.arange(n), j] if n else np.zeros(0)
    speeds = np.append(snap.v, snap.ego_v)[j] if n else np.zeros(0)
    lead = np.where(best < SAFE_RANGE_M, np.where(j == n, -1, j), -2)
    return lead, np.where(lead == -2, 0.0, speeds)


def _strip_hits(snap: Snapshot) -> np.ndarray:
    """Per car: whether any body (traffic or ego) lies in a 3 m wide strip up to the ray's
    length ahead of it along its heading (what a straight raycast could see)."""
    c, s = np.cos(snap.heading), np.sin(snap.heading)
    bx = np.append(snap.x, snap.ego_x)
    by = np.append(snap.y, snap.ego_y)
    xs = bx[None, :] - snap.x[:, None]
    ys = by[None, :] - snap.y[:, None]
    lon = xs * c[:, None] + ys * s[:, None]
    side = np.abs(-xs * s[:, None] + ys * c[:, None])
    hit = (lon > 0.0) & (lon < RAY_LENGTH_M + 4.0) & (side < 3.0)
    n = snap.ids.size
    hit[np.arange(n), np.arange(n)] = False
    return np.asarray(hit.any(axis=1))


def free_cars(snap: Snapshot) -> set[int]:
    """Ids of cars with nothing ahead: no leader in band, nothing in the look-ahead strip."""
    lead, _ = leaders(snap)
    free = (lead == -2) & ~_strip_hits(snap)
    return {int(i) for i in snap.ids[free]}


@dataclass
class StopWatch:
    """Per-car timers across snapshots for the time-based invariants (3 and 4)."""

    stopped_ticks: dict[int, int] = field(default_factory=dict)
    leader_moving_ticks: dict[int, int] = field(default_factory=dict)
    block_start: dict[int, tuple[float, float]] = field(default_factory=dict)  # id: (v, vmax)

    def update(self, snap: Snapshot) -> list[str]:
        """Feed the next tick's snapshot; returns the invariant breaches it shows."""
        problems: list[str] = []
        index = {int(i): a for a, i in enumerate(snap.ids)}
        if snap.tick % SENSE_TICKS == 0:
            free = free_cars(snap)
            problems += self.heads_not_speeding_up(snap, index, free)
            self.block_start = {
                i: (float(snap.v[index[i]]), float(snap.vmax[index[i]])) for i in free
            }
        problems += self.unexplained_stops(snap, index)
        return problems

    def heads_not_speeding_up(
        self, snap: Snapshot, index: dict[int, int], free_now: set[int]
    ) -> list[str]:
        """Cars free at the block's start and still free at its end that did not speed up. A
        car that has a leader by the end was allowed to slow: a car may respawn just ahead of
        it within the block (§8 keeps only 6 m between spawns and other cars; dense seed 68131:
        car 14 respawned 10 m ahead of car 1 one tick into the block)."""
        out = []
        for i, (v0, vmax) in self.block_start.items():
            a = index.get(i)
            if a is None or v0 >= 0.7 * vmax or i not in free_now:
                continue
            if not float(snap.v[a]) > v0:
                out.append(f"tick {snap.tick}: free car {i} did not speed up ({v0:.3f} m/s)")
        return out

    def unexplained_stops(self, snap: Snapshot, index: dict[int, int]) -> list[str]:
        out: list[str] = []
        stopped = {int(snap.ids[a]) for a in range(snap.ids.size) if snap.v[a] < STOPPED_MPS}
        self.stopped_ticks = {i: self.stopped_ticks.get(i, 0) + 1 for i in stopped}
        moving_leader: dict[int, int] = {}
        if not stopped:
            self.leader_moving_ticks = moving_leader
            return out
        lead_of, lead_speed = leaders(snap)
        for i in stopped:
            a = index[i]
            if lead_of[a] != -2 and lead_speed[a] > 0.5:
                moving_leader[i] = self.leader_moving_ticks.get(i, 0) + 1
                if moving_leader[i] * DT_S > LEADER_MOVING_S:
                    out.append(f"tick {snap.tick}: car {i} stays stopped behind a moving leader")
            if self.stopped_ticks[i] * DT_S > STOP_LIMIT_S and not _queued_behind_ego(
                snap, lead_of, a
            ):
                out.append(f"tick {snap.tick}: car {i} stopped > {STOP_LIMIT_S} s, no ego ahead")
        self.leader_moving_ticks = moving_leader
        return out


def _queued_behind_ego(snap: Snapshot, lead_of: np.ndarray, a: int) -> bool:
    """Whether the chain of leaders from car a, all stopped or slow, ends at the ego."""
    seen = {a}
    while True:
        lead = int(lead_of[a])
        if lead == -1:
            return True
        if lead == -2 or lead in seen or snap.v[lead] > 1.0:
            return False
        seen.add(lead)
        a = lead
