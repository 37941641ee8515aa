"""End to end: the mock simulator drives the bridge over a real loopback websocket, whole laps.

Over the websocket (a subset, it is slow): keep-lane and rule-based, the generated and the
real map, 1 and 3 ticks per cycle. In-process (agent.rollout: the same telemetry model and
controller, minus the socket) a wider subset. Every lap must complete with zero incidents of
any kind; rule-based must average at least 41 MPH on udacity traffic (see the last test). The
full matrix (seeds 0-9, K = 1 and 3, both maps) is `python -m agent.rollout --matrix`, too long
for CI.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from agent.rollout import run_lap, total_incidents
from bridge.server import BackgroundServer
from bridge.settings import BridgeSettings
from lanechange.policies import make_controller_factory
from mock_sim.client import run_laps

pytestmark = pytest.mark.slow

SPEEDS: dict[str, list[float]] = {}


def _map(real: bool, request: pytest.FixtureRequest) -> Path | None:
    """The real map (skips when it is absent) or None for the generated one."""
    return request.getfixturevalue("real_map_path") if real else None


def _check_lap(lap: dict[str, Any], policy: str) -> None:
    assert lap["completed_lap"], lap
    assert lap["incidents"] == {k: 0 for k in lap["incidents"]}, lap["incidents"]
    assert lap["collisions"] == 0
    SPEEDS.setdefault(policy, []).append(float(lap["avg_speed_mph"]))


@pytest.mark.parametrize(
    ("policy", "real", "ticks", "seed"),
    [("rule-based", False, 3, 0), ("keep-lane", True, 1, 1)],
)
def test_lap_over_websocket(
    policy: str, real: bool, ticks: int, seed: int, request: pytest.FixtureRequest
) -> None:
    map_path = _map(real, request)
    factory = make_controller_factory(policy, map_path=map_path)
    with BackgroundServer(BridgeSettings(port=0), factory) as server:
        laps = run_laps(
            server.url,
            laps=1,
            seed=seed,
            traffic="udacity",
            map_path=map_path,
            ticks_per_cycle=ticks,
            max_wall_s=600.0,
        )
    _check_lap(laps[0], policy)


@pytest.mark.parametrize(
    ("policy", "real", "ticks", "seed"),
    [("rule-based", True, 1, 2), ("rule-based", True, 3, 5), ("keep-lane", False, 3, 3)],
)
def test_lap_in_process(
    policy: str, real: bool, ticks: int, seed: int, real_map_path: Path
) -> None:
    lap = run_lap(policy, real_map_path if real else None, "udacity", seed, ticks)
    assert total_incidents(lap) == 0
    _check_lap(lap, policy)


def test_rule_based_average_speed() -> None:
    speeds = SPEEDS.get("rule-based", [])
    if len(speeds) < 3:
        pytest.skip("needs the rule-based laps above (run the whole module)")
    # Round one's world gave 45+; the fixed world (issue 9: no unsafe spawns or merges; issue 10:
    # the whole-manoeuvre check) gave rule-based 42.5 +- 1.3 MPH over 20 real-map laps, and
    # round five's check (room to stop behind a car that may brake fully, far-lane cars that
    # may cut in) 41.6 +- 1.2 (README, Safety check: Table II, seed 5). These three laps gave
    # 44.2, 44.4 and 38.5 (the last is 39.4 on round four's planner too: a lap boxed in behind
    # slow traffic). The floor sits under that interval: it catches a check that refuses
    # (nearly) every change, which costs several MPH, not the noise of three laps.
    assert sum(speeds) / len(speeds) >= 41.0, speeds
