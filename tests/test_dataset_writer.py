"""The dataset sink (plugins.dataset via PluginHost) and the reader (edge.dataset.format)."""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

import edge
from edge import geometry
from edge.dataset.format import (
    FORMAT,
    IMAGES_DIR,
    JOURNAL_NAME,
    MANIFEST_NAME,
    TEMP_PREFIX,
    Dataset,
    read_journal,
    read_posenet_txt,
)
from edge.errors import ConfigError, InputError
from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost
from edge.host.session_info import SessionInfo, SessionSummary
from edge.rig import nestmarker
from edge.types import CameraPose, Frame, Intrinsics, Sample

W, H = 160, 120


@pytest.fixture(scope="module")
def host() -> PluginHost:
    return PluginHost(load=["dataset"])


def make_sink(host: PluginHost, out: Path, **options):
    ctx = PluginContext(host=host, out_dir=out)
    return host.create("sink", "dataset", ctx, {"min_free_mb": 0.0, "warn_free_mb": 0.0, **options})


def make_info(
    out: Path,
    *,
    session: str = "s1",
    resume: bool = False,
    intrinsics: Intrinsics | None = None,
    rig=None,
    config: dict | None = None,
) -> SessionInfo:
    return SessionInfo(
        session_id=session,
        started_unix_s=time.time(),
        camera="sim",
        tracker="aruco",
        sinks=["dataset"],
        intrinsics=intrinsics or Intrinsics.from_fov(W, H, 60.0),
        rig=rig or nestmarker("aruco:DICT_4X4_50", "aruco:DICT_4X4_50", 7),
        out_dir=out,
        config=config if config is not None else {"collect": {"rho": 0.5, "lambda_": [0.2]}},
        resume=resume,
    )


def make_sample(i: int, rng: np.random.Generator) -> tuple[Sample, Frame]:
    """A random camera pose ~1 m from the marker and a smooth, textured BGR image."""
    rvec = rng.normal(size=3)
    R = geometry.rodrigues(rvec)
    t = rng.normal(size=3) * 0.2 + np.array([0.0, 0.0, 1.0])
    pose = CameraPose.from_cam_marker(R, t)
    shell = 1.0
    viewpoint = pose.position / np.linalg.norm(pose.position)
    yy, xx = np.mgrid[0:H, 0:W]
    base = (np.sin(xx / (5.0 + i)) * 60 + np.cos(yy / 7.0) * 60 + 128).astype(np.uint8)
    image = np.dstack([base, np.roll(base, i, axis=1), 255 - base])
    sample = Sample(
        frame_index=10 * i + 3,
        t_ns=1_000_000_000 + 33_333_333 * i,
        pose=pose,
        pose_frame="mcs",
        shell_m=shell,
        viewpoint=viewpoint,
        tracker="aruco",
        elements=("big", "small") if i % 2 else ("big",),
        reprojection_error=0.1 + 0.01 * i,
        reliability=0.9,
        blur=0.3 + 0.001 * i,
        motion={"angular_rate_rad_s": 0.05 * i, "blur_px": 0.4},
    )
    frame = Frame(image=image, t_ns=sample.t_ns, intrinsics=None, source="sim", index=i)
    return sample, frame


def write_session(host, out, n, *, seed=0, info=None, **options):
    rng = np.random.default_rng(seed)
    sink = make_sink(host, out, **options)
    sink.open(info or make_info(out))
    written = []
    for i in range(n):
        sample, frame = make_sample(i, rng)
        alerts = sink.on_sample(sample, frame)
        assert alerts == []
        written.append((sample, frame))
    sink.close(SessionSummary(session_id="s1", end_reason="max frames reached"))
    return written


def test_roundtrip_png_every_field(host, tmp_path):
    out = tmp_path / "ds"
    config = {"collect": {"rho": 0.5, "shells_m": [0.5, 1.0, 2.0]}, "session": {"camera": "sim"}}
    info = make_info(out, config=config)
    written = write_session(host, out, 6, info=info)

    ds = Dataset.open(out)
    assert ds.report.clean, ds.report.lines()
    assert len(ds) == 6
    assert [r.index for r in ds] == list(range(6))
    for (sample, frame), rec, got in zip(written, ds, ds.samples()):
        assert sample.index == rec.index  # the writer assigns the index
        np.testing.assert_allclose(got.pose.position, sample.pose.position, atol=1e-12)
        np.testing.assert_allclose(got.pose.quaternion, sample.pose.quaternion, atol=1e-12)
        assert got.pose.quaternion[0] >= 0
        assert got.frame_index == sample.frame_index and got.t_ns == sample.t_ns
        assert got.shell_m == sample.shell_m and got.pose_frame == "mcs"
        np.testing.assert_allclose(got.viewpoint, sample.viewpoint, atol=1e-12)
        assert got.tracker == "aruco" and got.elements == sample.elements
        assert got.reprojection_error == pytest.approx(sample.reprojection_error)
        assert got.reliability == pytest.approx(0.9)
        assert got.blur == pytest.approx(sample.blur)
        assert got.motion == pytest.approx(sample.motion)
        assert rec.image.endswith(".png") and rec.session_id == "s1"
        np.testing.assert_array_equal(ds.load_image(rec.index), frame.image)  # lossless

    mm = ds.poses()
    assert mm.shape == (6, 7)
    np.testing.assert_allclose(mm[:, :3], [s.pose.position * 1000 for s, _ in written])
    np.testing.assert_allclose(ds.poses("m")[:, :3], mm[:, :3] / 1000)

    manifest = json.loads((out / MANIFEST_NAME).read_text())
    assert manifest["format"] == FORMAT and manifest["pose_unit"] == "mm"
    assert "camera-to-world" in manifest["pose_convention"]["orientation"]
    assert manifest["pose_convention"]["vector"] == ["x", "y", "z", "qw", "qx", "qy", "qz"]
    assert manifest["software"]["version"] == edge.__version__
    assert manifest["gates"] == config["collect"]
    assert manifest["rig"] == info.rig.to_dict()
    assert ds.rig.to_dict() == info.rig.to_dict()
    np.testing.assert_allclose(ds.intrinsics.K, info.intrinsics.K)
    assert ds.intrinsics.size == (W, H)
    (session,) = ds.sessions
    assert session["session_id"] == "s1" and session["samples"] == 6
    assert session["end_reason"] == "max frames reached" and session["ended_unix_s"] is not None
    assert session["software_version"] == edge.__version__
    # the journal is one compact JSON line per sample, units declared in the manifest
    lines = (out / JOURNAL_NAME).read_text().splitlines()
    assert len(lines) == 6 and json.loads(lines[0])["pose"][0] == pytest.approx(mm[0, 0])
    assert "reprojection_error_px" in manifest["units"]


def test_jpeg_and_metre_units(host, tmp_path):
    out = tmp_path / "ds"
    written = write_session(host, out, 3, image_format="jpeg", jpeg_quality=95, pose_unit="m")
    ds = Dataset.open(out)
    assert ds.pose_unit == "m" and ds.manifest["image"]["jpeg_quality"] == 95
    raw = json.loads((out / JOURNAL_NAME).read_text().splitlines()[1])
    np.testing.assert_allclose(raw["pose"][:3], written[1][0].pose.position)  # metres on disk
    np.testing.assert_allclose(ds.poses("mm")[1, :3], written[1][0].pose.position * 1000)
    for rec, (_, frame) in zip(ds, written):
        assert rec.image.endswith(".jpg")
        img = ds.load_image(rec.index)
        assert img.shape == frame.image.shape
        mse = np.mean((img.astype(float) - frame.image.astype(float)) ** 2)
        assert 10 * np.log10(255.0**2 / mse) > 35.0  # high-quality JPEG, not lossless


def test_nan_fields_become_null_and_back(host, tmp_path):
    out = tmp_path / "ds"
    sink = make_sink(host, out)
    sink.open(make_info(out))
    sample, frame = make_sample(0, np.random.default_rng(1))
    sample.reprojection_error = float("nan")
    sample.blur = None
    sample.shell_m = None
    sample.viewpoint = None
    sample.motion = {"speed_m_s": float("inf")}
    sink.on_sample(sample, frame)
    sink.close(SessionSummary("s1"))
    line = (out / JOURNAL_NAME).read_text()
    assert "NaN" not in line and "Infinity" not in line
    (got,) = Dataset.open(out).samples()
    assert np.isnan(got.reprojection_error) and got.blur is None and got.shell_m is None
    assert got.viewpoint is None and np.isnan(got.motion["speed_m_s"])


def test_resume_continues_indices_and_records_sessions(host, tmp_path):
    out = tmp_path / "ds"
    first = write_session(host, out, 3, seed=1)
    rng = np.random.default_rng(2)
    sink = make_sink(host, out)
    sink.open(make_info(out, session="s2", resume=True))
    assert sink.next_index == 3
    second = []
    for i in range(2):
        sample, frame = make_sample(i, rng)
        sink.on_sample(sample, frame)
        second.append(sample)
    assert [s.index for s in second] == [3, 4]
    sink.close(SessionSummary("s2", end_reason="stopped"))

    ds = Dataset.open(out)
    assert ds.report.clean, ds.report.lines()
    assert [r.index for r in ds] == [0, 1, 2, 3, 4]
    assert [r.session_id for r in ds] == ["s1"] * 3 + ["s2"] * 2
    assert [s["session_id"] for s in ds.sessions] == ["s1", "s2"]
    assert ds.sessions[1]["resumed"] is True and ds.sessions[1]["first_index"] == 3
    assert ds.sessions[1]["samples"] == 2
    # what the collection processor needs to re-seed its balls: metres, shell, viewpoint
    seeds = ds.samples()
    expected = [s for s, _ in first] + second
    for got, want in zip(seeds, expected):
        np.testing.assert_allclose(got.pose.position, want.pose.position, atol=1e-12)
        assert got.shell_m == want.shell_m
        np.testing.assert_allclose(got.viewpoint, want.viewpoint, atol=1e-12)


def test_resume_with_incompatible_settings_is_one_clear_error(host, tmp_path):
    out = tmp_path / "ds"
    write_session(host, out, 2)
    other_size = Intrinsics.from_fov(2 * W, 2 * H, 60.0)
    with pytest.raises(ConfigError, match=r"different camera intrinsics \(image size 160x120"):
        make_sink(host, out).open(make_info(out, resume=True, intrinsics=other_size))
    other_rig = nestmarker("aruco:DICT_4X4_50", "aruco:DICT_4X4_50", 9)
    with pytest.raises(ConfigError, match="different marker rig"):
        make_sink(host, out).open(make_info(out, resume=True, rig=other_rig))
    with pytest.raises(ConfigError, match="different pose unit"):
        make_sink(host, out, pose_unit="m").open(make_info(out, resume=True))
    # nothing was changed by the refused attempts
    ds = Dataset.open(out)
    assert len(ds) == 2 and len(ds.sessions) == 1


def test_existing_dataset_needs_resume_and_resume_needs_dataset(host, tmp_path):
    out = tmp_path / "ds"
    write_session(host, out, 1)
    with pytest.raises(ConfigError, match="already holds a dataset .1 samples.; use --resume"):
        make_sink(host, out).open(make_info(out))
    before = sorted(p.name for p in out.rglob("*"))
    empty = tmp_path / "empty"
    with pytest.raises(ConfigError, match="--resume: .* holds no dataset"):
        make_sink(host, empty).open(make_info(empty, resume=True))
    # the refusals leave nothing behind: no folder, no images/ (issue 9), no new file
    assert not empty.exists()
    assert sorted(p.name for p in out.rglob("*")) == before
    a_file = tmp_path / "a-file"
    a_file.write_text("x")
    with pytest.raises(ConfigError, match="is a file, not a folder"):
        make_sink(host, a_file).open(make_info(a_file))


def test_a_dataset_without_samples_is_started_anew(host, tmp_path):
    """Issue 9: a session that kept nothing (or was killed before its first sample)
    leaves a dataset without samples; the next session (no --resume) starts it anew."""
    out = tmp_path / "ds"
    write_session(host, out, 0)
    (out / JOURNAL_NAME).write_bytes(b'{"index": 0, "ima')  # a torn line, no sample
    written = write_session(host, out, 2, info=make_info(out, session="s2"))
    ds = Dataset.open(out)
    assert [r.index for r in ds] == [0, 1] and len(written) == 2
    assert [s["session_id"] for s in ds.sessions] == ["s2"]
    assert not ds.report.torn_tail


def test_second_writer_on_same_folder_is_refused(host, tmp_path):
    out = tmp_path / "ds"
    first = make_sink(host, out)
    first.open(make_info(out))
    for resume in (True, False):  # the lock is named first, whatever the folder holds
        with pytest.raises(ConfigError, match="being written by another session"):
            make_sink(host, out).open(make_info(out, session="s2", resume=resume))
    first.close(SessionSummary("s1"))
    second = make_sink(host, out)  # the lock is released at close
    second.open(make_info(out, session="s2", resume=True))
    second.close(SessionSummary("s2"))


def test_bad_options_are_config_errors(host, tmp_path):
    ctx = PluginContext(host=host, out_dir=tmp_path)
    with pytest.raises(ConfigError, match="sink.dataset.image_format"):
        host.create("sink", "dataset", ctx, {"image_format": "tiff"})
    with pytest.raises(ConfigError, match="jpeg_quality must be 1..100"):
        host.create("sink", "dataset", ctx, {"jpeg_quality": 0})
    with pytest.raises(ConfigError, match="unknown key 'sink.dataset.quality'"):
        host.create("sink", "dataset", ctx, {"quality": 90})
    sink = host.create("sink", "dataset", PluginContext(host=host), {})
    info = make_info(tmp_path)
    info.out_dir = None
    with pytest.raises(ConfigError, match="needs an output folder"):
        sink.open(info)


def test_truncated_image_is_one_clear_error_rest_loads(host, tmp_path):
    out = tmp_path / "ds"
    written = write_session(host, out, 4)
    victim = out / IMAGES_DIR / "000002.png"
    victim.write_bytes(victim.read_bytes()[:200])
    ds = Dataset.open(out)
    assert len(ds) == 4 and ds.report.size_mismatch == ["images/000002.png"]
    with pytest.raises(InputError, match=r"000002\.png.*sample 2"):
        ds.load_image(2)
    with pytest.raises(InputError, match=r"000002\.png.*does not decode"):
        ds.load_image(2, verify=False)  # the decoder itself also refuses it
    for i in (0, 1, 3):
        np.testing.assert_array_equal(ds.load_image(i), written[i][1].image)


def test_missing_image_is_left_out_and_reported(host, tmp_path):
    out = tmp_path / "ds"
    write_session(host, out, 3)
    (out / IMAGES_DIR / "000001.png").unlink()
    ds = Dataset.open(out)
    assert [r.index for r in ds] == [0, 2] and ds.report.missing == ["images/000001.png"]


def test_torn_line_orphan_and_temp_file_tolerated_then_repaired(host, tmp_path, caplog):
    out = tmp_path / "ds"
    written = write_session(host, out, 3)
    journal = out / JOURNAL_NAME
    good = journal.read_bytes()
    # what a kill in the middle of the next sample could leave behind
    journal.write_bytes(good + b'{"index":3,"image":"images/000003.png","pose":[1,2')
    cv2.imwrite(str(out / IMAGES_DIR / "000003.png"), written[0][1].image)
    (out / IMAGES_DIR / f"{TEMP_PREFIX}000004.png").write_bytes(b"\x89PNG half")
    with caplog.at_level(logging.WARNING, logger="watchpose.dataset"):
        ds = Dataset.open(out)
    assert len(ds) == 3
    assert ds.report.torn_tail and ds.report.orphans == ["images/000003.png"]
    assert ds.report.temp_files == [f"images/{TEMP_PREFIX}000004.png"]
    assert "torn last line" in caplog.text and "orphan" in caplog.text

    # a resumed writer cuts the torn tail, removes temp files, reuses the orphan's index
    rng = np.random.default_rng(5)
    sink = make_sink(host, out)
    sink.open(make_info(out, session="s2", resume=True))
    sample, frame = make_sample(7, rng)
    sink.on_sample(sample, frame)
    sink.close(SessionSummary("s2"))
    scan = read_journal(journal)
    assert not scan.torn_tail and not scan.bad_lines and len(scan.objects) == 4
    assert journal.read_bytes().startswith(good)
    ds = Dataset.open(out)
    assert ds.report.clean, ds.report.lines()
    assert [r.index for r in ds] == [0, 1, 2, 3]
    np.testing.assert_array_equal(ds.load_image(3), frame.image)


def test_pose_txt_exports_cambridge_and_own_convention(host, tmp_path):
    out = tmp_path / "ds"
    write_session(host, out, 4)
    ds = Dataset.open(out)
    txt = ds.to_cambridge_txt()
    assert txt == out / "dataset_train.txt"
    lines = txt.read_text().splitlines()
    assert "world-to-camera" in lines[0] and "in m" in lines[0]
    assert lines[1] == "ImageFile, Camera Position [X Y Z W P Q R]" and lines[2] == ""
    names, poses = read_posenet_txt(txt)
    assert names == [f"images/{i:06d}.png" for i in range(4)]
    ours = ds.poses("m")
    np.testing.assert_allclose(poses[:, :3], ours[:, :3], rtol=1e-8, atol=1e-11)
    # Cambridge W P Q R is the world->camera rotation: the conjugate of our q
    np.testing.assert_allclose(poses[:, 3], ours[:, 3], atol=1e-9)
    np.testing.assert_allclose(poses[:, 4:], -ours[:, 4:], atol=1e-9)
    for row, rec in zip(poses, ds):
        R_cw = geometry.matrix_from_quat(row[3:])
        R_true, _ = rec.sample.pose.as_cam_marker()
        np.testing.assert_allclose(R_cw, R_true, atol=1e-8)
    # the old name now writes the Cambridge convention too
    np.testing.assert_allclose(read_posenet_txt(ds.to_posenet_txt())[1], poses, atol=1e-12)
    # our own convention under its own name, elsewhere: paths stay valid relative to it
    other = tmp_path / "export" / "train.txt"
    other.parent.mkdir()
    first = ds.to_watchpose_txt(other, unit="mm").read_text().splitlines()[0]
    assert "camera-to-world" in first and "NOT Cambridge" in first
    names, own = read_posenet_txt(other)
    assert all((other.parent / n).is_file() for n in names)
    np.testing.assert_allclose(own, ds.poses("mm"), rtol=1e-8, atol=1e-8)


def test_object_calibration_and_late_intrinsics(host, tmp_path):
    cal = tmp_path / "object.json"
    cal_data = {"units": "metres", "R_object_mcs": np.eye(3).tolist(), "t_object_mcs": [0.1, 0, 0]}
    cal.write_text(json.dumps(cal_data))
    out = tmp_path / "ds"
    sink = make_sink(host, out, object_calibration=str(cal))
    info = make_info(out)
    info.intrinsics = None  # the camera tells them with the first frame
    sink.open(info)
    assert json.loads((out / MANIFEST_NAME).read_text())["intrinsics"] is None
    sample, frame = make_sample(0, np.random.default_rng(0))
    frame.intrinsics = Intrinsics.from_fov(W, H, 50.0)
    sink.on_sample(sample, frame)
    sink.close(SessionSummary("s1"))
    ds = Dataset.open(out)
    assert ds.object_calibration == cal_data
    np.testing.assert_allclose(ds.intrinsics.K, frame.intrinsics.K)


def test_not_a_dataset(tmp_path):
    with pytest.raises(InputError, match="not a WatchPose dataset"):
        Dataset.open(tmp_path)
    (tmp_path / MANIFEST_NAME).write_text('{"format": "something-else"}')
    with pytest.raises(InputError, match="expected 'watchpose-dataset/1'"):
        Dataset.open(tmp_path)


def test_png_zlib_mode_is_lossless_too(host, tmp_path):
    out = tmp_path / "ds"
    written = write_session(host, out, 2, png_fast=False, png_compression=6)
    ds = Dataset.open(out)
    assert ds.manifest["image"] == {
        "format": "png",
        "lossless": True,
        "png_compression": 6,
        "png_fast": False,
    }
    for i, (_, frame) in enumerate(written):
        np.testing.assert_array_equal(ds.load_image(i), frame.image)
