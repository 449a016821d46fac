"""The artoolkit tracker: quads, orientations, ZNCC cut-off, colour, learning, the
ARToolKit Nestmarker on synthetic views with exact ground truth, and the real Hiro photo."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from edge import geometry
from edge.errors import ConfigError, InputError
from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost
from edge.markers import synth
from edge.rig import Rig, RigElement
from edge.types import Frame, Intrinsics
from plugins.artoolkit.camparam import load_camera_param
from plugins.artoolkit.detect import detect_quads
from plugins.artoolkit.family import ArtoolkitFamily, default_rig, resolve_pattern
from plugins.artoolkit.patt import Pattern, load_patt
from plugins.artoolkit.pattern import (
    PatternMatcher,
    learn_pattern,
    sample_pattern,
    upright_corners,
    zncc,
)
from plugins.artoolkit.tracker import ArtoolkitTracker

FAMILY = ArtoolkitFamily()
INTR = Intrinsics.from_fov(1024, 768, 70.0)
# NyARToolkit's RawFileTest prints this marker translation (mm) for 320x240ABGR.raw
NYAR_HIRO_T_MM = np.array([4.63, 0.32, 145.94])


@pytest.fixture(scope="module")
def host() -> PluginHost:
    return PluginHost(load=["artoolkit"])


def make_tracker(host: PluginHost, **options) -> ArtoolkitTracker:
    return host.create("tracker", "artoolkit", PluginContext(host=host), options)


def render(rig: Rig, R: np.ndarray, t: np.ndarray, noise: float = 0.0, seed: int = 0):
    img = synth.render_elements(rig.elements, FAMILY.artwork, R, t, INTR)
    if noise:
        img = synth.add_noise(img, noise, np.random.default_rng(seed))
    return Frame(image=img, t_ns=0, intrinsics=INTR, source="synth", index=0)


def projected_corners(rig: Rig, name: str, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    pts = rig.element(name).corners_mcs()
    proj, _ = cv2.projectPoints(pts, cv2.Rodrigues(R)[0], t, INTR.K, INTR.dist)
    return proj.reshape(4, 2)


def test_nestmarker_both_elements_exact_corners_and_pose(host: PluginHost) -> None:
    rig = default_rig()
    tracker = make_tracker(host)
    R, t = synth.look_at_pose(0.35, 30.0, 40.0, 10.0)
    tk = tracker.track(render(rig, R, t, noise=2.0))
    by_el = {o.element: o for o in tk.observations}
    assert set(by_el) == {"small", "big"}
    for name, o in by_el.items():
        err = np.linalg.norm(o.corners - projected_corners(rig, name, R, t), axis=1)
        assert err.max() < 1.0 and err.mean() < 0.35, (name, err)
        assert o.tracker == "artoolkit" and o.family == "artoolkit"
        assert 0.0 < o.reliability <= 1.0
    assert tk.rig_pose is not None and set(tk.rig_pose.elements) == {"small", "big"}
    assert np.linalg.norm(tk.rig_pose.t - t) < 2e-3
    assert geometry.rotation_error_deg_matrices(tk.rig_pose.R, R) < 1.0


@pytest.mark.parametrize("roll", [0.0, 90.0, 180.0, 270.0])
def test_all_four_orientations_give_upright_corners(host: PluginHost, roll: float) -> None:
    rig = default_rig()
    tracker = make_tracker(host)
    R, t = synth.look_at_pose(0.3, 20.0, 15.0, roll + 7.0)
    tk = tracker.track(render(rig, R, t))
    assert {o.element for o in tk.observations} == {"small", "big"}
    for o in tk.observations:
        truth = projected_corners(rig, o.element, R, t)  # TL, TR, BR, BL of the MCS
        assert np.max(np.linalg.norm(o.corners - truth, axis=1)) < 1.0
        e = rig.element(o.element)
        assert np.linalg.norm(o.t - (R @ e.t + t)) < 3e-3


def test_confidence_cutoff_rejects_wrong_pattern(host: PluginHost, shared_data: Path) -> None:
    kanji = shared_data / "real-markers/artoolkitx_patt/kanji.patt"
    rig = default_rig()
    R, t = synth.look_at_pose(0.3, 25.0, 0.0, 0.0)
    frame = render(rig, R, t, noise=2.0)
    only_kanji = make_tracker(
        host, rig=str(_single_rig(shared_data.parent / "x", kanji)), min_confidence=0.5
    )
    assert only_kanji.track(frame).observations == []
    # the same quads do reach the kanji pattern when the cut-off is disabled: it is the
    # cut-off, not the quad finder, that rejects them
    no_cut = make_tracker(
        host, rig=str(_single_rig(shared_data.parent / "x", kanji)), min_confidence=-1.0
    )
    found = no_cut.detect(frame.image)
    assert found and max(d.confidence for d in found) < 0.5


def _single_rig(_unused: Path, patt: Path, size_m: float = 0.08) -> Path:
    import tempfile

    d = Path(tempfile.mkdtemp(prefix="artk_rig_"))
    path = d / "rig.json"
    el = {
        "name": patt.stem,
        "family": "artoolkit",
        "id": patt.stem,
        "size_m": size_m,
        "params": {"pattern": str(patt)},
    }
    path.write_text(json.dumps({"name": patt.stem, "elements": [el]}))
    return path


def test_hiro_real_photo_matches_nyartoolkit_translation(
    host: PluginHost, shared_data: Path
) -> None:
    """With camera_para4.dat scaled to 320×240 as NyARToolkit does, the pose is where
    NyARToolkit puts it — but the 4 corners miss a square by 3.85 px RMS (the diagnosis
    test below)."""
    base = shared_data / "real-markers"
    image = cv2.imread(str(base / "nyartoolkit_hiro/320x240ABGR.png"), cv2.IMREAD_COLOR)
    raw = np.fromfile(base / "nyartoolkit_hiro/320x240ABGR.raw", np.uint8).reshape(240, 320, 4)
    np.testing.assert_array_equal(raw[:, :, 2::-1], image)  # the .raw is R, G, B, X
    intr = load_camera_param(base / "nyartoolkit_hiro/camera_para4.dat", (320, 240))
    tracker = make_tracker(
        host,
        rig=str(_single_rig(base, base / "nyartoolkit_hiro/patt.hiro")),
        patterns=[str(base / "artoolkitx_patt/kanji.patt")],
    )
    tk = tracker.track(Frame(image=image, t_ns=0, intrinsics=intr, source="hiro", index=0))
    assert [o.marker_id for o in tk.observations] == ["patt"]
    det = tracker.detect(image)[0]
    assert det.confidence > 0.55 and det.second_confidence < 0.3
    t_mm = tk.observations[0].t * 1000.0
    assert np.linalg.norm(t_mm - NYAR_HIRO_T_MM) < 10.0, t_mm
    assert tk.rig_pose is not None
    assert tk.observations[0].reprojection_error > 3.5


def test_hiro_photo_fits_a_square_as_a_crop_of_the_calibrated_frame(
    host: PluginHost, shared_data: Path
) -> None:
    """Why the Hiro photo reprojects at 3.85 px: the 320×240 frame is not the 640×480
    calibration scaled down; as a centred 320×240 window of it (same focal length) the
    corners miss a square by 1.2 px — the rest is the fold across the sheet — and the
    rig pose, refined on the outer edges, fits them to < 1 px with a reliability the
    collection gates (0.5) accept. bench/bench_labels.py --only hiro has the figures."""
    base = shared_data / "real-markers/nyartoolkit_hiro"
    image = cv2.imread(str(base / "320x240ABGR.png"), cv2.IMREAD_COLOR)
    crop = load_camera_param(base / "camera_para4.dat", crop=(320, 240))
    full = load_camera_param(base / "camera_para4.dat")
    np.testing.assert_allclose(crop.K[:2, :2], full.K[:2, :2])  # same focal length
    np.testing.assert_allclose(crop.K[:2, 2], full.K[:2, 2] - [160.0, 120.0])
    tracker = make_tracker(host, rig=str(_single_rig(base, base / "patt.hiro")))
    tk = tracker.track(Frame(image=image, t_ns=0, intrinsics=crop, source="hiro", index=0))
    (obs,) = tk.observations
    assert obs.reprojection_error < 1.5  # the corners (3.85 px with the scaled file)
    rp = tk.rig_pose
    assert rp is not None and rp.reprojection_error < 1.0 and rp.reliability >= 0.5
    assert 250.0 < np.linalg.norm(rp.t) * 1000.0 < 310.0  # 80 mm at ~150 px with f = 536 px
    with pytest.raises(ConfigError, match="crop 700x240 does not fit"):
        load_camera_param(base / "camera_para4.dat", crop=(700, 240))


def test_colour_matching_tells_patterns_mono_cannot() -> None:
    """Two patterns with the same luminance layout but different hues: colour ZNCC picks the
    right one, mono cannot tell them apart."""
    cells = np.zeros((16, 16, 3), np.uint8)
    cells[:, :] = (128, 128, 128)
    a = cells.copy()
    b = cells.copy()
    a[2:8, 2:12] = (200, 60, 60)  # blue-ish block
    b[2:8, 2:12] = (60, 60, 200)  # red-ish block, nearly the same grey mean
    a[10:14, 4:8] = b[10:14, 4:8] = (20, 20, 20)
    pa, pb = Pattern.from_upright("a", a), Pattern.from_upright("b", b)
    marker = np.zeros((400, 400, 3), np.uint8)
    marker[100:300, 100:300] = cv2.resize(a, (200, 200), interpolation=cv2.INTER_NEAREST)
    H = cv2.getPerspectiveTransform(
        np.float32([[0, 0], [400, 0], [400, 400], [0, 400]]),
        np.float32([[210, 120], [520, 150], [500, 460], [190, 420]]),
    )
    img = cv2.warpPerspective(marker, H, (700, 600), borderValue=(230, 230, 230))
    quad = detect_quads(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))[0]
    s = sample_pattern(img, quad.corners, 0.5)
    colour = PatternMatcher([pb, pa], mono=False).match(s)
    mono = PatternMatcher([pb, pa], mono=True).match(s)
    assert colour is not None and mono is not None
    assert colour.name == "a" and colour.confidence > 0.9
    assert colour.confidence - colour.second_confidence > 0.2
    assert abs(mono.confidence - mono.second_confidence) < 0.05


def test_learning_from_a_perspective_view_reproduces_the_pattern() -> None:
    rig = default_rig()
    small = rig.element("small")
    original = load_patt(resolve_pattern("nest_small"))
    solo = Rig(
        "solo", (RigElement("small", "artoolkit", "nest_small", 0.04, params=dict(small.params)),)
    )
    # upright (roll 0), tilted 30°: learning assumes the marker is photographed upright
    R, t = synth.look_at_pose(0.25, 30.0, 90.0, 0.0)
    img = synth.render_elements(solo.elements, FAMILY.artwork, R, t, INTR, background=220)
    img = synth.add_noise(img, 2.0, np.random.default_rng(5))
    learned = learn_pattern(img, "relearned", 0.5)
    assert learned.size == 16
    score = zncc(learned.upright_gray(), original.upright_gray())
    assert score > 0.9, score
    # and the learned pattern's orientations are its quarter turns, like the originals
    np.testing.assert_array_equal(learned.rotations[1], np.rot90(learned.rotations[0], 1, (1, 2)))


def test_learn_cli_from_nestmarker_artwork(tmp_path: Path) -> None:
    """``watchpose artoolkit learn`` on the printed Nestmarker: the largest square gives the
    big pattern, ``--index 1`` the small one; both match the shipped patterns."""
    from edge.cli import main

    rig = default_rig()
    k = 6000.0
    big = FAMILY.artwork(rig.element("big"), k)  # 600 px, white interior
    small = FAMILY.artwork(rig.element("small"), k)  # 240 px
    o = (big.shape[0] - small.shape[0]) // 2
    big[o : o + small.shape[0], o : o + small.shape[0]] = small
    canvas = np.full((800, 800), 235, np.uint8)
    canvas[100:700, 100:700] = big
    img_path = tmp_path / "nest.png"
    cv2.imwrite(str(img_path), canvas)
    for index, name in ((0, "nest_big"), (1, "nest_small")):
        out = tmp_path / f"learned_{index}.patt"
        args = ["artoolkit", "learn", str(img_path), "--out", str(out), "--index", str(index)]
        assert main(args) == 0
        learned = load_patt(out).upright_gray()
        assert zncc(learned, load_patt(resolve_pattern(name)).upright_gray()) > 0.97, name
    out = tmp_path / "x.patt"
    assert main(["artoolkit", "learn", str(tmp_path / "none.png"), "--out", str(out)]) == 2
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((100, 100), 200, np.uint8))
    assert main(["artoolkit", "learn", str(blank), "--out", str(out)]) == 2
    assert main(["artoolkit", "learn", str(img_path), "--out", str(out), "--index", "9"]) == 2
    assert not out.exists()


def test_rig_and_camparam_commands(tmp_path: Path, shared_data: Path) -> None:
    from edge.cli import main

    rig_path = tmp_path / "nest.json"
    assert main(["artoolkit", "rig", "--out", str(rig_path)]) == 0
    loaded = Rig.load(rig_path)
    assert [(e.name, e.marker_id, e.size_m) for e in loaded.elements] == [
        ("big", "nest_big", 0.1),
        ("small", "nest_small", 0.04),
    ]
    cam = shared_data / "real-markers/nyartoolkit_hiro/camera_para4.dat"
    intr_path = tmp_path / "intr.json"
    assert (
        main(["artoolkit", "camparam", str(cam), "--out", str(intr_path), "--size", "320x240"]) == 0
    )
    intr = Intrinsics.load(intr_path)
    np.testing.assert_allclose(intr.K, load_camera_param(cam, (320, 240)).K)
    assert main(["artoolkit", "camparam", str(cam), "--out", str(intr_path), "--size", "big"]) == 2


def test_far_uses_big_near_uses_small(host: PluginHost) -> None:
    rig = default_rig()
    tracker = make_tracker(host)
    far = tracker.track(render(rig, *synth.look_at_pose(3.5, 20.0, 30.0, 0.0), noise=1.5))
    assert [o.element for o in far.observations] == ["big"]  # small: ~8 px, too small
    assert np.linalg.norm(far.rig_pose.t) == pytest.approx(3.5, rel=0.02)
    near = tracker.track(render(rig, *synth.look_at_pose(0.08, 10.0, 30.0, 0.0), noise=1.5))
    assert [o.element for o in near.observations] == ["small"]
    assert near.rig_pose is not None and np.linalg.norm(near.rig_pose.t) == pytest.approx(
        0.08, abs=2e-3
    )


def test_artwork_and_pattern_files() -> None:
    rig = default_rig()
    big, small = rig.element("big"), rig.element("small")
    a = FAMILY.artwork(big, 5000.0)
    assert a.shape == (500, 500) and a.dtype == np.uint8
    assert a[:120, :].max() == 0 and a[130:370, 130:370].min() == 255  # border + white
    s = FAMILY.artwork(small, 5000.0)
    assert s.shape == (200, 200) and s[:45].max() == 0 and s[50:150, 50:150].max() == 255
    files = FAMILY.pattern_files(big)
    assert list(files) == ["nest_big.patt"]
    assert files["nest_big.patt"] == resolve_pattern("nest_big").read_bytes()


def test_builtin_patterns_are_rotationally_asymmetric() -> None:
    for name in ("nest_small", "nest_big"):
        p = load_patt(resolve_pattern(name))
        m = PatternMatcher([p])
        for h in range(4):
            sample = np.moveaxis(p.rotations[h], 0, -1).astype(np.float32)
            match = m.match(sample)
            assert match is not None and match.orientation == h
            others = [zncc(p.rotations[h], p.rotations[k]) for k in range(4) if k != h]
            assert max(others) < 0.8, (name, others)


def test_upright_corners_is_a_roll() -> None:
    c = np.arange(8.0).reshape(4, 2)
    np.testing.assert_array_equal(upright_corners(c, 1), c[[3, 0, 1, 2]])


def test_bad_options_give_one_clear_error(host: PluginHost, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="threshold 'bright'"):
        make_tracker(host, threshold="bright")
    with pytest.raises(ConfigError, match="border_ratio: 1.2"):
        make_tracker(host, border_ratio=1.2)
    with pytest.raises(ConfigError, match="no such file and no built-in pattern"):
        make_tracker(host, patterns=["nonexistent"])
    with pytest.raises(ConfigError, match="unknown key 'tracker.artoolkit.colour'"):
        make_tracker(host, colour=True)
    bad = tmp_path / "bad.patt"
    bad.write_text("1 2 3")
    with pytest.raises(ConfigError, match=r"bad\.patt: holds 3 numbers"):
        make_tracker(host, patterns=[str(bad)])
    tracker = make_tracker(host)
    frame = render(default_rig(), *synth.look_at_pose(0.3, 0.0))
    frame.intrinsics = None
    with pytest.raises(InputError, match="no intrinsics"):
        tracker.track(frame)


def test_blank_and_clutter_frames_give_nothing(host: PluginHost) -> None:
    tracker = make_tracker(host)
    rng = np.random.default_rng(2)
    clutter = np.full((480, 640), 200, np.uint8)
    for i in range(30):  # dark discs, strokes, text and plain squares: not markers
        x, y = (int(v) for v in rng.integers(30, 420, size=2))
        r = int(rng.integers(6, 30))
        if i % 3 == 0:
            cv2.circle(clutter, (x, y), r, int(rng.integers(0, 90)), -1)
        elif i % 3 == 1:
            cv2.putText(clutter, "AR7", (x, y), cv2.FONT_HERSHEY_SIMPLEX, 1.2, 30, 3)
        else:
            cv2.rectangle(clutter, (x, y), (x + 2 * r, y + 2 * r), int(rng.integers(0, 90)), -1)
    for img in (np.full((480, 640), 128, np.uint8), clutter):
        f = Frame(image=img, t_ns=0, intrinsics=INTR.scaled(640, 480), source="s", index=0)
        tk = tracker.track(f)
        assert tk.observations == [] and tk.rig_pose is None


@pytest.mark.slow
def test_artoolkit_nestmarker_tracked_in_sim_frames(tmp_path: Path) -> None:
    """The sim camera prints the ARToolKit Nestmarker (artwork from this family through the
    host) in the pump room; an approach from ~1.2 m to ~0.35 m is tracked in every frame."""
    import tomllib

    scene_mod = pytest.importorskip("plugins.sim.scene")
    camera_mod = pytest.importorskip("plugins.sim.camera")
    rig = default_rig()
    rig_path = tmp_path / "rig.json"
    rig.save(rig_path)
    src = scene_mod.builtin_scenes()["pump-room"]
    data = tomllib.loads(src.read_text())
    first = data["rigs"][0]
    data["rigs"] = [
        {"file": str(rig_path), "position_m": first["position_m"], "mat_size_m": [0.16, 0.16]}
    ]
    scene = scene_mod.Scene.from_dict(data, source="test", base_dir=src.parent)
    waypoints = tmp_path / "approach.json"
    waypoints.write_text(
        json.dumps(
            {
                "frame": "mcs",
                "waypoints": [
                    {"t": 0.0, "position": [0.3, -0.5, 1.0], "look_at": [0, 0, 0]},
                    {"t": 2.0, "position": [0.04, -0.08, 0.3], "look_at": [0, 0, 0]},
                ],
            }
        )
    )
    host = PluginHost(load=["artoolkit", "sim"])
    ctx = PluginContext(host=host, rig=rig)
    cam = camera_mod.SimCamera(
        ctx, trajectory="scripted", path=str(waypoints), frames=6, fps=3.0, seed=3
    )
    cam.scene = scene
    cam.open()
    tracker = make_tracker(host)
    tracker_ctx = ArtoolkitTracker(ctx)  # the session's rig through ctx.rig
    assert tracker_ctx.rig is rig
    frames = 0
    try:
        while (frame := cam.read()) is not None:
            frames += 1
            tk = tracker.track(frame)
            truth = frame.truth["rigs"][rig.name]
            assert tk.rig_pose is not None, frame.index
            assert set(tk.rig_pose.elements) == {"small", "big"}
            dist = float(np.linalg.norm(truth["t"]))
            assert np.linalg.norm(tk.rig_pose.t - truth["t"]) < 0.015 * dist
            assert geometry.rotation_error_deg_matrices(tk.rig_pose.R, truth["R"]) < 1.0
    finally:
        cam.close()
    assert frames == 6


def test_integer_ids_and_session_rig_through_ctx(host: PluginHost) -> None:
    base = default_rig()
    rig = Rig(
        "numbered",
        tuple(
            RigElement(
                e.name,
                e.family,
                7 if e.name == "small" else 8,
                e.size_m,
                parent=e.parent,
                params=dict(e.params),
            )
            for e in base.elements
        ),
    )
    tracker = host.create("tracker", "artoolkit", PluginContext(host=host, rig=rig), {})
    R, t = synth.look_at_pose(0.3, 25.0, 60.0, 30.0)
    tk = tracker.track(render(rig, R, t, noise=2.0))
    assert sorted(o.marker_id for o in tk.observations) == [7, 8]
    assert tk.rig_pose is not None and tk.rig_pose.rig == "numbered"
    assert np.linalg.norm(tk.rig_pose.t - t) < 2e-3


def test_border_ratio_0_6_big_element_learned_from_composite(
    host: PluginHost, tmp_path: Path
) -> None:
    """The issue's variant: a 20 mm border on the 100 mm big marker (pattern ratio 0.6, a
    10 mm white gap round the 40 mm small marker). The big pattern is learned from the
    composited artwork and tracked; the shipped 0.5 pattern is not used."""
    from plugins.artoolkit.patt import save_patt

    base = default_rig()
    big0, small = base.element("big"), base.element("small")
    big = RigElement(
        "big",
        "artoolkit",
        "big60",
        0.100,
        params={"pattern": str(tmp_path / "big60.patt"), "border_ratio": 0.6, "interior": "white"},
    )
    px_per_m = 6000.0
    art = FAMILY.artwork(big, px_per_m)
    assert art[:, :118].max() == 0 and art[125:475, 125:475].min() == 255  # 20 mm of 600 px
    s = FAMILY.artwork(small, px_per_m)
    o = (art.shape[0] - s.shape[0]) // 2
    art[o : o + s.shape[0], o : o + s.shape[0]] = s
    edge_px = art.shape[0] - 0.5
    corners = np.array([[-0.5, -0.5], [edge_px, -0.5], [edge_px, edge_px], [-0.5, edge_px]])
    save_patt(learn_pattern(art, "big60", 0.6, corners=corners), tmp_path / "big60.patt")
    rig = Rig("nest60", (big, small))
    assert big0.params["border_ratio"] == 0.5
    tracker = host.create("tracker", "artoolkit", PluginContext(host=host, rig=rig), {})
    R, t = synth.look_at_pose(1.5, 30.0, 200.0, 40.0)
    tk = tracker.track(render(rig, R, t, noise=2.0))
    assert "big" in {o.element for o in tk.observations}
    assert np.linalg.norm(tk.rig_pose.t - t) < 0.02


def test_shape_check_rejects_a_matching_quad_that_is_no_square(host: PluginHost) -> None:
    """The small marker's artwork warped onto an irregular quad matches its pattern (the
    sampling is a homography) but no pose of a 40 mm square through these intrinsics
    projects onto that quad (shape error ~0.2 of the side)."""
    art = FAMILY.artwork(default_rig().element("small"), 5000.0)  # 200 px
    src = np.float32([[0, 0], [200, 0], [200, 200], [0, 200]])
    dst = np.float32([[300, 200], [750, 300], [600, 420], [380, 500]])
    canvas = cv2.warpPerspective(
        art, cv2.getPerspectiveTransform(src, dst), (1024, 768), borderValue=210
    )
    frame = Frame(image=canvas, t_ns=0, intrinsics=INTR, source="skew", index=0)
    strict = make_tracker(host)
    assert [d.marker_id for d in strict.detect(canvas)] == ["nest_small"]
    assert strict.track(frame).observations == []
    lax = make_tracker(host, max_shape_error=1.0)
    assert [o.marker_id for o in lax.track(frame).observations] == ["nest_small"]


def test_threshold_modes_all_find_the_nestmarker(host: PluginHost) -> None:
    rig = default_rig()
    R, t = synth.look_at_pose(0.4, 30.0, 120.0, 15.0)
    frame = render(rig, R, t, noise=2.0)
    for mode in ("adaptive", "otsu", 100, "100"):
        tk = make_tracker(host, threshold=mode).track(frame)
        assert {o.element for o in tk.observations} == {"small", "big"}, mode
    with pytest.raises(ConfigError, match="grey level must be in 0..255"):
        make_tracker(host, threshold=300)
