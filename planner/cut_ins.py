"""Cars that may start cutting into a lane we are moving into, before they move at all.

PROTOCOL.md §8: a traffic car changes lanes when the target lane tests clear, and its test
counts the ego only when the ego's d is within 3 m of the target lane's centre. So for the
first part of our change (and of a way back) the cars of the far lane do not see us, and
one alongside may steer into the lane we are entering: sweep laps rule-based-dqn 1006002
(dense, real map: a car alongside in lane 2 moved into lane 1 as we left lane 0) and random
7000063 (a car of lane 0 moved into lane 1 as we came back from lane 2). Whether it is
blocked (or, a raycast miss, changes lanes anyway: UNCONF) and how long its clear count has
run cannot be seen, so every car that could start is taken to start now, moving sideways at
TRAFFIC_LATERAL_MPS: the safety check then predicts it like a car already cutting in.

Pure function of the scene; planner/lane_controller.py passes its answer to the check as
lateral speeds.
"""

from __future__ import annotations

from collections.abc import Mapping

from planner.safety import CHANGING_LANES_MPS, lateral_destination_m
from planner.scene import LANE_COUNT, Scene, SceneCar, lane_centre_m, lane_of

MPH_TO_MPS = 0.44704
TRAFFIC_LATERAL_MPS = 2.0  # traffic moves sideways at about 1.6 m/s; a margin on top
MIN_CHANGE_SPEED_MPS = 15.0 * MPH_TO_MPS  # §8: a car changes lanes only above 15 MPH
SETTLED_M = 1.0  # a car this close to its lane centre, not moving sideways, may start
EGO_SEEN_M = 3.0  # §8: the ego counts in the clear test with |d - centre| within this
EGO_CLEAR_GAP_M = 20.0  # and within this in s
# §8's clear test wants no other car within 20 m in s in the target lane; the dense profile
# of the mock uses 10 m. The smaller gap counts more cars as free to start.
LANE_CLEAR_GAP_M = 10.0
LANE_BAND_M = 2.0  # a car with |d - centre| within this is in the lane for that test


def potential_cut_ins(
    scene: Scene, target: int, ego_d_m: float, lateral_speeds: Mapping[int, float]
) -> dict[int, float]:
    """id -> the lateral speed toward `target` lane's centre of every car of a lane beside it
    (not the ego's lane) that could start moving into it now."""
    centre = lane_centre_m(target)
    ego_lane = lane_of(ego_d_m)
    # The centres of the lanes beside the target, not the ego's: a car settled near one
    # (within SETTLED_M) is in that lane by lane_of too.
    side_centres = [
        lane_centre_m(lane)
        for lane in (target - 1, target + 1)
        if 0 <= lane < LANE_COUNT and lane != ego_lane
    ]
    ego_seen = abs(ego_d_m - centre) <= EGO_SEEN_M
    in_target: list[SceneCar] | None = None  # built when first needed
    out: dict[int, float] = {}
    for car in scene.cars:
        d = car.d_m
        for side_centre in side_centres:
            if abs(d - side_centre) <= SETTLED_M:
                break
        else:
            continue
        rate = lateral_speeds.get(car.id, 0.0)
        if abs(rate) >= CHANGING_LANES_MPS and lateral_destination_m(d, rate) == centre:
            continue  # already moving in: the check follows its own lateral speed
        # A car that has just arrived from the target lane still shows its old lateral speed,
        # and may turn back once its minimum time between changes has passed (PROTOCOL.md §8:
        # 2 s; dense: 1.2 s): adversarial 8500023 hit one that did, alongside, mid-change.
        if car.speed_mps <= MIN_CHANGE_SPEED_MPS:
            continue
        if ego_seen and abs(car.gap_m) <= EGO_CLEAR_GAP_M:
            continue  # it sees us: the lane is not clear for it
        if in_target is None:
            in_target = [c for c in scene.cars if abs(c.d_m - centre) <= LANE_BAND_M]
        gap = car.gap_m
        for other in in_target:
            if other.id != car.id and abs(other.gap_m - gap) <= LANE_CLEAR_GAP_M:
                break  # the target lane is not clear for it
        else:
            out[car.id] = TRAFFIC_LATERAL_MPS if centre > d else -TRAFFIC_LATERAL_MPS
    return out
