"""End to end: the mock simulator drives the bridge over a real loopback websocket, whole laps.

Over the websocket (a subset, it is slow): keep-lane and rule-based, the generated and the
real map, 1 and 3 ticks per cycle. In-process (agent.rollout: the same telemetry model and
controller, minus the socket) a wider subset. Every lap must complete with zero incidents of
any kind; rule-based must be clearly faster than keeping the lane (see the last test). The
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


# The three rule-based laps above, as (real map, ticks per frame, seed).
RULE_BASED_LAPS = [(False, 3, 0), (True, 1, 2), (True, 3, 5)]


def test_rule_based_beats_keeping_the_lane(real_map_path: Path) -> None:
    speeds = SPEEDS.get("rule-based", [])
    if len(speeds) < 3:
        pytest.skip("needs the rule-based laps above (run the whole module)")
    # What this guards: a check that refuses (nearly) every change drives like keep-lane. On
    # these laps (round fifteen, held frames on) keep-lane gives 38.6, 36.6 and 35.7 MPH,
    # rule-based 46.0, 45.3 and 38.4. One lap alone moves by 2 MPH or more whenever the planner
    # changes (16 paired real-map laps at 1 tick a frame, held frames against none: -0.12 +-
    # 0.53 MPH, a sd of 2.1 per lap; round seven's held frames gave the second lap 39.4), so
    # round six's floor of 41 MPH on the mean of three laps sat about one sd of that noise
    # under it. The gap to keep-lane is the thing itself: 6.3 MPH here.
    keep = [
        run_lap("keep-lane", real_map_path if real else None, "udacity", seed, ticks)
        for real, ticks, seed in RULE_BASED_LAPS
    ]
    keep_mph = sum(float(lap["avg_speed_mph"]) for lap in keep) / len(keep)
    rule_mph = sum(speeds) / len(speeds)
    assert rule_mph >= keep_mph + 2.0, (speeds, [lap["avg_speed_mph"] for lap in keep])
