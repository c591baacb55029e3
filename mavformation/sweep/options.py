"""The sweepable options: the real `mavformation fly` / `plan` argparse options, minus those a sweep owns.

A grid key is an option's dest (`follower_law` for `--follower-law`); its values go through the option's
own `type` and `choices`. A case's command-line namespace is the command's parser run on the mission
alone, then the case's grid values set on it, so a sweep case is exactly what `fly` / `plan` would run.
"""

from __future__ import annotations

import argparse
import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

# set per case by the sweep itself (missions, maps, seeds, run directories), or meaningless in a sweep
# (external vehicles, a second listener, recordings, one-off outages); a plan case is the planner
# benchmark's run, which builds no maneuver (a flight case builds it)
_OWNED = frozenset({"mission", "seed", "map_index", "out", "rerun", "connect", "gcs_port", "outage", "help",
                    "maneuver"})


@dataclass(frozen=True, slots=True)
class GridOption:
    dest: str
    flag_name: str  # e.g. --follower-law, for messages
    flag: bool  # a store_true / store_false switch: values are booleans
    convert: Callable[[Any], Any]
    choices: tuple[Any, ...]


def command_parser(kind: str) -> argparse.ArgumentParser:
    """The `fly` (kind flight) or `plan` (kind plan) subcommand's own parser."""
    from mavformation.commands import fly, plan  # noqa: PLC0415 - fly loads the runtime

    top = argparse.ArgumentParser(prog="mavformation")
    subparsers = top.add_subparsers()
    (fly if kind == "flight" else plan).register(subparsers)
    parser: argparse.ArgumentParser = subparsers.choices["fly" if kind == "flight" else "plan"]
    return parser


@functools.cache
def sweep_options(kind: str) -> dict[str, GridOption]:
    out: dict[str, GridOption] = {}
    for action in command_parser(kind)._actions:
        if action.dest in _OWNED or not action.option_strings:
            continue
        flag = isinstance(action, argparse._StoreTrueAction | argparse._StoreFalseAction)
        convert = action.type if callable(action.type) else _identity
        out[action.dest] = GridOption(action.dest, action.option_strings[-1], flag, convert,
                                      tuple(action.choices) if action.choices else ())
    return out


def case_namespace(kind: str, mission: str, settings: dict[str, Any]) -> argparse.Namespace:
    """The command's namespace for `mission` with the case's grid settings (already validated)."""
    args = command_parser(kind).parse_args([mission])
    for dest, value in settings.items():
        setattr(args, dest, value)
    return args


def check_value(kind: str, dest: str, value: Any) -> None:
    """ValueError when the command would refuse `value` beyond its type (a loss of 1.5, a negative
    delay): the flight's request is built from it, as `fly` builds it."""
    if kind == "flight":
        from mavformation.commands.fly import request_from_args  # noqa: PLC0415

        request_from_args(case_namespace(kind, "mission.toml", {dest: value}))


def _identity(value: Any) -> Any:
    return value
