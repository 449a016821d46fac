"""``watchpose plugins``: what is installed, from which distribution, providing what."""

from __future__ import annotations

import argparse
import json

from edge.host.hookspecs import Subcommands
from edge.host.registry import PluginHost


def register(subparsers: Subcommands) -> None:
    p = subparsers.add_parser(
        "plugins",
        help="list installed plugins",
        description="List every loaded plugin: its name, distribution and version, the kinds "
        "of thing it provides (camera, tracker, sink, estimator, motion_source, marker_family) "
        "and the hooks it implements. WATCHPOSE_LOAD_PLUGINS=a,b limits which load.",
    )
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    entries = (getattr(args, "host", None) or PluginHost()).describe()
    if args.json:
        print(json.dumps(entries, indent=2))
        return 0
    for e in entries:
        if "error" in e:
            print(f"{e['name']}: FAILED TO LOAD: {e['error']}")
            continue
        print(f"{e['name']}  ({e['distribution']} {e['version']})")
        for item in e["provides"]:
            print(f"    {item['kind']:<14} {item['name']:<18} {item['summary']}")
        print(f"    hooks: {', '.join(e['hooks'])}")
    return 0
