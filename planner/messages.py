"""Wire-edge value objects: the telemetry the simulator sends and the control we answer.

Invariant: a validated `Telemetry` holds only finite numbers of the right shape, inside generous
plausibility bounds (RELIABILITY.md F16), with `previous_path_x/y` of equal length and unique
integral sensor ids. Field names carry the wire's units (mph, degrees); conversion to SI happens
once, when the scene is built. The wire keys (`x`, `yaw`, `speed`, ...) are the aliases, so
`Telemetry.model_validate(obj)` takes the JSON object exactly as the simulator sends it.
`validation_reason(error)` turns a rejection into a short stable reason such as `missing:x`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

MAX_PATH_POINTS = 1000
MAX_SENSOR_ROWS = 100
MAX_CONTROL_POINTS = 200

# Plausibility bounds: generous (any track of about the real one's size fits with wide margins)
# but tight enough that decimal-comma garbage and absurd magnitudes are rejected.
MAX_ABS_XY_M = 100_000.0
S_RANGE_M = (-1_000.0, 100_000.0)
EGO_D_RANGE_M = (-20.0, 32.0)  # three 4 m lanes span d in [0, 12]
END_PATH_ABS_D_M = 100.0  # end_path_d is computed with a quirk and can be metres off (§5.3)
OTHER_ABS_D_M = 1_000.0  # parked cars sit at d ~ -280 before traffic spawns (PROTOCOL.md §3.1)
YAW_RANGE_DEG = (-360.0, 720.0)
SPEED_RANGE_MPH = (0.0, 250.0)
MAX_ABS_V_MPS = 200.0
MAX_SENSOR_ID = 1_000_000

# A JSON number: int or float, finite; never a bool or a numeric string.
Number = Annotated[float, Field(strict=True, allow_inf_nan=False)]
XY = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=-MAX_ABS_XY_M, le=MAX_ABS_XY_M)]
S = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=S_RANGE_M[0], le=S_RANGE_M[1])]
EgoD = Annotated[
    float, Field(strict=True, allow_inf_nan=False, ge=EGO_D_RANGE_M[0], le=EGO_D_RANGE_M[1])
]
EndD = Annotated[
    float, Field(strict=True, allow_inf_nan=False, ge=-END_PATH_ABS_D_M, le=END_PATH_ABS_D_M)
]
OtherD = Annotated[
    float, Field(strict=True, allow_inf_nan=False, ge=-OTHER_ABS_D_M, le=OTHER_ABS_D_M)
]
V = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=-MAX_ABS_V_MPS, le=MAX_ABS_V_MPS)]
SensorId = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0, le=MAX_SENSOR_ID)]
# Rows are [id, x, y, vx, vy, s, d] in m and m/s.
SensorRow = tuple[SensorId, XY, XY, V, V, S, OtherD]


class Telemetry(BaseModel):
    """One data telemetry frame (PROTOCOL.md §3.1), validated."""

    model_config = ConfigDict(frozen=True, extra="ignore")

    x_m: XY = Field(alias="x")
    y_m: XY = Field(alias="y")
    yaw_deg: Annotated[
        float, Field(strict=True, allow_inf_nan=False, ge=YAW_RANGE_DEG[0], le=YAW_RANGE_DEG[1])
    ] = Field(alias="yaw")
    speed_mph: Annotated[
        float,
        Field(strict=True, allow_inf_nan=False, ge=SPEED_RANGE_MPH[0], le=SPEED_RANGE_MPH[1]),
    ] = Field(alias="speed")
    s_m: S = Field(alias="s")
    d_m: EgoD = Field(alias="d")
    previous_path_x: tuple[XY, ...] = Field(max_length=MAX_PATH_POINTS)
    previous_path_y: tuple[XY, ...] = Field(max_length=MAX_PATH_POINTS)
    end_path_s_m: S = Field(alias="end_path_s")
    end_path_d_m: EndD = Field(alias="end_path_d")
    # Rows are [id, x, y, vx, vy, s, d] in m and m/s.
    sensor_fusion: tuple[SensorRow, ...] = Field(max_length=MAX_SENSOR_ROWS)

    @model_validator(mode="after")
    def _check_consistency(self) -> Telemetry:
        # The messages below start with a stable tag that `validation_reason` reports.
        if len(self.previous_path_x) != len(self.previous_path_y):
            raise ValueError("path_length_mismatch: previous_path_x and previous_path_y differ")
        # Validated ids are floats (strict float fields turn ints into floats): map the method
        # directly (a generator per frame cost about half a microsecond more).
        ids = [row[0] for row in self.sensor_fusion]
        if not all(map(float.is_integer, ids)):
            raise ValueError("sensor_id_not_integral: sensor_fusion ids must be whole numbers")
        if len(set(ids)) != len(ids):
            raise ValueError("sensor_id_duplicate: sensor_fusion ids must be unique")
        return self


# pydantic error type -> short kind used in reasons.
_KINDS = {
    "missing": "missing",
    "finite_number": "non_finite",
    "greater_than_equal": "implausible",
    "less_than_equal": "implausible",
    "too_long": "too_long",
    "too_short": "wrong_shape",
    "tuple_type": "wrong_type",
    "float_type": "wrong_type",
    "model_type": "wrong_type",
    "model_attributes_type": "wrong_type",
}


def validation_reason(error: ValidationError) -> str:
    """A short, stable reason for a rejected telemetry object: `kind:field`, e.g. `missing:x`,
    `wrong_type:speed`, `non_finite:yaw`, `implausible:d`, `bad_row:sensor_fusion`,
    `path_length_mismatch`. Only the first error counts, so one bad frame is one reason."""
    errors = error.errors(include_url=False, include_input=False, include_context=False)
    if not errors:
        return "invalid"
    first = errors[0]
    kind = _KINDS.get(first["type"], "invalid")
    loc = first["loc"]
    if first["type"] == "value_error":
        # Our model validator: the message is "Value error, <tag>: ...".
        message = str(first["msg"]).removeprefix("Value error, ")
        return message.split(":", 1)[0].strip() or "invalid"
    if not loc:
        return kind
    field = str(loc[0])
    if field == "sensor_fusion" and len(loc) >= 2:
        # A row: wrong length, wrong element type, implausible element...
        if kind in {"missing", "too_long", "wrong_shape"}:
            return f"bad_row:{field}"
        return f"{kind}:{field}"
    return f"{kind}:{field}"


@dataclass(frozen=True, slots=True)
class Control:
    """The path the server answers with: map coordinates in metres, one point per 0.02 s."""

    next_x: tuple[float, ...]
    next_y: tuple[float, ...]
