"""The collection processor end to end on synthetic tracked frames (no tracker, no sim)."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from edge import geometry
from edge.collection.blur import blur_effect
from edge.collection.object_calibration import ObjectCalibration
from edge.collection.processor import CollectConfig, CollectionProcessor, processor_factory
from edge.errors import ConfigError
from edge.host import config as edge_config
from edge.host.session_info import SessionInfo
from edge.rig import nestmarker
from edge.types import CameraPose, Frame, Intrinsics, RigPose, Sample, Tracking

INTR = Intrinsics.from_fov(640, 360, 70.0)
RIG = nestmarker("aruco:DICT_4X4_50", "aruco:DICT_4X4_50", 7)
_rng = np.random.default_rng(0)
SHARP = cv2.GaussianBlur(_rng.integers(0, 256, (360, 640), dtype=np.uint8), (0, 0), 0.8)
BLURRY = cv2.GaussianBlur(SHARP, (0, 0), 6.0)


def tracking_at(eye, elements=("big",), reprojection_error=0.3) -> Tracking:
    R_wc = geometry.look_at(np.asarray(eye, float), np.zeros(3), up=(0.0, 1.0, 0.0))
    R = R_wc.T
    t = -R @ np.asarray(eye, float)
    rp = RigPose("nest", R, t, reprojection_error, 0.95, tuple(elements), "test")
    return Tracking(observations=[], rig_pose=rp)


def hemisphere_walk(n: int, radius: float, seed: int) -> np.ndarray:
    """Camera positions on the upper hemisphere (z ≥ 0.15 r) at about ``radius``."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        v = rng.normal(size=3)
        v /= np.linalg.norm(v)
        if v[2] < 0.15:
            continue
        out.append(v * radius * rng.uniform(0.95, 1.05))
    return np.asarray(out)


def make_processor(**overrides) -> CollectionProcessor:
    cfg = CollectConfig(blur_width=0, n_targets=600, **overrides)
    cfg.validate()
    return CollectionProcessor(cfg, RIG, INTR)


def feed(proc: CollectionProcessor, positions, image=SHARP, dt_ns: int = 10**9, start: int = 0):
    results = []
    for i, eye in enumerate(positions):
        fr = Frame(image, (start + i) * dt_ns, INTR, "test", start + i, exposure_s=0.005)
        results.append(proc.process(fr, tracking_at(eye)))
    return results


def test_session_invariants_lambda_rho_and_poses() -> None:
    proc = make_processor(lambdas=[0.3])
    positions = np.vstack([hemisphere_walk(150, 1.0, 1), hemisphere_walk(60, 0.5, 2)])
    results = feed(proc, positions)
    kept = [r.sample for r in results if r.sample is not None]
    assert 20 < len(kept) < len(positions)
    # poses agree with the positions that generated them; viewpoints on the unit ball
    for r, eye in zip(results, positions):
        if r.sample is not None:
            assert np.allclose(r.sample.pose.position, eye, atol=1e-9)
            assert np.allclose(r.sample.viewpoint, eye / np.linalg.norm(eye))
            assert r.sample.blur is not None and r.sample.blur <= 0.5
            assert r.sample.pose_frame == "mcs" and r.sample.elements == ("big",)
        else:
            assert r.rejected == "lambda"
    # no two kept viewpoints on one ball are closer than λ
    for shell in (0.5, 1.0):
        vps = np.asarray([s.viewpoint for s in kept if s.shell_m == shell])
        d = np.linalg.norm(vps[:, None] - vps[None], axis=2)
        np.fill_diagonal(d, 9)
        assert d.min() >= 0.3
    cov = proc.coverage()
    assert cov["1.0m"] > 0.4 and cov["0.5m"] > 0.1 and cov["2.0m"] == 0.0
    extra = proc.summary_extra()
    assert extra["kept_per_shell"]["1.0m"] + extra["kept_per_shell"]["0.5m"] == len(kept)
    assert extra["rejection_shares"]["lambda"] == pytest.approx(
        (len(positions) - len(kept)) / len(positions), abs=1e-4
    )
    # the blur metric ran exactly once per kept frame (λ rejects came first)
    assert extra["blur_evaluations"] == len(kept)


def test_blurry_frames_are_rejected_and_counted() -> None:
    proc = make_processor()
    results = feed(proc, hemisphere_walk(10, 1.0, 3), image=BLURRY)
    assert all(r.rejected == "blur" for r in results)
    assert all(r.metrics["blur"] == pytest.approx(blur_effect(BLURRY)) for r in results)
    assert proc.kept == 0 and proc.rejected["blur"] == 10


def test_hint_points_at_nearest_uncovered_target_on_current_shell() -> None:
    proc = make_processor(lambdas=[0.2])
    results = feed(proc, hemisphere_walk(30, 1.0, 4))
    r = results[-1]
    assert r.hint is not None and r.hint.shell_m == 1.0
    ball = proc.balls.balls[1]
    vp = proc.last_candidate.viewpoint
    unc = ball.uncovered()
    best = float(np.arccos(np.clip(unc @ vp, -1, 1)).min())
    assert r.hint.angle_rad == pytest.approx(best)
    assert np.allclose(r.hint.position_m, 1.0 * r.hint.direction)
    assert r.metrics["coverage"] == pytest.approx(ball.coverage)


def test_out_of_shell_and_lost_tracking_raise_alerts() -> None:
    proc = make_processor()
    fr = Frame(SHARP, 0, INTR, "test", 0)
    r = proc.process(fr, tracking_at((0.0, 0.5, 3.5)))
    assert r.rejected == "out_of_shell"
    assert [a.code for a in r.alerts] == ["out_of_shell"]
    assert r.hint is not None and r.hint.shell_m == 2.0  # the nearest shell guides back
    r = proc.process(Frame(SHARP, 10**8, INTR, "test", 1), Tracking())
    assert r.rejected == "not_tracked" and [a.code for a in r.alerts] == ["tracking_lost"]
    r = proc.process(Frame(SHARP, 2 * 10**8, INTR, "test", 2), Tracking())
    assert r.alerts == []  # reported once, not every frame


def test_resume_reseeds_the_balls() -> None:
    first = make_processor(lambdas=[0.3])
    positions = hemisphere_walk(80, 1.0, 5)
    kept = [r.sample for r in feed(first, positions) if r.sample is not None]
    second = CollectionProcessor(first.config, RIG, INTR, seed_samples=kept)
    assert second.seeded == len(kept)
    assert second.coverage() == first.coverage()
    again = feed(second, positions, start=1000)
    assert all(r.sample is None for r in again)  # every old viewpoint is already taken
    with pytest.raises(ConfigError, match="object"):
        bad = Sample(0, 0, kept[0].pose, pose_frame="object")
        CollectionProcessor(first.config, RIG, INTR, seed_samples=[bad])


def test_object_calibration_switches_the_ball_frame(tmp_path) -> None:
    R = geometry.rodrigues(np.array([0.0, 0.0, math.pi / 2]))
    calib = ObjectCalibration(R_mcs_object=R, t_mcs_object=np.array([0.3, 0.0, 0.1]),
                              ball_centre_mcs=np.array([0.3, 0.0, 0.1]))  # fmt: skip
    path = tmp_path / "object.json"
    calib.save(path)
    proc = make_processor(object_calibration=str(path))
    assert proc.pose_frame == "object"
    eye = np.array([0.3, 0.0, 1.1])  # 1 m above the object's reference point
    r = proc.process(Frame(SHARP, 0, INTR, "test", 0), tracking_at(eye))
    assert r.sample is not None and r.sample.pose_frame == "object"
    assert np.allclose(r.sample.pose.position, [0, 0, 1.0])
    assert r.sample.shell_m == 1.0 and np.allclose(r.sample.viewpoint, [0, 0, 1])
    # the published hint is in MCS coordinates: 1 m from the ball centre (0.3, 0, 0.1)
    assert r.hint is not None
    assert np.linalg.norm(r.hint.position_m - [0.3, 0.0, 0.1]) == pytest.approx(1.0)
    hint_obj = proc.last_hint_ball
    assert np.allclose(R @ hint_obj.direction, r.hint.direction)
    mcs = CameraPose.from_cam_marker(r.tracking.rig_pose.R, r.tracking.rig_pose.t)
    back = R @ r.sample.pose.rotation_world_cam()
    assert np.allclose(back, mcs.rotation_world_cam())


def test_config_section_validation_and_factory(tmp_path) -> None:
    cfg = edge_config.from_dict(
        {"collect": {"shells": [0.5, 1.0], "lambdas": [0.1, 0.2], "rho": 0.4, "n_targets": 300}}
    )
    section = cfg.section("collect")
    assert isinstance(section, CollectConfig) and section.shells == [0.5, 1.0]
    for bad, match in [
        ({"rho": 1.5}, "collect.rho"),
        ({"lambdas": [0.1, 0.2]}, r"lambdas \(--lambda\) has 2 values for 3 shells"),
        ({"shells": [1.0, 0.5]}, "increasing"),
        ({"region": "sideways"}, "collect.region"),
        ({"blur_width": 8}, "blur_width"),
        ({"lamda": 0.1}, "unknown key 'collect.lamda'"),
    ]:
        with pytest.raises(ConfigError, match=match):
            edge_config.from_dict({"collect": bad})
    info = SessionInfo("s1", 0.0, "sim", "aruco", [], INTR, RIG, tmp_path, cfg.to_dict())
    proc = processor_factory(cfg, resume=True)(info)  # empty folder: no seeds
    assert proc.seeded == 0 and list(proc.coverage()) == ["0.5m", "1.0m"]
    assert json.dumps(proc.describe())  # manifest-ready


def test_draw_overlay_returns_a_copy() -> None:
    proc = make_processor()
    img = cv2.cvtColor(SHARP, cv2.COLOR_GRAY2BGR)
    fr = Frame(img, 0, INTR, "test", 0)
    r = proc.process(fr, tracking_at((0.0, 0.2, 0.6)))
    before = img.copy()
    out = proc.draw_overlay(fr, r)
    assert out.shape == img.shape and np.array_equal(img, before)
    assert not np.array_equal(out, img)
    assert any("shell 0.5 m" in line for line in proc.status_text(r))
    # drawn later, after other frames: the inset still shows this frame's viewpoint at its
    # centre (green ring; inset 180 px at the top-right of a 640×360 frame)
    proc.process(Frame(img, 10**9, INTR, "test", 1), tracking_at((0.5, 0.0, 0.8)))
    late = proc.draw_overlay(fr, r)
    cx, cy = 640 - 180 - 8 + 90, 8 + 90
    ring = late[cy - 8 : cy + 9, cx - 8 : cx + 9].reshape(-1, 3)
    assert ((ring[:, 1] > 150) & (ring[:, 0] < 100) & (ring[:, 2] < 100)).any()


def _write_dataset(root, samples_frames, config: dict) -> None:
    """Store samples with the real dataset sink (plugins/dataset), as a session would."""
    from edge.host.hookspecs import PluginContext
    from edge.host.session_info import SessionSummary
    from plugins.dataset import dataset as dataset_sink

    sink = dataset_sink(PluginContext(host=None, out_dir=root), fsync=False)
    info = SessionInfo("s1", 0.0, "test", "test", ["dataset"], INTR, RIG, root, config)
    sink.open(info)
    for sample, fr in samples_frames:
        sink.on_sample(sample, fr)
    sink.close(SessionSummary("s1", end_reason="stopped"))


def test_coverage_command_and_resume_from_a_written_dataset(tmp_path, capsys) -> None:
    from edge.cli import coverage as coverage_cmd

    cfg = edge_config.from_dict({"collect": {"lambdas": [0.3], "n_targets": 600, "blur_width": 0}})
    proc = processor_factory(cfg)(
        SessionInfo("s0", 0.0, "test", "test", [], INTR, RIG, None, cfg.to_dict())
    )
    positions = np.vstack([hemisphere_walk(80, 1.0, 6), hemisphere_walk(30, 2.0, 7)])
    kept = []
    for i, eye in enumerate(positions):
        fr = Frame(cv2.cvtColor(SHARP, cv2.COLOR_GRAY2BGR), i * 10**9, INTR, "test", i)
        r = proc.process(fr, tracking_at(eye))
        if r.sample is not None:
            kept.append((r.sample, fr))
    root = tmp_path / "ds"
    _write_dataset(root, kept, cfg.to_dict())

    import argparse

    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    coverage_cmd.register(sub)
    args = parser.parse_args(["coverage", str(root), "--size", "120"])
    assert args.func(args) == 0
    figures = json.loads(capsys.readouterr().out)
    assert figures["samples"] == len(kept) and figures["outside_shells"] == 0
    for key, value in proc.coverage().items():
        assert figures["coverage"][key] == pytest.approx(value, abs=1e-6)
    picture = cv2.imread(str(root / "coverage.png"))
    assert picture.shape == (
        coverage_cmd.HEAD_H + 3 * 120 + coverage_cmd.FOOT_H,
        coverage_cmd.LABEL_W + 4 * 120,
        3,
    )
    red = (picture[:, :, 2] > 200) & (picture[:, :, 1] < 60) & (picture[:, :, 0] < 60)
    assert red.sum() > 50  # kept viewpoints drawn as red dots
    # a coarser reach can only cover more
    args = parser.parse_args(["coverage", str(root), "--reach", "0.5", "--json",
                              str(tmp_path / "c.json"), "--out", str(tmp_path / "c.png")])  # fmt: skip
    assert args.func(args) == 0
    coarse = json.loads((tmp_path / "c.json").read_text())["coverage"]
    assert all(coarse[k] >= figures["coverage"][k] for k in coarse)

    # --resume: a new processor re-seeds its balls from the dataset in --out
    info = SessionInfo("s2", 0.0, "test", "test", [], INTR, RIG, root, cfg.to_dict(), resume=True)
    resumed = processor_factory(cfg, resume=True)(info)
    assert resumed.seeded == len(kept)
    assert resumed.coverage() == pytest.approx(proc.coverage())


def test_hint_moves_to_the_nearest_unfinished_shell() -> None:
    """While the 1 m ball is below the goal the hint stays on it; once the goal is reached
    the hint points into a neighbouring shell that is still below it."""
    proc = make_processor(lambdas=[0.0], goal_coverage=0.3, region="upper")
    first = feed(proc, hemisphere_walk(3, 1.0, 5))
    assert first[-1].hint is not None and first[-1].hint.shell_m == 1.0
    ball_1m = proc.balls.balls[1]
    results = feed(proc, hemisphere_walk(400, 1.0, 6), start=3)
    assert ball_1m.coverage >= 0.3
    hint = results[-1].hint
    assert hint is not None and hint.shell_m in (0.5, 2.0)
    assert np.isclose(np.linalg.norm(hint.position_m - proc.balls.centre), hint.shell_m)
    with pytest.raises(ConfigError, match="goal_coverage"):
        CollectConfig(goal_coverage=0.0).validate()


def test_hint_gives_up_on_an_unreachable_target() -> None:
    """An operator who cannot reach the hinted target (standing still, every frame refused
    by λ) is offered another one after ``hint_patience_s`` of frame time."""
    proc = make_processor(lambdas=[0.2], hint_patience_s=5.0)
    eye = np.array([0.0, -0.6, 0.8])
    results = feed(proc, [eye] * 12, dt_ns=10**9)  # 1 s per frame
    first = results[1].hint
    assert first is not None
    same = [np.allclose(r.hint.direction, first.direction) for r in results[1:]]
    assert all(same[:4])  # hinted at t = 0 s; patience (5 s) not yet exhausted
    assert not same[-1]  # given up: another target is offered
    assert proc.hint_skipped[1].sum() >= 1
    never = make_processor(lambdas=[0.2], hint_patience_s=0.0)
    results = feed(never, [eye] * 12)
    assert all(np.allclose(r.hint.direction, results[1].hint.direction) for r in results[1:])


def test_status_says_why_nothing_is_kept_and_what_to_do() -> None:
    """Issue 9: a session that keeps nothing for a long stretch says why in its status
    line (the most common refusal of the stretch) and what to do about it."""
    from edge.collection.processor import STALL_FRAMES

    proc = make_processor(lambdas=[0.3])
    far = [(0.0, 0.0, 3.5)] * STALL_FRAMES  # outside every shell (0.5 / 1 / 2 m)
    feed(proc, far[:-1])
    assert "nothing kept" not in proc.status()  # one frame short of the stretch
    feed(proc, far[-1:], start=STALL_FRAMES - 1)
    status = proc.status()
    assert "nothing kept in the last 100 frames: 100% out_of_shell" in status
    assert "move to one of the shell distances (0.5, 1, 2 m from the object)" in status
    kept = feed(proc, [(0.0, 0.3, 1.0)], start=STALL_FRAMES)[0]
    assert kept.sample is not None and "nothing kept" not in proc.status()
    # untracked frames: the advice names the marker
    for i in range(STALL_FRAMES):
        proc.process(Frame(SHARP, (200 + i) * 10**9, INTR, "test", 200 + i), Tracking())
    assert "not_tracked (no marker rig pose in the frame); bring the Nestmarker" in proc.status()


def test_every_refusal_has_advice() -> None:
    from edge.collection.gates import REJECT_ADVICE, REJECT_REASONS

    assert set(REJECT_ADVICE) == set(REJECT_REASONS)


def test_object_gate_in_counts_status_and_summary(tmp_path) -> None:
    """Issue 10: frames whose object centre (the calibrated ball centre) is off the central
    box are rejected as object_out_of_view, counted, shown in the status line and the
    overlay (the object's box in cyan, the centre's cross red)."""
    calib = ObjectCalibration(
        t_mcs_object=np.array([0.5, 0.0, 0.1]),
        ball_centre_mcs=np.array([0.5, 0.0, 0.1]),
        points={"a": np.array([0.4, -0.1, 0.0]), "b": np.array([0.65, 0.1, 0.3])},
    )
    path = tmp_path / "object.json"
    calib.save(path)
    proc = make_processor(object_calibration=str(path), object_view_box=0.6)
    # the box of the reference points in the object frame
    np.testing.assert_allclose(proc.object_box, [[-0.1, -0.1, -0.1], [0.15, 0.1, 0.2]])
    centre = np.array([0.5, 0.0, 0.1])
    eye = centre + [0.0, 0.3, 0.5]
    looking = tracking_at(eye)  # looks at the MCS origin: the object 37° aside
    rp = looking.rig_pose
    R_wc = geometry.look_at(eye, centre, up=(0.0, 1.0, 0.0))
    at_object = Tracking(rig_pose=RigPose("nest", R_wc.T, -R_wc.T @ eye, 0.3, 0.95, ("big",), "t"))
    img = cv2.cvtColor(SHARP, cv2.COLOR_GRAY2BGR)
    r1 = proc.process(Frame(img, 0, INTR, "test", 0), at_object)
    assert r1.sample is not None
    x_cam = rp.R @ centre + rp.t
    u = INTR.fx * x_cam[0] / x_cam[2] + INTR.K[0, 2]
    assert abs(u - 319.5) > 0.3 * 640  # off the central 60 %
    r2 = proc.process(Frame(img, 10**9, INTR, "test", 1), looking)
    assert r2.rejected == "object_out_of_view" and r2.sample is None
    assert proc.rejected["object_out_of_view"] == 1
    assert proc.summary_extra()["object_view_evaluations"] == 2
    assert proc.object_view_share() == pytest.approx(0.5)
    assert "object in view 50%" in proc.status()
    assert "object in view 50%" in proc.status_text(r2)[0]
    out = proc.draw_overlay(Frame(img, 10**9, INTR, "test", 1), r2)
    cross = out[round(INTR.K[1, 1] * x_cam[1] / x_cam[2] + INTR.K[1, 2]), round(u)]
    assert cross[2] > 200 and cross[1] < 80  # the centre's cross is red: outside the box
    cyan = (out[..., 0] > 200) & (out[..., 1] > 180) & (out[..., 2] < 60)
    assert cyan.sum() > 200  # the object's box is drawn
    off = make_processor(object_calibration=str(path), object_view_box=0.0)
    assert off.process(Frame(img, 0, INTR, "test", 0), looking).sample is not None
    assert "object in view" not in off.status()
    with pytest.raises(ConfigError, match="object_view_box"):
        edge_config.from_dict({"collect": {"object_view_box": 1.5}})
    with pytest.raises(ConfigError, match="object_box_m"):
        edge_config.from_dict({"collect": {"object_box_m": [[0, 0, 0], [1, -1, 1]]}})


def test_a_kept_sample_records_its_label_sigmas_and_the_position_gate_refuses() -> None:
    """Issue 29: a kept sample carries the rig pose's predicted σ's in its journal's
    ``motion`` object (``label_position_std_pct``, ``label_rotation_std_deg``); a pose whose
    position σ is above ``max_position_std_pct`` is refused as ``position_uncertain``."""
    proc = make_processor()
    fr = Frame(SHARP, 0, INTR, "test", 0, exposure_s=0.005)
    tk = tracking_at([0.1, 0.2, 1.0])
    assert tk.rig_pose is not None
    tk.rig_pose.position_std_pct, tk.rig_pose.rotation_std_deg = 0.4, 0.2
    r = proc.process(fr, tk)
    assert r.sample is not None
    assert r.sample.motion["label_position_std_pct"] == 0.4
    assert r.sample.motion["label_rotation_std_deg"] == 0.2
    vague = tracking_at([-0.3, 0.1, 1.0])
    assert vague.rig_pose is not None
    vague.rig_pose.position_std_pct = 2.5  # above the default 2 %
    fr2 = Frame(SHARP, 10**9, INTR, "test", 1, exposure_s=0.005)
    assert proc.process(fr2, vague).rejected == "position_uncertain"
