"""All three trackers run in ``watchpose collect`` on the simulator (issue 4 "Done when").

Each tracker runs as a user runs it — a real ``watchpose collect`` process with
``--camera sim --tracker NAME --rig <that tracker's default Nestmarker>`` — and the
written dataset is checked against the simulator's ground truth, which is re-derived for
each sample's trajectory time from a second sim camera with the same options.

Tolerances were measured on this exact setup (pump-room, ``random`` static views, seed 3,
640×480, 65° FOV, sensor noise on, auto exposure off; no motion blur since the views are
static): 12 frames, 4 tracked and 3 kept per tracker, at 0.95–1.42 m (the big element about
40 px wide). Now 24 frames: since the flip margin's noise grows below 48 px
(docs/trackers.md), the AprilTag's 23 px quad at 1.25–1.46 m is refused as a label, and in
12 frames it kept one sample. Worst position error as a share of the camera–marker distance (measured
13 Dec 2026 02:03 UTC; the renderer and ``edge/markers/pose.py`` were changing, which moved these
by a few tenths of a per cent between runs): aruco 0.31 %, apriltag 1.78 % (its detected
quad is the inner 60 mm of the 100 mm tag), artoolkit 1.09 %; worst rotation error 0.87°
(apriltag), aruco 0.09°, artoolkit 0.16°. The bounds below are about 2× that; a wrong rig
size, frame or element pose breaks them by far.

Auto exposure is off because the random views jump: on view 2 the gain carried over from
the darker previous view is 1.97, the white mat clips, the black squares erode by 0.5–0.9 px
and every tracker reads the marker 3.5–4.7 % too far (44–59 mm at 1.25 m). That bias is real
(an over-exposed marker), but it is a camera effect, not a tracker error.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from edge.dataset.format import Dataset
from edge.errors import ConfigError
from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost
from edge.rig import Rig, RigElement
from plugins.sim.scene import Scene, builtin_rigs

REPO = Path(__file__).resolve().parents[1]
TRACKERS = ("aruco", "apriltag", "artoolkit")
FRAMES = 24
SIM_OPTIONS = {
    "scene": "pump-room",
    "trajectory": "random",
    "seed": 3,
    "width": 640,
    "height": 480,
    "auto_exposure": False,  # see the module doc: an over-exposed view biases depth
}
MAX_POSITION_ERROR_REL = 0.04  # of the camera–marker distance; measured worst 1.78 %
MAX_ROTATION_ERROR_DEG = 1.5  # measured worst 0.87°


def watchpose(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "edge.cli", *args],
        capture_output=True,
        text=True,
        env=dict(os.environ),
        cwd=REPO,
        timeout=240,
    )


def toml(value: object) -> str:
    """A ``--set`` value: TOML booleans are lower case."""
    return str(value).lower() if isinstance(value, bool) else str(value)


def rotation_angle_deg(q1: np.ndarray, q2: np.ndarray) -> float:
    """Angle (degrees) between two unit quaternions ``[w, x, y, z]`` (sign-agnostic)."""
    d = abs(float(np.dot(q1 / np.linalg.norm(q1), q2 / np.linalg.norm(q2))))
    return float(np.degrees(2.0 * np.arccos(min(1.0, d))))


def test_builtin_sim_rigs_equal_the_trackers_defaults() -> None:
    """The rig files the sim ships (so it never imports a tracker) are the trackers' own
    default Nestmarkers."""
    from edge.rig import nestmarker
    from plugins.apriltag.families import nested_rig
    from plugins.artoolkit.family import default_rig

    expected = {
        "aruco": nestmarker("aruco:DICT_4X4_50", "nested-aruco:DICT_4X4_50", 0),
        "apriltag": nested_rig(),
        "artoolkit": default_rig(),
    }
    files = builtin_rigs()
    assert sorted(files) == sorted(expected)
    for name, rig in expected.items():
        assert Rig.load(files[name]).to_dict() == rig.to_dict(), name


def test_plugins_json_lists_all_three_trackers() -> None:
    r = watchpose("plugins", "--json")
    assert r.returncode == 0, r.stderr
    trackers = {
        p["name"] for e in json.loads(r.stdout) for p in e["provides"] if p["kind"] == "tracker"
    }
    assert set(TRACKERS) <= trackers


@pytest.mark.parametrize("tracker", TRACKERS)
def test_collect_on_sim_tracks_and_writes_true_poses(tracker: str, tmp_path: Path) -> None:
    rig_file = builtin_rigs()[tracker]
    out = tmp_path / "ds"
    sets = [a for k, v in SIM_OPTIONS.items() for a in ("--set", f"camera.sim.{k}={toml(v)}")]
    summary = tmp_path / "summary.json"
    r = watchpose(
        "collect",
        "--camera",
        "sim",
        "--tracker",
        tracker,
        "--rig",
        str(rig_file),
        "--sink",
        "dataset",
        "--out",
        str(out),
        "--max-frames",
        str(FRAMES),
        "--summary-json",
        str(summary),
        *sets,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    stats = json.loads(summary.read_text())
    assert stats["processed"] == FRAMES, stats
    assert stats["tracked"] >= 3, stats

    ds = Dataset.open(out)
    assert len(ds) >= 2, r.stdout
    rig = Rig.load(rig_file)
    assert ds.rig is not None and ds.rig.name == rig.name

    host = PluginHost()
    cam = host.create("camera", "sim", PluginContext(host=host, rig=rig), dict(SIM_OPTIONS))
    cam.open()
    try:
        assert cam.scene.primary.rig.name == rig.name  # the sim printed the session's rig
        for rec in ds:
            s = rec.sample
            assert s.tracker == tracker
            assert s.pose_frame == "mcs"
            assert s.elements and set(s.elements) <= {e.name for e in rig.elements}
            truth = cam.truth(s.t_ns * 1e-9)["rigs"][rig.name]["camera_pose_mcs"]
            got = s.pose.as_vector("m")
            dp = float(np.linalg.norm(got[:3] - truth[:3]))
            dist = float(np.linalg.norm(truth[:3]))
            dr = rotation_angle_deg(got[3:], truth[3:])
            assert dp < MAX_POSITION_ERROR_REL * dist, (rec.index, s.elements, dist, dp)
            assert dr < MAX_ROTATION_ERROR_DEG, (rec.index, s.elements, dr)
    finally:
        cam.close()


def test_sim_rig_option_prints_the_named_rig_at_the_primary_place() -> None:
    host = PluginHost()
    aruco = Rig.load(builtin_rigs()["aruco"])
    base = Scene.load("pump-room")
    # the option wins over the session's rig
    cam = host.create(
        "camera", "sim", PluginContext(host=host, rig=aruco), {"rig": "apriltag", "frames": 1}
    )
    cam.open()
    try:
        pl = cam.scene.primary
        assert pl.rig.name == "nestmarker-apriltag"
        np.testing.assert_allclose(pl.T_world_mcs, base.primary.T_world_mcs)
        assert pl.mat_size_m == base.primary.mat_size_m  # 100 mm fits the 160 mm mat
        truth = cam.read().truth
        assert set(truth["rigs"]) == {"nestmarker-apriltag"}
        fams = {e["family"] for e in truth["elements"].values()}
        assert fams == {"apriltag:tagCustom48h12"}
    finally:
        cam.close()


def test_sim_rig_option_bad_input_gives_one_clear_error(tmp_path: Path) -> None:
    host = PluginHost()
    with pytest.raises(ConfigError, match=r"rig 'apriltg': not a built-in rig \(apriltag, "):
        host.create("camera", "sim", PluginContext(host=host), {"rig": "apriltg"})
    bad = tmp_path / "unknown-pose.json"
    rig = Rig.load(builtin_rigs()["aruco"])
    extra = RigElement("extra", "aruco:DICT_4X4_50", 5, 0.04, known=False)
    Rig(rig.name, (*rig.elements, extra)).save(bad)
    cam = host.create("camera", "sim", PluginContext(host=host), {"rig": str(bad)})
    with pytest.raises(ConfigError, match="element 'extra' has an unknown pose"):
        cam.open()


def test_with_primary_rig_grows_the_mat_for_a_wide_rig() -> None:
    scene = Scene.load("narrow-bay")
    rig = Rig.load(builtin_rigs()["aruco"])
    extra = RigElement("extra", "aruco:DICT_4X4_50", 5, 0.04, t=np.array([0.25, 0.0, 0.0]))
    wide = Rig("wide", (*rig.elements, extra))
    out = scene.with_primary_rig(wide)
    assert out.primary.rig is wide
    np.testing.assert_allclose(out.primary.T_world_mcs, scene.primary.T_world_mcs)
    # extra reaches x = 0.27 m: mat 2·0.27 + 2·0.03 = 0.60 m wide, y unchanged (0.16 m)
    assert out.primary.mat_size_m == pytest.approx((0.60, 0.16))
    assert scene.primary.rig.name == "nestmarker"  # the original scene is untouched
