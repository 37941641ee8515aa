"""The live view in a real headless Chromium (Debian's `chromium`, driven by Playwright).

The mock simulator drives the bridge (in-process, a free port on 127.0.0.1) with the shipped
rule-based DQN while the page watches; then the server restarts on the same port and the page
must reconnect by itself; then a recorded trace is replayed and scrubbed. In CI (CI=true) a
missing browser is a failure, never a skip. Set LANECHANGE_VIEW_SCREENSHOT=PATH to keep the
live view's screenshot (docs/live_view.png was taken so).
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import shutil
import threading
from collections.abc import Iterator
from functools import cache
from pathlib import Path
from typing import Any

import pytest

from bridge.replay import ReplayApp, ReplayServer, load_trace
from bridge.server import BackgroundServer
from bridge.settings import BridgeSettings
from bridge.view import ViewHub
from lanechange.policies import load_track, make_controller_factory
from mock_sim.api import MockSim
from mock_sim.client import ClientOptions, run_laps_async
from planner.controller import ControllerFactory

IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
EGO_GREEN = (76, 175, 80)  # #4caf50 in view.js
WAIT_MS = 20_000


def _chromium() -> str | None:
    for candidate in (os.environ.get("LANECHANGE_CHROMIUM"), "chromium", "chromium-browser"):
        if candidate and shutil.which(candidate):
            return shutil.which(candidate)
    return None


def _unavailable(reason: str) -> None:
    if IN_CI:
        pytest.fail(f"{reason}: CI must run the browser tests (.ci/run installs chromium)")
    pytest.skip(reason)


@pytest.fixture(scope="module")
def browser(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    """A persistent Chromium context on a fresh profile directory."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _unavailable("playwright is not installed (pip install -e '.[dev]')")
    executable = _chromium()
    if executable is None:
        _unavailable("no chromium on PATH (Debian: apt-get install chromium)")
    profile = tmp_path_factory.mktemp("chromium-profile")
    with sync_playwright() as playwright:
        context = playwright.chromium.launch_persistent_context(
            str(profile),
            executable_path=executable,
            headless=True,
            args=CHROMIUM_FLAGS,
            viewport={"width": 1280, "height": 900},
        )
        try:
            yield context
        finally:
            context.close()


class Page:
    """A page with its console errors and uncaught exceptions collected."""

    def __init__(self, context: Any) -> None:
        self.page = context.new_page()
        self.errors: list[str] = []
        self.page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        self.page.on("pageerror", lambda e: self.errors.append(f"uncaught: {e}"))

    def state(self, key: str) -> Any:
        return self.page.evaluate(f"window.lanechangeView.{key}")

    def wait(self, condition: str) -> None:
        self.page.wait_for_function(condition, timeout=WAIT_MS)

    def pixel(self, selector: str, x: int, y: int) -> tuple[int, int, int]:
        rgba = self.page.evaluate(
            "([s, x, y]) => Array.from(document.querySelector(s).getContext('2d')"
            ".getImageData(x, y, 1, 1).data)",
            [selector, x, y],
        )
        return rgba[0], rgba[1], rgba[2]


@cache
def _factory() -> ControllerFactory:
    """The shipped rule-based DQN (track and model loaded once for the module)."""
    return make_controller_factory("rule-based-dqn")


def _bridge(port: int = 0) -> BackgroundServer:
    hub = ViewHub()
    return BackgroundServer(BridgeSettings(port=port), hub.wrap(_factory()), view=hub).start()


class Drive:
    """The mock simulator in its own thread and event loop, bounded in wall time; `stop()`
    ends it at once (it would otherwise keep retrying a server that went away)."""

    def __init__(self, url: str, trace: Path | None, wall_s: float) -> None:
        # Dense traffic spread along the road from the start: cars around the ego at once.
        sim = MockSim(traffic="dense", start="scattered", seed=4)
        options = ClientOptions(connect_timeout_s=10.0, stall_timeout_s=5.0, log=lambda _: None)
        self.loop = asyncio.new_event_loop()
        self.task = self.loop.create_task(
            run_laps_async(url, max_wall_s=wall_s, trace_path=trace, options=options, sim=sim)
        )
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        with contextlib.suppress(asyncio.CancelledError):
            self.loop.run_until_complete(self.task)
        self.loop.close()

    def stop(self, timeout_s: float = 10.0) -> None:
        if self.thread.is_alive():
            with contextlib.suppress(RuntimeError):  # the loop already finished
                self.loop.call_soon_threadsafe(self.task.cancel)
        self.thread.join(timeout_s)
        assert not self.thread.is_alive(), "the mock simulator did not stop"


def test_live_view_while_the_mock_simulator_drives_and_after_a_restart(
    browser: Any, tmp_path: Path
) -> None:
    server = _bridge()
    port = server.port
    try:
        view = Page(browser)
        view.page.goto(server.http_url + "/")
        sim = Drive(server.sim_url, None, wall_s=40.0)
        # A decision with its Q-values in the table, and the ego drawn at the camera's spot.
        view.wait("document.querySelectorAll('#decisions tr.decision').length > 0")
        view.wait("window.lanechangeView.frame && window.lanechangeView.frame.ego.speed_mps > 5")
        q_cells = view.page.locator("#decisions tr.decision td.q").all_inner_texts()
        assert q_cells and all(len(text.split(" / ")) == 3 for text in q_cells)
        assert "–" not in q_cells[0]
        assert view.page.locator("#q-values .q-row").count() == 3
        width, height = view.page.evaluate(
            "[document.getElementById('road').width, document.getElementById('road').height]"
        )
        assert view.pixel("#road", width // 2, round(height * 0.66)) == EGO_GREEN
        assert view.state("track.lines.length") == 4
        frames_before = view.state("framesReceived")
        assert frames_before >= 2
        if os.environ.get("LANECHANGE_VIEW_SCREENSHOT"):
            # For the README's picture only: give a safety check a few seconds to show up.
            with contextlib.suppress(Exception):
                view.page.wait_for_function(
                    "window.lanechangeView.frame.safety && window.lanechangeView.frame.t_s"
                    " - window.lanechangeView.frame.safety.t_s < 1.5",
                    polling=50,
                    timeout=15_000,
                )
        shot = tmp_path / "live_view.png"
        view.page.screenshot(path=str(shot))
        assert shot.stat().st_size > 10_000
        if os.environ.get("LANECHANGE_VIEW_SCREENSHOT"):
            shutil.copy(shot, os.environ["LANECHANGE_VIEW_SCREENSHOT"])
        assert view.errors == []

        # The server restarts on the same port: the page notices and reconnects by itself.
        server.stop()
        view.wait("window.lanechangeView.connected === false")
        server = _bridge(port)
        view.wait("window.lanechangeView.connected === true")
        assert view.state("reconnects") >= 1
        view.wait(f"window.lanechangeView.framesReceived > {frames_before}")
        # Only the refused reconnection attempts may have logged while the server was down.
        assert all("WebSocket connection" in e for e in view.errors), view.errors
        view.page.close()
    finally:
        server.stop()
        sim.stop()


@pytest.fixture(scope="module")
def recorded_trace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A few seconds of a run recorded by the mock simulator's --trace."""
    trace = tmp_path_factory.mktemp("trace") / "run.jsonl"
    server = _bridge()
    try:
        drive = Drive(server.sim_url, trace, wall_s=4.0)
        drive.thread.join(30.0)
        drive.stop()
    finally:
        server.stop()
    return trace


def test_replay_page_scrubs_to_a_given_time(browser: Any, recorded_trace: Path) -> None:
    replay = load_trace(recorded_trace)
    assert replay.end_s > 3.0, "the recorded run is too short to scrub"
    target_s = round(replay.end_s / 2, 1)
    expected = max(f["t_s"] for f in replay.frames if f["t_s"] <= target_s)
    with ReplayServer(ReplayApp(replay, load_track(None), recorded_trace.name)) as server:
        view = Page(browser)
        view.page.goto(server.url)
        view.wait("window.lanechangeView.replay !== null && window.lanechangeView.frame")
        assert view.state("frame.t_s") == replay.start_s
        view.page.locator("#timeline").fill(str(target_s))
        view.wait(f"window.lanechangeView.frame.t_s === {expected}")
        assert view.page.locator("#clock").inner_text() == f"t = {expected:.2f} s"
        width, height = view.page.evaluate(
            "[document.getElementById('road').width, document.getElementById('road').height]"
        )
        assert view.pixel("#road", width // 2, round(height * 0.66)) == EGO_GREEN
        # Play moves time forward; pause stops it.
        view.page.locator("#play").click()
        view.wait(f"window.lanechangeView.replayTime > {target_s + 0.3}")
        view.page.locator("#play").click()
        assert view.state("playing") is False
        assert view.errors == []
        view.page.close()
