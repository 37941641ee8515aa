"""`lanechange serve`: help text, one-line errors (port in use, bad policy), fast exit."""

from __future__ import annotations

import sys
import types
from pathlib import Path
from typing import Any

import pytest

import lanechange
from bridge.server import bind_socket
from lanechange.cli import main
from tests.bridge.helpers import FixedController


@pytest.fixture
def fake_policies(monkeypatch: pytest.MonkeyPatch) -> dict[str, Any]:
    """Stands in for lanechange.policies (the planner's composition), recording its call."""
    calls: dict[str, Any] = {}

    def make_controller_factory(
        policy: str, map_path: Path | None, model_path: Path | None
    ) -> type[FixedController]:
        calls.update(policy=policy, map_path=map_path, model_path=model_path)
        if policy == "no-such-policy":
            raise ValueError("unknown policy 'no-such-policy': choose keep-lane, rule-based")
        return FixedController

    module = types.ModuleType("lanechange.policies")
    module.make_controller_factory = make_controller_factory  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "lanechange.policies", module)
    monkeypatch.setattr(lanechange, "policies", module, raising=False)
    return calls


def test_help_explains_how_to_connect_the_simulator(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as caught:
        main(["serve", "--help"])
    assert caught.value.code == 0
    text = capsys.readouterr().out
    for needle in ("127.0.0.1:4567", "Project 1", "--map", "--policy", "--port", "LC_ALL=C"):
        assert needle in text


def test_port_in_use_is_one_line_and_non_zero(
    fake_policies: dict[str, Any], capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    holder = bind_socket("127.0.0.1", 0)
    try:
        port = holder.getsockname()[1]
        code = main(["serve", "--port", str(port), "--map", str(tmp_path / "m.csv")])
    finally:
        holder.close()
    assert code != 0
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert f"port {port}" in err and "in use" in err and "Traceback" not in err
    assert fake_policies["map_path"] == tmp_path / "m.csv"
    assert fake_policies["policy"] == "rule-based-dqn"


def test_bad_policy_is_one_line(
    fake_policies: dict[str, Any], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["serve", "--policy", "no-such-policy"]) != 0
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no-such-policy" in err


def test_bad_port_is_refused_by_the_parser(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as caught:
        main(["serve", "--port", "70000"])
    assert caught.value.code != 0
    assert "port must be 0..65535" in capsys.readouterr().err


def test_a_learning_option_without_train_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["serve", "--learner-priority", "normal", "--port", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--learner-priority" in err and "add --train" in err
