"""The frame loop: counters, drop policy, slow sinks, failing plugins, clean ends."""

from __future__ import annotations

import logging
import threading
import time

import numpy as np
import pytest

from edge.errors import CameraError, SessionAbort
from edge.host import config as config_mod
from edge.host.hookspecs import Registration, hookimpl
from edge.host.loop import Session
from edge.host.parts import build_parts
from edge.host.queues import FrameQueue
from edge.host.registry import PluginHost
from edge.types import Frame, Intrinsics


class CountingSink:
    """Records what it receives; optionally slow."""

    def __init__(self, ctx, delay_s: float = 0.0, wants_frames: bool = True) -> None:
        self.delay_s = delay_s
        self.wants_frames = wants_frames
        self.frames: list[int] = []
        self.samples: list[int] = []
        self.closed = None
        self.thread = None

    def open(self, info):
        self.info = info

    def on_frame(self, frame, result):
        self.thread = threading.current_thread().name
        time.sleep(self.delay_s)
        self.frames.append(frame.index)

    def on_sample(self, sample, frame):
        self.samples.append(frame.index)

    def close(self, summary):
        self.closed = summary


class LiveCamera:
    """A live source that produces frames faster than a slow tracker takes them."""

    live = True

    def __init__(self, ctx, n: int = 60, fail_at: int = -1) -> None:
        self.n, self.i, self.fail_at = n, 0, fail_at
        self.intr = Intrinsics.from_fov(64, 48, 60)

    def open(self):
        return self.intr

    def read(self):
        if self.i == self.fail_at:
            raise CameraError("device unplugged (simulated USB disconnect)")
        if self.i >= self.n:
            return None
        self.i += 1
        time.sleep(0.001)
        return Frame(np.zeros((48, 64), np.uint8), self.i * 1_000_000, None, "live", self.i)

    def close(self):
        pass


class SlowTracker:
    def __init__(self, ctx, delay_s: float = 0.01) -> None:
        self.delay_s = delay_s

    def track(self, frame):
        from edge.types import Tracking

        time.sleep(self.delay_s)
        return Tracking()

    def close(self):
        pass


class TestPlugin:
    """Provides the test camera, tracker and sink, like a third-party plugin would."""

    sinks: dict = {}

    @hookimpl
    def watchpose_register_cameras(self):
        return [Registration("live-test", LiveCamera, "test")]

    @hookimpl
    def watchpose_register_trackers(self):
        return [Registration("slow-test", SlowTracker, "test")]

    @hookimpl
    def watchpose_register_sinks(self):
        def make(ctx, delay_s: float = 0.0, wants_frames: bool = True):
            sink = CountingSink(ctx, delay_s, wants_frames)
            TestPlugin.sinks["count"] = sink
            return sink

        return [Registration("count", make, "test")]


class Exploding:
    """A plugin whose event hook always raises."""

    calls = 0

    @hookimpl
    def watchpose_frame_tracked(self, frame, tracking):
        Exploding.calls += 1
        raise RuntimeError("boom from a broken plugin")


def make_host() -> PluginHost:
    host = PluginHost(load=["replay"])
    host.register(TestPlugin(), "test-plugin")
    return host


def run(host, **raw):
    cfg = config_mod.from_dict(raw)
    session = Session(host, cfg, build_parts(host, cfg))
    return session.run(), session


def test_replay_to_end_counters_add_up(frames_dir):
    summary, _ = run(
        make_host(),
        session={"camera": "replay", "sinks": ["count"]},
        camera={"replay": {"path": str(frames_dir)}},
    )
    assert summary.end_reason == "end of stream"
    assert summary.captured == 25
    assert summary.processed == 25 and summary.dropped == 0
    sink = TestPlugin.sinks["count"]
    assert sink.frames == list(range(25))
    assert sink.closed is summary
    assert sink.thread.startswith("sink-")  # sinks run off the processing thread


def test_live_camera_drops_oldest_and_counts(frames_dir):
    summary, _ = run(
        make_host(),
        session={"camera": "live-test", "tracker": "slow-test", "queue_size": 2},
        camera={"live-test": {"n": 80}},
        tracker={"slow-test": {"delay_s": 0.01}},
    )
    assert summary.captured == 80
    assert summary.dropped > 0
    assert summary.captured == summary.processed + summary.dropped


def test_slow_sink_does_not_stall_tracking(frames_dir):
    t0 = time.monotonic()
    summary, _ = run(
        make_host(),
        session={"camera": "replay", "sinks": ["count"], "sink_queue_size": 2},
        camera={"replay": {"path": str(frames_dir)}},
        sink={"count": {"delay_s": 0.05}},
    )
    # processing finished long before the sink could have taken 25 frames at 50 ms each
    assert summary.processed == 25
    assert summary.sink_frames_dropped["count"] > 0
    assert len(TestPlugin.sinks["count"].frames) + summary.sink_frames_dropped["count"] == 25
    assert time.monotonic() - t0 < 25 * 0.05


def test_max_frames_ends_session(frames_dir):
    summary, _ = run(
        make_host(),
        session={"camera": "replay", "max_frames": 7},
        camera={"replay": {"path": str(frames_dir)}},
    )
    assert summary.end_reason == "max_frames 7 reached"
    assert summary.captured == summary.processed == 7


def test_raising_plugin_is_isolated_and_named(frames_dir, caplog):
    host = make_host()
    host.register(Exploding(), "exploding-plugin")
    Exploding.calls = 0
    with caplog.at_level(logging.ERROR, logger="watchpose.plugins"):
        summary, _ = run(
            host,
            session={"camera": "replay"},
            camera={"replay": {"path": str(frames_dir)}},
        )
    assert summary.end_reason == "end of stream" and summary.processed == 25
    assert Exploding.calls == 3  # disabled after three failures in a row
    assert summary.plugin_errors["exploding-plugin"] == 3
    text = caplog.text
    assert "'exploding-plugin' raised in watchpose_frame_tracked" in text
    assert "disabled for this session" in text


def test_unplugged_camera_ends_cleanly_and_sinks_close(frames_dir):
    summary, _ = run(
        make_host(),
        session={"camera": "live-test", "sinks": ["count"]},
        camera={"live-test": {"n": 50, "fail_at": 10}},
    )
    assert (
        summary.end_reason
        == "camera 'live-test' failed: device unplugged (simulated USB disconnect)"
    )
    assert summary.processed + summary.dropped == summary.captured == 10
    assert TestPlugin.sinks["count"].closed is summary


class AbortingSink(CountingSink):
    def on_frame(self, frame, result):
        if frame.index == 3:
            raise SessionAbort("disk full: 0 bytes free in /tmp/x")
        super().on_frame(frame, result)


def test_sink_abort_stops_session_with_its_message(frames_dir):
    host = make_host()

    class P:
        @hookimpl
        def watchpose_register_sinks(self):
            return [Registration("aborting", lambda ctx: AbortingSink(ctx), "test")]

    host.register(P(), "p")
    summary, _ = run(
        host,
        session={"camera": "replay", "sinks": ["aborting"]},
        camera={"replay": {"path": str(frames_dir)}},
    )
    assert summary.end_reason == "sink 'aborting': disk full: 0 bytes free in /tmp/x"
    assert summary.captured == summary.processed + summary.dropped


def test_frame_queue_policies():
    q = FrameQueue(2, drop_oldest=True)
    for i in range(5):
        assert q.put(i)
    assert q.dropped == 3 and q.get(0.01) == 3 and q.get(0.01) == 4
    b = FrameQueue(1, drop_oldest=False)
    b.put("a")
    done = threading.Event()
    threading.Thread(target=lambda: (b.put("b"), done.set()), daemon=True).start()
    assert not done.wait(0.2)  # blocked: back-pressure
    assert b.get(0.1) == "a"
    assert done.wait(1.0) and b.get(0.1) == "b"


@pytest.mark.parametrize(
    ("raw", "message"),
    [
        ({"session": {"camara": "x"}}, "unknown key 'session.camara'; valid keys in [session]:"),
        (
            {"session": {"max_frames": "ten"}},
            "session.max_frames: expected an integer, got str 'ten'",
        ),
        ({"sesion": {}}, "unknown table '[sesion]'; valid tables:"),
    ],
)
def test_config_errors_name_the_key(raw, message):
    with pytest.raises(config_mod.ConfigError) as err:
        config_mod.from_dict(raw)
    assert message in str(err.value)
    assert "\n" not in str(err.value)
