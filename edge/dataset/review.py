"""``dataset review``: one contact sheet per shell, for a person to look over a dataset
before training.

Each tile is a sample's image (thumbnail), with its index, camera position (mm, pose
frame), the angle of its optical axis below the horizon of the frame's xy plane, and its
gate figures (blur ρ, reprojection error px, reliability); flagged samples get a red
frame and their flag. Sheets are JPEG, ``COLS`` tiles wide, at most ``per_sheet`` tiles
each (more sheets for bigger shells).
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from edge.dataset.format import Dataset
from edge.files import WriteError, write_bytes_atomic, writing

FONT = cv2.FONT_HERSHEY_SIMPLEX


def _fmt(x: float | None, spec: str) -> str:
    return "-" if x is None or not math.isfinite(float(x)) else format(float(x), spec)


def tile(ds: Dataset, i: int, width: int, flags: dict[str, str]) -> np.ndarray:
    """The tile of the ``i``-th record: thumbnail + 3 lines of text."""
    rec = ds[i]
    img = ds.load_image(i, verify=False)
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    h = round(img.shape[0] * width / img.shape[1])
    thumb = cv2.resize(img, (width, h), interpolation=cv2.INTER_AREA)
    s = rec.sample
    x, y, z = s.pose.position * 1000.0
    axis = s.pose.rotation_world_cam()[:, 2]
    down = math.degrees(math.asin(max(-1.0, min(1.0, -float(axis[2])))))
    lines = [
        f"#{rec.index}  {s.pose_frame} shell {_fmt(s.shell_m, 'g')} m",
        f"x {x:.0f} y {y:.0f} z {z:.0f} mm  look {down:.0f} deg down",
        f"blur {_fmt(s.blur, '.2f')} reproj {_fmt(s.reprojection_error, '.2f')} px "
        f"rel {_fmt(s.reliability, '.2f')}",
    ]
    flag = flags.get(str(rec.index))
    if flag:
        lines.append(f"FLAG: {flag}")
    text_h = 16 * len(lines) + 6
    out = np.full((h + text_h, width, 3), 255, np.uint8)
    out[:h] = thumb
    for k, line in enumerate(lines):
        colour = (0, 0, 200) if line.startswith("FLAG") else (0, 0, 0)
        cv2.putText(out, line, (4, h + 15 + 16 * k), FONT, 0.4, colour, 1, cv2.LINE_AA)
    if flag:
        cv2.rectangle(out, (0, 0), (width - 1, out.shape[0] - 1), (0, 0, 255), 4)
    return out


def contact_sheets(
    ds: Dataset, out_dir: str | Path, cols: int = 6, width: int = 240, per_sheet: int = 48
) -> list[Path]:
    """Write the sheets into ``out_dir``; returns the paths of those written (each
    complete: temporary name, then renamed). A sheet that cannot be written raises one
    :class:`edge.files.WriteError`, so no sheet is ever claimed that is not there."""
    out_dir = Path(out_dir)
    with writing(out_dir):
        out_dir.mkdir(parents=True, exist_ok=True)
    flags = dict(ds.manifest.get("flags") or {})
    by_shell: dict[str, list[int]] = {}
    for i, rec in enumerate(ds):
        key = "none" if rec.sample.shell_m is None else f"{rec.sample.shell_m:g}"
        by_shell.setdefault(key, []).append(i)
    written = []
    for key, positions in sorted(by_shell.items()):
        for part, start in enumerate(range(0, len(positions), per_sheet)):
            chunk = positions[start : start + per_sheet]
            tiles = [tile(ds, i, width, flags) for i in chunk]
            th = max(t.shape[0] for t in tiles)
            rows = math.ceil(len(tiles) / cols)
            head = 34
            sheet = np.full((head + rows * (th + 6), cols * (width + 6), 3), 235, np.uint8)
            title = (
                f"{ds.object_id or ds.root.name}: shell {key} m, samples "
                f"{ds[chunk[0]].index}-{ds[chunk[-1]].index} ({len(positions)} on this shell)"
            )
            cv2.putText(sheet, title, (8, 23), FONT, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
            for k, t in enumerate(tiles):
                r, c = divmod(k, cols)
                y0, x0 = head + r * (th + 6), c * (width + 6) + 3
                sheet[y0 : y0 + t.shape[0], x0 : x0 + width] = t
            path = out_dir / f"review-shell-{key}-{part + 1}.jpg"
            ok, buf = cv2.imencode(".jpg", sheet, [cv2.IMWRITE_JPEG_QUALITY, 85])
            if not ok:
                raise WriteError(f"cannot encode the contact sheet {path} as JPEG")
            write_bytes_atomic(path, buf.tobytes())  # WriteError (one line) if it fails
            written.append(path)
    return written
