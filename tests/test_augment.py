"""Augmentation labels proven by re-tracking (issue 11): an augmented image still shows the
marker, so tracking it must agree with the augmentation applied to the tracked pose of
the original.

Views: the simulator's pump-room at 1024×768 (noise off: the question is the geometry),
tracked by the aruco tracker. Rotations are exact: within 0.05° and 0.05 % of distance
at the 0.5 m shell, where the tracker resolves that (at 1–2 m its own repeatability on a
resampled image is 0.03–0.09° / 0.03–0.17 %: it re-draws its error on the new pixel grid
rather than cancelling it; docs/postprocess.md). Zooms as a forward move are exact only
at the object's depth: the tracked marker corners must sit where the moved label
projects them, within the documented bound ``f·r·(s−1)·|Z−d| / (Z·(Z−Δ))`` per corner;
the focal-scaled zoom is exact.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from edge import geometry
from edge.dataset import Dataset
from edge.host.registry import PluginContext, PluginHost
from edge.postprocess.augment import (
    Photometric,
    View,
    augment,
    object_depth,
    photometric,
    rotate,
    zoom_focal,
    zoom_pose,
)
from edge.types import CameraPose, Frame, Intrinsics


@pytest.fixture(scope="module")
def views(tmp_path_factory):
    from bench.simdata import make_dataset

    host = PluginHost()
    root = tmp_path_factory.mktemp("aug") / "ds"
    make_dataset(
        root, [0.5, 0.5, 0.5, 1.0], 1, width=1024, height=768, host=host, noise=False, seed=4
    )
    ds = Dataset.open(root)
    ctx = PluginContext(host=host, rig=ds.rig, intrinsics=ds.intrinsics)
    tracker = host.create("tracker", "aruco", ctx, {})

    def track(image: np.ndarray, K: Intrinsics):
        tracker.rig_tracker.reset()
        tk = tracker.track(Frame(image=image, t_ns=0, intrinsics=K, source="test", index=0))
        return tk

    out = []
    for i, rec in enumerate(ds):
        tk = track(ds.load_image(i), ds.intrinsics)
        assert tk.rig_pose is not None
        out.append((View(ds.load_image(i), ds.intrinsics, tk.rig_pose.camera_pose()), rec))
    yield out, track, ds
    tracker.close()


def errors(a: CameraPose, b: CameraPose) -> tuple[float, float]:
    """(rotation error in degrees, position error in % of the distance to the MCS origin)."""
    rot = geometry.rotation_error_deg(a.quaternion, b.quaternion)
    return rot, 100.0 * geometry.translation_error(a.position, b.position) / float(
        np.linalg.norm(b.position)
    )


def test_rotation_labels_agree_with_retracking_and_the_sign(views):
    """Counter-clockwise on screen (+angle) is a camera rotation about +z; −z is wrong."""
    items, track, _ = views
    checked = 0
    for view, rec in items:
        if rec.sample.shell_m != 0.5:
            continue
        for angle in (-10.0, -5.0, 5.0, 10.0):
            out = rotate(view, angle)
            tk = track(out.image, out.intrinsics)
            got = tk.rig_pose.camera_pose()
            rot, pos = errors(got, out.pose)
            assert rot <= 0.05 and pos <= 0.05, (angle, rot, pos)
            # the other reading of the sign: about -z by the angle
            R_wrong = view.pose.rotation_world_cam() @ geometry.rodrigues(
                [0, 0, -math.radians(angle)]
            )
            wrong = geometry.rotation_error_deg(got.quaternion, geometry.quat_from_matrix(R_wrong))
            assert abs(wrong - 2 * abs(angle)) < 0.1
            checked += 1
    assert checked >= 8


def test_rotation_is_counter_clockwise_on_screen():
    """A bright dot right of the principal point moves up (smaller y) for +90°."""
    K = Intrinsics.from_fov(201, 201, 60.0)
    img = np.zeros((201, 201), np.uint8)
    img[100, 150] = 255
    pose = CameraPose(np.zeros(3), np.array([1.0, 0, 0, 0]))
    out = rotate(View(img, K, pose), 90.0, border="constant")
    y, x = np.unravel_index(int(np.argmax(out.image)), out.image.shape)
    assert (x, y) == (100, 50)
    np.testing.assert_allclose(
        out.pose.rotation_world_cam(), geometry.rodrigues([0, 0, math.pi / 2]), atol=1e-12
    )


def corner_bound(view: View, out_pose: CameraPose, rig, zoom: float, depth: float):
    """Per big-element corner: tracked-vs-label bound (px) of the forward-move zoom,
    ``f·ρ·(s−1)·|Z−d| / (Z·(Z−Δ))`` with ``ρ`` the corner's lateral distance (m)."""
    R, t = view.pose.as_cam_marker()
    corners = rig.element("big").corners_mcs() @ R.T + t  # camera frame of the original
    f = view.intrinsics.fx
    delta = depth * (1.0 - 1.0 / zoom)
    Z = corners[:, 2]
    r = np.linalg.norm(corners[:, :2], axis=1)
    return f * r * (zoom - 1.0) * np.abs(Z - depth) / (Z * (Z - delta))


def project(K: Intrinsics, pose: CameraPose, pts: np.ndarray) -> np.ndarray:
    import cv2

    R, t = pose.as_cam_marker()
    px, _ = cv2.projectPoints(pts, cv2.Rodrigues(R)[0], t, K.K, K.dist)
    return px.reshape(-1, 2)


@pytest.mark.parametrize("zoom", [1.25, 1.6])
def test_zoom_labels_within_the_documented_bound(views, zoom):
    items, track, ds = views
    rig = ds.rig
    big = rig.element("big").corners_mcs()
    checked = 0
    for view, _rec in items:
        depth = object_depth(view.pose, np.zeros(3))  # the marker is the ball centre here
        moved = zoom_pose(view, zoom, depth)
        tk = track(moved.image, moved.intrinsics)
        label_px = project(moved.intrinsics, moved.pose, big)
        w, h = view.intrinsics.size
        if not np.all((label_px > 20) & (label_px < [w - 20, h - 20])):
            continue  # the zoom pushed the marker out of the picture
        obs = next(o for o in tk.observations if o.element == "big")
        bound = corner_bound(view, moved.pose, rig, zoom, depth)
        # the bound is exactly what an error-free tracker would see (the zoomed projection)
        exact = project(view.intrinsics, view.pose, big)
        cx, cy = view.intrinsics.K[0, 2], view.intrinsics.K[1, 2]
        zoomed = (exact - [cx, cy]) * zoom + [cx, cy]
        np.testing.assert_allclose(
            np.linalg.norm(zoomed - label_px, axis=1), bound, rtol=1e-6, atol=1e-6
        )
        gap = np.linalg.norm(np.asarray(obs.corners) - label_px, axis=1)
        assert np.all(gap <= bound + 0.5), (zoom, gap, bound)
        # the exact alternative: same pose, focal scaled
        focal = zoom_focal(view, zoom)
        tf = track(focal.image, focal.intrinsics)
        rot, pos = errors(tf.rig_pose.camera_pose(), focal.pose)
        assert rot <= 0.25 and pos <= 0.3, (zoom, rot, pos)
        np.testing.assert_allclose(focal.pose.position, view.pose.position)
        checked += 1
    assert checked >= 2


def test_combined_rotation_and_zoom_commute(views):
    items, _, _ = views
    view = items[0][0]
    depth = object_depth(view.pose, np.zeros(3))
    both = augment(view, 5.0, 1.3, "pose", depth)
    seq = zoom_pose(rotate(view, 5.0), 1.3, depth)
    np.testing.assert_allclose(both.pose.position, seq.pose.position, atol=1e-12)
    assert geometry.rotation_error_deg(both.pose.quaternion, seq.pose.quaternion) < 1e-9


def test_photometric_changes_only_the_pixels():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (40, 50, 3), dtype=np.uint8)
    K = Intrinsics.from_fov(50, 40, 60.0)
    pose = CameraPose(np.ones(3), np.array([1.0, 0, 0, 0]))
    p = Photometric.draw(np.random.default_rng(3))
    out = photometric(View(img, K, pose), p)
    assert out.pose is pose and out.intrinsics is K
    assert not np.array_equal(out.image, img)
    again = photometric(View(img, K, pose), Photometric.draw(np.random.default_rng(3)))
    np.testing.assert_array_equal(out.image, again.image)
    flat = photometric(View(img, K, pose), Photometric(gain=1.0, contrast=1.0))
    np.testing.assert_array_equal(flat.image, img)
