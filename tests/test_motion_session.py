"""Motion sources in collection sessions: the simulated IMU paired with the sim camera,
the WT901 over a real pseudo-terminal, and an IMU unplugged mid-session.

Scenario (all tests): the sim camera walks a short scripted path around the pump room's
Nestmarker (0.75 m away, 10 fps, 2 ms exposure so that the tracker still sees the
marker in a swing). Seed 0 puts one fast swing (peak ≈ 4 rad/s) at 3.56–4.01 s of
trajectory time; before 3.5 s the camera turns at most 0.5 rad/s.
"""

from __future__ import annotations

import argparse
import json
import logging
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from edge.cli import build_parser
from edge.cli.collect import make_processor_factory
from edge.dataset.format import Dataset
from edge.errors import ConfigError, PluginNotFound
from edge.host import config as edge_config
from edge.host.hookspecs import PluginContext, hookimpl
from edge.host.loop import Session
from edge.host.parts import build_parts
from edge.host.registry import PluginHost
from edge.types import Alert, ImuSample
from firmware_bridge.pty_pair import PtyPair, Wt901StreamWriter
from firmware_bridge.wt901 import Wt901Encoder, parse_mount
from plugins.sim.imu_plugin import SimImuSource

PATH_TOML = """\
frame = "world"
[[waypoint]]
t = 0.0
position = [0.35, -1.0, 0.55]
look_at = [0.35, -0.48, 0.0]
[[waypoint]]
t = 4.0
position = [0.75, -0.85, 0.55]
look_at = [0.35, -0.48, 0.0]
[[waypoint]]
t = 8.0
position = [0.35, -1.0, 0.6]
look_at = [0.35, -0.48, 0.0]
"""
SWING_S = (3.5, 4.1)  # the seed-0 swing (3.56–4.01 s) with a frame of margin
CALM_END_S = 3.45  # before this the camera turns slowly
FRAMES = 45  # 0 … 4.4 s at 10 fps


class Recorder:
    """An in-process plugin that records what the session fires."""

    def __init__(self) -> None:
        self.alerts: list[Alert] = []
        self.tracked_t: list[int] = []
        self.kept_t: list[int] = []

    @hookimpl
    def watchpose_warning_raised(self, alert: Alert) -> None:
        self.alerts.append(alert)

    @hookimpl
    def watchpose_frame_tracked(self, frame, tracking) -> None:
        if tracking.tracked:
            self.tracked_t.append(frame.t_ns)

    @hookimpl
    def watchpose_sample_accepted(self, sample) -> None:
        self.kept_t.append(sample.t_ns)


@pytest.fixture
def path_file(tmp_path: Path) -> Path:
    p = tmp_path / "orbit.toml"
    p.write_text(PATH_TOML)
    return p


def camera_sets(path_file: Path) -> list[str]:
    return [
        "camera.sim.trajectory=scripted",
        f"camera.sim.path={path_file}",
        "camera.sim.width=320",
        "camera.sim.height=240",
        "camera.sim.fps=10.0",
        "camera.sim.exposure_s=0.002",
        "camera.sim.noise=false",
        f"camera.sim.frames={FRAMES}",
        "collect.lambdas=[0.0]",  # every frame reaches the motion gate
        "collect.rho=1.0",  # the blur gate is not under test here
    ]


def in_swing(t_ns: int) -> bool:
    return SWING_S[0] <= t_ns * 1e-9 <= SWING_S[1]


def test_sim_collect_with_sim_imu(path_file: Path, tmp_path: Path) -> None:
    host = PluginHost()
    rec = Recorder()
    host.register(rec, name="recorder")
    argv = ["collect", "--camera", "sim", "--tracker", "aruco", "--motion-source", "sim-imu"]
    for s in camera_sets(path_file):
        argv += ["--set", s]
    argv += ["--summary-json", str(tmp_path / "summary.json")]
    args = build_parser(host).parse_args(argv)
    args.host = host
    assert args.func(args) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["processed"] == FRAMES and summary["end_reason"] == "end of stream"
    motion = summary["motion"]  # summary.extra is flattened into the JSON
    assert motion["source"] == "sim-imu" and "error" not in motion
    # paced by the frames: 200 Hz up to the last frame (4.4 s) plus the 50 ms lead
    assert 4.4 * 200 <= motion["imu_samples"] <= 4.5 * 200 + 2
    # the swing: IMU speed warnings and motion rejections, all inside the swing
    fast = [a for a in rec.alerts if a.code.startswith("too-fast-")]
    assert fast and all(in_swing(a.t_ns) for a in fast)
    assert summary["motion_alerts"].get("too-fast-rotation", 0) >= 1
    motion_rejects = {k: v for k, v in summary["rejected"].items() if k.startswith("motion_")}
    assert sum(motion_rejects.values()) >= 1
    rejected_t = sorted(set(rec.tracked_t) - set(rec.kept_t))
    assert rejected_t and all(in_swing(t) for t in rejected_t)
    # the calm stretch: nothing rejected, no speed warning, no stale IMU
    calm = [t for t in rec.tracked_t if t * 1e-9 < CALM_END_S]
    assert len(calm) >= 25 and set(calm) <= set(rec.kept_t)
    assert not [a for a in rec.alerts if a.code in ("imu-stale", "imu_stale")]


def test_bad_motion_source_fails_before_anything_opens(path_file: Path) -> None:
    host = PluginHost()
    cfg = edge_config.load(overrides=camera_sets(path_file), **{"session.motion_source": "nope"})
    with pytest.raises(PluginNotFound, match="no motion_source plugin named 'nope'"):
        build_parts(host, cfg)
    cfg = edge_config.load(
        overrides=[*camera_sets(path_file), "motion_source.sim-imu.rate=5"],
        **{"session.motion_source": "sim-imu"},
    )
    with pytest.raises(ConfigError, match="unknown key 'motion_source.sim-imu.rate'"):
        build_parts(host, cfg)


def test_sim_imu_pairs_with_the_sim_camera_trajectory(path_file: Path) -> None:
    host = PluginHost()
    cfg = edge_config.load(overrides=camera_sets(path_file), **{"session.motion_source": "sim-imu"})
    parts = build_parts(host, cfg)
    src = parts.motion_source
    assert src.paired_camera is parts.camera
    with pytest.raises(ConfigError, match="not open yet"):
        src.open()
    parts.camera.open()
    src.open()
    assert src.trajectory is parts.camera.trajectory  # one trajectory object, not a copy
    parts.camera.close()
    src.close()


def frame_paced(
    clock: Callable[[], int | None], stop: threading.Event, path_file: Path
) -> Iterator[ImuSample]:
    """The same scripted walk's IMU (a separate simulator, same seed), released as the
    session's frames advance (the WT901 device is the simulator, paced by the frames)."""
    src = SimImuSource(None, scene="pump-room", trajectory="scripted", path=str(path_file))
    src.open()
    src.follow(clock, lead_s=0.05)
    while not stop.is_set():
        s = src.read(0.05)
        if s is not None:
            yield s


def wt901_session(
    path_file: Path, tmp_path: Path, unplug_at_s: float | None = None
) -> tuple[object, Recorder, list[str]]:
    """A collect session reading ``wt901`` from a pty fed with the simulated IMU."""
    host = PluginHost()
    rec = Recorder()
    host.register(rec, name="recorder")
    out = tmp_path / "ds"
    with PtyPair() as pty:
        cfg = edge_config.load(
            overrides=[
                *camera_sets(path_file),
                f"motion_source.wt901.port={pty.port}",
                "motion_source.wt901.baudrate=230400",
                "motion_source.wt901.timestamps=device",
                # an unplugged port fails at once here (reconnecting is tested in
                # tests/test_serial_reconnect.py)
                f"motion_source.wt901.reconnect_s={0.0 if unplug_at_s is not None else 10.0}",
            ],
            **{
                "session.motion_source": "wt901",
                "session.tracker": "aruco",
                "session.sinks": ["dataset"],
                "session.out": str(out),
            },
        )
        parts = build_parts(host, cfg)
        session = Session(
            host,
            cfg,
            parts,
            processor_factory=make_processor_factory(cfg, False),
        )
        stop = threading.Event()
        writer = Wt901StreamWriter(
            pty,
            frame_paced(session.frame_clock, stop, path_file),
            rate_hz=200.0,
            encoder=Wt901Encoder(R_cam_dev=parse_mount("z,-x,-y"), with_time=True),
            baudrate=230400,
            realtime=False,
        ).start()
        unplugger = None
        if unplug_at_s is not None:

            def unplug() -> None:
                while (session.frame_clock() or 0) < unplug_at_s * 1e9 and not stop.is_set():
                    time.sleep(0.005)
                pty.unplug()  # close the device side: the reader sees EIO

            unplugger = threading.Thread(target=unplug, daemon=True)
            unplugger.start()
        try:
            summary = session.run()
        finally:
            stop.set()
            writer.stop()
            if unplugger is not None:
                unplugger.join(2.0)
    return summary, rec, [str(out)]


def test_wt901_over_a_pty_in_a_collect_session(path_file: Path, tmp_path: Path) -> None:
    summary, rec, _ = wt901_session(path_file, tmp_path)
    assert summary.end_reason == "end of stream" and summary.processed == FRAMES
    motion = summary.extra["motion"]
    assert motion["source"] == "wt901" and "error" not in motion
    assert motion["imu_samples"] >= 4.4 * 200 - 5
    assert motion["source_stats"]["checksum_errors"] == 0
    fast = [a for a in rec.alerts if a.code.startswith("too-fast-")]
    assert fast and all(in_swing(a.t_ns) for a in fast)
    assert any(k.startswith("motion_") for k in summary.rejected)
    calm = [t for t in rec.tracked_t if t * 1e-9 < CALM_END_S]
    assert len(calm) >= 25 and set(calm) <= set(rec.kept_t)


def test_unplugged_wt901_mid_session(
    path_file: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO)
    summary, rec, (out,) = wt901_session(path_file, tmp_path, unplug_at_s=1.5)
    failed = [r for r in caplog.records if "motion source 'wt901' failed" in r.getMessage()]
    assert len(failed) == 1, [r.getMessage() for r in failed]
    assert "unplugged" in failed[0].getMessage() and failed[0].levelno == logging.ERROR
    # the session went on to the end of the stream, every frame processed
    assert summary.end_reason == "end of stream"
    assert summary.captured == summary.processed == FRAMES
    motion = summary.extra["motion"]
    assert "unplugged" in motion["error"]
    assert 0 < motion["imu_samples"] < 2.0 * 200
    # without IMU the gates fell back to poses and said so; the dataset is intact
    assert any(a.code == "imu_stale" for a in rec.alerts)
    assert summary.accepted > 0
    ds = Dataset.open(out, check_images=True)
    assert len(ds.samples()) == summary.accepted
    kept_motion = [s.motion for s in ds.samples()]
    assert any(m.get("imu") == 1.0 for m in kept_motion)  # before the unplug
    assert any(m.get("imu") == 0.0 for m in kept_motion)  # after it


def test_missing_port_is_one_error_and_the_session_runs(
    path_file: Path, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO)
    host = PluginHost()
    sets = [s for s in camera_sets(path_file) if not s.startswith("camera.sim.frames")]
    cfg = edge_config.load(
        overrides=[*sets, "camera.sim.frames=4", "motion_source.wt901.port=/dev/no-such-tty"],
        **{"session.motion_source": "wt901", "session.tracker": "aruco"},
    )
    parts = build_parts(host, cfg)  # nothing is opened yet
    factory = make_processor_factory(cfg, False)
    summary = Session(host, cfg, parts, processor_factory=factory).run()
    assert summary.end_reason == "end of stream" and summary.processed == 4
    failed = [r.getMessage() for r in caplog.records if "motion source 'wt901'" in r.getMessage()]
    assert len(failed) == 1 and "/dev/no-such-tty" in failed[0], failed
    assert summary.extra["motion"]["imu_samples"] == 0
    assert "cannot open" in summary.extra["motion"]["error"]


def test_motion_source_flag_reaches_the_config() -> None:
    p = argparse.ArgumentParser()
    from edge.cli.common import add_session_arguments, load_config

    add_session_arguments(p)
    args = p.parse_args(["--motion-source", "sim-imu"])
    cfg = load_config(args)
    assert cfg.session.motion_source == "sim-imu"
    assert edge_config.load().session.motion_source == ""
    ctx = PluginContext(host=PluginHost(entry_points=False))
    assert ctx.camera is None


@pytest.mark.parametrize("with_imu", [True, False], ids=["imu", "poses"])
def test_motion_gate_lets_a_centred_orbit_through_and_stops_swings(with_imu: bool) -> None:
    """The operator walks around the object keeping it centred (traditional walk, 30 fps,
    1024 px, 1/120 s): the background smears (rotation alone often > 3 px) but the
    object does not, so outside the swings the gate must not reject; inside the swing it
    must. With the IMU, fed as the session's reader thread would, up to each frame; without
    it, from the tracked poses alone."""
    import numpy as np

    from edge.collection.balls import VirtualBalls
    from edge.collection.blur import BlurMeter
    from edge.collection.gates import Candidate, GateLimits, Gates
    from edge.collection.motion import MotionMonitor
    from edge.types import Frame, Intrinsics, RigPose, Tracking
    from plugins.sim.imu import ImuNoise, SimImu
    from plugins.sim.scene import Scene
    from plugins.sim.trajectory import make_trajectory, t_ns_of

    layout = Scene.load("pump-room").layout()
    traj = make_trajectory("traditional", layout, seed=1, fps=30.0)
    intr = Intrinsics.from_fov(1024, 768, 65.0)
    exposure, t_end = 1.0 / 120.0, 13.0
    lim = GateLimits()
    mon = MotionMonitor(intr.fx, exposure, lim.motion)
    samples = iter(SimImu(traj, rate_hz=200.0, noise=ImuNoise(), seed=1).samples(0.0, t_end))
    pending = next(samples)
    balls = VirtualBalls(
        radii=layout.shells_m, lambdas=(0.0,), n_targets=200, centre=tuple(layout.target_world)
    )
    gates = Gates(lim, balls, BlurMeter(working_width=0), None, mon if with_imu else None)
    image = np.random.default_rng(0).integers(0, 255, (48, 64), dtype=np.uint8)
    swings = traj.swing_times(t_end)
    assert swings and swings[0][0] > 5.0
    calm: list[tuple[str | None, dict]] = []
    swing_reasons: list[str | None] = []
    for k, t in enumerate(np.arange(0.5, t_end - 0.2, 1 / 30)):
        t_ns = t_ns_of(float(t))
        while pending is not None and pending.t_ns <= t_ns + 50_000_000:  # 50 ms lead
            mon.push(pending)
            pending = next(samples, None)
        R_wc, C = traj.pose(float(t))
        rp = RigPose("nest", R_wc.T, -R_wc.T @ C, 0.3, 0.9, ("big",), "test")
        c = Candidate(Frame(image, t_ns, intr, "test", k, exposure_s=exposure), Tracking([], rp))
        reason = gates.run(c)
        assert c.motion.get("imu") == (1.0 if with_imu else 0.0)  # never stale here
        if any(a - 0.3 <= t <= b + 0.3 for a, b in swings):
            if any(a + 0.1 <= t <= b - 0.1 for a, b in swings):
                swing_reasons.append(reason)
        elif "motion_blur_px" in c.motion:
            calm.append((reason, c.motion))
    rot_px = "blur_rot_px" if with_imu else "angular_speed_rad_s"
    scale = 1.0 if with_imu else exposure * intr.fx
    smeared = sum(m[rot_px] * scale > lim.motion.max_motion_blur_px for _, m in calm) / len(calm)
    rejected = sum(r is not None and r.startswith("motion_") for r, _ in calm) / len(calm)
    print(f"calm frames {len(calm)}: rotation alone > 3 px {smeared:.1%}, rejected {rejected:.1%}")
    assert smeared > 0.3  # a gate adding |ω|·e·f would reject these
    assert rejected < 0.05
    # inside a swing (its turn-back instant, at rest, excepted) the frames are rejected
    stopped = sum(r is not None and r.startswith("motion_") for r in swing_reasons)
    print(f"swing frames {len(swing_reasons)}: rejected {stopped}")
    assert len(swing_reasons) >= 6 and stopped >= len(swing_reasons) - 1
