"""The points we sent and the simulator has not consumed yet, and syncing them with telemetry.

Invariant: we keep exact float64 copies of every point we sent, with the state we planned for
it (unwrapped s, d, speed, acceleration), as one (6, n) block, so that a frame's bookkeeping
(drop the consumed points, keep the next ones, append the new ones) is a few array slices
whatever the path's length. The simulator's rounded `previous_path` is only used to count
the consumed points: consumed = len(sent) - len(previous_path), checked against its first
point (float32 + 7 digits is about 1 mm off ours).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planner.messages import Telemetry

FloatArray = NDArray[np.float64]
MATCH_TOLERANCE_M = 0.05  # previous_path[0] vs our copy (float32 + 7 digits is ~1 mm)


@dataclass(slots=True)
class PointState:
    """One planned point: map position, unwrapped s, d, speed, acceleration."""

    x: float
    y: float
    s: float
    d: float
    v: float
    a: float


@dataclass(slots=True)
class SentPath:
    """Points sent and not yet consumed: rows x, y, s (unwrapped), d, v, a of `block`; `xy`,
    where known, the rows x and y as the control sent them (`block[:2].tolist()` as tuples),
    so that re-sending the points left costs two tuple slices."""

    block: FloatArray  # (6, n)
    xy: tuple[tuple[float, ...], tuple[float, ...]] | None = None

    @classmethod
    def empty(cls) -> SentPath:
        return cls(np.zeros((6, 0)))

    def __len__(self) -> int:
        return int(self.block.shape[1])

    @property
    def x(self) -> FloatArray:
        return self.block[0]

    @property
    def y(self) -> FloatArray:
        return self.block[1]

    @property
    def d(self) -> FloatArray:
        return self.block[3]

    def tail(self, start: int, stop: int | None = None) -> SentPath:
        xy = self.xy
        if xy is None:
            return SentPath(self.block[:, start:stop])
        return SentPath(self.block[:, start:stop], (xy[0][start:stop], xy[1][start:stop]))

    def point(self, i: int) -> PointState:
        x, y, s, d, v, a = self.block[:, i].tolist()
        return PointState(x, y, s, d, v, a)


def matches(sent: SentPath, consumed: int, t: Telemetry) -> bool:
    """Whether `consumed` points used is what previous_path says (its first point is ours)."""
    n_prev = len(t.previous_path_x)
    if consumed < 0 or consumed > len(sent):
        return False
    if n_prev == 0:
        return True
    # Both coordinates as Python floats in one call (the same IEEE differences as the numpy
    # scalars gave, without their per-operation cost).
    x, y = sent.block[:2, consumed].tolist()
    return (
        abs(x - t.previous_path_x[0]) < MATCH_TOLERANCE_M
        and abs(y - t.previous_path_y[0]) < MATCH_TOLERANCE_M
    )


def search_match(sent: SentPath, t: Telemetry) -> int:
    """Index of previous_path[0] among the sent points, or -1."""
    if not t.previous_path_x or len(sent) == 0:
        return -1
    dist = np.hypot(sent.x - t.previous_path_x[0], sent.y - t.previous_path_y[0])
    j = int(np.argmin(dist))
    if dist[j] < MATCH_TOLERANCE_M and len(sent) - j >= len(t.previous_path_x):
        return j
    return -1
