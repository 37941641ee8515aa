"""Traffic digest: a hash of every traffic car's state at every tick of long closed-loop runs.

Proves that a traffic speed-up leaves the world bit for bit unchanged, over longer horizons
than the fingerprint test (tests/mock_sim/test_traffic_fingerprint.py): run it on two trees
and compare the printed hashes.

    PYTHONPATH=/work/main python scripts/traffic_digest.py > before.txt
    PYTHONPATH=$PWD       python scripts/traffic_digest.py > after.txt
    diff before.txt after.txt

Each run drives the LaneKeeper ego (lane 1, 20 m/s) with `ticks_per_frame` ticks between
controls; after every tick x, y, v, lat, lat_target and active of every car are hashed as
IEEE-754 doubles, with the id of the car the ego touches (World._colliding_car), if any.
The matrix: udacity 12 and 200 cars, dense 24 and 200 cars, scattered and parked starts,
1 and 3 ticks per frame, several seeds.
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import struct
import sys
from pathlib import Path

import numpy as np

REAL_MAP = Path(__file__).resolve().parents[2] / "shared" / "udacity" / "highway_map.csv"

# (profile, n_cars or None for the profile's, start)
SCENES: tuple[tuple[str, int | None, str], ...] = (
    ("udacity", None, "scattered"),
    ("udacity", None, "parked"),
    ("udacity", 200, "scattered"),
    ("dense", None, "scattered"),
    ("dense", None, "parked"),
    ("dense", 200, "scattered"),
)


def run_digest(
    map_path: Path | None,
    profile: str,
    n_cars: int | None,
    start: str,
    seed: int,
    tpf: int,
    ticks: int,
) -> tuple[str, int]:
    """(sha256, first 16 hex digits, of the traffic state and the ego's contact after each
    of `ticks` ticks; the number of ticks the ego touched a car)."""
    from mock_sim.api import MockSim
    from mock_sim.driver import LaneKeeper

    sim = MockSim(map_path, profile, seed, n_cars=n_cars, start=start)
    keeper = LaneKeeper(sim.track, laps=ticks * 20.0 * 0.02 / sim.track.max_s + 0.2)
    world = sim.world
    tr = world.traffic
    digest = hashlib.sha256()
    consumed = contact_ticks = 0
    while sim.ticks < ticks:
        x, y = keeper.points(consumed)
        sim.apply_control(x, y)
        for _ in range(tpf):
            sim.advance(1)
            state = np.stack(
                [tr.x, tr.y, tr.v, tr.lat, tr.lat_target, tr.active.astype(np.float64)]
            )
            digest.update(np.ascontiguousarray(state, dtype=np.float64).tobytes())
            # The ego's contact of this tick (World._colliding_car): the car's id, or -1.
            touching = world.monitor.flags.collision and world.last_collider is not None
            contact_ticks += touching
            digest.update(struct.pack("<q", world.last_collider if touching else -1))
        consumed += tpf
    return digest.hexdigest()[:16], contact_ticks


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--ticks", type=int, default=8000, help="ticks per run (default 8000)")
    parser.add_argument("--seeds", type=int, default=3, help="seeds 0..N-1 per scene (default 3)")
    parser.add_argument(
        "--map", type=Path, default=REAL_MAP, help="map file (default: the real map if present)"
    )
    args = parser.parse_args(argv)
    if args.ticks < 1 or args.seeds < 1:
        print("error: --ticks and --seeds must be at least 1", file=sys.stderr)
        return 2
    map_path = args.map if args.map.is_file() else None
    total = hashlib.sha256()
    for (profile, n_cars, start), tpf, seed in itertools.product(SCENES, (1, 3), range(args.seeds)):
        h, contact = run_digest(map_path, profile, n_cars, start, seed, tpf, args.ticks)
        total.update(h.encode())
        print(
            f"{profile} {n_cars} {start} tpf={tpf} seed={seed} {h} contact_ticks={contact}",
            flush=True,
        )
    print(f"all {total.hexdigest()[:16]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
