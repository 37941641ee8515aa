"""`lanechange`: one console script, one subcommand per module in `lanechange.commands`.

Each command module defines `HELP` (one line), `DESCRIPTION` (the --help text),
`add_arguments(parser)` and `run(args) -> int`. Modules import their heavy dependencies
(torch, uvicorn) inside `run`, so `lanechange --help` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from lanechange.config import CONFIG_ENV, settings_defaults
from lanechange.errors import CliError

COMMANDS = ("serve", "sim", "demo", "train", "evaluate", "bench", "view", "sweep")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lanechange",
        description=(
            "Learn and serve lane-change decisions on the Udacity CarND Term 3 highway simulator: "
            "a bridge the simulator connects to, a rule-based planner, the paper's DQN and a "
            "headless mock simulator."
        ),
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log at debug level")
    parser.add_argument(
        "--config",
        type=Path,
        default=None,
        help=(
            f"TOML file with a table per command, e.g. [serve] port = 4568 (or ${CONFIG_ENV}); "
            "every option can also be set as LANECHANGE_<COMMAND>_<OPTION>, e.g. "
            "LANECHANGE_SERVE_PORT=4568. The command line wins, then the environment, then the file"
        ),
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        module = importlib.import_module(f"lanechange.commands.{name}")
        command = sub.add_parser(
            name,
            help=module.HELP,
            description=module.DESCRIPTION,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        module.add_arguments(command)
        command.set_defaults(run=module.run)
    return parser


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Parse the command line, filling unset options from the environment and config file."""
    parser = build_parser()
    args = parser.parse_args(argv)
    config_path = args.config or (
        Path(os.environ[CONFIG_ENV]) if os.environ.get(CONFIG_ENV) else None
    )
    subparser = _subparser(parser, args.command)
    defaults = settings_defaults(args.command, subparser, config_path)
    if defaults:
        subparser.set_defaults(**defaults)
        args = parser.parse_args(argv)
    return args


def _subparser(parser: argparse.ArgumentParser, command: str) -> argparse.ArgumentParser:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action.choices[command]
    raise KeyError(command)


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = parse_args(argv)
    except CliError as error:
        print(f"lanechange: error: {error}", file=sys.stderr)
        return 2
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    try:
        return int(args.run(args))
    except CliError as error:
        print(f"lanechange {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"lanechange {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
