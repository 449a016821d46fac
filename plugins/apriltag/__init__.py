"""Built-in plugin ``apriltag``: AprilTag 3 tracker (via ``pupil_apriltags``) and the
``apriltag`` marker family (exact artwork of every AprilTag 3 family, recursive nesting
with ``tagCustom48h12``).

Rig elements name their family ``apriltag:FAMILY`` (``apriltag:tag36h11``,
``apriltag:tagCustom48h12`` …); see :mod:`plugins.apriltag.families` for what ``size_m``
means per family and :func:`plugins.apriltag.families.nested_rig` for nested rigs.
"""

from __future__ import annotations

import argparse

from edge import ConfigError, Registration, Subcommands, check_writable, hookimpl
from plugins.apriltag.families import AprilTagFamily
from plugins.apriltag.tracker import AprilTagTracker


@hookimpl
def watchpose_register_trackers() -> list[Registration]:
    return [
        Registration(
            "apriltag",
            AprilTagTracker,
            "AprilTag 3 tags (pupil_apriltags), any family, nested tagCustom48h12 rigs",
        )
    ]


@hookimpl
def watchpose_register_marker_families() -> list[AprilTagFamily]:
    return [AprilTagFamily()]


@hookimpl
def watchpose_register_commands(subparsers: Subcommands) -> None:
    p = subparsers.add_parser(
        "apriltag-rig",
        help="write a recursively nested AprilTag rig file (and its artwork as PNG)",
        description=(
            "Write a nested AprilTag rig (each tag printed in the central hole of the one "
            "before; tagCustom48h12 has the hole) as a rig file, and optionally the whole "
            "nested marker as a PNG at a given DPI, exact physical size."
        ),
    )
    p.add_argument("--ids", type=int, nargs="+", default=[0, 1], help="tag ids, outer first")
    p.add_argument(
        "--families",
        nargs="+",
        default=None,
        help="family per level (default tagCustom48h12 for every level)",
    )
    p.add_argument("--size-mm", type=float, default=100.0, help="outer tag's printed side, mm")
    p.add_argument("--name", default="nestmarker-apriltag", help="rig name")
    p.add_argument("--out", required=True, help="rig file to write (JSON)")
    p.add_argument("--png", help="also write the nested marker as this PNG")
    p.add_argument("--dpi", type=float, default=600.0, help="PNG resolution (dots per inch)")
    p.set_defaults(func=_run_rig_command)


def _run_rig_command(args: argparse.Namespace) -> int:
    import cv2

    from plugins.apriltag.families import nested_rig, render_rig

    if not args.size_mm > 0:
        raise ConfigError(f"--size-mm must be > 0, got {args.size_mm:g}")
    if not 30 <= args.dpi <= 2400:
        raise ConfigError(f"--dpi {args.dpi:g}: must be between 30 and 2400")
    check_writable(args.out, "--out")
    if args.png:
        check_writable(args.png, "--png")
    families = tuple(args.families or ["tagCustom48h12"] * len(args.ids))
    rig = nested_rig(
        tuple(args.ids), size_m=args.size_mm / 1000.0, families=families, name=args.name
    )
    for e in rig.elements:
        print(f"{e.name}: {e.family} id {e.marker_id}, printed side {e.size_m * 1000:.2f} mm")
    if args.png:  # the picture first: a name cv2 cannot write leaves no rig file either
        img = render_rig(rig, px_per_m=args.dpi / 0.0254, margin_m=0.01)
        try:
            written = cv2.imwrite(args.png, img)
        except cv2.error:
            written = False
        if not written:
            raise ConfigError(f"--png {args.png}: cannot write a picture there (a .png name)")
        print(f"wrote {args.png} ({img.shape[1]}×{img.shape[0]} px at {args.dpi:g} dpi)")
    rig.save(args.out)
    print(f"wrote {args.out}")
    return 0
