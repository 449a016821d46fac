"""A printable sheet at exact size: its layout (:class:`Sheet`: MCS metres → sheet
millimetres) and the writers of ``watchpose marker make`` — SVG in millimetres, PNG with its
DPI, PDF of the sheet's size — each with the 50 mm scale bar and a caption. A rig's sheet
(:mod:`edge.cli.marker`) and a ChArUco board's (:mod:`edge.cli.charuco_sheet`) share them.
"""

from __future__ import annotations

import base64
import zlib
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from edge.rig import Rig

MARGIN_MM = 10.0
BAR_MM = 50.0
FOOTER_MM = 22.0
FORMATS = ("svg", "pdf", "png")
SVG_PX_PER_MM = 24.0


@dataclass
class Sheet:
    """The print layout: MCS x/y (metres) → sheet millimetres (x right, y down)."""

    width_mm: float
    height_mm: float
    marker_h_mm: float
    x0_m: float  # MCS x at sheet x = MARGIN
    y0_m: float  # MCS y at sheet y = MARGIN (top)

    def to_mm(self, x_m: float, y_m: float) -> tuple[float, float]:
        return MARGIN_MM + (x_m - self.x0_m) * 1000.0, MARGIN_MM + (self.y0_m - y_m) * 1000.0


def caption_text(rig: Rig | str) -> str:
    """The sheet's caption: the rig's elements, or ``rig`` itself when it is a string (a
    ChArUco board's description)."""
    if isinstance(rig, str):
        return rig
    parts = [f"{e.name} {e.family} #{e.marker_id} {e.size_m * 1000:g} mm" for e in rig.elements]
    return f"rig '{rig.name}': " + " | ".join(parts) + " | print at 100 %"


def _runs(binary: np.ndarray) -> list[tuple[int, int, int, int]]:
    """Black rectangles (x, y, w, h in px) covering the dark pixels: row runs merged
    downwards while identical."""
    rects: list[list[int]] = []
    open_runs: dict[tuple[int, int], int] = {}
    for y in range(binary.shape[0]):
        row = binary[y]
        d = np.diff(np.concatenate([[0], row.astype(np.int8), [0]]))
        starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
        now: dict[tuple[int, int], int] = {}
        for a, b in zip(starts, ends):
            key = (int(a), int(b))
            if key in open_runs:
                idx = open_runs[key]
                rects[idx][3] += 1
            else:
                idx = len(rects)
                rects.append([int(a), y, int(b - a), 1])
            now[key] = idx
        open_runs = now
    return [(r[0], r[1], r[2], r[3]) for r in rects]


def write_svg(
    path: Path, rig: Rig | str, sheet: Sheet, raster: np.ndarray, px_per_mm: float
) -> None:
    W, Hmm = sheet.width_mm, sheet.height_mm
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{W:.3f}mm" height="{Hmm:.3f}mm" '
        f'viewBox="0 0 {W:.3f} {Hmm:.3f}">',
        f"<!-- units: millimetres; {caption_text(rig)} -->",
        f'<rect x="0" y="0" width="{W:.3f}" height="{Hmm:.3f}" fill="#ffffff"/>',
    ]
    binary = np.isin(raster, (0, 255)).all()
    if binary:
        out.append('<g id="marker" fill="#000000" shape-rendering="crispEdges">')
        s = 1.0 / px_per_mm
        for x, y, w, h in _runs(raster < 128):
            out.append(
                f'<rect x="{x * s:.4f}" y="{y * s:.4f}" width="{w * s:.4f}" height="{h * s:.4f}"/>'
            )
        out.append("</g>")
    else:
        _ok, png = cv2.imencode(".png", raster)
        b64 = base64.b64encode(png.tobytes()).decode("ascii")
        hmm = raster.shape[0] / px_per_mm
        out.append(
            f'<image id="marker" x="0" y="0" width="{W:.3f}" height="{hmm:.3f}" '
            f'image-rendering="pixelated" href="data:image/png;base64,{b64}"/>'
        )
    y_bar = sheet.marker_h_mm + 2 * MARGIN_MM
    out.append(f'<g id="scale-bar" transform="translate({MARGIN_MM:.3f},{y_bar:.3f})">')
    out.append(f'<rect x="0" y="0" width="{BAR_MM:.3f}" height="3" fill="#000000"/>')
    for i in range(6):
        out.append(
            f'<rect x="{min(i * 10.0, BAR_MM - 0.3):.3f}" y="3" width="0.3" height="2" fill="#000000"/>'
        )
    out.append(
        '<text x="0" y="9" font-family="Helvetica, Arial, sans-serif" font-size="3">'
        "50 mm</text></g>"
    )
    out.append(
        f'<text id="caption" x="{MARGIN_MM:.3f}" y="{y_bar + 16:.3f}" '
        f'font-family="Helvetica, Arial, sans-serif" font-size="2">{_xml(caption_text(rig))}</text>'
    )
    out.append("</svg>")
    path.write_text("\n".join(out) + "\n")


def _xml(s: str) -> str:
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def render_png(rig: Rig | str, sheet: Sheet, raster: np.ndarray, px_per_mm: float) -> np.ndarray:
    """Whole sheet (marker, scale bar, caption) as grey uint8."""
    W = raster.shape[1]
    H = round(sheet.height_mm * px_per_mm)
    img = np.full((H, W), 255, np.uint8)
    img[: raster.shape[0]] = raster
    k = px_per_mm
    y_bar = sheet.marker_h_mm + 2 * MARGIN_MM
    x0 = round(MARGIN_MM * k)
    y0 = round(y_bar * k)
    img[y0 : y0 + round(3 * k), x0 : x0 + round(BAR_MM * k)] = 0
    for i in range(6):
        x = x0 + round(min(i * 10.0, BAR_MM - 0.3) * k)
        img[y0 + round(3 * k) : y0 + round(5 * k), x : x + max(1, round(0.3 * k))] = 0
    scale = max(0.3, 2.6 * k / 22.0)
    cv2.putText(
        img, "50 mm", (x0, y0 + round(9 * k)), cv2.FONT_HERSHEY_SIMPLEX, scale, 0, 1, cv2.LINE_AA
    )
    cv2.putText(
        img,
        caption_text(rig),
        (x0, round((y_bar + 16) * k)),
        cv2.FONT_HERSHEY_SIMPLEX,
        scale * 0.55,
        0,
        1,
        cv2.LINE_AA,
    )
    return img


def write_png(path: Path, img: np.ndarray, dpi: float) -> None:
    _ok, buf = cv2.imencode(".png", img)
    data = buf.tobytes()
    # insert a pHYs chunk (pixels per metre) after IHDR so viewers print at size
    ppm = round(dpi / 0.0254)
    body = b"pHYs" + ppm.to_bytes(4, "big") * 2 + b"\x01"
    chunk = (9).to_bytes(4, "big") + body + zlib.crc32(body).to_bytes(4, "big")
    ihdr_end = 8 + 8 + 13 + 4
    path.write_bytes(data[:ihdr_end] + chunk + data[ihdr_end:])


def write_pdf(
    path: Path, rig: Rig | str, sheet: Sheet, raster: np.ndarray, px_per_mm: float
) -> None:
    """A one-page PDF: the marker raster as an image XObject at exact size (mm → pt),
    the scale bar as filled rectangles, the caption in Helvetica."""
    pt = 72.0 / 25.4
    Wpt, Hpt = sheet.width_mm * pt, sheet.height_mm * pt
    h_mm = raster.shape[0] / px_per_mm
    w_mm = raster.shape[1] / px_per_mm
    y_bar = sheet.marker_h_mm + 2 * MARGIN_MM

    def Y(y_mm: float) -> float:  # sheet mm (y down) → PDF pt (y up)
        return Hpt - y_mm * pt

    ops = [
        "q",
        f"{w_mm * pt:.4f} 0 0 {h_mm * pt:.4f} 0 {Y(h_mm):.4f} cm",
        "/Im0 Do",
        "Q",
        "0 g",
        f"{MARGIN_MM * pt:.4f} {Y(y_bar + 3):.4f} {BAR_MM * pt:.4f} {3 * pt:.4f} re f",
    ]
    for i in range(6):
        x = MARGIN_MM + min(i * 10.0, BAR_MM - 0.3)
        ops.append(f"{x * pt:.4f} {Y(y_bar + 5):.4f} {0.3 * pt:.4f} {2 * pt:.4f} re f")
    text = caption_text(rig).replace("\\", "\\\\").replace("(", "\\(").replace(")", "\\)")
    ops.append(f"BT /F1 {3 * pt:.3f} Tf {MARGIN_MM * pt:.4f} {Y(y_bar + 9):.4f} Td (50 mm) Tj ET")
    ops.append(f"BT /F1 {2 * pt:.3f} Tf {MARGIN_MM * pt:.4f} {Y(y_bar + 16):.4f} Td ({text}) Tj ET")
    content = "\n".join(ops).encode("latin-1", "replace")
    img_data = zlib.compress(np.ascontiguousarray(raster).tobytes())
    objs = [
        b"<< /Type /Catalog /Pages 2 0 R >>",
        b"<< /Type /Pages /Kids [3 0 R] /Count 1 >>",
        f"<< /Type /Page /Parent 2 0 R /MediaBox [0 0 {Wpt:.4f} {Hpt:.4f}] "
        f"/Resources << /XObject << /Im0 5 0 R >> /Font << /F1 6 0 R >> >> "
        f"/Contents 4 0 R >>".encode(),
        b"<< /Length %d >>\nstream\n" % len(content) + content + b"\nendstream",
        b"<< /Type /XObject /Subtype /Image /Width %d /Height %d /ColorSpace /DeviceGray "
        b"/BitsPerComponent 8 /Interpolate false /Filter /FlateDecode /Length %d >>\nstream\n"
        % (raster.shape[1], raster.shape[0], len(img_data))
        + img_data
        + b"\nendstream",
        b"<< /Type /Font /Subtype /Type1 /BaseFont /Helvetica >>",
    ]
    out = bytearray(b"%PDF-1.4\n%\xe2\xe3\xcf\xd3\n")
    offsets = []
    for i, body in enumerate(objs, start=1):
        offsets.append(len(out))
        out += f"{i} 0 obj\n".encode() + body + b"\nendobj\n"
    xref = len(out)
    out += f"xref\n0 {len(objs) + 1}\n0000000000 65535 f \n".encode()
    for off in offsets:
        out += f"{off:010d} 00000 n \n".encode()
    out += f"trailer\n<< /Size {len(objs) + 1} /Root 1 0 R >>\nstartxref\n{xref}\n%%EOF\n".encode()
    path.write_bytes(bytes(out))
