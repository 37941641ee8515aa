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

`forward` runs torch's convolutions (acting, evaluation, export: the bits every evaluation so
far was run with). `forward_batch` is the same function written as matrix products, for the
training step's batches: with its gradient it costs about half as much on a CPU core at batch
64 (oneDNN's backward of these tiny convolutions was most of a gradient step), and it equals
`forward` to float rounding (tests/agent/test_network.py). The weights are the same
parameters, so model files do not change.
"""

from __future__ import annotations

from typing import cast

import torch
from torch import nn
from torch.nn import functional

from agent.state import COLUMNS, GRID_SHAPE, ROWS, VECTOR_SIZE

ACTIONS = 3
KERNEL = (4, 3)  # both convolutions: 4 rows along s by 3 lanes
STRIDE = (2, 1)  # 2 along s
# forward_batch's form of the convolutions rests on this geometry: a kernel of two strides
# along s, as wide as the road's three lanes.
assert (2 * STRIDE[0], COLUMNS) == KERNEL and STRIDE[1] == 1


class QNetwork(nn.Module):
    def __init__(self, vector_size: int = VECTOR_SIZE, dueling: bool = False) -> None:
        super().__init__()
        self.vector_size = vector_size
        self.dueling = dueling
        self.conv = nn.Sequential(
            nn.Conv2d(1, 16, kernel_size=KERNEL, stride=STRIDE, padding=(1, 1)),
            nn.ReLU(),
            nn.Conv2d(16, 32, kernel_size=KERNEL, stride=STRIDE, padding=(1, 0)),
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
        return self._q(torch.cat([self.conv(image), self.vector(vector)], dim=1))

    def forward_batch(self, grid: torch.Tensor, vector: torch.Tensor) -> torch.Tensor:
        """`forward`'s Q-values with the convolutions as matrix products (training batches)."""
        return self._q(torch.cat([self._conv_matmul(grid), self.vector(vector)], dim=1))

    def _conv_matmul(self, grid: torch.Tensor) -> torch.Tensor:
        """self.conv(grid as 1x45x3 images) -> (B, 352), without a convolution call.

        Layer 1 (1 channel, 4x3 kernel, stride 2 along s, padding 1): the padded image's 4x3
        windows (a strided view) times the weights, channels last. Layer 2 (4x3 kernel over
        the whole 3-lane width, stride 2 along s, padding 1 along s): each output row reads
        padded rows 2r..2r+3, that is the 2-row blocks r and r+1, so one product of the blocks
        with both halves of the kernel gives both terms, and output row r adds the first
        half's term of block r to the second half's of block r + 1. Then the reference's
        flatten order (channel, row)."""
        conv1, conv2 = cast(nn.Conv2d, self.conv[0]), cast(nn.Conv2d, self.conv[2])
        batch = grid.shape[0]
        pad_rows, pad_lanes = cast(tuple[int, int], conv1.padding)
        image = grid.reshape(batch, ROWS, COLUMNS)
        padded = functional.pad(image, (pad_lanes, pad_lanes, pad_rows, pad_rows))
        windows = padded.unfold(1, KERNEL[0], STRIDE[0]).unfold(2, KERNEL[1], 1)  # (B, r, 3, 4, 3)
        rows1, taps = windows.shape[1], KERNEL[0] * KERNEL[1]
        hidden = torch.addmm(
            conv1.bias,
            windows.reshape(-1, taps),
            conv1.weight.reshape(conv1.out_channels, taps).t(),
        ).relu_()  # (B * rows1 * 3, 16): row, lane, channel
        pad_rows2 = cast(tuple[int, int], conv2.padding)[0]  # none across: one output lane
        blocks = functional.pad(hidden.reshape(batch, rows1, -1), (0, 0, pad_rows2, pad_rows2))
        n_blocks = blocks.shape[1] // 2
        width = 2 * COLUMNS * conv1.out_channels  # one block: 2 rows x 3 lanes x 16 channels
        out2 = conv2.out_channels
        # (kh, kw, in, out) -> (kh // 2, (kh % 2, kw, in), out), both halves side by side.
        kernel = conv2.weight.permute(2, 3, 1, 0).reshape(2, width, out2)
        terms = torch.mm(blocks.reshape(-1, width), torch.cat((kernel[0], kernel[1]), dim=1))
        terms = terms.reshape(batch, n_blocks, 2 * out2)
        rows2 = n_blocks - 1
        out = (terms[:, :rows2, :out2] + terms[:, 1:, out2:]).add_(conv2.bias).relu_()
        return out.transpose(1, 2).reshape(batch, out2 * rows2)

    def _q(self, features: torch.Tensor) -> torch.Tensor:
        out = self.head(features)
        if not self.dueling:
            return out
        value, advantage = out[:, :1], out[:, 1:]
        return value + advantage - advantage.mean(dim=1, keepdim=True)

    def architecture(self) -> dict[str, int | bool]:
        """What model_io records so that a file is loaded into the same shape."""
        return {"vector_size": self.vector_size, "dueling": self.dueling}


assert GRID_SHAPE == (ROWS * COLUMNS,)
