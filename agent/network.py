"""The Q-network (Fig. 4 of the paper): a CNN over the 45x3 grid fused with the 3-vector.

The paper draws two inputs (grid through convolutions, vector through a dense layer), fused by
dense layers into one Q-value per action; it gives no layer sizes, so these are ours, kept small
so that a training lap costs about a second on one CPU core:

    grid 45x3 (135 flat) -> conv 16 (4x3, stride 2 along s, lane pad 1) -> ReLU -> 16x22x3
                -> conv 32 (4x3, stride 2 along s, no lane pad) -> ReLU -> 32x11x1 = 352
    vector 3    -> dense 32 -> ReLU
    concat 384  -> dense 128 -> ReLU -> dense 3 (Q for keep, left, right)

With `dueling=True` the last layer splits into a state value and per-action advantages
(Wang et al. 2016): Q = V + A - mean(A). `vector_size` is 3 for the paper's state, 9 for the
lookahead state (agent/state.py).

The strides along s halve the cost of a training step against unstrided convolutions (the
update is most of a training lap's CPU time) for no loss we could measure.
"""

from __future__ import annotations

import torch
from torch import nn

from agent.state import COLUMNS, GRID_SHAPE, ROWS, VECTOR_SIZE

ACTIONS = 3


class QNetwork(nn.Module):
    def __init__(self, vector_size: int = VECTOR_SIZE, dueling: bool = False) -> None:
        super().__init__()
        self.vector_size = vector_size
        self.dueling = dueling
        self.conv = nn.Sequential(
            nn.Conv2d(1, 16, kernel_size=(4, 3), stride=(2, 1), padding=(1, 1)),
            nn.ReLU(),
            nn.Conv2d(16, 32, kernel_size=(4, 3), stride=(2, 1), padding=(1, 0)),
            nn.ReLU(),
            nn.Flatten(),
        )
        with torch.no_grad():
            conv_out = self.conv(torch.zeros(1, 1, ROWS, COLUMNS)).shape[1]
        self.vector = nn.Sequential(nn.Linear(vector_size, 32), nn.ReLU())
        outputs = ACTIONS + 1 if dueling else ACTIONS
        self.head = nn.Sequential(nn.Linear(conv_out + 32, 128), nn.ReLU(), nn.Linear(128, outputs))

    def forward(self, grid: torch.Tensor, vector: torch.Tensor) -> torch.Tensor:
        """grid (B, 135) (45x3 row-major), vector (B, vector_size) -> Q-values (B, 3)."""
        image = grid.reshape(-1, 1, ROWS, COLUMNS)
        features = torch.cat([self.conv(image), self.vector(vector)], dim=1)
        out = self.head(features)
        if not self.dueling:
            return out
        value, advantage = out[:, :1], out[:, 1:]
        return value + advantage - advantage.mean(dim=1, keepdim=True)

    def architecture(self) -> dict[str, int | bool]:
        """What model_io records so that a file is loaded into the same shape."""
        return {"vector_size": self.vector_size, "dueling": self.dueling}


assert GRID_SHAPE == (ROWS * COLUMNS,)
