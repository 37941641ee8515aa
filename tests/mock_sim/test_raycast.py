"""The sorted raycast gives the all-pairs raycast's answer bit for bit (mock_sim.raycast)."""

from __future__ import annotations

import numpy as np

from mock_sim import raycast


def _scene(rng: np.random.Generator, n: int, spread_m: float) -> tuple[np.ndarray, ...]:
    heading = rng.uniform(-np.pi, np.pi, n)
    u = np.stack((np.cos(heading), np.sin(heading)))
    xy = rng.uniform(0.0, spread_m, (2, n))
    if n > 4:
        xy[:, 1] = xy[:, 0]  # two cars on one spot
        xy[:, 3] = xy[:, 2] + u[:, 2] * 6.0  # one car straight ahead of another
        u[:, 3] = u[:, 2]
    body = np.concatenate((xy, rng.uniform(0.0, spread_m, (2, 1))), axis=1)  # + the ego
    return xy + u * raycast.SENSOR_AHEAD_M, u, body


def test_sorted_raycast_matches_all_pairs() -> None:
    rng = np.random.default_rng(5)
    hits = 0
    for _ in range(200):
        n = int(rng.integers(1, 120))
        spread = float(rng.choice([30.0, 200.0, 2000.0]))
        sensor, u, body = _scene(rng, n, spread)
        j_ref, d_ref = raycast.nearest_hit(sensor, u, body)
        j, d = raycast.nearest_hit_sorted(sensor, u, body)
        assert np.array_equal(d, d_ref)  # inf where nothing is hit
        found = d_ref < np.inf
        assert np.array_equal(j, j_ref)  # 0 where nothing is hit
        hits += int(found.sum())
    assert hits > 100  # the scenes do have hits, and ties at distance 0
