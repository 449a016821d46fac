"""Geometry against scipy's Rotation as an independent oracle (property tests)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from edge import geometry
from edge.types import CameraPose

unit = st.floats(-1.0, 1.0, allow_nan=False)
quats = st.tuples(unit, unit, unit, unit).filter(lambda q: np.linalg.norm(q) > 0.1)
vec3 = st.tuples(*(st.floats(-5, 5, allow_nan=False),) * 3).map(np.array)


def scipy_wxyz(R: np.ndarray) -> np.ndarray:
    """scipy's quaternion, w-first, with the documented sign rule: w > 0, or for w = 0 the
    first non-zero component positive."""
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    q = np.array([w, x, y, z])
    lead = next(c for c in q if abs(c) > 1e-12)
    return q if lead > 0 else -q


@given(quats)
def test_quat_matrix_round_trip_matches_scipy(q):
    q = np.array(q) / np.linalg.norm(q)
    R = geometry.matrix_from_quat(q)
    x, y, z, w = np.array(q)[[1, 2, 3, 0]]
    np.testing.assert_allclose(R, Rotation.from_quat([x, y, z, w]).as_matrix(), atol=1e-12)
    back = geometry.quat_from_matrix(R)
    assert back[0] >= 0
    assert geometry.rotation_error_deg(back, q) < 1e-5
    np.testing.assert_allclose(back, scipy_wxyz(R), atol=1e-9)


@given(vec3)
def test_rodrigues_matches_scipy_rotvec(v):
    np.testing.assert_allclose(
        geometry.rodrigues(v), Rotation.from_rotvec(v).as_matrix(), atol=1e-12
    )
    R = geometry.rodrigues(v)
    np.testing.assert_allclose(geometry.rodrigues(geometry.axis_angle(R)), R, atol=1e-9)


@given(quats, quats)
def test_rotation_error_matches_scipy_magnitude(a, b):
    a = np.array(a) / np.linalg.norm(a)
    b = np.array(b) / np.linalg.norm(b)
    Ra, Rb = geometry.matrix_from_quat(a), geometry.matrix_from_quat(b)
    expected = np.degrees(Rotation.from_matrix(Ra.T @ Rb).magnitude())
    assert abs(geometry.rotation_error_deg(a, b) - expected) < 1e-4
    assert abs(geometry.rotation_error_deg(a, -a)) < 1e-5  # q and -q are the same rotation


@given(quats, vec3, quats, vec3)
@settings(max_examples=50)
def test_compose_and_invert(qa, ta, qb, tb):
    Ra = geometry.matrix_from_quat(np.array(qa))
    Rb = geometry.matrix_from_quat(np.array(qb))
    R, t = geometry.compose(Ra, ta, Rb, tb)
    T = geometry.to_matrix(Ra, ta) @ geometry.to_matrix(Rb, tb)
    np.testing.assert_allclose(geometry.to_matrix(R, t), T, atol=1e-9)
    Ri, ti = geometry.invert(R, t)
    np.testing.assert_allclose(geometry.to_matrix(Ri, ti) @ T, np.eye(4), atol=1e-9)


@given(quats, vec3)
def test_camera_pose_convention(q, t):
    """x = −Rᵀt, q = quat(Rᵀ), w ≥ 0, and back again."""
    R = geometry.matrix_from_quat(np.array(q))
    pose = CameraPose.from_cam_marker(R, t)
    np.testing.assert_allclose(pose.position, -R.T @ t, atol=1e-12)
    assert pose.quaternion[0] >= 0
    np.testing.assert_allclose(pose.quaternion, scipy_wxyz(R.T), atol=1e-9)
    R2, t2 = pose.as_cam_marker()
    np.testing.assert_allclose(R2, R, atol=1e-9)
    np.testing.assert_allclose(t2, t, atol=1e-9)
    np.testing.assert_allclose(pose.as_vector("mm")[:3], pose.position * 1000)


def test_translation_error_in_float64():
    a = np.array([1.0, 2.0, 3.0], dtype=np.float32)
    assert geometry.translation_error(a, a + np.float32(1e-3)) > 0


def test_look_at_points_camera_z_at_target():
    eye = np.array([1.0, -2.0, 1.5])
    R = geometry.look_at(eye, np.zeros(3))
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    z = R[:, 2]
    np.testing.assert_allclose(z, -eye / np.linalg.norm(eye), atol=1e-12)
    assert R[:, 1] @ np.array([0, 0, 1.0]) < 0  # image down points away from world up


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.floats(-2e-3, 2e-3), min_size=3, max_size=3),
    st.lists(st.floats(-2e-3, 2e-3), min_size=3, max_size=3),
    st.floats(0.3, 3.0),
)
def test_centre_shift_is_the_projected_motion_of_the_axis_point(theta, move, depth):
    """A small camera motion (rotation ``theta`` rad and displacement ``move`` m, camera
    frame) moves the image of the point on the optical axis at ``depth`` by what the
    pinhole projection says, to first order (the motion is ≤ 2 mrad / 2 mm per axis)."""
    f = 800.0
    R = geometry.rodrigues(np.array(theta))  # R_cam0←cam1
    X1 = R.T @ (np.array([0.0, 0.0, depth]) - np.array(move))  # the point in camera 1
    shift = f * np.hypot(X1[0] / X1[2], X1[1] / X1[2])
    got = geometry.centre_shift_px(theta[0], theta[1], move[0], move[1], depth, f)
    # second-order terms: relative ~ δz/d + |θ| ≤ 1 %, absolute ~ f·θ² (θ ≤ 3.5 mrad)
    assert abs(got - shift) <= 0.02 * shift + 2e-5 * f
