"""A minimal ego-only simulator for planner tests: consumes points, rounds them, makes frames.

It follows PROTOCOL.md §4 for the ego (one point per tick, the last point never driven, the
path stored as float32 / 7 digits) and moves traffic at constant speed in its lane; it uses the
planner's own Track for s and d (these tests are about the planner, not about Frenet quirks).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from planner.actions import Action
from planner.config import PlannerConfig
from planner.lane_controller import Decision, LaneChangeController
from planner.limits import DT_S, MPS_TO_MPH, sim_round
from planner.messages import Telemetry
from planner.track import Track


@dataclass
class Car:
    id: int
    s_m: float
    d_m: float
    speed_mps: float


@dataclass
class EgoSim:
    track: Track
    x: float
    y: float
    cars: list[Car] = field(default_factory=list)
    path_x: list[float] = field(default_factory=list)
    path_y: list[float] = field(default_factory=list)
    speed_mps: float = 0.0
    visited_x: list[float] = field(default_factory=list)
    visited_y: list[float] = field(default_factory=list)
    ticks: int = 0

    @classmethod
    def at(cls, track: Track, s_m: float, d_m: float, cars: list[Car] | None = None) -> EgoSim:
        x, y = track.to_xy(s_m, d_m)
        sim = cls(track, float(x[0]), float(y[0]), cars or [])
        sim.visited_x.append(sim.x)
        sim.visited_y.append(sim.y)
        return sim

    def telemetry(self, speed_mps: float | None = None) -> Telemetry:
        s, d = self.track.to_frenet(self.x, self.y)
        rows = []
        for car in self.cars:
            cx, cy = self.track.to_xy(car.s_m, car.d_m)
            hx, hy = self.track.to_xy(car.s_m + 1.0, car.d_m)
            heading = np.arctan2(hy[0] - cy[0], hx[0] - cx[0])
            rows.append(
                [
                    car.id,
                    float(cx[0]),
                    float(cy[0]),
                    car.speed_mps * float(np.cos(heading)),
                    car.speed_mps * float(np.sin(heading)),
                    float(np.mod(car.s_m, self.track.max_s)),
                    car.d_m,
                ]
            )
        speed = self.speed_mps if speed_mps is None else speed_mps
        obj: dict[str, Any] = {
            "x": self.x,
            "y": self.y,
            "yaw": 0.0,
            "speed": speed * MPS_TO_MPH,
            "s": float(s[0]),
            "d": float(d[0]),
            "previous_path_x": list(self.path_x),
            "previous_path_y": list(self.path_y),
            "end_path_s": 0.0,
            "end_path_d": 0.0,
            "sensor_fusion": rows,
        }
        return Telemetry.model_validate(obj)

    def apply(self, next_x: tuple[float, ...], next_y: tuple[float, ...]) -> None:
        # The returned path starts one step ahead of the car: closest index 0, kept whole.
        self.path_x = sim_round(next_x).tolist()
        self.path_y = sim_round(next_y).tolist()

    def advance(self, ticks: int) -> None:
        for _ in range(ticks):
            if len(self.path_x) >= 2:
                nx, ny = self.path_x.pop(0), self.path_y.pop(0)
                self.speed_mps = float(np.hypot(nx - self.x, ny - self.y)) / DT_S
                self.x, self.y = nx, ny
            else:
                if self.path_x:
                    self.path_x.pop(0)
                    self.path_y.pop(0)
                self.speed_mps = 0.0
            self.visited_x.append(self.x)
            self.visited_y.append(self.y)
            for car in self.cars:
                car.s_m += car.speed_mps * DT_S
            self.ticks += 1


def drive(
    controller: LaneChangeController,
    sim: EgoSim,
    seconds: float,
    consumed: list[int] | int,
    start_speed_mps: float | None = None,
) -> None:
    """Closed loop for `seconds` of sim time; `consumed` ticks per cycle (cycled if a list)."""
    pattern = [consumed] if isinstance(consumed, int) else consumed
    k = 0
    first = True
    while sim.ticks < seconds / DT_S:
        tel = sim.telemetry(start_speed_mps if first else None)
        first = False
        control = controller.on_telemetry(tel)
        sim.apply(control.next_x, control.next_y)
        sim.advance(pattern[k % len(pattern)])
        k += 1


class AskOnce:
    """A policy that asks for one change (`action`), then keeps its lane."""

    def __init__(self, action: Action) -> None:
        self.action = action
        self.asked = False

    def act(self, scene: object) -> Action:
        if self.asked:
            return Action.KEEP
        self.asked = True
        return self.action


def first_decision(
    track: Track, ego_d_m: float, speed_mps: float, cars: list[Car], action: Action
) -> Decision:
    """Closed loop from s = 300 m, one tick a frame, until the controller's first decision,
    which AskOnce(action) answers: that decision (taken, or vetoed with its reason)."""
    sim = EgoSim.at(track, 300.0, ego_d_m, cars)
    controller = LaneChangeController(track, AskOnce(action), PlannerConfig())
    first = True
    while controller.last_decision is None and sim.ticks < 4.0 / DT_S:
        control = controller.on_telemetry(sim.telemetry(speed_mps if first else None))
        first = False
        sim.apply(control.next_x, control.next_y)
        sim.advance(1)
    decision = controller.last_decision
    assert decision is not None and decision.action_asked == action
    return decision
