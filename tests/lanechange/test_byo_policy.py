"""Bring your own policy: `--policy package.module:Name` and its one-line errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from lanechange.cli import main
from lanechange.errors import CliError
from lanechange.policies import external_spec, make_controller_factory
from mock_sim.api import MockSim
from planner.lane_controller import LaneChangeController
from planner.messages import Telemetry
from tests.lanechange.byo_policies import AlwaysLeft

MODULE = "tests.lanechange.byo_policies"


def drive(controller: LaneChangeController, frames: int, seed: int = 3) -> MockSim:
    """A few frames in-process, the way the bridge feeds the controller."""
    sim = MockSim(None, "udacity", seed)
    sim.reset(seed)
    for _ in range(frames):
        control = controller.on_telemetry(Telemetry.model_validate(sim.telemetry()))
        sim.apply_control(control.next_x, control.next_y)
        sim.advance(5)
    return sim


def test_a_user_class_drives_behind_the_safety_check() -> None:
    factory = make_controller_factory(f"{MODULE}:AlwaysLeft")
    controller = factory()
    assert isinstance(controller.policy, AlwaysLeft) and controller.safety_check
    assert factory().policy is not controller.policy  # one instance per connection
    sim = drive(controller, 150)
    assert controller.policy.calls > 0
    assert controller.stats.decisions == controller.policy.calls
    assert sim.lap_summary()["collisions"] == 0


def test_a_user_object_is_used_as_it_is() -> None:
    spec = external_spec(f"{MODULE}:keep_instance")
    assert spec.safety_check
    from tests.lanechange.byo_policies import keep_instance

    assert spec.build(None, 0) is keep_instance


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("no_such_package.mod:Policy", "cannot import no_such_package.mod"),
        (f"{MODULE}:Missing", f"module {MODULE} has no Missing"),
        (f"{MODULE}:NoAct", "class NoAct has no act(scene) method"),
        (f"{MODULE}:NeedsArguments", "NeedsArguments() failed"),
        (":Name", "write package.module:Name"),
        ("sb3:/no/such/model.zip", "not found"),
    ],
)
def test_bad_policies_fail_at_start_in_one_line(name: str, message: str) -> None:
    with pytest.raises(CliError) as error:
        make_controller_factory(name)
    text = str(error.value)
    assert message in text and len(text.splitlines()) == 1


@pytest.mark.parametrize("command", ["evaluate", "demo"])
def test_commands_print_the_one_line_error(
    command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    flag = ["--policies"] if command == "evaluate" else ["--policy"]
    code = main([command, *flag, f"{MODULE}:NoAct", "--json", str(tmp_path / "x.json")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "has no act(scene) method" in err


def test_serve_checks_the_policy_before_listening(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["serve", "--policy", "no_such_package.mod:Policy", "--port", "0"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "cannot import" in err
