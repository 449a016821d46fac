"""Marker inpainting (issue 11): the mask covers the marker, every method fills only the
mask, the fill is close to the simulator's marker-free render, and no tracker finds a
marker in an inpainted view (for each tracker family's Nestmarker printed in the scene).
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from edge.dataset import Dataset, frame_to_mcs
from edge.host.registry import PluginContext, PluginHost
from edge.postprocess.inpaint import METHODS, InpaintSettings, inpaint
from edge.postprocess.mask import MaskSettings, cam_from_mcs, marker_mask
from edge.postprocess.quality import psnr_in, ssim_in
from edge.types import Frame

TRACKERS = ("aruco", "apriltag", "artoolkit")


def sample_mask(ds: Dataset, i: int, settings: MaskSettings | None = None):
    settings = settings or MaskSettings()
    rec = ds[i]
    R_mf, t_mf = frame_to_mcs(ds.manifest, rec.sample.pose_frame)
    R_cm, t_cm = cam_from_mcs(rec.sample.pose, R_mf, t_mf)
    extra = rec.sample.reprojection_error
    return marker_mask(ds.intrinsics, ds.rig, R_cm, t_cm, settings, extra_px=extra), (R_cm, t_cm)


def truth(truth_dir):
    return {
        o["index"]: o for o in map(json.loads, (truth_dir / "truth.jsonl").read_text().splitlines())
    }


def test_mask_covers_the_marker_and_little_else(pp_raw):
    root, truth_dir = pp_raw
    ds = Dataset.open(root)
    t = truth(truth_dir)
    big = ds.rig.element("big")
    for i, rec in enumerate(ds):
        mask, _ = sample_mask(ds, i, MaskSettings(margin_m=0.0, margin_px=1))
        R, tt = np.asarray(t[rec.index]["R"]), np.asarray(t[rec.index]["t"])
        px, _ = cv2.projectPoints(
            big.corners_mcs(), cv2.Rodrigues(R)[0], tt, ds.intrinsics.K, ds.intrinsics.dist
        )
        quad = np.zeros_like(mask)
        cv2.fillConvexPoly(quad, np.round(px.reshape(-1, 2)).astype(np.int32), 255)
        inside = np.count_nonzero(mask[quad > 0]) / np.count_nonzero(quad)
        assert inside > 0.995, (rec.index, inside)  # the true marker is covered
        assert np.count_nonzero(mask) < 1.5 * np.count_nonzero(quad) + 400
        grown, _ = sample_mask(ds, i)
        assert np.count_nonzero(grown) > np.count_nonzero(mask)


@pytest.mark.parametrize("method", METHODS)
def test_methods_fill_only_the_mask_and_match_the_clean_render(pp_raw, method):
    if method == "patchmatch":
        pytest.importorskip("patchmatch")
    root, truth_dir = pp_raw
    ds = Dataset.open(root)
    settings = InpaintSettings(method=method)
    psnrs = []
    # the slow exemplar methods on one view of each shell's worth of time: one view
    for i in range(min(len(ds), 3 if method in ("telea", "ns") else 1)):
        img = ds.load_image(i)
        mask, cm = sample_mask(ds, i)
        out = inpaint(img, mask, settings, ds.intrinsics, cm)
        assert out.shape == img.shape and out.dtype == img.dtype
        np.testing.assert_array_equal(out[mask == 0], img[mask == 0])
        clean = cv2.imread(str(truth_dir / "clean" / f"{ds[i].index:06d}.png"))
        psnrs.append(psnr_in(mask, out, clean))
        assert psnr_in(mask, out, clean) > psnr_in(mask, img, clean) + 3  # better than the marker
        assert -1.0 <= ssim_in(mask, out, clean) <= 1.0
        if method in ("telea", "ns"):
            assert psnr_in(mask, out, clean) > 28.0, psnrs


@pytest.fixture(scope="module")
def host():
    return PluginHost()


@pytest.mark.parametrize("family", TRACKERS)
def test_inpainted_views_are_marker_free_to_every_tracker(pp_raw, tmp_path_factory, host, family):
    from bench.simdata import make_dataset

    if family == "aruco":  # the shared dataset is the aruco Nestmarker's
        root = pp_raw[0]
    else:
        root = tmp_path_factory.mktemp(f"free-{family}") / "ds"
        make_dataset(root, [0.8], 1, rig=family, tracker=family, host=host, seed=2)
    ds = Dataset.open(root)
    assert len(ds) >= 1
    trackers = {
        name: host.create("tracker", name, PluginContext(host=host, intrinsics=ds.intrinsics), {})
        for name in TRACKERS
    }
    own = host.create(
        "tracker", family, PluginContext(host=host, rig=ds.rig, intrinsics=ds.intrinsics), {}
    )
    methods = ("ns", "exemplar") if family == "aruco" else ("ns",)
    try:
        for i in range(min(len(ds), 2)):
            img = ds.load_image(i)
            frame = Frame(image=img, t_ns=0, intrinsics=ds.intrinsics, source="t", index=0)
            assert own.track(frame).observations, "the raw view shows the marker"
            mask, cm = sample_mask(ds, i)
            for method in methods:
                out = inpaint(img, mask, InpaintSettings(method=method), ds.intrinsics, cm)
                for name, trk in [*trackers.items(), ("own rig", own)]:
                    if hasattr(trk, "rig_tracker"):
                        trk.rig_tracker.reset()
                    f = Frame(image=out, t_ns=0, intrinsics=ds.intrinsics, source="t", index=0)
                    found = trk.track(f).observations
                    assert not found, (
                        family,
                        method,
                        name,
                        [(o.element, o.marker_id) for o in found],
                    )
    finally:
        for trk in [*trackers.values(), own]:
            trk.close()
