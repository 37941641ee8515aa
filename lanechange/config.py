"""Options from the environment and a config file, for every subcommand (pydantic-settings).

Precedence, highest first: the command line, `LANECHANGE_<COMMAND>_<OPTION>` environment
variables (e.g. `LANECHANGE_SERVE_PORT=4568`), the command's table in a TOML config file
(`--config FILE` or `LANECHANGE_CONFIG`, e.g. `[serve]` / `port = 4568`), then the defaults.
The settings model is derived from the subcommand's own argparse options, so a new option is
configurable without being declared twice; values are converted by the option's own `type`, so
an environment value means exactly what the same text means on the command line.
"""

from __future__ import annotations

import argparse
import os
import tomllib
from pathlib import Path
from typing import Any

from pydantic import Field, ValidationError, create_model
from pydantic_settings import BaseSettings, PydanticBaseSettingsSource, SettingsConfigDict

from lanechange.errors import CliError

CONFIG_ENV = "LANECHANGE_CONFIG"


def env_name(command: str, dest: str) -> str:
    return f"LANECHANGE_{command.upper()}_{dest.upper()}"


# Options whose value is a bool (`--x`, `--no-x`): read as bool from the environment or file.
_FLAG_ACTIONS = (
    argparse._StoreTrueAction,
    argparse._StoreFalseAction,
    argparse.BooleanOptionalAction,
)


def configurable_actions(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    """The options a user can set: every optional argument except --help."""
    return [
        action
        for action in parser._actions
        if action.option_strings and not isinstance(action, argparse._HelpAction)
    ]


def read_config_table(path: Path, command: str) -> dict[str, Any]:
    """The `[command]` table of a TOML config file (empty when the file has none)."""
    try:
        document = tomllib.loads(path.read_text())
    except OSError as error:
        raise CliError(f"cannot read config file {path}: {error.strerror or error}") from error
    except tomllib.TOMLDecodeError as error:
        raise CliError(f"config file {path} is not valid TOML: {error}") from error
    table = document.get(command, {})
    if not isinstance(table, dict):
        raise CliError(f"config file {path}: [{command}] must be a table of options")
    return {key.replace("-", "_"): value for key, value in table.items()}


def _settings_model(command: str, actions: list[argparse.Action]) -> type[BaseSettings]:
    fields: dict[str, Any] = {}
    for action in actions:
        flag = isinstance(action, _FLAG_ACTIONS)
        # Field names are prefixed (an option called --json must not shadow BaseModel.json);
        # the alias is the environment variable's full name.
        alias = env_name(command, action.dest)
        fields[f"opt_{action.dest}"] = (bool | None if flag else Any, Field(None, alias=alias))

    class _Base(BaseSettings):
        model_config = SettingsConfigDict(extra="forbid", case_sensitive=False)

        @classmethod
        def settings_customise_sources(
            cls,
            settings_cls: type[BaseSettings],
            init_settings: PydanticBaseSettingsSource,
            env_settings: PydanticBaseSettingsSource,
            dotenv_settings: PydanticBaseSettingsSource,
            file_secret_settings: PydanticBaseSettingsSource,
        ) -> tuple[PydanticBaseSettingsSource, ...]:
            # Environment first, so it overrides the config file (passed in as init values).
            return env_settings, init_settings

    return create_model(f"{command.title()}Settings", __base__=_Base, **fields)


def _convert(action: argparse.Action, value: Any, source: str) -> Any:
    option = action.option_strings[-1]
    if isinstance(action, _FLAG_ACTIONS):
        return value
    if isinstance(action, argparse._AppendAction):
        items = value if isinstance(value, list) else str(value).split(",")
        return [_convert_one(action, item, option, source) for item in items]
    return _convert_one(action, value, option, source)


def _convert_one(action: argparse.Action, value: Any, option: str, source: str) -> Any:
    text = str(value)
    try:
        converted = action.type(text) if callable(action.type) else text
    except (TypeError, ValueError, argparse.ArgumentTypeError) as error:
        raise CliError(f"invalid value {text!r} for {option} (from {source}): {error}") from error
    if action.choices is not None and converted not in action.choices:
        choices = ", ".join(map(str, action.choices))
        raise CliError(
            f"invalid value {text!r} for {option} (from {source}): choose from {choices}"
        )
    return converted


def settings_defaults(
    command: str,
    parser: argparse.ArgumentParser,
    config_path: Path | None = None,
) -> dict[str, Any]:
    """Option values for `command` found in the environment (os.environ) and the config file."""
    actions = configurable_actions(parser)
    by_dest = {action.dest: action for action in actions}
    file_values = read_config_table(config_path, command) if config_path else {}
    unknown = sorted(set(file_values) - set(by_dest))
    if unknown:
        raise CliError(
            f"config file {config_path}: [{command}] has no option {unknown[0]!r} "
            f"(see lanechange {command} --help)"
        )
    model = _settings_model(command, actions)
    try:
        settings = model(**{env_name(command, dest): v for dest, v in file_values.items()})
    except ValidationError as error:
        first = error.errors()[0]
        loc = str(first["loc"][0]) if first["loc"] else "?"
        dest = next((d for d in by_dest if env_name(command, d).lower() == loc.lower()), loc)
        option = by_dest[dest].option_strings[-1] if dest in by_dest else dest
        raise CliError(
            f"invalid value for {option} (env {env_name(command, dest)} or config): {first['msg']}"
        ) from error
    values: dict[str, Any] = {}
    for field, value in settings.model_dump(exclude_unset=True).items():
        if value is None:
            continue
        dest = field.removeprefix("opt_")
        name = env_name(command, dest)
        source = (
            name if any(k.upper() == name for k in os.environ) else f"config file {config_path}"
        )
        values[dest] = _convert(by_dest[dest], value, source)
    return values
