"""``watchpose calibrate-camera`` on simulator renders of a ChArUco board with known
intrinsics and lens distortion: from image files and live from a camera plugin.

The board is printed by ``watchpose marker make --charuco`` (its artwork, its board file)
and rendered by the simulator's renderer (``plugins.sim.render``: perspective texture
mapping, the lens distortion through OpenCV's model, area-filtered textures), in the
pump room's light, from poses spread over the image and tilted up to 50°."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from edge import geometry
from edge.cli import build_parser
from edge.host.hookspecs import Registration, hookimpl
from edge.host.registry import PluginHost
from edge.markers.charuco import CharucoSpec
from edge.types import Frame, Intrinsics

TRUE = Intrinsics(
    K=np.array([[620.0, 0.0, 326.0], [0.0, 618.0, 236.0], [0.0, 0.0, 1.0]]),
    dist=np.array([-0.21, 0.09, 0.0008, -0.0006, -0.015]),
    size=(640, 480),
)


def board_renderer(spec: CharucoSpec, intr: Intrinsics):
    """The simulator's renderer with one face: the printed board (white margin of one
    square) lying at the world origin, face up."""
    from plugins.sim.render import Renderer, SceneModel, _rect_face
    from plugins.sim.scene import Scene

    px_per_m = 4000.0
    art = spec.image(px_per_m)
    m = round(spec.square_m * px_per_m)
    tex = cv2.cvtColor(
        cv2.copyMakeBorder(art, m, m, m, m, cv2.BORDER_CONSTANT, value=255), cv2.COLOR_GRAY2BGR
    )
    lu, lv = spec.size_m[0] + 2 * spec.square_m, spec.size_m[1] + 2 * spec.square_m
    face = _rect_face(
        "board",
        "mat",
        np.zeros(3),
        np.array([1.0, 0, 0]),
        np.array([0, -1.0, 0]),
        lu,
        lv,
        np.array([0, 0, 1.0]),
        tex,
    )
    return Renderer(SceneModel(Scene.load("pump-room"), [face], []), intr)


def look_at(position: np.ndarray, target: np.ndarray, roll: float) -> np.ndarray:
    """``R_world←cam`` looking from ``position`` at ``target`` (OpenCV axes), rolled."""
    z = target - position
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=1)
    return R @ geometry.rodrigues([0, 0, roll])


def board_views(spec: CharucoSpec, intr: Intrinsics, n: int, seed: int = 0):
    """``n`` rendered views: tilts 0–50°, distances 0.32–0.55 m, the board placed in
    every part of the image (the aim point moves over the board's surroundings)."""
    rng = np.random.default_rng(seed)
    r = board_renderer(spec, intr)
    for _ in range(n):
        tilt = math.radians(rng.uniform(0, 50))
        az = rng.uniform(0, 2 * math.pi)
        d = rng.uniform(0.32, 0.55)
        pos = d * np.array(
            [math.sin(tilt) * math.cos(az), math.sin(tilt) * math.sin(az), math.cos(tilt)]
        )
        aim = np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.15, 0.15), 0.0])
        yield r.render(look_at(pos, aim, rng.uniform(-0.6, 0.6)), pos).image


def check_recovered(intr: Intrinsics, rms: float, corners: np.ndarray) -> dict[str, float]:
    """K within 0.5 %; the distortion compared as the lens mapping it gives (the
    coefficients trade off against each other), with the true K, at the points of a grid
    inside the image area the views' corners covered (outside it, any model is an
    extrapolation)."""
    K, T = intr.K, TRUE.K
    rel = {
        "fx": abs(K[0, 0] / T[0, 0] - 1),
        "fy": abs(K[1, 1] / T[1, 1] - 1),
        "cx": abs(K[0, 2] / T[0, 2] - 1),
        "cy": abs(K[1, 2] / T[1, 2] - 1),
    }
    assert max(rel.values()) < 0.005, rel  # the 0.5 %
    u, v = np.meshgrid(np.linspace(0, 639, 33), np.linspace(0, 479, 25))
    grid = np.stack([u.ravel(), v.ravel()], 1).astype(np.float32)
    hull = cv2.convexHull(corners.astype(np.float32))
    inside = np.array(
        [cv2.pointPolygonTest(hull, (float(x), float(y)), False) >= 0 for x, y in grid]
    )
    pix = grid[inside].reshape(-1, 1, 2).astype(np.float64)
    rays = cv2.undistortPoints(pix, T, TRUE.dist).reshape(-1, 2)
    pts = np.column_stack([rays, np.ones(len(rays))])
    # the distortion alone: both models with the true K, so a K error is not counted twice
    a, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), T, TRUE.dist)
    b, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), T, intr.dist)
    d = np.linalg.norm((a - b).reshape(-1, 2), axis=1)
    err, err_rms = float(d.max()), float(np.sqrt(np.mean(d**2)))
    assert inside.mean() > 0.6 and err < 0.5 and err_rms < 0.2 and rms < 0.5, (
        inside.mean(),
        err,
        err_rms,
        rms,
    )
    return {
        **rel,
        "mapping_max_px": err,
        "mapping_rms_px": err_rms,
        "area_covered": float(inside.mean()),
        "rms_px": rms,
    }


def all_corners(spec: CharucoSpec, images) -> np.ndarray:
    from edge.markers.charuco import CharucoDetector

    det = CharucoDetector(spec, min_corners=12)
    views = [det.detect(img) for img in images]
    return np.vstack([v.image_points for v in views if v is not None])


def _cli(argv: list[str], host: PluginHost | None = None) -> int:
    host = host or PluginHost()
    args = build_parser(host).parse_args(argv)
    args.host = host
    return args.func(args)


@pytest.fixture(scope="module")
def printed_board(tmp_path_factory) -> tuple[Path, CharucoSpec]:
    out = tmp_path_factory.mktemp("board")
    assert (
        _cli(
            [
                "marker",
                "make",
                "--charuco",
                "7x5",
                "--square-mm",
                "30",
                "--marker-mm",
                "22",
                "--out",
                str(out),
                "--format",
                "png",
                "--dpi",
                "100",
            ]
        )
        == 0
    )
    (board,) = out.glob("*.charuco.json")
    return board, CharucoSpec.load(board)


def test_calibration_from_image_files(
    printed_board, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    board, spec = printed_board
    monkeypatch.setenv("WATCHPOSE_CAMERAS", str(tmp_path / "store"))
    imgs = tmp_path / "views"
    imgs.mkdir()
    for k, img in enumerate(board_views(spec, TRUE, 24)):
        cv2.imwrite(str(imgs / f"view{k:02d}.png"), img)
    cv2.imwrite(str(imgs / "blank.png"), np.full((480, 640, 3), 128, np.uint8))  # no board
    out = tmp_path / "intr.json"
    argv = ["calibrate-camera", "--board", str(board), "--images", str(imgs), "--out", str(out)]
    argv += [
        "--yaml",
        str(tmp_path / "intr.yml"),
        "--report",
        str(tmp_path / "report.json"),
        "--key",
        "bench-cam",
    ]
    assert _cli(argv) == 0
    text = capsys.readouterr()
    assert "blank.png: board not found" in text.err and "RMS reprojection error" in text.out
    report = json.loads((tmp_path / "report.json").read_text())
    intr = Intrinsics.load(out)
    views = [cv2.imread(str(p)) for p in sorted(imgs.glob("view*.png"))]
    figures = check_recovered(intr, report["rms_px"], all_corners(spec, views))
    print(
        "\nfrom files:", {k: round(v, 5) for k, v in figures.items()}, "views", report["views_used"]
    )
    assert len(report["views"]) >= 18 and report["board"]["squares"] == [
        7,
        5,
    ]  # some views show too little board
    yml = Intrinsics.load(tmp_path / "intr.yml")  # OpenCV YAML reads back the same
    assert (
        np.allclose(yml.K, intr.K) and np.allclose(yml.dist, intr.dist) and yml.size == (640, 480)
    )
    from edge import load_camera_intrinsics

    stored = load_camera_intrinsics("bench-cam")
    assert stored is not None and np.allclose(stored.K, intr.K)
    assert load_camera_intrinsics("bench-cam", (320, 240)).fx == pytest.approx(intr.fx / 2)


class BoardCamera:
    """A camera plugin that shows the simulator's board renders (a live source)."""

    live = True
    camera_key = "board-sim-0"

    def __init__(self, ctx, *, frames: int = 60, seed: int = 1) -> None:
        self.frames, self.seed = frames, seed
        self._it = None
        self._i = 0

    def open(self) -> None:
        spec = CharucoSpec.parse("7x5", 30, 22)
        self._it = board_views(spec, TRUE, self.frames, self.seed)
        return None

    def read(self) -> Frame | None:
        img = next(self._it, None)
        if img is None:
            return None
        self._i += 1
        return Frame(
            image=img,
            t_ns=self._i * 200_000_000,
            intrinsics=None,
            source="board-sim",
            index=self._i - 1,
        )

    def close(self) -> None:
        self._it = None


def test_live_collection_with_coverage_hints(
    printed_board, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    board, _ = printed_board
    monkeypatch.setenv("WATCHPOSE_CAMERAS", str(tmp_path / "store"))

    class Plugin:
        @hookimpl
        def watchpose_register_cameras(self):
            return [Registration("board-sim", BoardCamera, "test")]

    host = PluginHost()
    host.register(Plugin(), name="board-sim")
    out = tmp_path / "intr.json"
    argv = ["calibrate-camera", "--board", str(board), "--camera", "board-sim", "--views", "16"]
    argv += [
        "--set",
        "camera.board-sim.frames=50",
        "--every",
        "0.4",
        "--out",
        str(out),
        "--report",
        str(tmp_path / "r.json"),
    ]
    assert _cli(argv, host) == 0
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("view ")]
    assert len(lines) == 16 and "move the board to:" in lines[0]
    # the coverage the hint reports only grows
    cov = [int(ln.split("image covered ")[1].split("%")[0]) for ln in lines]
    assert cov == sorted(cov) and cov[-1] >= 75
    spec = CharucoSpec.load(board)
    seen = all_corners(spec, board_views(spec, TRUE, 50, 1))  # what the camera showed
    rms = json.loads((tmp_path / "r.json").read_text())["rms_px"]
    figures = check_recovered(Intrinsics.load(out), rms, seen)
    print("\nlive:", {k: round(v, 5) for k, v in figures.items()})
    from edge import load_camera_intrinsics

    assert load_camera_intrinsics("board-sim-0") is not None  # stored by the camera's own key


def test_too_few_views_is_one_clear_error(printed_board, tmp_path: Path) -> None:
    from edge.cli import main

    board, spec = printed_board
    imgs = tmp_path / "v"
    imgs.mkdir()
    for k, img in enumerate(board_views(spec, TRUE, 3)):
        cv2.imwrite(str(imgs / f"{k}.png"), img)
    assert (
        main(["calibrate-camera", "--board", str(board), "--images", str(imgs), "--no-store"]) == 2
    )
    assert (
        main(["calibrate-camera", "--board", str(tmp_path / "nope.json"), "--images", str(imgs)])
        == 2
    )
