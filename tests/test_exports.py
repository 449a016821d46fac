"""Exports (issue 11), each read back by its format's own reader where one exists
(pycolmap, kapture), the Cambridge convention against a hand-computed pose, nerfstudio
against its documented ``transforms.json`` schema, 7-Scenes pose files, split rules."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from edge import geometry
from edge.cli import main
from edge.dataset import Dataset, read_posenet_txt
from edge.postprocess.exports import export
from edge.postprocess.split import split


@pytest.fixture(scope="module")
def raw(pp_raw) -> Dataset:
    return Dataset.open(pp_raw[0])


def centres(ds: Dataset) -> dict[str, np.ndarray]:
    return {Path(r.image).name: r.sample.pose.position for r in ds}


def test_colmap_model_loads_in_pycolmap_with_our_camera_centres(raw, tmp_path):
    pycolmap = pytest.importorskip("pycolmap")
    export(raw, tmp_path / "c", "colmap", "random:0.3")
    rec = pycolmap.Reconstruction(str(tmp_path / "c" / "sparse" / "0"))
    ours = centres(raw)
    assert len(rec.images) == len(raw)
    for image in rec.images.values():
        np.testing.assert_allclose(image.projection_center(), ours[image.name], atol=1e-6)
    cam = next(iter(rec.cameras.values()))
    K = raw.intrinsics.K
    assert cam.model.name == "PINHOLE"
    np.testing.assert_allclose(cam.params, [K[0, 0], K[1, 1], K[0, 2] + 0.5, K[1, 2] + 0.5])
    lines = (tmp_path / "c" / "sparse" / "0" / "images.txt").read_text().splitlines()
    data = [ln for ln in lines if not ln.startswith("#")]
    assert all(data[i + 1] == "" for i in range(0, len(data), 2))  # empty POINTS2D lines


def test_kapture_reads_our_export_back(raw, tmp_path):
    kcsv = pytest.importorskip("kapture.io.csv")
    export(raw, tmp_path / "k", "kapture", "random:0.3:1")
    by_index = {r.index: r for r in raw}
    seen = 0
    for part in ("mapping", "query"):
        kd = kcsv.kapture_from_dir(str(tmp_path / "k" / part))
        for ts, cam in kd.trajectories.key_pairs():
            pose = kd.trajectories[ts, cam]
            np.testing.assert_allclose(
                pose.inverse().t.ravel(), by_index[ts].sample.pose.position, atol=1e-6
            )
            assert (
                tmp_path / "k" / part / "sensors" / "records_data" / kd.records_camera[ts, cam]
            ).is_file()
            seen += 1
    assert seen == len(raw)


def test_cambridge_quaternion_is_world_to_camera_hand_computed(tmp_path):
    """A camera at C = (1, 2, 3) m turned 90° about the world z axis (R_world←cam =
    Rz(90°)): NVM/Cambridge stores R_cam←world = Rz(−90°), quaternion (√½, 0, 0, −√½)."""
    from edge.types import CameraPose, Sample

    raw_root = tmp_path / "one"
    (raw_root / "images").mkdir(parents=True)
    (raw_root / "images" / "000000.png").write_bytes(b"x")
    pose = CameraPose(
        np.array([1.0, 2.0, 3.0]),
        geometry.quat_from_matrix(geometry.rodrigues([0, 0, math.pi / 2])),
    )
    from edge.dataset import encode_record

    rec = encode_record(
        Sample(0, 0, pose),
        index=0,
        image="images/000000.png",
        session_id="s",
        pose_unit="mm",
        nbytes=1,
        crc32=-1,
    )
    (raw_root / "samples.jsonl").write_text(json.dumps(rec) + "\n")
    (raw_root / "manifest.json").write_text(
        json.dumps({"format": "watchpose-dataset/1", "pose_unit": "mm"})
    )
    names, poses = read_posenet_txt(Dataset.open(raw_root).to_cambridge_txt())
    h = math.sqrt(0.5)
    np.testing.assert_allclose(poses[0], [1.0, 2.0, 3.0, h, 0.0, 0.0, -h], atol=1e-12)


def test_cambridge_export_has_train_and_test_in_metres_or_mm(raw, tmp_path):
    assert (
        main(
            [
                "export",
                str(raw.root),
                "--format",
                "cambridge",
                "--out",
                str(tmp_path / "m"),
                "--split",
                "shell:0.5",
            ]
        )
        == 0
    )
    train_names, train = read_posenet_txt(tmp_path / "m" / "dataset_train.txt")
    test_names, test = read_posenet_txt(tmp_path / "m" / "dataset_test.txt")
    assert len(train) + len(test) == len(raw) and len(test) >= 1
    shells = {Path(r.image).name: r.sample.shell_m for r in raw}
    assert all(shells[Path(n).name] == 0.5 for n in test_names)
    assert all((tmp_path / "m" / n).is_file() for n in train_names + test_names)
    export(raw, tmp_path / "mm", "cambridge", "shell:0.5", unit="mm")
    _, train_mm = read_posenet_txt(tmp_path / "mm" / "dataset_train.txt")
    np.testing.assert_allclose(train_mm[:, :3], train[:, :3] * 1000.0, rtol=1e-8)


def test_seven_scenes_pose_files_are_camera_to_world(raw, tmp_path):
    export(raw, tmp_path / "s", "7scenes", "random:0.3")
    index = {
        int(w): (seq, int(k))
        for seq, k, w in (
            ln.split() for ln in (tmp_path / "s" / "index_map.txt").read_text().splitlines()[1:]
        )
    }
    for rec in raw:
        seq, k = index[rec.index]
        T = np.loadtxt(tmp_path / "s" / seq / f"frame-{k:06d}.pose.txt")
        np.testing.assert_allclose(T[:3, 3], rec.sample.pose.position, atol=1e-8)
        np.testing.assert_allclose(T[:3, :3], rec.sample.pose.rotation_world_cam(), atol=1e-8)
        assert (tmp_path / "s" / seq / f"frame-{k:06d}.color.png").is_file()
    assert (tmp_path / "s" / "TrainSplit.txt").read_text() == "sequence1\n"


def test_nerfstudio_transforms_match_the_documented_schema(raw, tmp_path):
    """nerfstudio's data format: camera_model, fl_x, fl_y, cx, cy, w, h (+ k1 k2 p1 p2),
    frames[].file_path and 4×4 transform_matrix (camera→world, OpenGL axes)."""
    export(raw, tmp_path / "n", "nerfstudio", "random:0.3")
    doc = json.loads((tmp_path / "n" / "transforms.json").read_text())
    assert doc["camera_model"] in ("OPENCV", "PINHOLE", "OPENCV_FISHEYE", "EQUIRECTANGULAR")
    for key in ("fl_x", "fl_y", "cx", "cy", "w", "h", "k1", "k2", "p1", "p2"):
        assert isinstance(doc[key], (int, float)), key
    assert isinstance(doc["w"], int) and isinstance(doc["h"], int)
    by_image = {r.image: r for r in raw}
    assert len(doc["frames"]) == len(raw)
    for frame in doc["frames"]:
        T = np.asarray(frame["transform_matrix"])
        assert T.shape == (4, 4) and np.allclose(T[3], [0, 0, 0, 1])
        assert (tmp_path / "n" / frame["file_path"]).is_file()
        rec = by_image[frame["file_path"]]
        np.testing.assert_allclose(T[:3, 3], rec.sample.pose.position, atol=1e-9)
        R_gl = T[:3, :3]
        R_cv = rec.sample.pose.rotation_world_cam()
        # OpenGL camera: y up and z backwards = OpenCV's −y and −z
        np.testing.assert_allclose(R_gl, R_cv @ np.diag([1.0, -1.0, -1.0]), atol=1e-9)
    assert sorted(doc["train_filenames"] + doc["test_filenames"]) == sorted(by_image)


def test_split_rules_keep_augmented_twins_with_their_source(raw, tmp_path):
    from edge.postprocess.engine import postprocess
    from edge.postprocess.pipeline import PostprocessSettings

    out = tmp_path / "pp"
    postprocess(
        raw.root,
        out,
        PostprocessSettings(rotations_deg=(5.0,), zoom_steps=0),
        workers=1,
        progress=False,
    )
    ds = Dataset.open(out)
    for rule in ("random:0.4:2", "time:0.3", "viewpoints:0.4:1", "shell:1"):
        test = split(ds.records, rule)
        by_source: dict[int, set[bool]] = {}
        for rec, t in zip(ds.records, test):
            by_source.setdefault(rec.derived["source_index"], set()).add(t)
        assert all(len(v) == 1 for v in by_source.values()), rule
        assert any(test) and not all(test), rule
    assert not any(split(ds.records, "none"))


@pytest.mark.parametrize(
    "args, message",
    [
        (["--format", "tfrecord"], "--format must be one of"),
        (["--format", "colmap", "--split", "half"], "--split must be one of"),
        (["--format", "colmap", "--unit", "cm"], "--unit must be one of"),
    ],
)
def test_bad_export_input_is_one_line_and_exit_2(raw, tmp_path, capsys, args, message):
    assert main(["export", str(raw.root), "--out", str(tmp_path / "x"), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_export_refuses_a_folder_that_holds_a_dataset(raw, tmp_path, capsys):
    assert main(["export", str(raw.root), "--format", "colmap", "--out", str(raw.root)]) == 2
    assert "already holds a dataset" in capsys.readouterr().err
    assert main(["export", str(tmp_path), "--format", "colmap", "--out", str(tmp_path / "y")]) == 2
    assert "not a WatchPose dataset" in capsys.readouterr().err
