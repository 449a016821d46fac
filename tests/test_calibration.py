"""Object calibration: reference points triangulated within 1 mm on synthetic views."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from edge import geometry
from edge.collection.object_calibration import (
    CalibrationView,
    ObjectCalibration,
    calibrate,
    object_frame,
    triangulate_points,
)
from edge.errors import InputError
from edge.types import CameraPose, Intrinsics

INTR = Intrinsics(
    K=[[900.0, 0, 640.0], [0, 900.0, 360.0], [0, 0, 1]],
    dist=[-0.08, 0.03, 0.0005, -0.0003, 0.0],
    size=(1280, 720),
)
# reference points of an object standing next to the marker (MCS, metres)
TRUTH = {
    "base_left": np.array([0.20, -0.10, 0.00]),
    "base_right": np.array([0.45, -0.10, 0.00]),
    "top_back": np.array([0.30, 0.15, 0.35]),
    "flange": np.array([0.38, 0.02, 0.22]),
}


def view_from(eye, noise_px: float, rng: np.random.Generator) -> CalibrationView:
    R_wc = geometry.look_at(np.asarray(eye, float), np.array([0.3, 0.0, 0.1]))
    R, t = R_wc.T, -R_wc.T @ np.asarray(eye, float)
    rvec, _ = cv2.Rodrigues(R)
    pts = {}
    for name, X in TRUTH.items():
        px, _ = cv2.projectPoints(X.reshape(1, 3), rvec, t.reshape(3, 1), INTR.K, INTR.dist)
        pts[name] = tuple(px.reshape(2) + rng.normal(0.0, noise_px, 2))
    return CalibrationView(R=R, t=t, intrinsics=INTR, points_px=pts)


@pytest.mark.parametrize("n_views", [2, 4])
def test_triangulated_points_within_1mm(n_views: int) -> None:
    rng = np.random.default_rng(n_views)
    eyes = [(1.0, -0.6, 0.8), (-0.3, -0.9, 0.9), (0.9, 0.7, 1.0), (-0.2, 0.8, 0.7)]
    # σ = 0.2 px: what sub-pixel corner refinement reaches on sharp frames
    views = [view_from(e, 0.2, rng) for e in eyes[:n_views]]
    tri = triangulate_points(views)
    assert {p.name for p in tri} == set(TRUTH)
    for p in tri:
        err_mm = 1000 * np.linalg.norm(p.position_m - TRUTH[p.name])
        assert err_mm < 1.0, (p.name, err_mm)
        assert p.rms_px < 1.0 and p.n_views == n_views and p.ray_angle_rad > 0.3


def test_exact_views_are_exact() -> None:
    views = [view_from(e, 0.0, np.random.default_rng(0)) for e in [(1, -0.5, 0.8), (-0.4, -1, 1)]]
    for p in triangulate_points(views):
        assert np.allclose(p.position_m, TRUTH[p.name], atol=1e-9)


def test_object_frame_and_round_trip(tmp_path) -> None:
    views = [view_from(e, 0.2, np.random.default_rng(1)) for e in [(1, -0.5, 0.8), (-0.4, -1, 1)]]
    calib = calibrate(views, origin="base_left", x_point="base_right", plane_point="top_back")
    R = calib.R_mcs_object
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.linalg.det(R) > 0
    assert np.allclose(R[:, 0], [1, 0, 0], atol=1e-2)  # base_left → base_right is MCS +x
    assert np.allclose(calib.t_mcs_object, TRUTH["base_left"], atol=1e-3)
    assert np.allclose(calib.ball_centre_object, 0.0)
    path = tmp_path / "object.json"
    calib.save(path)
    back = ObjectCalibration.load(path)
    assert np.allclose(back.R_mcs_object, R) and set(back.points) == set(TRUTH)
    # a camera pose moves into the object frame consistently
    pose = CameraPose(np.array([0.5, -0.7, 0.9]), geometry.quat_from_matrix(geometry.look_at(
        np.array([0.5, -0.7, 0.9]), np.zeros(3))))  # fmt: skip
    obj = back.to_object(pose)
    assert np.allclose(R @ obj.position + back.t_mcs_object, pose.position)
    assert np.allclose(R @ obj.rotation_world_cam(), pose.rotation_world_cam())


def test_default_frame_is_centroid_with_point_axes() -> None:
    R, o, c = object_frame(TRUTH)
    assert np.allclose(o, np.mean(list(TRUTH.values()), axis=0)) and np.allclose(c, o)
    assert np.allclose(R.T @ R, np.eye(3)) and R[2, 2] > 0  # z turned towards MCS +z
    R1, o1, _ = object_frame({"a": np.array([0.1, 0.2, 0.3])})
    assert np.allclose(R1, np.eye(3)) and np.allclose(o1, [0.1, 0.2, 0.3])


def test_bad_input_is_one_clear_error() -> None:
    rng = np.random.default_rng(2)
    v = view_from((1, -0.5, 0.8), 0.0, rng)
    with pytest.raises(InputError, match="at least two views"):
        triangulate_points([v])
    w = view_from((-0.4, -1, 1), 0.0, rng)
    w.points_px = {"extra": (10.0, 10.0)}
    with pytest.raises(InputError, match="'base_left' is marked in 1 view"):
        triangulate_points([v, w])
    with pytest.raises(InputError, match="no reference point named 'nose'"):
        object_frame(TRUTH, origin="nose")
    with pytest.raises(InputError, match="collinear"):
        object_frame({k: np.array([i, 0.0, 0.0]) for i, k in enumerate("abc")}, "a", "b", "c")
    bad = tmp_json = ObjectCalibration().to_dict()
    bad["R_mcs_object"] = [[2, 0, 0], [0, 1, 0], [0, 0, 1]]
    with pytest.raises(InputError, match="not a rotation"):
        ObjectCalibration.from_dict(tmp_json)


def _command(argv: list[str]) -> int:
    """``watchpose calibrate-object ARGV`` in-process, with every installed plugin's flags
    (``--from-sim`` is the sim plugin's)."""
    from edge.cli.app import build_parser

    args = build_parser().parse_args(["calibrate-object", *argv])
    return args.func(args)


def test_command_with_a_views_file(tmp_path) -> None:
    import json

    rng = np.random.default_rng(11)
    views = [view_from(e, 0.2, rng) for e in [(1.0, -0.6, 0.8), (-0.3, -0.9, 0.9)]]
    doc = {
        "intrinsics": INTR.to_dict(),
        "views": [
            {"R": v.R.tolist(), "t": v.t.tolist(), "points_px": {k: list(p) for k, p in
                                                                   v.points_px.items()}}
            for v in views
        ],
    }  # fmt: skip
    path = tmp_path / "views.json"
    path.write_text(json.dumps(doc))
    out = tmp_path / "object.json"
    assert _command(["--views", str(path), "--origin", "base_left", "-o", str(out)]) == 0
    calib = ObjectCalibration.load(out)
    for name, X in TRUTH.items():
        assert 1000 * np.linalg.norm(calib.points[name] - X) < 1.0
    assert np.allclose(calib.t_mcs_object, TRUTH["base_left"], atol=1e-3)
    path.write_text(json.dumps({"views": [{"R": [1, 2]}]}))
    with pytest.raises(InputError, match="view 0: needs R"):
        _command(["--views", str(path), "-o", str(out)])


@pytest.mark.slow
def test_command_from_sim_end_to_end(tmp_path) -> None:
    import json

    try:
        from edge.host.registry import PluginHost

        if "sim" not in PluginHost().available("camera"):
            pytest.skip("sim camera plugin not installed")
    except Exception as exc:  # the sim plugin is another part of the project
        pytest.skip(f"plugin host unavailable: {exc}")
    out = tmp_path / "object.json"
    argv = ["--from-sim", "pump-room", "--set", "camera.sim.width=480",
            "--set", "camera.sim.height=360", "--set", "camera.sim.frames=400", "-o", str(out)]  # fmt: skip
    assert _command(argv) == 0
    check = json.loads(out.with_suffix(".check.json").read_text())
    assert check["origin_error_mm"] < 2.0 and check["axes_error_deg"] < 0.5
    calib = ObjectCalibration.load(out)
    assert set(calib.points) == {"reference", "x_axis", "y_axis", "top"}


def test_interactive_prompts_build_views(tmp_path) -> None:
    import io

    from edge.cli.calibrate_object import interactive_views
    from edge.types import Frame, RigPose, Tracking

    rng = np.random.default_rng(3)
    truth_views = [view_from(e, 0.0, rng) for e in [(1, -0.5, 0.8), (0.2, -1, 0.9), (-0.4, -1, 1)]]

    class PoseSource:
        """Stands in for a marker tracker: the known pose of each frame (None: lost)."""

        def track(self, frame: Frame) -> Tracking:
            if frame.index == 1:
                return Tracking()
            v = truth_views[{0: 0, 2: 1, 3: 2, 4: 0}[frame.index]]
            return Tracking(rig_pose=RigPose("nest", v.R, v.t, 0.1, 0.9, ("big",), "t"))

    frames = [Frame(np.zeros((720, 1280, 3), np.uint8), i, INTR, "t", i) for i in range(5)]

    def typed(v) -> str:
        return "".join(f"{n} {u} {w}\n" for n, (u, w) in v.points_px.items()) + "\n"

    # frame 0: use; frame 1: not tracked (never offered); frame 2: skip; frame 3: use
    stdin = io.StringIO("y\n" + typed(truth_views[0]) + "n\n" + "y\nbad line\n" + typed(
        truth_views[2]))  # fmt: skip
    out = io.StringIO()
    views = interactive_views(iter(frames), PoseSource(), 2, 1, tmp_path, stdin, out)
    assert [v.label for v in views] == ["frame 0", "frame 3"]  # then two views: done
    assert (tmp_path / "view-000000.png").exists() and (tmp_path / "view-000002.png").exists()
    assert "not 'NAME U V'" in out.getvalue()
    for p in triangulate_points(views):
        assert np.allclose(p.position_m, TRUTH[p.name], atol=1e-6)


class ClickingCamera:
    """A camera that is no simulator and clicks the reference points itself
    (``edge.host.interfaces.ReferencePointSource``): blank frames from known views of
    :data:`TRUTH`. Frame 1 has no marker pose, frame 2 is passed over."""

    live = False
    object_frame_points = ("base_left", "base_right", "top_back")
    truth_name = "the fixture's truth"

    def __init__(self, ctx, clicks: bool = True) -> None:
        eyes = [(1, -0.5, 0.8), (0.2, -1, 0.9), (-0.4, -1, 1), (0.9, 0.7, 1.0), (-0.2, 0.8, 0.7)]
        rng = np.random.default_rng(5)
        self.views = [view_from(e, 0.1, rng) for e in eyes]
        self.clicks_reference_points = clicks
        self.k = 0
        self.asked: list[int] = []

    def open(self) -> Intrinsics:
        return INTR

    def read(self):
        from edge.types import Frame

        if self.k >= len(self.views):
            return None
        self.k += 1
        return Frame(np.zeros((720, 1280, 3), np.uint8), self.k, INTR, "clicker", self.k - 1)

    def close(self) -> None:
        pass

    def marker_pose_truth(self, frame):
        v = self.views[frame.index]
        return None if frame.index == 1 else (v.R, v.t)

    def click_reference_points(self, frame):
        self.asked.append(frame.index)
        return None if frame.index == 2 else dict(self.views[frame.index].points_px)

    def object_frame_truth(self):
        R, t, _ = object_frame(TRUTH, *self.object_frame_points)
        return R, t


def test_scripted_calibration_uses_any_clicking_camera(tmp_path, capsys) -> None:
    """calibrate-object knows no simulator: a camera following ReferencePointSource (an
    in-process plugin) drives the scripted run, names the object frame and the truth."""
    import json

    from edge.cli.app import build_parser
    from edge.errors import ConfigError
    from edge.host.hookspecs import hookimpl
    from edge.host.interfaces import ReferencePointSource
    from edge.host.registry import PluginHost, Registration

    cams: list[ClickingCamera] = []

    class Plugin:
        @hookimpl
        def watchpose_register_cameras(self):
            def make(ctx, clicks: bool = True) -> ClickingCamera:
                cams.append(ClickingCamera(ctx, clicks))
                return cams[-1]

            return [Registration("clicker", make, "clicks reference points")]

    host = PluginHost(entry_points=False)
    host.register(Plugin(), "clicker-fixture")
    out = tmp_path / "object.json"
    args = build_parser(host).parse_args(
        ["calibrate-object", "--camera", "clicker", "-o", str(out)]
    )
    assert args.func(args) == 0
    assert isinstance(cams[0], ReferencePointSource)
    assert cams[0].asked == [0, 2, 3, 4]  # frame 1 had no marker pose; 3 views: done
    printed = capsys.readouterr().out
    assert "from 3 views (marker poses: ground truth)" in printed
    assert "against the fixture's truth: origin" in printed
    check = json.loads(out.with_suffix(".check.json").read_text())
    assert check["origin_error_mm"] < 1.0 and check["axes_error_deg"] < 0.2
    assert np.allclose(ObjectCalibration.load(out).t_mcs_object, TRUTH["base_left"], atol=1e-3)
    # not asked to click: the interactive mode, which needs a tracker
    args = build_parser(host).parse_args(
        ["calibrate-object", "--camera", "clicker", "--set", "camera.clicker.clicks=false"]
    )
    with pytest.raises(ConfigError, match="needs --tracker"):
        args.func(args)
