"""MCAP recording and replay: a simulator session (with its IMU) recorded losslessly and
replayed through ``collect`` gives the same dataset; a recording cut in the middle plays
up to the cut and says where it ended; a JPEG recording is a valid indexed MCAP with the
Foxglove schemas, its gaps recorded; playback keeps the original timing when asked."""

from __future__ import annotations

import json
import logging
import time

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from edge.cli import main
from edge.dataset import Dataset
from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost
from edge.host.session_info import FrameResult, SessionInfo, SessionSummary
from edge.types import Frame, Intrinsics, Tracking
from plugins.mcap_recorder import topics as T

SIM = [
    "--set",
    "camera.sim.trajectory=random",
    "--set",
    "camera.sim.seed=3",
    "--set",
    "camera.sim.width=480",
    "--set",
    "camera.sim.height=360",
    "--set",
    "camera.sim.auto_exposure=false",
    "--set",
    "collect.lambdas=[0.05]",
]


def collect(*args: str) -> int:
    return main(
        ["--log-level", "warning", "collect", "--tracker", "aruco", "--sink", "dataset", *args]
    )


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    root = tmp_path_factory.mktemp("mcap")
    out = root / "orig"
    rc = collect(
        "--camera",
        "sim",
        "--motion-source",
        "sim-imu",
        "--sink",
        "mcap",
        "--set",
        "sink.mcap.image_format=png",
        "--out",
        str(out),
        "--max-frames",
        "40",
        "--summary-json",
        str(root / "orig.json"),
        *SIM,
    )
    assert rc == 0
    return root, out / "session.mcap", json.loads((root / "orig.json").read_text())


def test_lossless_recording_replays_the_dataset_exactly(recorded):
    root, rec, orig_summary = recorded
    out = root / "replay"
    rc = collect(
        "--camera",
        "replay",
        "--set",
        f"camera.replay.path={json.dumps(str(rec))}",
        "--motion-source",
        "replay-imu",
        "--out",
        str(out),
        "--summary-json",
        str(root / "replay.json"),
        *SIM[-2:],
    )
    assert rc == 0
    replay_summary = json.loads((root / "replay.json").read_text())
    a, b = Dataset.open(root / "orig"), Dataset.open(out)
    assert len(a) >= 3 and len(a) == len(b)
    for ra, rb in zip(a, b):
        assert ra.sample.frame_index == rb.sample.frame_index
        assert ra.sample.t_ns == rb.sample.t_ns
        assert ra.crc32 == rb.crc32  # the same pixels, encoded the same
        assert np.abs(ra.sample.pose.position - rb.sample.pose.position).max() <= 1e-9
        assert np.abs(ra.sample.pose.quaternion - rb.sample.pose.quaternion).max() <= 1e-9
        assert ra.sample.motion.keys() == rb.sample.motion.keys()
        for k, v in ra.sample.motion.items():
            assert rb.sample.motion[k] == pytest.approx(v, abs=1e-9), k
    # the whole decision sequence is the same, the IMU was replayed in full
    assert replay_summary["processed"] == orig_summary["processed"] == 40
    assert replay_summary["rejected"] == orig_summary["rejected"]
    n_imu = orig_summary["motion"]["imu_samples"]
    assert n_imu > 100 and replay_summary["motion"]["imu_samples"] == n_imu


def test_recording_holds_the_foxglove_topics(recorded):
    _, rec, orig_summary = recorded
    with open(rec, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None  # finished: indexed, with statistics
        chans = {
            c.topic: (c.message_encoding, summary.schemas[c.schema_id].name)
            for c in summary.channels.values()
        }
        counts = {
            summary.channels[k].topic: v
            for k, v in summary.statistics.channel_message_counts.items()
        }
        last = None
        for _, _ch, message in reader.iter_messages(topics=[T.SUMMARY]):
            last = json.loads(message.data)
    assert chans[T.IMAGE] == ("protobuf", "foxglove.CompressedImage")
    assert chans[T.CALIBRATION] == ("protobuf", "foxglove.CameraCalibration")
    assert chans[T.POSE] == ("protobuf", "foxglove.PoseInFrame")
    assert chans[T.TF] == ("protobuf", "foxglove.FrameTransform")
    assert chans[T.IMU] == ("json", "watchpose.Imu")
    assert counts[T.IMAGE] == counts[T.FRAME] == 40
    assert counts[T.SAMPLE] == orig_summary["accepted"]
    assert counts[T.IMU] == orig_summary["motion"]["imu_samples"]
    assert counts[T.POSE] == orig_summary["tracked"]
    assert last["recorder"]["gaps"] == 0 and last["recorder"]["frames"] == 40


def test_a_cut_recording_replays_up_to_the_cut(recorded, tmp_path, caplog):
    _, rec, _ = recorded
    data = rec.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.55)])  # as after a power cut
    full = [f for f in frames_of(rec)]
    with caplog.at_level(logging.WARNING, logger="watchpose.replay"):
        cam, part = open_replay(cut)
        got = []
        while (f := cam.read()) is not None:
            got.append(f)
        cam.close()
    assert 5 < len(got) < len(full)
    for f, g in zip(full, got):  # the frames up to the cut are the recorded ones
        assert (f.index, f.t_ns) == (g.index, g.t_ns) and np.array_equal(f.image, g.image)
    end = cam.end
    assert end["truncated"] and end["frames"] == len(got)
    assert end["last_index"] == got[-1].index and end["last_t_ns"] == got[-1].t_ns
    assert 0 < end["end_offset"] <= len(data) * 0.55
    assert "cut short" in caplog.text and f"byte {end['end_offset']}" in caplog.text
    assert cam.end["size"] == cut.stat().st_size


def open_replay(path, **opts):
    host = PluginHost(load=["replay"])
    cam = host.create("camera", "replay", PluginContext(host), {"path": str(path), **opts})
    intr = cam.open()
    return cam, intr


def frames_of(path) -> list[Frame]:
    cam, _ = open_replay(path)
    out = []
    while (f := cam.read()) is not None:
        out.append(f)
    cam.close()
    assert cam.end is not None and not cam.end["truncated"]
    return out


def test_jpeg_recording_records_gaps_and_plays_with_the_original_timing(tmp_path):
    host = PluginHost(load=["mcap"])
    path = tmp_path / "v.mcap"
    sink = host.create("sink", "mcap", PluginContext(host), {"path": str(path)})
    assert sink.drop_frames and not sink.wants_overlay  # JPEG: may drop; no overlay needed
    intr = Intrinsics.from_fov(160, 120, 60)
    info = SessionInfo("s", time.time(), "test", None, ["mcap"], intr, None, tmp_path, {})
    sink.open(info)
    rng = np.random.default_rng(1)
    indices = [0, 1, 2, 5, 6]
    for i in indices:
        img = rng.integers(0, 255, (120, 160, 3), dtype=np.uint8)
        frame = Frame(img, 1_000_000_000 + i * 50_000_000, intr, "test", i, exposure_s=0.004)
        sink.on_frame(frame, FrameResult(tracking=Tracking(), rejected="not_tracked"))
    sink.close(SessionSummary("s"))
    with open(path, "rb") as f:
        # decoded from the schemas in the file, as Foxglove does
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        gaps = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=[T.GAP])]
        imgs = list(reader.iter_decoded_messages(topics=[T.CALIBRATION]))  # protobuf decodes
    assert gaps == [{"after_index": 2, "next_index": 5, "missing": 2}]
    cal = imgs[0][3]
    assert list(cal.K) == pytest.approx(intr.K.reshape(9).tolist()) and cal.width == 160
    cam, got_intr = open_replay(path, realtime=True)
    assert cam.live and np.allclose(got_intr.K, intr.K)
    t0 = time.monotonic()
    frames = []
    while (f := cam.read()) is not None:
        frames.append((f, time.monotonic() - t0))
    cam.close()
    assert [f.index for f, _ in frames] == indices
    assert frames[-1][0].exposure_s == 0.004
    # original timing: the last frame comes 300 ms of camera time after the first
    assert frames[-1][1] >= 0.3 * 0.95
    assert cam.end["gaps"] == 1 and cam.end["missing_frames"] == 2


def test_replay_imu_needs_a_recording(tmp_path):
    from edge.errors import ConfigError

    rc = main(["collect", "--camera", "sim", "--motion-source", "replay-imu", "--max-frames", "1"])
    assert rc == 2
    with pytest.raises(ConfigError):
        host = PluginHost(load=["replay"])
        host.create("motion_source", "replay-imu", PluginContext(host), {})
