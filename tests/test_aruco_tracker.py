"""The aruco tracker, the nested-aruco family and edge.markers.tracking on exact synthetic views."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from edge import geometry
from edge.errors import ConfigError
from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost
from edge.markers import pose, refine, tracking
from edge.markers.synth import add_noise, look_at_pose, render_elements
from edge.markers.tracking import Detection, RigTracker
from edge.rig import RigElement, nestmarker
from edge.types import Frame, Intrinsics
from plugins.aruco import families, nested
from plugins.aruco.tracker import ArucoTracker

INTR = Intrinsics.from_fov(1024, 768, 65.0)
FAMS = {"aruco": families.ArucoFamily(), "nested-aruco": families.NestedArucoFamily()}


def art(e: RigElement, ppm: float) -> np.ndarray:
    return FAMS[e.family_name].artwork(e, ppm)


def frame(img: np.ndarray, i: int = 0) -> Frame:
    return Frame(img, t_ns=i * 33_000_000, intrinsics=INTR, source="synth", index=i)


def cam_pos_err_mm(R, t, R_true, t_true) -> float:
    return 1000 * geometry.translation_error(-R.T @ t, -R_true.T @ t_true)


def test_ring_codes_have_the_documented_distance() -> None:
    table = families.RING_TABLE  # rotations × ids × bits
    n = table.shape[1]
    for i in range(n):
        for k in (1, 2, 3):
            assert np.sum(table[0, i] != table[k, i]) >= families.RING_MIN_DISTANCE
        for j in range(i + 1, n):
            d = np.sum(table[:, i] != table[0, j][None, :], axis=1).min()
            assert d >= families.RING_MIN_DISTANCE


def test_artwork_is_exact_size_and_geometry() -> None:
    big = nestmarker("aruco:DICT_4X4_50", "nested-aruco:DICT_4X4_50", 3).element("big")
    img = FAMS["nested-aruco"].artwork(big, 8000.0)  # 100 mm at 8 px/mm
    assert img.shape == (800, 800) and img.dtype == np.uint8
    assert np.all(img[:100, :] == 0)  # 12.5 mm black border
    assert np.all(img[200:600, 200:600] == 255)  # 50 mm white centre
    small = nestmarker("aruco:DICT_4X4_50", "nested-aruco:DICT_4X4_50", 3).element("small")
    a = FAMS["aruco"].artwork(small, 10000.0)
    ref = cv2.aruco.generateImageMarker(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), 3, 6, borderBits=1
    )
    assert a.shape == (400, 400)
    centres = ((np.arange(6) + 0.5) * 400 / 6).astype(int)
    assert np.array_equal(a[np.ix_(centres, centres)], ref)
    # an edge between cells falling inside a pixel gets the exact area share
    assert a[66, 70] not in (0, 255) or a[67, 70] not in (0, 255)


def test_unknown_dictionary_and_foreign_family_are_one_clear_error() -> None:
    with pytest.raises(ConfigError, match="unknown ArUco dictionary 'DICT_9X9_1'.*DICT_4X4_50"):
        ArucoTracker(None, dictionary="DICT_9X9_1")
    host = PluginHost(load=["aruco"])
    rig = nestmarker("apriltag:tag36h11", "nested-aruco:DICT_4X4_50", 0)
    with pytest.raises(ConfigError, match="cannot detect"):
        host.create("tracker", "aruco", PluginContext(host=host, rig=rig), {})
    with pytest.raises(ConfigError, match="unknown ArUco detector parameter 'bogus'"):
        host.create("tracker", "aruco", PluginContext(host=host), {"detector": {"bogus": 1}})


@pytest.mark.parametrize("marker_id", [0, 17, 49])
def test_outer_decodes_own_id_in_every_rotation(marker_id: int) -> None:
    rig = nestmarker(
        "aruco:DICT_4X4_50", "nested-aruco:DICT_4X4_50", marker_id, big_id=(marker_id * 7) % 64
    )
    tr = ArucoTracker(None, rig="", marker_id=marker_id)
    tr.rig = rig
    tr.rig_tracker = RigTracker(rig, "aruco")
    for roll in (0.0, 90.0, 180.0, 270.0, 33.0):
        R, t = look_at_pose(1.0, 35.0, azimuth_deg=20.0, roll_deg=roll)
        img = render_elements(rig.elements, art, R, t, INTR)
        dets = tr.detect(img)
        outer = [d for d in dets if d.family.startswith("nested-aruco")]
        assert [d.marker_id for d in outer] == [(marker_id * 7) % 64]
        truth = cv2.projectPoints(
            rig.element("big").corners_mcs(), cv2.Rodrigues(R)[0], t, INTR.K, INTR.dist
        )[0].reshape(4, 2)
        assert np.max(np.linalg.norm(outer[0].corners - truth, axis=1)) < 0.6


def test_approach_4m_to_6cm_is_continuous_and_accurate() -> None:
    """A synthetic approach along a slanted line: rig pose in every frame, the big → both →
    small handoff happens, and the camera position error stays small relative to the
    distance in every frame (so there is no jump at the handoff either)."""
    tr = ArucoTracker(None)
    rng = np.random.default_rng(5)
    dists = np.geomspace(4.0, 0.06, 36)
    sets = set()
    for i, d in enumerate(dists):
        R, t = look_at_pose(float(d), 25.0, azimuth_deg=40.0, roll_deg=5.0)
        img = add_noise(render_elements(tr.rig.elements, art, R, t, INTR), 2.0, rng)
        tk = tr.track(frame(img, i))
        assert tk.rig_pose is not None, f"lost at {d:.3f} m"
        err = cam_pos_err_mm(tk.rig_pose.R, tk.rig_pose.t, R, t)
        # far and small, the rotation (hence camera position) is noise-limited
        bound = 0.03 * d * 1000 + 2.0 if d < 1.5 else 0.1 * d * 1000
        assert err < bound, f"{err:.1f} mm at {d:.3f} m"
        sets.add(frozenset(tk.rig_pose.elements))
    assert {frozenset({"big"}), frozenset({"big", "small"}), frozenset({"small"})} <= sets


def test_where_both_are_seen_they_agree() -> None:
    """Each element's own pose gives the same camera pose (to the small element's noise:
    tighter near, looser at 0.7 m where it is ~45 px wide and near-frontal)."""
    tr = ArucoTracker(None)
    for d, tilt, tol in ((0.25, 0.0, 0.01), (0.4, 40.0, 0.01), (0.7, 20.0, 0.04)):
        R, t = look_at_pose(d, tilt, azimuth_deg=-30.0)
        tr.rig_tracker.reset()  # independent views, not a sequence
        tk = tr.track(frame(render_elements(tr.rig.elements, art, R, t, INTR)))
        by = {o.element: o for o in tk.observations}
        assert set(by) == {"small", "big"}
        cams = [geometry.invert(by[n].R, by[n].t)[1] for n in ("small", "big")]
        assert geometry.translation_error(*cams) < tol * d
        assert geometry.rotation_error_deg_matrices(by["small"].R, by["big"].R) < 3.0


def test_joint_rig_pose_beats_each_element_alone() -> None:
    """Noisy corners of a two-element rig (nested pair + offset extra marker): the joint
    solve has a lower median camera-position error than any single element."""
    rig = nestmarker("aruco:DICT_4X4_50", "nested-aruco:DICT_4X4_50", 1)
    extra = RigElement("extra", "aruco:DICT_4X4_50", 2, 0.04, t=np.array([0.2, 0.0, 0.0]))
    rig = rig.__class__(rig.name, (*rig.elements, extra))
    rng = np.random.default_rng(11)
    errs: dict[str, list[float]] = {"joint": [], "big": [], "small": [], "extra": []}
    for _ in range(120):
        R, t = look_at_pose(0.9, 30.0, azimuth_deg=rng.uniform(0, 360))
        dets = []
        for e in rig.elements:
            px = cv2.projectPoints(e.corners_mcs(), cv2.Rodrigues(R)[0], t, INTR.K, INTR.dist)[0]
            dets.append(
                Detection(e.family, e.marker_id, px.reshape(4, 2) + rng.normal(0, 0.3, (4, 2)))
            )
        tk = RigTracker(rig, "test").update(dets, INTR)
        errs["joint"].append(cam_pos_err_mm(tk.rig_pose.R, tk.rig_pose.t, R, t))
        for o in tk.observations:
            e = rig.element(o.element)
            Rm, tm = geometry.compose(o.R, o.t, *geometry.invert(e.R, e.t))
            errs[o.element].append(cam_pos_err_mm(Rm, tm, R, t))
    med = {k: float(np.median(v)) for k, v in errs.items()}
    assert med["joint"] < min(med["big"], med["small"], med["extra"]), med


def test_flip_held_by_history_on_a_static_far_camera() -> None:
    """Static camera at 2 m, 15° off the normal, with corner noise: the temporal state keeps the
    rig rotation; without it (fresh tracker each frame) the rotation flips now and then."""
    rng = np.random.default_rng(2)
    R, t = look_at_pose(2.0, 15.0, azimuth_deg=15.0)
    rig = nestmarker("aruco:DICT_4X4_50", "nested-aruco:DICT_4X4_50", 0)
    clean = [
        cv2.projectPoints(e.corners_mcs(), cv2.Rodrigues(R)[0], t, INTR.K, INTR.dist)[0].reshape(
            4, 2
        )
        for e in rig.elements
    ]
    held = RigTracker(rig, "test")
    held.update([Detection(e.family, e.marker_id, c) for e, c in zip(rig.elements, clean)], INTR)
    flips_held, flips_fresh = 0, 0
    for _ in range(150):
        dets = [
            Detection(e.family, e.marker_id, c + rng.normal(0, 0.3, (4, 2)))
            for e, c in zip(rig.elements, clean)
        ]
        a = held.update(dets, INTR).rig_pose
        b = RigTracker(rig, "test").update(dets, INTR).rig_pose
        flips_held += geometry.rotation_error_deg_matrices(a.R, R) > 12.0
        flips_fresh += geometry.rotation_error_deg_matrices(b.R, R) > 12.0
    assert flips_fresh > 10
    assert flips_held < flips_fresh / 5


def _pair_detections(rig, R, t, rng=None, sigma_px: float = 0.0) -> list[Detection]:
    """Every element of ``rig`` projected from ``T_cam←MCS = (R, t)``, with corner noise."""
    out = []
    for e in rig.elements:
        c = cv2.projectPoints(e.corners_mcs(), cv2.Rodrigues(R)[0], t, INTR.K, INTR.dist)[0]
        c = c.reshape(4, 2) + (rng.normal(0, sigma_px, (4, 2)) if rng is not None else 0.0)
        out.append(Detection(e.family, e.marker_id, c))
    return out


def test_a_flip_held_by_history_is_no_label() -> None:
    """The previous frame's rotation holds the nested pair on its flip branch (hysteresis)
    although the image now fits the other branch better: the held pose is reported, but
    its reliability is below the collection gate (0.5) — the image does not back it; a
    fresh tracker on the same frame finds the true pose, reliably. (Before, the held flip,
    40° off, kept reliability 0.92 and went into the dataset.)"""
    rig = nestmarker("aruco:DICT_4X4_50", "nested-aruco:DICT_4X4_50", 0)
    R, t = look_at_pose(2.0, 20.0, azimuth_deg=15.0)
    big = rig.element("big")
    R_flip, t_flip = pose.solve_square(
        _pair_detections(rig, R, t)[0].corners, big.size_m, INTR
    ).alternative
    assert pose.rotation_angle_deg(R_flip, R) > 35.0
    tracker = RigTracker(rig, "test")
    tracker.update(_pair_detections(rig, R_flip, t_flip), INTR, t_ns=0)  # the flip, exactly
    dets = _pair_detections(rig, R, t, np.random.default_rng(0), 0.05)
    held = tracker.update(dets, INTR, t_ns=33_000_000).rig_pose
    fresh = RigTracker(rig, "test").update(dets, INTR).rig_pose
    assert held is not None and fresh is not None
    assert pose.rotation_angle_deg(held.R, R_flip) < 2.0  # still on the flip branch
    assert held.reliability < 0.5
    assert pose.rotation_angle_deg(fresh.R, R) < 1.0 and fresh.reliability > 0.9


def _half_hidden_pair(cut: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The Nestmarker at 0.8 m on white paper, its left ``cut`` (share of the big square's
    width) hidden behind a plain grey part (grey 100, like the pump's red volute): the image
    and the true ``T_cam←MCS``."""
    rig = nestmarker("aruco:DICT_4X4_50", "nested-aruco:DICT_4X4_50", 0)
    R, t = look_at_pose(0.8, 25.0, azimuth_deg=30.0)
    img = render_elements(rig.elements, art, R, t, INTR, background=240)
    px = cv2.projectPoints(rig.element("big").corners_mcs(), cv2.Rodrigues(R)[0], t, INTR.K,
                           INTR.dist)[0].reshape(4, 2)  # fmt: skip
    left, right = px[:, 0].min(), px[:, 0].max()
    img[:, : int(left + cut * (right - left))] = 100
    return add_noise(img, 2.0, np.random.default_rng(0)), R, t


def test_a_quad_an_occluder_bounds_is_no_observation(monkeypatch: pytest.MonkeyPatch) -> None:
    """A marker partly hidden behind a part of the object is still decoded, its quad bounded
    on that side by the occluder's edge: that edge's contrast (grey 100 against the ink)
    is under half the others' (white paper), so the big square is no observation and the
    inner marker alone gives the pose. Without the rule the tracker kept the wrong quad and
    dropped the right one (the new-object run's frame 132: 253 mm off, reliability 0.59)."""
    rig = nestmarker("aruco:DICT_4X4_50", "nested-aruco:DICT_4X4_50", 0)
    img, R, t = _half_hidden_pair(0.08)
    dets = ArucoTracker(None).detect(img)
    by_family = {d.family.split(":")[0]: d for d in dets}
    assert set(by_family) == {"aruco", "nested-aruco"}
    outer, inner = by_family["nested-aruco"], by_family["aruco"]
    assert outer.occluded and not inner.occluded
    assert outer.edge_contrast is not None and inner.edge_contrast is not None
    assert min(outer.edge_contrast) / max(outer.edge_contrast) < 0.45
    assert min(inner.edge_contrast) / max(inner.edge_contrast) > 0.9
    rp = RigTracker(rig, "test").update(dets, INTR).rig_pose
    assert rp is not None and rp.elements == ("small",)
    assert cam_pos_err_mm(rp.R, rp.t, R, t) < 15.0 and rp.reliability > 0.9
    monkeypatch.setattr(tracking, "EDGE_SUPPORT_MIN", 0.0)  # the rule off: the defect
    rp = RigTracker(rig, "test").update(dets, INTR).rig_pose
    assert rp is not None and rp.elements == ("big",) and rp.reliability > 0.5
    assert cam_pos_err_mm(rp.R, rp.t, R, t) > 50.0


def test_edge_support_is_not_judged_on_small_quads() -> None:
    """Under :data:`~edge.markers.tracking.EDGE_SUPPORT_MIN_SIDE_PX` the profiles end in
    the blur: an uneven contrast there does not make a quad occluded."""
    c = np.array([[0.0, 0.0], [20.0, 0.0], [20.0, 20.0], [0.0, 20.0]])
    assert not Detection("f", 0, c, edge_contrast=(50.0, 200.0, 200.0, 200.0)).occluded
    assert Detection("f", 0, 2 * c, edge_contrast=(50.0, 200.0, 200.0, 200.0)).occluded
    assert not Detection("f", 0, 2 * c, edge_contrast=(120.0, 200.0, 200.0, 200.0)).occluded
    assert not Detection("f", 0, 2 * c).occluded  # not measured


def test_flip_noise_grows_below_its_reference_side() -> None:
    """Small squares' flips need a wider gap: 1× the noise at the reference side and above,
    1.5× at two thirds of it."""
    ref = pose.FLIP_NOISE_SIDE_PX
    assert pose.flip_noise_px(2 * ref) == pose.FLIP_NOISE_PX == pose.flip_noise_px(ref)
    assert pose.flip_noise_px(ref * 2 / 3) == pytest.approx(1.5 * pose.FLIP_NOISE_PX)
    gap = 1.8 * pose.FLIP_NOISE_PX  # decisive enough for a large square, not a small one
    assert pose.flip_margin_factor(0.05, 0.05 + gap, pose.flip_noise_px(ref)) > 0.9
    assert pose.flip_margin_factor(0.05, 0.05 + gap, pose.flip_noise_px(ref / 2)) == 0.2


def test_without_rig_observations_use_default_size() -> None:
    R, t = look_at_pose(0.5, 20.0)
    e = RigElement("m", "aruco:DICT_4X4_50", 5, 0.05)
    px = cv2.projectPoints(e.corners_mcs(), cv2.Rodrigues(R)[0], t, INTR.K, INTR.dist)[0]
    tk = RigTracker(None, "test", default_size_m=0.05).update(
        [Detection(e.family, 5, px.reshape(4, 2))], INTR
    )
    assert tk.rig_pose is None and len(tk.observations) == 1
    assert geometry.translation_error(tk.observations[0].t, t) < 1e-6


def test_contour_candidates_find_the_outer_marker_too() -> None:
    rig = nestmarker("aruco:DICT_4X4_50", "nested-aruco:DICT_4X4_50", 4)
    R, t = look_at_pose(2.0, 40.0, azimuth_deg=100.0)
    img = render_elements(rig.elements, art, R, t, INTR)
    found = nested.detect_outer(img, nested.find_quads(img))
    assert [f.marker_id for f in found] == [4]


def test_candidates_inside_a_known_marker_are_not_sampled() -> None:
    """A candidate wholly inside a quad already accounted for is skipped: with a known quad
    around the whole marker nothing is decoded; the outer marker's own inner quads (its
    border's inner contour, ring cells) never replace it."""
    rig = nestmarker("aruco:DICT_4X4_50", "nested-aruco:DICT_4X4_50", 4)
    R, t = look_at_pose(1.0, 30.0, azimuth_deg=60.0)
    img = render_elements(rig.elements, art, R, t, INTR)
    cands = nested.find_quads(img)
    found = nested.detect_outer(img, cands)
    assert [f.marker_id for f in found] == [4]
    c = found[0].corners
    big = c.mean(axis=0) + 1.5 * (c - c.mean(axis=0))
    assert nested.detect_outer(img, cands, known=[big]) == []
    area = cv2.contourArea(c.astype(np.float32))
    assert area >= max(cv2.contourArea(q.astype(np.float32)) for q in cands) - 1e-6


def test_linear_erosion_estimate_matches_the_refit() -> None:
    """The closed-form δ of the erosion correction recovers a common erosion, and its
    predicted RMS matches the pose really refitted there."""
    from edge.markers.tracking import _erosion_vertex

    rig = nestmarker("aruco:DICT_4X4_50", "nested-aruco:DICT_4X4_50", 0)
    R, t = look_at_pose(1.2, 25.0, azimuth_deg=70.0)
    obj, q0, dq = [], [], []
    for el in rig.elements:
        px = cv2.projectPoints(el.corners_mcs(), cv2.Rodrigues(R)[0], t, INTR.K, INTR.dist)
        q = refine.offset_quad(px[0], -0.4)
        obj.append(el.corners_mcs())
        q0.append(q)
        dq.append(refine.offset_quad(q, 1.0) - q)
    obj, q0, dq = np.vstack(obj), np.vstack(q0), np.vstack(dq)
    R0, t0, rms0 = pose.solve_rig(obj, q0, INTR, initial=(R, t))
    delta, predicted = _erosion_vertex(obj, q0, dq, R0, t0, INTR, 1.0)
    assert abs(delta - 0.4) < 0.01
    refit = pose.solve_rig(obj, q0 + delta * dq, INTR, initial=(R0, t0))[2]
    assert refit < 0.05 * rms0 and abs(predicted - refit) < 0.01


def test_simulated_descent_is_tracked_without_gaps(tmp_path) -> None:
    """The ``sim`` camera (motion blur, noise, auto exposure, textured scene) flying a
    scripted descent onto the pump-room Nestmarker from 2.2 m to 0.25 m (the scene's camera
    bounds stop it 0.2 m above the floor): the rig is tracked in every frame where the
    simulator says an element is visible, across the big → big+small handoff."""
    import json

    host = PluginHost()
    if "sim" not in host.available("camera"):
        pytest.skip("sim camera plugin not installed")
    d = np.geomspace(2.2, 0.25, 25)
    tilt = np.radians(20.0)
    wps = [
        {
            "t": float(t),
            "position": [float(x * np.sin(tilt)), 0.0, float(x * np.cos(tilt))],
            "look_at": [0.0, 0.0, 0.0],
        }
        for t, x in zip(np.linspace(0.0, 12.0, 25), d)
    ]
    path = tmp_path / "descent.json"
    path.write_text(json.dumps({"frame": "mcs", "waypoints": wps}))
    cam = host.create(
        "camera",
        "sim",
        PluginContext(host=host),
        {"trajectory": "scripted", "path": str(path), "frames": 24, "fps": 2.0, "seed": 3},
    )
    cam.open()
    try:
        rig = cam.scene.rigs[0].rig
        tr = host.create("tracker", "aruco", PluginContext(host=host, rig=rig), {})
        visible = tracked = 0
        sets = []
        for f in iter(cam.read, None):
            vis = [k for k, e in f.truth["elements"].items() if e["visible"]]
            tk = tr.track(f)
            if vis:
                visible += 1
                tracked += tk.rig_pose is not None
            if tk.rig_pose is not None:
                gt = f.truth["rigs"][rig.name]
                dist = float(np.linalg.norm(gt["t"]))
                err = cam_pos_err_mm(tk.rig_pose.R, tk.rig_pose.t, gt["R"], gt["t"])
                assert err < 0.1 * dist * 1000, f"{err:.0f} mm at {dist:.2f} m"
                sets.append(frozenset(tk.rig_pose.elements))
    finally:
        cam.close()
    assert visible >= 20
    assert tracked == visible
    assert frozenset({"big"}) in sets and frozenset({"big", "small"}) in sets


def test_single_small_element_with_ambiguous_flip_is_not_reliable() -> None:
    """A rig pose that rests on one small square whose two IPPE branches fit about equally
    is kept out of collection (reliability < 0.5, the default gate); a decisive view of the
    same square is not."""
    rig = nestmarker("aruco:DICT_4X4_50", "nested-aruco:DICT_4X4_50", 0)
    small = rig.element("small")

    def rig_reliability(d: float, tilt: float) -> float:
        R, t = look_at_pose(d, tilt, azimuth_deg=30.0)
        px = cv2.projectPoints(small.corners_mcs(), cv2.Rodrigues(R)[0], t, INTR.K, INTR.dist)
        det = Detection(small.family, small.marker_id, px[0].reshape(4, 2))
        tk = RigTracker(rig, "aruco").update([det], INTR)
        assert tk.rig_pose is not None and tk.rig_pose.elements == ("small",)
        return tk.rig_pose.reliability

    assert rig_reliability(1.0, 8.0) < 0.5
    assert rig_reliability(0.4, 45.0) > 0.9


def test_joint_solve_undoes_a_common_erosion_of_both_elements() -> None:
    """Over-exposure shrinks every dark square by about the same amount; with the nested
    pair (two sizes) the joint solve finds that amount and the pose is exact again."""
    rig = nestmarker("aruco:DICT_4X4_50", "nested-aruco:DICT_4X4_50", 0)
    R, t = look_at_pose(0.8, 35.0, azimuth_deg=20.0)
    dets = []
    for el in rig.elements:
        px = cv2.projectPoints(el.corners_mcs(), cv2.Rodrigues(R)[0], t, INTR.K, INTR.dist)
        dets.append(Detection(el.family, el.marker_id, refine.offset_quad(px[0], -0.5)))
    plain = RigTracker(rig, "aruco", erosion_max_px=0.0).update(dets, INTR).rig_pose
    fixed = RigTracker(rig, "aruco", erosion_max_px=1.0).update(dets, INTR).rig_pose
    assert cam_pos_err_mm(plain.R, plain.t, R, t) > 5.0
    assert cam_pos_err_mm(fixed.R, fixed.t, R, t) < 0.1
    assert fixed.reprojection_error < 0.01


def test_erosion_option_is_checked() -> None:
    with pytest.raises(ConfigError, match="erosion_max_px"):
        ArucoTracker(None, erosion_max_px=-1.0)
    assert ArucoTracker(None, erosion_max_px=0.0).rig_tracker.erosion_max_px == 0.0
