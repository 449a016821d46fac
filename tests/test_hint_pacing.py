"""Hints reach the simulated operator a fixed number of frames late, whatever the thread
timing, so a session on the simulator is reproducible (plugins/sim/hint_pacing.py)."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from edge import ConfigError, NavigationHint
from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost
from plugins.sim.hint_pacing import HintPacer


def hint(n: float) -> NavigationHint:
    return NavigationHint(1.0, np.array([0.0, 0.0, 1.0]), np.array([n, 0.0, 0.0]), 0.0, 0.0)


def test_the_operator_acts_on_the_hint_from_lag_frames_before() -> None:
    p = HintPacer(3)
    p.start()
    for j in range(10):  # the processing thread: frame j tracked, then its hint published
        p.frame_tracked(j)
        p.publish(hint(j))
    p.frame_tracked(10)
    assert p.hint_for(2) is None  # frame -1 or earlier: nothing published yet
    assert p.hint_for(5).position_m[0] == 2
    assert p.hint_for(12).position_m[0] == 9


def test_a_render_waits_for_processing_to_catch_up() -> None:
    p = HintPacer(3)
    p.start()
    p.frame_tracked(0)
    p.publish(hint(0))
    got: list[float] = []
    t = threading.Thread(target=lambda: got.append(p.hint_for(5).position_m[0]))
    t.start()
    time.sleep(0.05)
    assert not got  # frame 2 is not processed yet: the render waits
    for j in range(1, 4):
        p.frame_tracked(j)
        p.publish(hint(j))
    t.join(timeout=30)
    assert got == [2.0]  # the hint of frame 2, not the newer one of frame 3


def test_unpaced_gives_the_latest_and_stop_releases_a_waiting_render() -> None:
    p = HintPacer(3)
    p.publish(hint(7))
    assert p.hint_for(100).position_m[0] == 7  # no session: the latest hint at once
    p.start()
    out: list[object] = []
    t = threading.Thread(target=lambda: out.append(p.hint_for(50)))
    t.start()
    time.sleep(0.05)
    p.stop()  # the session ends (or the camera closes)
    t.join(timeout=30)
    assert not t.is_alive() and len(out) == 1


def test_a_lag_of_one_frame_is_refused() -> None:
    with pytest.raises(ConfigError, match="hint_lag_frames must be 0"):
        PluginHost(load=["sim"]).create(
            "camera", "sim", PluginContext(PluginHost(load=["sim"])), {"hint_lag_frames": 1}
        )
