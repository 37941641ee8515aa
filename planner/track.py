"""Track: the road centre line as a smooth closed curve, and Frenet <-> Cartesian maths on it.

The map is sparse (waypoints 16-93 m apart). The simulator measures s and d against the
straight polyline through the waypoints, so its lane monitors follow that polyline. An
interpolating spline bulges up to 1.3 m away from it between far waypoints on curves, which
would put the outer lanes outside the simulator's lane limits. So the centre line is a
least-squares periodic cubic B-spline fitted to the densely sampled polyline (uniform knots
about 30 m apart): C2-smooth and within about 0.8 m of the polyline on the real map.

Invariants:
- s is the spline parameter, equal to the polyline's arc length at the knots' scale; it runs
  over [0, max_s) where max_s is the closed polyline's length (6945.554 m on the real map), so
  it agrees with the simulator's s to about a metre. Every function takes any real s and wraps it.
- d is signed, positive to the right of travel (the map's dx, dy side), lanes at d = 2, 6, 10.
- `to_xy(*to_frenet(x, y))` returns (x, y) within micrometres for points within 12 m of the
  centre line (curvature radius here is > 100 m, so the projection is unique).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree
from threadpoolctl import threadpool_limits

from planner.errors import MapError, MapMismatchError
from planner.frame_kernels import project_kernel, xy_kernel

FloatArray = NDArray[np.float64]

KNOT_SPACING_M = 30.0
MIN_WAYPOINTS = 4
# Telemetry whose (s, d) lands farther than this from its (x, y) on our map: wrong map.
MAP_MISMATCH_M = 20.0

# Uniform cubic B-spline on one knot interval, as a polynomial in t in [0, 1):
# value = sum_k coef[k] * basis_k(t), basis_k(t) = BASIS[k] @ [1, t, t^2, t^3].
_BASIS = (
    np.array(
        [
            [1.0, -3.0, 3.0, -1.0],
            [4.0, 0.0, -6.0, 3.0],
            [1.0, 3.0, 3.0, -3.0],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )
    / 6.0
)


def _basis_values(t: FloatArray) -> FloatArray:
    """The 4 basis weights at each t, shape (n, 4)."""
    powers = np.stack([np.ones_like(t), t, t * t, t * t * t], axis=1)
    result: FloatArray = powers @ _BASIS.T
    return result


def load_waypoints(path: Path) -> FloatArray:
    """Read a `x y s dx dy` map file; raise MapError with one clear line when it is unusable."""
    path = Path(path)
    if not path.is_file():
        raise MapError(f"map file not found: {path} (pass --map PATH to a highway_map.csv)")
    try:
        rows = [line.split() for line in path.read_text().splitlines() if line.strip()]
        data = np.array(rows, dtype=np.float64)
    except (ValueError, UnicodeDecodeError) as exc:
        raise MapError(
            f"map file {path} is not 5 numeric columns 'x y s dx dy' per line: {exc}"
        ) from None
    if data.ndim != 2 or data.shape[1] != 5:
        raise MapError(f"map file {path}: every line must have 5 numbers 'x y s dx dy'")
    if len(data) < MIN_WAYPOINTS:
        raise MapError(
            f"map file {path}: needs at least {MIN_WAYPOINTS} waypoints, got {len(data)}"
        )
    if not np.isfinite(data).all():
        raise MapError(f"map file {path}: contains NaN or infinite values")
    return data


@dataclass(frozen=True, eq=False)
class Track:
    """Smooth closed centre line with vectorised Frenet conversions. Build with `from_csv`."""

    waypoints_xy: FloatArray = field(repr=False)  # (N, 2) map waypoints, as read
    max_s: float  # closed polyline length: s wraps here
    knot_spacing_m: float
    _poly: FloatArray = field(repr=False)  # (nk, 4, 2): per knot interval, coefficients of t^j
    _tree: cKDTree = field(repr=False)
    _table_s: FloatArray = field(repr=False)
    # The same coefficients per interval as rows, premultiplied for the hot paths:
    # x0 y0 x1 y1 x2 y2 x3 y3, then 2*x2 2*y2 3*x3 3*y3 6*x3 6*y3 (derivative factors).
    _rows: FloatArray = field(repr=False)  # (14, nk)
    # The map's (dx, dy) right-vectors when read from a file: the simulator's own Frenet uses
    # them (planner/monitor_frenet.py); None for a track built from bare points.
    waypoint_normals: FloatArray | None = field(default=None, repr=False)
    # `_rows` transposed, one contiguous row of 14 floats per interval: the compiled kernels'
    # table (planner/frame_kernels.py).
    kernel_rows: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "kernel_rows", np.ascontiguousarray(self._rows.T))

    # ---- construction -------------------------------------------------------------------
    @classmethod
    def from_csv(cls, path: Path | str) -> Track:
        rows = load_waypoints(Path(path))
        track = cls.from_waypoints(rows[:, :2], source=str(path))
        object.__setattr__(track, "waypoint_normals", rows[:, 3:5].copy())
        return track

    @classmethod
    def from_waypoints(cls, xy: ArrayLike, source: str = "waypoints") -> Track:
        pts = np.asarray(xy, dtype=np.float64)
        closed = np.vstack([pts, pts[:1]])
        seg = np.hypot(*np.diff(closed, axis=0).T)
        if (seg <= 1e-6).any():
            raise MapError(f"map {source}: two consecutive waypoints coincide (row {seg.argmin()})")
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        max_s = float(cum[-1])
        nk = max(8, round(max_s / KNOT_SPACING_M))
        h = max_s / nk
        # Dense samples of the polyline, every ~0.5 m, fitted in the least-squares sense.
        s_fit = np.linspace(0.0, max_s, max(4 * nk, int(max_s / 0.5)), endpoint=False)
        idx = np.clip(np.searchsorted(cum, s_fit, side="right") - 1, 0, len(pts) - 1)
        frac = (s_fit - cum[idx]) / seg[idx]
        target = closed[idx] + (closed[idx + 1] - closed[idx]) * frac[:, None]
        u = s_fit / h
        i = np.floor(u).astype(np.int64)
        w = _basis_values(u - i)
        design = np.zeros((len(s_fit), nk))
        rows = np.arange(len(s_fit))
        for k in range(4):
            np.add.at(design, (rows, (i - 1 + k) % nk), w[:, k])
        # On one BLAS thread: the fit's low bits depend on how many threads share its products,
        # so a 2-core machine and a Ray worker (one thread) built different tracks, and 1 lap in
        # 100 of an evaluation differed between `--ray` and a local run.
        with threadpool_limits(limits=1, user_api="blas"):
            coef, *_ = np.linalg.lstsq(design, target, rcond=None)
        padded = coef[(np.arange(nk + 3) - 1) % nk]
        # Interval i: point(t) = sum_k padded[i + k] * basis_k(t) = sum_j poly[i, j] * t^j.
        windows = padded[np.arange(nk)[:, None] + np.arange(4)]  # (nk, 4 basis, 2)
        poly = np.einsum("kj,ikc->ijc", _BASIS, windows)
        # Nearest-sample table for the Frenet initial guess (every ~1 m).
        table_s = np.linspace(0.0, max_s, int(max_s) + 1, endpoint=False)
        q = poly
        coef_rows: FloatArray = np.stack(
            [
                *(q[:, j, c] for j in range(4) for c in range(2)),
                2.0 * q[:, 2, 0],
                2.0 * q[:, 2, 1],
                3.0 * q[:, 3, 0],
                3.0 * q[:, 3, 1],
                6.0 * q[:, 3, 0],
                6.0 * q[:, 3, 1],
            ]
        )
        track = cls(pts, max_s, h, poly, cKDTree(np.zeros((1, 2))), table_s, coef_rows)
        object.__setattr__(track, "_tree", cKDTree(track.centre(table_s)))
        return track

    # ---- spline evaluation --------------------------------------------------------------
    def _local(self, s: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Per-point polynomial coefficients (n, 4, 2) and local parameter t (n, 1)."""
        nk = len(self._poly)
        u = np.mod(s, self.max_s) / self.knot_spacing_m
        i = np.minimum(u.astype(np.int64), nk - 1)
        return self._poly[i], (u - i)[:, None]

    def _eval(self, s: FloatArray, nu: int) -> FloatArray:
        """nu-th derivative (0, 1, 2) of the centre line at s, shape (n, 2)."""
        p, t = self._local(s)
        h = self.knot_spacing_m
        if nu == 0:
            return ((p[:, 3] * t + p[:, 2]) * t + p[:, 1]) * t + p[:, 0]
        if nu == 1:
            return ((3.0 * p[:, 3] * t + 2.0 * p[:, 2]) * t + p[:, 1]) / h
        return (6.0 * p[:, 3] * t + 2.0 * p[:, 2]) / (h * h)

    def centre(self, s: ArrayLike) -> FloatArray:
        """Centre-line points at s, shape (n, 2)."""
        return self._eval(np.atleast_1d(np.asarray(s, dtype=np.float64)), 0)

    def curvature(self, s: ArrayLike) -> FloatArray:
        """Signed curvature of the centre line (1/m), positive turning left."""
        s = np.atleast_1d(np.asarray(s, dtype=np.float64))
        d1 = self._eval(s, 1)
        d2 = self._eval(s, 2)
        speed = np.hypot(d1[:, 0], d1[:, 1])
        result: FloatArray = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / speed**3
        return result

    def to_xy(self, s: ArrayLike, d: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Frenet (s, d) to map (x, y); s may be any real number (wrapped)."""
        if (
            type(s) is np.ndarray
            and type(d) is np.ndarray
            and s.ndim == 1
            and s.shape == d.shape
            and s.dtype == np.float64
            and d.dtype == np.float64
        ):
            return self._xy(s, d)  # the planner's own call: skip the conversions
        s_arr, d_arr = np.broadcast_arrays(
            np.atleast_1d(np.asarray(s, dtype=np.float64)),
            np.atleast_1d(np.asarray(d, dtype=np.float64)),
        )
        return self._xy(s_arr.ravel(), d_arr.ravel())

    def _xy(self, s: FloatArray, d: FloatArray) -> tuple[FloatArray, FloatArray]:
        """to_xy on 1-D float64 arrays of equal length (the same maths as `_eval`), compiled
        (planner/frame_kernels.py `xy_kernel`; the numpy form is the tests' reference)."""
        # Contiguous arrays: one compiled signature whatever view the caller passes.
        s, d = np.ascontiguousarray(s), np.ascontiguousarray(d)
        xy = xy_kernel(self.kernel_rows, self.knot_spacing_m, self.max_s, s, d)
        return xy[0], xy[1]

    def to_frenet(
        self, x: ArrayLike, y: ArrayLike, s_guess: ArrayLike | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """Map (x, y) to Frenet (s in [0, max_s), d): Newton steps on the projection condition.

        `s_guess` (e.g. the simulator's own s, within a few metres of ours) skips the
        nearest-sample search; points where it does not converge are redone from that search.
        """
        px = np.atleast_1d(np.asarray(x, dtype=np.float64)).ravel()
        py = np.atleast_1d(np.asarray(y, dtype=np.float64)).ravel()
        if s_guess is None:
            return self._project(px, py, self._nearest_sample_s(px, py))
        guess = np.asarray(s_guess, dtype=np.float64).ravel()
        s, d, ok = self._project_checked(px, py, guess, iterations=2)
        return self._redo_unconverged(px, py, s, d, ok)

    def to_frenet_lists(
        self, xs: Sequence[float], ys: Sequence[float], s_guess: Sequence[float]
    ) -> tuple[list[float], list[float]]:
        """`to_frenet(xs, ys, s_guess)` as lists, from lists (a scene's cars)."""
        s, d = self.to_frenet(
            np.array(xs, dtype=np.float64),
            np.array(ys, dtype=np.float64),
            np.array(s_guess, dtype=np.float64),
        )
        return s.tolist(), d.tolist()

    def _redo_unconverged(
        self, px: FloatArray, py: FloatArray, s: FloatArray, d: FloatArray, ok: NDArray[np.bool_]
    ) -> tuple[FloatArray, FloatArray]:
        """Points where Newton from the guess did not converge, redone from the nearest sample."""
        if not ok.all():
            bad = ~ok
            bx, by = px[bad], py[bad]
            s[bad], d[bad] = self._project(bx, by, self._nearest_sample_s(bx, by))
        return s, d

    def _nearest_sample_s(self, px: FloatArray, py: FloatArray) -> FloatArray:
        _, idx = self._tree.query(np.stack([px, py], axis=1))
        result: FloatArray = self._table_s[idx]
        return result

    def _project(
        self, px: FloatArray, py: FloatArray, s: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        s, d, _ = self._project_checked(px, py, s)
        return s, d

    def _project_checked(
        self, px: FloatArray, py: FloatArray, s: FloatArray, iterations: int = 3
    ) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
        """Newton on (c(s) - p) . c'(s) = 0; ok where the along-track residual is < 1e-5 m.
        Compiled, point by point (planner/frame_kernels.py `project_kernel`): the operations,
        in the order, of the numpy form on 1-D arrays it replaced (x, y apart, the same bits
        as the (n, 2) form of `_eval`; both kept as references in the tests)."""
        return project_kernel(
            self.kernel_rows,
            self.knot_spacing_m,
            self.max_s,
            np.ascontiguousarray(px, dtype=np.float64),
            np.ascontiguousarray(py, dtype=np.float64),
            np.ascontiguousarray(s, dtype=np.float64),
            int(iterations),
        )

    # ---- helpers ------------------------------------------------------------------------
    def wrap_gap(self, ds: ArrayLike) -> FloatArray:
        """Wrap an s difference into [-max_s/2, max_s/2)."""
        half = 0.5 * self.max_s
        result: FloatArray = np.mod(np.asarray(ds, dtype=np.float64) + half, self.max_s) - half
        return result

    def wrap_gap_m(self, ds_m: float) -> float:
        """`wrap_gap` of one float, without numpy (Python's float % is numpy's float mod)."""
        half = 0.5 * self.max_s
        return (ds_m + half) % self.max_s - half

    def mismatch_m(self, x: float, y: float, s: float, d: float) -> float:
        """Distance between a reported position and where its reported (s, d) lies on this map."""
        # to_xy(s, d) without its conversions of the scalars (the same arrays, the same bits).
        mx, my = self._xy(np.array((s,), dtype=np.float64), np.array((d,), dtype=np.float64))
        return float(np.hypot(mx[0] - x, my[0] - y))

    def check_fits(self, x: float, y: float, s: float, d: float) -> None:
        """Raise MapMismatchError when telemetry (x, y, s, d) cannot come from this map."""
        gap = self.mismatch_m(x, y, s, d)
        if gap > MAP_MISMATCH_M:
            raise MapMismatchError(
                f"telemetry does not fit the loaded map (position {gap:.0f} m from its s, d): "
                "the simulator drives another track; pass the right file with --map"
            )
