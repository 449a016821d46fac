"""The map folder: a small JSON manifest, binary arrays and a COLMAP text model.

::

    MAP/
      featuremap.json  format "watchpose-feature-map/1", object_id, frame, units, feature
                       type + parameters, intrinsics of the mapping views, counts, and
                       every other file's SHA-256 and size (verified on load)
      map.npz          the arrays (no pickles): points (N×3 float64, world, m),
                       point_descriptors (N×D uint8: the bitwise majority (ORB) or the
                       mean (SIFT) of the point's observations), point_errors_px (N), point_rgb (N×3 uint8),
                       view_R_cw (V×3×3) / view_t_cw (V×3) = T_cam←world of every mapping
                       view after bundle adjustment, view_index (V, the dataset's sample
                       index), view_K (V×3×3), view_dist (V×D), view_size (V×2 px),
                       obs_view / obs_point (M int32), obs_xy (M×2 float32 px of the
                       mapping view, OpenCV pixel centres), obs_scale (M float32: the
                       keypoint's pyramid scale), obs_desc (M×D uint8)
      cameras.txt      the COLMAP text model of the same map (COLMAP's pixel convention:
      images.txt       the top-left corner of the image is (0, 0), so OpenCV coordinates
      points3D.txt     and principal points are shifted by +0.5 px); images.txt holds
                       world→camera QW QX QY QZ TX TY TZ as COLMAP wants

:func:`load_map` refuses, in one :class:`edge.errors.InputError` line naming the file, a
missing, truncated or altered file, a file list that leaves the folder, and a symlink.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from edge.errors import InputError
from edge.files import remove_tree, temp_path, write_npz_atomic, write_text_atomic, writing
from edge.geometry import quat_from_matrix
from edge.localization.featuremap.features import FeatureParams
from edge.types import CameraPose, Intrinsics

MAP_FORMAT = "watchpose-feature-map/1"
MANIFEST_NAME = "featuremap.json"
ARRAYS_NAME = "map.npz"
COLMAP_FILES = ("cameras.txt", "images.txt", "points3D.txt")
_ARRAY_KEYS = (
    "points",
    "point_descriptors",
    "point_errors_px",
    "point_rgb",
    "view_R_cw",
    "view_t_cw",
    "view_index",
    "view_K",
    "view_dist",
    "view_size",
    "obs_view",
    "obs_point",
    "obs_xy",
    "obs_scale",
    "obs_desc",
)


@dataclass
class FeatureMap:
    """A per-object feature map in memory (see the module doc for every array).

    World frame = the dataset's ``frame`` (``"mcs"`` or ``"object"``), metres; view poses
    are ``T_cam←world`` (``R_cw``, ``t_cw``) as solvePnP gives them.
    """

    object_id: str
    frame: str
    feature: FeatureParams
    points: np.ndarray
    point_descriptors: np.ndarray
    point_errors_px: np.ndarray
    point_rgb: np.ndarray
    view_R_cw: np.ndarray
    view_t_cw: np.ndarray
    view_index: np.ndarray
    view_K: np.ndarray
    view_dist: np.ndarray
    view_size: np.ndarray
    obs_view: np.ndarray
    obs_point: np.ndarray
    obs_xy: np.ndarray
    obs_scale: np.ndarray
    obs_desc: np.ndarray
    manifest: dict[str, Any] = field(default_factory=dict)
    root: Path | None = None

    @property
    def n_points(self) -> int:
        return len(self.points)

    @property
    def n_views(self) -> int:
        return len(self.view_R_cw)

    def view_centres(self) -> np.ndarray:
        """V×3 camera centres of the mapping views (world, m)."""
        return np.asarray(-np.einsum("vji,vj->vi", self.view_R_cw, self.view_t_cw))

    def view_pose(self, v: int) -> CameraPose:
        """The refined :class:`CameraPose` (metres, world frame) of mapping view ``v``."""
        return CameraPose.from_cam_marker(self.view_R_cw[v], self.view_t_cw[v])

    def view_intrinsics(self, v: int) -> Intrinsics:
        w, h = (int(x) for x in self.view_size[v])
        return Intrinsics(K=self.view_K[v], dist=self.view_dist[v], size=(w, h))

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in _ARRAY_KEYS}


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def save_map(fmap: FeatureMap, out_dir: str | Path, extra: dict[str, Any] | None = None) -> Path:
    """Write ``fmap`` as the folder ``out_dir``, as one unit: every file into a stage
    beside it (through :mod:`edge.files`: a full disk is one :class:`WriteError` naming
    the file and the space needed), then the stage swapped in for the old folder, so a
    killed or failed build leaves the earlier map whole. Returns the manifest path."""
    root = Path(out_dir)
    stage = temp_path(root.with_name(root.name + ".new"))
    remove_tree(stage)
    try:
        with writing(stage):
            stage.mkdir(parents=True)
        _write_files(fmap, stage, extra)
        with writing(root):
            old = temp_path(root.with_name(root.name + ".old"))
            remove_tree(old)
            if root.exists():
                os.rename(root, old)
            os.rename(stage, root)
            remove_tree(old)
    finally:
        remove_tree(stage)
    fmap.manifest = json.loads((root / MANIFEST_NAME).read_text())
    fmap.root = root
    return root / MANIFEST_NAME


def _write_files(fmap: FeatureMap, root: Path, extra: dict[str, Any] | None) -> None:
    """The map's files in ``root``: the arrays, the COLMAP text model, the manifest last."""
    write_npz_atomic(root / ARRAYS_NAME, compressed=False, **fmap.arrays())
    write_colmap_text(fmap, root)
    files = {}
    for name in (ARRAYS_NAME, *COLMAP_FILES):
        p = root / name
        files[name] = {"sha256": _sha256(p), "bytes": p.stat().st_size}
    sizes = {(int(w), int(h)) for w, h in fmap.view_size}
    first = fmap.view_intrinsics(0).to_dict() if fmap.n_views else None
    manifest = {
        "format": MAP_FORMAT,
        "object_id": fmap.object_id,
        "frame": fmap.frame,
        "units": {
            "points": "metres, world frame (see frame)",
            "view poses": "T_cam<-world: R (3x3), t (m); COLMAP images.txt the same as QW..TZ",
            "keypoints": "pixels of the mapping view, OpenCV convention (pixel (0,0) centre "
            "at (0,0)); COLMAP files +0.5 px",
            "errors": "pixels (reprojection after bundle adjustment)",
        },
        "feature": fmap.feature.to_dict(),
        "descriptor_bytes": int(fmap.obs_desc.shape[1]) if fmap.obs_desc.ndim == 2 else 0,
        "image_sizes": sorted([list(s) for s in sizes]),
        "intrinsics": first,
        "counts": {
            "views": fmap.n_views,
            "points": fmap.n_points,
            "observations": len(fmap.obs_view),
        },
        "files": files,
        **(extra or {}),
    }
    write_text_atomic(root / MANIFEST_NAME, json.dumps(manifest, indent=2) + "\n")


def _confined(root: Path, name: str) -> Path:
    """``root/name`` if it is a plain file inside ``root`` (no '..', no symlink)."""
    if not isinstance(name, str) or not name or "/" in name or "\\" in name or name in (".", ".."):
        raise InputError(f"{root / MANIFEST_NAME}: file name {name!r} leaves the map folder")
    p = root / name
    if p.is_symlink():
        raise InputError(f"{p}: is a symlink; map files must be plain files in the folder")
    if not p.is_file():
        raise InputError(f"{p}: map file missing")
    return p


def load_map(path: str | Path, verify: bool = True) -> FeatureMap:
    """Read a map folder (or its ``featuremap.json``). ``verify`` checks every listed
    file's size and SHA-256 first. Anything wrong is one :class:`InputError` naming it."""
    root = Path(path)
    if root.name == MANIFEST_NAME:
        root = root.parent
    mpath = root / MANIFEST_NAME
    if not root.is_dir():
        raise InputError(f"{root}: no such map folder")
    if mpath.is_symlink():
        raise InputError(f"{mpath}: is a symlink; map files must be plain files in the folder")
    try:
        manifest = json.loads(mpath.read_text())
    except FileNotFoundError:
        raise InputError(f"{root}: not a feature map (no {MANIFEST_NAME})") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{mpath}: cannot read the map manifest: {exc}") from exc
    if not isinstance(manifest, dict) or manifest.get("format") != MAP_FORMAT:
        found = manifest.get("format") if isinstance(manifest, dict) else None
        raise InputError(f"{mpath}: format is {found!r}, expected {MAP_FORMAT!r}")
    files = manifest.get("files")
    if not isinstance(files, dict) or ARRAYS_NAME not in files:
        raise InputError(f"{mpath}: no file list with {ARRAYS_NAME}")
    for name, meta in files.items():
        p = _confined(root, name)
        if not verify:
            continue
        try:
            size, digest = int(meta["bytes"]), str(meta["sha256"])
        except (KeyError, TypeError, ValueError):
            raise InputError(f"{mpath}: file entry {name!r} needs bytes and sha256") from None
        if p.stat().st_size != size:
            raise InputError(
                f"{p}: {p.stat().st_size} bytes, the map manifest says {size} (truncated or replaced)"
            )
        if _sha256(p) != digest:
            raise InputError(f"{p}: SHA-256 differs from the map manifest (file altered)")
    apath = _confined(root, ARRAYS_NAME)
    try:
        with np.load(apath, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in _ARRAY_KEYS}
    except (OSError, ValueError, KeyError, EOFError) as exc:
        raise InputError(f"{apath}: cannot read the map arrays: {exc}") from exc
    try:
        feature = FeatureParams.from_dict(manifest["feature"])
        fmap = FeatureMap(
            object_id=str(manifest["object_id"]),
            frame=str(manifest["frame"]),
            feature=feature,
            manifest=manifest,
            root=root,
            **arrays,
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{mpath}: malformed map manifest: {exc}") from exc
    n_p, n_v = fmap.n_points, fmap.n_views
    if not (
        fmap.points.shape == (n_p, 3)
        and len(fmap.point_descriptors) == n_p
        and fmap.view_t_cw.shape == (n_v, 3)
        and len(fmap.obs_point) == len(fmap.obs_view) == len(fmap.obs_xy) == len(fmap.obs_desc)
        and (len(fmap.obs_point) == 0 or (fmap.obs_point.max() < n_p and fmap.obs_view.max() < n_v))
    ):
        raise InputError(f"{apath}: map arrays are inconsistent with each other")
    return fmap


# -- COLMAP text model ---------------------------------------------------------------


def write_colmap_text(fmap: FeatureMap, root: Path) -> None:
    """``cameras.txt`` / ``images.txt`` / ``points3D.txt`` of the map (COLMAP's text
    format; one OPENCV camera per distinct intrinsics; image names are the dataset's
    sample images ``NNNNNN.png`` by sample index; point ids are the map's + 1)."""
    cams: dict[tuple[float, ...], int] = {}
    cam_of_view = []
    cam_lines = []
    for v in range(fmap.n_views):
        K, d = fmap.view_K[v], np.zeros(4)
        dd = np.asarray(fmap.view_dist[v], dtype=np.float64).ravel()
        d[: min(4, len(dd))] = dd[:4]
        w, h = (int(x) for x in fmap.view_size[v])
        key = (w, h, K[0, 0], K[1, 1], K[0, 2], K[1, 2], *d)
        if key not in cams:
            cams[key] = len(cams) + 1
            cam_lines.append(
                f"{cams[key]} OPENCV {w} {h} {K[0, 0]:.10g} {K[1, 1]:.10g} "
                f"{K[0, 2] + 0.5:.10g} {K[1, 2] + 0.5:.10g} " + " ".join(f"{x:.10g}" for x in d)
            )
        cam_of_view.append(cams[key])
    write_text_atomic(
        root / "cameras.txt",
        "# Camera list with one line of data per camera:\n"
        "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
        f"# Number of cameras: {len(cams)}\n" + "".join(line + "\n" for line in cam_lines),
    )
    order = np.argsort(fmap.obs_view, kind="stable")
    ov, op, oxy = fmap.obs_view[order], fmap.obs_point[order], fmap.obs_xy[order]
    cuts = np.searchsorted(ov, np.arange(fmap.n_views + 1))
    point2d_idx = np.empty(len(order), dtype=np.int64)
    img_lines = []
    for v in range(fmap.n_views):
        a, b = cuts[v], cuts[v + 1]
        point2d_idx[order[a:b]] = np.arange(b - a)
        q = quat_from_matrix(fmap.view_R_cw[v])
        t = fmap.view_t_cw[v]
        img_lines.append(
            f"{v + 1} {q[0]:.12g} {q[1]:.12g} {q[2]:.12g} {q[3]:.12g} "
            f"{t[0]:.12g} {t[1]:.12g} {t[2]:.12g} {cam_of_view[v]} "
            f"{int(fmap.view_index[v]):06d}.png\n"
        )
        img_lines.append(
            " ".join(
                f"{x + 0.5:.3f} {y + 0.5:.3f} {int(p) + 1}"
                for (x, y), p in zip(oxy[a:b].astype(np.float64), op[a:b])
            )
            + "\n"
        )
    n_obs = len(fmap.obs_view)
    write_text_atomic(
        root / "images.txt",
        "# Image list with two lines of data per image:\n"
        "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
        "#   POINTS2D[] as (X, Y, POINT3D_ID)\n"
        f"# Number of images: {fmap.n_views}, mean observations per image: "
        f"{n_obs / max(fmap.n_views, 1):.1f}\n" + "".join(img_lines),
    )
    p_order = np.argsort(fmap.obs_point, kind="stable")
    pcuts = np.searchsorted(fmap.obs_point[p_order], np.arange(fmap.n_points + 1))
    pt_lines = []
    for p in range(fmap.n_points):
        idx = p_order[pcuts[p] : pcuts[p + 1]]
        X = fmap.points[p]
        rgb = [int(c) for c in fmap.point_rgb[p]]
        track = " ".join(f"{int(fmap.obs_view[i]) + 1} {int(point2d_idx[i])}" for i in idx)
        pt_lines.append(
            f"{p + 1} {X[0]:.12g} {X[1]:.12g} {X[2]:.12g} {rgb[0]} {rgb[1]} {rgb[2]} "
            f"{float(fmap.point_errors_px[p]):.4g} {track}\n"
        )
    write_text_atomic(
        root / "points3D.txt",
        "# 3D point list with one line of data per point:\n"
        "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n"
        f"# Number of points: {fmap.n_points}, mean track length: "
        f"{n_obs / max(fmap.n_points, 1):.2f}\n" + "".join(pt_lines),
    )
