"""The live view in a real browser (headless Chromium, phone emulation) against a
simulator collection session: frames arrive and update, coverage rises, a tap on Pause
stops the kept counter while frames go on, a double tap on Stop ends the session; the
screenshot is the one docs/liveview.md shows (``WATCHPOSE_DOCS_IMG=1`` writes it to
docs/img/liveview-phone.jpg)."""

from __future__ import annotations

import os
import shutil
import threading
from pathlib import Path

from browser import chromium

from edge.cli.collect import build_session
from edge.host import config as config_mod
from edge.host.registry import PluginHost

DOCS_IMG = Path(__file__).resolve().parents[1] / "docs" / "img" / "liveview-phone.jpg"
PHONE = {
    "viewport": {"width": 390, "height": 844},
    "device_scale_factor": 1,
    "is_mobile": True,
    "has_touch": True,
}


def start_session(tmp_path):
    host = PluginHost(load=["sim", "aruco", "live-view"])
    cfg = config_mod.load(
        overrides=[
            'camera.sim.trajectory="random"',
            "camera.sim.seed=3",
            "camera.sim.width=640",
            "camera.sim.height=480",
            "camera.sim.auto_exposure=false",
            "collect.lambdas=[0.1]",
            "sink.live-view.port=0",
            "sink.live-view.video=false",
        ],
        **{
            "session.camera": "sim",
            "session.tracker": "aruco",
            "session.sinks": ["live-view"],
            "session.max_frames": 2000,
        },
    )
    session = build_session(host, cfg)
    sink = session.parts.sinks["live-view"]
    out: dict = {}
    thread = threading.Thread(target=lambda: out.update(summary=session.run()), daemon=True)
    thread.start()
    return session, sink, thread, out


def number(page, sel: str) -> int:
    return int(page.inner_text(sel))


def test_live_view_page_in_chromium(tmp_path):
    session, sink, thread, out = start_session(tmp_path)
    try:
        assert sink.url is not None
        with chromium(**PHONE) as ctx:
            page = ctx.new_page()
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(sink.url)
            # frames arrive and the image and counters update
            page.wait_for_function("() => window.__liveview.frames >= 3", timeout=20_000)
            f0 = number(page, "#frames")
            page.wait_for_function(
                f"() => Number(document.getElementById('frames').textContent) > {f0}",
                timeout=10_000,
            )
            assert page.evaluate("document.getElementById('frame').width") == 640
            # coverage rises (the first kept viewpoints cover targets of their ball)
            page.wait_for_function(
                "() => [...document.querySelectorAll('.shell')].some(r => Number(r.dataset.coverage) > 0)",
                timeout=40_000,
            )
            assert number(page, "#kept") >= 1
            page.wait_for_function(
                "() => document.querySelector('#balls canvas') !== null", timeout=5000
            )
            # a tap on Pause (touch, phone emulation): acknowledged, then nothing is kept
            page.tap("#pause")
            page.wait_for_function(
                "() => window.__liveview.acks.some(a => a.name === 'pause' && a.ok)", timeout=10_000
            )
            # the counters shown with the ack may predate it by one status update: take
            # them once frames processed after the pause have been reported
            after_ack = number(page, "#frames")
            page.wait_for_function(
                f"() => Number(document.getElementById('frames').textContent) >= {after_ack + 2}",
                timeout=20_000,
            )
            kept, frames = number(page, "#kept"), number(page, "#frames")
            page.wait_for_function(
                f"() => Number(document.getElementById('frames').textContent) >= {frames + 8}",
                timeout=20_000,
            )
            assert number(page, "#kept") == kept, "kept samples while paused"
            assert "paused" in page.inner_text("#ack")
            shot = tmp_path / "liveview-phone.jpg"
            page.screenshot(path=str(shot), type="jpeg", quality=70, full_page=True)
            assert 10_000 < shot.stat().st_size < 300_000
            if os.environ.get("WATCHPOSE_DOCS_IMG"):
                shutil.copy(shot, DOCS_IMG)
            # Stop needs a second tap (no dialog on a phone); the session then ends
            page.tap("#stop")
            assert page.inner_text("#stop") == "tap again"  # armed, nothing sent yet
            page.tap("#stop")
            page.wait_for_selector("#ended:not(.hidden)", timeout=20_000)
            assert "stopped by command" in page.inner_text("#ended")
            assert not errors, errors
        thread.join(timeout=30)
        summary = out["summary"]
        assert summary.end_reason.startswith("stopped by command from web")
        names = [c["command"] for c in summary.extra["commands"]]
        assert names == ["pause", "stop"]
    finally:
        session.stop("test over")
        thread.join(timeout=30)
