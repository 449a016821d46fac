"""``watchpose collect`` with a motion source over a pty in each serial protocol.

The scenario of tests/test_motion_session.py (a scripted walk with one fast swing, the
sim camera, aruco): the device on the pty — a SimpleBGC controller answering the
reader's stream request, or the wpimu firmware on the MPU-6050 register model — plays the
same walk's IMU, held back to the session's frame clock. The swing must raise the speed
warnings and the motion gate must reject its frames, as with the WT901."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from test_motion_session import CALM_END_S, FRAMES, Recorder, camera_sets, in_swing, path_file

from edge.cli.collect import make_processor_factory
from edge.host import config as edge_config
from edge.host.loop import Session
from edge.host.parts import build_parts
from edge.host.registry import PluginHost
from firmware_bridge.emulators import device_on_pty
from firmware_bridge.pty_pair import PtyPair
from plugins.sim.imu_plugin import SimImuSource

__all__ = ["path_file"]  # the fixture, shared with test_motion_session

LEAD_NS = 50_000_000


# These sessions repeat the WT901 session's path (tests/test_motion_session.py, in the
# default run) with the other codecs, whose codec, device start and pty path have their
# own fast tests (test_simplebgc.py, test_wpimu.py). They run with
# WATCHPOSE_HARDWARE_SESSIONS=1, to keep the default run within its budget
# (docs/hardware.md has the run).
FULL = os.environ.get("WATCHPOSE_HARDWARE_SESSIONS") == "1"


@pytest.mark.skipif(not FULL, reason="WATCHPOSE_HARDWARE_SESSIONS=1 runs it")
@pytest.mark.parametrize("protocol", ["simplebgc", "wpimu"])
def test_collect_over_a_pty_in_each_serial_protocol(protocol: str, path_file: Path) -> None:
    host = PluginHost()
    rec = Recorder()
    host.register(rec, name="recorder")
    with PtyPair() as pty:
        cfg = edge_config.load(
            overrides=[
                *camera_sets(path_file),
                f"motion_source.{protocol}.port={pty.port}",
                f"motion_source.{protocol}.timestamps=device",
            ],
            **{"session.motion_source": protocol, "session.tracker": "aruco"},
        )
        parts = build_parts(host, cfg)
        session = Session(
            host,
            cfg,
            parts,
            processor_factory=make_processor_factory(cfg, False),
        )
        imu = SimImuSource(None, scene="pump-room", trajectory="scripted", path=str(path_file))
        imu.open()

        def gate(t_ns: int) -> bool:  # the device runs no further ahead of the frames
            clock = session.frame_clock()
            return clock is not None and t_ns <= clock + LEAD_NS

        device = device_on_pty(protocol, pty, imu._it, realtime=False, gate=gate).start()
        try:
            summary = session.run()
        finally:
            device.stop()
    assert device.error is None
    assert summary.end_reason == "end of stream" and summary.processed == FRAMES
    motion = summary.extra["motion"]
    assert motion["source"] == protocol and "error" not in motion
    assert motion["imu_samples"] >= 4.4 * 200 - 5
    assert motion["source_stats"]["checksum_errors"] == 0
    fast = [a for a in rec.alerts if a.code.startswith("too-fast-")]
    assert fast and all(in_swing(a.t_ns) for a in fast)
    assert any(k.startswith("motion_") for k in summary.rejected)
    calm = [t for t in rec.tracked_t if t * 1e-9 < CALM_END_S]
    assert len(calm) >= 25 and set(calm) <= set(rec.kept_t)
