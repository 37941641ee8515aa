"""The `lanechange` command line: the composition root that wires the packages together."""
