"""The AR overlay: the virtual box lands where the rig projects, the ball inset shows
kept viewpoints, and the input frame is never drawn on."""

from __future__ import annotations

import numpy as np
import pytest

from edge import geometry
from edge.collection.balls import VirtualBalls
from edge.collection.overlay import (
    BLUE,
    RED,
    OverlayRenderer,
    box_points_mcs,
    element_colour,
    project_points,
)
from edge.host.session_info import FrameResult
from edge.rig import nestmarker
from edge.types import Frame, Intrinsics, RigPose, Tracking

INTR = Intrinsics(
    K=[[600.0, 0, 330.0], [0, 600.0, 170.0], [0, 0, 1]],
    dist=[0.05, -0.02, 0.001, 0.0, 0.0],
    size=(640, 360),
)
RIG = nestmarker("aruco:DICT_4X4_50", "aruco:DICT_4X4_50", 7)


def rig_pose(eye, elements) -> RigPose:
    R_wc = geometry.look_at(np.asarray(eye, float), np.zeros(3), up=(0.0, 1.0, 0.0))
    return RigPose("nest", R_wc.T, -R_wc.T @ np.asarray(eye, float), 0.2, 0.9, elements, "t")


def _near(img: np.ndarray, uv: np.ndarray, r: int = 2) -> np.ndarray:
    u, v = int(np.rint(uv[0])), int(np.rint(uv[1]))
    return img[v - r : v + r + 1, u - r : u + r + 1].reshape(-1, 3)


@pytest.mark.parametrize("element,colour", [("big", RED), ("small", BLUE)])
def test_box_pixels_appear_at_projected_corners(element: str, colour) -> None:
    rp = rig_pose((0.1, 0.15, 0.5), (element,))
    black = np.zeros((360, 640, 3), np.uint8)
    frame = Frame(black, 0, INTR, "test", 0)
    out = OverlayRenderer().draw(
        frame, FrameResult(tracking=Tracking(rig_pose=rp)), RIG, VirtualBalls(), None
    )
    assert not black.any()  # the input is untouched
    e = RIG.element(element)
    pts = box_points_mcs(e.corners_mcs(), e.R[:, 2], e.size_m)
    px = project_points(pts, rp.R, rp.t, INTR)
    channel = int(np.argmax(colour))
    for uv in px:
        near = _near(out, uv)
        assert near[:, channel].max() > 150, uv  # the box's colour is drawn at each vertex
    # …and nowhere far from the box (status band and inset excluded: nothing to show)
    lo, hi = px.min(axis=0) - 6, px.max(axis=0) + 6
    mask = np.ones(out.shape[:2], bool)
    mask[int(lo[1]) : int(hi[1]) + 1, int(lo[0]) : int(hi[0]) + 1] = False
    assert out[mask].max() == 0
    assert element_colour(element) == colour


def test_projection_matches_distortion_model() -> None:
    rp = rig_pose((0.0, 0.0, 0.8), ("big",))
    X = np.array([[0.05, 0.05, 0.0]])
    cam = rp.R @ X[0] + rp.t
    x, y = cam[0] / cam[2], cam[1] / cam[2]
    k1, k2, p1, p2, _ = INTR.dist
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 * r2
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    expected = [600 * xd + 330, 600 * yd + 170]
    assert np.allclose(project_points(X, rp.R, rp.t, INTR)[0], expected, atol=1e-6)


def test_inset_shows_kept_viewpoints_in_red_and_current_in_green() -> None:
    balls = VirtualBalls(n_targets=400, lambdas=(0.2,))
    eye = np.array([0.0, 0.3, 0.95])
    vp = eye / np.linalg.norm(eye)
    balls.add(1, vp)  # the current viewpoint is kept: its red point is at the centre
    rp = rig_pose(eye, ("big",))
    img = np.zeros((360, 640, 3), np.uint8)
    renderer = OverlayRenderer(inset_px=160)
    x0, y0, size = renderer.draw_ball(img, balls, 1, rp.R, vp, None)
    inset = img[y0 : y0 + size, x0 : x0 + size]
    c = size // 2
    centre = inset[c - 2 : c + 3, c - 2 : c + 3].reshape(-1, 3)
    assert (centre[:, 2] > 200).any() and (centre[:, 2] > centre[:, 0] + 100).any()
    ring = inset[c - 8 : c + 9, c - 8 : c + 9].reshape(-1, 3)
    assert (ring[:, 1] > 150).any()  # green ring around it
    # outside the inset nothing was drawn
    img[y0 : y0 + size, x0 : x0 + size] = 0
    assert img.max() == 0
