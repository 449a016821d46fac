"""Issue 29 on rendered views: label accuracy against the exact truth, and far poses that
know they are uncertain.

The views are the printed artwork warped by the exact homography (``bench.bench_labels``:
OpenCV's ``generateImageMarker`` or ``watchpose marker make``'s PNG on an A4 page, 4×
super-sampled, Gaussian blur, noise σ 2), 1280×720, 65° horizontal field, the tracker
reset for every view. Seeded: the figures do not depend on the machine. The full grid is
``python -m bench.bench_trackers --only labels`` (docs/trackers.md)."""

from __future__ import annotations

import numpy as np
import pytest

from bench.bench_labels import SINGLE_SIDE_M, render
from bench.bench_trackers import Setup, sheet_artwork, single_rig
from edge.collection.gates import GateLimits
from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost
from edge.markers.synth import look_at_pose
from edge.types import Frame, Intrinsics

INTR = Intrinsics.from_fov(1280, 720, 65.0)
LIM = GateLimits()


def _kept(rp) -> bool:
    """The tracking gate's pose checks with the collection's defaults."""
    return (
        rp.reliability >= LIM.min_reliability
        and rp.reprojection_error <= LIM.max_reprojection_error_px
        and not rp.rotation_std_deg > LIM.max_rotation_std_deg
        and not rp.position_std_pct > LIM.max_position_std_pct
    )


def _views(tracker, art, distances, tilts, blurs, seed: int) -> list[tuple[float, object]]:
    """(true camera position error in % of the distance, rig pose) of every view."""
    rng = np.random.default_rng(seed)
    out = []
    for d in distances:
        for tilt in tilts:
            for blur in blurs:
                R, t = look_at_pose(d, tilt, float(rng.uniform(0, 360)), float(rng.uniform(0, 360)))
                tracker.rig_tracker.reset()
                img = render(art, R, t, INTR, blur, rng)
                rp = tracker.track(Frame(img, 0, INTR, "test", 0)).rig_pose
                assert rp is not None, (d, tilt, blur)
                c_est, c = -rp.R.T @ rp.t, -R.T @ t
                out.append((100 * float(np.linalg.norm(c_est - c) / np.linalg.norm(c)), rp))
    return out


@pytest.mark.parametrize("name", ["aruco", "apriltag", "artoolkit"])
def test_single_marker_tail_on_rendered_views(name: str) -> None:
    """A 100 mm single marker, 0.5–2 m, tilts 0 / 22.5 / 45°, blur 0.6 / 1 px (24 views):
    the labels the gates keep, and the oblique views (22.5°, 45°) have a p95 within the
    issue's 0.5 %. Over every view it is not met (the full bench: 0.56 / 0.65 / 0.94 % for
    aruco / apriltag / artoolkit on 216 views): the tail is the head-on views (tilt 0°)
    at 1.2–2 m, not planar flips — their tilt is what the image hardly fixes, and their
    predicted σ says so (every error within 2σ, so the gates refuse them)."""
    host = PluginHost()
    s = Setup(host, name, {})
    rig, extra = single_rig(name)
    tr = host.create("tracker", name, PluginContext(host=host, rig=rig), extra)
    views = _views(tr, sheet_artwork(s, rig, True), (0.5, 1.2, 1.6, 2.0), (0.0, 22.5, 45.0),
                   (0.6, 1.0), seed=290)  # fmt: skip
    tr.close()
    kept = np.array([e for e, rp in views if _kept(rp)])
    oblique = np.array([e for i, (e, _) in enumerate(views) if (i // 2) % 3 != 0])
    assert len(kept) >= 12 and len(oblique) == 16
    assert np.percentile(kept, 95) <= 0.5
    assert np.percentile(oblique, 95) <= 0.5
    assert all(e <= 2 * rp.position_std_pct for e, rp in views)
    assert SINGLE_SIDE_M == 0.1


def test_nestmarker_at_3m_is_accurate_or_refused() -> None:
    """The aruco Nestmarker at 3 m (the 100 mm square ~33 px wide), tilts 0 / 22.5 / 45°,
    blur 0.6 px, 12 views: every label the gates keep is within 0.5 % of the distance, and
    every view off by more than 1 % is refused; the median over all views is pinned at
    1 % (the full bench: 0.73 %, the issue's 0.25 % missed)."""
    host = PluginHost()
    s = Setup(host, "aruco", {})
    tr = s.tracker()
    views = _views(tr, sheet_artwork(s, tr.rig, False), (3.0,), (0.0, 22.5, 45.0) * 4,
                   (0.6,), seed=293)  # fmt: skip
    tr.close()
    assert all(e <= 0.5 for e, rp in views if _kept(rp))
    assert not any(_kept(rp) for e, rp in views if e > 1.0)
    assert np.median([e for e, _ in views]) <= 1.0
    # σ grows with the distance: every 3 m pose predicts more than 1 % (0.3 m: ~0.1 %)
    assert np.median([rp.position_std_pct for _, rp in views]) > 1.0
