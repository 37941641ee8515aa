"""Lap progress from telemetry alone: the distance driven along the track, from the ego's s.

Used by online learning (agent/online.py), which sees only what a simulator sends: no ground
truth says when a lap is done.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

MAX_S_JUMP_M = 30.0  # a bigger s step between frames is a glitch or a teleport, not driving
# A simulator that stops at the line (`lanechange sim --laps N` does) never shows the server the
# frame past it: the last one is up to 16 ticks (7 m) short. Within this of a loop, a lap is done.
LAP_SLACK_M = 10.0


@dataclass
class LapProgress:
    """Distance driven along the track, from telemetry s (which wraps at max_s).

    Each frame adds the wrapped s difference to the previous frame; a step larger than `jump_m`
    either way (the simulator's s glitches near the start/finish line, a car put back at the
    start) is not counted. Carries over across connections, so a reconnect continues the lap.
    """

    max_s: float
    jump_m: float = MAX_S_JUMP_M
    progress_m: float = 0.0
    last_s: float | None = None
    ignored_jumps: int = 0

    def add(self, s_m: float) -> float:
        """Take one frame's s; returns the distance counted for it."""
        last, self.last_s = self.last_s, s_m
        if last is None or not math.isfinite(s_m):
            return 0.0
        half = self.max_s / 2.0
        ds = (s_m - last + half) % self.max_s - half
        if abs(ds) > self.jump_m:
            self.ignored_jumps += 1
            return 0.0
        self.progress_m += ds
        return ds

    def jumped(self, s_m: float) -> bool:
        """Would `s_m` be a jump from the last frame (not a step of driving)?"""
        if self.last_s is None:
            return False
        half = self.max_s / 2.0
        return not abs((s_m - self.last_s + half) % self.max_s - half) <= self.jump_m

    def restart(self) -> None:
        """Count from the next frame on, as at the start of a lap."""
        self.progress_m = 0.0
        self.last_s = None

    @property
    def lap_done(self) -> bool:
        return self.progress_m >= self.max_s - LAP_SLACK_M

    def next_lap(self) -> None:
        self.progress_m -= self.max_s
