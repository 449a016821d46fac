"""edge.markers.pose: square and rig pose, flip handling, reliability, corner refinement."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from edge import geometry
from edge.errors import InputError
from edge.markers import pose, refine
from edge.markers.synth import artwork_homography, look_at_pose
from edge.rig import square_corners
from edge.types import Intrinsics

INTR = Intrinsics.from_fov(1024, 768, 65.0)


def project(points: np.ndarray, R: np.ndarray, t: np.ndarray, intr: Intrinsics = INTR):
    rvec, _ = cv2.Rodrigues(R)
    px, _ = cv2.projectPoints(points, rvec, t, intr.K, intr.dist)
    return px.reshape(-1, 2)


@pytest.mark.parametrize("tilt", [0.0, 20.0, 45.0, 60.0])
def test_solve_square_exact_corners_recovers_pose(tilt: float) -> None:
    R, t = look_at_pose(0.5, tilt, azimuth_deg=30.0, roll_deg=15.0)
    size = 0.04
    px = project(square_corners(size), R, t)
    sp = pose.solve_square(px, size, INTR)
    assert sp.reprojection_error < 1e-6
    assert geometry.translation_error(sp.t, t) < 1e-7
    assert geometry.rotation_error_deg_matrices(sp.R, R) < 1e-5
    assert 0.0 < sp.ambiguity <= 1.0
    assert 0.0 < sp.reliability <= 1.0


def test_solve_square_tilted_is_unambiguous_and_frontal_far_is_ambiguous() -> None:
    rng = np.random.default_rng(1)
    size = 0.04
    R, t = look_at_pose(0.3, 50.0, azimuth_deg=10.0)
    px = project(square_corners(size), R, t) + rng.normal(0, 0.2, (4, 2))
    tilted = pose.solve_square(px, size, INTR)
    assert tilted.ambiguity < 0.2
    assert geometry.rotation_error_deg_matrices(tilted.R, R) < 3.0
    R2, t2 = look_at_pose(1.5, 3.0, azimuth_deg=10.0)
    px2 = project(square_corners(size), R2, t2) + rng.normal(0, 0.2, (4, 2))
    frontal = pose.solve_square(px2, size, INTR)
    assert frontal.ambiguity > tilted.ambiguity
    assert frontal.reliability < tilted.reliability


def test_previous_rotation_resolves_flip() -> None:
    """Far, near-frontal marker with corner noise: the two IPPE solutions fit about equally
    well. Where they differ (a real flip, > 10° apart), the error-only choice keeps the one
    farther from the truth in a sizeable share of trials; with the true previous rotation
    the kept one is the nearer one in almost every trial."""
    rng = np.random.default_rng(7)
    size = 0.04
    R, t = look_at_pose(1.2, 12.0, azimuth_deg=40.0)
    clean = project(square_corners(size), R, t)
    flips, wrong_without, wrong_with = 0, 0, 0
    for _ in range(300):
        px = clean + rng.normal(0, 0.35, (4, 2))
        free = pose.solve_square(px, size, INTR)
        held = pose.solve_square(px, size, INTR, previous_R=R)
        if free.alternative is None:
            continue
        if geometry.rotation_error_deg_matrices(free.R, free.alternative[0]) < 10.0:
            continue
        flips += 1
        e_alt = geometry.rotation_error_deg_matrices(free.alternative[0], R)
        wrong_without += geometry.rotation_error_deg_matrices(free.R, R) > e_alt
        e_alt_h = geometry.rotation_error_deg_matrices(held.alternative[0], R)
        wrong_with += geometry.rotation_error_deg_matrices(held.R, R) > e_alt_h
    assert flips > 100
    assert wrong_without > 0.15 * flips
    assert wrong_with <= 0.02 * flips


def test_solve_rig_planar_and_non_planar_exact() -> None:
    R, t = look_at_pose(0.8, 35.0, azimuth_deg=-60.0, roll_deg=5.0)
    planar = np.vstack([square_corners(0.1), square_corners(0.04)])
    Rr, tr, err = pose.solve_rig(planar, project(planar, R, t), INTR)
    assert err < 1e-6
    assert geometry.rotation_error_deg_matrices(Rr, R) < 1e-5
    bent = np.vstack([square_corners(0.1), square_corners(0.04) + [0.2, 0.0, 0.05]])
    Rb, tb, errb = pose.solve_rig(bent, project(bent, R, t), INTR)
    assert errb < 1e-6
    assert geometry.translation_error(tb, t) < 1e-7
    # refinement from an initial guess converges to the same pose
    Ri = geometry.rodrigues(np.array([0.02, -0.03, 0.01])) @ R
    R3, t3, err3 = pose.solve_rig(planar, project(planar, R, t), INTR, initial=(Ri, t * 1.02))
    assert err3 < 1e-4
    assert geometry.translation_error(t3, t) < 1e-6


def test_reliability_score_orders_sensibly() -> None:
    good = pose.reliability_score(0.2, 0.1, 100.0)
    assert 0.9 < good <= 1.0
    assert pose.reliability_score(3.0, 0.1, 100.0) < good
    assert pose.reliability_score(0.2, 1.0, 100.0) < good
    assert pose.reliability_score(0.2, 0.1, 12.0) < good
    assert pose.reliability_score(0.2, 0.1, 5.0) == 0.0
    assert pose.reliability_score(float("nan"), 0.1, 100.0) == 0.0


def _warped_square(R, t, size_m, rng, blur: float, noise: float) -> tuple[np.ndarray, np.ndarray]:
    art = np.zeros((64, 64), np.uint8)  # a black square, edge to edge
    ss = 4
    K = INTR.K.copy()
    K[:2, :] *= ss
    K[0, 2] = (INTR.K[0, 2] + 0.5) * ss - 0.5
    K[1, 2] = (INTR.K[1, 2] + 0.5) * ss - 0.5
    H = artwork_homography(R, t, K, size_m, 64)
    w, h = INTR.size
    big = np.full((h * ss, w * ss), 230, np.uint8)
    mask = cv2.warpPerspective(np.full_like(art, 255), H, (w * ss, h * ss)) / 255.0
    big = (big * (1 - mask) + 20 * mask).astype(np.uint8)
    img = cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA)
    if blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    img = np.clip(img + rng.normal(0, noise, img.shape), 0, 255).astype(np.uint8)
    return img, project(square_corners(size_m), R, t)


def test_refine_corners_lines_beats_unrefined_and_keeps_order() -> None:
    rng = np.random.default_rng(3)
    errs = {m: [] for m in refine.REFINE_METHODS}
    for k in range(6):
        R, t = look_at_pose(0.35 + 0.05 * k, 30.0, azimuth_deg=60.0 * k, roll_deg=10.0 * k)
        img, truth = _warped_square(R, t, 0.04, rng, blur=1.0, noise=2.0)
        start = truth + rng.normal(0, 0.8, (4, 2))
        for m in refine.REFINE_METHODS:
            out = refine.refine_corners(img, start, m)
            assert out.shape == (4, 2)
            errs[m].append(np.max(np.linalg.norm(out - truth, axis=1)))
    assert np.median(errs["lines"]) < 0.3
    assert np.median(errs["lines"]) < 0.5 * np.median(errs["none"])


def test_bad_inputs_raise_input_error() -> None:
    with pytest.raises(InputError, match="4×2"):
        pose.solve_square(np.zeros((3, 2)), 0.04, INTR)
    with pytest.raises(InputError, match="positive"):
        pose.solve_square(np.zeros((4, 2)), 0.0, INTR)
    with pytest.raises(InputError, match="refinement"):
        refine.refine_corners(np.zeros((10, 10), np.uint8), np.zeros((4, 2)), "magic")
    with pytest.raises(InputError, match="at least 4"):
        pose.solve_rig(np.zeros((3, 3)), np.zeros((3, 2)), INTR)


def test_refine_lines_is_unbiased_on_blurred_edges() -> None:
    """σ = 1.2 px blur: the half-contrast crossing sits on the edge (the maximum of the
    gradient, sampled and parabola-interpolated, was off by ~0.07 px median here)."""
    rng = np.random.default_rng(7)
    errs = []
    for k in range(6):
        R, t = look_at_pose(0.5 + 0.1 * k, 35.0, azimuth_deg=55.0 * k, roll_deg=8.0 * k)
        img, truth = _warped_square(R, t, 0.06, rng, blur=1.2, noise=1.0)
        start = truth + rng.normal(0, 0.7, (4, 2))
        errs.append(np.linalg.norm(refine.refine_corners(img, start, "lines") - truth, axis=1))
    e = np.concatenate(errs)
    assert np.median(e) < 0.03, np.median(e)
    assert e.max() < 0.1, e.max()


def test_offset_quad_moves_every_edge_line() -> None:
    sq = np.array([[10.0, 10.0], [30.0, 10.0], [30.0, 30.0], [10.0, 30.0]])
    grown = refine.offset_quad(sq, 0.5)
    assert np.allclose(grown, [[9.5, 9.5], [30.5, 9.5], [30.5, 30.5], [9.5, 30.5]])
    R, t = look_at_pose(0.6, 40.0, azimuth_deg=25.0)
    quad = project(square_corners(0.05), R, t)
    assert np.allclose(refine.offset_quad(refine.offset_quad(quad, -0.7), 0.7), quad, atol=1e-9)
    with pytest.raises(InputError, match="4×2"):
        refine.offset_quad(np.zeros((3, 2)), 1.0)


def test_flip_margin_factor_needs_a_gap_of_two_noise_levels() -> None:
    n = pose.FLIP_NOISE_PX
    assert pose.flip_margin_factor(0.05, 0.05) == pytest.approx(0.2)
    assert pose.flip_margin_factor(0.05, 0.05 + n) == pytest.approx(0.2)
    assert 0.2 < pose.flip_margin_factor(0.05, 0.05 + 1.5 * n) < 1.0
    assert pose.flip_margin_factor(0.05, 0.05 + 2.0 * n) == pytest.approx(1.0)
    assert pose.flip_margin_factor(0.05, float("inf")) == 1.0
    # kept by history, the worse-fitting branch: no margin at all
    assert pose.flip_margin_factor(0.3, 0.1) == pytest.approx(0.2)
    # the simulator case that got through: a 36 px inner marker alone at 1.03 m, errors
    # 0.106 px (kept, 46° off) and 0.207 px (the true pose)
    assert pose.flip_margin_factor(0.106, 0.207) < 0.25


@pytest.mark.parametrize(("distance_m", "tilt_deg"), [(0.5, 0.0), (1.0, 0.0), (2.0, 30.0)])
def test_rotation_std_matches_the_spread_of_refined_poses(distance_m, tilt_deg) -> None:
    """The predicted rotation uncertainty of a 100 mm square against a Monte Carlo of
    IPPE + Levenberg–Marquardt solves on noisy corners (σ = 0.12 px): the RMS rotation
    error over both tilt axes is √2 × the per-axis σ (within 25 %, 300 draws, seeded)."""
    intr = Intrinsics.from_fov(1024, 768, 65.2)
    obj = square_corners(0.1)
    R = geometry.rodrigues(np.array([np.radians(tilt_deg), 0.0, 0.0]))
    t = np.array([0.0, 0.0, distance_m])
    img0 = cv2.projectPoints(obj, cv2.Rodrigues(R)[0], t, intr.K, None)[0].reshape(-1, 2)
    sigma = 0.12
    rng = np.random.default_rng(1)
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-12)
    errors = []
    for _ in range(300):
        img = img0 + rng.normal(0.0, sigma, img0.shape)
        _, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, img, intr.K, None,
                                                 flags=cv2.SOLVEPNP_IPPE_SQUARE)  # fmt: skip
        refined = [cv2.solvePnPRefineLM(obj, img, intr.K, None, r.copy(), tt.copy(), crit)[0]
                   for r, tt in zip(rvecs, tvecs)]  # fmt: skip
        errors.append(min(pose.rotation_angle_deg(cv2.Rodrigues(r)[0], R) for r in refined))
    rms = float(np.sqrt(np.mean(np.square(errors))))
    predicted = pose.rotation_std_deg(obj, R, t, intr, np.full(4, sigma))
    assert rms == pytest.approx(np.sqrt(2.0) * predicted, rel=0.25)


def test_rotation_std_flags_a_far_square_seen_head_on() -> None:
    """Head-on from 2 m a 100 mm square's tilt is known to several degrees (0.1 px noise);
    30° off the axis, or from 0.5 m, to a fraction of one; a second, non-coplanar square
    fixes it."""
    intr = Intrinsics.from_fov(1024, 768, 65.2)
    obj = square_corners(0.1)
    noise = np.full(4, 0.1)
    frontal = pose.rotation_std_deg(obj, np.eye(3), np.array([0, 0, 2.0]), intr, noise)
    tilted = geometry.rodrigues(np.array([np.radians(30.0), 0.0, 0.0]))
    oblique = pose.rotation_std_deg(obj, tilted, np.array([0, 0, 2.0]), intr, noise)
    near = pose.rotation_std_deg(obj, np.eye(3), np.array([0, 0, 0.5]), intr, noise)
    upright = obj @ geometry.rodrigues(np.array([np.pi / 2, 0.0, 0.0])).T + [0, 0.1, 0.0]
    two = pose.rotation_std_deg(np.vstack([obj, upright]), np.eye(3), np.array([0, 0, 2.0]),
                                intr, np.full(8, 0.1))  # fmt: skip
    assert frontal > 4.0 and oblique < 0.6 and near < 0.6 and two < 0.3 * frontal
