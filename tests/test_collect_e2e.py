"""Issue 5 end to end: ``watchpose collect`` on the simulator, then the dataset is checked
against the simulator's ground truth and the gates' promises.

The session runs with the exposure locked (``auto_exposure = false``), as one sets a camera
for collection: the simulator's auto-exposure brightens dark views until the white around
the marker clips, which moves every marker edge inwards by 0.2–0.8 px; with it on, the
median error at the 1 m shell is about 2.6 mm instead of 1.4 mm (4.4 and 1.9 mm before the
edge refinement of issue 14; measured, see docs/trackers.md), and
:func:`test_auto_exposure_costs_accuracy_but_stays_bounded` keeps that case from getting
worse."""

from __future__ import annotations

import json
from itertools import combinations

import numpy as np
import pytest

from edge import geometry
from edge.cli import main
from edge.collection.balls import shell_key
from edge.collection.blur import BlurMeter
from edge.dataset.format import Dataset
from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost

SIM = {"scene": "pump-room", "trajectory": "random", "seed": 3, "auto_exposure": False}
LAMBDA = 0.2
RHO = 0.5


def collect(tmp_path_factory, sim: dict) -> tuple[Dataset, dict]:
    out = tmp_path_factory.mktemp("e2e") / "ds"
    summary = out.parent / "summary.json"
    args = [
        "--log-level",
        "warning",
        "collect",
        "--camera",
        "sim",
        "--tracker",
        "aruco",
        "--sink",
        "dataset",
        "--out",
        str(out),
        "--max-frames",
        "45",
        "--lambda",
        str(LAMBDA),
        "--rho",
        str(RHO),
        "--summary-json",
        str(summary),
    ]
    for key, value in sim.items():
        args += ["--set", f"camera.sim.{key}={json.dumps(value)}"]
    assert main(args) == 0
    return Dataset.open(out), json.loads(summary.read_text())


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    return collect(tmp_path_factory, SIM)


def truth_poses(ds: Dataset, sim: dict = SIM) -> dict[int, np.ndarray]:
    """The simulator's true camera pose [x (m), q] in the MCS for each kept sample."""
    host = PluginHost()
    cam = host.create("camera", "sim", PluginContext(host), dict(sim))
    cam.open()
    out = {}
    for s in ds.samples():
        rigs = cam.truth(s.t_ns / 1e9)["rigs"]
        out[s.index] = np.asarray(next(iter(rigs.values()))["camera_pose_mcs"], dtype=np.float64)
    return out


def shell_errors(ds: Dataset, sim: dict = SIM) -> tuple[dict[float, list[float]], list[float]]:
    """Camera position errors (mm) per shell and rotation errors (degrees) of every sample."""
    truth = truth_poses(ds, sim)
    errors: dict[float, list[float]] = {}
    rot: list[float] = []
    for s in ds.samples():
        true = truth[s.index]
        errors.setdefault(s.shell_m, []).append(
            geometry.translation_error(s.pose.position, true[:3]) * 1e3
        )
        rot.append(geometry.rotation_error_deg(s.pose.quaternion, true[3:]))
    return errors, rot


def test_dataset_poses_match_ground_truth(session):
    ds, summary = session
    assert summary["accepted"] == len(ds) >= 10
    errors, rot = shell_errors(ds)
    assert len(errors.get(1.0, [])) >= 4
    med_1m = float(np.median(errors[1.0]))
    med_2m = float(np.median(errors[2.0]))
    print(
        f"median position error at the 1 m shell: {med_1m:.2f} mm ({len(errors[1.0])} kept), "
        f"at the 2 m shell: {med_2m:.2f} mm ({len(errors[2.0])} kept); "
        f"median rotation error {np.median(rot):.3f} deg"
    )
    # issue 14 (edges in the joint solve): 1.93 → 1.37 mm at the 1 m shell, 3.95 → 1.95 mm
    # at the 2 m shell (same session, same frames kept); 1.26 / 2.12 mm after rebasing on
    # main 435f564 (docs/trackers.md)
    assert med_1m <= 1.93
    assert len(errors.get(2.0, [])) >= 4
    assert med_2m <= 3.0
    assert np.median(rot) < 0.5


def test_no_two_viewpoints_closer_than_lambda(session):
    ds, _ = session
    by_shell: dict[float, list[np.ndarray]] = {}
    for s in ds.samples():
        by_shell.setdefault(s.shell_m, []).append(np.asarray(s.viewpoint))
        assert np.isclose(np.linalg.norm(s.viewpoint), 1.0)
    for points in by_shell.values():
        for a, b in combinations(points, 2):
            assert np.linalg.norm(a - b) >= LAMBDA - 1e-12


def test_every_kept_image_is_sharp_enough(session):
    ds, _ = session
    meter = BlurMeter(working_width=ds.gates.get("blur_width", 1024))
    for i, s in enumerate(ds.samples()):
        image = ds.load_image(i)
        gray = image if image.ndim == 2 else image.mean(axis=2)  # recompute from the file
        assert s.blur is not None and s.blur <= RHO
        recomputed = meter.measure(ds_gray(image))
        assert abs(recomputed - s.blur) < 1e-6, (recomputed, s.blur)
        assert gray.shape[:2] == (768, 1024)


def ds_gray(image: np.ndarray) -> np.ndarray:
    import cv2

    return image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


def test_coverage_command_draws_the_balls(session, tmp_path):
    ds, summary = session
    png, js = tmp_path / "cov.png", tmp_path / "cov.json"
    assert (
        main(
            [
                "--log-level",
                "warning",
                "coverage",
                str(ds.root),
                "--out",
                str(png),
                "--json",
                str(js),
            ]
        )
        == 0
    )
    import cv2

    img = cv2.imread(str(png))
    assert img is not None and img.shape[0] > 100
    figures = json.loads(js.read_text())
    kept = {}
    for smp in ds.samples():
        key = shell_key(smp.shell_m)
        kept[key] = kept.get(key, 0) + 1
    for key, n in kept.items():
        assert figures["shells"][key]["kept"] == n
        assert 0.0 < figures["shells"][key]["coverage"] <= 1.0


def test_auto_exposure_costs_accuracy_but_stays_bounded(tmp_path_factory):
    sim = {**SIM, "auto_exposure": True}
    ds, _ = collect(tmp_path_factory, sim)
    errors, rot = shell_errors(ds, sim)
    med = float(np.median(errors[1.0]))
    print(f"auto-exposure on: median position error at the 1 m shell {med:.2f} mm")
    assert med <= 4.0  # 4.38 mm before issue 14, 2.59 mm with the erosion solved on edges
    assert np.median(rot) < 0.5
