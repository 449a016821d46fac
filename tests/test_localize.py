"""Live localization on the simulator: the processor's live error against the marker, the
"collect more here" marks, the Figure-15 overlay, and ``watchpose localize`` with the
shipped model (which never imports torch)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from edge import (
    CameraPose,
    ObjectInfo,
    PluginContext,
    PoseEstimate,
    Registration,
    geometry,
    hookimpl,
)
from edge.host import config as config_mod
from edge.host.registry import PluginHost
from edge.localization import shipped_registry
from edge.localization.processor import processor_factory

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = shipped_registry() / "pump-room" / "model.onnx"


class TruthEstimator:
    """An estimator that is told the answer: the simulator's true camera pose in the MCS,
    moved by ``offset_m`` (camera-frame metres). Not the code under test: it stands in for
    a model whose error is known exactly."""

    def __init__(self, offset_m=(0.0, 0.0, 0.0)) -> None:
        self.offset = np.asarray(offset_m, dtype=np.float64)

    def objects(self) -> list[str]:
        return ["truth"]

    def object_info(self, object_id: str) -> ObjectInfo:
        return ObjectInfo(object_id="truth", frame="mcs", rigs=("nestmarker",))

    def select_for_rig(self, rig_name) -> str:
        return "truth"

    def estimate(self, frame, object_id: str) -> PoseEstimate:
        v = np.asarray(frame.truth["rigs"]["nestmarker"]["camera_pose_mcs"], dtype=np.float64)
        pose = CameraPose(position=v[:3], quaternion=v[3:])
        moved = CameraPose(pose.position + pose.rotation_world_cam() @ self.offset, pose.quaternion)
        return PoseEstimate(moved, "map", inliers=99, reprojection_error_px=0.5, confident=True)

    def close(self) -> None: ...


class Recorder:
    """A sink that keeps every frame and result it is offered (with the drawn overlay)."""

    wants_frames = True

    def __init__(self, ctx) -> None:
        self.items: list = []

    def open(self, info) -> None: ...

    def on_frame(self, frame, result) -> None:
        self.items.append((frame, result))

    def on_sample(self, sample, frame) -> None: ...

    def close(self, summary) -> None: ...


class RecorderPlugin:
    def __init__(self) -> None:
        self.sink: Recorder | None = None

    @hookimpl
    def watchpose_register_sinks(self):
        def make(ctx):
            self.sink = Recorder(ctx)
            return self.sink

        return [Registration("recorder", make, "test recorder")]


def run_session(estimator, frames: int = 8):
    from edge.host.loop import Session
    from edge.host.parts import build_parts

    sim = ["trajectory=random", "width=640", "height=360", "seed=5"]
    flags = {"session.camera": "sim", "session.tracker": "aruco", "session.max_frames": frames}
    flags["session.sinks"] = ["recorder"]
    cfg = config_mod.load(None, [f"camera.sim.{s}" for s in sim], **flags)
    host = PluginHost()
    rec = RecorderPlugin()
    host.register(rec, "recorder")
    parts = build_parts(host, cfg)
    holder = {}
    base = processor_factory(cfg, estimator)

    def factory(info):
        holder["p"] = base(info)
        return holder["p"]

    summary = Session(host, cfg, parts, processor_factory=factory).run()
    return summary, rec.sink.items, holder["p"]


def test_live_error_is_the_model_s_error_against_the_marker() -> None:
    summary, results, proc = run_session(TruthEstimator((0.1, 0.0, 0.0)))
    tracked = [r for _f, r in results if r.tracking.tracked]
    assert len(tracked) >= 3
    errs = []
    for r in tracked:  # the model's distance from the tracked pose, exactly
        m = r.metrics
        tracked_pose = r.tracking.rig_pose.camera_pose()
        pred = np.array([m["predicted_x_mm"], m["predicted_y_mm"], m["predicted_z_mm"]])
        want = np.linalg.norm(pred - tracked_pose.position * 1000.0)
        assert m["live_position_error_mm"] == pytest.approx(want, rel=1e-9)
        q = [m["predicted_qw"], m["predicted_qx"], m["predicted_qy"], m["predicted_qz"]]
        rot = geometry.rotation_error_deg(q, tracked_pose.quaternion)
        assert m["live_rotation_error_deg"] == pytest.approx(rot, abs=1e-9)
        errs.append(m["live_position_error_mm"])
        # 100 mm off the truth, plus the tracker's own error at 0.5–2 m and 640×360
        assert {"estimate_latency_ms", "predicted_distance_m", "distance_m"} <= set(m)
    # 100 mm off the truth, plus the tracker's own error at 0.5–2 m and 640×360
    assert np.median(errs) == pytest.approx(100.0, abs=30.0)
    loc = summary.extra["localization"]
    assert loc["live_error"]["frames"] == len(tracked)
    assert loc["collect_more_viewpoints"] >= 1  # 100 mm > 50 mm: marked


def test_the_overlay_draws_the_predicted_box_beside_the_tracked_one() -> None:
    _s, results, proc = run_session(TruthEstimator((0.03, 0.0, 0.0)))
    frame, r = next((f, r) for f, r in results if r.tracking.tracked)
    img = r.overlay  # drawn by the loop for the sink
    assert img is not None and img.shape == frame.image.shape
    green = np.all(img == (0, 200, 0), axis=2)
    blue = np.all(img == (255, 80, 0), axis=2)
    assert green.sum() > 50 and blue.sum() > 50
    ys, xs = np.nonzero(green)
    yb, xb = np.nonzero(blue)  # 30 mm to the camera's right: the green box sits left of it
    d = r.metrics["distance_m"]
    shift_px = 0.03 / d * frame.intrinsics.fx
    assert 0.3 * shift_px < xb.mean() - xs.mean() < 3.0 * shift_px
    assert abs(ys.mean() - yb.mean()) < 0.5 * shift_px + 3
    assert r.metrics["live_position_error_mm"] < 50.0


@pytest.mark.skipif(not SHIPPED.exists(), reason="no shipped model yet")
def test_watchpose_localize_runs_the_shipped_model_without_torch(tmp_path: Path) -> None:
    out = tmp_path / "loc"
    code = (
        "import sys, json\n"
        "from edge.cli import main\n"
        f"rc = main(['localize', '--camera', 'sim', '--trajectory', 'random', '--tracker', "
        f"'aruco', '--sink', 'live-view', '--out', {str(out)!r}, '--max-frames', '6', "
        "'--set', 'camera.sim.width=1280', '--set', 'camera.sim.height=720', "
        f"'--summary-json', {str(out / 'summary.json')!r}])\n"
        "print(json.dumps({'rc': rc, 'torch': 'torch' in sys.modules}))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=ROOT, timeout=300)  # fmt: skip
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    assert res == {"rc": 0, "torch": False}, proc.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    loc = summary["localization"]
    assert loc["object_id"] == "pump-room" and loc["frames"] == 6
    assert loc["live_error"]["frames"] >= 1
    assert (out / "live_view.jpg").stat().st_size > 10_000
    marks = json.loads((out / "collect_more.json").read_text())
    assert marks["format"] == "watchpose-collect-more/1"


def test_localize_with_a_missing_model_is_one_line(tmp_path: Path, capsys) -> None:
    from edge.cli import main

    assert main(["localize", "--camera", "sim", "--model", str(tmp_path / "none.onnx"),
                 "--max-frames", "1"]) == 2  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no such file" in err[0]


def test_plugin_context_is_enough_to_build_the_estimator() -> None:
    host = PluginHost()
    if not SHIPPED.exists():
        pytest.skip("no shipped model yet")
    est = host.create("estimator", "onnx", PluginContext(host=host), {})
    assert "pump-room" in est.objects() and est.select_for_rig("nestmarker") == "pump-room"


def test_a_model_of_another_object_says_so_once_and_no_dataset_is_made(
    tmp_path: Path, capfd: pytest.CaptureFixture
) -> None:
    """The shipped pump-room model on the pump-plinth scene (another rig): one warning,
    in the summary too; the demo config's dataset sink is left out (no empty dataset)."""
    from edge.cli import main

    out = tmp_path / "loc"
    rc = main(["localize", "--config", str(ROOT / "configs" / "demo.toml"), "--out", str(out),
               "--max-frames", "4", "--set", "camera.sim.width=320",
               "--set", "camera.sim.height=240", "--summary-json", str(out / "s.json")])  # fmt: skip
    assert rc == 0
    err = capfd.readouterr().err.splitlines()
    warned = [ln for ln in err if "WARNING" in ln and "another object?" in ln]
    assert len(warned) == 1 and "the marker in view is rig 'nestmarker-pump-plinth'" in warned[0]
    summary = json.loads((out / "s.json").read_text())
    assert "for object 'pump-room'" in summary["localization"]["mismatch"]
    assert not (out / "manifest.json").exists() and not (out / "images").exists()


def test_the_status_line_counts_the_streams_own_length_and_no_samples(frames_dir: Path) -> None:
    """25 images replayed with --max-frames 300: 'frames k/25', and a localization's
    status line has no collection words."""
    from edge.host.loop import Session
    from edge.host.parts import build_parts

    host = PluginHost(load=["replay"])
    cfg = config_mod.from_dict({"session": {"camera": "replay", "max_frames": 300},
                                "camera": {"replay": {"path": str(frames_dir)}}})  # fmt: skip
    session = Session(host, cfg, build_parts(host, cfg), processor_factory=None)
    session.run()
    line = session.status_line(1.0)
    assert line.startswith("frames 25/25 ") and "kept" not in line and "dropped" not in line
    assert "kept" not in "\n".join(session.summary.lines())


def test_the_still_is_the_last_frame_that_shows_both_boxes(tmp_path: Path) -> None:
    import cv2

    from plugins.liveview.video import VideoRecorder

    rec = VideoRecorder(tmp_path, fps=10.0, still_every_s=1.0)
    frames = [(0, 40, True), (100_000_000, 80, True), (2_000_000_000, 200, False),
              (3_500_000_000, 220, False)]  # fmt: skip
    for t_ns, value, complete in frames:  # the last complete one came 0.1 s after a still
        rec.write(np.full((48, 64, 3), value, np.uint8), t_ns, complete=complete)
    rec.close()
    still = cv2.imread(str(tmp_path / "live_view.jpg"))
    assert abs(int(np.median(still)) - 80) <= 2  # not 40 (older), not 200/220 (no boxes)


def test_model_and_threads_reach_the_estimator_the_config_names(tmp_path: Path) -> None:
    """``--model`` is not lost when the config (not the flag) picks the estimator."""
    from edge.cli.app import build_parser
    from edge.errors import ConfigError

    got: dict = {}

    class Named:
        def __init__(self, ctx, model: str = "", threads: int = 1) -> None:
            got.update(model=model, threads=threads)
            raise ConfigError("built: enough for this test")

    class Plugin:
        @hookimpl
        def watchpose_register_estimators(self):
            return [Registration("named", Named, "test")]

    host = PluginHost()
    host.register(Plugin(), name="named-estimator")
    cfg = tmp_path / "c.toml"
    cfg.write_text('[localize]\nestimator = "named"\n')
    args = build_parser(host).parse_args(["localize", "--camera", "sim", "--config", str(cfg),
                                          "--model", "m.onnx", "--threads", "2"])  # fmt: skip
    args.host = host
    with pytest.raises(ConfigError, match="enough for this test"):
        args.func(args)
    assert got == {"model": "m.onnx", "threads": 2}


def test_localize_records_every_frame_in_poses_jsonl_with_its_file_name(tmp_path: Path) -> None:
    """A replayed folder of renders through the shipped entry (its map, its regressor the
    fallback): one line per frame, the file's name, the pose in mm with a unit
    quaternion; a regressor's pose never confident, a confident map pose near the truth
    (docs/models.md, poses.jsonl)."""
    from edge.cli import main

    render = tmp_path / "render"
    assert main(["sim", "render", "--out", str(render), "--frames", "4", "--width", "320",
                 "--height", "240", "--trajectory", "random", "--seed", "11"]) == 0  # fmt: skip
    out = tmp_path / "loc"
    assert main(["localize", "--camera", "replay", "--set", f"camera.replay.path={render / 'frames'}",
                 "--intrinsics", str(render / "intrinsics.json"), "--out", str(out)]) == 0  # fmt: skip
    lines = [json.loads(ln) for ln in (out / "poses.jsonl").read_text().splitlines()]
    assert [ln["image"] for ln in lines] == [f"{i:06d}.png" for i in range(4)]
    assert [ln["frame"] for ln in lines] == [0, 1, 2, 3]
    truth = [json.loads(t) for t in (render / "truth.jsonl").read_text().splitlines()]
    for ln, t in zip(lines, truth):
        if ln["source"] == "regressor":
            assert ln["confident"] is False and ln["inliers"] == 0
        else:  # measured: frame 1 (320×240) by the map, 12 mm off
            assert ln["source"] in ("map", "track") and ln["confident"] is True
            assert ln["inliers"] >= 20
            true_mm = 1000 * np.asarray(next(iter(t["rigs"].values()))["camera_pose_mcs"][:3])
            assert np.linalg.norm(np.asarray(ln["pose"][:3]) - true_mm) <= 50.0
        assert ln["frame_kind"] == "mcs" and ln["object_id"] == "pump-room"
        pose = np.asarray(ln["pose"])
        assert pose.shape == (7,) and 300 < np.linalg.norm(pose[:3]) < 4000  # mm, 0.3–4 m
        assert abs(np.linalg.norm(pose[3:]) - 1.0) < 1e-6 and pose[3] >= 0
