"""The per-object feature map (issue 26) and the ``feature-map`` estimator, end to end on the
simulator: a map built from ~40 collected views (640×480, marker labels) localizes 20
held-out marker-free views from another seed; a tampered or truncated map is refused in
one line; a flat grey frame gets no pose; bad input through the CLI is one line and exit
code 2. Nothing here depends on the machine's speed."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from edge.cli import main
from edge.dataset import Dataset, labelled_samples, read_label_set
from edge.errors import ConfigError, InputError
from edge.geometry import rotation_error_deg
from edge.host.registry import PluginContext, PluginHost
from edge.localization import FeatureParams, build_map, load_map
from edge.types import CameraPose, Frame

SIZE = (640, 480)


def render_heldout(n_per: int, distances: list[float], seed: int, moved: bool = False):
    """Marker-free views of pump-room (the simulator's ``render_clean``) with their true
    ``T_cam←MCS`` as :class:`CameraPose`: ``(intrinsics, [(image, pose)])``. ``moved``:
    after each view, the same camera turned by 0.3° and moved by 3 mm (the next frame of
    a slow hand)."""
    from bench.simdata import MarkerViews, marker_views
    from edge.geometry import rodrigues
    from plugins.sim.camera import SimCamera
    from plugins.sim.scene import Scene, load_rig

    host = PluginHost()
    sc = Scene.load("pump-room").with_primary_rig(load_rig("aruco"))
    views = [(R, p) for R, p, _ in marker_views(sc.layout(), distances, n_per, seed)]
    if moved:
        turn = rodrigues(np.radians([0.0, 0.3, 0.0]))
        views = [v for R, p in views for v in ((R, p), (R @ turn, p + [0.003, 0, 0]))]
    cam = SimCamera.with_scene(
        PluginContext(host=host), sc, MarkerViews(views),
        width=SIZE[0], height=SIZE[1], render_clean=True, auto_exposure=False, seed=seed,
    )  # fmt: skip
    intr = cam.open()
    out = []
    try:
        while (f := cam.read()) is not None:
            rp = next(iter(f.truth["rigs"].values()))
            pose = CameraPose.from_cam_marker(np.asarray(rp["R"]), np.asarray(rp["t"]))
            out.append((f.truth["clean_image"], pose))
    finally:
        cam.close()
    return intr, out


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> dict:
    from bench.simdata import make_dataset

    root = tmp_path_factory.mktemp("fmap")
    n = make_dataset(root / "ds", [0.8, 1.0], 22, seed=3, truth_dir=root / "truth")
    assert 30 <= n <= 60
    journal = (root / "ds" / "samples.jsonl").read_bytes()
    report = build_map(
        root / "ds", root / "map", feature=FeatureParams(max_features=2500), max_nfev=40
    )
    return {"root": root, "ds": root / "ds", "map": root / "map", "report": report,
            "journal": journal, "n": n}  # fmt: skip


def estimator(map_dir: Path, **options):
    host = PluginHost()
    return host.create(
        "estimator", "feature-map", PluginContext(host=host), {"map": str(map_dir), **options}
    )


def test_heldout_views_localize_to_millimetres(built) -> None:
    intr, views = render_heldout(10, [0.8, 1.0], seed=99)
    assert len(views) == 20
    est = estimator(built["map"])
    pos, rot, confident = [], [], 0
    for i, (image, truth) in enumerate(views):
        est.reset()  # unrelated still images: no tracking between them
        e = est.locate(Frame(image, 0, intr, "sim", i))
        if not e.confident:
            continue
        assert e.source == "map" and e.inliers >= 20
        confident += 1
        pos.append(1000 * np.linalg.norm(e.pose.position - truth.position))
        rot.append(rotation_error_deg(e.pose.quaternion, truth.quaternion))
    # measured: 11 of 20 confident, mean 4.2 mm, worst 8.8 mm (the others have no mapping
    # view near enough, or too few inliers to be sure; one, a flat patch 74 mm off, passed
    # while the σ gate was scaled by 1280/width)
    assert confident >= 10, f"only {confident}/20 confident"
    assert np.mean(pos) <= 10.0 and np.mean(rot) <= 1.0, (np.mean(pos), np.mean(rot))
    assert max(pos) <= 50.0 and max(rot) <= 5.0  # no confident pose is far off


def test_tracking_follows_a_moving_camera(built) -> None:
    """Consecutive frames of a slow move: the first is matched, the next are tracked."""
    intr, views = render_heldout(3, [0.9], seed=5, moved=True)
    est = estimator(built["map"])
    tracked = 0
    for k in range(0, len(views), 2):
        est.reset()
        first = est.locate(Frame(views[k][0], 0, intr, "sim", 0))
        if not first.confident:
            continue
        second = est.locate(Frame(views[k + 1][0], 0, intr, "sim", 1))
        assert second.source == "track" and second.confident
        truth = views[k + 1][1]
        assert 1000 * np.linalg.norm(second.pose.position - truth.position) < 20.0
        tracked += 1
    assert tracked >= 1


def test_flat_grey_frame_gets_no_pose(built) -> None:
    est = estimator(built["map"])
    intr = load_map(built["map"]).view_intrinsics(0)
    e = est.locate(Frame(np.full((SIZE[1], SIZE[0], 3), 128, np.uint8), 0, intr, "t", 0))
    assert e.source == "none" and e.pose is None and not e.confident
    oid = est.select_for_rig(None)
    grey = est.estimate(Frame(np.full((480, 640), 128, np.uint8), 0, intr, "t", 1), oid)
    assert grey.source == "none" and grey.pose is None and not grey.confident


def test_map_folder_format_and_colmap_text(built) -> None:
    fmap = load_map(built["map"])
    man = json.loads((built["map"] / "featuremap.json").read_text())
    assert man["format"] == "watchpose-feature-map/1" and man["object_id"] == "pump-room"
    assert man["frame"] == "mcs" and man["feature"]["kind"] == "orb"
    assert man["counts"]["points"] == fmap.n_points > 1000
    assert set(man["files"]) == {"map.npz", "cameras.txt", "images.txt", "points3D.txt"}
    assert fmap.points.dtype == np.float64 and fmap.view_R_cw.shape == (fmap.n_views, 3, 3)
    lines = [
        ln
        for ln in (built["map"] / "images.txt").read_text().splitlines()
        if not ln.startswith("#")
    ]
    assert len(lines) == 2 * fmap.n_views
    img_id, qw, qx, qy, qz, tx, ty, tz = (float(v) for v in lines[0].split()[:8])
    from edge.geometry import matrix_from_quat

    assert np.allclose(matrix_from_quat(np.array([qw, qx, qy, qz])), fmap.view_R_cw[0], atol=1e-9)
    assert np.allclose([tx, ty, tz], fmap.view_t_cw[0], atol=1e-9)
    pts = [
        ln
        for ln in (built["map"] / "points3D.txt").read_text().splitlines()
        if not ln.startswith("#")
    ]
    assert len(pts) == fmap.n_points
    assert built["report"].bytes < 50e6


def test_refined_labels_kept_beside_the_marker_labels(built) -> None:
    ds = Dataset.open(built["ds"])
    assert (built["ds"] / "samples.jsonl").read_bytes() == built["journal"]  # never over it
    refined = read_label_set(ds, "refined")
    assert len(refined) == built["report"].views == len(ds)
    meta = ds.manifest["label_sets"]["refined"]
    assert meta["file"] == "labels/refined.jsonl" and meta["pose_unit"] == ds.pose_unit
    samples = labelled_samples(ds, "refined")
    assert len(samples) == len(ds)
    shift = [np.linalg.norm(s.pose.position - r.sample.pose.position) for s, r in zip(samples, ds)]
    assert 0 < np.median(shift) < 0.01  # moved, by millimetres
    line = json.loads((built["ds"] / "labels" / "refined.jsonl").read_text().splitlines()[0])
    assert set(line) == {"index", "pose", "rotation_std_deg", "position_std"}


def test_a_tampered_map_is_refused(built, tmp_path: Path) -> None:
    bad = tmp_path / "bad"
    shutil.copytree(built["map"], bad)
    data = bytearray((bad / "map.npz").read_bytes())
    data[len(data) // 2] ^= 0xFF
    (bad / "map.npz").write_bytes(bytes(data))
    with pytest.raises(InputError, match=r"map\.npz: SHA-256 differs"):
        load_map(bad)
    (bad / "map.npz").write_bytes(bytes(data[: len(data) // 2]))
    with pytest.raises(InputError, match="truncated"):
        load_map(bad)
    (bad / "map.npz").unlink()
    (bad / "map.npz").symlink_to(built["map"] / "map.npz")
    with pytest.raises(InputError, match="symlink"):
        load_map(bad)
    with pytest.raises(ConfigError, match="symlink"):
        estimator(bad)


def _one_line_exit_2(capsys, argv: list[str], expect: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expect in err[0], err


def test_bad_input_is_one_line_and_exit_2(built, tmp_path: Path, capsys) -> None:
    from tests.conftest import write_tiny_dataset

    _one_line_exit_2(capsys, ["map", str(tmp_path / "nope"), "--out", str(tmp_path / "m")],
                     "no such dataset folder")  # fmt: skip
    tiny = tmp_path / "tiny"
    write_tiny_dataset(tiny, 3)
    man = json.loads((tiny / "manifest.json").read_text())
    man.pop("intrinsics")
    (tiny / "manifest.json").write_text(json.dumps(man))
    capsys.readouterr()  # the dataset sink's own log lines
    _one_line_exit_2(capsys, ["map", str(tiny), "--out", str(tmp_path / "m")], "no intrinsics")
    other = tmp_path / "other"
    shutil.copytree(built["map"], other)
    man = json.loads((other / "featuremap.json").read_text())
    (other / "featuremap.json").write_text(json.dumps({**man, "object_id": "pump-42"}))
    _one_line_exit_2(capsys, ["map", str(built["ds"]), "--out", str(other)],
                     "holds the map of object 'pump-42'")  # fmt: skip
    # a truncated map and a map of another object, through the localize command
    cut = tmp_path / "cut"
    shutil.copytree(built["map"], cut)
    raw = (cut / "map.npz").read_bytes()
    (cut / "map.npz").write_bytes(raw[:1000])
    loc = ["localize", "--camera", "sim", "--max-frames", "1", "--estimator", "feature-map",
           "--out", str(tmp_path / "loc")]  # fmt: skip
    _one_line_exit_2(capsys, [*loc, "--set", f"estimator.feature-map.map={cut}"], "truncated")
    _one_line_exit_2(
        capsys,
        [
            *loc,
            "--set",
            f"estimator.feature-map.map={built['map']}",
            "--set",
            "estimator.feature-map.object_id=pump-42",
        ],
        "is of object 'pump-room', not 'pump-42'",
    )


def test_labels_option_in_check_and_export(built, tmp_path: Path, capsys) -> None:
    ds = str(built["ds"])
    assert main(["dataset", "check", ds, "--labels", "refined"]) == 0
    out = tmp_path / "exp"
    assert (
        main(["export", ds, "--format", "cambridge", "--out", str(out), "--labels", "refined"]) == 0
    )
    copy = tmp_path / "copy"
    shutil.copytree(built["ds"], copy)
    with (copy / "labels" / "refined.jsonl").open("ab") as fh:
        fh.write(b'{"index": 0}\n')
    capsys.readouterr()
    assert main(["dataset", "check", str(copy)]) == 1
    assert "label set 'refined'" in capsys.readouterr().err
    (copy / "labels" / "refined.jsonl").unlink()
    _one_line_exit_2(capsys, ["export", str(copy), "--format", "cambridge", "--out",
                              str(tmp_path / "e2"), "--labels", "refined"], "refined")  # fmt: skip


def test_colmap_opens_the_map(built) -> None:
    """Cross-check where pycolmap installs (x86; never needed at run time)."""
    pycolmap = pytest.importorskip("pycolmap")
    fmap = load_map(built["map"])
    rec = pycolmap.Reconstruction(str(built["map"]))
    assert rec.num_images() == fmap.n_views and rec.num_points3D() == fmap.n_points
    pose = rec.images[1].cam_from_world()
    assert np.allclose(pose.rotation.matrix(), fmap.view_R_cw[0], atol=1e-9)
    assert np.allclose(pose.translation, fmap.view_t_cw[0], atol=1e-9)
    # COLMAP's own reprojection of our points through our cameras (its pixel convention)
    assert rec.compute_mean_reprojection_error() < 1.5


def test_eval_scores_the_map_and_says_how_many_views_it_localized(built, capsys) -> None:
    """``watchpose eval MAP DATASET --estimator feature-map``: every view relocalized on
    its own (no tracking across the independent views), the share localized and confident
    said first, the confident poses' errors beside the table."""
    rc = main(["eval", str(built["map"]), str(built["ds"]), "--estimator", "feature-map"])
    out = capsys.readouterr().out
    assert rc == 0
    head = next(ln for ln in out.splitlines() if ln.startswith("feature-map: a pose for "))
    localized, views = (
        int(x) for x in head.split("a pose for ")[1].split(" views")[0].split(" of ")
    )
    assert views == built["n"] and localized >= 0.9 * views
    line = next(ln for ln in out.splitlines() if ln.strip().startswith("confident poses: mean"))
    assert float(line.split("mean ")[1].split(" mm")[0]) < 10.0  # its own mapping views


def test_a_full_disk_while_mapping_is_one_line_and_the_earlier_map_stays(
    built, tmp_path, monkeypatch, capfd
) -> None:
    """ENOSPC on the map's arrays (through ``edge.files``' one write seam): exit 1, one
    line with the space needed, no temporaries, and the map already in ``--out`` whole."""
    from test_write_failures import fails_one_line, full_disk, no_temporaries, snapshot

    out = tmp_path / "maps" / "m"
    shutil.copytree(built["map"], out)
    before = snapshot(out)
    full_disk(monkeypatch, match=lambda name: name.endswith("map.npz"))
    fails_one_line(["map", str(built["ds"]), "--out", str(out), "--features", "600",
                    "--no-refined-labels", "--no-progress"], capfd)  # fmt: skip
    assert snapshot(out) == before
    no_temporaries(tmp_path / "maps")
    load_map(out)  # still verifies


def test_a_large_map_is_searched_by_a_seeded_lsh_index() -> None:
    """Above ``EXACT_MAX_POINTS`` the relocalization's index is LSH (approximate): it still
    finds a stored descriptor again, and it is the same index in every run (seeded), so
    every pose is reproducible."""
    import cv2

    from plugins.feature_map.localizer import EXACT_MAX_POINTS, point_index

    rng = np.random.default_rng(7)
    desc = rng.integers(0, 256, (EXACT_MAX_POINTS + 4000, 32), dtype=np.uint8)
    query = desc[::97].copy()
    query[:, 0] ^= 1  # one bit off: a near, not an identical, descriptor

    def answers(index: cv2.DescriptorMatcher) -> list[int]:
        return [m[0].trainIdx if m else -1 for m in index.knnMatch(query, k=2)]

    first = point_index(desc, binary=True)
    assert isinstance(first, cv2.FlannBasedMatcher)
    found = answers(first)
    assert np.mean(np.array(found) == np.arange(0, len(desc), 97)) >= 0.9
    cv2.setRNGSeed(12345)  # whatever OpenCV's RNG did in between
    assert answers(point_index(desc, binary=True)) == found
    small = point_index(desc[:1000], binary=True)
    assert isinstance(small, cv2.BFMatcher)  # a small map: every descriptor compared


def test_a_pose_held_by_one_half_of_its_inliers_is_found_out() -> None:
    """``halves_disagreement_m``: a pose all inliers agree with stays put when refined on
    any half of them; when the points of one image half are off (a patch of the map 2 cm
    wrong), the halves pull the pose apart by centimetres."""
    import cv2

    from edge.types import Intrinsics
    from plugins.feature_map.localizer import Solution

    intr = Intrinsics.from_fov(1280, 720, 65.0)
    rng = np.random.default_rng(3)
    X = np.c_[rng.uniform(-0.4, 0.4, (300, 2)), rng.uniform(-0.1, 0.1, 300)]
    rvec, tvec = np.array([0.1, -0.2, 0.05]), np.array([0.02, -0.01, 1.2])
    xy, _ = cv2.projectPoints(X, rvec, tvec, intr.K, intr.dist)
    xy = xy.reshape(-1, 2) + rng.normal(0, 0.5, (300, 2))
    ids = np.arange(300)
    right = Solution(rvec, tvec, xy, ids, 0.5, 300)
    assert right.halves_disagreement_m(X, intr) < 0.003
    wrong_map = X.copy()
    wrong_map[xy[:, 0] > np.median(xy[:, 0])] += [0.02, 0.0, 0.02]
    rv, tv = cv2.solvePnPRefineLM(
        wrong_map.reshape(-1, 1, 3), xy.reshape(-1, 1, 2), intr.K, intr.dist,
        rvec.copy().reshape(3, 1), tvec.copy().reshape(3, 1),
    )  # fmt: skip
    biased = Solution(rv.reshape(3), tv.reshape(3), xy, ids, 0.5, 300)
    assert biased.halves_disagreement_m(wrong_map, intr) > 0.015


def test_the_bundle_adjustments_analytic_jacobian_equals_finite_differences() -> None:
    """``featuremap.bundle.jacobian`` against scipy's central differences of the same
    residuals (reprojection whitened by f/σ, rotation and translation priors), on random
    views, points and rotations up to ~2 rad."""
    from scipy.optimize._numdiff import approx_derivative
    from scipy.spatial.transform import Rotation

    from edge.localization.featuremap import bundle

    rng = np.random.default_rng(0)
    n_v, n_p = 4, 30
    rv = rng.normal(0, 0.8, (n_v, 3))
    tv = rng.normal(0, 0.1, (n_v, 3)) + [0, 0, 2]
    X = rng.normal(0, 0.3, (n_p, 3))
    obs_view, obs_point = np.repeat(np.arange(n_v), n_p), np.tile(np.arange(n_p), n_v)
    scale = 800.0 / rng.uniform(0.7, 2.0, len(obs_view))
    prior_rv, prior_t = rv + rng.normal(0, 0.01, rv.shape), tv + 0.001
    w_rot, w_t = np.full(n_v, 500.0), np.full(n_v, 500.0)
    prior_rot = Rotation.from_rotvec(prior_rv)

    def residuals(p: np.ndarray) -> np.ndarray:
        cams = p[: 6 * n_v].reshape(n_v, 6)
        proj, _ = bundle.project(
            cams[:, :3], cams[:, 3:], p[6 * n_v :].reshape(-1, 3)[obs_point], obs_view
        )
        r_rot = (Rotation.from_rotvec(cams[:, :3]) * prior_rot.inv()).as_rotvec() * w_rot[:, None]
        r_t = (cams[:, 3:] - prior_t) * w_t[:, None]
        return np.concatenate([(proj * scale[:, None]).ravel(), np.c_[r_rot, r_t].ravel()])

    p = np.concatenate([np.hstack([rv, tv]).ravel(), X.ravel()])
    pattern = bundle._sparsity_fast(n_v, n_p, obs_view, obs_point)
    analytic = bundle.jacobian(p, n_v, obs_view, obs_point, scale, prior_rv, w_rot, w_t, pattern)
    numeric = approx_derivative(residuals, p, method="3-point")
    assert np.abs(analytic.toarray() - numeric).max() <= 1e-7 * np.abs(numeric).max()
