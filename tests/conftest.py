"""Shared fixtures: synthetic frame folders and the location of ../shared test data."""

from __future__ import annotations

import logging
from pathlib import Path

import cv2
import numpy as np
import pytest

from edge.cli.startup import register_config_sections

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"


def pytest_configure(config: pytest.Config) -> None:
    """The test process starts like the ``watchpose`` host: the wings' config tables are
    registered before any test loads a config."""
    register_config_sections()


@pytest.fixture(autouse=True)
def no_stale_log_handler():
    """After a test that ran :func:`edge.cli.main` (its ``logging.basicConfig`` handler
    writes to that test's captured stderr), drop the handler: a later test's log records
    would otherwise go to a closed stream ("--- Logging error ---" on its stderr)."""
    yield
    root = logging.getLogger()
    for handler in [h for h in root.handlers if type(h) is logging.StreamHandler]:
        root.removeHandler(handler)


def pytest_report_header(config: pytest.Config) -> str | None:
    """Said once at the top of the run: without ``../shared/data`` beside the clone, the
    tests on real marker photos skip (each by the ``shared_data`` fixture)."""
    if (SHARED / "data").is_dir():
        return None
    return f"{SHARED / 'data'} is not here: the tests on real marker photos are skipped"


@pytest.fixture(autouse=True)
def watchpose_home(
    tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch
) -> Path:
    """``WATCHPOSE_HOME`` in a temporary folder: the user registry of every test (and of
    the commands it runs in child processes) is its own, so no test writes into a home."""
    home = tmp_path_factory.mktemp("watchpose-home")
    monkeypatch.setenv("WATCHPOSE_HOME", str(home))
    return home


@pytest.fixture
def shared_data() -> Path:
    """``../shared/data`` (real marker photos); the test is skipped where it is absent."""
    path = SHARED / "data"
    if not path.is_dir():
        pytest.skip("../shared/data is not next to the repository")
    return path


def write_frames(folder: Path, n: int, size: tuple[int, int] = (160, 120)) -> list[Path]:
    """``n`` distinct PNG frames (a moving bright square on noise), named 000000.png …"""
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    paths = []
    w, h = size
    for i in range(n):
        img = rng.integers(0, 60, size=(h, w, 3), dtype=np.uint8)
        x = (i * 7) % (w - 20)
        img[40:60, x : x + 20] = 255
        p = folder / f"{i:06d}.png"
        cv2.imwrite(str(p), img)
        paths.append(p)
    return paths


@pytest.fixture
def frames_dir(tmp_path: Path) -> Path:
    folder = tmp_path / "frames_src"
    write_frames(folder, 25)
    return folder


def small_room():
    """A 5.6 m square room with a 0.4 m box at the origin, object reference 0.45 m above
    it: the layout the trajectory, IMU and WT901 tests walk around."""
    from plugins.sim.trajectory import SceneLayout

    return SceneLayout(
        target_world=np.array([0.0, 0.0, 0.45]),
        T_world_mcs=np.eye(4),
        bounds_min=np.array([-2.8, -2.8, 0.15]),
        bounds_max=np.array([2.8, 2.8, 2.4]),
        obstacles=[(np.array([-0.2, -0.2, 0.0]), np.array([0.2, 0.2, 0.75]))],
    )


@pytest.fixture(scope="session")
def pp_raw(tmp_path_factory):
    """A small simulated *collected* dataset (pump-room, aruco Nestmarker, 640×480, about
    six tracked views at 0.5 / 1 / 2 m) with the marker-free twins in ``truth/``:
    ``(dataset folder, truth folder)``. Shared by the post-processing tests."""
    from bench.simdata import make_dataset

    base = tmp_path_factory.mktemp("pp")
    n = make_dataset(base / "raw", [0.5, 1.0, 2.0], 2, truth_dir=base / "truth", seed=1)
    assert n >= 4
    return base / "raw", base / "truth"


def write_tiny_dataset(out: Path, n: int = 2) -> None:
    """``n`` samples on the 1 m ball written by the dataset sink (what ``collect --out``
    leaves: intrinsics, the aruco Nestmarker as rig), 160×120 images."""
    from edge.host.hookspecs import PluginContext
    from edge.host.registry import PluginHost
    from edge.host.session_info import SessionInfo, SessionSummary
    from edge.rig import nestmarker
    from edge.types import CameraPose, Frame, Intrinsics, Sample

    host = PluginHost(load=["dataset"])
    sink = host.create("sink", "dataset", PluginContext(host=host, out_dir=out), {})
    intr = Intrinsics.from_fov(160, 120, 60.0)
    rig = nestmarker("aruco:DICT_4X4_50", "nested-aruco:DICT_4X4_50", 0)
    sink.open(SessionInfo("s", 0.0, "sim", "aruco", ["dataset"], intr, rig, out, {}))
    for i in range(n):
        pose = CameraPose(np.array([0.1 * i, 0.0, 1.0]), np.array([1.0, 0.0, 0.0, 0.0]))
        image = np.full((120, 160, 3), 40 * i, np.uint8)
        sink.on_sample(Sample(i, i, pose, shell_m=1.0), Frame(image, i, intr, "sim", i))
    sink.close(SessionSummary("s"))
