"""Runs the compose stack's own commands as plain local processes: bridge, then mock-sim laps.

No Docker engine runs here, so the test takes each service's `command` from docker-compose.yml,
maps the container addresses onto loopback (the `bridge` host -> 127.0.0.1 on a free port, the
`/results` volume -> a temporary folder) and runs them as the containers would.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def local_command(command: list[str], port: int, results: Path) -> list[str]:
    mapped = []
    for part in command:
        part = part.replace("ws://bridge:4567", f"ws://127.0.0.1:{port}")
        part = part.replace("/results", str(results))
        mapped.append(part)
    if mapped[:2] == ["lanechange", "serve"]:
        # Inside a container the bridge binds 0.0.0.0; on a shared test machine, loopback only.
        mapped[mapped.index("--host") + 1] = "127.0.0.1"
        mapped[mapped.index("--port") + 1] = str(port)
    return [sys.executable, "-m", "lanechange", *mapped[1:]]


def wait_healthy(port: int, timeout_s: float) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/healthz", timeout=1) as reply:
                return json.load(reply)
        except OSError:
            time.sleep(0.2)
    raise AssertionError(f"bridge did not become healthy on port {port} within {timeout_s} s")


@pytest.mark.slow
def test_compose_commands_as_processes(tmp_path: Path) -> None:
    services = yaml.safe_load((ROOT / "docker-compose.yml").read_text())["services"]
    port = free_port()
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    bridge_cmd = local_command(services["bridge"]["command"], port, tmp_path)
    bridge = subprocess.Popen(bridge_cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env)
    try:
        health = wait_healthy(port, timeout_s=60)
        assert health["status"] == "ok"
        sim_cmd = local_command(services["mock-sim"]["command"], port, tmp_path)
        sim = subprocess.run(sim_cmd, capture_output=True, text=True, timeout=600, env=env)
        print(sim.stdout[-3000:])
        assert sim.returncode == 0, sim.stderr[-3000:]
        summary = json.loads((tmp_path / "summary.json").read_text())
        (lap,) = summary["laps"]
        assert lap["completed_lap"] is True
        assert lap["collisions"] == 0
        assert sum(lap["incidents"].values()) == 0, lap["incidents"]
        assert lap["avg_speed_mph"] > 40
        after = wait_healthy(port, timeout_s=10)
        assert after["frames_answered"] > 1000
    finally:
        bridge.terminate()
        try:
            output, _ = bridge.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            bridge.kill()
            output, _ = bridge.communicate()
    assert bridge.returncode == 0, output.decode(errors="replace")[-2000:]
    assert b"Traceback" not in output
