"""The nested ArUco Nestmarker tracked without a gap on a simulated approach from 3 m to 5 cm.

Issue 4 "Done when": "the nested marker is tracked continuously across the near/far
handoff in a simulated approach from 3 m to 5 cm". A ``scripted`` sim trajectory (waypoint
file, ``frame = "mcs"``) comes from 3 m at 30° off the marker normal down to 5 cm above
the marker, 6° off the normal (roughly fronto-parallel), always looking at the MCS origin;
the waypoints' distances shrink geometrically so the handoff zone gets as many frames as
the far range. Frames are sharp (no motion blur; noise and auto exposure on) at
1024×768 with the 65° FOV; the default ``aruco`` tracker (nested ArUco, 100 mm outer /
40 mm inner, DICT_4X4_50 id 0) runs on every frame.

Measured with this file (see ``docs/trackers.md``, "On the simulator"): the rig pose is
found on all 36 frames; ``big`` alone from 3.0 m to 1.88 m, both elements from 1.67 m to
0.127 m, ``small`` alone from 0.113 m to 0.050 m (the 100 mm square no longer fits the 51°
vertical field). Every reliable rig pose is within 0.62 % of the distance and 0.32°, within
0.12 mm and 0.09° below 0.2 m; the first frame at 3 m was sometimes flipped, then flagged
unreliable (see the last test). The bounds are about 3× the measured worst values.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from edge.collection.gates import GateLimits
from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost
from edge.types import CameraPose
from plugins.sim.camera import SimCamera
from plugins.sim.scene import Scene
from plugins.sim.trajectory import make_trajectory

FAR_M = 3.0
NEAR_M = 0.05
N_WAYPOINTS = 36
FAR_TILT_DEG = 30.0
NEAR_TILT_DEG = 6.0
AZIMUTH_DEG = -90.0  # the camera comes from the MCS −y side: the marker reads upright

SCENE_TOML = """
name = "approach"
description = "A Nestmarker on an open floor; the object stands well away"
ambient = 0.45
seed = 4
[reference]
position_m = [1.2, 1.2, 0.3]
[bounds]
min_m = [-3.9, -3.9, 0.0]
max_m = [3.9, 3.9, 3.9]
[floor]
size_m = [8.0, 8.0]
colour = "#8a8a84"
texture = "concrete"
[[parts]]
name = "object"
shape = "box"
size_m = [0.3, 0.3, 0.6]
position_m = [1.2, 1.2, 0.3]
colour = "#3b6ea8"
[[rigs]]
kind = "nestmarker"
position_m = [0.0, 0.0]
yaw_deg = 0.0
"""


def approach_waypoints(path: Path) -> list[float]:
    """Write the waypoint file (TOML, MCS frame, 1 s apart); return the distances (m)."""
    lines = ['frame = "mcs"']
    dists = []
    for k in range(N_WAYPOINTS):
        s = k / (N_WAYPOINTS - 1)
        d = FAR_M * (NEAR_M / FAR_M) ** s
        tilt = math.radians(FAR_TILT_DEG + (NEAR_TILT_DEG - FAR_TILT_DEG) * s)
        az = math.radians(AZIMUTH_DEG)
        p = d * np.array(
            [math.sin(tilt) * math.cos(az), math.sin(tilt) * math.sin(az), math.cos(tilt)]
        )
        dists.append(d)
        lines += [
            "[[waypoint]]",
            f"t = {float(k)}",
            f"position = [{p[0]:.6f}, {p[1]:.6f}, {p[2]:.6f}]",
            "look_at = [0.0, 0.0, 0.0]",
        ]
    # a last pause at the nearest point, so the frame at t = N − 1 is delivered
    lines += ["[[waypoint]]", f"t = {float(N_WAYPOINTS)}", lines[-2], lines[-1]]
    path.write_text("\n".join(lines) + "\n")
    return dists


def pose_error(got: CameraPose, truth: np.ndarray) -> tuple[float, float]:
    """(position error m, rotation error deg) of a camera pose against a truth 7-vector."""
    dp = float(np.linalg.norm(got.position - truth[:3]))
    q1 = got.quaternion / np.linalg.norm(got.quaternion)
    q2 = truth[3:] / np.linalg.norm(truth[3:])
    dr = float(np.degrees(2.0 * np.arccos(min(1.0, abs(float(q1 @ q2))))))
    return dp, dr


@pytest.fixture(scope="module")
def approach(tmp_path_factory: pytest.TempPathFactory) -> list[dict]:
    """Run the approach once; per frame: distance, elements, rig / element pose errors."""
    tmp = tmp_path_factory.mktemp("approach")
    (tmp / "approach.toml").write_text(SCENE_TOML)
    approach_waypoints(tmp / "path.toml")
    scene = Scene.load(tmp / "approach.toml")
    host = PluginHost()
    ctx = PluginContext(host=host)
    trajectory = make_trajectory(
        "scripted",
        scene.layout(),
        seed=1,
        path=str(tmp / "path.toml"),
        fps=1.0,
        margin_m=0.02,
        swing_rate_hz=0.0,  # a hand swing pans the marker out of view: not an approach
    )
    cam = SimCamera.with_scene(
        ctx, scene, trajectory, trajectory="scripted", motion_blur=False, seed=1
    )
    tracker = host.create("tracker", "aruco", ctx, {})
    rig = scene.primary.rig
    cam.open()
    rows = []
    try:
        while (frame := cam.read()) is not None:
            truth = frame.truth["rigs"][rig.name]["camera_pose_mcs"]
            tr = tracker.track(frame)
            row: dict = {
                "index": frame.index,
                "distance_m": float(np.linalg.norm(truth[:3])),
                "elements": tuple(tr.rig_pose.elements) if tr.rig_pose else (),
                "rig_err": pose_error(tr.rig_pose.camera_pose(), truth) if tr.rig_pose else None,
                "reliability": tr.rig_pose.reliability if tr.rig_pose else 0.0,
            }
            for ob in tr.observations:
                if ob.element in ("big", "small"):
                    # both elements are concentric with the MCS: T_cam←element = T_cam←MCS
                    pose = CameraPose.from_cam_marker(ob.R, ob.t)
                    row[f"{ob.element}_err"] = pose_error(pose, truth)
                    row[f"{ob.element}_pose"] = pose
            rows.append(row)
    finally:
        cam.close()
    for r in rows:  # the per-frame table behind the docs' figures (pytest -s shows it)
        errs = " ".join(
            f"{k}={r[k][0] * 1e3:.2f}mm/{r[k][1]:.2f}deg"
            for k in ("rig_err", "big_err", "small_err")
            if r.get(k)
        )
        print(f"{r['index']:3d} {r['distance_m']:.3f} m {'+'.join(r['elements']):10s} {errs}")
    return rows


def phase(elements: tuple[str, ...]) -> int:
    """0 = big only, 1 = both, 2 = small only."""
    return {("big",): 0, ("big", "small"): 1, ("small",): 2}[tuple(sorted(elements))]


def test_tracked_on_every_frame_from_3_m_to_5_cm(approach: list[dict]) -> None:
    assert len(approach) == N_WAYPOINTS
    assert approach[0]["distance_m"] == pytest.approx(FAR_M, rel=0.02)
    assert approach[-1]["distance_m"] == pytest.approx(NEAR_M, rel=0.05)
    gaps = [(r["index"], round(r["distance_m"], 3)) for r in approach if not r["elements"]]
    assert gaps == []


def test_handoff_goes_big_then_both_then_small(approach: list[dict]) -> None:
    phases = [phase(r["elements"]) for r in approach]
    assert phases == sorted(phases), phases  # never back: big → both → small
    assert set(phases) == {0, 1, 2}
    both = [r["distance_m"] for r in approach if phase(r["elements"]) == 1]
    # the big element leaves the field below ~0.11 m (100 mm vs a 0.956·d tall view)
    assert min(both) < 0.15 and max(both) > 0.5, both


def test_both_elements_agree_in_the_near_handoff_zone(approach: list[dict]) -> None:
    """Where the big element is about to leave the view (both seen, d ≤ 0.5 m), the
    big-only and the small-only camera poses agree with each other and with the truth.
    Measured worst (12 frames, 0.46–0.127 m): separation 0.22 % of the distance, big
    0.09 % / 0.05°, small 0.27 % / 0.16° from the truth."""
    zone = [r for r in approach if phase(r["elements"]) == 1 and r["distance_m"] <= 0.5]
    assert len(zone) >= 8
    for r in zone:
        d = r["distance_m"]
        sep = float(np.linalg.norm(r["big_pose"].position - r["small_pose"].position))
        assert sep < 0.01 * d, (r["index"], d, sep)
        assert r["big_err"][0] < 0.005 * d and r["big_err"][1] < 0.3, (r["index"], d, r)
        assert r["small_err"][0] < 0.01 * d and r["small_err"][1] < 0.6, (r["index"], d, r)


def test_rig_pose_error_bounded_along_the_approach(approach: list[dict]) -> None:
    """Every rig pose the collection gates would accept (reliability ≥ the default
    ``min_reliability``) is within 2 % of the distance and 1°, and within 0.5 mm and 0.3°
    below 0.2 m; from 2.5 m in, every frame is that reliable.

    Measured worst (reliable frames): 0.62 % and 0.32° (18.5 mm at 3 m when frame 0 is
    right), 0.12 mm and 0.09° below 0.2 m. Frame 0 (3 m, 30° off the normal, the big element
    ~27 px, no temporal history yet) came out on the wrong branch of the planar ambiguity
    (≈ 3 m / 59°) in some states of ``edge/markers/pose.py`` during this round, and then with
    reliability 0.38: the gates reject it.
    """
    gate = GateLimits().min_reliability
    for r in approach:
        d = r["distance_m"]
        dp, dr = r["rig_err"]
        if d <= 2.5:
            assert r["reliability"] >= gate, (r["index"], d, r["reliability"])
        if r["reliability"] < gate:
            continue
        assert dp < 0.02 * d and dr < 1.0, (r["index"], d, r["elements"], dp, dr)
        if d < 0.2:
            assert dp < 0.0005 and dr < 0.3, (r["index"], d, r["elements"], dp, dr)
