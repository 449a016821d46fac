"""The third-party estimator example (``examples/watchpose-estimator-example``): really
installed into a private folder, found through the ``watchpose`` entry-point group, run by
``watchpose localize`` on the simulator against a dataset ``watchpose collect`` made."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from edge import ConfigError, Frame, PoseEstimate
from edge.dataset import Dataset

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "watchpose-estimator-example"
NAME = "nearest-view"
SIM_SIZE = ("--set", "camera.sim.width=320", "--set", "camera.sim.height=240")
# The default 'traditional' trajectory sees no marker in its first 17 frames at 320×240;
# the guided one tracks from the first frames, so ten frames give a live error.
TRAJECTORY = ("--trajectory", "guided")


def watchpose(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "edge.cli", *args],
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
        timeout=120,
    )


@pytest.fixture(scope="module")
def estimator_site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The example built as a wheel and installed (no deps) into a private folder; built
    from a copy so that no ``build/`` or ``*.egg-info`` lands in the source tree."""
    src = tmp_path_factory.mktemp("src") / EXAMPLE.name
    shutil.copytree(EXAMPLE, src, ignore=shutil.ignore_patterns("build", "*.egg-info"))
    target = tmp_path_factory.mktemp("site")
    r = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
         "--no-build-isolation", "--target", str(target), str(src)],
        capture_output=True,
        text=True,
        timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert list(target.glob("watchpose_estimator_example-*.dist-info/entry_points.txt"))
    return target


@pytest.fixture(scope="module")
def env(estimator_site: Path) -> dict[str, str]:
    return {"PYTHONPATH": os.pathsep.join([str(estimator_site), str(REPO)])}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small dataset of the sim's default scene (pump-room), every tracked view kept."""
    out = tmp_path_factory.mktemp("collect") / "ds"
    r = watchpose(
        "collect", "--camera", "sim", "--out", str(out), "--max-frames", "60", *SIM_SIZE,
        "--set", "collect.lambdas=[0.0]", *TRAJECTORY,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert len(Dataset.open(out)) >= 5
    return out


@pytest.fixture
def module(estimator_site: Path, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.syspath_prepend(str(estimator_site))
    import watchpose_estimator_example

    return watchpose_estimator_example


def test_plugins_lists_the_estimator_with_its_distribution(env):
    r = watchpose("plugins", "--json", env=env)
    assert r.returncode == 0, r.stderr
    entry = {e["name"]: e for e in json.loads(r.stdout)}[NAME]
    assert entry["distribution"] == "watchpose-estimator-example"
    assert entry["version"] == "1.0.0"
    assert entry["kinds"] == ["estimator"]
    assert entry["hooks"] == ["watchpose_register_estimators"]


def test_localize_runs_the_estimator(env, dataset, tmp_path):
    out, summary = tmp_path / "loc", tmp_path / "summary.json"
    r = watchpose(
        "localize", "--camera", "sim", "--tracker", "aruco", "--estimator", NAME,
        "--set", f"estimator.{NAME}.dataset={dataset}", "--out", str(out),
        "--max-frames", "10", *SIM_SIZE, *TRAJECTORY, "--summary-json", str(summary),
        env=env,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    lines = [json.loads(x) for x in (out / "poses.jsonl").read_text().splitlines()]
    assert len(lines) == 10
    assert {x["source"] for x in lines} <= {"regressor", "none"}
    assert not any(x["confident"] for x in lines)
    live = json.loads(summary.read_text())["localization"]["live_error"]
    assert live["frames"] > 0
    assert all(math.isfinite(v) for v in live["position_mm"].values())
    assert all(math.isfinite(v) for v in live["rotation_deg"].values())
    # the same seeded trajectory replays the dataset's views: retrieval finds them, so
    # the error is small (a pose in mm where metres are due would be ~1000× off)
    assert live["position_mm"]["median"] < 100.0


def test_a_missing_dataset_is_one_line_and_exit_2(env, tmp_path):
    r = watchpose(
        "localize", "--camera", "sim", "--tracker", "aruco", "--estimator", NAME,
        "--out", str(tmp_path / "loc"), "--max-frames", "10", *SIM_SIZE,
        env=env,
    )  # fmt: skip
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert f"estimator.{NAME}.dataset" in r.stderr
    assert not (tmp_path / "loc").exists()


def test_in_process_flat_frame_and_retrieval(module, dataset):
    est = module.NearestViewEstimator(None, dataset=str(dataset), size=32)
    ds = Dataset.open(dataset)
    assert est.objects() == [ds.object_id]
    info = est.object_info(ds.object_id)
    assert info.frame == ds[0].sample.pose_frame == "mcs"
    assert info.rigs == (ds.rig.name,)

    flat = Frame(np.full((240, 320, 3), 128, np.uint8), 0, ds.intrinsics, "test", 0)
    e = est.estimate(flat, ds.object_id)
    assert isinstance(e, PoseEstimate)
    assert e.source == "none" and e.pose is None and not e.confident

    # a dataset image itself is its own nearest view
    k = len(ds) // 2
    e = est.estimate(Frame(ds.load_image(k), 0, ds.intrinsics, "test", 0), ds.object_id)
    assert e.source == "regressor" and not e.confident
    assert e.pose is not None
    np.testing.assert_allclose(e.pose.position, ds[k].sample.pose.position)
    est.close()
    est.close()


def test_in_process_bad_options(module, tmp_path):
    with pytest.raises(ConfigError, match="required"):
        module.NearestViewEstimator(None)
    with pytest.raises(ConfigError, match="not a WatchPose dataset"):
        module.NearestViewEstimator(None, dataset=str(tmp_path))
    empty = tmp_path / "empty"  # the sim's first frames see no marker: nothing is kept
    r = watchpose("collect", "--camera", "sim", "--out", str(empty), "--max-frames", "2", *SIM_SIZE)
    assert r.returncode == 0, r.stderr
    with pytest.raises(ConfigError, match="holds no samples"):
        module.NearestViewEstimator(None, dataset=str(empty))
