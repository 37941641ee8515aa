"""In-process laps: the mock simulator's API driving a planner controller, no socket, no torch.

The same controller as the bridge minus the websocket: each frame is the telemetry the wire
would carry (built without the text round trip: agent/sim_telemetry.py), except a frame the
planner holds, which is answered from the two numbers it reads (`FrameDriver`); the controls
are the same either way. Used by the evaluation, the planner benchmark and the lap-matrix
check (`python -m agent.rollout --matrix`).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from agent.sim_telemetry import sim_telemetry
from mock_sim.api import MockSim
from mock_sim.track import default_map_path
from mock_sim.traffic_config import TRAFFIC_PROFILES
from planner.config import PlannerConfig
from planner.lane_controller import LaneChangeController
from planner.messages import Control
from planner.policies import AdversarialPolicy, KeepLanePolicy, RandomPolicy, RuleBasedPolicy
from planner.track import Track

DEFAULT_MAX_SIM_S = 900.0  # a lap takes ~330 s at 47 MPH; 900 s means the car is stuck

# The policies this torch-free runner can build by name (lanechange.policies adds the DQN ones).
_POLICIES: dict[str, tuple[Callable[[int], Any], bool]] = {
    "keep-lane": (lambda seed: KeepLanePolicy(), True),
    "rule-based": (lambda seed: RuleBasedPolicy(), True),
    "random": (lambda seed: RandomPolicy(seed), True),
    "adversarial": (lambda seed: AdversarialPolicy(), True),
}

_TRACKS: dict[Path, Track] = {}


def load_track(map_path: Path | None) -> Track:
    """The planner's Track for a map file (None: the generated default), cached per path."""
    path = Path(map_path) if map_path is not None else default_map_path()
    if path not in _TRACKS:
        _TRACKS[path] = Track.from_csv(path)
    return _TRACKS[path]


def make_controller(
    policy_name: str,
    map_path: Path | None = None,
    seed: int = 0,
    config: PlannerConfig | None = None,
) -> LaneChangeController:
    if policy_name not in _POLICIES:
        raise ValueError(f"unknown policy {policy_name!r}; choose from {', '.join(_POLICIES)}")
    build, safety = _POLICIES[policy_name]
    return LaneChangeController(
        load_track(map_path), build(seed), config or PlannerConfig(), safety_check=safety
    )


class FrameDriver:
    """One in-process frame at a time: the controller answers the sim's frame, the sim takes
    the answer and advances. A frame the planner holds reads only the path's head
    (`MockSim.path_head`, `LaneChangeController.answer_held_frame`), so its telemetry is not
    built, and its answer, the points left unchanged, is kept by the sim without parsing
    them again (`MockSim.resend_path_left`); any other frame gets the whole telemetry. The
    controls and the laps are the same as `on_telemetry` and `apply_control` on every frame
    give (`full_frames=True`): tests/agent/test_held_answer.py, `scripts/lap_fingerprint.py
    --full-frames`. The sim must take no other controls than this driver's, since a held
    frame's answer is the path the sim already holds."""

    def __init__(
        self, controller: LaneChangeController, sim: MockSim, full_frames: bool = False
    ) -> None:
        self.sim = sim
        self.full_frames = full_frames
        # The per-frame calls bound once (a lap is ~18 000 frames at 1 tick a frame).
        self._on_telemetry = controller.on_telemetry
        self._answer_held = controller.answer_held_frame
        self._path_head = sim.path_head
        self._apply, self._resend, self._advance = (
            sim.apply_control,
            sim.resend_path_left,
            sim.advance,
        )

    def step(self, ticks: int) -> Control:
        """Answer the current frame, apply the answer, advance `ticks`; returns the answer."""
        head = None if self.full_frames else self._path_head()
        control = self._answer_held(*head) if head is not None else None
        if control is not None:
            self._resend()
        else:
            control = self._on_telemetry(sim_telemetry(self.sim))
            self._apply(control.next_x, control.next_y)
        self._advance(ticks)
        return control


def run_lap(
    policy: str | LaneChangeController,
    map_path: Path | None = None,
    traffic: str = "udacity",
    seed: int = 0,
    ticks_per_cycle: int = 1,
    max_sim_s: float = DEFAULT_MAX_SIM_S,
) -> dict[str, Any]:
    """Drive one lap in-process; the mock's lap summary plus the controller's counters."""
    controller = make_controller(policy, map_path, seed) if isinstance(policy, str) else policy
    sim = MockSim(map_path, traffic, seed)
    sim.reset(seed)
    max_ticks = int(max_sim_s / 0.02)
    started = time.perf_counter()
    frames = 0
    step = FrameDriver(controller, sim).step
    while not sim.lap_completed and sim.ticks < max_ticks:
        step(ticks_per_cycle)
        frames += 1
    summary = sim.lap_summary()
    stats = controller.stats
    summary.update(
        {
            "frames": frames,
            "decisions": stats.decisions,
            "lane_changes_started": stats.lane_changes,
            "vetoes": stats.vetoes,
            "aborts": stats.aborts,
            "illegal": stats.illegal,
            "resets": stats.resets,
            "wall_s": time.perf_counter() - started,
            "ticks_per_cycle": ticks_per_cycle,
            "seed": seed,
            "traffic": traffic,
            "map": str(map_path) if map_path is not None else "generated",
        }
    )
    summary.update({f"monitor_{k}": v for k, v in sim.monitor_values().items()})
    return summary


def total_incidents(summary: dict[str, Any]) -> int:
    return int(sum(summary["incidents"].values()))


def run_matrix(
    policies: Sequence[str],
    maps: Sequence[Path | None],
    ticks: Sequence[int],
    seeds: Sequence[int],
    traffic: str = "udacity",
    out: Callable[[str], None] = print,
) -> list[dict[str, Any]]:
    """Every combination, one lap each; prints one table row per (policy, map, K)."""
    rows: list[dict[str, Any]] = []
    out(
        f"{'policy':<11} {'map':<10} {'K':>2} {'laps':>4} {'done':>4} {'incid':>5} "
        f"{'avg_mph':>7} {'min_mph':>7} {'lc':>5} {'veto':>5} {'maxacc':>6} {'maxjerk':>7}"
    )
    for policy in policies:
        for map_path in maps:
            for k in ticks:
                laps = [run_lap(policy, map_path, traffic, s, k) for s in seeds]
                rows.extend(laps)
                speeds = [lap["avg_speed_mph"] for lap in laps]
                name = "real" if map_path is not None else "generated"
                out(
                    f"{policy:<11} {name:<10} {k:>2} {len(laps):>4} "
                    f"{sum(lap['completed_lap'] for lap in laps):>4} "
                    f"{sum(total_incidents(lap) for lap in laps):>5} "
                    f"{sum(speeds) / len(speeds):>7.2f} {min(speeds):>7.2f} "
                    f"{sum(lap['lane_changes'] for lap in laps) / len(laps):>5.1f} "
                    f"{sum(lap['vetoes'] for lap in laps) / len(laps):>5.1f} "
                    f"{max(lap['monitor_max_accel_mps2'] for lap in laps):>6.2f} "
                    f"{max(lap['monitor_max_abs_jerk_mps3'] for lap in laps):>7.2f}"
                )
    return rows


def positive_int(text: str) -> int:
    """argparse type: an integer of at least 1."""
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m agent.rollout", description=__doc__)
    parser.add_argument("--matrix", action="store_true", help="the full lap matrix of issue 4")
    parser.add_argument(
        "--policy",
        action="append",
        help=f"a policy, repeatable or comma-separated: {', '.join(_POLICIES)} "
        "(default keep-lane, rule-based)",
    )
    parser.add_argument("--real-map", type=Path, help="the real highway_map.csv (for --matrix)")
    parser.add_argument(
        "--seeds", type=positive_int, default=10, help="laps per cell with --matrix (default 10)"
    )
    parser.add_argument(
        "--ticks", type=positive_int, action="append", help="ticks per cycle (default 1, 3)"
    )
    parser.add_argument(
        "--traffic", default="udacity", choices=sorted(TRAFFIC_PROFILES), help="traffic profile"
    )
    args = parser.parse_args(argv)
    policies = [name for text in args.policy or [] for name in text.split(",") if name]
    policies = policies or ["keep-lane", "rule-based"]
    unknown = [name for name in policies if name not in _POLICIES]
    if unknown:
        parser.error(f"unknown policy {unknown[0]!r}; choose from {', '.join(_POLICIES)}")
    real = args.real_map
    if real is not None and not real.is_file():
        parser.error(f"--real-map: no map file at {real}")
    if real is None:
        guess = Path(__file__).resolve().parents[2] / "shared" / "udacity" / "highway_map.csv"
        real = guess if guess.is_file() else None
    maps: list[Path | None] = [None] + ([real] if real is not None else [])
    if real is None:
        print(
            "real map not found: pass --real-map PATH; running the generated map only",
            file=sys.stderr,
        )
    ticks = args.ticks or [1, 3]
    seeds = range(args.seeds) if args.matrix else range(min(args.seeds, 1))
    rows = run_matrix(policies, maps, ticks, list(seeds), args.traffic)
    bad = [r for r in rows if not r["completed_lap"] or total_incidents(r)]
    print(f"{len(rows)} laps, {len(bad)} with an incident or not completed")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
