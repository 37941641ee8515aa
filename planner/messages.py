"""Wire-edge value objects: the telemetry the simulator sends and the control we answer.

Invariant: a validated `Telemetry` holds only finite numbers of the right shape. Field names
carry the wire's units (mph, degrees); conversion to SI happens once, when the scene is built.
The wire keys (`x`, `yaw`, `speed`, ...) are the aliases, so `Telemetry.model_validate(obj)`
takes the JSON object exactly as the simulator sends it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

MAX_PATH_POINTS = 1000
MAX_SENSOR_ROWS = 100
MAX_CONTROL_POINTS = 200

# A JSON number: int or float, finite; never a bool or a numeric string.
Number = Annotated[float, Field(strict=True, allow_inf_nan=False)]
SensorRow = tuple[Number, Number, Number, Number, Number, Number, Number]


class Telemetry(BaseModel):
    """One data telemetry frame (PROTOCOL.md §3.1), validated."""

    model_config = ConfigDict(frozen=True, extra="ignore")

    x_m: Number = Field(alias="x")
    y_m: Number = Field(alias="y")
    yaw_deg: Number = Field(alias="yaw")
    speed_mph: Number = Field(alias="speed")
    s_m: Number = Field(alias="s")
    d_m: Number = Field(alias="d")
    previous_path_x: tuple[Number, ...] = Field(max_length=MAX_PATH_POINTS)
    previous_path_y: tuple[Number, ...] = Field(max_length=MAX_PATH_POINTS)
    end_path_s_m: Number = Field(alias="end_path_s")
    end_path_d_m: Number = Field(alias="end_path_d")
    # Rows are [id, x, y, vx, vy, s, d] in m and m/s.
    sensor_fusion: tuple[SensorRow, ...] = Field(max_length=MAX_SENSOR_ROWS)


@dataclass(frozen=True, slots=True)
class Control:
    """The path the server answers with: map coordinates in metres, one point per 0.02 s."""

    next_x: tuple[float, ...]
    next_y: tuple[float, ...]
