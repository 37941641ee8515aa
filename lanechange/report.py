"""Plain-text tables of lap summaries (the `{"laps": [...]}` records the mock simulator writes)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

INCIDENT_KINDS = ("max_accel", "max_jerk", "speed_limit", "out_of_lane", "collision")


def lap_table(laps: Sequence[dict[str, Any]]) -> str:
    """One row per lap: speed, lane changes, distance, time, completion and incident counts."""
    header = ["lap", "avg mph", "lane chg", "dist m", "sim s", "done", *INCIDENT_KINDS]
    rows = [header]
    for index, lap in enumerate(laps, start=1):
        incidents = lap.get("incidents", {})
        rows.append(
            [
                str(index),
                f"{lap['avg_speed_mph']:.2f}",
                str(lap["lane_changes"]),
                f"{lap['distance_m']:.0f}",
                f"{lap['sim_time_s']:.1f}",
                "yes" if lap["completed_lap"] else "NO",
                *(str(incidents.get(kind, 0)) for kind in INCIDENT_KINDS),
            ]
        )
    widths = [max(len(row[i]) for row in rows) for i in range(len(header))]
    lines = [
        "  ".join(cell.rjust(width) for cell, width in zip(row, widths, strict=True))
        for row in rows
    ]
    lines.insert(1, "  ".join("-" * width for width in widths))
    return "\n".join(lines)
