"""``watchpose config show``: the effective configuration after file, flags and defaults."""

from __future__ import annotations

import argparse
import json

from edge.cli.common import add_session_arguments, effective_dict, host_for, load_config
from edge.host import config as config_mod
from edge.host.hookspecs import Subcommands
from edge.host.parts import check_names


def register(subparsers: Subcommands) -> None:
    p = subparsers.add_parser(
        "config",
        help="show the effective configuration",
        description="Configuration commands. The config is a TOML file (--config) plus --set "
        "overrides and flags; it is validated before anything starts.",
    )
    sub = p.add_subparsers(dest="config_command", required=True, metavar="COMMAND")
    show = sub.add_parser(
        "show",
        help="print the effective config as TOML",
        description="Print the effective config: the file, then --set overrides, then flags, "
        "with every selected plugin's option defaults filled in.",
    )
    add_session_arguments(show)
    show.add_argument("--json", action="store_true", help="print JSON instead of TOML")
    show.set_defaults(func=run_show)


def run_show(args: argparse.Namespace) -> int:
    cfg = load_config(args)
    host = host_for(cfg, args)
    check_names(host, cfg)  # the same checks as a session: unknown plugins, keys, values
    data = effective_dict(cfg, host)
    print(json.dumps(data, indent=2, default=str) if args.json else config_mod.dumps_toml(data))
    return 0
