"""Pose lists as text: the Cambridge Landmarks ``dataset_train.txt`` layout, in the
Cambridge convention and in this project's own.

Both files have three header lines and then ``ImageFile X Y Z W P Q R`` per image:

* ``cambridge`` — what PoseNet, MapNet and the Cambridge Landmarks / 7-Scenes loaders
  of the PoseNet family read: ``X Y Z`` the camera centre, ``W P Q R`` the quaternion of
  the **world→camera** rotation ``R_cam←world`` (scalar first), as the VisualSFM NVM
  models behind Cambridge Landmarks store it (``x_cam = R (X − C)``). It is the
  conjugate of this project's quaternion.
* ``watchpose`` — the same layout with the dataset's own quaternion of ``R_world←cam``
  (camera→world, the journal's ``pose``); named so that nobody takes it for the former.

Positions in the unit asked for (``m`` or ``mm``), declared in the first header line.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

import numpy as np

from edge.dataset.schema import FORMAT, POSE_UNITS
from edge.errors import InputError
from edge.files import write_text_atomic
from edge.types import Sample


class PoseRecord(Protocol):
    """What a pose list needs of a record (:class:`edge.dataset.format.DatasetRecord`
    is one): its image's path, relative to the dataset root, and its sample."""

    @property
    def image(self) -> str: ...

    @property
    def sample(self) -> Sample: ...


CONVENTIONS = ("cambridge", "watchpose")
HEADER_COLUMNS = "ImageFile, Camera Position [X Y Z W P Q R]"


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """The inverse rotation of a unit quaternion ``(w, x, y, z)``; ``w`` keeps its sign."""
    q = np.asarray(q, dtype=np.float64)
    return np.array([q[0], -q[1], -q[2], -q[3]])


def pose_row(record: PoseRecord, unit: str, convention: str) -> np.ndarray:
    """``[X, Y, Z, W, P, Q, R]`` of one record in ``convention`` (see the module doc)."""
    if convention not in CONVENTIONS:
        raise InputError(f"pose convention must be one of {CONVENTIONS}, got {convention!r}")
    vec = record.sample.pose.as_vector(unit)
    if convention == "cambridge":
        vec[3:] = quat_conjugate(vec[3:])
    return vec


def header(title: str, unit: str, convention: str) -> list[str]:
    """The three header lines (the first names the units and the convention)."""
    rot = (
        "W P Q R = quaternion of the world-to-camera rotation (Cambridge Landmarks / NVM)"
        if convention == "cambridge"
        else "W P Q R = quaternion of the camera-to-world rotation (WatchPose convention, "
        "NOT Cambridge)"
    )
    return [f"{title} ({FORMAT}; X Y Z = camera centre in {unit}; {rot})", HEADER_COLUMNS, ""]


def write_pose_txt(
    out: str | Path,
    root: Path,
    records: Sequence[PoseRecord],
    unit: str,
    convention: str,
    title: str,
) -> Path:
    """Write ``out``: image paths relative to its folder, poses in ``unit``."""
    if unit not in POSE_UNITS:
        raise InputError(f"--unit must be one of {sorted(POSE_UNITS)}, got {unit!r}")
    out = Path(out)
    base = out.resolve().parent
    lines = header(title, unit, convention)
    for rec in records:
        rel = os.path.relpath((root / rec.image).resolve(), base).replace(os.sep, "/")
        row = pose_row(rec, unit, convention)
        lines.append(rel + " " + " ".join(f"{v:.9g}" for v in row))
    write_text_atomic(out, "\n".join(lines) + "\n")
    return out
