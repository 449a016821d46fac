"""A decoded marker's interior edges (edge.markers.cells) and the pose refined on edge
crossings (edge.markers.pose.refine_on_edges): exact views with known truth."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from edge.errors import InputError
from edge.markers import cells, pose, refine
from edge.markers.synth import add_noise, look_at_pose, render_elements
from edge.rig import RigElement, nestmarker, square_corners
from edge.types import Frame, Intrinsics
from plugins.aruco.families import ArucoFamily, NestedArucoFamily, aruco_grid, get_dictionary
from plugins.aruco.tracker import ArucoTracker

INTR = Intrinsics.from_fov(1024, 768, 65.0)
GRID = cells.CellGrid(aruco_grid(get_dictionary("DICT_4X4_50"), 0).astype(np.int8), (0, 6))


def project(points: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    return cv2.projectPoints(points, cv2.Rodrigues(R)[0], t, INTR.K, INTR.dist)[0].reshape(-1, 2)


def test_boundaries_polarity_and_runs() -> None:
    g = cells.CellGrid(
        np.array([[0, 0, 0], [0, 1, 1], [0, 0, -1]], dtype=np.int8), (0, 3), outside=cells.LIGHT
    )
    segs, dark, runs = g.boundaries()
    found = {tuple(s): (int(d), tuple(r)) for s, d, r in zip(segs, dark, runs)}
    # column line 1 between rows 1 and 2: dark cell (1, 0) on the left of light (1, 1)
    assert found[(0, 1, 1)] == (-1, (1.0, 2.0))
    # row line 1 between columns 1 and 2, and 2 and 3: dark above, one straight run
    assert found[(1, 1, 1)] == (-1, (1.0, 3.0)) and found[(1, 1, 2)] == (-1, (1.0, 3.0))
    # row line 2 below (1, 1): light above dark; below (1, 2) is unknown: no boundary
    assert found[(1, 2, 1)] == (1, (1.0, 2.0)) and (1, 2, 2) not in found
    # the quad's own edges (lines 0 and 3) are left out
    assert not any(s[1] in (0, 3) for s in segs)


def test_render_cells_puts_edges_at_their_exact_place() -> None:
    img = cells.render_cells(np.array([[0.0, 1.0], [1.0, 0.0]]), 5)  # 2.5 px per cell
    assert img[0, 0] == 0 and img[0, 4] == 255 and img[4, 4] == 0
    assert img[0, 2] == 128  # the middle pixel is half black, half white
    with pytest.raises(InputError):
        cells.render_cells(np.zeros((2, 2)), 0)


def _marker_view(R, t, blur: float, noise: float, seed: int) -> np.ndarray:
    el = RigElement("tag", "aruco:DICT_4X4_50", 0, 0.1)
    # the paper around the marker as white as its white cells (one sheet)
    img = render_elements([el], ArucoFamily().artwork, R, t, INTR, background=255, supersample=4)
    if blur:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    return add_noise(img, noise, np.random.default_rng(seed)) if noise else img


@pytest.mark.parametrize("distance", [0.5, 1.5])
def test_boundary_crossings_lie_on_the_grid_lines(distance: float) -> None:
    R, t = look_at_pose(distance, 35.0, azimuth_deg=20.0, roll_deg=12.0)
    img = _marker_view(R, t, blur=0.8, noise=0.0, seed=0)
    truth = project(square_corners(0.1), R, t)
    found = cells.boundary_crossings(img, truth, GRID)
    assert found is not None
    pts, nrm, ax, kk = found
    assert len(pts) >= 20 and set(np.unique(ax)) == {0, 1}
    # distance of each crossing to its true grid line, and the normals point dark → light
    g0 = np.where(ax[:, None] == 0, np.column_stack([kk, 0 * kk]), np.column_stack([0 * kk, kk]))
    g1 = np.where(
        ax[:, None] == 0, np.column_stack([kk, 6 + 0 * kk]), np.column_stack([6 + 0 * kk, kk])
    )
    a = project(GRID.grid_to_element(g0, 0.1), R, t)
    b = project(GRID.grid_to_element(g1, 0.1), R, t)
    d = b - a
    n = np.column_stack([-d[:, 1], d[:, 0]]) / np.hypot(d[:, 0], d[:, 1])[:, None]
    r = np.sum((pts - a) * n, axis=1)
    assert np.median(np.abs(r)) < 0.02 and np.abs(r).max() < 0.08, (np.median(np.abs(r)), r.max())
    dark = cv2.remap(
        img.astype(np.float32), (pts - 1.0 * nrm).astype(np.float32)[None], None, cv2.INTER_LINEAR
    )
    light = cv2.remap(
        img.astype(np.float32), (pts + 1.0 * nrm).astype(np.float32)[None], None, cv2.INTER_LINEAR
    )
    assert np.all(light > dark)


def test_unresolved_cells_give_no_crossings() -> None:
    R, t = look_at_pose(9.0, 10.0)  # 100 mm at 9 m: 1.5 px per cell
    truth = project(square_corners(0.1), R, t)
    assert cells.boundary_crossings(np.full((768, 1024), 200, np.uint8), truth, GRID) is None


def _lines_and_points(R, t, n: int, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random model edges in the MCS plane, a crossing on the image of each, and unit
    normals of either polarity."""
    A = np.column_stack([rng.uniform(-0.05, 0.05, (n, 2)), np.zeros(n)])
    d = rng.normal(size=(n, 2))
    d /= np.linalg.norm(d, axis=1)[:, None]
    B = A + np.column_stack([0.02 * d, np.zeros(n)])
    X = A + rng.uniform(0.2, 0.8, (n, 1)) * (B - A)
    pa, pb = project(A, R, t), project(B, R, t)
    e = pb - pa
    nrm = np.column_stack([-e[:, 1], e[:, 0]]) / np.hypot(e[:, 0], e[:, 1])[:, None]
    nrm *= rng.choice([-1.0, 1.0], size=(n, 1))
    return project(X, R, t), nrm, np.stack([A, B], axis=1)


def test_refine_on_edges_recovers_pose_and_erosion() -> None:
    rng = np.random.default_rng(4)
    R, t = look_at_pose(1.2, 30.0, azimuth_deg=50.0, roll_deg=5.0)
    pts, nrm, lines = _lines_and_points(R, t, 150, rng)
    R0 = cv2.Rodrigues(cv2.Rodrigues(R)[0] + 0.02)[0]
    out = pose.refine_on_edges(R0, t + 0.01, pts, nrm, lines, INTR)
    assert out is not None
    assert pose.rotation_angle_deg(out[0], R) < 1e-6 and np.linalg.norm(out[1] - t) < 1e-8
    assert out[2] == 0.0 and out[3] < 1e-6
    # every dark area eroded by 0.4 px: the crossings move towards the dark side
    out = pose.refine_on_edges(R0, t + 0.01, pts - 0.4 * nrm, nrm, lines, INTR, 1.0)
    assert out[2] == pytest.approx(0.4, abs=1e-4)
    assert np.linalg.norm(out[1] - t) < 1e-6
    # at most erosion_max_px
    assert pose.refine_on_edges(R0, t, pts - 0.4 * nrm, nrm, lines, INTR, 0.25)[2] == 0.25
    with pytest.raises(InputError):
        pose.refine_on_edges(R, t, np.full((20, 2), np.nan), nrm[:20], lines[:20], INTR)
    assert pose.refine_on_edges(R, t, pts[:5], nrm[:5], lines[:5], INTR) is None


def test_erosion_is_held_where_the_edges_cannot_tell_it_from_the_distance() -> None:
    """One square's four outer edges, all of one polarity: a common shift is a change of
    scale, so δ stays 0 and the distance is not traded for it."""
    R, t = look_at_pose(2.0, 25.0, azimuth_deg=10.0)
    sq = square_corners(0.1)
    f = np.linspace(0.15, 0.85, 20)
    A = np.repeat(sq, 20, axis=0)
    B = np.repeat(np.roll(sq, -1, axis=0), 20, axis=0)
    X = A + np.tile(f, 4)[:, None] * (B - A)
    pts = project(X, R, t) + np.random.default_rng(1).normal(0, 0.03, (80, 2))
    nrm = np.repeat(refine.outward_normals(project(sq, R, t)), 20, axis=0)
    out = pose.refine_on_edges(R, t, pts, nrm, np.stack([A, B], axis=1), INTR, 1.0)
    assert out[2] == 0.0
    assert abs(np.linalg.norm(out[1]) - np.linalg.norm(t)) < 0.01 * np.linalg.norm(t)


def test_light_inside_refinement_of_a_light_square_in_a_dark_frame() -> None:
    R, t = look_at_pose(0.6, 30.0, azimuth_deg=70.0, roll_deg=20.0)
    el = RigElement("tag", "aruco:DICT_4X4_50", 0, 0.1)
    art = lambda e, ppm: np.full((64, 64), 230, np.uint8)  # noqa: E731
    img = render_elements([el], art, R, t, INTR, background=20, supersample=4)
    img = cv2.GaussianBlur(img, (0, 0), 0.8)  # a light square on black, blurred
    truth = project(square_corners(0.1), R, t)
    start = truth + np.random.default_rng(2).normal(0, 0.6, (4, 2))
    got, edges = refine.refine_lines(img, start, light_inside=True)
    assert np.linalg.norm(got - truth, axis=1).max() < 0.02
    assert edges is not None and edges.light_inside
    assert refine.refine_lines(img, start)[1] is None  # read as dark inside it fails


def test_nested_marker_edges_improve_the_rig_pose_at_range() -> None:
    """The nested ArUco Nestmarker 42 px wide (640×480 at 1.2 m: as 2 m at 1024×768), 6
    views: the rig pose refined on the edge crossings (outer edges and the ring's cell
    boundaries) is closer to the truth than the corner solution, in the median."""
    intr = Intrinsics.from_fov(640, 480, 65.0)
    rig = nestmarker("aruco:DICT_4X4_50", "nested-aruco:DICT_4X4_50", 0)
    fams = {"aruco": ArucoFamily(), "nested-aruco": NestedArucoFamily()}
    art = lambda e, ppm: fams[e.family_name].artwork(e, ppm)  # noqa: E731
    with_edges, without = ArucoTracker(None), ArucoTracker(None, edges=False)
    errs = {True: [], False: []}
    rng = np.random.default_rng(8)
    for k in range(6):
        R, t = look_at_pose(1.2, 15.0 + 6 * k, azimuth_deg=60.0 * k, roll_deg=11.0 * k)
        img = render_elements(rig.elements, art, R, t, intr, background=255, supersample=3)
        img = add_noise(cv2.GaussianBlur(img, (0, 0), 0.7), 2.0, rng)
        for edges, tr in ((True, with_edges), (False, without)):
            tr.rig_tracker.reset()
            rp = tr.track(Frame(img, 0, intr, "test", k)).rig_pose
            errs[edges].append(np.linalg.norm(-rp.R.T @ rp.t + R.T @ t))
    assert np.median(errs[True]) < np.median(errs[False]), errs
    assert np.median(errs[True]) < 0.004 * 1.2


def test_reversed_border_tag_crossings_reach_beyond_the_quad() -> None:
    """tagCustom48h12: the detected quad is the border square (cells 2–8 of 10); the data
    ring outside it has its boundaries measured too, on their true grid lines."""
    from plugins.apriltag.families import AprilTagFamily, cell_grid

    el = RigElement("tag", "apriltag:tagCustom48h12", 3, 0.1)
    grid = cell_grid("tagCustom48h12", 3, nested_child=False, has_child=False)
    R, t = look_at_pose(0.7, 30.0, azimuth_deg=15.0, roll_deg=8.0)
    img = render_elements([el], AprilTagFamily().artwork, R, t, INTR, 255, supersample=2)
    img = cv2.GaussianBlur(img, (0, 0), 0.7)
    quad = project(square_corners(0.06), R, t)
    corners, outer = refine.refine_lines(img, quad, light_inside=True)
    edges = cells.element_edges(img, corners, outer, grid)
    seg = project((edges.lines.reshape(-1, 3) * 0.06), R, t).reshape(-1, 2, 2)[edges.line_of]
    d = seg[:, 1] - seg[:, 0]
    n = np.column_stack([-d[:, 1], d[:, 0]]) / np.hypot(d[:, 0], d[:, 1])[:, None]
    r = np.sum((edges.points_px - seg[:, 0]) * n, axis=1)
    L = edges.lines[edges.line_of]  # each line's fixed coordinate (x or y, quad units)
    fixed = np.where(L[:, 0, 0] == L[:, 1, 0], L[:, 0, 0], L[:, 0, 1])
    outside = np.abs(fixed) > 0.5
    assert outside.sum() >= 60  # the data ring beyond the quad (117 here; 17 when it was cut)
    assert np.median(np.abs(r)) < 0.03 and np.percentile(np.abs(r), 95) < 0.1
