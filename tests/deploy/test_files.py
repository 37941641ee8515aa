"""Structure checks of the Dockerfile and docker-compose.yml (no Docker engine runs here)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from lanechange.cli import COMMANDS, build_parser

ROOT = Path(__file__).resolve().parents[2]


def dockerfile_instructions() -> list[tuple[str, str]]:
    text = (ROOT / "Dockerfile").read_text()
    joined = re.sub(r"\\\n", " ", text)
    rows = []
    for line in joined.splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            keyword, _, rest = line.partition(" ")
            rows.append((keyword.upper(), rest.strip()))
    return rows


def compose() -> dict:
    return yaml.safe_load((ROOT / "docker-compose.yml").read_text())


def test_dockerfile_uses_slim_python_and_cpu_torch() -> None:
    rows = dockerfile_instructions()
    assert rows[0][0] == "FROM" and re.match(r"python:3\.11-slim", rows[0][1])
    runs = " ".join(rest for kw, rest in rows if kw == "RUN")
    assert "torch==2.13.0" in runs and "/whl/cpu" in runs


def test_dockerfile_installs_dependencies_before_copying_code() -> None:
    rows = dockerfile_instructions()
    copies = [i for i, (kw, rest) in enumerate(rows) if kw == "COPY"]
    first_dep_install = next(
        i for i, (kw, rest) in enumerate(rows) if kw == "RUN" and "pip install" in rest
    )
    code_copy = next(i for i in copies if "planner" in rows[i][1])
    # Dependencies come from the generated requirements files, not pyproject.toml itself, so an
    # edit to pyproject's lint settings does not invalidate the dependency layer.
    assert rows[copies[0]][1].startswith("docker/requirements.txt")
    assert copies[0] < first_dep_install < code_copy


def test_dockerfile_runs_as_non_root_with_healthcheck_and_port() -> None:
    rows = dockerfile_instructions()
    keywords = [kw for kw, _ in rows]
    users = [rest for kw, rest in rows if kw == "USER"]
    assert users and users[-1] not in {"root", "0"}
    assert keywords.index("USER") < keywords.index("CMD")
    assert ("EXPOSE", "4567") in rows
    health = next(rest for kw, rest in rows if kw == "HEALTHCHECK")
    assert "lanechange.healthcheck" in health  # probes /healthz on the port serve recorded
    cmd = next(rest for kw, rest in rows if kw == "CMD")
    assert cmd.startswith('["lanechange", "serve", "--host", "0.0.0.0"')


def test_compose_services_ports_volumes_and_profiles() -> None:
    spec = compose()
    services = spec["services"]
    assert set(services) == {"bridge", "mock-sim", "train", "ray-head", "ray-worker"}
    assert services["bridge"]["ports"] == ["127.0.0.1:4567:4567"]
    for name, service in services.items():
        for port in service.get("ports", []):
            assert str(port).startswith("127.0.0.1:"), f"{name} publishes on all interfaces"
    assert "lanechange.healthcheck" in " ".join(services["bridge"]["healthcheck"]["test"])
    assert services["mock-sim"]["depends_on"]["bridge"]["condition"] == "service_healthy"
    assert services["train"]["profiles"] == ["train"]
    assert any(v.startswith("results:") for v in services["mock-sim"]["volumes"])
    assert any(v.startswith("runs:") for v in services["train"]["volumes"])
    assert set(spec["volumes"]) >= {"results", "runs"}
    for service in services.values():
        assert service["read_only"] is True and service["cap_drop"] == ["ALL"]


def every_command() -> list[tuple[str, list[str]]]:
    commands = [
        (name, svc["command"])
        for name, svc in compose()["services"].items()
        if "cluster" not in svc.get("profiles", [])  # Ray's own `ray start`: tested apart
    ]
    cmd = next(rest for kw, rest in dockerfile_instructions() if kw == "CMD")
    commands.append(("Dockerfile CMD", yaml.safe_load(cmd)))
    return commands


@pytest.mark.parametrize(("where", "command"), every_command(), ids=lambda v: str(v))
def test_every_command_is_a_real_lanechange_subcommand(where: str, command: list[str]) -> None:
    assert command[0] == "lanechange", where
    assert command[1] in COMMANDS, where
    args = build_parser().parse_args(command[1:])  # exits (fails) on an unknown option
    assert args.command == command[1]
    help_text = subprocess.run(
        [sys.executable, "-m", "lanechange", command[1], "--help"],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout
    assert "not built yet" not in help_text and "usage: lanechange" in help_text
