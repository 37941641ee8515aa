"""The live view without a browser: observers, the hub's latest-wins slots, origins, replay."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path
from typing import Any

import pytest
import websockets
from websockets.asyncio.client import connect

from bridge.replay import TraceError, load_trace
from bridge.server import BackgroundServer
from bridge.settings import BridgeSettings
from bridge.view import ViewController, ViewHub
from lanechange.cli import main
from lanechange.policies import load_track, make_controller_factory
from mock_sim.api import MockSim
from planner.actions import Action
from planner.lane_controller import LaneChangeController
from planner.messages import Telemetry
from planner.observer import Publisher
from tests.bridge.helpers import FixedController


class AlwaysChange:
    """Asks for a legal lane change at every decision (left, or right from the left lane): the
    safety check runs each time the car is settled in a lane."""

    def act(self, scene: Any) -> Action:
        return Action.LEFT if scene.ego_lane > 0 else Action.RIGHT


def drive(controller: Any, sim: MockSim, frames: int, ticks: int = 5) -> None:
    """Closed loop in-process: telemetry -> controller -> control -> physics."""
    for _ in range(frames):
        control = controller.on_telemetry(Telemetry.model_validate(sim.telemetry()))
        sim.apply_control(control.next_x, control.next_y)
        sim.advance(ticks)


# ---- the observer interface -----------------------------------------------------------------


def test_publisher_builds_nothing_without_subscribers() -> None:
    publisher = Publisher()
    calls: list[int] = []

    def build() -> dict[str, Any]:
        calls.append(1)
        return {"n": len(calls)}

    publisher.publish("x", build)
    assert calls == [] and not publisher.watched
    seen: list[tuple[str, dict[str, Any]]] = []
    publisher.subscribe(lambda topic, snap: seen.append((topic, snap)))
    publisher.publish("x", build)
    assert calls == [1] and seen == [("x", {"n": 1})]


def test_a_failing_observer_is_dropped_and_never_reaches_the_planner() -> None:
    publisher = Publisher()

    def broken(topic: str, snapshot: dict[str, Any]) -> None:
        raise RuntimeError("boom")

    publisher.subscribe(broken)
    publisher.publish("x", dict)  # must not raise
    assert not publisher.watched


def test_controller_publishes_decisions_and_safety_only_while_watched() -> None:
    track = load_track(None)
    sim = MockSim(seed=3, traffic="dense", start="scattered")
    controller = LaneChangeController(track, AlwaysChange())
    drive(controller, sim, 100)  # nobody watches: nothing is built
    assert controller.stats.decisions > 0
    seen: dict[str, list[dict[str, Any]]] = {"decision": [], "safety": []}
    controller.observers.subscribe(lambda topic, snap: seen[topic].append(snap))
    drive(controller, sim, 150)
    assert seen["decision"], "no decision published"
    assert {d["asked"] for d in seen["decision"]} <= {"LEFT", "RIGHT"}
    assert seen["safety"], "a lane change was asked but no safety check was published"
    check = seen["safety"][0]
    assert check["ego"] and all(len(p) == 2 for p in check["ego"])
    assert isinstance(check["safe"], bool)
    json.dumps(seen)  # plain JSON


def test_dqn_policy_publishes_q_values_and_the_grid() -> None:
    factory = make_controller_factory("rule-based-dqn")
    controller: Any = factory()
    seen: list[dict[str, Any]] = []
    controller.policy.observers.subscribe(lambda topic, snap: seen.append(snap))
    drive(controller, MockSim(seed=1), 80)
    assert seen
    assert len(seen[0]["q"]) == 3 and seen[0]["action"] in ("KEEP", "LEFT", "RIGHT")
    grid = seen[0]["grid"]
    assert len(grid) == 45 and all(len(row) == 3 for row in grid)
    assert any(0.0 < v < 1.0 for row in grid for v in row), "the ego is not in the grid"


# ---- the hub ----------------------------------------------------------------------------------


def test_a_viewer_that_does_not_read_keeps_only_the_latest_frame() -> None:
    async def scenario() -> tuple[str, int]:
        hub = ViewHub(max_hz=1e9)
        viewer = hub.attach(asyncio.get_running_loop())
        assert viewer is not None
        for i in range(100):
            hub.push({"type": "frame", "i": i})
        text = await viewer.next_frame()
        return text, viewer.dropped

    text, dropped = asyncio.run(scenario())
    assert json.loads(text)["i"] == 99
    assert dropped == 99


def test_several_viewers_each_get_every_frame_they_keep_up_with() -> None:
    async def scenario() -> list[list[int]]:
        hub = ViewHub(max_hz=1e9)
        viewers = [hub.attach(asyncio.get_running_loop()) for _ in range(3)]
        got: list[list[int]] = [[], [], []]
        for i in range(5):
            hub.push({"type": "frame", "i": i})
            for k, viewer in enumerate(viewers):
                assert viewer is not None
                got[k].append(json.loads(await viewer.next_frame())["i"])
        return got

    assert asyncio.run(scenario()) == [[0, 1, 2, 3, 4]] * 3


def test_the_hub_limits_the_frame_rate() -> None:
    now = [0.0]
    hub = ViewHub(max_hz=10.0, clock=lambda: now[0])
    assert not hub.due()  # nobody watches
    loop = asyncio.new_event_loop()
    try:
        hub.attach(loop)
        assert hub.due()
        hub.push({"type": "frame"})
        now[0] = 0.05
        assert not hub.due()
        now[0] = 0.1
        assert hub.due()
    finally:
        loop.close()


def test_view_controller_subscribes_only_while_somebody_watches() -> None:
    hub = ViewHub(max_hz=1e9)
    make = hub.wrap(make_controller_factory("rule-based-dqn"))
    wrapped = make()
    assert isinstance(wrapped, ViewController)
    inner: Any = wrapped.inner
    sim = MockSim(seed=2)
    drive(wrapped, sim, 30)
    assert not inner.observers.watched and not inner.policy.observers.watched
    assert hub.frames_pushed == 0
    loop = asyncio.new_event_loop()
    try:
        viewer = hub.attach(loop)
        assert viewer is not None
        drive(wrapped, sim, 60)
        assert inner.observers.watched and inner.policy.observers.watched
        frame = json.loads(viewer._latest or "{}")
        assert frame["type"] == "frame" and frame["ego"]["speed_mps"] > 0
        assert frame["path"] and frame["consumed"]
        assert frame["decisions"] and frame["decisions"][0]["q"] is not None
        assert frame["monitor"]["accel_mps2"] is not None
        assert frame["counters"]["frames"] == inner.stats.frames
        hub.detach(viewer)
        drive(wrapped, sim, 2)
        assert not inner.observers.watched
    finally:
        loop.close()


# ---- origins over a real socket ---------------------------------------------------------------


@pytest.fixture
def view_server() -> Any:
    hub = ViewHub()
    with BackgroundServer(BridgeSettings(port=0), hub.wrap(FixedController), view=hub) as server:
        yield server


async def _status_of(url: str, origin: str | None) -> int | str:
    try:
        async with connect(url, origin=origin, open_timeout=5):
            return "open"
    except websockets.InvalidStatus as error:
        return error.response.status_code


def test_view_websocket_accepts_only_its_own_origin(view_server: Any) -> None:
    own = view_server.http_url
    ws = view_server.url + "/view/ws"
    assert asyncio.run(_status_of(ws, own)) == "open"
    assert asyncio.run(_status_of(ws, "http://evil.example")) == 403
    assert asyncio.run(_status_of(ws, None)) == 403
    # The simulator's endpoint still refuses any Origin, the page's own included.
    assert asyncio.run(_status_of(view_server.sim_url, own)) == 403


def test_view_refuses_a_foreign_host_on_loopback(view_server: Any) -> None:
    # DNS rebinding: evil.example re-pointed at 127.0.0.1; its page's Origin matches its Host.
    import http.client

    port = int(view_server.http_url.rsplit(":", 1)[1])

    def status(host: str, origin: str | None) -> int:
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
        headers = {"Host": host} | ({"Origin": origin} if origin else {})
        conn.request("GET", "/view/info", headers=headers)
        code = conn.getresponse().status
        conn.close()
        return code

    assert status(f"evil.example:{port}", f"http://evil.example:{port}") == 403
    assert status(f"evil.example:{port}", None) == 403
    assert status(f"localhost:{port}", f"http://localhost:{port}") == 200
    assert status(f"127.0.0.1:{port}", None) == 200


def test_page_and_assets_are_served_from_the_package(view_server: Any) -> None:
    import urllib.error
    import urllib.request

    def get(path: str, method: str = "GET", origin: str | None = None) -> tuple[int, bytes, str]:
        request = urllib.request.Request(view_server.http_url + path, method=method)
        if origin:
            request.add_header("Origin", origin)
        try:
            with urllib.request.urlopen(request, timeout=5) as response:
                return response.status, response.read(), response.headers["content-type"]
        except urllib.error.HTTPError as error:
            return error.code, b"", ""

    status, body, kind = get("/")
    assert status == 200 and kind.startswith("text/html") and b"/view/view.js" in body
    assert b"http://" not in body and b"https://" not in body  # no CDN
    status, body, kind = get("/view/view.js")
    assert status == 200 and kind.startswith("text/javascript") and b"WebSocket" in body
    assert get("/view/info")[1] == b'{"mode": "live"}'
    assert get("/", "POST")[0] == 405
    assert get("/", origin="http://evil.example")[0] == 403
    assert get("/healthz")[0] == 200


# ---- traces and replay ------------------------------------------------------------------------


def _tick(t_s: float, **extra: Any) -> dict[str, Any]:
    ego = {"x_m": 1.0, "y_m": 2.0, "yaw_rad": 0.0, "speed_mps": 3.0, "s_m": 4.0, "d_m": 6.0}
    return {"tick": round(t_s / 0.02), "t_s": t_s, "ego": {**ego, "lane": 1.0}, "traffic": [],
            "incidents": {"collision": False}, **extra}  # fmt: skip


def _write(path: Path, records: list[dict[str, Any]], tail: str = "") -> Path:
    path.write_text("".join(json.dumps(r) + "\n" for r in records) + tail)
    return path


def test_replay_keeps_ten_frames_a_second_and_every_incident(tmp_path: Path) -> None:
    records = [_tick(round(0.02 * (k + 1), 2)) for k in range(100)]
    records[12]["incidents"] = {"collision": True}  # one tick only, between two kept frames
    records[0]["control"] = {"x": [1.0, 1.5, 2.0], "y": [2.0, 2.0, 2.0]}
    records[0]["path_i"] = 1
    replay = load_trace(_write(tmp_path / "t.jsonl", records))
    times = [f["t_s"] for f in replay.frames]
    assert times[0] == 0.02 and times[-1] == 2.0 and len(times) == 21
    assert replay.frames[-1]["incidents"] == {"collision": 1}
    assert any(f["incidents_now"] == ["collision"] for f in replay.frames)
    assert replay.frames[0]["path"] == [[1.5, 2.0], [2.0, 2.0]]


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        ("", "holds no ticks"),
        ("not json\n", ":1: not a JSON line"),
        ('{"tick": 1}\n', "not a `lanechange sim --trace` record"),
        ("[1, 2]\n", "not a `lanechange sim --trace` record"),
    ],
)
def test_bad_traces_are_one_line_errors(tmp_path: Path, content: str, expected: str) -> None:
    path = tmp_path / "bad.jsonl"
    path.write_text(content)
    with pytest.raises(TraceError, match=expected) as info:
        load_trace(path)
    assert "\n" not in str(info.value)


def test_a_trace_cut_short_by_a_killed_run_still_replays(tmp_path: Path) -> None:
    path = _write(tmp_path / "t.jsonl", [_tick(0.02), _tick(0.04)], tail='{"tick": 3, "t_')
    assert [f["t_s"] for f in load_trace(path).frames] == [0.02, 0.04]


def test_view_command_bad_trace_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["view", str(tmp_path / "missing.jsonl")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("lanechange view: error: cannot read") and "\n" not in err
    bad = tmp_path / "bad.jsonl"
    bad.write_text("{}\n")
    assert main(["view", str(bad)]) == 2
    assert "not a `lanechange sim --trace` record" in capsys.readouterr().err
    elsewhere = _write(tmp_path / "t.jsonl", [_tick(0.02, run={"map": "/nowhere/map.csv"})])
    assert main(["view", str(elsewhere)]) == 2
    assert "pass --map PATH" in capsys.readouterr().err


def test_motion_readings_match_the_planners_monitor() -> None:
    import numpy as np

    from bridge.view import MotionReadings
    from planner import limits

    # An accelerating drive around a 150 m curve: 1 + 11 windows of 10 points.
    t = np.arange(111) * limits.DT_S
    arc = 5.0 * t + 1.5 * t**2
    x, y = 150.0 * np.sin(arc / 150.0), 150.0 * (1.0 - np.cos(arc / 150.0))
    readings = MotionReadings()
    for k in range(0, 111, 7):  # consumed in uneven batches, as frames consume them
        readings.add(x[k : k + 7].tolist(), y[k : k + 7].tolist())
    report = limits.monitor(x, y, from_rest=False)
    assert readings.accel_mps2 == pytest.approx(report.accel[-1], rel=1e-9)
    assert readings.jerk_mps3 is not None
    assert abs(readings.jerk_mps3) == pytest.approx(report.jerk[-1], rel=1e-9)
    assert report.accel[-1] > 3.0  # the curve and the acceleration both count


def test_a_stalled_browser_socket_loses_frames_and_never_blocks_the_pusher() -> None:
    """A real socket that never reads: once its buffers are full, the server's send waits,
    the hub keeps replacing the one pending frame, and pushing never waits."""
    import base64
    import os
    import socket
    import time

    hub = ViewHub(max_hz=1e9)
    with BackgroundServer(BridgeSettings(port=0), FixedController, view=hub) as server:
        sock = socket.socket()
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        sock.connect(("127.0.0.1", server.port))
        key = base64.b64encode(os.urandom(16)).decode()
        sock.sendall(
            f"GET /view/ws HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\nUpgrade: websocket\r\n"
            f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
            f"Origin: {server.http_url}\r\n\r\n".encode()
        )
        deadline = time.monotonic() + 5.0
        while not hub.viewers and time.monotonic() < deadline:
            time.sleep(0.01)
        (viewer,) = hub.viewers
        big = {"type": "frame", "pad": "x" * 200_000}
        for _ in range(300):  # 60 MB offered, from another thread than the server's loop
            hub.push(big)
            time.sleep(0.002)
        sent = viewer.offered - viewer.dropped
        assert viewer.dropped > 0
        assert sent * 200_000 < 30_000_000, f"{sent} frames went into a socket nobody reads"
        sock.close()


def test_a_view_recording_replays_with_its_decisions(tmp_path: Path) -> None:
    path = tmp_path / "view.jsonl"
    with path.open("w") as record:
        hub = ViewHub(max_hz=1e9, record=record)  # recording alone counts as watching
        make = hub.wrap(make_controller_factory("rule-based-dqn"))
        for seed in (1, 2):  # two connections: the second's sim time starts at 0 again
            drive(make(), MockSim(seed=seed), 60)
    replay = load_trace(path)
    assert replay.track is not None and len(replay.track["lines"]) == 4
    times = [f["t_s"] for f in replay.frames]
    assert times == sorted(times) and len(times) == 120
    assert times[-1] > 1.5 * times[59]  # the second connection continues the timeline
    decided = [f for f in replay.frames if f["decisions"]]
    assert decided and decided[-1]["decisions"][0]["q"] is not None
    assert (
        decided[-1]["decisions"][0]["t_s"]
        <= decided[-1]["t_s"]
        < decided[-1]["decisions"][0]["t_s"] + 5
    )
    assert decided[-1]["q"]["grid"]


def test_serve_refuses_a_view_record_without_the_view(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["serve", "--no-view", "--view-record", "x.jsonl"]) == 2
    assert "drop --no-view" in capsys.readouterr().err
