"""The levers beyond the paper (Double DQN, dueling, n-step, lookahead state) and the presets."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from agent import model_io
from agent.dqn import DQN, DQNConfig, td_loss
from agent.env import EnvConfig
from agent.network import QNetwork
from agent.policy import DQNPolicy
from agent.presets import PAPER, preset, with_levers
from agent.replay import Batch, NStepAccumulator, SplitReplayBuffer
from agent.state import GRID_SHAPE, encode, vector_size
from agent.train import TrainArgs, TrainError, train
from tests.agent.helpers import car, scene


def obs(value: float, size: int = 3) -> dict[str, np.ndarray]:
    return {
        "grid": np.full(GRID_SHAPE, value, np.float32),
        "vector": np.full(size, value, np.float32),
    }


def test_nstep_sums_discounted_rewards_and_flushes_at_the_end() -> None:
    acc = NStepAccumulator(3, gamma=0.5)
    assert acc.add(obs(0), 0, 1.0, obs(1), False) == []
    assert acc.add(obs(1), 1, 2.0, obs(2), False) == []
    first = acc.add(obs(2), 2, 4.0, obs(3), False)
    assert len(first) == 1
    o, a, r, nxt, done = first[0]
    assert a == 0 and r == pytest.approx(1 + 0.5 * 2 + 0.25 * 4) and not done
    assert nxt["vector"][0] == 3.0 and o["vector"][0] == 0.0
    # The lap ends: the two pending plus the new one flush, unbootstrapped.
    last = acc.add(obs(3), 0, 8.0, obs(4), True)
    assert [t[1] for t in last] == [1, 2, 0]
    assert [t[2] for t in last] == pytest.approx([2 + 0.5 * 4 + 0.25 * 8, 4 + 0.5 * 8, 8.0])
    assert all(t[4] for t in last)


def test_nstep_drops_pending_at_a_truncation_and_n1_passes_through() -> None:
    acc = NStepAccumulator(3, gamma=0.9)
    acc.add(obs(0), 0, 1.0, obs(1), False)
    assert acc.add(obs(1), 0, 1.0, obs(2), False, truncated=True) == []
    assert acc.add(obs(2), 0, 1.0, obs(3), False) == []  # nothing left from the last episode
    single = NStepAccumulator(1, gamma=0.9)
    assert [t[2] for t in single.add(obs(0), 2, 5.0, obs(1), False)] == [5.0]


def small_batch(size: int = 3) -> Batch:
    rng = np.random.default_rng(1)
    n = 16
    return Batch(
        grid=rng.uniform(-0.5, 1.0, (n, *GRID_SHAPE)).astype(np.float32),
        vector=rng.uniform(0, 1, (n, size)).astype(np.float32),
        action=rng.integers(0, 3, n).astype(np.int64),
        reward=rng.uniform(-1, 1, n).astype(np.float32),
        next_grid=rng.uniform(-0.5, 1.0, (n, *GRID_SHAPE)).astype(np.float32),
        next_vector=rng.uniform(0, 1, (n, size)).astype(np.float32),
        done=np.zeros(n, dtype=np.float32),
    )


def test_double_dqn_values_the_online_argmax_with_the_target_net() -> None:
    torch.manual_seed(0)
    online, target = QNetwork(), QNetwork()
    b = small_batch()
    tensors = [torch.as_tensor(x) for x in (b.grid, b.vector, b.next_grid, b.next_vector)]
    grid, vector, next_grid, next_vector = tensors
    with torch.no_grad():
        pick = online(next_grid, next_vector).argmax(dim=1, keepdim=True)
        double_next = target(next_grid, next_vector).gather(1, pick).squeeze(1)
        max_next = target(next_grid, next_vector).max(dim=1).values
        q = online(grid, vector).gather(1, torch.as_tensor(b.action).unsqueeze(1)).squeeze(1)
    assert not torch.allclose(double_next, max_next)  # the two rules differ on these nets
    reward = torch.as_tensor(b.reward)
    for double, next_q in ((True, double_next), (False, max_next)):
        expected = torch.nn.functional.smooth_l1_loss(q, reward + 0.9 * next_q)
        got = td_loss(online, target, b, 0.9, torch.device("cpu"), double=double)
        assert float(got.detach()) == pytest.approx(float(expected), rel=1e-6)


def test_dueling_head_is_value_plus_centred_advantage() -> None:
    net = QNetwork(dueling=True)
    q = net(torch.zeros(4, *GRID_SHAPE), torch.zeros(4, 3))
    assert q.shape == (4, 3)
    grid, vector = torch.rand(2, *GRID_SHAPE), torch.rand(2, 3)
    features = torch.cat([net.conv(grid.reshape(-1, 1, 45, 3)), net.vector(vector)], dim=1)
    raw = net.head(features)
    assert torch.allclose(net(grid, vector).mean(dim=1), raw[:, 0], atol=1e-6)


def test_lookahead_state_reports_each_lanes_leader_to_200_m() -> None:
    s = scene(ego_lane=1, cars=(car(1, 0, 120.0, 30.0), car(2, 1, 20.0, 40.0)))
    vector = encode(s, "lookahead")["vector"]
    assert vector.shape == (vector_size("lookahead"),) == (9,)
    np.testing.assert_allclose(vector[:3], encode(s)["vector"])  # the paper's part first
    np.testing.assert_allclose(vector[3:], [0.6, 0.30, 0.1, 0.40, 1.0, 0.5], atol=1e-5)
    with pytest.raises(ValueError, match="unknown state"):
        encode(s, "nope")


@pytest.mark.parametrize(("state", "dueling"), [("lookahead", True), ("paper", False)])
def test_models_record_their_shape_and_drive_with_their_state(
    tmp_path: Path, state: str, dueling: bool
) -> None:
    dqn = DQN(DQNConfig(dueling=dueling, state=state))
    path = model_io.export(dqn.online, tmp_path / "m.safetensors")
    loaded = model_io.load(path)
    assert loaded.architecture() == {"vector_size": vector_size(state), "dueling": dueling}
    policy = DQNPolicy(loaded)
    assert policy.state == state
    assert policy.act(scene(cars=(car(1, 1, 15.0, 30.0),))) in (0, 1, 2)


def test_replay_keeps_the_states_vector_size_through_save_and_load(tmp_path: Path) -> None:
    replay = SplitReplayBuffer(8, vector_size("lookahead"))
    replay.add(obs(0.5, 9), 1, 1.0, obs(0.25, 9), False)
    with (tmp_path / "r.npz").open("wb") as handle:
        replay.save_to(handle)
    loaded = SplitReplayBuffer.load(tmp_path / "r.npz")
    assert loaded.change.vector.shape == (8, 9) and loaded.change.size == 1


def test_paper_preset_is_the_papers_setup() -> None:
    paper = preset("paper")
    assert paper.episodes == 100
    assert paper.env.state == paper.dqn.state == "paper"
    assert paper.env.safety_check
    d = paper.dqn
    assert (d.epsilon_start, d.epsilon_decay, d.epsilon_min) == (1.0, 0.99985, 0.03)
    assert (d.double, d.dueling, d.n_step) == (False, False, 1)
    assert paper.env.reward == EnvConfig().reward  # Eq. 7's constants
    with pytest.raises(ValueError, match="unknown preset"):
        preset("nope")


def test_levers_keep_env_and_network_states_together(tmp_path: Path) -> None:
    args = with_levers(PAPER, state="lookahead", double=True, n_step=2)
    assert args.env.state == args.dqn.state == "lookahead"
    assert args.dqn.double and args.dqn.n_step == 2
    with pytest.raises(ValueError, match="n-step"):
        with_levers(PAPER, n_step=0)
    assert with_levers(PAPER, gamma=0.99).dqn.gamma == 0.99
    assert with_levers(PAPER).dqn.gamma == PAPER.dqn.gamma == 0.95
    for bad in (0.0, 1.0, -0.5, float("nan")):
        with pytest.raises(ValueError, match="gamma"):
            with_levers(PAPER, gamma=bad)
    mismatched = TrainArgs(episodes=1, out=tmp_path, dqn=DQNConfig(state="lookahead"))
    with pytest.raises(TrainError, match="state"):
        train(mismatched, progress=False)


def test_a_tiny_run_with_every_lever_trains(tmp_path: Path) -> None:
    torch.set_num_threads(1)
    args = with_levers(
        TrainArgs(
            episodes=1,
            seed=2,
            out=tmp_path,
            env=EnvConfig(max_steps=20),
            dqn=DQNConfig(learning_starts=8, batch_size=8, target_sync_steps=5),
        ),
        double=True,
        dueling=True,
        n_step=3,
        state="lookahead",
    )
    result = train(replace(args), progress=False)
    assert result.rows[-1]["loss_mean"] != ""
    assert model_io.load(result.model_path).architecture()["vector_size"] == 9
