"""The paper's error figures: rotation error 2·acos|⟨q₁,q₂⟩| in float64, median/mean in mm,
shares within thresholds, the mean-pose baseline, saved predictions that reproduce them,
and the temporal smoothing of live poses."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from edge import CameraPose, geometry
from edge.cli import main
from edge.localization import Evaluation, mean_pose, rotation_errors_deg, summarise
from edge.localization.evaluation import load_predictions, save_predictions, table_rows
from edge.localization.smoothing import PoseSmoother


def random_quats(rng: np.random.Generator, n: int) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_rotation_error_is_two_acos_of_the_abs_dot_in_float64() -> None:
    rng = np.random.default_rng(3)
    a, b = random_quats(rng, 50), random_quats(rng, 50)
    ref = [geometry.rotation_error_deg(x, y) for x, y in zip(a, b)]
    np.testing.assert_allclose(rotation_errors_deg(a, b), ref, atol=1e-9)
    # sign-invariant, scale-invariant, and a known angle: 0.01° about z
    q = np.array([[np.cos(np.radians(0.005)), 0, 0, np.sin(np.radians(0.005))]])
    ident = np.array([[1.0, 0, 0, 0]])
    assert rotation_errors_deg(-3.0 * q, ident)[0] == pytest.approx(0.01, rel=1e-6)
    # float64: 0.1 mrad, whose cosine float32 rounds to 1 (an error of 0)
    tiny = np.array([[np.cos(5e-5), np.sin(5e-5), 0, 0]])
    assert np.float32(np.cos(5e-5)) == 1.0
    assert rotation_errors_deg(tiny, ident)[0] == pytest.approx(np.degrees(1e-4), rel=1e-6)


def test_summary_median_mean_and_shares() -> None:
    pos = np.array([5.0, 15.0, 30.0, 100.0])
    rot = np.array([0.5, 3.0, 1.5, 10.0])
    s = summarise(pos, rot)
    assert (s.median_mm, s.mean_mm) == (22.5, 37.5)
    assert s.median_deg == pytest.approx(2.25) and s.mean_deg == pytest.approx(3.75)
    # within 10 mm/1°: view 0; 20/2: view 0 (view 1 is 3°); 50/5: views 0, 1, 2
    assert s.within == (0.25, 0.25, 0.75)
    lines = table_rows([("m", s)])
    assert lines[2].startswith("| m | 4 | 37.5 | 3.75 | 22.5 | 2.25 | 25% | 25% | 75% |")


def test_mean_pose_is_mean_position_and_average_rotation() -> None:
    rng = np.random.default_rng(0)
    base = geometry.quat_from_matrix(geometry.rodrigues([0.3, -0.2, 1.0]))
    small = [geometry.quat_multiply(base, geometry.quat_from_matrix(geometry.rodrigues(v)))
             for v in rng.normal(scale=0.02, size=(200, 3))]  # fmt: skip
    q = np.array([s if rng.uniform() < 0.5 else -s for s in small])  # both hemispheres
    poses = np.concatenate([rng.normal(size=(200, 3)) * 100 + [0, 0, 1000], q], axis=1)
    m = mean_pose(poses)
    np.testing.assert_allclose(m[:3], poses[:, :3].mean(axis=0))
    assert geometry.rotation_error_deg(m[3:], base) < 0.3 and m[3] >= 0


def test_saved_predictions_reproduce_the_report(tmp_path: Path, capsys) -> None:
    rng = np.random.default_rng(1)
    truth = np.concatenate([rng.normal(size=(30, 3)) * 500, random_quats(rng, 30)], axis=1)
    pred = truth + np.concatenate(
        [rng.normal(size=(30, 3)) * 20, rng.normal(size=(30, 4)) * 0.01], 1
    )
    ev = Evaluation(truth=truth, pred=pred, baseline_pose=mean_pose(truth))
    path = save_predictions(tmp_path / "p.jsonl", ev, {"model": "m.onnx"})
    back, head = load_predictions(path)
    assert head["model"] == "m.onnx"
    assert back.report() == ev.report()
    assert main(["eval", "--predictions", str(path), "--json", "--out", str(tmp_path / "o")]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["model"] == ev.report()["model"]
    assert printed["better_than_baseline"]["position_mean"] > 5
    assert (tmp_path / "o" / "cdf.png").stat().st_size > 1000


def test_a_file_that_is_no_predictions_is_one_line(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"format": "other"}\n')
    assert main(["eval", "--predictions", str(bad)]) == 2  # bad input
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a predictions file" in err[0]


def test_smoothing_follows_with_its_time_constant_and_resets_on_jumps() -> None:
    sm = PoseSmoother(tau_s=0.1)
    q0 = np.array([1.0, 0, 0, 0])
    p0 = sm.update(CameraPose(np.zeros(3), q0), 0)
    assert np.all(p0.position == 0)
    target = CameraPose(
        np.array([0.1, 0, 0]), geometry.quat_from_matrix(geometry.rodrigues([0, 0, 0.1]))
    )
    out = sm.update(target, 100_000_000)  # one time constant later
    alpha = 1 - np.exp(-1.0)
    np.testing.assert_allclose(out.position, [0.1 * alpha, 0, 0], rtol=1e-12)
    ang = geometry.rotation_error_deg(out.quaternion, q0)
    assert ang == pytest.approx(np.degrees(0.1) * alpha, rel=0.01)
    far = CameraPose(np.array([2.0, 0, 0]), q0)
    assert sm.update(far, 200_000_000) is far  # a jump restarts the filter


def test_a_cambridge_pose_list_reads_back_the_same_poses(tmp_path: Path) -> None:
    """World→camera quaternions in metres (Cambridge Landmarks) become the dataset's
    camera→world poses in mm; our own convention (declared in the header) is not inverted."""
    from edge.localization import open_labelled

    render = tmp_path / "r"
    assert main(["sim", "render", "--trajectory", "random", "--frames", "4", "--width", "128",
                 "--height", "72", "--out", str(render)]) == 0  # fmt: skip
    sim = open_labelled(render)
    rows = []
    for name, p in zip(sim.names, sim.poses_mm):
        q = [p[3], -p[4], -p[5], -p[6]]  # world→camera
        rows.append(" ".join([name, *(f"{v:.12g}" for v in [*(p[:3] / 1000.0), *q])]))
    txt = render / "dataset_train.txt"
    txt.write_text("Cambridge-style list\nImageFile, Camera Position [X Y Z W P Q R]\n\n"
                   + "\n".join(rows) + "\n")  # fmt: skip
    got = open_labelled(txt)
    np.testing.assert_allclose(got.poses_mm, sim.poses_mm, atol=1e-6)
    assert got.load(0).shape == (72, 128, 3) and got.object_id == "r"
    own = render / "own.txt"
    own.write_text("list (X Y Z = camera centre in mm; camera-to-world)\nh\n\n" + "\n".join(
        " ".join([n, *(f"{v:.12g}" for v in p)]) for n, p in zip(sim.names, sim.poses_mm)
    ) + "\n")  # fmt: skip
    np.testing.assert_allclose(open_labelled(own).poses_mm, sim.poses_mm, atol=1e-6)
