"""`lanechange serve` (placeholder until its issue lands; replaced, never kept)."""

from __future__ import annotations

import argparse

from lanechange.errors import CliError

HELP = "(serve: not built yet)"
DESCRIPTION = HELP


def add_arguments(parser: argparse.ArgumentParser) -> None:
    del parser


def run(args: argparse.Namespace) -> int:
    raise CliError("serve is not built yet")
