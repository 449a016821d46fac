"""Labelled image sets a pose model is trained or evaluated on, read the same way everywhere.

:func:`open_labelled` recognises a folder by its manifest:

* a **WatchPose dataset** (``watchpose-dataset/1``, :class:`edge.dataset.Dataset`): the
  collected images and their 7-D poses; the object id is the manifest's ``object_id``,
  or, when the manifest has none (datasets written before the post-processing issue), the
  dataset folder's name;
* a **simulator render** (``watchpose-sim-dataset/1``, ``watchpose sim render``): the
  frames (``images="frames"``) or their marker-free twins (``images="clean"``, rendered
  with ``--clean``) with the primary rig's ground-truth camera pose in the MCS; the object
  id is the scene's name;
* a **Cambridge Landmarks** pose list (a ``.txt`` file: three header lines, then
  ``ImageFile X Y Z W P Q R`` with the camera centre and the *world→camera* quaternion, as
  PoseNet code and the dataset export of the post-processing issue write it; the unit is
  read from the first header line — "in mm" — else metres, as Cambridge Landmarks; a
  header that says "camera-to-world" marks this project's own convention, not inverted).
  Beside a WatchPose dataset's manifest, the object id, frame and intrinsics are the
  dataset's; otherwise the object id is the folder's name and the frame ``mcs``.

Poses are N×7 ``[x, y, z, qw, qx, qy, qz]`` in millimetres (camera centre, camera-to-world
quaternion w-first, ``w ≥ 0``) in :attr:`LabelledImages.frame` (``"mcs"`` or ``"object"``).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from edge.dataset import FORMAT as DATASET_FORMAT
from edge.dataset import MANIFEST_NAME, Dataset, decode_image
from edge.dataset.schema import intrinsics_problems
from edge.errors import InputError
from edge.files import read_inside, read_json
from edge.geometry import canonical_quat
from edge.types import Intrinsics

SIM_FORMAT = "watchpose-sim-dataset/1"
IMAGE_KINDS = ("frames", "clean")


@dataclass
class LabelledImages:
    """Images with their camera poses (mm) and what they are of."""

    source: str
    object_id: str
    frame: str
    poses_mm: np.ndarray
    names: list[str]
    loader: Callable[[int], np.ndarray]
    intrinsics: Intrinsics | None = None
    rig_names: list[str] = field(default_factory=list)
    kind: str = ""

    def __len__(self) -> int:
        return len(self.names)

    def load(self, i: int) -> np.ndarray:
        """The ``i``-th image, BGR (or grey) uint8 as stored."""
        return self.loader(i)


def _imread(root: Path, rel: str) -> np.ndarray:
    """The image ``root/rel``, read as a dataset's images are (:func:`edge.files.read_inside`:
    no symbolic link, device, FIFO or path out of ``root``); :class:`InputError`."""
    data, _ = read_inside(root, rel)
    img = decode_image(data)
    if img is None:
        raise InputError(f"{root / rel}: not a readable image")
    return img


def open_labelled(
    path: str | Path, images: str = "frames", labels: str = "marker"
) -> LabelledImages:
    """The labelled images in folder ``path`` (see the module doc). ``images`` picks a sim
    render's ``frames`` or ``clean`` views; a WatchPose dataset has one kind. ``labels``:
    a dataset's label set (``marker``, or ``refined`` after ``watchpose map``; the samples
    it does not cover are left out); anything else has only its own labels."""
    root = Path(path)
    if root.is_file() and root.suffix.lower() == ".txt":
        return _from_pose_txt(root)
    if images not in IMAGE_KINDS:
        raise InputError(f"images must be one of {IMAGE_KINDS}, got {images!r}")
    manifest_path = root / MANIFEST_NAME
    if not manifest_path.is_file():
        raise InputError(f"{root}: no {MANIFEST_NAME}: not a WatchPose dataset or sim render")
    manifest = read_json(manifest_path, "manifest", InputError)
    fmt = manifest.get("format") if isinstance(manifest, dict) else None
    if fmt == DATASET_FORMAT:
        return _from_dataset(root, labels)
    if labels != "marker":
        raise InputError(f"{root}: --labels {labels} needs a WatchPose dataset (label sets)")
    if fmt == SIM_FORMAT:
        return _from_sim(root, manifest, images)
    raise InputError(
        f"{manifest_path}: format {fmt!r}; expected {DATASET_FORMAT!r} or {SIM_FORMAT!r}"
    )


def _from_dataset(root: Path, labels: str = "marker") -> LabelledImages:
    from edge.dataset.labels import with_labels

    ds = with_labels(Dataset.open(root), labels)
    if len(ds) == 0:
        raise InputError(f"{root}: the dataset has no samples")
    frames = {r.sample.pose_frame for r in ds}
    if len(frames) != 1:
        raise InputError(f"{root}: samples in several pose frames {sorted(frames)}")
    object_id = str(ds.manifest.get("object_id") or root.resolve().name)
    rig = ds.rig
    return LabelledImages(
        source=str(root),
        object_id=object_id,
        frame=frames.pop(),
        poses_mm=ds.poses("mm"),
        names=[r.image for r in ds],
        loader=lambda i: ds.load_image(i),
        intrinsics=ds.intrinsics,
        rig_names=[rig.name] if rig is not None else [],
        kind="dataset",
    )


def _from_sim(root: Path, manifest: dict[str, Any], images: str) -> LabelledImages:
    rigs = manifest.get("rigs") or []
    if not rigs:
        raise InputError(f"{root}: the sim render names no rig")
    primary = str(rigs[0]["name"])
    folder = root / images
    if not folder.is_dir():
        hint = " (render with --clean)" if images == "clean" else ""
        raise InputError(f"{root}: no {images}/ folder{hint}")
    names, poses = [], []
    try:
        truth, _ = read_inside(root, str(manifest.get("truth", "truth.jsonl")))
        for line in truth.decode("utf-8").splitlines():
            if not line.strip():
                continue
            rec = json.loads(line)
            vec = np.asarray(rec["rigs"][primary]["camera_pose_mcs"], dtype=np.float64)
            vec = np.concatenate([vec[:3] * 1000.0, canonical_quat(vec[3:])])
            names.append(f"{images}/{Path(rec['image']).name}")
            poses.append(vec)
    except (KeyError, TypeError, ValueError, RecursionError) as exc:  # UnicodeDecodeError too
        raise InputError(f"{root}: cannot read the ground truth: {exc}") from exc
    if not names:
        raise InputError(f"{root}: the sim render has no frames")
    intr_name = str(manifest.get("intrinsics", "intrinsics.json"))
    read_inside(root, intr_name)  # a regular file inside the render, not a link
    raw = read_json(root / intr_name, "intrinsics", InputError)
    problems = intrinsics_problems(raw, f"{root / intr_name}")
    if problems:
        raise InputError(problems[0])
    intr = Intrinsics.from_dict(raw)
    scene = manifest.get("scene", {}).get("name") or root.name
    return LabelledImages(
        source=str(root),
        object_id=str(scene),
        frame="mcs",
        poses_mm=np.stack(poses),
        names=names,
        loader=lambda i: _imread(root, names[i]),
        intrinsics=intr,
        rig_names=[str(r["name"]) for r in rigs],
        kind=f"sim-{images}",
    )


def _from_pose_txt(path: Path) -> LabelledImages:
    lines = path.read_text().splitlines()
    if len(lines) < 4:
        raise InputError(f"{path}: a pose list needs 3 header lines and at least one image")
    head = lines[0]
    scale = 1.0 if " in mm" in head else 1000.0  # to millimetres
    own = "camera-to-world" in head  # this project's convention: not inverted
    names, poses = [], []
    for lineno, line in enumerate(lines[3:], start=4):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 8:
            raise InputError(f"{path}:{lineno}: expected ImageFile X Y Z W P Q R")
        try:
            v = np.array([float(x) for x in parts[1:]])
        except ValueError as exc:
            raise InputError(f"{path}:{lineno}: {exc}") from exc
        q = v[3:] if own else np.array([v[3], -v[4], -v[5], -v[6]])
        names.append(parts[0])
        poses.append(np.concatenate([v[:3] * scale, canonical_quat(q)]))
    base = path.parent
    object_id, frame, intr, rigs = base.resolve().name, "mcs", None, []
    manifest = base / MANIFEST_NAME
    if manifest.is_file() and read_json(manifest, "manifest", InputError).get("format") == (
        DATASET_FORMAT
    ):
        ds = Dataset.open(base, check_images=False)
        object_id = str(ds.manifest.get("object_id") or object_id)
        frames = {r.sample.pose_frame for r in ds}
        frame = frames.pop() if len(frames) == 1 else frame
        intr = ds.intrinsics
        rigs = [ds.rig.name] if ds.rig is not None else []
    return LabelledImages(
        source=str(path),
        object_id=object_id,
        frame=frame,
        poses_mm=np.stack(poses),
        names=names,
        loader=lambda i: _imread(base, names[i]),
        intrinsics=intr,
        rig_names=rigs,
        kind="pose-list",
    )
