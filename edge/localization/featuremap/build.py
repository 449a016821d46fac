"""``build_map``: dataset(s) → feature map folder (+ the refined labels), stage by stage.

Every stage uses the labelled poses as known (no structure-from-motion guesswork):
features per view → pairs by pose → matches verified against the known epipolar
geometry → tracks → triangulation → bundle adjustment of points and poses with the
labels as priors (two passes: the observations the first leaves above
``max_error_px`` are dropped) → the map folder → the refined poses written into each
dataset as the ``refined`` label set (beside the marker's, never over it).
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from edge.dataset.format import Dataset
from edge.dataset.labels import labelled_samples, write_label_set
from edge.errors import InputError
from edge.geometry import rotation_error_deg
from edge.localization.featuremap.bundle import PriorSigmas, bundle_adjust
from edge.localization.featuremap.features import FeatureParams, detect, make_detector
from edge.localization.featuremap.mapfile import FeatureMap, save_map
from edge.localization.featuremap.matching import essential, verified_matches
from edge.localization.featuremap.pairs import select_pairs
from edge.localization.featuremap.triangulate import triangulate_tracks
from edge.types import CameraPose, Intrinsics

log = logging.getLogger("watchpose.featuremap")

Progress = Callable[[str, int, int], None]  # (stage, done, total)


@dataclass
class MapReport:
    """What :func:`build_map` did: counts, the reprojection RMS before/after bundle
    adjustment (px), how far the refinement moved the labels (camera centres, mm;
    rotations, degrees), the time per stage (s), the map's size on disk (bytes)."""

    out_dir: Path
    object_id: str
    frame: str
    views: int
    points: int
    observations: int
    pairs: int
    rms_before_px: float
    rms_after_px: float
    label_shift_mm: dict[str, float]
    label_shift_deg: dict[str, float]
    seconds: dict[str, float] = field(default_factory=dict)
    bytes: int = 0
    refined_labels: list[Path] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {
            "out_dir": str(self.out_dir),
            "object_id": self.object_id,
            "frame": self.frame,
            "views": self.views,
            "points": self.points,
            "observations": self.observations,
            "pairs": self.pairs,
            "rms_before_px": self.rms_before_px,
            "rms_after_px": self.rms_after_px,
            "label_shift_mm": self.label_shift_mm,
            "label_shift_deg": self.label_shift_deg,
            "seconds": self.seconds,
            "bytes": self.bytes,
            "refined_labels": [str(p) for p in self.refined_labels],
        }

    def summary(self) -> str:
        s = self.label_shift_mm
        return (
            f"map {self.out_dir}: {self.views} views, {self.points} points, "
            f"{self.observations} observations, reprojection RMS {self.rms_before_px:.2f} → "
            f"{self.rms_after_px:.2f} px, labels moved {s.get('mean', 0):.1f} mm mean "
            f"({s.get('max', 0):.1f} max), {self.bytes / 1e6:.1f} MB, "
            f"{sum(self.seconds.values()):.0f} s"
        )


@dataclass
class _View:
    ds: int  # which dataset
    index: int  # sample index in it
    pose: CameraPose
    intr: Intrinsics
    xy: np.ndarray
    xn: np.ndarray
    desc: np.ndarray
    scale: np.ndarray
    rgb: np.ndarray
    # the label's own predicted σ's from the tracker (journalled with the sample, issue
    # 29): rotation (deg, least determined axis), camera position (% of the distance)
    label_rotation_std_deg: float = math.nan
    label_position_std_pct: float = math.nan


def _label_sigmas(sample: Any) -> tuple[float, float]:
    """The sample's journalled label σ's (``motion["label_rotation_std_deg"]``,
    ``["label_position_std_pct"]``); NaN where it has none (older datasets)."""
    m = getattr(sample, "motion", None) or {}
    rot, pct = m.get("label_rotation_std_deg"), m.get("label_position_std_pct")
    return (
        float(rot) if rot is not None else math.nan,
        float(pct) if pct is not None else math.nan,
    )


def _open(d: Dataset | str | Path) -> Dataset:
    return d if isinstance(d, Dataset) else Dataset.open(d)


def _stats(a: np.ndarray) -> dict[str, float]:
    if len(a) == 0:
        return {}
    return {"mean": float(np.mean(a)), "median": float(np.median(a)), "max": float(np.max(a))}


def build_map(
    datasets: Dataset | str | Path | Sequence[Dataset | str | Path],
    out_dir: str | Path,
    *,
    labels: str = "marker",
    feature: FeatureParams | None = None,
    prior: PriorSigmas | None = None,
    pairs_per_view: int = 8,
    max_sampson_px: float | None = None,
    max_error_px: float = 4.0,
    min_angle_deg: float = 1.5,
    sigma_px: float = 0.7,
    max_nfev: int = 100,
    workers: int = 0,
    object_id: str | None = None,
    write_refined: bool = True,
    progress: Progress | None = None,
) -> MapReport:
    """Build the feature map of the object of ``datasets`` into ``out_dir``.

    ``labels``: the label set whose poses are the known poses and priors (``"marker"``
    or ``"refined"``); ``feature``: detector and keypoints per image (default ORB,
    3000); ``prior``: the labels' σ; ``max_sampson_px``: the epipolar threshold
    (default 0.5 % of the image width: the labels' rotation error moves epipolar lines by
    a few pixels); ``max_error_px``: reprojection threshold of triangulation and of the
    second bundle-adjustment pass; ``sigma_px``: keypoint noise at the finest pyramid
    level (px; × the keypoint's scale); ``max_nfev``: function evaluations of the first
    bundle-adjustment pass (the second gets half); ``workers``: threads matching view
    pairs (0: the machine's cores); ``write_refined``: write the refined poses as each
    dataset's ``refined`` label set. Raises :class:`InputError` for a dataset without
    intrinsics, of another object, or in another pose frame than the first.
    """
    from scipy.spatial.transform import Rotation

    from edge.localization.featuremap.tracks import build_tracks

    feature = feature or FeatureParams()
    prior = prior or PriorSigmas()
    workers = workers or (os.cpu_count() or 1)
    seq = [datasets] if isinstance(datasets, (Dataset, str, Path)) else list(datasets)
    if not seq:
        raise InputError("build_map: no dataset given")
    dss = [_open(d) for d in seq]
    oid = object_id or dss[0].object_id or dss[0].root.name
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    frames: set[str] = set()
    todo: list[tuple[int, int]] = []  # (dataset, record position)
    samples_of: list[dict[int, Any]] = []
    for k, ds in enumerate(dss):
        if ds.intrinsics is None and not any(r.intrinsics is not None for r in ds.records):
            raise InputError(
                f"{ds.root}: the dataset has no intrinsics; a feature map needs them "
                "(calibrate the camera: watchpose calibrate-camera)"
            )
        if object_id is None and ds.object_id is not None and ds.object_id != oid:
            raise InputError(
                f"{ds.root}: is of object {ds.object_id!r}, the first dataset of {oid!r}"
            )
        smp = {s.index: s for s in labelled_samples(ds, labels)}
        samples_of.append(smp)
        for pos, rec in enumerate(ds.records):
            if rec.index in smp:
                frames.add(smp[rec.index].pose_frame)
                todo.append((k, pos))
    if len(frames) > 1:
        raise InputError(f"datasets mix pose frames {sorted(frames)}; map one frame at a time")
    if len(todo) < 2:
        raise InputError(f"{dss[0].root}: a feature map needs at least 2 labelled views")
    frame = frames.pop()

    # -- 1. features --------------------------------------------------------------------
    detector = make_detector(feature)
    views: list[_View] = []
    for n, (k, pos) in enumerate(todo):
        ds = dss[k]
        intr = ds.record_intrinsics(pos)
        assert intr is not None
        image = ds.load_image(pos)
        xy, desc, scale = detect(detector, image)
        if len(xy):
            xn = cv2.undistortPoints(xy.reshape(-1, 1, 2), intr.K, intr.dist).reshape(-1, 2)
            ij = np.clip(np.rint(xy).astype(int), 0, [image.shape[1] - 1, image.shape[0] - 1])
            px = image[ij[:, 1], ij[:, 0]]
            rgb = np.repeat(px[:, None], 3, 1) if image.ndim == 2 else px[:, ::-1]
        else:
            xn, rgb = np.zeros((0, 2)), np.zeros((0, 3), np.uint8)
        rec = ds.records[pos]
        views.append(
            _View(
                k,
                rec.index,
                samples_of[k][rec.index].pose,
                intr,
                xy,
                xn.astype(np.float64),
                desc,
                scale,
                rgb,
                *_label_sigmas(samples_of[k][rec.index]),
            )
        )
        if progress:
            progress("features", n + 1, len(todo))
    seconds["features"] = time.perf_counter() - t0
    n_v = len(views)
    Rt = [v.pose.as_cam_marker() for v in views]
    R_cw = np.stack([r for r, _ in Rt])
    t_cw = np.stack([t for _, t in Rt])
    focal = np.array([0.5 * (v.intr.fx + v.intr.fy) for v in views])
    centres = np.stack([v.pose.position for v in views])

    # -- 2. pairs, 3. verified matches ------------------------------------------------
    t1 = time.perf_counter()
    depth = np.maximum(np.linalg.norm(t_cw, axis=1), 0.1)
    pairs = select_pairs(centres, R_cw, depth, k=pairs_per_view)

    def match_pair(ij: np.ndarray) -> np.ndarray:
        i, j = int(ij[0]), int(ij[1])
        vi, vj = views[i], views[j]
        thr = max_sampson_px if max_sampson_px is not None else 0.005 * vi.intr.width
        E = essential(R_cw[i], t_cw[i], R_cw[j], t_cw[j])
        f = float(focal[i] + focal[j]) / 2
        return verified_matches(vi.desc, vj.desc, vi.xn, vj.xn, E, f, feature.norm, thr)

    matches: dict[tuple[int, int], np.ndarray] = {}
    # OpenCV's brute-force matcher releases the GIL: one pair per core
    with ThreadPoolExecutor(max_workers=max(1, min(workers, len(pairs)))) as pool:
        for n, (ij, m) in enumerate(zip(pairs, pool.map(match_pair, pairs))):
            matches[(int(ij[0]), int(ij[1]))] = m
            if progress:
                progress("matching", n + 1, len(pairs))
    seconds["matching"] = time.perf_counter() - t1

    # -- 4. tracks, 5. triangulation ---------------------------------------------------
    t2 = time.perf_counter()
    tracks = build_tracks([len(v.xy) for v in views], matches)
    X, kept = triangulate_tracks(
        tracks, [v.xn for v in views], R_cw, t_cw, focal, max_error_px, min_angle_deg
    )
    if len(X) == 0:
        raise InputError(
            f"{dss[0].root}: no 3D point could be triangulated from {n_v} views "
            "(too few, too far apart, or without texture)"
        )
    obs_view = np.concatenate([tr[:, 0] for tr in kept])
    obs_kp = np.concatenate([tr[:, 1] for tr in kept])
    obs_point = np.repeat(np.arange(len(kept)), [len(tr) for tr in kept])
    seconds["triangulation"] = time.perf_counter() - t2

    # -- 6. bundle adjustment (two passes) ----------------------------------------------
    t3 = time.perf_counter()
    rv0 = Rotation.from_matrix(R_cw).as_rotvec()
    # each label's prior σ: the tracker's own prediction for that pose where the journal
    # has it (a far or head-on view is less sure), never below the measured label accuracy
    own_rot = np.array([v.label_rotation_std_deg for v in views])
    own_pct = np.array([v.label_position_std_pct for v in views])
    sig_rot = np.radians(np.fmax(prior.rotation_deg, own_rot))
    dist = np.linalg.norm(t_cw, axis=1)
    sig_t = np.maximum(np.fmax(prior.t_fraction, own_pct / 100.0) * dist, prior.t_min_m)
    rv, tv, pts = rv0, t_cw, X
    rms_before = float("nan")
    ba = None
    for pass_no, nfev in ((0, max_nfev), (1, max_nfev // 2)):
        xn_obs = np.stack([views[v].xn[k] for v, k in zip(obs_view, obs_kp)])
        s_obs = np.array([views[v].scale[k] for v, k in zip(obs_view, obs_kp)])
        ba = bundle_adjust(
            rv, tv, pts, obs_view, obs_point, xn_obs, focal, rv0, t_cw, sig_rot, sig_t,
            sigma_px=sigma_px * s_obs, max_nfev=nfev,
        )  # fmt: skip
        if pass_no == 0:
            rms_before = ba.initial_rms_px
        if progress:
            progress("bundle adjustment", pass_no + 1, 2)
        rv, tv, pts = ba.rvecs, ba.tvecs, ba.points
        if pass_no == 1:
            break
        good = ba.errors_px <= max_error_px
        counts = np.bincount(obs_point[good], minlength=len(pts))
        good &= counts[obs_point] >= 2
        keep_pts = np.flatnonzero(counts >= 2)
        remap = np.full(len(pts), -1)
        remap[keep_pts] = np.arange(len(keep_pts))
        obs_view, obs_kp, obs_point = obs_view[good], obs_kp[good], remap[obs_point[good]]
        pts = pts[keep_pts]
    assert ba is not None
    seconds["bundle_adjustment"] = time.perf_counter() - t3

    # -- 7. the map ----------------------------------------------------------------------
    t4 = time.perf_counter()
    R_ref = Rotation.from_rotvec(rv).as_matrix()
    obs_desc = np.stack([views[v].desc[k] for v, k in zip(obs_view, obs_kp)])
    obs_xy = np.stack([views[v].xy[k] for v, k in zip(obs_view, obs_kp)]).astype(np.float32)
    obs_scale = np.array([views[v].scale[k] for v, k in zip(obs_view, obs_kp)], np.float32)
    obs_rgb = np.stack([views[v].rgb[k] for v, k in zip(obs_view, obs_kp)])
    n_p = len(pts)
    point_err = np.bincount(obs_point, weights=ba.errors_px, minlength=n_p) / np.maximum(
        np.bincount(obs_point, minlength=n_p), 1
    )
    first = np.unique(obs_point, return_index=True)[1]
    fmap = FeatureMap(
        object_id=oid,
        frame=frame,
        feature=feature,
        points=pts.astype(np.float64),
        point_descriptors=point_descriptors(obs_point, obs_desc, n_p, feature.kind),
        point_errors_px=point_err,
        point_rgb=obs_rgb[first].astype(np.uint8),
        view_R_cw=R_ref,
        view_t_cw=tv.astype(np.float64),
        view_index=np.array([v.index for v in views], dtype=np.int64),
        view_K=np.stack([v.intr.K for v in views]),
        view_dist=_pad_dist([v.intr.dist for v in views]),
        view_size=np.array([v.intr.size for v in views], dtype=np.int64),
        obs_view=obs_view.astype(np.int32),
        obs_point=obs_point.astype(np.int32),
        obs_xy=obs_xy,
        obs_scale=obs_scale,
        obs_desc=obs_desc,
    )
    refined = [CameraPose.from_cam_marker(R_ref[v], tv[v]) for v in range(n_v)]
    shift_mm = np.array(
        [1000 * np.linalg.norm(refined[v].position - views[v].pose.position) for v in range(n_v)]
    )
    shift_deg = np.array(
        [rotation_error_deg(refined[v].quaternion, views[v].pose.quaternion) for v in range(n_v)]
    )
    extra = {
        "labels": labels,
        "datasets": [
            {"path": str(ds.root.resolve()), "object_id": ds.object_id, "samples": len(ds)}
            for ds in dss
        ],
        "view_dataset": [v.ds for v in views],
        "prior_sigmas": prior.to_dict(),
        # an object-frame map's way back to the MCS (the live error against the marker)
        "object_calibration": dss[0].object_calibration,
        # the marker rig(s) of the object: a session seeing another rig has another object
        "rigs": sorted({ds.rig.name for ds in dss if ds.rig is not None}),
        "rig": dss[0].rig.to_dict() if dss[0].rig is not None else None,
        "bundle_adjustment": {
            "rms_before_px": rms_before,
            "rms_after_px": ba.final_rms_px,
            "loss": "huber, 2 sigma",
            "solver": "scipy.optimize.least_squares trf/lsmr, analytic sparse Jacobian, x_scale=jac",
        },
    }
    save_map(fmap, out_dir, extra)
    out = Path(out_dir)
    size = sum(p.stat().st_size for p in out.iterdir() if p.is_file())
    written: list[Path] = []
    if write_refined:
        for k, ds in enumerate(dss):
            mine = [v for v in range(n_v) if views[v].ds == k]
            written.append(
                write_label_set(
                    ds.root,
                    "refined",
                    {views[v].index: refined[v] for v in mine},
                    rotation_std_deg={views[v].index: float(ba.rotation_std_deg[v]) for v in mine},
                    position_std_m={views[v].index: float(ba.position_std_m[v]) for v in mine},
                    source={
                        "by": "watchpose map (bundle adjustment, priors: " + labels + " labels)",
                        "map": str(out.resolve()),
                        "std": "conditional on the map points (a lower bound)",
                    },
                )
            )
    seconds["write"] = time.perf_counter() - t4
    report = MapReport(
        out_dir=out,
        object_id=oid,
        frame=frame,
        views=n_v,
        points=n_p,
        observations=len(obs_view),
        pairs=len(pairs),
        rms_before_px=rms_before,
        rms_after_px=ba.final_rms_px,
        label_shift_mm=_stats(shift_mm),
        label_shift_deg=_stats(shift_deg),
        seconds=seconds,
        bytes=size,
        refined_labels=written,
    )
    log.info("%s", report.summary())
    return report


def _pad_dist(dists: list[np.ndarray]) -> np.ndarray:
    n = max(5, *(len(d) for d in dists))
    out = np.zeros((len(dists), n))
    for i, d in enumerate(dists):
        out[i, : len(d)] = d
    return out


def point_descriptors(
    obs_point: np.ndarray, obs_desc: np.ndarray, n_points: int, kind: str
) -> np.ndarray:
    """One descriptor per point: the bitwise majority of its observations' ORB
    descriptors (ties → 1), or the mean of its SIFT descriptors (uint8)."""
    counts = np.maximum(np.bincount(obs_point, minlength=n_points), 1)[:, None]
    if kind == "orb":
        bits = np.unpackbits(obs_desc, axis=1).astype(np.int32)
        acc = np.zeros((n_points, bits.shape[1]), dtype=np.int32)
        np.add.at(acc, obs_point, bits)
        return np.packbits((2 * acc >= counts).astype(np.uint8), axis=1)
    acc_f = np.zeros((n_points, obs_desc.shape[1]))
    np.add.at(acc_f, obs_point, obs_desc.astype(np.float64))
    return np.clip(np.rint(acc_f / counts), 0, 255).astype(np.uint8)
