"""The track: waypoints in the highway_map.csv format, the generated default map, the ego start.

Invariant: a Track is immutable after loading; `s_cum[i]` is the sum of the 2D segment lengths
from waypoint 0 up to i (how the simulator sums them, PROTOCOL.md §5.1) and `max_s` includes
the closing segment. Normals (dx, dy) point right of travel; travel direction is (-dy, dx).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

LANE_WIDTH_M = 4.0
# The real map's first row: identifies the real track so its observed ego start is used as is.
_REAL_FIRST_WAYPOINT = (784.6001, 1135.571)
# Observed ego start on the real track (PROTOCOL.md §9): exact telemetry values.
_REAL_START_XY = (909.48, 1128.67)
_START_S_M = 124.8336
_START_D_M = 6.164833


def default_map_path() -> Path:
    """The project's own closed-loop three-lane highway, in the highway_map.csv format."""
    return Path(__file__).resolve().parent / "data" / "generated_highway_map.csv"


WaypointDir = tuple[float, float, float, float]
Segment = tuple[float, float, float, float, float, float]


@dataclass(frozen=True)
class Track:
    """Waypoints of a closed loop plus precomputed segment geometry (all float64, metres)."""

    x: np.ndarray
    y: np.ndarray
    s_csv: np.ndarray
    nx: np.ndarray
    ny: np.ndarray
    s_cum: np.ndarray  # cumulative 2D length at each waypoint (the simulator's sum)
    seg_len: np.ndarray  # length of segment i -> i+1 (mod N)
    max_s: float
    start_x: float
    start_y: float
    path: Path
    # Plain-list copies for the scalar per-tick code (indexing a list is much faster).
    xl: tuple[float, ...] = ()
    yl: tuple[float, ...] = ()
    nxl: tuple[float, ...] = ()
    nyl: tuple[float, ...] = ()
    s_cum_l: tuple[float, ...] = ()
    # Per waypoint c: (x, y, travel direction x, y) = (x, y, -ny, nx); per segment i -> i+1:
    # (x_i, y_i, dx, dy, dx * dx + dy * dy, s_cum_i), for the per-tick Frenet routine.
    wp_dir_l: tuple[WaypointDir, ...] = ()
    seg_l: tuple[Segment, ...] = ()

    @property
    def n(self) -> int:
        return int(self.x.size)


def parse_map_text(text: str) -> np.ndarray:
    """Rows of `x y s dx dy` (space separated, no header) as an (N, 5) float64 array."""
    rows = [line.split() for line in text.splitlines() if line.strip()]
    if len(rows) < 4:
        raise ValueError(f"a map needs at least 4 waypoints, got {len(rows)}")
    for i, row in enumerate(rows):
        if len(row) != 5:
            raise ValueError(f"map row {i + 1} has {len(row)} columns, expected 5 (x y s dx dy)")
    return np.array(rows, dtype=np.float64)


def load_track(map_path: Path | str | None = None) -> Track:
    """Load a map file (default: the generated map). Raises ValueError/OSError with a clear text."""
    path = Path(map_path) if map_path is not None else default_map_path()
    return _load_cached(path.resolve())


@cache
def _load_cached(path: Path) -> Track:
    data = parse_map_text(path.read_text())
    x, y, s_csv, nx, ny = (np.ascontiguousarray(data[:, i]) for i in range(5))
    seg_len = np.hypot(np.roll(x, -1) - x, np.roll(y, -1) - y)
    s_cum = np.concatenate([[0.0], np.cumsum(seg_len[:-1])])
    max_s = float(seg_len.sum())
    if abs(x[0] - _REAL_FIRST_WAYPOINT[0]) < 1e-3 and abs(y[0] - _REAL_FIRST_WAYPOINT[1]) < 1e-3:
        start_x, start_y = _REAL_START_XY
    else:
        sx, sy = frenet_to_xy_on_segments(x, y, s_cum, seg_len, _START_S_M, _START_D_M)
        # Like the scene's 909.48, 1128.67: a start the 7-digit wire format shows exactly.
        start_x, start_y = float(f"{sx:.7g}"), float(f"{sy:.7g}")
    for arr in (x, y, s_csv, nx, ny, s_cum, seg_len):
        arr.setflags(write=False)
    return Track(
        x,
        y,
        s_csv,
        nx,
        ny,
        s_cum,
        seg_len,
        max_s,
        start_x,
        start_y,
        path,
        tuple(x.tolist()),
        tuple(y.tolist()),
        tuple(nx.tolist()),
        tuple(ny.tolist()),
        tuple(s_cum.tolist()),
        *_frenet_tables(x.tolist(), y.tolist(), nx.tolist(), ny.tolist(), s_cum.tolist()),
    )


def _frenet_tables(
    xs: list[float], ys: list[float], nxs: list[float], nys: list[float], s_cum: list[float]
) -> tuple[tuple[WaypointDir, ...], tuple[Segment, ...]]:
    """Track.wp_dir_l and Track.seg_l, with the arithmetic frenet_from_waypoint used to do
    per call (the same operations, so the same bits)."""
    n = len(xs)
    wp_dir = tuple((xs[c], ys[c], -nys[c], nxs[c]) for c in range(n))
    segs: list[Segment] = []
    for i in range(n):
        j = (i + 1) % n
        vx, vy = xs[j] - xs[i], ys[j] - ys[i]
        segs.append((xs[i], ys[i], vx, vy, vx * vx + vy * vy, s_cum[i]))
    return wp_dir, tuple(segs)


def frenet_to_xy_on_segments(
    x: np.ndarray, y: np.ndarray, s_cum: np.ndarray, seg_len: np.ndarray, s: float, d: float
) -> tuple[float, float]:
    """Point at (s, d) on the waypoint polyline: the exact inverse of the simulator's Frenet for
    a point whose closest waypoint is on its own segment (d along the segment's right normal)."""
    n = x.size
    total = float(seg_len.sum())
    s = s % total
    i = int(np.searchsorted(s_cum, s, side="right") - 1)
    j = (i + 1) % n
    tx, ty = (x[j] - x[i]) / seg_len[i], (y[j] - y[i]) / seg_len[i]
    u = s - s_cum[i]
    # Right of travel for a direction (tx, ty) is (ty, -tx).
    return float(x[i] + u * tx + d * ty), float(y[i] + u * ty - d * tx)


# ---------------------------------------------------------------------------------------------
# Generator of the default map (deterministic; tests check it equals the committed file).

GEN_LENGTH_M = 6945.554
GEN_WAYPOINTS = 181
# Bends along the loop: (centre s as a fraction of the loop, length m, turn in degrees; + = left).
# Left turns sum to 360 + the right ones, so the loop closes counter-clockwise. Peak curvature of
# a raised-cosine bend is 2*turn/length; these stay within the real map's range (|k| <= 0.007).
_BENDS: tuple[tuple[float, float, float], ...] = (
    (0.115, 420.0, 75.0),
    (0.205, 300.0, -25.0),
    (0.285, 380.0, 62.0),
    (0.365, 330.0, 48.0),
    (0.445, 300.0, -30.0),
    (0.535, 420.0, 80.0),
    (0.620, 320.0, 42.0),
    (0.690, 260.0, -20.0),
    (0.765, 300.0, 45.0),
    (0.880, 430.0, 83.0),
)
_GEN_BBOX_MIN = (161.6546, 1134.799)
# Curve length / polyline length of the sampled waypoints, so the polyline loop is ~6945.5 m.
_CHORD_FACTOR = 1.0


def _curvature_profile(s: np.ndarray, length: float, shifts: np.ndarray) -> np.ndarray:
    k = np.zeros_like(s)
    for i, (frac, blen, turn_deg) in enumerate(_BENDS):
        c = (frac + (shifts[i] if i < shifts.size else 0.0)) * length
        u = (s - c) / blen
        inside = np.abs(u) <= 0.5
        # Raised cosine of unit integral over the bend length, scaled to the turn angle.
        k += np.where(inside, (1.0 + np.cos(2.0 * np.pi * u)) / blen, 0.0) * math.radians(turn_deg)
    return k


def _integrate(shifts: np.ndarray, length: float, step: float) -> tuple[np.ndarray, ...]:
    s = np.arange(round(length / step) + 1) * step
    k = _curvature_profile(s, length, shifts)
    k *= 2.0 * np.pi / np.trapezoid(k, s)  # exact closure of the heading
    heading = np.concatenate([[0.0], np.cumsum((k[1:] + k[:-1]) * 0.5 * step)])
    mid = 0.5 * (heading[1:] + heading[:-1])
    px = np.concatenate([[0.0], np.cumsum(np.cos(mid) * step)])
    py = np.concatenate([[0.0], np.cumsum(np.sin(mid) * step)])
    return s, k, heading, px, py


def _closing_shifts(length: float, step: float) -> np.ndarray:
    """Shift the first two bends along the loop (Newton steps) until the loop closes."""
    shifts = np.zeros(2)
    for _ in range(12):
        _, _, _, px, py = _integrate(shifts, length, step)
        err = np.array([px[-1], py[-1]])
        if np.hypot(*err) < 1e-6:
            break
        jac = np.zeros((2, 2))
        for j in range(2):
            probe = shifts.copy()
            probe[j] += 1e-4
            _, _, _, qx, qy = _integrate(probe, length, step)
            jac[:, j] = (np.array([qx[-1], qy[-1]]) - err) / 1e-4
        shifts = shifts - np.linalg.solve(jac, err)
    return shifts


def generate_map_rows() -> np.ndarray:
    """(181, 5) rows of the generated map, before text formatting."""
    step = 0.5
    length = GEN_LENGTH_M * _CHORD_FACTOR
    shifts = _closing_shifts(length, step)
    _, k, heading, px, py = _integrate(shifts, length, step)
    px += _GEN_BBOX_MIN[0] - px.min()
    py += _GEN_BBOX_MIN[1] - py.min()
    # Spacing like the real map: long steps on straights, short in bends.
    spacing = np.clip(75.0 - 14000.0 * np.abs(k), 14.0, 93.0)
    density = 1.0 / spacing
    cum_density = np.concatenate([[0.0], np.cumsum((density[1:] + density[:-1]) * 0.5 * step)])
    targets = np.arange(GEN_WAYPOINTS) * (cum_density[-1] / GEN_WAYPOINTS)
    idx = np.searchsorted(cum_density, targets)
    wx, wy = px[idx], py[idx]
    hx, hy = np.cos(heading[idx]), np.sin(heading[idx])
    # Right of travel (outward for a counter-clockwise loop).
    nx, ny = hy, -hx
    wx = np.array([float(f"{v:.7g}") for v in wx])
    wy = np.array([float(f"{v:.7g}") for v in wy])
    seg = np.hypot(np.diff(wx), np.diff(wy))
    ws = np.concatenate([[0.0], np.cumsum(seg)])
    return np.stack([wx, wy, ws, nx, ny], axis=1)


def generate_map_text() -> str:
    """The generated map in the exact highway_map.csv text format (no trailing newline)."""
    lines = []
    for wx, wy, ws, nx, ny in generate_map_rows():
        s_text = "0" if ws == 0.0 else f"{ws:.15g}"
        lines.append(f"{wx:.7g} {wy:.7g} {s_text} {nx:.7g} {ny:.7g}")
    return "\n".join(lines)


def write_generated_map(path: Path | None = None) -> Path:
    """Regenerate the committed default map (python -m mock_sim.track)."""
    out = path or default_map_path()
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(generate_map_text())
    return out


if __name__ == "__main__":
    print(write_generated_map())
