"""DQN maths: the epsilon schedule, target sync every C steps, learning, NaN guards."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from agent.dqn import DQN, DQNConfig, TrainingDiverged, epsilon
from agent.network import QNetwork
from agent.replay import Batch
from agent.state import GRID_SHAPE


def test_epsilon_schedule_is_the_papers() -> None:
    assert epsilon(0) == 1.0
    assert epsilon(1) == pytest.approx(0.99985)
    assert epsilon(1000) == pytest.approx(0.99985**1000)
    # 0.99985^n reaches 0.03 near n = ln(0.03) / ln(0.99985) = 23 375.
    assert epsilon(23_000) > 0.03
    assert epsilon(24_000) == 0.03
    assert epsilon(10**7) == 0.03


def test_network_shapes() -> None:
    net = QNetwork()
    q = net(torch.zeros(5, *GRID_SHAPE), torch.zeros(5, 3))
    assert q.shape == (5, 3)


def params_equal(a: torch.nn.Module, b: torch.nn.Module) -> bool:
    return all(torch.equal(x, y) for x, y in zip(a.parameters(), b.parameters(), strict=True))


def batch(n: int = 32, reward: float = 1.0, seed: int = 0) -> Batch:
    rng = np.random.default_rng(seed)
    return Batch(
        grid=rng.uniform(-0.5, 1.0, (n, *GRID_SHAPE)).astype(np.float32),
        vector=rng.uniform(0, 1, (n, 3)).astype(np.float32),
        action=rng.integers(0, 3, n).astype(np.int64),
        reward=np.full(n, reward, dtype=np.float32),
        next_grid=rng.uniform(-0.5, 1.0, (n, *GRID_SHAPE)).astype(np.float32),
        next_vector=rng.uniform(0, 1, (n, 3)).astype(np.float32),
        done=np.ones(n, dtype=np.float32),
    )


def test_target_syncs_exactly_every_c_steps() -> None:
    dqn = DQN(DQNConfig(target_sync_steps=3))
    dqn.update(batch())
    assert not params_equal(dqn.online, dqn.target)
    dqn.on_step()
    dqn.on_step()
    assert not params_equal(dqn.online, dqn.target) and dqn.target_syncs == 0
    dqn.on_step()
    assert params_equal(dqn.online, dqn.target) and dqn.target_syncs == 1


def test_updates_fit_a_terminal_reward() -> None:
    dqn = DQN(DQNConfig(learning_rate=1e-3))
    data = batch(reward=2.0)
    first = dqn.update(data)
    for _ in range(150):
        last = dqn.update(data)
    assert first is not None and last is not None and last < first * 0.1
    assert dqn.updates == 151


def test_nonfinite_loss_is_skipped_counted_and_aborts_after_three() -> None:
    dqn = DQN()
    before = [p.clone() for p in dqn.online.parameters()]
    bad = batch(reward=float("nan"))
    assert dqn.update(bad) is None
    assert dqn.update(bad) is None
    assert dqn.nonfinite_skipped == 2
    assert all(torch.equal(a, b) for a, b in zip(before, dqn.online.parameters(), strict=True))
    assert dqn.update(batch()) is not None  # a good update resets the streak
    assert dqn.consecutive_nonfinite == 0
    dqn.update(bad)
    dqn.update(bad)
    with pytest.raises(TrainingDiverged):
        dqn.update(bad)


def test_act_is_random_at_epsilon_one_and_greedy_at_the_floor() -> None:
    dqn = DQN()
    obs = {"grid": np.ones(GRID_SHAPE, np.float32), "vector": np.zeros(3, np.float32)}
    rng = np.random.default_rng(0)
    assert {dqn.act(obs, rng) for _ in range(60)} == {0, 1, 2}
    dqn.steps = 10**6
    greedy = dqn.greedy(obs)
    picks = [dqn.act(obs, rng) for _ in range(400)]
    assert picks.count(greedy) > 370  # 0.97 + 0.03/3 expected


@pytest.mark.parametrize("double", [False, True])
def test_foreach_adam_and_precomputed_target_values_keep_the_bits(double: bool) -> None:
    # The reference: the per-parameter Adam loop and the TD target computed inside the loss.
    config = DQNConfig(double=double, target_sync_steps=4)
    fast, plain = DQN(config, seed=5), DQN(config, seed=5)
    assert fast.optimizer.param_groups[0]["foreach"] is True
    plain.optimizer = torch.optim.Adam(
        plain.online.parameters(), lr=config.learning_rate, foreach=False
    )
    for step in range(12):
        b = batch(n=64, reward=float(step % 3) - 1.0, seed=step)
        b = replace(b, done=np.zeros(64, dtype=np.float32)) if step % 2 else b
        assert fast.update(b, fast.target_values(b)) == plain.update(b)
        fast.on_step()
        plain.on_step()
    assert fast.target_syncs == 3
    assert params_equal(fast.online, plain.online) and params_equal(fast.target, plain.target)
    for mine, theirs in zip(
        fast.optimizer.state.values(), plain.optimizer.state.values(), strict=True
    ):
        assert all(torch.equal(mine[key], theirs[key]) for key in ("exp_avg", "exp_avg_sq"))


def test_a_restored_adam_keeps_foreach() -> None:
    dqn = DQN(DQNConfig())
    state = dqn.optimizer.state_dict()
    state["param_groups"][0]["foreach"] = None  # as saved before foreach
    dqn.load_optimizer_state(state)
    assert dqn.optimizer.param_groups[0]["foreach"] is True
