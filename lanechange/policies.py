"""Policy registry and controller factories: the composition root's one place to name policies.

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
}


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
    if name not in POLICIES:
        raise CliError(f"unknown policy {name!r}: choose one of {', '.join(POLICIES)}")
    return POLICIES[name]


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
