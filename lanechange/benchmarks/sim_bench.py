"""Mock simulator speed: simulated seconds per wall second, in-process, no planner.

One world, a constant-speed lane-keeping path (mock_sim.driver.LaneKeeper) sent every cycle,
traffic scattered on the road so every car is active from the first tick. Figures:
- sim_realtime_factor: 12 cars, 10 ticks per cycle (control + advance, no telemetry);
- sim_realtime_factor_200: the same with 200 cars;
- sim_cost_ratio_200_vs_12: wall cost per tick at 200 cars over that at 12 (target <= 10);
- sim_realtime_factor_dense: the dense profile (24 cars, closer spawns, more lane changes);
- sim_realtime_factor_telemetry_k1: 12 cars, telemetry + control every tick (the websocket
  lock-step workload, without the socket);
- sim_realtime_factor_direct_k1: the same with the in-process telemetry (telemetry_direct,
  what a closed-loop in-process lap uses).
"""

from __future__ import annotations

import time
from typing import Any


def _factor(
    n_cars: int | None,
    ticks: int,
    ticks_per_cycle: int,
    telemetry: bool,
    repeats: int,
    traffic: str = "udacity",
    direct: bool = False,
) -> float:
    from mock_sim.api import MockSim
    from mock_sim.driver import LaneKeeper

    best = 0.0
    for rep in range(repeats):
        sim = MockSim(traffic=traffic, n_cars=n_cars, start="scattered", seed=rep)
        driver = LaneKeeper(sim.track)
        consumed = 0
        start = time.perf_counter()
        while sim.ticks < ticks:
            if telemetry:
                sim.telemetry_direct() if direct else sim.telemetry()
            x, y = driver.points(consumed)
            sim.apply_control(x, y)
            sim.advance(ticks_per_cycle)
            consumed += ticks_per_cycle
        wall = time.perf_counter() - start
        best = max(best, sim.sim_time_s / wall)
    return best


def run(quick: bool) -> dict[str, Any]:
    ticks = 3000 if quick else 15000
    repeats = 1 if quick else 3
    f12 = _factor(12, ticks, 10, False, repeats)
    f200 = _factor(200, ticks // 3, 10, False, repeats)
    fdense = _factor(None, ticks, 10, False, repeats, traffic="dense")
    ftel = _factor(12, ticks // 5, 1, True, repeats)
    fdirect = _factor(12, ticks // 5, 1, True, repeats, direct=True)
    return {
        "sim_realtime_factor": round(f12, 1),
        "sim_realtime_factor_200": round(f200, 1),
        "sim_cost_ratio_200_vs_12": round(f12 / f200, 2),
        "sim_realtime_factor_dense": round(fdense, 1),
        "sim_realtime_factor_telemetry_k1": round(ftel, 1),
        "sim_realtime_factor_direct_k1": round(fdirect, 1),
    }


if __name__ == "__main__":
    print(run(quick=True))
