"""What `lanechange sim --trace` keeps for the replay page: path, progress, monitors, set-up."""

from __future__ import annotations

import json

from mock_sim.api import MockSim
from mock_sim.client import ClientOptions, run_laps


def test_trace_keeps_the_path_the_monitor_readings_and_the_run(ref_server_factory, tmp_path):
    server = ref_server_factory()
    trace = tmp_path / "trace.jsonl"
    options = ClientOptions(log=lambda line: None, stall_timeout_s=3.0, max_sim_s_per_lap=3.0)
    run_laps(server.record.url, options=options, sim=MockSim(seed=2), trace_path=trace)
    records = [json.loads(line) for line in trace.read_text().splitlines()]
    assert [r["tick"] for r in records] == list(range(1, len(records) + 1))  # one per tick
    assert len(records) > 100
    first = records[0]
    assert first["run"]["map"].endswith(".csv") and first["run"]["traffic"] == "udacity"
    assert all("run" not in r for r in records[1:])
    controls = [r for r in records if "control" in r]
    assert controls[0] is first and len(controls) > 10  # a path per control, not per tick
    for r in records:
        assert set(r["monitor"]) == {"accel_mps2", "jerk_mps3"}
    # path_i indexes the last traced path: the point driven to is the ego's position.
    path = None
    for r in records:
        path = r.get("control", path)
        i = r["path_i"] - 1
        assert abs(path["x"][i] - r["ego"]["x_m"]) < 0.02
        assert abs(path["y"][i] - r["ego"]["y_m"]) < 0.02
