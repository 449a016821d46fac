"""Live view and recorder: capture-to-display latency in Chromium, CPU cost per frame.

**Latency** (1280×720, loopback): a live camera replays pre-rendered simulator frames at
``--fps``, stamping each with ``time.monotonic_ns()`` as it is captured; the session runs
the aruco tracker, the collection processor and the ``live-view`` sink; headless Chromium
(Debian's, as in the tests) shows the page. For every frame the page draws it records when
it arrived, was drawn and the next animation frame (``window.__liveview.stats``); the
server's ``hello`` gives the monotonic→Unix offset, so latency = shown − captured on one
clock. Reported: median and 95th percentile, and where the time goes.

**CPU** per frame (``time.process_time`` of this process, all threads; the browser is
another process): the same frames from a non-live camera through aruco + the collection
processor, ``--frames`` per run, without extra sinks (baseline), with the live view (a
page connected: overlay drawn per frame, JPEG per frame shown), with the MCAP recorder
as JPEG and as lossless PNG. Runs are interleaved ``--repeat`` times; medians.

    .venv/bin/python -m bench.bench_liveview [--seconds 20] [--fps 30] [--frames 200] [--repeat 3]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, ClassVar, cast

import numpy as np

from edge.cli.collect import build_session
from edge.host import config as config_mod
from edge.host.hookspecs import PluginContext, Registration, hookimpl
from edge.host.registry import PluginHost
from edge.types import Frame

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from browser import chromium  # (the tests' Chromium launcher, same flags)

from edge.cli.startup import register_config_sections
from edge.host.loop import Session
from edge.types import Intrinsics

W, H = 1280, 720


def render_frames(n: int) -> tuple[list[np.ndarray], Intrinsics]:
    """``n`` simulator frames at 1280×720 (random views of the Nestmarker) and intrinsics."""
    host = PluginHost(load=["sim", "aruco"])
    cam = host.create("camera", "sim", PluginContext(host),
                      {"width": W, "height": H, "trajectory": "random", "seed": 3,
                       "auto_exposure": False})  # fmt: skip
    intr = cam.open()
    frames = [cam.read().image.copy() for _ in range(n)]
    cam.close()
    return frames, intr


class Frames:
    images: ClassVar[list[np.ndarray]] = []
    intrinsics: Intrinsics | None = None
    go = threading.Event()


class LiveCamera:
    """Pre-rendered frames at ``fps``, stamped on the monotonic clock at capture."""

    live = True

    def __init__(self, ctx: PluginContext, fps: float = 30.0) -> None:
        self.period = 1.0 / fps
        self.i = 0
        self.next_t = 0.0

    def open(self) -> Intrinsics:
        self.next_t = time.monotonic()
        assert Frames.intrinsics is not None  # set by main() before any session
        return Frames.intrinsics

    def read(self) -> Frame | None:
        delay = self.next_t - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        self.next_t += self.period
        img = Frames.images[self.i % len(Frames.images)]
        self.i += 1
        return Frame(img, time.monotonic_ns(), Frames.intrinsics, "bench", self.i)

    def close(self) -> None:
        pass


class MemoryCamera:
    """``frames`` pre-rendered frames as fast as the loop takes them, after ``Frames.go``."""

    live = False

    def __init__(self, ctx: PluginContext, frames: int = 200) -> None:
        self.n = frames
        self.i = 0

    def open(self) -> Intrinsics:
        assert Frames.intrinsics is not None  # set by main() before any session
        return Frames.intrinsics

    def read(self) -> Frame | None:
        Frames.go.wait()
        if self.i >= self.n:
            return None
        img = Frames.images[self.i % len(Frames.images)]
        self.i += 1
        return Frame(img, self.i * 33_333_333, Frames.intrinsics, "bench", self.i)

    def close(self) -> None:
        pass


class BenchCameras:
    @hookimpl
    def watchpose_register_cameras(self) -> list[Registration]:
        return [Registration("bench-live", LiveCamera), Registration("bench-memory", MemoryCamera)]


def make_session(
    camera: str, sinks: list[str], extra: list[str], out: Path, tracker: str = "aruco"
) -> Session:
    host = PluginHost(load=["aruco", "live-view", "mcap", "dataset"])
    host.register(BenchCameras(), "bench")
    flags: dict[str, Any] = {
        "session.camera": camera,
        "session.tracker": tracker,
        "session.sinks": sinks,
        "session.out": str(out),
    }
    cfg = config_mod.load(
        overrides=["sink.live-view.port=0", "sink.live-view.video=false",
                   "session.status_interval_s=1000000.0", *extra],
        **flags,
    )  # fmt: skip
    return build_session(host, cfg)


def start(session: Session) -> tuple[threading.Thread, dict[str, Any]]:
    out: dict[str, Any] = {}
    t = threading.Thread(target=lambda: out.update(summary=session.run()), daemon=True)
    t.start()
    return t, out


def wait_url(sink: Any, timeout: float = 30.0) -> str:
    deadline = time.monotonic() + timeout
    while sink.station is None or not sink.station.server._thread.is_alive():
        if time.monotonic() > deadline:
            raise RuntimeError("the live view did not start")
        time.sleep(0.02)
    return cast("str", sink.url)


def pct(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, round(q * (len(s) - 1)))]


def latency(page: Any, seconds: float, fps: float, tmp: Path, tracker: str, queue: int) -> None:
    session = make_session(
        "bench-live",
        ["live-view"],
        [f"camera.bench-live.fps={fps}", f"session.queue_size={queue}"],
        tmp,
        tracker=tracker,
    )
    sink = session.parts.sinks["live-view"]
    thread, out = start(session)
    page.goto(wait_url(sink))
    page.wait_for_function("() => window.__liveview.frames >= 10", timeout=30_000)
    page.evaluate("() => { window.__liveview.stats.length = 0; }")  # warm-up over
    time.sleep(seconds)
    stats = page.evaluate("() => window.__liveview.stats")
    offset_ms = page.evaluate("() => window.__liveview.hello.mono_to_unix_ns") / 1e6
    session.stop("bench over")
    thread.join(30)
    s = out["summary"]
    cap = [st["t_ns"] / 1e6 + offset_ms for st in stats]
    lat = [st["shown_ms"] - c for st, c in zip(stats, cap)]
    steps = {
        "capture → sink": [st["received_unix_ns"] / 1e6 - c for st, c in zip(stats, cap)],
        "sink → JPEG encoded": [(st["encoded_unix_ns"] - st["received_unix_ns"]) / 1e6 for st in stats],
        "encoded → in the browser": [st["recv_ms"] - st["encoded_unix_ns"] / 1e6 for st in stats],
        "in the browser → drawn": [st["drawn_ms"] - st["recv_ms"] for st in stats],
        "drawn → next animation frame": [st["shown_ms"] - st["drawn_ms"] for st in stats],
    }  # fmt: skip
    what = f"{tracker} + collection + overlay" if tracker else "no tracker (the live view alone)"
    print(
        f"latency capture → display, {W}x{H} at {fps:g} fps, {what}, capture queue {queue}, "
        f"{seconds:g} s, loopback"
    )
    print(f"  frames captured {s.captured}, processed {s.processed}, shown {len(stats)} "
          f"({len(stats) / seconds:.1f}/s); dropped at capture {s.dropped}")  # fmt: skip
    print(f"  latency: median {statistics.median(lat):.1f} ms, p95 {pct(lat, 0.95):.1f} ms "
          f"(target ≤ 50 ms median)")  # fmt: skip
    for name, v in steps.items():
        print(f"    {name:30s} median {statistics.median(v):6.1f} ms, p95 {pct(v, 0.95):6.1f} ms")


VARIANTS = {
    "baseline (no extra sink)": ([], []),
    "+ live-view (page open)": (["live-view"], []),
    "+ mcap JPEG": (["mcap"], ["sink.mcap.image_format='jpeg'"]),
    "+ mcap PNG (lossless)": (["mcap"], ["sink.mcap.image_format='png'"]),
}


def cpu_run(page: Any, name: str, frames: int, tmp: Path) -> tuple[float, int, int]:
    sinks, extra = VARIANTS[name]
    out_dir = tmp / f"run-{time.monotonic_ns()}"
    session = make_session("bench-memory", sinks, [f"camera.bench-memory.frames={frames}", *extra],
                           out_dir)  # fmt: skip
    Frames.go.clear()
    thread, out = start(session)
    hub = None
    if "live-view" in sinks:
        sink: Any = session.parts.sinks["live-view"]  # the LiveViewSink (its station)
        page.goto(wait_url(sink))
        hub = sink.station.hub
        while hub.clients < 1:
            time.sleep(0.01)
        shown0 = hub.frames_encoded
    c0 = time.process_time()
    Frames.go.set()
    thread.join()
    cpu = time.process_time() - c0
    s = out["summary"]
    assert s.processed == frames, s.to_dict()
    shown = 0 if hub is None else hub.frames_encoded - shown0  # JPEGs sent to the page
    size = sum(p.stat().st_size for p in out_dir.glob("*.mcap"))
    return cpu / frames * 1e3, shown, size


def main() -> None:
    register_config_sections()  # the wings' config tables, as `watchpose` starts
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--only", choices=["latency", "cpu"])
    ap.add_argument("--tracker", default="aruco", help="tracker of the latency run ('' = none)")
    ap.add_argument("--queue", type=int, default=2, help="capture queue of the latency run")
    args = ap.parse_args()
    Frames.images, Frames.intrinsics = render_frames(30)
    with (
        tempfile.TemporaryDirectory() as td,
        chromium(viewport={"width": 1400, "height": 1000}) as ctx,
    ):
        tmp = Path(td)
        page = ctx.new_page()
        if args.only in (None, "latency"):
            latency(page, args.seconds, args.fps, tmp, args.tracker, args.queue)
        if args.only in (None, "cpu"):
            per: dict[str, list[float]] = {k: [] for k in VARIANTS}
            sizes: dict[str, list[int]] = {k: [] for k in VARIANTS}
            for _ in range(args.repeat):
                for name in VARIANTS:
                    ms, shown, size = cpu_run(page, name, args.frames, tmp)
                    per[name].append(ms)
                    sizes[name].append(size)
                    if shown:
                        print(f"  ({name}: {shown} of {args.frames} frames encoded for the page)")
                page.goto("about:blank")
            base = statistics.median(per["baseline (no extra sink)"])
            print(f"CPU per frame, {W}x{H}, aruco + collection, {args.frames} frames x "
                  f"{args.repeat} runs (medians; process CPU, all threads)")  # fmt: skip
            for name, v in per.items():
                m = statistics.median(v)
                extra = f"  +{m - base:6.2f} ms" if name != "baseline (no extra sink)" else ""
                size_med = statistics.median(sizes[name])
                mb = f"  file {size_med / args.frames / 1e3:.0f} kB/frame" if size_med else ""
                print(
                    f"  {name:28s} {m:7.2f} ms{extra}{mb}   runs: "
                    + ", ".join(f"{x:.2f}" for x in v)
                )


if __name__ == "__main__":
    main()
