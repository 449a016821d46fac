"""Exports to the formats training and reconstruction code reads, each in its own
conventions (never ours under its name), with the length unit declared (``--unit``).

Poses: ours are camera→world ``(C, R_world←cam)`` in OpenCV camera axes. What each
format wants:

* ``cambridge`` — Cambridge Landmarks ``dataset_train.txt`` / ``dataset_test.txt``:
  ``ImageFile X Y Z W P Q R``, camera centre + **world→camera** quaternion
  (:mod:`edge.dataset.posetxt`); images under ``images/``;
* ``7scenes`` — ``seq-01/`` (train) and ``seq-02/`` (test) of ``frame-NNNNNN.color.png``
  and ``frame-NNNNNN.pose.txt`` (4×4 **camera→world**, OpenCV axes, translation in the
  unit), ``TrainSplit.txt`` / ``TestSplit.txt`` naming the sequences; no depth frames
  (we have none); ``intrinsics.json`` and ``index_map.txt`` beside them;
* ``colmap`` — a COLMAP text model in ``sparse/0/``: ``cameras.txt`` (``PINHOLE``, or
  ``OPENCV`` / ``FULL_OPENCV`` with distortion; principal point + 0.5 px, COLMAP's pixel
  centres are at half-integers), ``images.txt`` (**world→camera** ``QW QX QY QZ TX TY
  TZ``, then an empty line of 2-D points), empty ``points3D.txt``; ``images/``;
  ``train.txt`` / ``test.txt`` list the image names;
* ``nerfstudio`` — ``transforms.json``: ``camera_model``, ``fl_x``, ``fl_y``, ``cx``,
  ``cy`` (+ 0.5 px, as COLMAP), ``w``, ``h``, distortion ``k1 k2 p1 p2 [k3]``, and per
  frame ``file_path`` and ``transform_matrix`` = **camera→world in OpenGL axes** (x
  right, y up, z backwards: ours × diag(1, −1, −1, 1)); per-frame intrinsics where an
  image has its own; ``train_filenames`` / ``test_filenames``;
* ``kapture`` — kapture 1.1: ``mapping/`` (train) and ``query/`` (test), each with
  ``sensors/sensors.txt`` (cameras, COLMAP models and pixel convention),
  ``sensors/trajectories.txt`` (**world→camera**), ``sensors/records_camera.txt`` and
  the images in ``sensors/records_data/``; timestamps are our sample indices.

Images are hard-linked where the file system allows (else copied), each only after its
size and CRC-32 matched the journal and it decoded (:meth:`Dataset.place_image`: no link,
device or file outside the dataset is ever read, no symbolic link ever written); 7-Scenes
images are re-encoded as PNG when the source is JPEG (lossless from the decoded JPEG).

The export is written into a temporary folder beside ``--out`` and renamed onto it when
complete (:func:`edge.files.atomic_dir`): ``--out`` holds a whole export or nothing, a
run killed with ``kill -9`` leaves only that temporary, which the next run removes before
it starts again, and a full disk is one line (exit 1) with nothing left behind.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from edge import geometry
from edge.dataset import POSE_UNITS, Dataset, DatasetRecord, write_pose_txt
from edge.errors import ConfigError, InputError
from edge.files import atomic_dir, write_bytes_atomic, write_text_atomic, writing
from edge.postprocess.split import split
from edge.types import Intrinsics

FORMATS = ("cambridge", "7scenes", "colmap", "nerfstudio", "kapture")
GL_FROM_CV = np.diag([1.0, -1.0, -1.0, 1.0])
KAPTURE_HEADER = "# kapture format: 1.1"


@dataclass
class ExportReport:
    out: Path
    format: str
    unit: str
    train: int
    test: int

    def line(self) -> str:
        return (
            f"{self.out}: {self.format} export, {self.train} training and {self.test} test "
            f"image(s), lengths in {self.unit}"
        )


def write_text(path: Path, text: str) -> None:
    """A text file of the export (inside its temporary folder, synced with it)."""
    write_text_atomic(path, text, fsync=False)


def mkdir(path: Path) -> None:
    """A folder of the export; a failure is one :class:`edge.files.WriteError`."""
    with writing(path):
        path.mkdir(parents=True, exist_ok=True)


def cam_world(rec: DatasetRecord, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """``T_cam←world`` ``(R, t)`` of a record with ``t`` in the export's unit."""
    R, t = rec.sample.pose.as_cam_marker()
    return R, t * scale


def colmap_camera(k: Intrinsics) -> tuple[str, list[float]]:
    """COLMAP model name and parameters (principal point + 0.5: COLMAP puts pixel centres
    at half-integers, OpenCV at integers)."""
    fx, fy = float(k.K[0, 0]), float(k.K[1, 1])
    cx, cy = float(k.K[0, 2]) + 0.5, float(k.K[1, 2]) + 0.5
    d = np.pad(k.dist, (0, max(0, 8 - k.dist.size)))
    if not np.any(d):
        return "PINHOLE", [fx, fy, cx, cy]
    if not np.any(d[4:]):
        return "OPENCV", [fx, fy, cx, cy, *map(float, d[:4])]
    return "FULL_OPENCV", [fx, fy, cx, cy, *map(float, d[:8])]


def export(
    ds: Dataset, out: str | Path, fmt: str, split_rule: str = "random:0.2", unit: str = "m"
) -> ExportReport:
    """Write ``ds`` to ``out`` (a new or empty folder) in format ``fmt``."""
    if fmt not in FORMATS:
        raise ConfigError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    if unit not in POSE_UNITS:
        raise ConfigError(f"--unit must be one of {sorted(POSE_UNITS)}, got {unit!r}")
    out = Path(out)
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise ConfigError(f"--out {out} is not a folder; choose a new or empty folder")
    if out.exists() and any(out.iterdir()):
        what = "a dataset" if (out / "manifest.json").exists() else "files"
        raise ConfigError(f"--out {out} already holds {what}; choose an empty folder")
    if not len(ds):
        raise InputError(f"{ds.root}: the dataset holds no samples")
    if ds.intrinsics is None:
        raise InputError(f"{ds.root}: the manifest has no intrinsics")
    is_test = split(ds.records, split_rule)
    scale = POSE_UNITS[unit]
    train = [r for r, t in zip(ds.records, is_test) if not t]
    test = [r for r, t in zip(ds.records, is_test) if t]
    writer = {
        "cambridge": _cambridge,
        "7scenes": _seven_scenes,
        "colmap": _colmap,
        "nerfstudio": _nerfstudio,
        "kapture": _kapture,
    }[fmt]
    meta = {
        "format": f"watchpose-export/1 ({fmt})",
        "source": str(ds.root.resolve()),
        "object_id": ds.object_id,
        "unit": unit,
        "split": split_rule,
        "train": len(train),
        "test": len(test),
    }
    with atomic_dir(out) as tmp:
        writer(ds, tmp, train, test, unit, scale)
        write_text(tmp / "watchpose_export.json", json.dumps(meta, indent=2) + "\n")
    return ExportReport(out, fmt, unit, len(train), len(test))


# the writers' record lists: the split's train and test samples
Recs = list[DatasetRecord]


def _intrinsics(ds: Dataset, rec: DatasetRecord | None = None) -> Intrinsics:
    """The image's own intrinsics (a focal-scaled zoom), else the manifest's."""
    k = rec.intrinsics if rec is not None and rec.intrinsics is not None else ds.intrinsics
    if k is None:
        raise InputError(f"{ds.root}: the manifest has no intrinsics")
    return k


def _place_all(
    ds: Dataset, recs: Sequence[DatasetRecord], name: Callable[[DatasetRecord], Path]
) -> None:
    """Every record's image placed (verified) at ``name(record)``."""
    position = {r.index: i for i, r in enumerate(ds.records)}
    for rec in recs:
        ds.place_image(position[rec.index], name(rec))


def _into(folder: Path) -> Callable[[DatasetRecord], Path]:
    """Record → its image's name in ``folder`` (flat image folders: COLMAP, kapture)."""
    return lambda r: folder / Path(r.image).name


def _cambridge(ds: Dataset, out: Path, train: Recs, test: Recs, unit: str, scale: float) -> None:
    _place_all(ds, [*train, *test], lambda r: out / r.image)
    title = f"WatchPose {ds.object_id or ds.root.name}"
    write_pose_txt(out / "dataset_train.txt", out, train, unit, "cambridge", title)
    write_pose_txt(out / "dataset_test.txt", out, test, unit, "cambridge", title)


def _seven_scenes(ds: Dataset, out: Path, train: Recs, test: Recs, unit: str, scale: float) -> None:
    write_text(out / "intrinsics.json", json.dumps(_intrinsics(ds).to_dict(), indent=2) + "\n")
    position = {r.index: i for i, r in enumerate(ds.records)}
    lines = ["# sequence frame watchpose_index"]
    for seq, recs in (("seq-01", train), ("seq-02", test)):
        folder = out / seq
        mkdir(folder)
        for k, rec in enumerate(recs):
            stem = folder / f"frame-{k:06d}"
            color = stem.with_name(stem.name + ".color.png")
            if Path(rec.image).suffix.lower() == ".png":
                ds.place_image(position[rec.index], color)
            else:
                image = ds.load_image(position[rec.index])
                ok, buf = cv2.imencode(".png", image)
                if not ok:
                    raise InputError(f"{ds.root / rec.image}: cannot re-encode as PNG")
                write_bytes_atomic(color, buf.tobytes(), fsync=False)
            R_wc = rec.sample.pose.rotation_world_cam()
            T = geometry.to_matrix(R_wc, rec.sample.pose.position * scale)
            text = "\n".join(" ".join(f"{v:.9e}" for v in row) for row in T) + "\n"
            write_text(stem.with_name(stem.name + ".pose.txt"), text)
            lines.append(f"{seq} {k} {rec.index}")
    write_text(out / "TrainSplit.txt", "sequence1\n")
    write_text(out / "TestSplit.txt", "sequence2\n")
    write_text(out / "index_map.txt", "\n".join(lines) + "\n")
    write_text(out / "units.txt", f"pose translation in {unit}; camera-to-world 4x4, OpenCV axes\n")


def _camera_ids(
    ds: Dataset, recs: Sequence[DatasetRecord]
) -> tuple[dict[int, int], list[Intrinsics]]:
    cams: list[Intrinsics] = []
    keys: list[str] = []
    ids: dict[int, int] = {}
    for rec in recs:
        k = _intrinsics(ds, rec)
        key = json.dumps(k.to_dict(), sort_keys=True)
        if key not in keys:
            keys.append(key)
            cams.append(k)
        ids[rec.index] = keys.index(key) + 1
    return ids, cams


def _colmap(ds: Dataset, out: Path, train: Recs, test: Recs, unit: str, scale: float) -> None:
    recs = [*train, *test]
    model = out / "sparse" / "0"
    mkdir(model)
    ids, cams = _camera_ids(ds, recs)
    lines = [
        "# Camera list with one line of data per camera:",
        "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]",
    ]
    for i, k in enumerate(cams, start=1):
        name, params = colmap_camera(k)
        lines.append(f"{i} {name} {k.width} {k.height} " + " ".join(f"{p:.12g}" for p in params))
    write_text(model / "cameras.txt", "\n".join(lines) + "\n")
    lines = [
        "# Image list with two lines of data per image:",
        "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME",
        "#   POINTS2D[] as (X, Y, POINT3D_ID)",
        f"# world-to-camera rotation and translation; lengths in {unit}",
    ]
    _place_all(ds, recs, _into(out / "images"))
    for image_id, rec in enumerate(recs, start=1):
        R, t = cam_world(rec, scale)
        q = geometry.quat_from_matrix(R)
        name = Path(rec.image).name
        vals = " ".join(f"{v:.12g}" for v in (*q, *t))
        lines.append(f"{image_id} {vals} {ids[rec.index]} {name}")
        lines.append("")
    write_text(model / "images.txt", "\n".join(lines) + "\n")
    write_text(
        model / "points3D.txt",
        "# 3D point list with one line of data per point:\n"
        "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n",
    )
    write_text(out / "train.txt", "".join(Path(r.image).name + "\n" for r in train))
    write_text(out / "test.txt", "".join(Path(r.image).name + "\n" for r in test))


def _ns_camera(k: Intrinsics) -> dict[str, Any]:
    d = np.pad(k.dist, (0, max(0, 5 - k.dist.size)))
    return {
        "fl_x": float(k.K[0, 0]),
        "fl_y": float(k.K[1, 1]),
        "cx": float(k.K[0, 2]) + 0.5,
        "cy": float(k.K[1, 2]) + 0.5,
        "w": k.width,
        "h": k.height,
        "k1": float(d[0]),
        "k2": float(d[1]),
        "p1": float(d[2]),
        "p2": float(d[3]),
        "k3": float(d[4]),
    }


def _nerfstudio(ds: Dataset, out: Path, train: Recs, test: Recs, unit: str, scale: float) -> None:
    base = _intrinsics(ds)
    doc: dict[str, Any] = {"camera_model": "OPENCV", **_ns_camera(base), "frames": []}
    _place_all(ds, [*train, *test], lambda r: out / r.image)
    for rec in [*train, *test]:
        c2w = geometry.to_matrix(
            rec.sample.pose.rotation_world_cam(), rec.sample.pose.position * scale
        )
        frame: dict[str, Any] = {
            "file_path": rec.image,
            "transform_matrix": (c2w @ GL_FROM_CV).tolist(),
        }
        if rec.intrinsics is not None:
            frame.update(_ns_camera(rec.intrinsics))
        doc["frames"].append(frame)
    doc["train_filenames"] = [r.image for r in train]
    doc["test_filenames"] = [r.image for r in test]
    doc["watchpose"] = {
        "units": unit,
        "transform_matrix": "camera-to-world, OpenGL camera axes (x right, y up, z back)",
        "principal_point": "cx, cy = OpenCV's + 0.5 (pixel centres at half-integers)",
    }
    write_text(out / "transforms.json", json.dumps(doc, indent=2) + "\n")


def _kapture(ds: Dataset, out: Path, train: Recs, test: Recs, unit: str, scale: float) -> None:
    for part, recs in (("mapping", train), ("query", test)):
        if not recs:
            continue
        sensors = out / part / "sensors"
        data = sensors / "records_data"
        mkdir(data)
        ids, cams = _camera_ids(ds, recs)
        lines = [KAPTURE_HEADER, "# sensor_id, name, sensor_type, [sensor_params]+"]
        for i, k in enumerate(cams, start=1):
            model, params = colmap_camera(k)
            vals = ", ".join(f"{p:.12g}" for p in params)
            lines.append(
                f"cam{i}, watchpose camera {i}, camera, {model}, {k.width}, {k.height}, {vals}"
            )
        write_text(sensors / "sensors.txt", "\n".join(lines) + "\n")
        traj = [
            KAPTURE_HEADER,
            f"# timestamp, device_id, qw, qx, qy, qz, tx, ty, tz (world-to-camera, {unit})",
        ]
        rec_lines = [KAPTURE_HEADER, "# timestamp, device_id, image_path"]
        for rec in recs:
            R, t = cam_world(rec, scale)
            q = geometry.quat_from_matrix(R)
            vals = ", ".join(f"{v:.12g}" for v in (*q, *t))
            cam = f"cam{ids[rec.index]}"
            traj.append(f"{rec.index}, {cam}, {vals}")
            name = Path(rec.image).name
            rec_lines.append(f"{rec.index}, {cam}, {name}")
        _place_all(ds, recs, _into(data))
        write_text(sensors / "trajectories.txt", "\n".join(traj) + "\n")
        write_text(sensors / "records_camera.txt", "\n".join(rec_lines) + "\n")
