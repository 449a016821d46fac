"""The ``watchpose`` command line: host commands plus those plugins register.

Exit codes: 0 success, 1 a session or command failed, 2 bad usage, configuration or input
(one line on stderr, nothing written), 130 interrupted (Ctrl-C; 143 for SIGTERM).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
import typing
from collections.abc import Iterator

from edge import __version__
from edge.cli.startup import register_config_sections
from edge.errors import ConfigError, InputError, WatchPoseError
from edge.host.registry import PluginHost
from edge.host.text import plain_text

# Host sub-commands, one module each in edge/cli/ (`train` is the models package's own,
# registered through watchpose_register_commands like a plugin's: models/command.py).
HOST_COMMANDS = (
    "plugins",
    "config_show",
    "collect",
    "serve",
    "coverage",
    "calibrate_object",
    "track",
    "marker",
    "calibrate_camera",
    "doctor",
    "postprocess",
    "export",
    "dataset",
    "eval",
    "localize",
    "models",
    "new_object",
    "map",
)

LOG_LEVELS = ("debug", "info", "warning", "error")
# OS errors that mean a path from the command line cannot be used (exit 2, one line); a
# command that can name the flag raises ConfigError itself
PATH_ERRORS = (
    FileNotFoundError,
    FileExistsError,
    NotADirectoryError,
    IsADirectoryError,
    PermissionError,
)

log = logging.getLogger("watchpose")


class UsageError(ConfigError):
    """The command line does not parse (unknown flag, missing or malformed value)."""


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (:class:`UsageError`, exit 2 through
    :func:`main`) instead of argparse's usage block and ``SystemExit``, and whose help is
    plain text (docstrings' markup removed). Sub-commands (plugins' too) are built with
    the same class."""

    def format_help(self) -> str:
        """The help page with docstrings' reStructuredText markup removed."""
        return plain_text(super().format_help())

    def error(self, message: str) -> typing.NoReturn:
        raise _usage(self.prog.removeprefix("watchpose").strip(), message)

    def parse_args(self, args: typing.Any = None, namespace: typing.Any = None) -> typing.Any:
        """Like argparse's, but unrecognized arguments are blamed on the sub-command they
        were given to."""
        parsed, extra = self.parse_known_args(args, namespace)
        if extra:
            command = getattr(parsed, "command_name", None) or ""
            raise _usage(command, f"unrecognized arguments: {' '.join(extra)}")
        return parsed


def _usage(command: str, message: str) -> UsageError:
    """``collect: argument --max-frames: invalid int value: 'x' (see `watchpose collect
    --help`)``."""
    prog = f"watchpose {command}".strip()
    return UsageError(f"{command + ': ' if command else ''}{message} (see `{prog} --help`)")


def build_parser(host: PluginHost | None = None) -> argparse.ArgumentParser:
    parser = Parser(
        prog="watchpose",
        description="WatchPose Edge: collect camera-pose training data around an object with a "
        "Nestmarker, and localize the camera live. Run `watchpose COMMAND --help` for details.",
    )
    parser.add_argument("--version", action="version", version=f"watchpose {__version__}")
    parser.add_argument(
        "--log-level",
        default="info",
        choices=LOG_LEVELS,
        help="how much to log (default: info; debug: every frame's fate, plugin loading)",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    host = host or PluginHost()
    parser.set_defaults(host=host)
    for name in HOST_COMMANDS:
        importlib.import_module(f"edge.cli.{name}").register(sub)
    host.call_each("watchpose_register_commands", subparsers=sub)
    add_plugin_arguments(parser, host)
    state_defaults(parser)
    return parser


def state_defaults(parser: argparse.ArgumentParser) -> None:
    """Every option's help states its default: ``(default X)`` is added where the help
    text does not say it already (host and plugin commands alike)."""
    for _name, sub in [("", parser), *subcommands(parser)]:
        for action in sub._actions:
            d = action.default
            if not action.option_strings or action.help == argparse.SUPPRESS:
                continue
            if d is None or d is False or d is argparse.SUPPRESS or d == [] or d == "":
                continue
            if action.help and "default" in action.help:
                continue
            shown = ",".join(str(x) for x in d) if isinstance(d, list | tuple) else f"{d:g}" \
                if isinstance(d, float) else str(d)  # fmt: skip
            action.help = f"{action.help} (default {shown})" if action.help else f"default {shown}"


def subcommands(
    parser: argparse.ArgumentParser, prefix: tuple[str, ...] = ()
) -> Iterator[tuple[str, argparse.ArgumentParser]]:
    """Every sub-command under ``parser`` (nested ones too) as ``(name as typed, parser)``,
    e.g. ``("config show", …)``; an alias yields its parser once."""
    for action in parser._actions:
        if not isinstance(action, argparse._SubParsersAction):
            continue
        seen: set[int] = set()
        for name, sub in action.choices.items():
            if id(sub) in seen:
                continue
            seen.add(id(sub))
            path = (*prefix, name)
            yield " ".join(path), sub
            yield from subcommands(sub, path)


def add_plugin_arguments(parser: argparse.ArgumentParser, host: PluginHost) -> None:
    """Let plugins add their flags to every sub-command (``watchpose_add_arguments``) and
    record the sub-command's name in ``args.command_name``, which
    :func:`edge.cli.common.load_config` hands to ``watchpose_config_overrides``."""
    for name, sub in list(subcommands(parser)):
        sub.set_defaults(command_name=name)
        add_log_level(sub)
        host.call_each("watchpose_add_arguments", command=name, parser=sub)


def add_log_level(sub: argparse.ArgumentParser) -> None:
    """``--log-level`` after the sub-command too (``watchpose collect … --log-level
    debug``); not given there, the top-level value stands."""
    if "--log-level" in sub._option_string_actions:
        return
    sub.add_argument(
        "--log-level",
        choices=LOG_LEVELS,
        default=argparse.SUPPRESS,
        help="how much to log (as before the sub-command)",
    )


def setup_logging(level: str) -> None:
    logging.basicConfig(
        force=True,
        level=getattr(logging, level.upper()),
        format="%(asctime)s %(levelname)-7s %(name)s: %(message)s",
        datefmt="%H:%M:%S",
        stream=sys.stderr,
    )


def _early_log_level(argv: list[str]) -> str:
    """``--log-level`` read before parsing, so plugin-loading messages obey it."""
    for i, a in enumerate(argv):
        if a == "--log-level" and i + 1 < len(argv):
            return argv[i + 1]
        if a.startswith("--log-level="):
            return a.split("=", 1)[1]
    return "info"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    register_config_sections()
    try:
        level = _early_log_level(argv)
        setup_logging(level if level in LOG_LEVELS else "info")
        host = PluginHost()
        parser = build_parser(host)
        args = parser.parse_args(argv)
        if args.log_level != level:
            setup_logging(args.log_level)
        args.host = host
        args.argv = argv  # what was typed, for provenance (a model's watchpose.command)
        return int(args.func(args) or 0)
    except (ConfigError, InputError) as exc:
        print(f"watchpose: error: {exc}", file=sys.stderr)
        return 2
    except PATH_ERRORS as exc:  # a path given on the command line that cannot be used
        print(f"watchpose: error: {exc.filename}: {exc.strerror}", file=sys.stderr)
        return 2
    except WatchPoseError as exc:
        print(f"watchpose: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("watchpose: interrupted", file=sys.stderr)
        return 130
