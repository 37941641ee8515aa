"""What the controller remembers about the other cars between frames: lateral speeds, whose
speed is uncertain, and who is braking hard.

Telemetry gives no lateral speed: a car's d' is its d change over at least
`lateral_speed_window_s` of sim time (shorter windows are noise). A car's speed is uncertain
when it is new in the scene, when it changes faster than SPEED_CHANGE_MPS2, or when it is
slower than any free traffic car cruises (it is held up and may speed up). The safety check
(planner/manoeuvre.py) and the cut-in rule read these; a car that leaves the scene is
forgotten. A car slowing harder than HARD_BRAKING_MPS2 over the window is braking: ahead of
us it lifts the limit on our braking in front of a close follower (planner.lane_controller).
"""

from __future__ import annotations

from planner.manoeuvre import SPEED_CHANGE_MPS2, TRAFFIC_MIN_CRUISE_MPS
from planner.scene import Scene
from planner.track import Track

RESPAWN_JUMP_M = 10.0  # a car farther than its speed allows from its last s was respawned
MAX_LATERAL_MPS = 5.0  # faster sideways than this is a respawn, not a lane change
HARD_BRAKING_MPS2 = 2.0  # slowing harder than this over the window is braking


class TrafficHistory:
    """Per-car references sampled every window, and the estimates derived from them.

    `lateral_speed`, `uncertain` and `braking` are updated in place (never rebound), so a
    reader may keep a reference to them.
    """

    def __init__(self) -> None:
        self.lateral_ref: dict[int, tuple[float, float, float]] = {}  # id -> (t, s, d)
        self.lateral_speed: dict[int, float] = {}
        self.speed_ref: dict[int, float] = {}  # id -> speed at the last window
        self.uncertain: set[int] = set()
        self.braking: set[int] = set()

    def update(self, scene: Scene, now_s: float, window_s: float, track: Track) -> None:
        """d' of every car, as its d change over at least `window_s` of sim time."""
        refs = self.lateral_ref
        cars = scene.cars
        seen = {c.id for c in cars}
        due_s = window_s - 1e-9  # once, not per car: most frames skip every car on it
        for c in cars:
            ref = refs.get(c.id)
            if ref is None:
                refs[c.id] = (now_s, c.s_m, c.d_m)
                self.lateral_speed[c.id] = 0.0
                self.speed_ref[c.id] = c.speed_mps
                self.uncertain.add(c.id)  # new: its speed has no history yet
                continue
            dt = now_s - ref[0]
            if dt < due_s:
                continue
            accel = (c.speed_mps - self.speed_ref.get(c.id, c.speed_mps)) / dt
            if accel < -HARD_BRAKING_MPS2:
                self.braking.add(c.id)
            else:
                self.braking.discard(c.id)
            dv = abs(accel)
            if dv > SPEED_CHANGE_MPS2 or c.speed_mps < TRAFFIC_MIN_CRUISE_MPS:
                self.uncertain.add(c.id)
            else:
                self.uncertain.discard(c.id)
            self.speed_ref[c.id] = c.speed_mps
            ds = abs(track.wrap_gap_m(c.s_m - ref[1]))
            vd = (c.d_m - ref[2]) / dt
            if ds > c.speed_mps * dt + RESPAWN_JUMP_M or abs(vd) > MAX_LATERAL_MPS:
                vd = 0.0  # respawned elsewhere
            self.lateral_speed[c.id] = vd
            refs[c.id] = (now_s, c.s_m, c.d_m)
        if len(refs) == len(seen):
            return  # every car remembered is in the scene (seen is a subset of refs)
        for gone in [i for i in refs if i not in seen]:
            del refs[gone]
            self.lateral_speed.pop(gone, None)
            self.speed_ref.pop(gone, None)
            self.uncertain.discard(gone)
            self.braking.discard(gone)
