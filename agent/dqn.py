"""DQN maths (Mnih et al. 2015, as the paper uses it): epsilon-greedy acting, the TD target from
a target network synced every C steps, Huber loss, Adam.

Invariant: a non-finite loss or gradient never reaches the weights. Such an update is skipped
and counted; `MAX_CONSECUTIVE_NONFINITE` in a row raise `TrainingDiverged` so the caller can stop
with the last good checkpoint intact.
"""

from __future__ import annotations

import copy
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from agent.network import ACTIONS, QNetwork
from agent.replay import Batch
from agent.state import vector_size

MAX_CONSECUTIVE_NONFINITE = 3


class TrainingDiverged(RuntimeError):
    """Several updates in a row had a non-finite loss or gradient."""


@dataclass(frozen=True)
class DQNConfig:
    """Hyper-parameters. The epsilon schedule is the paper's (Eq. 8); the paper gives no others,
    so these are ours, chosen for a decision period of about a second and ~230 decisions a lap.
    Of three 100-lap runs (lr 5e-4 / C 500; the same with gamma 0.9; lr 2.5e-4 / C 1000) the
    last gave the best greedy rule-based DQN on 5 evaluation laps, so it is the default."""

    gamma: float = 0.95
    learning_rate: float = 2.5e-4
    batch_size: int = 64
    target_sync_steps: int = 1000  # C: env steps between copies of the online net to the target
    learning_starts: int = 200  # transitions in the replay before the first update
    train_every: int = 1  # env steps per gradient update
    replay_capacity: int = 50_000  # per side of the split buffer
    max_grad_norm: float = 10.0
    epsilon_start: float = 1.0
    epsilon_decay: float = 0.99985
    epsilon_min: float = 0.03
    # Levers beyond the paper (all off in the paper's setup; see agent/presets.py):
    double: bool = False  # Double DQN: the online net picks a', the target net values it
    dueling: bool = False  # dueling head: Q = V + A - mean(A)
    n_step: int = 1  # n-step returns: r_t + ... + gamma^(n-1) r_(t+n-1) + gamma^n max Q
    state: str = "paper"  # the network's input: "paper" or "lookahead" (agent/state.py)

    def to_dict(self) -> dict[str, float | int | bool | str]:
        return asdict(self)


def epsilon(step: int, config: DQNConfig = DQNConfig()) -> float:
    """max(eps0 * decay^step, eps_min), the paper's Eq. 8."""
    return max(config.epsilon_start * config.epsilon_decay**step, config.epsilon_min)


def obs_tensors(obs: dict[str, np.ndarray], device: torch.device) -> tuple[torch.Tensor, ...]:
    """One observation as a batch of one."""
    grid = torch.as_tensor(obs["grid"], device=device).unsqueeze(0)
    vector = torch.as_tensor(obs["vector"], device=device).unsqueeze(0)
    return grid, vector


def target_values(target: QNetwork, batch: Batch, device: torch.device) -> torch.Tensor:
    """Q_target(s', .) of a batch, (B, 3): the part of the TD target that needs only the target
    net, so the training loop can compute it while the learner's last update runs. Batches go
    through `QNetwork.forward_batch` (the same function as acting's `forward`, cheaper here)."""
    next_grid = torch.as_tensor(batch.next_grid, device=device)
    next_vector = torch.as_tensor(batch.next_vector, device=device)
    with torch.no_grad():
        return target.forward_batch(next_grid, next_vector)


def td_loss(
    online: QNetwork,
    target: QNetwork,
    batch: Batch,
    gamma: float,
    device: torch.device,
    double: bool = False,
    next_target: torch.Tensor | None = None,
) -> torch.Tensor:
    """Huber loss between Q(s, a) and r + gamma * (1 - done) * Q_target(s', a'), where a' is
    argmax Q_target(s') (DQN) or argmax Q_online(s') (Double DQN). For n-step transitions the
    caller passes gamma^n and r is the discounted n-step sum. `next_target`: Q_target(s', .)
    when already computed (`target_values`; the same bits)."""
    if next_target is None:
        next_target = target_values(target, batch, device)
    grid = torch.as_tensor(batch.grid, device=device)
    vector = torch.as_tensor(batch.vector, device=device)
    action = torch.as_tensor(batch.action, device=device)
    reward = torch.as_tensor(batch.reward, device=device)
    done = torch.as_tensor(batch.done, device=device)
    with torch.no_grad():
        if double:
            next_grid = torch.as_tensor(batch.next_grid, device=device)
            next_vector = torch.as_tensor(batch.next_vector, device=device)
            best = online.forward_batch(next_grid, next_vector).argmax(dim=1, keepdim=True)
            next_q = next_target.gather(1, best).squeeze(1)
        else:
            next_q = next_target.max(dim=1).values
        td_target = reward + gamma * (1.0 - done) * next_q
    q = online.forward_batch(grid, vector).gather(1, action.unsqueeze(1)).squeeze(1)
    return nn.functional.smooth_l1_loss(q, td_target)


class DQN:
    """Online and target networks, optimizer and the counters that go with them."""

    def __init__(self, config: DQNConfig = DQNConfig(), device: str = "cpu", seed: int = 0) -> None:
        self.config = config
        self.device = torch.device(device)
        torch.manual_seed(seed)
        if config.n_step < 1:
            raise ValueError("n_step must be at least 1")
        self.online = QNetwork(vector_size(config.state), config.dueling).to(self.device)
        self.target = copy.deepcopy(self.online)
        self.target.requires_grad_(False)
        # foreach: the same bits as the per-parameter loop on CPU (tests/agent/test_dqn.py),
        # about 0.4 ms less per step; fused=True would change the bits.
        self.optimizer = torch.optim.Adam(
            self.online.parameters(), lr=config.learning_rate, foreach=True
        )
        self.steps = 0  # env steps taken (drives epsilon and target sync)
        self.updates = 0  # gradient updates applied
        self.target_syncs = 0
        self.nonfinite_skipped = 0
        self.consecutive_nonfinite = 0

    @property
    def epsilon(self) -> float:
        return epsilon(self.steps, self.config)

    def greedy(self, obs: dict[str, np.ndarray]) -> int:
        with torch.no_grad():
            q = self.online(*obs_tensors(obs, self.device))[0]
        if not bool(torch.isfinite(q).all()):
            return 0  # a broken net keeps the lane rather than acting on NaN
        return int(torch.argmax(q).item())

    def act(self, obs: dict[str, np.ndarray], rng: np.random.Generator) -> int:
        """Epsilon-greedy at the current step's epsilon."""
        if rng.random() < self.epsilon:
            return int(rng.integers(0, ACTIONS))
        return self.greedy(obs)

    def on_step(self) -> None:
        """Count one env step; copy the online net to the target every C steps."""
        if self.count_step():
            self.sync_target()

    def count_step(self) -> bool:
        """Count one env step; True when the target is due for a copy of the online net (every
        C steps): the training loop copies it once its running update is done."""
        self.steps += 1
        return self.steps % self.config.target_sync_steps == 0

    def load_optimizer_state(self, state: dict[str, Any]) -> None:
        """Restore Adam's state (a checkpoint's, or the learner process's), keeping foreach:
        a checkpoint from before it had foreach=None, the slower loop with the same bits."""
        self.optimizer.load_state_dict(state)
        for group in self.optimizer.param_groups:
            group["foreach"] = True

    def sync_target(self) -> None:
        self.target.load_state_dict(self.online.state_dict())
        self.target_syncs += 1

    def target_values(self, batch: Batch) -> torch.Tensor:
        """Q_target(s', .) of a batch (see `target_values`)."""
        return target_values(self.target, batch, self.device)

    def update(self, batch: Batch, next_target: torch.Tensor | None = None) -> float | None:
        """One gradient step (with `next_target` = `target_values(batch)` when the caller
        computed it already). Returns the loss, or None when it was skipped as non-finite."""
        config = self.config
        gamma = config.gamma**config.n_step
        loss = td_loss(
            self.online, self.target, batch, gamma, self.device, config.double, next_target
        )
        if not bool(torch.isfinite(loss)):
            return self._skip()
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        try:
            nn.utils.clip_grad_norm_(
                self.online.parameters(), self.config.max_grad_norm, error_if_nonfinite=True
            )
        except RuntimeError:
            self.optimizer.zero_grad(set_to_none=True)
            return self._skip()
        self.optimizer.step()
        self.updates += 1
        self.consecutive_nonfinite = 0
        return float(loss.item())

    def _skip(self) -> None:
        self.nonfinite_skipped += 1
        self.consecutive_nonfinite += 1
        if self.consecutive_nonfinite >= MAX_CONSECUTIVE_NONFINITE:
            raise TrainingDiverged(
                f"{self.consecutive_nonfinite} updates in a row had a non-finite loss or gradient"
            )
        return None

    def counters(self) -> dict[str, int]:
        return {
            "steps": self.steps,
            "updates": self.updates,
            "target_syncs": self.target_syncs,
            "nonfinite_skipped": self.nonfinite_skipped,
            "consecutive_nonfinite": self.consecutive_nonfinite,
        }

    def set_counters(self, counters: dict[str, int]) -> None:
        self.steps = int(counters["steps"])
        self.updates = int(counters["updates"])
        self.target_syncs = int(counters["target_syncs"])
        self.nonfinite_skipped = int(counters["nonfinite_skipped"])
        self.consecutive_nonfinite = int(counters["consecutive_nonfinite"])


def configure_threads(threads: int = 1) -> None:
    """Torch intra-op threads. The network is tiny, so one thread is the fastest (no sync cost)
    and leaves the other cores to the simulator; the CLI calls this, library code never does."""
    torch.set_num_threads(threads)
