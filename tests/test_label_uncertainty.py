"""Issue 29: the rig pose's predicted uncertainty (position σ, 6×6 covariance) and the
joint solve weighted by each element's corner noise.

Corner-level tests (no rendering, < 2 s together): the corners are exact projections plus
noise drawn from the trackers' own corner-noise model (``pose.flip_noise_px``), so they
test the covariance and the weighting themselves; the rendered-view figures are in
``tests/test_label_accuracy.py``."""

from __future__ import annotations

import itertools
import logging

import cv2
import numpy as np
import pytest

from edge import geometry
from edge.markers import pose
from edge.markers.synth import look_at_pose
from edge.markers.tracking import Detection, RigTracker
from edge.rig import Rig, RigElement, nestmarker
from edge.types import Intrinsics

INTR = Intrinsics.from_fov(1280, 720, 65.0)
NEST = nestmarker("aruco:DICT_4X4_50", "nested-aruco:DICT_4X4_50", 0)


def _detections(rig: Rig, R: np.ndarray, t: np.ndarray, rng=None, noise=None) -> list:
    """Each element's exact corners (px) under ``T_cam←MCS = (R, t)``, plus Gaussian noise
    of ``noise[name]`` px (default: the model's own σ of the element's side)."""
    out = []
    for el in rig.elements:
        c = cv2.projectPoints(el.corners_mcs(), cv2.Rodrigues(R)[0], t, INTR.K, None)[0]
        c = c.reshape(4, 2)
        if rng is not None:
            s = pose.flip_noise_px(pose.side_length_px(c))
            s = noise.get(el.name, s) if noise else s
            c = c + rng.normal(0.0, s, c.shape)
        out.append(Detection(el.family, el.marker_id, c))
    return out


def _centre(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    return -np.asarray(R).T @ np.asarray(t).reshape(3)


def test_the_covariance_is_6x6_float64_and_its_sigmas_agree() -> None:
    """``RigPose.covariance`` is the 6×6 float64 matrix behind both σ's: the rotation σ
    is its ω block's largest axis, the position σ √trace of the camera centre's."""
    R, t = look_at_pose(1.0, 30.0, 40.0, 10.0)
    rp = RigTracker(NEST, "test").update(_detections(NEST, R, t), INTR).rig_pose
    assert rp is not None and rp.covariance is not None
    cov = rp.covariance
    assert cov.shape == (6, 6) and cov.dtype == np.float64
    assert np.allclose(cov, cov.T) and np.all(np.linalg.eigvalsh(cov) > 0)
    assert rp.rotation_std_deg == pytest.approx(pose.rotation_std_from_covariance(cov))
    cc = pose.camera_centre_covariance(cov, rp.R, rp.t)
    dist = float(np.linalg.norm(_centre(rp.R, rp.t)))
    assert rp.position_std_pct == pytest.approx(100 * np.sqrt(np.trace(cc)) / dist)


def test_position_sigma_grows_with_distance_until_the_gate_refuses() -> None:
    """The same view from 0.3 to 6 m: the predicted position σ (% of the distance) grows
    with every step, and from far enough it is above the collection's default
    ``max_position_std_pct`` (2 %), so the gate refuses those poses as uncertain."""
    from edge.collection.gates import GateLimits

    sig = []
    for d in (0.3, 0.6, 1.0, 2.0, 3.0, 4.0, 6.0):
        R, t = look_at_pose(d, 22.5, 30.0, 10.0)
        rp = RigTracker(NEST, "test").update(_detections(NEST, R, t), INTR).rig_pose
        assert rp is not None
        sig.append(rp.position_std_pct)
    assert all(b > a for a, b in itertools.pairwise(sig)), sig
    limit = GateLimits().max_position_std_pct
    assert sig[0] < 0.1 * limit and sig[-1] > limit


def test_position_sigma_matches_the_spread_of_the_joint_solve() -> None:
    """Corners drawn with the noise the model assumes: 90–99 % of the camera position
    errors lie within 2 σ and the median σ is within 2× the median error (so σ is
    neither inflated nor too small), over 200 seeded views 0.5–3 m, tilt 0–45°."""
    rng = np.random.default_rng(29)
    inside, sig, err = [], [], []
    for _ in range(200):
        d = float(rng.uniform(0.5, 3.0))
        R, t = look_at_pose(d, float(rng.uniform(0, 45)), float(rng.uniform(0, 360)),
                            float(rng.uniform(0, 360)))  # fmt: skip
        rp = RigTracker(NEST, "test").update(_detections(NEST, R, t, rng), INTR).rig_pose
        assert rp is not None
        if geometry.rotation_error_deg_matrices(rp.R, R) > 10:
            continue  # a planar flip: not what a covariance describes (the gates' job)
        e = 100 * float(np.linalg.norm(_centre(rp.R, rp.t) - _centre(R, t))) / d
        inside.append(e <= 2 * rp.position_std_pct)
        sig.append(rp.position_std_pct)
        err.append(e)
    assert len(err) >= 180
    assert 0.90 <= np.mean(inside) <= 0.99
    assert np.median(sig) <= 2.0 * np.median(err)


def _pair_and_small() -> Rig:
    """A large clean pair (two 100 mm squares 150 mm apart) and a 20 mm square beside
    them, coplanar in the MCS."""
    return Rig(
        "pair+small",
        (
            RigElement("left", "aruco:DICT_4X4_50", 1, 0.100, t=np.array([-0.075, 0.0, 0.0])),
            RigElement("right", "aruco:DICT_4X4_50", 2, 0.100, t=np.array([0.075, 0.0, 0.0])),
            RigElement("small", "aruco:DICT_4X4_50", 3, 0.020, t=np.array([0.0, 0.09, 0.0])),
        ),
    )


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_small_noisy_element_does_not_pull_the_joint_pose(seed: int) -> None:
    """The issue-16 case: a small square with noisy corners (0.6 px, 6× the pair's own
    corner noise; 30 px side at 1.2 m) beside a large clean pair moves the joint camera
    position by less than the pair's own predicted σ (unweighted, every corner alike, it
    moved it by several σ)."""
    rig = _pair_and_small()
    pair = Rig("pair", rig.elements[:2])
    rng = np.random.default_rng(seed)
    R, t = look_at_pose(1.2, 30.0, 200.0, 15.0)
    dets = _detections(rig, R, t, rng, {"left": 0.02, "right": 0.02, "small": 0.6})
    alone = RigTracker(pair, "test").update(dets[:2], INTR).rig_pose
    joint = RigTracker(rig, "test").update(dets, INTR).rig_pose
    assert alone is not None and joint is not None
    sigma_m = alone.position_std_pct / 100 * 1.2
    moved = float(np.linalg.norm(_centre(joint.R, joint.t) - _centre(alone.R, alone.t)))
    obj = np.vstack([e.corners_mcs() for e in rig.elements])
    img = np.vstack([d.corners for d in dets])
    R_u, t_u, _ = pose.solve_rig(obj, img, INTR, initial=(alone.R, alone.t))
    moved_unweighted = float(np.linalg.norm(_centre(R_u, t_u) - _centre(alone.R, alone.t)))
    assert moved < sigma_m, (moved, sigma_m, moved_unweighted)
    assert moved < 0.5 * moved_unweighted


def test_an_element_that_disagrees_beyond_its_noise_is_dropped_and_logged(caplog) -> None:
    """The small square's corners shifted by 1.5 px (its noise ~0.16 px): it is dropped
    from the joint pose, the drop is logged once and counted, and the pose is the
    pair's."""
    rig = _pair_and_small()
    R, t = look_at_pose(1.2, 30.0, 200.0, 15.0)
    dets = _detections(rig, R, t)
    dets[2].corners = dets[2].corners + np.array([1.5, -1.0])
    tracker = RigTracker(rig, "test")
    with caplog.at_level(logging.INFO, logger="edge.markers.tracking"):
        for _ in range(3):
            rp = tracker.update(dets, INTR).rig_pose
    assert rp is not None and rp.elements == ("left", "right")
    assert tracker.elements_dropped == {"small": 3}
    assert sum("small dropped" in r.getMessage() for r in caplog.records) == 1
    assert float(np.linalg.norm(_centre(rp.R, rp.t) - _centre(R, t))) < 1e-6


def test_a_quad_that_is_no_square_image_is_uncertain() -> None:
    """One corner of a lone 100 mm square at 1 m moved 1.5 px (the corner on an occluder
    as light as the paper, which the occlusion rule cannot see): the corners no longer fit
    one square, the a-posteriori variance factor inflates the covariance and the position
    σ goes above the gate; the clean quad's σ is the noise model's own."""
    from edge.collection.gates import GateLimits

    rig = Rig("one", (RigElement("big", "aruco:DICT_4X4_50", 0, 0.100),))
    R, t = look_at_pose(1.0, 20.0, 30.0, 10.0)
    clean = RigTracker(rig, "test").update(_detections(rig, R, t), INTR).rig_pose
    bad = _detections(rig, R, t)
    bad[0].corners[2] += [1.5, 1.0]
    off = RigTracker(rig, "test").update(bad, INTR).rig_pose
    assert clean is not None and off is not None
    noise = pose.flip_noise_px(pose.side_length_px(bad[0].corners))
    obj = rig.elements[0].corners_mcs()
    assert pose.variance_factor(obj, _detections(rig, R, t)[0].corners, R, t, INTR,
                                np.full(4, noise)) == 1.0  # fmt: skip
    assert clean.position_std_pct < 0.5 * GateLimits().max_position_std_pct
    assert off.position_std_pct > GateLimits().max_position_std_pct
