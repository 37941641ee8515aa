"""The in-process API, the websocket client against the tests' reference server, determinism
between the two, reconnects and the protocol-checker messages (PROTOCOL.md §1-3, §6)."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from mock_sim.api import MockSim
from mock_sim.client import SIM_PATH, ClientOptions, SimClientError, last_run_stats, run_laps
from mock_sim.driver import LaneKeeper

SUMMARY_KEYS = {
    "avg_speed_mph",
    "lane_changes",
    "distance_m",
    "sim_time_s",
    "completed_lap",
    "collisions",
    "incidents",
}


def drive_api_lap(sim: MockSim, ticks_per_cycle: int = 5) -> dict:
    keeper = LaneKeeper(sim.track)
    consumed = 0
    while not sim.lap_completed and sim.ticks < 25_000:
        xs, ys = keeper.points(consumed)
        sim.apply_control(xs, ys)
        sim.advance(ticks_per_cycle)
        consumed += ticks_per_cycle
    return sim.lap_summary()


@pytest.mark.parametrize("use_real_map", [False, True])
def test_api_lap_with_a_lane_keeper(use_real_map: bool, request) -> None:
    map_path = request.getfixturevalue("real_map_path") if use_real_map else None
    sim = MockSim(map_path, n_cars=1)
    summary = drive_api_lap(sim)
    assert set(summary) >= SUMMARY_KEYS
    assert summary["completed_lap"] and sim.lap_completed
    assert 6900 < summary["distance_m"] < 7100
    assert 44.0 < summary["avg_speed_mph"] < 45.5
    assert summary["incidents"]["max_accel"] == 0
    assert summary["incidents"]["speed_limit"] == 0
    assert summary["incidents"]["out_of_lane"] == 0
    assert summary["lane_changes"] == 0
    assert set(sim.incident_flags) == set(summary["incidents"])


def _lockstep_options(**kw) -> ClientOptions:
    lines: list[str] = []
    opt = ClientOptions(log=lines.append, stall_timeout_s=3.0, connect_timeout_s=3.0, **kw)
    opt.lines = lines  # type: ignore[attr-defined]
    return opt


def test_websocket_run_equals_api_run(ref_server_factory) -> None:
    server = ref_server_factory()
    ws_sim = MockSim(seed=5)
    opt = _lockstep_options(max_sim_s_per_lap=30.0)
    laps = run_laps(server.record.url, laps=1, options=opt, sim=ws_sim, max_wall_s=60)
    assert not laps[0]["completed_lap"] and "30 s of simulated" in laps[0]["end_reason"]
    ticks = ws_sim.ticks
    assert ticks > 1400
    rec = server.record
    # Lock-step K=1 with one null frame per cycle: data, null, data, null ...
    assert rec.null_frames >= rec.data_frames - 2
    assert rec.paths == [SIM_PATH]
    assert "origin" not in rec.headers[0] and rec.headers[0]["user-agent"] == "websocket-sharp/1.0"
    assert rec.pings >= 1 and rec.received[0].startswith('42["telemetry",{')
    # Same seed, same controls through the API: the same world.
    api_sim = MockSim(seed=5)
    for xs, ys in rec.controls_sent[:ticks]:
        api_sim.apply_control(xs, ys)
        api_sim.advance(1)
    assert api_sim.ticks == ticks
    assert api_sim.telemetry() == ws_sim.telemetry()
    assert api_sim.distance_m == ws_sim.distance_m


@pytest.mark.slow
def test_full_lap_over_the_wire_with_trace(ref_server_factory, tmp_path) -> None:
    server = ref_server_factory()
    trace = tmp_path / "trace.jsonl"
    laps = run_laps(
        server.record.url,
        laps=1,
        ticks_per_cycle=10,
        trace_path=trace,
        max_wall_s=120,
        options=_lockstep_options(),
    )
    assert len(laps) == 1 and laps[0]["completed_lap"]
    lines = trace.read_text().splitlines()
    assert len(lines) == round(laps[0]["sim_time_s"] / 0.02)
    first = json.loads(lines[0])
    assert {"tick", "ego", "traffic", "incidents"} <= set(first)


def test_reconnects_when_the_server_closes(ref_server_factory) -> None:
    server = ref_server_factory()
    server.close_after = 50
    sim = MockSim(seed=1)
    run_laps(
        server.record.url, options=_lockstep_options(max_sim_s_per_lap=4.0), sim=sim, max_wall_s=30
    )
    assert server.record.connections == 2
    assert sim.ticks >= 200
    assert last_run_stats()["reconnects"] == 1


@pytest.mark.parametrize(
    ("reply", "message"),
    [
        ('42["control",{"next_x":["909.9"],"next_y":[1128.67]}]', "not a number"),
        ('42["control",{"next_x":[NaN],"next_y":[1128.67]}]', "nan"),
        ('42["control",{"next_x":[909.9]}]', "without next_y"),
        ('42["steer",{}]', "unknown event"),
    ],
)
def test_stalls_like_the_simulator_and_says_why(ref_server_factory, reply, message) -> None:
    server = ref_server_factory(behaviour=lambda data, n: reply if n == 3 else None)
    opt = _lockstep_options()
    opt.stall_timeout_s = 0.5
    laps = run_laps(server.record.url, options=opt, max_wall_s=20)
    assert server.record.data_frames == 3  # nothing after the bad reply
    assert "stall" in laps[-1]["end_reason"]
    stall_lines = [line for line in opt.lines if "would stall" in line]  # type: ignore[attr-defined]
    assert len(stall_lines) == 1 and message in stall_lines[0].lower()


def test_manual_null_drops_the_connection_and_reconnects(ref_server_factory) -> None:
    server = ref_server_factory(behaviour=lambda data, n: '42["manual",null]' if n == 3 else None)
    opt = _lockstep_options(max_sim_s_per_lap=2.0)
    run_laps(server.record.url, options=opt, max_wall_s=20)
    assert server.record.connections == 2
    assert any("drops the connection" in line for line in opt.lines)  # type: ignore[attr-defined]


def test_manual_to_every_data_frame_is_reported(ref_server_factory) -> None:
    server = ref_server_factory(behaviour=lambda data, n: '42["manual",{}]')
    opt = _lockstep_options(manual_only_limit=200)
    laps = run_laps(server.record.url, options=opt, max_wall_s=20)
    assert "never sends control" in laps[-1]["end_reason"]
    assert server.record.data_frames == 1  # the data frame on open, then only nulls


def test_unreachable_server_is_a_clear_error() -> None:
    opt = ClientOptions(connect_timeout_s=0.3, log=lambda line: None)
    start = time.monotonic()
    with pytest.raises(SimClientError, match=r"server not reachable at ws://127\.0\.0\.1:9/"):
        run_laps("ws://127.0.0.1:9", options=opt)
    assert time.monotonic() - start < 10


def test_api_ground_truth_helpers() -> None:
    sim = MockSim(n_cars=1)
    assert sim.sim_time_s == 0.0 and not sim.lap_completed and sim.collisions == 0
    assert not sim.ego_collided_since_last_check()
    sim.advance(10)
    assert sim.sim_time_s == pytest.approx(0.2)
    assert set(sim.ego_state()) >= {"x_m", "y_m", "speed_mps", "s_m", "d_m"}


def test_world_names_the_car_it_touched() -> None:
    # Car 2 placed on the ego (which stands still at the start): the contact latches its id.
    sim = MockSim(n_cars=3, start="scattered", seed=1)
    world = sim.world
    assert world.last_collider is None
    tr = world.traffic
    tr._interrupt_plan()
    k = int(np.argmin(np.hypot(world.track.x - world.x, world.track.y - world.y)))
    spots = [((k + dk) % world.track.n, f / 50.0) for dk in (-1, 0) for f in range(50)]

    def miss_m(spot: tuple[int, float]) -> float:
        tr._place(2, spot[0], world.d, 50.0, spot[1])
        return float(np.hypot(tr.x[2] - world.x, tr.y[2] - world.y))

    waypoint, frac = min(spots, key=miss_m)
    tr._place(2, waypoint, world.d, 50.0, frac)
    assert miss_m((waypoint, frac)) < 1.0
    tr.v[2] = 0.0
    sim.apply_control([], [])
    sim.advance(1)
    assert sim.ego_collided_since_last_check()
    assert world.last_collider == 2
