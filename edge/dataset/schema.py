"""The one validation of a dataset's ``manifest.json`` and journal records: types and
ranges, each problem as one line naming the field.

:func:`manifest_problems` and :func:`record_problems` return every problem found (what
``dataset check`` lists); :func:`check_manifest` raises the first as one
:class:`~edge.errors.InputError` (what every loader does, through
:func:`edge.dataset.format.read_manifest`). :func:`edge.dataset.format.decode_record`
refuses a record with problems, so a record that reaches code has the types the format
promises (``"K": "abc"`` is one line here, never a ``ValueError`` deep in an export).

Datasets written before a key existed still pass: optional keys may be missing or
``null``; only what is there is checked.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

from edge.errors import InputError

FORMAT = "watchpose-dataset/1"
POSE_UNITS = ("m", "mm")
POSE_FRAMES = ("mcs", "object")
JOURNAL_NAME = "samples.jsonl"
IMAGES_DIR = "images"
CRC_MAX = 0xFFFFFFFF
_OBJECT_ID = re.compile(r"^[A-Za-z0-9._-]{1,64}$")
# the only image paths a journal may hold (nothing outside images/, no link tricks)
IMAGE_PATH = re.compile(r"^images/[0-9]{6,}\.(png|jpg)$")
DIST_LENGTHS = (0, 4, 5, 8, 12, 14)  # the lengths OpenCV's distortion models take


def _type(v: Any) -> str:
    text = repr(v)
    return f"{type(v).__name__} {text if len(text) <= 40 else text[:37] + '...'}"


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _finite(v: Any) -> bool:
    return _is_num(v) and math.isfinite(v)


def _numbers(v: Any, n: int | None = None, finite: bool = True) -> bool:
    ok = _finite if finite else _is_num
    return isinstance(v, list) and (n is None or len(v) == n) and all(ok(x) for x in v)


def intrinsics_problems(k: Any, where: str) -> list[str]:
    """Problems of an ``Intrinsics.to_dict()`` object: ``width``/``height`` positive
    integers, ``K`` a 3×3 array of finite numbers with positive focal lengths, ``dist``
    a list of finite numbers of a length OpenCV knows."""
    if not isinstance(k, dict):
        return [f"{where}: expected an object, got {_type(k)}"]
    out = []
    for key in ("width", "height"):
        if not _is_int(k.get(key)) or k[key] < 1:
            out.append(f"{where}.{key}: expected a positive integer, got {_type(k.get(key))}")
    K = k.get("K")
    if not (isinstance(K, list) and len(K) == 3 and all(_numbers(r, 3) for r in K)):
        out.append(f"{where}.K: expected a 3×3 array of finite numbers, got {_type(K)}")
    elif not (K[0][0] > 0 and K[1][1] > 0):
        out.append(f"{where}.K: focal lengths must be > 0, got fx {K[0][0]}, fy {K[1][1]}")
    dist = k.get("dist", [])
    if not _numbers(dist) or len(dist) not in DIST_LENGTHS:
        out.append(
            f"{where}.dist: expected {', '.join(map(str, DIST_LENGTHS[1:]))} finite numbers, "
            f"got {_type(dist)}"
        )
    return out


def _optional(
    obj: dict[str, Any], key: str, ok: Callable[[Any], bool], want: str, where: str
) -> list[str]:
    v = obj.get(key)
    if v is None or ok(v):
        return []
    return [f"{where}{key}: expected {want}, got {_type(v)}"]


def manifest_problems(m: Any) -> list[str]:
    """Every problem of a parsed manifest (empty: valid)."""
    if not isinstance(m, dict):
        return [f"manifest: expected a JSON object, got {_type(m)}"]
    if m.get("format") != FORMAT:
        return [f"manifest: format is {m.get('format')!r}, expected {FORMAT!r}"]
    out = []
    if m.get("pose_unit") not in POSE_UNITS:
        out.append(f"manifest: pose_unit {m.get('pose_unit')!r} is not one of {list(POSE_UNITS)}")
    for key, want in (("journal", JOURNAL_NAME), ("images_dir", IMAGES_DIR)):
        if key in m and m[key] != want:
            out.append(f"manifest: {key} must be {want!r}, got {_type(m[key])}")
    if m.get("intrinsics") is not None:
        out += intrinsics_problems(m["intrinsics"], "manifest: intrinsics")
    oid = m.get("object_id")
    if oid not in (None, "") and not (isinstance(oid, str) and _OBJECT_ID.match(oid)):
        out.append(f"manifest: object_id must be 1-64 of A-Z a-z 0-9 . _ -, got {_type(oid)}")
    w = "manifest: "
    is_dict, is_list = (lambda v: isinstance(v, dict)), (lambda v: isinstance(v, list))
    for key in ("rig", "object_calibration", "gates", "image", "durability", "postprocess"):
        out += _optional(m, key, is_dict, "an object", w)
    out += _optional(m, "flags", is_dict, "an object (index → reason)", w)
    for key in ("sessions", "removed", "merged_from"):
        out += _optional(m, key, is_list, "a list", w)
    if isinstance(m.get("sessions"), list) and not all(isinstance(s, dict) for s in m["sessions"]):
        out.append("manifest: sessions: every entry must be an object")
    if isinstance(m.get("rig"), dict):
        from edge.errors import ConfigError
        from edge.rig import Rig

        try:
            Rig.from_dict(m["rig"], source="manifest: rig")
        except (ConfigError, KeyError, TypeError, ValueError) as exc:
            out.append(str(exc) if isinstance(exc, ConfigError) else f"manifest: rig: {exc}")
    return out


def check_manifest(m: Any, path: str | Path) -> None:
    """:class:`InputError` (``PATH: problem``) for the first problem of manifest ``m``."""
    problems = manifest_problems(m)
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise InputError(f"{path}: {problems[0].removeprefix('manifest: ')}{more}")


def _is_motion(v: Any) -> bool:
    return isinstance(v, dict) and all(
        isinstance(k, str) and (x is None or _is_num(x)) for k, x in v.items()
    )


def record_problems(obj: Any) -> list[str]:
    """Every problem of one journal object (empty: valid). Numbers that may be unknown
    are ``null``; the pose may hold NaN (``dataset check`` reports it as a pose problem)."""
    if not isinstance(obj, dict):
        return [f"expected a JSON object, got {_type(obj)}"]
    out = []
    for key in ("index", "frame_index", "t_ns"):
        if not _is_int(obj.get(key)) or (key == "index" and obj[key] < 0):
            out.append(f"{key}: expected an integer{' >= 0' if key == 'index' else ''}, "
                       f"got {_type(obj.get(key))}")  # fmt: skip
    image = obj.get("image")
    if not (isinstance(image, str) and IMAGE_PATH.match(image)):
        out.append(f"image: expected images/NNNNNN.png|jpg inside the dataset, got {_type(image)}")
    if not _numbers(obj.get("pose"), 7, finite=False):
        out.append(f"pose: expected 7 numbers [x y z qw qx qy qz], got {_type(obj.get('pose'))}")
    if obj.get("pose_frame", "mcs") not in POSE_FRAMES:
        out.append(
            f"pose_frame: expected one of {list(POSE_FRAMES)}, got {_type(obj['pose_frame'])}"
        )
    shell = obj.get("shell_m")
    if shell is not None and not (_finite(shell) and shell > 0):
        out.append(f"shell_m: expected a positive number or null, got {_type(shell)}")
    out += _optional(obj, "viewpoint", lambda v: _numbers(v, 3), "3 finite numbers or null", "")
    for key in ("reprojection_error_px", "blur"):
        out += _optional(obj, key, lambda v: _finite(v) and v >= 0, "a number >= 0 or null", "")
    out += _optional(
        obj, "reliability", lambda v: _finite(v) and 0 <= v <= 1, "a number in [0, 1] or null", ""
    )
    out += _optional(obj, "motion", _is_motion, "an object of numbers", "")
    out += _optional(obj, "session", lambda v: isinstance(v, str), "a string", "")
    out += _optional(obj, "tracker", lambda v: isinstance(v, str), "a string", "")
    out += _optional(obj, "elements", lambda v: isinstance(v, list) and all(isinstance(x, str) for x in v), "a list of strings", "")  # fmt: skip
    for key, hi in (("bytes", None), ("crc32", CRC_MAX)):
        v = obj.get(key)
        if v is not None and not (_is_int(v) and v >= -1 and (hi is None or v <= hi)):
            out.append(f"{key}: expected an integer >= 0, got {_type(v)}")
    if obj.get("intrinsics") is not None:
        out += intrinsics_problems(obj["intrinsics"], "intrinsics")
    out += _optional(obj, "derived", lambda v: isinstance(v, dict), "an object", "")
    return out
