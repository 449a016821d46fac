"""``watchpose marker make``: printable markers at exact physical size.

Writes the rig (default: the nested-ArUco Nestmarker) as

* SVG whose ``width``/``height`` are in millimetres and whose ``viewBox`` is in
  millimetres: the marker as vector rectangles (binary artwork) or an embedded PNG;
* PNG at ``--dpi`` (the DPI is stored in the file's ``pHYs`` chunk);
* PDF (one page of the sheet's size, the marker as an image placed at exact size, the
  scale bar and caption as vectors);

each with a printed 50 mm scale bar (10 mm ticks) and a caption, plus the matching rig
file (``<name>.rig.json``) and any pattern files the marker family needs (ARToolKit
``.patt``). Artwork comes from the marker families through the plugin host.

Rig elements must be coplanar (MCS z = 0) and may be rotated only about the MCS z axis.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from edge.cli.charuco_sheet import make_charuco
from edge.cli.sheet import (
    BAR_MM,
    FOOTER_MM,
    FORMATS,
    MARGIN_MM,
    SVG_PX_PER_MM,
    Sheet,
    render_png,
    write_pdf,
    write_png,
    write_svg,
)
from edge.errors import ConfigError
from edge.host.hookspecs import Subcommands
from edge.host.registry import PluginHost
from edge.rig import Rig, RigElement, nestmarker


def register(subparsers: Subcommands) -> None:
    p = subparsers.add_parser("marker", help="printable markers")
    sub = p.add_subparsers(dest="marker_command", required=True, metavar="SUBCOMMAND")
    m = sub.add_parser(
        "make",
        help="write a marker rig as SVG/PDF/PNG at exact size with a 50 mm scale bar",
        description=__doc__.split("\n\n")[0],
    )
    m.add_argument("--rig", metavar="FILE", help="rig file to print (default: Nestmarker)")
    m.add_argument("--family", help="one element of this family, e.g. aruco:DICT_4X4_50")
    m.add_argument("--id", dest="marker_id", default="0", help="marker id (default 0)")
    m.add_argument("--size-mm", type=float, default=100.0, help="side with --family (mm)")
    m.add_argument("--out", default=".", metavar="DIR", help="output folder (default .)")
    m.add_argument("--dpi", type=float, default=300.0, help="PNG/PDF raster resolution")
    m.add_argument("--format", default="svg,pdf,png", help="comma list of svg, pdf, png")
    m.add_argument("--name", help="file name stem (default: the rig name)")
    m.add_argument(
        "--charuco",
        metavar="COLSxROWS",
        help="a ChArUco calibration board instead of a rig (e.g. 7x5 squares), with its "
        "board file for `watchpose calibrate-camera --board`",
    )
    m.add_argument("--square-mm", type=float, default=30.0, help="ChArUco square side (mm)")
    m.add_argument("--marker-mm", type=float, default=22.0, help="ChArUco marker side (mm)")
    m.add_argument("--dict", default="DICT_5X5_100", help="ChArUco marker dictionary")
    m.set_defaults(func=run)
    r = sub.add_parser(
        "rig",
        help="write a one-element rig file (one marker = its own MCS), e.g. for a Hiro marker",
        description=(
            "Write a rig file holding one square marker: its family (with the family's own "
            "variant: aruco:DICT_4X4_50, apriltag:tag36h11, artoolkit:PATTERN — a .patt file "
            "or a built-in pattern name), id and printed side. The MCS is the marker's "
            "centre, x right, y up, z out of the face."
        ),
    )
    r.add_argument("--family", required=True, help="e.g. artoolkit:hiro.patt, aruco:DICT_4X4_50")
    r.add_argument("--id", dest="marker_id", help="marker id (default 0; ARToolKit: the pattern)")
    r.add_argument("--size-mm", type=float, required=True, help="printed side of the square, mm")
    r.add_argument("--name", help="rig name (default: from the family and id)")
    r.add_argument("--out", required=True, metavar="FILE", help="rig file to write (JSON)")
    r.set_defaults(func=run_rig)


def _check_planar(rig: Rig) -> None:
    for e in rig.elements:
        if not e.known:
            raise ConfigError(f"rig {rig.name!r}: element {e.name!r} has an unknown pose")
        R = np.asarray(e.R)
        if abs(float(np.asarray(e.t)[2])) > 1e-9 or abs(R[2, 2] - 1.0) > 1e-9:
            raise ConfigError(
                f"rig {rig.name!r}: element {e.name!r} is not in the MCS z = 0 plane; "
                "marker make prints coplanar rigs only"
            )


def layout(rig: Rig) -> Sheet:
    pts = np.vstack([e.corners_mcs() for e in rig.elements])
    x0, y0 = float(pts[:, 0].min()), float(pts[:, 1].max())
    w = (float(pts[:, 0].max()) - x0) * 1000.0
    h = (y0 - float(pts[:, 1].min())) * 1000.0
    width = max(w, BAR_MM + 10.0) + 2 * MARGIN_MM
    return Sheet(width, h + 2 * MARGIN_MM + FOOTER_MM, h, x0, y0)


def render_sheet(rig: Rig, host: PluginHost, sheet: Sheet, px_per_mm: float) -> np.ndarray:
    """The marker area of the sheet (no footer) as grey uint8 at ``px_per_mm``."""
    W = round(sheet.width_mm * px_per_mm)
    H = round((sheet.marker_h_mm + 2 * MARGIN_MM) * px_per_mm)
    canvas = np.full((H, W), 255.0, np.float32)
    els = sorted(rig.elements, key=lambda e: _depth(rig, e))
    for e in els:
        art = np.asarray(host.marker_family(e.family).artwork(e, px_per_mm * 1000.0))
        n = art.shape[0]
        # artwork pixel centre (u, v) → element (x, y) → MCS → sheet px
        s = e.size_m / n
        A = np.array([[s, 0, 0.5 * s - e.size_m / 2], [0, -s, e.size_m / 2 - 0.5 * s], [0, 0, 1]])
        R2 = np.asarray(e.R)[:2, :2]
        M_el = np.eye(3)
        M_el[:2, :2] = R2
        M_el[:2, 2] = np.asarray(e.t)[:2]
        k = px_per_mm * 1000.0
        S = np.array(
            [
                [k, 0, (MARGIN_MM / 1000 - sheet.x0_m) * k - 0.5],
                [0, -k, (MARGIN_MM / 1000 + sheet.y0_m) * k - 0.5],
                [0, 0, 1],
            ]
        )
        # pixel centres: sheet px index i has centre at i; S maps metres to px edges, so −0.5
        T = S @ M_el @ A
        warped = cv2.warpAffine(art.astype(np.float32), T[:2], (W, H), flags=cv2.INTER_LINEAR)
        mask = cv2.warpAffine(np.ones_like(art, np.float32), T[:2], (W, H), flags=cv2.INTER_LINEAR)
        canvas = canvas * (1 - mask) + warped
    return np.clip(np.rint(canvas), 0, 255).astype(np.uint8)


def _depth(rig: Rig, e: RigElement) -> int:
    d = 0
    while e.parent is not None:
        e = rig.element(e.parent)
        d += 1
    return d


def resolve_rig(args: argparse.Namespace) -> Rig:
    if args.rig and args.family:
        raise ConfigError("marker make: give --rig FILE or --family F --id N, not both")
    if args.rig:
        return Rig.load(args.rig)
    mid: int | str = (
        int(args.marker_id) if str(args.marker_id).lstrip("-").isdigit() else args.marker_id
    )
    if args.family:
        if args.size_mm <= 0:
            raise ConfigError(f"--size-mm must be > 0, got {args.size_mm:g}")
        return Rig(
            name=f"{args.family.replace(':', '-')}-{mid}",
            elements=(RigElement("marker", args.family, mid, args.size_mm / 1000.0),),
        )
    return nestmarker("aruco:DICT_4X4_50", "nested-aruco:DICT_4X4_50", mid)


def make(
    rig: Rig, host: PluginHost, out_dir: Path, dpi: float, formats: list[str], stem: str
) -> list[Path]:
    """Write the sheet in ``formats`` plus rig and pattern files; returns the paths."""
    bad = [f for f in formats if f not in FORMATS]
    if bad:
        raise ConfigError(f"--format {bad[0]!r}; valid: {', '.join(FORMATS)}")
    if not 30 <= dpi <= 2400:
        raise ConfigError(f"--dpi {dpi:g}: must be between 30 and 2400")
    _check_planar(rig)
    for e in rig.elements:
        host.marker_family(e.family)  # one clear error for an unknown family
    sheet = layout(rig)
    k = dpi / 25.4
    raster = render_sheet(rig, host, sheet, k)  # a bad id fails here, before any file
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {out_dir}: cannot create: {exc.strerror or exc}") from exc
    written = []
    if "svg" in formats:
        # vector rectangles need a raster where every cell edge falls on a pixel edge: at
        # 24 px/mm the Nestmarker's 12.5 mm and 6.667 mm cells and 5 mm gaps are integral
        svg_k = SVG_PX_PER_MM
        p = out_dir / f"{stem}.svg"
        write_svg(p, rig, sheet, render_sheet(rig, host, sheet, svg_k), svg_k)
        written.append(p)
    if "png" in formats:
        p = out_dir / f"{stem}.png"
        write_png(p, render_png(rig, sheet, raster, k), dpi)
        written.append(p)
    if "pdf" in formats:
        p = out_dir / f"{stem}.pdf"
        write_pdf(p, rig, sheet, raster, k)
        written.append(p)
    p = out_dir / f"{stem}.rig.json"
    rig.save(p)
    written.append(p)
    for e in rig.elements:
        fam = host.marker_family(e.family)
        if hasattr(fam, "pattern_files"):
            for name, data in fam.pattern_files(e).items():
                q = out_dir / name
                q.write_bytes(data)
                written.append(q)
    return written


def run(args: argparse.Namespace) -> int:
    if getattr(args, "charuco", None):
        return make_charuco(args)
    host: PluginHost = getattr(args, "host", None) or PluginHost()
    rig = resolve_rig(args)
    formats = [f.strip().lower() for f in args.format.split(",") if f.strip()]
    paths = make(rig, host, Path(args.out), args.dpi, formats, args.name or rig.name)
    for p in paths:
        print(p)
    return 0


def single_rig(
    host: PluginHost, family: str, marker_id: str | None, size_mm: float, name: str | None
) -> Rig:
    """A rig of one element ``"marker"`` of ``family`` at the MCS origin. A family object
    with a ``rig_element(variant, marker_id, size_m, name)`` method (the ARToolKit one: the
    variant is its pattern) builds the element itself; otherwise the family string is the
    element's and the id is an integer when it is written as one."""
    if not size_mm > 0:
        raise ConfigError(f"--size-mm must be positive (the side in millimetres), got {size_mm:g}")
    fam = host.marker_family(family)  # one clear error for an unknown family
    mid: int | str | None = marker_id
    if marker_id is not None and str(marker_id).lstrip("-").isdigit():
        mid = int(marker_id)
    variant = family.partition(":")[2]
    build = getattr(fam, "rig_element", None)
    if build is not None:
        element = build(variant, mid, size_mm / 1000.0, "marker")
    else:
        element = RigElement("marker", family, 0 if mid is None else mid, size_mm / 1000.0)
    default = f"{element.family.replace(':', '-')}-{element.marker_id}"
    return Rig(name=name or default, elements=(element,))


def run_rig(args: argparse.Namespace) -> int:
    host: PluginHost = getattr(args, "host", None) or PluginHost()
    rig = single_rig(host, args.family, args.marker_id, args.size_mm, args.name)
    rig.save(args.out)
    e = rig.elements[0]
    print(f"wrote {args.out}: rig {rig.name!r}, {e.family} id {e.marker_id}, {args.size_mm:g} mm")
    return 0
