"""Errors the planner raises for problems a user can fix (the CLI and bridge print one line)."""


class MapError(ValueError):
    """A map file that cannot be used: missing, wrong format, too few waypoints."""


class MapMismatchError(ValueError):
    """Telemetry positions do not fit the loaded map: the simulator drives another track."""
