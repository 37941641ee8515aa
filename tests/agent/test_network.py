"""QNetwork.forward_batch (the convolutions as matrix products) against forward (torch's)."""

from __future__ import annotations

import pytest
import torch

from agent.network import QNetwork
from agent.state import GRID_SHAPE, vector_size

# float32 sums in another order: apart by a few units of float32 rounding of the largest term.
VALUE_TOLERANCE = 1e-5  # of the largest |Q| of the batch
GRADIENT_TOLERANCE = 1e-4  # of the largest |gradient| of the parameter


def assert_close_to_scale(got: torch.Tensor, expected: torch.Tensor, tolerance: float) -> None:
    scale = float(expected.abs().max())
    assert scale > 0.0
    worst = float((got - expected).abs().max())
    assert worst <= tolerance * scale, f"apart by {worst:.3g}, {worst / scale:.3g} of {scale:.3g}"


def _perturbed(net: QNetwork, seed: int) -> QNetwork:
    """Weights and biases of every layer away from their initial scale, so that a wrong
    window, kernel half or flatten order cannot hide behind small numbers."""
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for parameter in net.parameters():
            parameter.add_(torch.randn(parameter.shape, generator=generator) * 0.3)
    return net


@pytest.mark.parametrize("state", ["paper", "lookahead"])
@pytest.mark.parametrize("dueling", [False, True])
@pytest.mark.parametrize("batch", [1, 7, 64])
def test_forward_batch_is_forward(state: str, dueling: bool, batch: int) -> None:
    torch.manual_seed(batch)
    net = _perturbed(QNetwork(vector_size(state), dueling), seed=batch)
    grid = torch.rand(batch, *GRID_SHAPE) * 2.0 - 0.5
    grid[:, :3] = 1.0  # the first and last rows: the padding's neighbours
    grid[:, -3:] = -1.0
    vector = torch.rand(batch, vector_size(state))
    with torch.no_grad():
        expected = net(grid, vector)
        got = net.forward_batch(grid, vector)
    assert got.shape == expected.shape == (batch, 3)
    assert_close_to_scale(got, expected, VALUE_TOLERANCE)


def test_forward_batch_sees_every_cell_where_forward_does() -> None:
    """One cell changed at a time moves both forms' Q-values alike (windows, padding, order)."""
    torch.manual_seed(0)
    net = _perturbed(QNetwork(), seed=0)
    base = torch.rand(1, *GRID_SHAPE)
    vector = torch.rand(1, 3)
    grids = base.repeat(GRID_SHAPE[0], 1)
    grids[range(GRID_SHAPE[0]), range(GRID_SHAPE[0])] += 5.0
    with torch.no_grad():
        expected = net(grids, vector.expand(GRID_SHAPE[0], 3)) - net(base, vector)
        got = net.forward_batch(grids, vector.expand(GRID_SHAPE[0], 3)) - net(base, vector)
    assert_close_to_scale(got, expected, VALUE_TOLERANCE)


def test_forward_batch_has_forwards_gradient() -> None:
    torch.manual_seed(1)
    net = _perturbed(QNetwork(dueling=True), seed=1)
    grid, vector = torch.rand(64, *GRID_SHAPE), torch.rand(64, 3)
    weights = torch.rand(64, 3)

    def gradients(q: torch.Tensor) -> list[torch.Tensor]:
        net.zero_grad(set_to_none=True)
        (q * weights).square().sum().backward()
        return [p.grad.clone() for p in net.parameters() if p.grad is not None]

    expected = gradients(net(grid, vector))
    got = gradients(net.forward_batch(grid, vector))
    assert len(got) == len(expected) == len(list(net.parameters()))
    for g, e in zip(got, expected, strict=True):
        assert_close_to_scale(g, e, GRADIENT_TOLERANCE)
