"""``watchpose models``: the model registries on the search path, what each entry holds, and
removing a user's entry (a shipped one is read-only)."""

from __future__ import annotations

import argparse
import json
import shutil
from typing import Any

from edge.errors import ConfigError
from edge.host.hookspecs import Subcommands
from edge.localization import find_entry, registry_search_path, scan_registry


def register(subparsers: Subcommands) -> None:
    p = subparsers.add_parser(
        "models",
        help="list the registered pose models (user registry first, then the shipped one)",
        description="List every entry of the model registries on the search path: the user "
        "registry ($WATCHPOSE_HOME/models, else $XDG_DATA_HOME/watchpose/models, by default "
        "~/.local/share/watchpose/models), where `watchpose new-object` registers, then the "
        "shipped one (read-only). Each card is verified as it loads (its files' sizes and "
        "SHA-256). An object in both is the user's.\n\n"
        "  watchpose models\n"
        "  watchpose models remove pump-42",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--registry", metavar="DIR", help="one registry folder instead of the path")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    sub = p.add_subparsers(dest="action", metavar="ACTION")
    rm = sub.add_parser("remove", help="remove an entry of the user registry")
    rm.add_argument("name", metavar="NAME", help="the object id of the entry")
    rm.add_argument(
        "--registry",
        metavar="DIR",
        default=argparse.SUPPRESS,
        help="remove from this registry folder instead",
    )
    p.set_defaults(func=run, action=None)


def entries(registry: str | None) -> list[dict[str, Any]]:
    """Every entry on the search path (or of ``registry``) as a JSON-able dict, the one
    in use first for an object in two registries."""
    out: list[dict[str, Any]] = []
    seen: set[str] = set()
    for kind, root in registry_search_path(registry):
        if kind != "given" and not root.is_dir():
            continue
        for oid, card in sorted(scan_registry(root, kind).items()):
            files = card.data.get("files") or [{"path": card.data["model"]}]
            what = [k for k in ("model", "map") if card.data.get(k)]
            size = sum((card.folder / f["path"]).stat().st_size for f in files)
            out.append(
                {
                    "object_id": oid,
                    "registry": kind,
                    "folder": str(card.folder),
                    "frame": card.frame,
                    "rigs": list(card.rigs),
                    "holds": what,
                    "files": [f["path"] for f in files],
                    "bytes": size,
                    "in_use": oid not in seen,
                    "made_by": "new-object" if "new_object" in card.data else "",
                }
            )
            seen.add(oid)
    return out


def remove(name: str, registry: str | None) -> str:
    """Remove ``name``'s entry from the user registry (or ``registry``); a shipped entry
    is refused."""
    entry = find_entry(name, registry)
    if entry is None:
        places = ", ".join(str(root) for _k, root in registry_search_path(registry))
        raise ConfigError(f"no model {name!r} in {places}")
    kinds = {root.resolve(): kind for kind, root in registry_search_path(registry)}
    if kinds.get(entry.parent.resolve()) == "shipped":
        raise ConfigError(f"{entry} is a shipped model: read-only, not removed")
    shutil.rmtree(entry)
    return str(entry)


def run(args: argparse.Namespace) -> int:
    if args.action == "remove":
        print(f"removed {remove(args.name, args.registry)}")
        return 0
    rows = entries(args.registry)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    for kind, root in registry_search_path(args.registry):
        print(f"{kind} registry: {root}" + ("" if root.is_dir() else " (none yet)"))
    if not rows:
        print("no models (watchpose new-object NAME trains and registers one)")
    for r in rows:
        shadow = "" if r["in_use"] else "  (shadowed by the user's)"
        holds = " + ".join("regressor" if h == "model" else "feature map" for h in r["holds"])
        print(
            f"  {r['object_id']:<16} {r['registry']:<8} {r['bytes'] / 1e6:6.1f} MB  "
            f"{holds:<23} {r['folder']}{shadow}"
        )
    return 0
