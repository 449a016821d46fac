"""``watchpose marker make --charuco COLSxROWS``: a ChArUco calibration board at exact size.

The same sheet as a marker rig (SVG in millimetres, PNG with its DPI, PDF at the page's
size, a 50 mm scale bar to check the print), plus ``<name>.charuco.json``, the board file
``watchpose calibrate-camera --board`` reads. Print at 100 % and measure the scale bar:
the square size in the board file must be what the ruler says (edit ``square_mm`` and
``marker_mm`` if the printer scaled the sheet).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from edge.cli import sheet as sheet_writers
from edge.errors import ConfigError
from edge.markers.charuco import CharucoSpec


def board_sheet(spec: CharucoSpec) -> sheet_writers.Sheet:
    w_mm, h_mm = (s * 1000.0 for s in spec.size_m)
    width = max(w_mm, sheet_writers.BAR_MM + 10.0) + 2 * sheet_writers.MARGIN_MM
    return sheet_writers.Sheet(
        width, h_mm + 2 * sheet_writers.MARGIN_MM + sheet_writers.FOOTER_MM, h_mm, 0.0, 0.0
    )


def board_raster(spec: CharucoSpec, sheet: sheet_writers.Sheet, px_per_mm: float) -> np.ndarray:
    """The marker area of the sheet (board inside its white margin), grey uint8."""
    W = round(sheet.width_mm * px_per_mm)
    H = round((sheet.marker_h_mm + 2 * sheet_writers.MARGIN_MM) * px_per_mm)
    out = np.full((H, W), 255, np.uint8)
    art = spec.image(px_per_mm * 1000.0)
    m = round(sheet_writers.MARGIN_MM * px_per_mm)
    out[m : m + art.shape[0], m : m + art.shape[1]] = art
    return out


def caption(spec: CharucoSpec) -> str:
    return (
        f"ChArUco {spec.cols}x{spec.rows} squares of {spec.square_m * 1000:g} mm, markers "
        f"{spec.marker_m * 1000:g} mm, {spec.dictionary} | print at 100 %"
    )


def make_charuco(args: argparse.Namespace) -> int:
    spec = CharucoSpec.parse(args.charuco, args.square_mm, args.marker_mm, args.dict)
    formats = [f.strip().lower() for f in args.format.split(",") if f.strip()]
    bad = [f for f in formats if f not in sheet_writers.FORMATS]
    if bad:
        raise ConfigError(f"--format {bad[0]!r}; valid: {', '.join(sheet_writers.FORMATS)}")
    if not 30 <= args.dpi <= 2400:
        raise ConfigError(f"--dpi {args.dpi:g}: must be between 30 and 2400")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = args.name or spec.name
    sheet = board_sheet(spec)
    text = caption(spec)
    k = args.dpi / 25.4
    written = []
    if "svg" in formats:
        svg_k = sheet_writers.SVG_PX_PER_MM
        p = out / f"{stem}.svg"
        sheet_writers.write_svg(p, text, sheet, board_raster(spec, sheet, svg_k), svg_k)
        written.append(p)
    raster = board_raster(spec, sheet, k)
    if "png" in formats:
        p = out / f"{stem}.png"
        sheet_writers.write_png(p, sheet_writers.render_png(text, sheet, raster, k), args.dpi)
        written.append(p)
    if "pdf" in formats:
        p = out / f"{stem}.pdf"
        sheet_writers.write_pdf(p, text, sheet, raster, k)
        written.append(p)
    p = out / f"{stem}.charuco.json"
    spec.save(p)
    written.append(p)
    for path in written:
        print(path)
    return 0
