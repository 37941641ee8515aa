"""The deployment fixes of issue 14, checked on the files and on the commands run as processes.

No Docker engine runs here. Read-only mounts are made the way Docker makes them, with a
read-only bind mount in a private mount namespace (`unshare -m`, as root); a non-root run uses
a folder without write permission instead.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml

from tests.deploy.test_files import compose, dockerfile_instructions
from tests.deploy.test_stack_processes import free_port, wait_healthy

ROOT = Path(__file__).resolve().parents[2]
RunReadOnly = Callable[[list[str], Path, dict[str, str]], subprocess.CompletedProcess[str]]


def clean_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("LANECHANGE_")}
    env.pop("MPLCONFIGDIR", None)
    env.pop("XDG_CONFIG_HOME", None)
    env["PYTHONUNBUFFERED"] = "1"
    env.update(extra)
    return env


# ---- the files --------------------------------------------------------------------------------
def test_healthcheck_follows_the_recorded_port_and_sets_runtime_dirs_on_tmp() -> None:
    rows = dockerfile_instructions()
    health = next(rest for kw, rest in rows if kw == "HEALTHCHECK")
    assert "4567" not in health and "lanechange.healthcheck" in health
    env = " ".join(rest for kw, rest in rows if kw == "ENV")
    assert "LANECHANGE_HEALTH_FILE=/tmp/" in env and "MPLCONFIGDIR=/tmp/" in env


def test_only_the_bridge_runs_the_bridge_healthcheck() -> None:
    for name, service in compose()["services"].items():
        check = service.get("healthcheck", {})
        if service["command"][:2] == ["lanechange", "serve"]:
            assert "lanechange.healthcheck" in " ".join(check["test"]), name
        else:
            # Without its own entry a service inherits the image's bridge probe.
            assert check, f"{name} would inherit the image's HEALTHCHECK"
            assert check.get("disable") is True or "lanechange.healthcheck" not in " ".join(
                check.get("test", [])
            ), name


def test_every_service_rotates_its_logs_and_none_uses_host_networking() -> None:
    for name, service in compose()["services"].items():
        logging = service["logging"]
        assert logging["driver"] == "json-file", name
        assert logging["options"]["max-size"] and int(logging["options"]["max-file"]) >= 2
        assert service.get("network_mode") != "host", name
    readme = (ROOT / "README.md").read_text()
    assert "--network host" in readme and "--host 127.0.0.1" in readme


def test_cluster_profile_has_a_head_and_scalable_workers_on_loopback_ports() -> None:
    services = compose()["services"]
    head, worker = services["ray-head"], services["ray-worker"]
    assert head["profiles"] == worker["profiles"] == ["cluster"]
    assert head["image"] == worker["image"] == services["bridge"]["image"]
    assert "127.0.0.1:8265:8265" in head["ports"]  # the dashboard
    assert all(str(p).startswith("127.0.0.1:") for p in head["ports"])
    assert "ports" not in worker and "container_name" not in worker  # --scale ray-worker=N
    assert worker["depends_on"]["ray-head"]["condition"] == "service_healthy"
    head_cmd, worker_cmd = head["command"][-1], worker["command"][-1]
    assert "ray start --head" in head_cmd and "--port 6379" in head_cmd
    assert "--address ray-head:6379" in worker_cmd
    for service in (head, worker):
        assert service["read_only"] is True and service["environment"]["RAY_AUTH_MODE"] == "token"


def test_ray_start_knows_every_flag_the_cluster_uses() -> None:
    ray = shutil.which("ray", path=str(Path(sys.executable).parent))
    if ray is None:
        pytest.skip("Ray is not installed (pip install '.[ray]')")
    help_text = subprocess.run(
        [ray, "start", "--help"], capture_output=True, text=True, timeout=120, check=True
    ).stdout
    for name in ("ray-head", "ray-worker"):
        command = compose()["services"][name]["command"][-1]
        flags = {part for part in command.replace(";", " ").split() if part.startswith("--")}
        start_flags = flags - {"--"}
        for flag in start_flags:
            assert flag in help_text, f"{name}: ray start has no {flag}"


def test_dependency_layer_does_not_depend_on_pyproject() -> None:
    rows = dockerfile_instructions()
    first_copy = next(rest for kw, rest in rows if kw == "COPY")
    assert "pyproject.toml" not in first_copy and "requirements" in first_copy
    dep_install = next(i for i, (kw, rest) in enumerate(rows) if kw == "RUN" and "-r " in rest)
    pyproject_copy = next(
        i for i, (kw, rest) in enumerate(rows) if kw == "COPY" and "pyproject.toml" in rest
    )
    assert dep_install < pyproject_copy
    assert "--no-deps" in next(rest for kw, rest in rows[pyproject_copy:] if kw == "RUN")
    sys.path.insert(0, str(ROOT / "docker"))
    try:
        import requirements
    finally:
        sys.path.pop(0)
    for name, text in requirements.expected().items():
        assert (ROOT / "docker" / name).read_text() == text + "\n", (
            f"docker/{name} is stale: run python docker/requirements.py"
        )


def test_ray_extra_is_pinned_and_make_test_installs_it() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    (ray,) = project["optional-dependencies"]["ray"]
    assert ray.startswith("ray") and "==" in ray
    assert ".[dev,ray]" in (ROOT / "Makefile").read_text()


# ---- the commands as processes ------------------------------------------------------------
def healthcheck_command(where: str) -> list[str]:
    if where == "Dockerfile":
        health = next(rest for kw, rest in dockerfile_instructions() if kw == "HEALTHCHECK")
        command = yaml.safe_load(health[health.index("CMD") + 3 :].strip())
    else:
        command = compose()["services"]["bridge"]["healthcheck"]["test"][1:]
    assert command[0] == "python"
    return [sys.executable, *command[1:]]


@pytest.mark.parametrize("where", ["Dockerfile", "compose"])
def test_healthcheck_probes_a_bridge_on_a_non_default_port(where: str, tmp_path: Path) -> None:
    state = tmp_path / "serve.json"
    env = clean_env(LANECHANGE_HEALTH_FILE=str(state))
    check = healthcheck_command(where)
    before = subprocess.run(check, capture_output=True, text=True, env=env, timeout=60)
    assert before.returncode == 1 and len(before.stderr.strip().splitlines()) == 1
    port = free_port()
    assert port != 4567
    serve = subprocess.Popen(
        [sys.executable, "-m", "lanechange", "serve", "--policy", "keep-lane"],
        env={**env, "LANECHANGE_SERVE_PORT": str(port)},  # the port set the way compose would
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    try:
        wait_healthy(port, timeout_s=60)
        assert json.loads(state.read_text())["port"] == port
        healthy = subprocess.run(check, capture_output=True, text=True, env=env, timeout=60)
        assert healthy.returncode == 0, healthy.stderr
        assert f":{port}/healthz" in healthy.stdout
    finally:
        serve.terminate()
        serve.communicate(timeout=30)
    after = subprocess.run(check, capture_output=True, text=True, env=env, timeout=60)
    assert after.returncode == 1


def test_serve_warns_when_it_binds_every_interface(tmp_path: Path) -> None:
    from lanechange.healthcheck import probe_host, warn_if_wildcard

    assert probe_host("0.0.0.0") == "127.0.0.1" and probe_host("::") == "[::1]"
    assert probe_host("127.0.0.2") == "127.0.0.2"
    import logging

    records: list[logging.LogRecord] = []
    handler = logging.Handler()
    handler.emit = records.append  # type: ignore[method-assign]
    logging.getLogger("bridge").addHandler(handler)
    try:
        warn_if_wildcard("127.0.0.1")
        assert not records
        warn_if_wildcard("0.0.0.0")
        assert records and "--host 127.0.0.1" in records[0].getMessage()
    finally:
        logging.getLogger("bridge").removeHandler(handler)


@pytest.fixture
def run_read_only(tmp_path: Path) -> RunReadOnly:
    """Run a command with one folder mounted read-only (root) or made unwritable (non-root)."""
    if os.geteuid() != 0:

        def run_chmod(cmd: list[str], folder: Path, env: dict[str, str]) -> Any:
            folder.chmod(0o555)
            try:
                return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
            finally:
                folder.chmod(0o755)

        return run_chmod
    probe = tmp_path / "probe"
    probe.mkdir()
    script = 'mount --bind "$1" "$1" && mount -o remount,bind,ro "$1" "$1" && shift && exec "$@"'
    works = subprocess.run(
        ["unshare", "-m", "sh", "-c", script, "sh", str(probe), "sh", "-c", f"! touch {probe}/x"],
        capture_output=True,
        timeout=30,
    )
    if shutil.which("unshare") is None or works.returncode != 0:
        pytest.skip("root without mount namespaces: cannot make a read-only mount here")

    def run_unshare(cmd: list[str], folder: Path, env: dict[str, str]) -> Any:
        wrapped = ["unshare", "-m", "sh", "-c", script, "sh", str(folder), *cmd]
        return subprocess.run(wrapped, capture_output=True, text=True, env=env, timeout=300)

    return run_unshare


def lanechange(*args: str) -> list[str]:
    return [sys.executable, "-m", "lanechange", *args]


def test_read_only_output_mounts_fail_at_start_in_one_line(
    run_read_only: RunReadOnly, tmp_path: Path
) -> None:
    mount = tmp_path / "results"
    mount.mkdir()
    port = free_port()  # nothing listens: the sim must stop on the mount before connecting
    commands = {
        "--json": lanechange(
            "sim", "--url", f"ws://127.0.0.1:{port}", "--json", str(mount / "summary.json")
        ),
        "--out": lanechange("train", "--episodes", "1", "--out", str(mount / "train")),
        "--json ": lanechange("evaluate", "--episodes", "1", "--json", str(mount / "t.json")),
    }
    for option, command in commands.items():
        started = time.monotonic()
        done = run_read_only(command, mount, clean_env())
        lines = done.stderr.strip().splitlines()
        assert done.returncode == 2, done.stderr
        assert len(lines) == 1 and f"cannot write to {mount}" in lines[0], lines
        assert f"({option.strip()})" in lines[0]
        assert time.monotonic() - started < 60  # at start, not after a lap
    assert not any(mount.iterdir())


def test_read_only_home_gets_no_matplotlib_config_warning(
    run_read_only: RunReadOnly, tmp_path: Path
) -> None:
    home = tmp_path / "home"
    home.mkdir()
    out = tmp_path / "run"
    env = clean_env(HOME=str(home))
    # The setting reproduces the problem: matplotlib alone warns under this HOME ...
    plain = run_read_only(
        [
            sys.executable,
            "-c",
            "import matplotlib; matplotlib.use('Agg'); import matplotlib.pyplot",
        ],
        home,
        env,
    )
    assert "not a writable directory" in plain.stderr or "Matplotlib" in plain.stderr
    # ... and train (which writes the Fig. 5 PNG) does not.
    command = lanechange(
        "train", "--episodes", "1", "--max-steps", "3", "--no-progress", "--out", str(out)
    )
    done = run_read_only(command, home, env)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "Matplotlib" not in done.stderr and "writable" not in done.stderr, done.stderr
    assert (out / "training.png").stat().st_size > 0
