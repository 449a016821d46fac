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

    def __init__(
        self, ctx, delay_s: float = 0.0, wants_frames: bool = True, hold: bool = False
    ) -> None:
        self.delay_s = delay_s
        self.wants_frames = wants_frames
        self.hold = hold  # the first frame waits until the tracker has seen every frame
        self.held_until_tracked: bool | None = None
        self.frames: list[int] = []
        self.samples: list[int] = []
        self.closed = None
        self.thread = None

    def open(self, info):
        self.info = info

    def on_frame(self, frame, result):
        self.thread = threading.current_thread().name
        if self.hold and self.held_until_tracked is None:
            # a sink that stalled tracking would keep the tracker from ever finishing
            self.held_until_tracked = CountingTracker.all_tracked.wait(30.0)
        time.sleep(self.delay_s)
        self.frames.append(frame.index)

    def on_sample(self, sample, frame):
        self.samples.append(frame.index)

    def close(self, summary):
        self.closed = summary


class LiveCamera:
    """A live source that produces frames faster than a slow tracker takes them."""

    live = True

    # set when the last frame has been read: a tracker that waits for it sees the camera
    # outrun it by the whole stream, whatever this machine's pace
    stream_read = threading.Event()

    def __init__(self, ctx, n: int = 60, fail_at: int = -1) -> None:
        self.n, self.i, self.fail_at = n, 0, fail_at
        self.intr = Intrinsics.from_fov(64, 48, 60)
        LiveCamera.stream_read.clear()

    def open(self):
        return self.intr

    def read(self):
        if self.i == self.fail_at:
            raise CameraError("device unplugged (simulated USB disconnect)")
        if self.i >= self.n:
            LiveCamera.stream_read.set()
            return None
        self.i += 1
        time.sleep(0.001)
        return Frame(np.zeros((48, 64), np.uint8), self.i * 1_000_000, None, "live", self.i)

    def close(self):
        pass


class SlowTracker:
    def __init__(self, ctx, delay_s: float = 0.01, until_stream_read: bool = False) -> None:
        self.delay_s = delay_s
        self.until_stream_read = until_stream_read

    def track(self, frame):
        from edge.types import Tracking

        if self.until_stream_read:
            LiveCamera.stream_read.wait(30.0)
        time.sleep(self.delay_s)
        return Tracking()

    def close(self):
        pass


class CountingTracker:
    """Tracks nothing; sets :attr:`all_tracked` once it has seen ``n`` frames."""

    all_tracked = threading.Event()

    def __init__(self, ctx, n: int = 25) -> None:
        self.n, self.seen = n, 0
        CountingTracker.all_tracked.clear()

    def track(self, frame):
        from edge.types import Tracking

        self.seen += 1
        if self.seen >= self.n:
            CountingTracker.all_tracked.set()
        return Tracking()

    def close(self):
        pass


class FixturePlugin:
    """Provides the test camera, tracker and sink, like a third-party plugin would. Each
    host gets its own instance, so the sinks it built (:attr:`sinks`) are its own."""

    def __init__(self) -> None:
        self.sinks: dict[str, CountingSink] = {}

    @hookimpl
    def watchpose_register_cameras(self):
        return [Registration("live-test", LiveCamera, "test")]

    @hookimpl
    def watchpose_register_trackers(self):
        return [
            Registration("slow-test", SlowTracker, "test"),
            Registration("counting-test", CountingTracker, "test"),
        ]

    @hookimpl
    def watchpose_register_sinks(self):
        def make(ctx, delay_s: float = 0.0, wants_frames: bool = True, hold: bool = False):
            sink = CountingSink(ctx, delay_s, wants_frames, hold)
            self.sinks["count"] = sink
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
    host.register(FixturePlugin(), "test-plugin")
    return host


def counting_sink(host: PluginHost) -> CountingSink:
    """The ``count`` sink the host's fixture plugin built for the last session."""
    return host.pm.get_plugin("test-plugin").sinks["count"]


def run(host, **raw):
    cfg = config_mod.from_dict(raw)
    session = Session(host, cfg, build_parts(host, cfg))
    return session.run(), session


def test_replay_to_end_counters_add_up(frames_dir):
    host = make_host()
    summary, _ = run(
        host,
        session={"camera": "replay", "sinks": ["count"], "sink_queue_size": 32},
        camera={"replay": {"path": str(frames_dir)}},
    )
    assert summary.end_reason == "end of stream"
    assert summary.captured == 25
    assert summary.processed == 25 and summary.dropped == 0
    sink = counting_sink(host)
    assert sink.frames == list(range(25))  # the sink queue holds them all: none dropped
    assert sink.closed is summary
    assert sink.thread.startswith("sink-")  # sinks run off the processing thread


def test_live_camera_drops_oldest_and_counts(frames_dir):
    summary, _ = run(
        make_host(),
        session={"camera": "live-test", "tracker": "slow-test", "queue_size": 2},
        camera={"live-test": {"n": 80}},
        tracker={"slow-test": {"delay_s": 0.0, "until_stream_read": True}},
    )
    assert summary.captured == 80
    # the tracker held its first frame until the camera had read all 80: at most the
    # held frame and a full queue (2) were not dropped
    assert summary.dropped >= 80 - 3
    assert summary.captured == summary.processed + summary.dropped


def test_slow_sink_does_not_stall_tracking(frames_dir):
    host = make_host()
    summary, _ = run(
        host,
        session={
            "camera": "replay",
            "tracker": "counting-test",
            "sinks": ["count"],
            "sink_queue_size": 2,
        },
        camera={"replay": {"path": str(frames_dir)}},
        sink={"count": {"hold": True}},
    )
    # the sink held its first frame until the tracker had tracked all 25: tracking went on
    # while the sink was stuck, and the frames it could not queue were dropped, not waited for
    sink = counting_sink(host)
    assert sink.held_until_tracked is True
    assert summary.processed == 25
    assert summary.sink_frames_dropped["count"] >= 25 - 3
    assert len(sink.frames) + summary.sink_frames_dropped["count"] == 25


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
    host = make_host()
    summary, _ = run(
        host,
        session={"camera": "live-test", "sinks": ["count"]},
        camera={"live-test": {"n": 50, "fail_at": 10}},
    )
    assert (
        summary.end_reason
        == "camera 'live-test' failed: device unplugged (simulated USB disconnect)"
    )
    assert summary.processed + summary.dropped == summary.captured == 10
    assert counting_sink(host).closed is summary


class AbortingSink(CountingSink):
    def on_frame(self, frame, result):
        if frame.index >= 3:  # frame 3 itself may be dropped on a loaded machine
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


class ReadCloseWatcher:
    """A camera whose ``read`` takes a while and which records a ``close`` that comes
    while a ``read`` is still under way (what crashed OpenCV's ``VideoCapture``)."""

    live = False

    def __init__(self, ctx, read_s: float = 0.05) -> None:
        self.read_s = read_s
        self.reading = threading.Event()
        self.closed_during_read = False
        self.closed = False
        self.i = 0

    def open(self):
        return Intrinsics.from_fov(64, 48, 60)

    def read(self):
        self.reading.set()
        time.sleep(self.read_s)
        self.i += 1
        self.reading.clear()
        return Frame(np.zeros((48, 64), np.uint8), self.i * 1_000_000, None, "watch", self.i)

    def close(self):
        self.closed_during_read |= self.reading.is_set()
        self.closed = True


class OpenRefusingSink(CountingSink):
    """A sink that refuses to open, as the dataset sink refuses a folder that is taken."""

    def open(self, info):
        raise config_mod.ConfigError("sink 'refusing': the folder is taken")


def _host_with(**registrations) -> tuple[PluginHost, dict]:
    """A host with in-process cameras / sinks; ``built`` collects what the factories made."""
    built: dict = {}

    def keep(name, cls):
        def make(ctx, **opts):
            built[name] = cls(ctx, **opts)
            return built[name]

        return make

    class P:
        @hookimpl
        def watchpose_register_cameras(self):
            return [Registration(n, keep(n, c), "test") for n, c in registrations.items()
                    if n.startswith("cam")]  # fmt: skip

        @hookimpl
        def watchpose_register_sinks(self):
            return [Registration(n, keep(n, c), "test") for n, c in registrations.items()
                    if not n.startswith("cam")]  # fmt: skip

    host = make_host()
    host.register(P(), "p")
    return host, built


def test_a_sink_that_refuses_to_open_ends_the_session_before_capture():
    """Issue 9: the sink's own error comes out (not ``cannot join thread before it is
    started``), the sinks already open are closed, the camera is closed, no frame read."""
    host, built = _host_with(cam=ReadCloseWatcher, refusing=OpenRefusingSink)
    cfg = config_mod.from_dict({"session": {"camera": "cam", "sinks": ["count", "refusing"]}})
    session = Session(host, cfg, build_parts(host, cfg))
    with pytest.raises(config_mod.ConfigError, match="the folder is taken"):
        session.run()
    assert built["cam"].closed and built["cam"].i == 0
    assert counting_sink(host).closed is session.summary  # opened before: closed again
    assert session.summary.end_reason == "not started: sink 'refusing': the folder is taken"
    assert not [t for t in threading.enumerate() if t.name == "capture"]


class FailingTracker:
    """Raises on every frame, as a tracker does on frames without intrinsics."""

    def __init__(self, ctx) -> None:
        pass

    def track(self, frame):
        raise ValueError("the frame has no intrinsics")

    def close(self):
        pass


def test_the_camera_is_closed_only_after_its_last_read(frames_dir):
    """Issue 9's segfault: the processing thread ends the session (here after ten tracker
    failures in a row) while the capture thread is inside ``read``; the loop must wait for
    that read before it closes the camera."""

    class P:
        @hookimpl
        def watchpose_register_trackers(self):
            return [Registration("failing", FailingTracker, "test")]

    host, built = _host_with(cam=ReadCloseWatcher)
    host.register(P(), "failing-tracker")
    cfg = config_mod.from_dict({"session": {"camera": "cam", "tracker": "failing"}})
    summary = Session(host, cfg, build_parts(host, cfg)).run()
    assert summary.end_reason.startswith("tracker 'failing' failed 10 frames in a row")
    assert built["cam"].closed and not built["cam"].closed_during_read
    assert summary.captured == summary.processed + summary.dropped


class DiskSink(CountingSink):
    """Counts 1 kB per frame it takes in ``bytes_written``, as a file-writing sink would."""

    def __init__(self, ctx, **kw) -> None:
        super().__init__(ctx, **kw)
        self.bytes_written = 0

    def on_frame(self, frame, result):
        super().on_frame(frame, result)
        self.bytes_written += 1000


def test_status_line_gives_the_total_eta_and_disk(frames_dir, caplog):
    """With ``max_frames`` the status line reads ``frames 12/20 (… fps, ETA 3 s)`` and
    estimates the disk the whole session takes from what the sinks wrote so far."""
    host, _ = _host_with(disk=DiskSink)
    cfg = config_mod.from_dict(
        {
            "session": {"camera": "replay", "tracker": "slow-test", "sinks": ["disk"],
                        "max_frames": 20, "status_interval_s": 0.05, "sink_queue_size": 32},
            "camera": {"replay": {"path": str(frames_dir)}},
            "tracker": {"slow-test": {"delay_s": 0.02}},
        }
    )  # fmt: skip
    with caplog.at_level(logging.INFO, logger="watchpose.loop"):
        summary = Session(host, cfg, build_parts(host, cfg)).run()
    assert summary.processed == 20
    lines = [r.getMessage() for r in caplog.records if r.getMessage().startswith("frames ")]
    assert lines, caplog.text
    for line in lines:
        done, total = map(int, line.split()[1].split("/"))
        assert total == 20 and 0 < done <= 20
        assert ", ETA " in line and line.split(", ETA ")[1].split(")")[0].endswith(" s")
        if "disk " in line:  # kB so far and about kB per frame at the end
            assert "by the end" in line, line
    assert any("disk " in line for line in lines), lines
