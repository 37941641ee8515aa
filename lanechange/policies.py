"""Policy registry and controller factories: the composition root's one place to name policies.

`--policy` also takes a policy from outside (`external_spec`): `package.module:Name` (any
object with `act(scene) -> Action`, the planner's Policy protocol) or `sb3:PATH.zip` (a
Stable-Baselines3 model trained on our Gymnasium env); both run behind the safety check.

`make_controller_factory` resolves the map (default: mock_sim's generated track, so the planner
never imports mock_sim), loads the Track once and returns a factory that builds a fresh
`LaneChangeController` per connection. Each entry of `POLICIES` names a builder and whether
the safety check applies (the paper's `dqn` runs without it, `rule-based-dqn` with it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from lanechange.errors import CliError
from planner.actions import Policy
from planner.config import PlannerConfig
from planner.controller import ControllerFactory
from planner.errors import MapError
from planner.lane_controller import LaneChangeController
from planner.policies import AdversarialPolicy, KeepLanePolicy, RandomPolicy, RuleBasedPolicy
from planner.track import Track

# builder(model_path, seed) -> Policy
PolicyBuilder = Callable[[Path | None, int], Policy]


@dataclass(frozen=True)
class PolicySpec:
    build: PolicyBuilder
    safety_check: bool
    help: str


POLICIES: dict[str, PolicySpec] = {
    "keep-lane": PolicySpec(lambda model, seed: KeepLanePolicy(), True, "never change lanes"),
    "rule-based": PolicySpec(
        lambda model, seed: RuleBasedPolicy(),
        True,
        "the paper's baseline: leave a lane whose car ahead is closer than 20 m",
    ),
    "random": PolicySpec(
        lambda model, seed: RandomPolicy(seed), True, "uniform random actions, safety-checked"
    ),
    "adversarial": PolicySpec(
        lambda model, seed: AdversarialPolicy(),
        True,
        "a test opponent: always asks for the change that brings the ego closest to a car",
    ),
    # Learned policies (added by the agent issue): the same greedy DQN, with and without the
    # rule-based constraint; the builder imports agent (torch) lazily.
    "dqn": PolicySpec(
        lambda model, seed: _dqn(model), False, "the trained DQN alone (no safety check)"
    ),
    "rule-based-dqn": PolicySpec(
        lambda model, seed: _dqn(model),
        True,
        "the paper's method: the trained DQN under the rule-based safety check",
    ),
    "paper-rule-based-dqn": PolicySpec(
        lambda model, seed: _dqn(_paper_model()),
        True,
        "the model trained with `lanechange train --preset paper`, under the safety check",
    ),
}


def _paper_model() -> Path:
    from agent.model_io import PAPER_MODEL

    return PAPER_MODEL


def _dqn(model_path: Path | None) -> Policy:
    """The greedy DQN policy from a verified model file (None: the shipped model)."""
    from agent.model_io import ModelError
    from agent.policy import DQNPolicy

    try:
        return DQNPolicy.from_file(model_path)
    except ModelError as exc:
        raise CliError(f"{exc}; pass --model PATH to a model from `lanechange train`") from None


POLICY_NAMES: tuple[str, ...] = tuple(POLICIES)


def _spec(name: str) -> PolicySpec:
    if ":" in name:
        return external_spec(name)
    if name not in POLICIES:
        raise CliError(
            f"unknown policy {name!r}: choose one of {', '.join(POLICIES)}, "
            "package.module:Name or sb3:PATH.zip"
        )
    return POLICIES[name]


def external_spec(name: str) -> PolicySpec:
    """A policy from outside the registry, always behind the safety check:

    - "sb3:PATH.zip": a Stable-Baselines3 DQN trained on `agent.env.LaneChangeEnv`;
    - "package.module:Name": a class (built with no arguments) or an object with
      `act(scene: planner.scene.Scene) -> planner.actions.Action` (planner.actions.Policy).

    Resolved once here so that a bad path fails at start with a one-line CliError.
    """
    prefix, _, rest = name.partition(":")
    if prefix == "sb3":
        from agent.sb3_policy import SB3Policy, SB3PolicyError

        try:
            policy = SB3Policy.from_file(Path(rest))
        except SB3PolicyError as exc:
            raise CliError(str(exc)) from None
        return PolicySpec(lambda model, seed: policy, True, f"Stable-Baselines3 model {rest}")
    target = _import_object(prefix, rest, name)
    if isinstance(target, type):
        if not callable(getattr(target, "act", None)):
            raise CliError(f"policy {name}: class {rest} has no act(scene) method")
        try:
            target()
        except Exception as exc:
            raise CliError(f"policy {name}: {rest}() failed: {exc}") from None
        return PolicySpec(lambda model, seed: target(), True, f"user policy {name}")
    if not callable(getattr(target, "act", None)):
        raise CliError(f"policy {name}: {rest} has no act(scene) method")
    return PolicySpec(lambda model, seed: target, True, f"user policy {name}")


def _import_object(module_name: str, attribute: str, name: str) -> object:
    import importlib

    if not module_name or not attribute:
        raise CliError(f"policy {name!r}: write package.module:Name or sb3:PATH.zip")
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:  # a user's module can fail to import in any way
        raise CliError(f"policy {name}: cannot import {module_name}: {exc}") from None
    try:
        return getattr(module, attribute)
    except AttributeError:
        raise CliError(f"policy {name}: module {module_name} has no {attribute}") from None


def make_policy(name: str, model_path: Path | None = None, seed: int = 0) -> Policy:
    """Build the named policy (model_path for the learned ones)."""
    return _spec(name).build(model_path, seed)


def default_map_path() -> Path:
    from mock_sim.track import default_map_path as generated

    return generated()


def load_track(map_path: Path | None) -> Track:
    """The planner's Track for `map_path` (None: the generated default); CliError when bad."""
    path = Path(map_path) if map_path is not None else default_map_path()
    try:
        return Track.from_csv(path)
    except MapError as exc:
        raise CliError(str(exc)) from None


def make_controller_factory(
    policy: str,
    map_path: Path | None = None,
    model_path: Path | None = None,
    seed: int = 0,
    config: PlannerConfig | None = None,
) -> ControllerFactory:
    """A factory of fresh controllers (one per connection) sharing one loaded Track."""
    spec = _spec(policy)
    track = load_track(map_path)
    planner_config = config or PlannerConfig()
    make_policy(policy, model_path, seed)  # fail now (bad model file), not on first connect

    def factory() -> LaneChangeController:
        return LaneChangeController(
            track, spec.build(model_path, seed), planner_config, safety_check=spec.safety_check
        )

    return factory
