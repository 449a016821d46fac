"""Label sets of a dataset: the marker's (the journal's ``pose``) and others kept beside it.

The journal's poses are the marker's labels and are never rewritten. A second label set
— today ``refined``, the camera poses after the feature map's bundle adjustment
(``watchpose map``) — lives in ``labels/<name>.jsonl``, one JSON object per sample::

    {"index": 12, "pose": [x, y, z, qw, qx, qy, qz], "rotation_std_deg": 0.01,
     "position_std": 0.2}

``pose`` in the manifest's ``pose_unit`` with the journal's convention (camera centre,
camera→world quaternion, ``qw ≥ 0``); ``position_std`` in ``pose_unit`` and
``rotation_std_deg`` in degrees are the refinement's (conditional) standard deviations
along the least determined axis (``null`` if unknown). The manifest lists the set under
``label_sets.<name>``: ``file``, ``pose_unit``, ``count``, ``sha256``, ``bytes`` and what
made it (``source``). A sample the set does not cover has no label in it.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from edge.dataset.format import POSE_UNITS, Dataset, read_manifest
from edge.dataset.writing import locked, write_manifest
from edge.errors import InputError
from edge.files import write_bytes_atomic
from edge.types import CameraPose, Sample

LABEL_SETS = ("marker", "refined")
LABELS_DIR = "labels"


def label_file(name: str) -> str:
    """The path (relative to the dataset root) of label set ``name``."""
    return f"{LABELS_DIR}/{name}.jsonl"


def _num(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)


def write_label_set(
    root: str | Path,
    name: str,
    poses: Mapping[int, CameraPose],
    *,
    rotation_std_deg: Mapping[int, float] | None = None,
    position_std_m: Mapping[int, float] | None = None,
    source: dict[str, Any] | None = None,
) -> Path:
    """Write label set ``name`` (not ``marker``) for the samples in ``poses`` (sample index →
    pose in metres) and register it in the manifest; returns the file written. Takes the
    dataset's lock (a running session refuses it)."""
    if name == "marker":
        raise InputError("the marker labels are the journal's; write another label set")
    root = Path(root)
    with locked(root):
        manifest = read_manifest(root)
        unit = manifest["pose_unit"]
        scale = POSE_UNITS[unit]
        lines = []
        for index in sorted(poses):
            rs = None if rotation_std_deg is None else rotation_std_deg.get(index)
            ps = None if position_std_m is None else position_std_m.get(index)
            lines.append(
                json.dumps(
                    {
                        "index": int(index),
                        "pose": [float(v) for v in poses[index].as_vector(unit)],
                        "rotation_std_deg": _num(rs),
                        "position_std": None if ps is None or _num(ps) is None else ps * scale,
                    },
                    allow_nan=False,
                )
            )
        data = ("\n".join(lines) + "\n").encode() if lines else b""
        path = root / label_file(name)
        path.parent.mkdir(exist_ok=True)
        write_bytes_atomic(path, data)
        sets = dict(manifest.get("label_sets") or {})
        sets[name] = {
            "file": label_file(name),
            "pose_unit": unit,
            "count": len(lines),
            "sha256": hashlib.sha256(data).hexdigest(),
            "bytes": len(data),
            "convention": "as the journal's pose: camera centre, camera->world quaternion",
            "std_units": {"rotation_std_deg": "degrees", "position_std": unit},
            "source": source or {},
        }
        manifest["label_sets"] = sets
        write_manifest(root, manifest)
    return path


def read_label_set(ds: Dataset, name: str) -> dict[int, CameraPose]:
    """Sample index → pose (metres) of label set ``name`` (``marker``: the journal's).
    :class:`InputError` (one line naming the file) when the set is absent or damaged."""
    if name == "marker":
        return {r.index: r.sample.pose for r in ds.records}
    sets = ds.manifest.get("label_sets") or {}
    if name not in LABEL_SETS and name not in sets:
        raise InputError(f"labels must be one of {', '.join(LABEL_SETS)}, got {name!r}")
    meta = sets.get(name)
    path = ds.root / label_file(name)
    if not isinstance(meta, dict):
        raise InputError(
            f"{ds.root}: no {name!r} label set (build the feature map first: watchpose map)"
        )
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"{path}: cannot read the {name!r} labels: {exc.strerror}") from exc
    if len(data) != meta.get("bytes") or hashlib.sha256(data).hexdigest() != meta.get("sha256"):
        raise InputError(f"{path}: differs from the manifest's size/SHA-256 (truncated or altered)")
    scale = POSE_UNITS[str(meta.get("pose_unit", ds.pose_unit))]
    out: dict[int, CameraPose] = {}
    for lineno, raw in enumerate(data.decode().splitlines(), start=1):
        if not raw.strip():
            continue
        try:
            obj = json.loads(raw)
            vec = np.asarray(obj["pose"], dtype=np.float64).reshape(7)
            out[int(obj["index"])] = CameraPose(position=vec[:3] / scale, quaternion=vec[3:])
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
            raise InputError(f"{path}:{lineno}: malformed label line: {exc}") from exc
    return out


def with_labels(ds: Dataset, labels: str = "marker") -> Dataset:
    """``ds`` with the poses of label set ``labels`` (``marker``: ``ds`` itself): the same
    folder and manifest, the records the set covers with their poses replaced (what
    ``--labels refined`` hands to export, training and evaluation)."""
    if labels == "marker":
        return ds
    poses = read_label_set(ds, labels)
    records = [
        replace(r, sample=replace(r.sample, pose=poses[r.index]))
        for r in ds.records
        if r.index in poses
    ]
    return Dataset(ds.root, ds.manifest, records, ds.report)


def labelled_samples(ds: Dataset, labels: str = "marker") -> list[Sample]:
    """:meth:`Dataset.samples` with the poses of label set ``labels``; samples the set
    does not cover are left out (their count: ``len(ds) - len(result)``)."""
    if labels == "marker":
        return ds.samples()
    poses = read_label_set(ds, labels)
    return [replace(r.sample, pose=poses[r.index]) for r in ds.records if r.index in poses]


def check_label_sets(ds: Dataset) -> list[str]:
    """One line per problem of the dataset's extra label sets (for ``dataset check``)."""
    problems = []
    known = {r.index for r in ds.records}
    for name in sorted((ds.manifest.get("label_sets") or {}).keys()):
        try:
            poses = read_label_set(ds, name)
        except InputError as exc:
            problems.append(f"label set {name!r}: {exc}")
            continue
        stray = sorted(set(poses) - known)
        if stray:
            problems.append(
                f"label set {name!r}: labels for samples not in the journal: {stray[:10]}"
            )
        for idx, pose in poses.items():
            q = np.asarray(pose.quaternion)
            if not np.all(np.isfinite(pose.position)) or abs(float(np.linalg.norm(q)) - 1) > 1e-6:
                problems.append(f"label set {name!r}: sample {idx}: pose is not finite/unit")
    return problems
