"""`Telemetry` from an in-process producer's flat numbers, checked in one compiled pass.

Issue 11 asks that frames built by the project's own simulator skip pydantic's validation,
and that everything off a socket keep it. The skip is made safe rather than blind: one
compiled pass checks the numbers against every rule of the schema (planner/messages.py:
finite, each field's bounds, the list lengths; the ids are 0..n_cars-1, so integral, unique
and in range), and only a frame that passes every rule is built here. Any other frame gets
None, and the caller validates it with pydantic, so a bad frame's error is pydantic's own.

The object is what `Telemetry.model_validate` makes of the same frame, field for field (the
same float objects in the same tuples, the ids as floats, every field set; pydantic's
instance layout: `__dict__` plus its three slots), about 3 us instead of 6 and without the
frame's dict and row lists. tests/planner/test_trusted_telemetry.py holds the two equal over
arbitrary frames, and holds every frame this refuses to one pydantic rejects or to a rule it
keeps conservatively.
"""

from __future__ import annotations

import numba
import numpy as np

from planner.messages import (
    EGO_D_RANGE_M,
    END_PATH_ABS_D_M,
    MAX_ABS_V_MPS,
    MAX_ABS_XY_M,
    MAX_PATH_POINTS,
    MAX_SENSOR_ID,
    MAX_SENSOR_ROWS,
    OTHER_ABS_D_M,
    S_RANGE_M,
    SPEED_RANGE_MPH,
    YAW_RANGE_DEG,
    Telemetry,
)

SCALARS = 8  # x, y, yaw, speed, s, d, end_path_s, end_path_d
CAR_COLUMNS = 6  # x, y, vx, vy, s, d

# (low, high) of each number, inclusive as the schema's ge/le: the 8 scalars, then the 6 car
# columns, then a path point.
_XY = (-MAX_ABS_XY_M, MAX_ABS_XY_M)
_V = (-MAX_ABS_V_MPS, MAX_ABS_V_MPS)
_LIMITS = np.array(
    (
        _XY,
        _XY,
        YAW_RANGE_DEG,
        SPEED_RANGE_MPH,
        S_RANGE_M,
        EGO_D_RANGE_M,
        S_RANGE_M,
        (-END_PATH_ABS_D_M, END_PATH_ABS_D_M),
        _XY,
        _XY,
        _V,
        _V,
        S_RANGE_M,
        (-OTHER_ABS_D_M, OTHER_ABS_D_M),
        _XY,
    ),
    dtype=np.float64,
)
_IDS = tuple(float(i) for i in range(MAX_SENSOR_ROWS))
if _IDS[-1] > MAX_SENSOR_ID:  # pragma: no cover - the ids 0..n-1 must be within the schema's
    raise ValueError("MAX_SENSOR_ROWS exceeds MAX_SENSOR_ID")
_FIELDS = frozenset(Telemetry.model_fields)
_new = object.__new__
_set = object.__setattr__


def telemetry_from_columns(
    numbers: np.ndarray, values: list[float], n_cars: int, n_path: int
) -> Telemetry | None:
    """The validated Telemetry of a frame given as flat numbers, or None when the frame breaks
    (or might break) a rule of the schema: validate it with pydantic then.

    Layout (mock_sim's `FrameValues`): x, y, yaw, speed, s, d, end_path_s, end_path_d; then the
    cars' x, y, vx, vy, s, d, each a column of n_cars values, the car with sensor id i at place
    i; then the path's n_path x values and its n_path y values. `numbers` is a float64 array
    and `values` the same numbers as a list of floats (`numbers.tolist()`)."""
    if not (0 <= n_cars <= MAX_SENSOR_ROWS and 0 <= n_path <= MAX_PATH_POINTS):
        return None
    if len(values) != len(numbers) or not _within_limits(numbers, n_cars, n_path, _LIMITS):
        return None
    n = n_cars
    path_at = SCALARS + CAR_COLUMNS * n
    x, y, yaw, speed, s, d, end_s, end_d = values[:SCALARS]
    rows = tuple(
        zip(
            _IDS[:n],
            values[8 : 8 + n],
            values[8 + n : 8 + 2 * n],
            values[8 + 2 * n : 8 + 3 * n],
            values[8 + 3 * n : 8 + 4 * n],
            values[8 + 4 * n : 8 + 5 * n],
            values[8 + 5 * n : path_at],
            strict=True,
        )
    )
    telemetry = _new(Telemetry)
    _set(
        telemetry,
        "__dict__",
        {
            "x_m": x,
            "y_m": y,
            "yaw_deg": yaw,
            "speed_mph": speed,
            "s_m": s,
            "d_m": d,
            "previous_path_x": tuple(values[path_at : path_at + n_path]),
            "previous_path_y": tuple(values[path_at + n_path : path_at + 2 * n_path]),
            "end_path_s_m": end_s,
            "end_path_d_m": end_d,
            "sensor_fusion": rows,
        },
    )
    _set(telemetry, "__pydantic_fields_set__", set(_FIELDS))
    _set(telemetry, "__pydantic_extra__", None)
    _set(telemetry, "__pydantic_private__", None)
    return telemetry


@numba.njit(cache=True)
def _within_limits(v: np.ndarray, n_cars: int, n_path: int, limits: np.ndarray) -> bool:
    """Every number finite and within its (low, high) row of `limits` (comparisons that NaN
    fails), and `v` exactly as long as the layout says."""
    if v.shape[0] != SCALARS + CAR_COLUMNS * n_cars + 2 * n_path:
        return False
    for k in range(SCALARS):
        if not (limits[k, 0] <= v[k] <= limits[k, 1]):
            return False
    for c in range(CAR_COLUMNS):
        low, high = limits[SCALARS + c, 0], limits[SCALARS + c, 1]
        start = SCALARS + c * n_cars
        for i in range(start, start + n_cars):
            if not (low <= v[i] <= high):
                return False
    low, high = limits[SCALARS + CAR_COLUMNS, 0], limits[SCALARS + CAR_COLUMNS, 1]
    inside = True
    for i in range(SCALARS + CAR_COLUMNS * n_cars, v.shape[0]):
        inside = inside and low <= v[i] <= high
    return inside
