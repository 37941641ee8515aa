"""Hand-made scenes and telemetry for the agent tests."""

from __future__ import annotations

from planner.messages import Telemetry
from planner.scene import Scene, SceneCar

MPH = 1 / 2.23693629  # m/s per MPH


def car(
    id: int, lane: int, gap_m: float, speed_mph: float, ego_speed_mph: float = 40.0
) -> SceneCar:
    return SceneCar(
        id=id,
        lane=lane,
        s_m=1000.0 + gap_m,
        d_m=2.0 + 4.0 * lane,
        gap_m=gap_m,
        speed_mps=speed_mph * MPH,
        rel_speed_mps=(speed_mph - ego_speed_mph) * MPH,
    )


def scene(ego_lane: int = 1, ego_speed_mph: float = 40.0, cars: tuple[SceneCar, ...] = ()) -> Scene:
    return Scene(
        ego_s_m=1000.0,
        ego_d_m=2.0 + 4.0 * ego_lane,
        ego_speed_mps=ego_speed_mph * MPH,
        ego_lane=ego_lane,
        target_lane=ego_lane,
        lane_change_active=False,
        cars=cars,
        track_length_m=6945.554,
    )


def telemetry(
    x: float = 100.0,
    y: float = 50.0,
    yaw_deg: float = 0.0,
    speed_mph: float = 40.0,
    rows: tuple[tuple[float, ...], ...] = (),
) -> Telemetry:
    return Telemetry.model_validate(
        {
            "x": x,
            "y": y,
            "yaw": yaw_deg,
            "speed": speed_mph,
            "s": 100.0,
            "d": 6.0,
            "previous_path_x": [],
            "previous_path_y": [],
            "end_path_s": 0,
            "end_path_d": 0,
            "sensor_fusion": [list(r) for r in rows],
        }
    )
