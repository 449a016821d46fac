"""The ``apriltag`` plugin: exact artwork, corner order, poses, nesting, the shared detector,
real photos (pupil-labs/apriltags test images, BSD-2-Clause; see PROVENANCE.md there)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import cv2
import numpy as np
import pytest

from edge import geometry
from edge.errors import ConfigError
from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost
from edge.markers import side_length_px, synth
from edge.rig import Rig, RigElement, square_corners
from edge.types import Frame, Intrinsics
from plugins.apriltag import families as fams
from plugins.apriltag.detector import DetectorParams, bits_corrected, shared_detector
from plugins.apriltag.tracker import AprilTagTracker

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
PHOTOS = SHARED / "data" / "real-markers" / "pupil_apriltags"
INTR = Intrinsics.from_fov(1024, 768, 60.0)


def _ctx(rig: Rig | None = None) -> PluginContext:
    return PluginContext(host=PluginHost(entry_points=False), rig=rig)


def _frame(img: np.ndarray, intr: Intrinsics = INTR, i: int = 0) -> Frame:
    return Frame(image=img, t_ns=i, intrinsics=intr, source="test", index=i)


def _project(points: np.ndarray, R: np.ndarray, t: np.ndarray, intr: Intrinsics) -> np.ndarray:
    rvec, _ = cv2.Rodrigues(R)
    px, _ = cv2.projectPoints(points, rvec, np.asarray(t, float), intr.K, intr.dist)
    return px.reshape(-1, 2)


def _mcs_pose(obs, element: RigElement) -> tuple[np.ndarray, np.ndarray]:
    """``T_cam←MCS`` implied by one element's observation."""
    R = obs.R @ np.asarray(element.R).T
    return R, obs.t - R @ np.asarray(element.t)


# -- artwork ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("family", "dictionary"),
    [
        ("tag16h5", cv2.aruco.DICT_APRILTAG_16h5),
        ("tag25h9", cv2.aruco.DICT_APRILTAG_25h9),
        ("tag36h11", cv2.aruco.DICT_APRILTAG_36h11),
    ],
)
def test_artwork_equals_opencv_drawing_for_every_id(family: str, dictionary: int) -> None:
    lay = fams.layout(family)
    d = cv2.aruco.getPredefinedDictionary(dictionary)
    n = lay.printed_width
    for i in range(lay.ncodes):
        ours = lay.cells_printed(i)
        theirs = cv2.aruco.generateImageMarker(d, i, n)
        assert np.array_equal(ours > 127, theirs > 127), f"{family} id {i}"


@pytest.mark.parametrize("family", ["tag36h11", "tagCustom48h12", "tagStandard41h12"])
def test_rendered_tags_decode_with_zero_errors(family: str) -> None:
    lay = fams.layout(family)
    det = shared_detector()
    ids = [0, 1, lay.ncodes // 3, lay.ncodes - 1]
    for i in ids:
        art = lay.render(i, lay.printed_width * 16)
        img = np.full((art.shape[0] + 64,) * 2, 255, np.uint8)
        img[32:-32, 32:-32] = art
        found = det.detect(img, (family,), DetectorParams())
        assert [(d.tag_id, d.hamming) for d in found] == [(i, 0)], (family, i)


def test_family_geometry_and_hole() -> None:
    c48 = fams.layout("tagCustom48h12")
    assert (c48.total_width, c48.width_at_border, c48.reversed_border) == (10, 6, True)
    assert c48.printed_width == 10 and c48.quad_fraction == pytest.approx(0.6)
    assert c48.hole() == (4, 2)
    cells = c48.cells_printed(7)
    assert np.all(cells[4:6, 4:6] == 255)  # hole painted white for a nested child
    assert np.all(cells[1, 1:9] == 0) and np.all(cells[2, 2:8] == 255)  # black, white rings
    t36 = fams.layout("tag36h11")
    assert (t36.printed_width, t36.quad_fraction, t36.hole()) == (8, 1.0, None)
    assert fams.layout("tagStandard41h12").quad_fraction == pytest.approx(5 / 9)
    el = RigElement("a", "apriltag:tagCustom48h12", 3, 0.1)
    art = fams.AprilTagFamily().artwork(el, 2000.0)
    assert art.shape == (200, 200) and art.dtype == np.uint8
    assert fams.quad_size_m(el) == pytest.approx(0.06)


# -- corners and poses against exact truth ----------------------------------------------


@pytest.mark.parametrize("family", ["tag36h11", "tagCustom48h12"])
@pytest.mark.parametrize("roll_deg", [0.0, 90.0, 180.0, 270.0])
def test_corners_order_and_pose_under_known_homography(family: str, roll_deg: float) -> None:
    """Warp the artwork through the exact homography of a known pose; corners must come
    back TL, TR, BR, BL of the upright reading within 0.3 px and the pose must agree."""
    size = 0.08
    el = RigElement("tag", f"apriltag:{family}", 5, size)
    rig = Rig("one", (el,))
    tracker = AprilTagTracker(_ctx(rig), families=family)
    R, t = synth.look_at_pose(0.45, 25.0, 40.0, roll_deg=roll_deg + 7.0)
    art = fams.AprilTagFamily().artwork(el, 6000.0)
    H = synth.artwork_homography(R, t, INTR.K, size, art.shape[0])
    img = fams.warp_artwork(art, H, INTR.size, supersample=4)
    trk = tracker.track(_frame(img))
    assert [o.element for o in trk.observations] == ["tag"]
    obs = trk.observations[0]
    truth = _project(square_corners(fams.quad_size_m(el)), R, t, INTR)
    err = np.linalg.norm(obs.corners - truth, axis=1)
    assert err.max() < 0.3, err
    assert geometry.rotation_error_deg_matrices(obs.R, R) < 0.5
    assert np.linalg.norm(obs.t - t) < 0.002
    assert trk.rig_pose is not None and trk.rig_pose.elements == ("tag",)
    # pupil_apriltags' own pose, in its frame: R_pupil = R_ours · diag(−1, 1, −1)
    raw = shared_detector()._det.detect(
        img, True, (INTR.fx, INTR.fy, INTR.K[0, 2], INTR.K[1, 2]), fams.quad_size_m(el)
    )
    mine = [d for d in raw if d.tag_id == 5 and d.tag_family.decode() == family]
    assert len(mine) == 1
    R_pupil = mine[0].pose_R
    assert geometry.rotation_error_deg_matrices(R_pupil, obs.R @ np.diag([-1.0, 1.0, -1.0])) < 1.0
    assert np.linalg.norm(mine[0].pose_t.ravel() - obs.t) < 0.003


def test_pose_accuracy_over_distance_with_noise() -> None:
    el = RigElement("tag", "apriltag:tag36h11", 11, 0.10)
    tracker = AprilTagTracker(_ctx(Rig("one", (el,))))
    rng = np.random.default_rng(4)
    fam = fams.AprilTagFamily()
    for dist, tilt in [(0.3, 10.0), (0.8, 35.0), (1.5, 45.0)]:
        R, t = synth.look_at_pose(dist, tilt, 120.0, roll_deg=20.0)
        img = synth.render_elements([el], fam.artwork, R, t, INTR, background=255, supersample=3)
        img = synth.add_noise(img, 2.0, rng)
        trk = tracker.track(_frame(img))
        assert trk.rig_pose is not None, dist
        pos = trk.rig_pose.camera_pose().position
        true_pos = -R.T @ t
        assert np.linalg.norm(pos - true_pos) < 0.01 * dist, (dist, pos, true_pos)
        assert 0.0 < trk.rig_pose.reliability <= 1.0


# -- nesting ---------------------------------------------------------------------------


def test_nested_rig_geometry() -> None:
    rig = fams.nested_rig()
    big, small = rig.element("big"), rig.element("small")
    assert (big.size_m, small.size_m, small.parent) == (0.1, pytest.approx(0.02), "big")
    assert big.family == small.family == "apriltag:tagCustom48h12"
    three = fams.nested_rig((3, 4, 5), families=("tagCustom48h12", "tagCustom48h12", "tag36h11"))
    assert [e.name for e in three.elements] == ["level0", "level1", "level2"]
    assert three.elements[2].size_m == pytest.approx(0.004 * 8 / 10)
    with pytest.raises(ConfigError, match="no central hole"):
        fams.nested_rig((1, 2), families=("tag36h11", "tag36h11"))
    with pytest.raises(ConfigError, match="out of range"):
        fams.nested_rig((0, 50000))


def test_nested_pair_near_mid_far() -> None:
    rig = fams.nested_rig()
    tracker = AprilTagTracker(_ctx(rig), families="tagCustom48h12")
    fam = fams.AprilTagFamily()
    seen = {}
    for dist in (0.06, 0.4, 2.0):
        R, t = synth.look_at_pose(dist, 30.0, 20.0)
        img = synth.render_elements(rig.elements, fam.artwork, R, t, INTR, background=255)
        trk = tracker.track(_frame(img))
        seen[dist] = sorted(o.element for o in trk.observations)
        assert trk.rig_pose is not None
        true_pos = -R.T @ t
        assert np.linalg.norm(trk.rig_pose.camera_pose().position - true_pos) < 0.02 * dist
        if dist == 0.4:  # both elements agree on the MCS pose
            poses = {o.element: _mcs_pose(o, rig.element(o.element)) for o in trk.observations}
            (Rb, tb), (Rs, ts) = poses["big"], poses["small"]
            assert geometry.rotation_error_deg_matrices(Rb, Rs) < 1.0
            assert np.linalg.norm(tb - ts) < 0.004
            assert set(trk.rig_pose.elements) == {"big", "small"}
    assert seen == {0.06: ["small"], 0.4: ["big", "small"], 2.0: ["big"]}


def test_render_rig_draws_child_in_parent_hole() -> None:
    rig = fams.nested_rig((9, 10))
    img = fams.render_rig(rig, px_per_m=4000.0, margin_m=0.01)
    found = shared_detector().detect(img, ("tagCustom48h12",), DetectorParams())
    assert sorted(d.tag_id for d in found) == [9, 10]
    centres = np.array([d.center for d in found])
    assert np.linalg.norm(centres[0] - centres[1]) < 1.0  # concentric
    # a classic-border child (needs a white quiet zone: the white hole gives it)
    mixed = fams.nested_rig((9, 33), families=("tagCustom48h12", "tag36h11"))
    img = fams.render_rig(mixed, px_per_m=4000.0)
    found = shared_detector().detect(img, ("tagCustom48h12", "tag36h11"), DetectorParams())
    assert sorted((d.family, d.tag_id) for d in found) == [("tag36h11", 33), ("tagCustom48h12", 9)]


# -- plugin wiring, errors, the shared detector -------------------------------------------


def test_apriltag_rig_command_writes_rig_and_printable_png(tmp_path: Path) -> None:
    from edge.cli import main

    out, png = tmp_path / "rig.json", tmp_path / "rig.png"
    rc = main(
        [
            "apriltag-rig",
            "--ids",
            "5",
            "6",
            "--size-mm",
            "120",
            "--out",
            str(out),
            "--png",
            str(png),
            "--dpi",
            "300",
        ]
    )
    assert rc == 0
    rig = Rig.load(out)
    assert [(e.name, e.marker_id, round(e.size_m, 6)) for e in rig.elements] == [
        ("big", 5, 0.12),
        ("small", 6, 0.024),
    ]
    img = cv2.imread(str(png), cv2.IMREAD_GRAYSCALE)
    assert img.shape[0] == round((0.12 + 0.02) * 300 / 0.0254)  # exact physical size + margin
    found = shared_detector().detect(img, ("tagCustom48h12",), DetectorParams())
    assert sorted(d.tag_id for d in found) == [5, 6]
    assert (
        main(
            [
                "apriltag-rig",
                "--ids",
                "1",
                "2",
                "--families",
                "tag36h11",
                "tag36h11",
                "--out",
                str(out),
            ]
        )
        == 2
    )  # tag36h11 has no hole: a ConfigError, exit 2


def test_registered_through_entry_points() -> None:
    host = PluginHost(load=["apriltag"])
    assert "apriltag" in host.available("tracker")
    fam = host.marker_family("apriltag:tag36h11")
    art = fam.artwork(RigElement("x", "apriltag:tag36h11", 0, 0.05), 1000.0)
    assert art.shape == (50, 50)
    tracker = host.create("tracker", "apriltag", PluginContext(host=host), {"tag_size_m": 0.05})
    assert tracker.families == ("tag36h11", "tagCustom48h12")  # + the default nested rig
    assert [e.name for e in tracker.rig.elements] == ["big", "small"]
    tracker.close()


def test_bad_family_name_is_one_clear_error() -> None:
    host = PluginHost(load=["apriltag"])
    with pytest.raises(ConfigError) as exc:
        host.create("tracker", "apriltag", PluginContext(host=host), {"families": "tag99h9"})
    msg = str(exc.value)
    assert "tag99h9" in msg and "tag36h11" in msg and "tagCustom48h12" in msg
    bad_rig = Rig("r", (RigElement("a", "apriltag:tag36h12", 0, 0.05),))
    with pytest.raises(ConfigError, match="tag36h12"):
        AprilTagTracker(_ctx(bad_rig))
    bad_id = Rig("r", (RigElement("a", "apriltag:tag36h11", 587, 0.05),))
    with pytest.raises(ConfigError, match=r"id 587 out of range 0\.\.586"):
        AprilTagTracker(_ctx(bad_id))
    with pytest.raises(ConfigError, match="valid keys"):
        host.create("tracker", "apriltag", PluginContext(host=host), {"familes": "tag36h11"})


def test_large_families_load_with_one_correctable_bit() -> None:
    assert bits_corrected("tag36h11") == 2
    assert bits_corrected("tagCustom48h12") == 1  # 2 bits would need 4.5 GB of tables


def test_detector_survives_session_recreation_in_subprocess() -> None:
    """Create, detect, close, re-create with other settings and families, detect — in a
    fresh process, so an abort of the C library shows as a failure here."""
    script = textwrap.dedent(
        """
        import numpy as np
        from edge.host.hookspecs import PluginContext
        from edge.host.registry import PluginHost
        from edge.types import Frame, Intrinsics
        from plugins.apriltag import families as fams
        from plugins.apriltag.detector import shared_detector

        intr = Intrinsics.from_fov(400, 400, 60.0)
        def image(family, tag_id):
            art = fams.layout(family).render(tag_id, 200)
            img = np.full((400, 400), 255, np.uint8)
            img[100:300, 100:300] = art
            return Frame(img, 0, intr, "t", 0)

        host = PluginHost(load=["apriltag"])
        for k in range(3):
            opts = [
                {"tag_size_m": 0.05},
                {"tag_size_m": 0.05, "families": "tagStandard41h12", "quad_decimate": 2.0,
                 "nthreads": 2},
                {"tag_size_m": 0.05, "families": "tag36h11 tagStandard41h12"},
            ][k]
            tr = host.create("tracker", "apriltag", PluginContext(host=host), opts)
            fam = "tagStandard41h12" if k == 1 else "tag36h11"
            obs = tr.track(image(fam, 7 + k)).observations
            assert [o.marker_id for o in obs] == [7 + k], (k, obs)
            tr.close()
        assert shared_detector().created == 1
        print("SURVIVED")
        """
    )
    proc = subprocess.run(
        [sys.executable, "-c", script], cwd=REPO, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "SURVIVED" in proc.stdout


def test_two_trackers_with_different_settings_share_the_detector() -> None:
    """Settings are applied per call: at 1.05 m the 12 mm child quad is found with
    quad_decimate 1 but not 2, alternately, from one shared detector."""
    rig = fams.nested_rig()
    fine = AprilTagTracker(_ctx(rig), families="tagCustom48h12", quad_decimate=1.0)
    coarse = AprilTagTracker(_ctx(rig), families="tagCustom48h12", quad_decimate=2.0)
    R, t = synth.look_at_pose(1.05, 20.0, 30.0)
    img = synth.render_elements(rig.elements, fams.AprilTagFamily().artwork, R, t, INTR, 255)
    for _ in range(2):
        assert sorted(o.element for o in fine.track(_frame(img)).observations) == ["big", "small"]
        assert [o.element for o in coarse.track(_frame(img)).observations] == ["big"]


def test_detection_from_several_threads() -> None:
    from concurrent.futures import ThreadPoolExecutor

    lay = fams.layout("tag36h11")
    images = {}
    for i in (3, 4, 5, 6):
        img = np.full((300, 300), 255, np.uint8)
        img[50:250, 50:250] = lay.render(i, 200)
        images[i] = img
    det = shared_detector()

    def run(i: int) -> list[int]:
        return [
            d.tag_id
            for _ in range(5)
            for d in det.detect(images[i], ("tag36h11",), DetectorParams())
        ]

    with ThreadPoolExecutor(4) as pool:
        results = dict(zip(images, pool.map(run, images)))
    assert results == {i: [i] * 5 for i in images}


def test_frame_without_intrinsics_is_an_input_error() -> None:
    from edge.errors import InputError

    tracker = AprilTagTracker(_ctx(), tag_size_m=0.05)
    with pytest.raises(InputError, match="intrinsics"):
        tracker.track(Frame(np.zeros((64, 64), np.uint8), 0, None, "cam", 3))


# -- real photos -----------------------------------------------------------------------


def _photo_intrinsics(section: dict) -> Intrinsics:
    return Intrinsics(
        np.reshape(section["K"], (3, 3)), np.zeros(5), (section["width"], section["height"])
    )


@pytest.fixture(scope="module")
def photo_info() -> dict:
    if not PHOTOS.is_dir():
        pytest.skip(f"shared real-marker photos not present at {PHOTOS}")
    return _read_test_info(PHOTOS / "test_info.yaml")


def _read_test_info(path: Path) -> dict:
    """The flat two-level ``test_info.yaml`` of pupil-labs/apriltags (PyYAML is not a
    dependency): ``section:`` lines, then indented ``key: value`` lines whose values are
    numbers, words or one-line ``[...]`` lists (continued on following lines)."""
    import ast

    out: dict[str, dict] = {}
    section = None
    key = None
    for line in path.read_text().splitlines():
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        if not line.startswith(" "):
            section = line.split(":", 1)[0].strip()
            out[section] = {}
            continue
        if ":" in line and not line.strip().startswith(("test_", "'")) and section:
            key, _, value = line.strip().partition(":")
            out[section][key] = value.strip()
        elif key is not None and section:
            out[section][key] += " " + line.strip()
    for sec in out.values():
        for k, v in sec.items():
            v = v.strip()
            if v.startswith("["):
                items = [x.strip() for x in v.strip("[]").split(",") if x.strip()]
                try:
                    sec[k] = [ast.literal_eval(x) for x in items]
                except (ValueError, SyntaxError):
                    sec[k] = items
            else:
                try:
                    sec[k] = ast.literal_eval(v)
                except (ValueError, SyntaxError):
                    sec[k] = v
    return out


def test_real_sample_image_ids_and_pose_vs_pupil(photo_info: dict) -> None:
    sec = photo_info["sample_test"]
    intr = _photo_intrinsics(sec)
    img = cv2.imread(str(PHOTOS / sec["file"]), cv2.IMREAD_GRAYSCALE)
    tracker = AprilTagTracker(_ctx(), tag_size_m=sec["tag_size"])
    trk = tracker.track(_frame(img, intr))
    # ids from PROVENANCE.md (seen with quad_decimate=1)
    assert sorted(o.marker_id for o in trk.observations) == [60, 82, 318, 328, 387]
    raw = shared_detector()._det.detect(
        img, True, (intr.fx, intr.fy, intr.K[0, 2], intr.K[1, 2]), sec["tag_size"]
    )
    ref = {d.tag_id: d for d in raw if d.tag_family.decode() == "tag36h11"}
    for o in trk.observations:
        assert o.reprojection_error < 1.0
        # the refined corners differ from the library's by a fraction of a pixel on these
        # 16–30 px tags: the distances agree to what 0.25 px of corner makes (≥ 1 %)
        bound = max(0.01, 0.25 / side_length_px(o.corners)) * o.distance_m
        assert np.linalg.norm(ref[o.marker_id].pose_t.ravel() - o.t) < bound


def test_real_multiple_tags_agree_with_opencv_aruco(photo_info: dict) -> None:
    """An independent detector (cv2.aruco DICT_APRILTAG_36h11) finds the same ids with
    the same corners in the same order: the corner mapping onto OpenCV's convention."""
    sec = photo_info["multiple_tags_test"]
    intr = _photo_intrinsics(sec)
    img = cv2.imread(str(PHOTOS / "test_image_multiple_01.png"), cv2.IMREAD_GRAYSCALE)
    tracker = AprilTagTracker(_ctx(), tag_size_m=sec["tag_size"])
    ours = {o.marker_id: o for o in tracker.track(_frame(img, intr)).observations}
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    ad = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11), params
    )
    corners, ids, _ = ad.detectMarkers(img)
    theirs = {int(i): c.reshape(4, 2) for i, c in zip(ids.ravel(), corners)}
    assert len(theirs) >= 4
    assert set(theirs) <= set(ours)
    for i, c in theirs.items():
        assert np.linalg.norm(ours[i].corners - c, axis=1).max() < 1.5, i


def test_real_rotation_set(photo_info: dict) -> None:
    """Rendered rotation images: tag 76 at ~0.21 m turned about its vertical axis by the
    angle in the file name. Both this tracker and pupil's estimate_tag_pose measure
    27.0–27.2° for the nominal 30°, so the tolerance on the angle is 3.5°."""
    sec = photo_info["rotation_test"]
    intr = _photo_intrinsics(sec)
    tracker = AprilTagTracker(_ctx(), tag_size_m=sec["tag_size"])
    poses = {}
    for angle in (0, 30, -50):
        path = PHOTOS / f"test_image_rotation_{angle}.png"
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        obs = tracker.track(_frame(img, intr)).observations
        assert [o.marker_id for o in obs] == [76], path.name
        assert 0.19 < obs[0].distance_m < 0.23
        poses[angle] = obs[0]
    for angle in (30, -50):
        rel = poses[0].R.T @ poses[angle].R  # rotation in the tag frame
        rvec = geometry.axis_angle(rel)
        turned = np.degrees(np.linalg.norm(rvec))
        axis = rvec / np.linalg.norm(rvec)
        assert abs(turned - abs(angle)) < 3.5, (angle, turned)
        assert abs(abs(axis[1]) - 1.0) < 0.01  # about the tag's y (vertical) axis
        assert np.sign(axis[1]) == -np.sign(angle)


# -- the simulator ---------------------------------------------------------------------


def test_sim_frames_of_nested_apriltag_rig_are_tracked(tmp_path: Path) -> None:
    """The ``sim`` camera prints the nested rig through this plugin's artwork (via the
    plugin host) and the tracker recovers ``T_cam←MCS`` of its ground truth."""
    import dataclasses
    import json

    sim_camera = pytest.importorskip("plugins.sim.camera")
    from plugins.sim.scene import Scene

    host = PluginHost(load=["apriltag", "sim"])
    rig = fams.nested_rig((21, 22))
    path = tmp_path / "approach.json"
    path.write_text(
        json.dumps(
            {
                "frame": "mcs",
                "waypoints": [
                    {"t": 0.0, "position": [0.15, -0.25, 0.55], "look_at": [0, 0, 0]},
                    {"t": 1.0, "position": [0.05, -0.10, 0.22], "look_at": [0, 0, 0]},
                ],
            }
        )
    )
    scene = Scene.load("pump-room")
    scene = dataclasses.replace(scene, rigs=[dataclasses.replace(scene.rigs[0], rig=rig)])
    ctx = PluginContext(host=host, rig=rig)
    cam = sim_camera.SimCamera(
        ctx, trajectory="scripted", path=str(path), frames=3, fps=2.0, seed=5
    )
    cam.scene = scene  # what SimCamera.with_scene does, with a named trajectory kind
    cam.open()
    tracker = host.create("tracker", "apriltag", ctx, {"families": "tagCustom48h12"})
    tracked = 0
    try:
        while (frame := cam.read()) is not None:
            truth = frame.truth["rigs"][rig.name]
            trk = tracker.track(frame)
            assert trk.rig_pose is not None, frame.index
            R_true, t_true = np.asarray(truth["R"]), np.asarray(truth["t"])
            pos = trk.rig_pose.camera_pose().position
            dist = float(np.linalg.norm(t_true))
            assert np.linalg.norm(pos - (-R_true.T @ t_true)) < 0.03 * dist
            assert geometry.rotation_error_deg_matrices(trk.rig_pose.R, R_true) < 2.0
            tracked += 1
    finally:
        cam.close()
        tracker.close()
    assert tracked == 3
