"""``watchpose new-object`` end to end in miniature, on the simulator: every stage runs for
real (tiny frames, a tiny CNN, few views), the run is killed with SIGKILL while it trains
and resumes at training; the model lands in the registry and loads in onnxruntime; the
report's figures are there and finite; a rerun skips every stage."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from edge.cli import main  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
EPOCHS = 6
MINI = ["--config", str(ROOT / "configs" / "demo.toml"),
        "--set", "camera.sim.width=320", "--set", "camera.sim.height=240",
        "--max-collect-frames", "30",
        "--postprocess-args", "--rotations=5 --zooms 0 --workers 1",
        "--train-args", f"--backbone small --width 64 --height 36 --epochs {EPOCHS} --batch 8 --no-progress",
        "--heldout-views", "6", "--heldout-size", "160x90",
        "--live-frames", "5", "--live-size", "320x180"]  # fmt: skip
BEFORE_TRAINING = ("calibrate", "collect", "postprocess")


def _state(work: Path) -> dict:
    try:
        return json.loads((work / "state.json").read_text())
    except (OSError, ValueError):  # not written yet (atomic: never half a file)
        return {}


def _kill_during_training(argv: list[str], work: Path) -> None:
    """Run ``watchpose ARGV`` in a child and SIGKILL it once it has checkpointed an epoch."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "edge.cli", "--log-level", "warning", *argv],
                            cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)  # fmt: skip
    deadline = time.monotonic() + 900  # a guard against a hang, not a measurement
    try:
        while time.monotonic() < deadline:
            st = _state(work).get("stages", {}).get("train", {})
            if st.get("status") == "running" and (work / "model" / "checkpoint.pt").exists():
                proc.send_signal(signal.SIGKILL)
                break
            assert proc.poll() is None, "the run ended before it could be killed in training"
            time.sleep(0.02)
        else:
            pytest.fail("the run did not reach training in time")
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL


def _finite(x) -> bool:
    return isinstance(x, int | float) and math.isfinite(x)


@pytest.fixture(scope="module")
def killed_and_resumed(tmp_path_factory) -> dict:
    root = tmp_path_factory.mktemp("newobj")
    work, reg = root / "work", root / "registry"
    argv = ["new-object", "mini", "--work", str(work), "--registry", str(reg), *MINI]
    _kill_during_training(argv, work)
    killed = _state(work)
    assert main(argv) == 0
    return {"argv": argv, "work": work, "registry": reg, "killed": killed, "state": _state(work)}


def test_kill_during_training_resumes_at_training(killed_and_resumed) -> None:
    killed, state = killed_and_resumed["killed"], killed_and_resumed["state"]
    assert killed["stages"]["train"]["status"] == "running"
    assert all(killed["stages"][s]["status"] == "done" for s in BEFORE_TRAINING)
    stages = state["stages"]
    assert all(s["status"] == "done" for s in stages.values()), stages
    assert all(stages[s]["attempts"] == 1 for s in BEFORE_TRAINING)  # not redone
    train = stages["train"]
    assert train["attempts"] == 2 and train["interrupted_seconds"] > 0
    assert train["outputs"]["resumed_from_checkpoint"] is True
    hist = json.loads((killed_and_resumed["work"] / "model" / "training.json").read_text())
    assert [h["epoch"] for h in hist["history"]] == list(range(1, EPOCHS + 1))


def test_the_model_is_registered_and_runs_in_onnxruntime(killed_and_resumed) -> None:
    import onnxruntime as ort

    entry = killed_and_resumed["registry"] / "mini"
    card = json.loads((entry / "card.json").read_text())
    assert card["object_id"] == "mini" and card["frame"] == "object"
    assert card["object_calibration"]["format"].startswith("watchpose-object-calibration")
    sess = ort.InferenceSession(str(entry / card["model"]), providers=["CPUExecutionProvider"])
    meta = sess.get_modelmeta().custom_metadata_map
    assert meta["watchpose.object"] == "mini"
    out = sess.run(None, {"image": np.zeros((2, 3, 36, 64), np.float32)})[0]
    assert out.shape == (2, 7) and np.isfinite(out).all()


def test_the_report_has_every_figure(killed_and_resumed) -> None:
    r = json.loads((killed_and_resumed["work"] / "report.json").read_text())
    t = r["time"]
    assert all(_finite(s["seconds"]) and s["seconds"] > 0 for s in t["stages"].values()
               if s["status"] == "done" and s is not t["stages"]["report"])  # fmt: skip
    assert _finite(t["seconds_to_registered_model"]) and t["slowest_stage_to_model"]
    assert _finite(r["calibration"]["origin_error_mm"])
    cov = r["collection"]["coverage"]
    assert set(cov) == {"0.5m", "1.0m", "2.0m"} and all(0 <= v <= 1 for v in cov.values())
    kept = r["images"]["samples_kept"]
    assert kept == r["collection"]["accepted"] > 0
    assert r["images"]["training_images"] == 2 * kept  # inpainted + one rotation
    assert r["labels"]["all"]["n"] == kept  # every kept sample's label checked
    assert _finite(r["labels"]["all"]["position_mm"]["median"])
    for kind in ("without_marker", "with_marker"):
        m = r["heldout"][kind]["model"]
        assert (
            m["n"] == 6 and _finite(m["position_mm"]["mean"]) and _finite(m["rotation_deg"]["mean"])
        )
    weak = r["heldout"]["without_marker"]["weak_spots"]
    assert sum(w["n"] for w in weak) == 6 and all(_finite(w["mean_mm"]) for w in weak)
    live = r["live"]
    assert live["frames"] == 5 and _finite(live["model_fps"]) and live["model_fps"] > 0
    assert set(r["goals"]) == {"minutes_to_model", "heldout_mean_mm", "heldout_mean_deg",
                               "model_fps", "minutes_to_map", "heldout_map_confident_share",
                               "heldout_map_mean_mm", "heldout_map_mean_deg",
                               "heldout_map_max_confident_mm", "refined_labels_mean_mm"}  # fmt: skip
    m = r["heldout"]["map_without_marker"]
    assert m["views"] == 6 and 0 <= m["confident"] <= m["localized"] <= 6
    assert r["live_map"]["frames"] == 5 and sum(r["live_map"]["sources"].values()) == 5
    for name in ("live_map_summary.json", "live_summary.json"):  # the collection's rig in view
        live_summary = json.loads((killed_and_resumed["work"] / name).read_text())
        assert "mismatch" not in live_summary["localization"]
    assert r["map"]["views"] > 0 and _finite(r["time"]["seconds_to_map"])
    assert "| calibrate | done | 1 |" in (killed_and_resumed["work"] / "report.md").read_text()


def test_a_rerun_skips_every_stage_and_changed_settings_are_refused(
    killed_and_resumed, capsys
) -> None:
    argv, work = killed_and_resumed["argv"], killed_and_resumed["work"]
    before = _state(work)
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert out.count("done earlier") == 9
    after = _state(work)
    assert {k: v["attempts"] for k, v in after["stages"].items()} == {
        k: v["attempts"] for k, v in before["stages"].items()
    }
    assert main([*argv, "--goal-coverage", "0.5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "goal_coverage" in err[0] and "--restart" in err[0]


def test_a_bad_name_is_one_line(capsys, tmp_path) -> None:
    assert main(["new-object", "no spaces!", "--work", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "NAME" in err[0]


def test_lambda_is_checked_before_any_stage_and_not_set_twice(capsys, tmp_path) -> None:
    """A bad ``--lambda`` is refused before calibrating; ``--set collect.lambdas`` would be
    overridden by new-object's own ``--lambda``, so it is refused, naming the flag."""
    assert main(["new-object", "x", "--work", str(tmp_path), "--lambda", "abc"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--lambda" in err[0] and "abc" in err[0]
    argv = ["new-object", "x", "--work", str(tmp_path), "--set", "collect.lambdas=[0.3]"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "collect.lambdas" in err[0] and "--lambda" in err[0]
    # the same for the region new-object sets by default (--region upper)
    argv = ["new-object", "x", "--work", str(tmp_path), "--set", "collect.region=cone"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "collect.region" in err[0] and "--region config" in err[0]
    assert not (tmp_path / "state.json").exists()


# -- the goal sink on its own (fast) ---------------------------------------------------------


def _goal_sink(tmp_path: Path, **collect):
    from edge.host.control import ControlChannel
    from edge.host.hookspecs import PluginContext
    from edge.host.registry import PluginHost
    from edge.host.session_info import SessionInfo
    from edge.pipeline.goal import GoalSink

    ctx = PluginContext(host=PluginHost(entry_points=False),
                        config={"collect": {"shells": [1.0], "region": "full", **collect}},
                        control=ControlChannel())  # fmt: skip
    sink = GoalSink(ctx, truth_file=str(tmp_path / "truth.jsonl"), stall_frames=5)
    info = SessionInfo("s", 0.0, "sim", "aruco", [], None, None, None, {})
    sink.open(info)
    return sink, ctx.control


def _commands(control) -> list[str]:
    """The names of the commands queued on ``control`` (drained, as the loop would)."""
    return [ack.command.name for ack in control.drain(lambda c: "ok", 0)]


def _sample(position, shell_m: float = 1.0):
    from edge.types import CameraPose, Sample

    pose = CameraPose(position=np.asarray(position, float), quaternion=np.array([1.0, 0, 0, 0]))
    return Sample(frame_index=0, t_ns=0, pose=pose, shell_m=shell_m)


def _frame(truth=None):
    from edge.types import Frame

    return Frame(np.zeros((4, 4), np.uint8), 0, None, "test", 0, truth=truth)


def test_the_goal_sink_stops_the_session_once_every_shell_reaches_the_goal(tmp_path) -> None:
    sink, control = _goal_sink(tmp_path, goal_coverage=0.05)
    sink.on_sample(_sample([0.0, 0.0, 1.0]), _frame())
    assert _commands(control) == []  # one viewpoint covers less than 5 % of the ball
    for p in ([1.0, 0, 0], [0, 1.0, 0], [-1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]):
        sink.on_sample(_sample(p), _frame())
        if sink.reason:
            break
    assert sink.coverage()["1.0m"] >= 0.05 and "coverage goal" in sink.reason
    assert _commands(control) == ["stop"]


def test_the_goal_sink_ends_a_stalled_collection(tmp_path) -> None:
    from edge.host.session_info import FrameResult
    from edge.types import Tracking

    sink, control = _goal_sink(tmp_path)
    for _ in range(4):
        sink.on_frame(_frame(), FrameResult(tracking=Tracking()))
    assert _commands(control) == []
    sink.on_frame(_frame(), FrameResult(tracking=Tracking()))
    assert _commands(control) == ["stop"] and "no new sample in 5 frames" in sink.reason


def test_a_stall_sends_the_operator_to_the_next_shell_before_it_ends(tmp_path) -> None:
    """Shells 0.5 / 1 m, both below the goal, the hint on 0.5 m: the first stall gives up
    the hinted shell (``skip_shell``), the second — with no other shell left — stops."""
    from edge.host.session_info import FrameResult
    from edge.types import NavigationHint, Tracking

    sink, control = _goal_sink(tmp_path, shells=[0.5, 1.0])
    hint = NavigationHint(0.5, np.array([0, 0, 1.0]), np.array([0, 0, 0.5]), 0.3, 0.1)
    stalled = FrameResult(tracking=Tracking(), hint=hint)
    for _ in range(5):
        sink.on_frame(_frame(), stalled)
    acks = control.drain(lambda c: "ok", 0)
    assert [(a.command.name, a.command.args) for a in acks] == [("skip_shell", {"shell_m": 0.5})]
    assert sink.reason is None and sink.since_sample == 0
    hint_1m = NavigationHint(1.0, np.array([0, 0, 1.0]), np.array([0, 0, 1.0]), 0.3, 0.1)
    for _ in range(5):
        sink.on_frame(_frame(), FrameResult(tracking=Tracking(), hint=hint_1m))
    assert _commands(control) == ["stop"] and "no new sample in 5 frames" in sink.reason


def test_a_shell_given_up_counts_as_done_for_the_goal(tmp_path) -> None:
    """After a stall gave up the 0.5 m shell, the session ends as soon as the 1 m shell
    reaches the goal (not at its frame limit)."""
    from edge.host.session_info import FrameResult
    from edge.types import NavigationHint, Tracking

    sink, control = _goal_sink(tmp_path, shells=[0.5, 1.0], goal_coverage=0.05)
    hint = NavigationHint(0.5, np.array([0, 0, 1.0]), np.array([0, 0, 0.5]), 0.3, 0.1)
    for _ in range(5):
        sink.on_frame(_frame(), FrameResult(tracking=Tracking(), hint=hint))
    assert _commands(control) == ["skip_shell"]
    for p in ([0, 0, 1.0], [1.0, 0, 0], [0, 1.0, 0], [-1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]):
        sink.on_sample(_sample(p), _frame())
        if sink.reason:
            break
    assert sink.coverage()["0.5m"] == 0.0 and sink.coverage()["1.0m"] >= 0.05
    assert "but the one(s) given up (0.5 m)" in sink.reason
    assert _commands(control) == ["stop"]


def test_the_frame_budget_counts_every_attempt(tmp_path) -> None:
    """The goal sink counts the collection's frames over its attempts (a resumed session
    adds to the count), and a rerun whose earlier attempts used up --max-collect-frames
    runs no further collection."""
    from edge.cli.app import build_parser
    from edge.cli.new_object import Run
    from edge.host.hookspecs import PluginContext
    from edge.host.registry import PluginHost
    from edge.host.session_info import FrameResult, SessionInfo, SessionSummary
    from edge.pipeline.goal import GoalSink, frames_counted
    from edge.types import Tracking

    counter = tmp_path / "collect_frames.json"
    ctx = PluginContext(host=PluginHost(entry_points=False), config={"collect": {}})
    for attempt, resume, written in ((1, False, 20), (2, True, 50)):
        sink = GoalSink(ctx, frames_file=str(counter))
        sink.open(SessionInfo("s", 0.0, "sim", "aruco", [], None, None, None, {}, resume=resume))
        for _ in range(25):
            sink.on_frame(_frame(), FrameResult(tracking=Tracking()))
        assert frames_counted(counter) == written  # every 10 frames: 10, 20 / 30, 40, 50
        sink.close(SessionSummary("s"))
        assert frames_counted(counter) == 25 * attempt  # and at the end
    host = PluginHost()
    args = build_parser(host).parse_args(["new-object", "n", "--work", str(tmp_path),
                                          "--max-collect-frames", "50"])  # fmt: skip
    args.host = host
    r = Run(args)
    r.dataset.mkdir()
    (r.dataset / "manifest.json").write_text("{}")  # an interrupted collection to resume
    out = r.collect()  # 50 frames counted: nothing runs (no camera, no session)
    assert out["frames_before"] == 50 and out["goal"] == "frame limit"


def test_ctrl_c_exits_130_and_says_how_to_resume(tmp_path) -> None:
    work = tmp_path / "work"
    argv = ["new-object", "ctrlc", "--work", str(work), "--registry", str(tmp_path / "reg"),
            *MINI[:6], "--max-collect-frames", "3000"]  # fmt: skip
    # Ctrl-C as a terminal delivers it: a test run started in the background of a
    # non-interactive shell (a CI script's `cmd &`) hands its children SIGINT ignored, and
    # Python then keeps ignoring it (the collection ran its 3000 frames, twice)
    proc = subprocess.Popen([sys.executable, "-m", "edge.cli", "--log-level", "warning", *argv],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # fmt: skip
    deadline = time.monotonic() + 600  # a guard against a hang, not a measurement
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if (work / "collect_frames.json").exists():  # 10 frames into the collection
                break
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        out, _err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 130
    assert "new-object ctrlc: interrupted; rerun the same command to resume" in out
    assert _state(work)["stages"]["collect"]["status"] == "running"  # resumed on the rerun


def test_without_torch_new_object_refuses_before_stage_1(tmp_path) -> None:
    """A new user's clone with the base install (scripts/demo.sh): one line at once, not
    after the collection, and nothing written."""
    work = tmp_path / "work"
    code = (
        "import sys; sys.modules['torch'] = None\n"
        "from edge.cli import main\n"
        f"sys.exit(main(['new-object', 'n', '--work', {str(work)!r}]))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                          timeout=120)  # fmt: skip
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("watchpose: error: watchpose train needs torch")
    assert last.endswith("or --no-regressor for the feature map alone")
    assert not work.exists()
