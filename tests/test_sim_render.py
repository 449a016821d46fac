"""Acceptance tests of the simulator's renderer (issue 3): geometry against OpenCV alone,
motion blur length, determinism, occlusion, the clean (marker-free) view, distortion."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from edge import geometry
from edge.errors import ConfigError, PluginNotFound
from edge.host.hookspecs import PluginContext, hookimpl
from edge.host.registry import PluginHost
from edge.rig import Rig, RigElement, square_corners
from edge.types import Intrinsics
from plugins.sim.camera import SimCamera
from plugins.sim.render import Renderer, SceneModel
from plugins.sim.scene import Part, RigPlacement, Scene, builtin_scenes, rot_z
from plugins.sim.trajectory import make_trajectory

DICT = "DICT_4X4_50"
STILL = {  # human-motion extras off: the camera is exactly where the waypoints say
    "tremor_m": 0.0,
    "tremor_rad": 0.0,
    "aim_jitter_rad": 0.0,
    "roll_jitter_rad": 0.0,
    "swing_rate_hz": 0.0,
    "pause_prob": 0.0,
}


class CvArucoFamily:
    """Test fixture family: ArUco artwork from ``cv2.aruco.generateImageMarker`` (used only
    if no ``aruco`` family plugin is installed)."""

    name = "aruco"

    def artwork(self, element: RigElement, px_per_m: float) -> np.ndarray:
        n = round(element.size_m * px_per_m)
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, element.family_variant))
        cells = d.markerSize + 2
        img = cv2.aruco.generateImageMarker(d, int(element.marker_id), cells * 100)
        return cv2.resize(img, (n, n), interpolation=cv2.INTER_AREA)


class _FixturePlugin:
    @hookimpl
    def watchpose_register_marker_families(self):
        return [CvArucoFamily()]


@pytest.fixture(scope="module")
def host() -> PluginHost:
    h = PluginHost()
    try:
        h.marker_family(f"aruco:{DICT}")
    except PluginNotFound:
        h = PluginHost(entry_points=False)
        h.register(_FixturePlugin(), "test-aruco-family")
    return h


def make_scene(extra_parts=(), rig_xy=(0.5, -0.5), yaw_deg=20.0, elements=None) -> Scene:
    """Floor, a wall, a pump-like box, one rig of plain ArUco elements on a mat."""
    if elements is None:
        elements = (RigElement("big", f"aruco:{DICT}", 3, 0.100),)
    rig = Rig("test-rig", tuple(elements))
    placement = RigPlacement(
        rig=rig,
        R_world_mcs=rot_z(math.radians(yaw_deg)),
        t_world_mcs=np.array([rig_xy[0], rig_xy[1], 0.0005]),
        mat_size_m=(0.2, 0.2),
    )
    parts = [
        Part(
            "body",
            "box",
            np.array([0.6, 0.4, 0.5]),
            np.array([0.0, 0.4, 0.25]),
            colour_bgr=(160, 90, 40),
            texture="rust",
        ),
        *extra_parts,
    ]
    from plugins.sim.scene import Wall

    return Scene(
        name="test",
        parts=parts,
        rigs=[placement],
        reference_m=np.array([0.0, 0.2, 0.3]),
        floor_size_m=(6.0, 6.0),
        walls=[Wall(np.array([-3.0, 3.0]), np.array([3.0, 3.0]), 3.0)],
    )


def still_camera(host, scene: Scene, waypoints, **options) -> SimCamera:
    """A sim camera at rest at each waypoint (one per second, frames at t = 0, 1, …)."""
    wps = [{"t": float(i), "position": p, "look_at": q} for i, (p, q) in enumerate(waypoints)]
    wps.append({"t": float(len(wps)), "position": waypoints[-1][0], "look_at": waypoints[-1][1]})
    traj = make_trajectory("scripted", None, seed=0, waypoints=wps, fps=1.0, **STILL)
    opts = {"motion_blur": False, "noise": False, "auto_exposure": False, **options}
    cam = SimCamera.with_scene(PluginContext(host=host), scene, traj, **opts)
    cam.open()
    return cam


def detect(gray: np.ndarray) -> dict[int, np.ndarray]:
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    params.cornerRefinementWinSize = 5
    params.cornerRefinementMinAccuracy = 0.001
    params.cornerRefinementMaxIterations = 100
    det = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, DICT)), params
    )
    corners, ids, _ = det.detectMarkers(gray)
    if ids is None:
        return {}
    return {int(i): c.reshape(4, 2).astype(np.float64) for i, c in zip(ids.ravel(), corners)}


def refine_by_edge_lines(gray: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Sub-pixel corners as intersections of lines fitted (``cv2.fitLine``) to the
    half-intensity crossings of the marker's outer edges, sampled across each side with
    ``cv2.remap``. ``cornerSubPix`` is biased on the L-shaped outer corners of a blurred
    square (it assumes a saddle); edge lines are not."""
    g = gray.astype(np.float32)
    ctr = corners.mean(axis=0)
    lines = []
    for k in range(4):
        a, b = corners[k], corners[(k + 1) % 4]
        # stay within the one-cell black border (a 4×4 ArUco is 6 cells across)
        cell = min(np.linalg.norm(b - a), np.linalg.norm(corners[k - 1] - a)) / 6.0
        reach = float(np.clip(0.85 * cell, 1.0, 3.0))
        ts = np.linspace(-reach, reach, 121)
        tdir = (b - a) / np.linalg.norm(b - a)
        n = np.array([-tdir[1], tdir[0]])
        if n @ (a - ctr) < 0:
            n = -n  # outward
        pts = []
        for s in np.linspace(0.25, 0.75, 21):
            p = a + s * (b - a)
            xy = (p[None] + ts[:, None] * n[None]).astype(np.float32)
            prof = cv2.remap(
                g, xy[:, 0].reshape(1, -1), xy[:, 1].reshape(1, -1), cv2.INTER_LINEAR
            ).ravel()
            inner, outer = prof[:60].min(), prof[61:].max()  # black border, white sheet
            if outer - inner < 20:
                continue
            half = 0.5 * (inner + outer)
            i = int(np.argmax(prof >= half))
            x = ts[i - 1] + (half - prof[i - 1]) / (prof[i] - prof[i - 1]) * (ts[i] - ts[i - 1])
            pts.append(p + x * n)
        vx, vy, x0, y0 = cv2.fitLine(np.array(pts, np.float32), cv2.DIST_L2, 0, 1e-4, 1e-4).ravel()
        lines.append((np.array([x0, y0], float), np.array([vx, vy], float)))
    out = np.empty((4, 2))
    for k in range(4):  # corner k is where side k-1 meets side k
        (p1, d1), (p2, d2) = lines[k - 1], lines[k]
        st = np.linalg.solve(np.column_stack([d1, -d2]), p2 - p1)
        out[k] = p1 + st[0] * d1
    return out


def view_points(centre, distances, elevation_deg=62.0):
    """A hand-held look at a floor marker from ``distances``, going round it."""
    out = []
    for k, d in enumerate(distances):
        az = math.radians(-120 + 25 * k)
        el = math.radians(elevation_deg - 3 * (k % 3))
        eye = centre + d * np.array(
            [math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)]
        )
        look = centre + np.array([0.01 * d, -0.02 * d, 0.0])  # marker off the image centre
        out.append((eye, look))
    return out


def test_geometry_opencv_detects_corners_and_pose(host):
    """Corners within 0.3 px median (ArUco + cornerSubPix); IPPE pose from edge-line
    corners within 0.2 % of the distance and 0.5° at 0.3–2 m."""
    scene = make_scene()
    centre = scene.primary.t_world_mcs
    distances = [0.3, 0.5, 0.8, 1.2, 1.6, 2.0]
    cam = still_camera(host, scene, view_points(centre, distances))
    errs, line_errs, checked = [], [], 0
    for d in distances:
        frame = cam.read()
        el = frame.truth["elements"]["test-rig/big"]
        assert el["visible"] and el["in_view"]
        found = detect(frame.gray)
        assert 3 in found, f"marker not detected at {d} m"
        e = np.linalg.norm(found[3] - el["corners_px"], axis=1)
        errs.extend(e.tolist())
        c = found[3]
        for _ in range(3):  # re-sample around the improved corners
            c = refine_by_edge_lines(frame.gray, c)
        line_errs.extend(np.linalg.norm(c - el["corners_px"], axis=1).tolist())
        ok, rvec, tvec = cv2.solvePnP(
            square_corners(0.100),
            c,
            cam.intrinsics.K,
            cam.intrinsics.dist,
            flags=cv2.SOLVEPNP_IPPE_SQUARE,
        )
        assert ok
        R, _ = cv2.Rodrigues(rvec)
        t_true = el["t"]
        dist_true = float(np.linalg.norm(t_true))
        assert abs(dist_true - d) < 0.05 * d
        rel = float(np.linalg.norm(tvec.ravel() - t_true)) / dist_true
        ang = geometry.rotation_error_deg_matrices(R, el["R"])
        assert rel <= 0.002, f"{d} m: translation error {rel * 100:.3f} % of distance"
        assert ang <= 0.5, f"{d} m: rotation error {ang:.3f}°"
        checked += 1
    assert checked == len(distances)
    assert float(np.median(errs)) <= 0.3, f"median corner error {np.median(errs):.3f} px"
    assert float(np.median(line_errs)) <= 0.1, f"edge-line corners {np.median(line_errs):.3f} px"
    assert cam.read() is None


def test_geometry_with_lens_distortion(host):
    """Rendered through OpenCV's distortion model, the marker lands where
    ``cv2.projectPoints`` with the distortion says: the detections move with the distorted
    truth (several pixels away from the pinhole projection) and keep the same small
    detector error as an undistorted render of the same view."""
    scene = make_scene()
    centre = scene.primary.t_world_mcs
    views = []
    for eye, look in view_points(centre, [0.45, 0.9]):
        d = np.linalg.norm(eye - centre)
        views.append((eye, look + np.array([0.25, 0.15, 0.0]) * d))  # marker off-centre
    kw = {"width": 640, "height": 480}
    cam_d = still_camera(host, scene, views, distortion="-0.25,0.08,0.001,-0.0005,0", **kw)
    cam_p = still_camera(host, scene, views, **kw)
    diffs, errs = [], []
    for _ in views:
        fd, fp = cam_d.read(), cam_p.read()
        td = fd.truth["elements"]["test-rig/big"]["corners_px"]
        tp = fp.truth["elements"]["test-rig/big"]["corners_px"]
        assert np.max(np.linalg.norm(td - tp, axis=1)) > 3.0  # distortion matters here
        cd, cp = detect(fd.gray)[3], detect(fp.gray)[3]
        errs.extend(np.linalg.norm(cd - td, axis=1).tolist())
        diffs.extend(np.linalg.norm((cd - td) - (cp - tp), axis=1).tolist())
    assert float(np.median(diffs)) <= 0.1, f"distortion adds {np.median(diffs):.3f} px"
    assert float(np.median(errs)) <= 0.5


def test_motion_blur_length_matches_true_image_motion(host):
    """A small bright square on a dark wall, camera panning sideways during the exposure."""
    dot = Part(
        "dot",
        "box",
        np.array([0.012, 0.004, 0.012]),
        np.array([0.0, 1.0, 1.0]),
        colour_bgr=(250, 250, 250),
        texture="paint",
    )
    wall = Part(
        "board",
        "box",
        np.array([4.0, 0.02, 2.0]),
        np.array([0.0, 1.02, 1.0]),
        colour_bgr=(12, 12, 12),
        texture="paint",
    )
    scene = make_scene(extra_parts=[dot, wall])
    scene.parts = [dot, wall]  # nothing else in view
    scene.lights = []
    scene.ambient = 1.0
    exposure = 1.0 / 25.0
    wps = [
        {"t": 0.0, "position": [-0.3, 0.0, 1.0], "look_at": [-0.3, 1.0, 1.0]},
        {"t": 1.0, "position": [0.3, 0.0, 1.0], "look_at": [0.3, 1.0, 1.0]},
    ]
    traj = make_trajectory("scripted", None, seed=0, waypoints=wps, fps=1.0, **STILL)
    cam = SimCamera.with_scene(
        PluginContext(host=host),
        scene,
        traj,
        width=480,
        height=360,
        noise=False,
        auto_exposure=False,
        motion_blur=True,
        exposure_s=exposure,
    )
    cam.open()
    lengths = []
    for t in (0.35, 0.5, 0.62):
        img, _, info = cam.render_frame(t, 0)
        assert info["subframes"] > 5
        gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(np.float64)
        # True motion of the dot's centre in the image during the exposure.
        pts = []
        for tt in (t - exposure / 2, t + exposure / 2):
            R, C = traj.pose(tt)
            x = R.T @ (np.array([0.0, 0.998, 1.0]) - C)
            pts.append((cam.intrinsics.K @ (x / x[2]))[:2])
        true_len = float(np.linalg.norm(pts[1] - pts[0]))
        row = round(0.5 * (pts[0][1] + pts[1][1]))
        x0 = max(0, int(min(pts[0][0], pts[1][0]) - 2 * true_len))
        x1 = int(max(pts[0][0], pts[1][0]) + 2 * true_len)
        band = gray[row - 6 : row + 7, x0:x1]
        profile = band.sum(axis=0) - 13 * np.median(band)
        above = np.nonzero(profile >= 0.5 * profile.max())[0]
        lo, hi = above.min(), above.max()

        def cross(i, j, p=profile):  # sub-pixel half-maximum crossing between samples i, j
            half = 0.5 * p.max()
            return i + (half - p[i]) / (p[j] - p[i]) * (j - i)

        # A dot of width w dragged over L pixels: its row profile is a trapezoid whose
        # full width at half maximum is L (support L + w, plateau L − w).
        measured = cross(hi, hi + 1) - cross(lo, lo - 1)
        lengths.append((measured, true_len))
        assert true_len > 8.0
        assert abs(measured - true_len) <= 0.2 * true_len, (
            f"blur {measured:.2f} px vs {true_len:.2f} px"
        )
    # sanity: the blur grows with speed (the minimum-jerk path is fastest at t = 0.5)
    assert lengths[1][1] > lengths[0][1]


def test_same_seed_gives_identical_frames_and_other_seed_differs(host):
    scene = make_scene()
    opts = {
        "trajectory": "traditional",
        "frames": 2,
        "width": 160,
        "height": 120,
        "noise": True,
        "motion_blur": True,
        "jpeg_quality": 80,
    }

    def frames(seed):
        cam = SimCamera.with_scene(PluginContext(host=host), scene, None, seed=seed, **opts)
        cam.open()
        out = [cam.read().image.tobytes() for _ in range(2)]
        cam.close()
        return out

    a, b, c = frames(5), frames(5), frames(6)
    assert a == b
    assert a != c


def test_occlusion_box_hides_marker(host):
    """A red box between camera and marker: truth says hidden and the pixels show the box."""
    centre = np.array([0.5, -0.5, 0.0])
    eye = centre + np.array([0.0, -0.9, 0.7])
    # the box sits on the line of sight, halfway
    mid = 0.5 * (centre + eye)
    blocker = Part(
        "blocker", "box", np.array([0.3, 0.05, 0.3]), mid, colour_bgr=(20, 20, 230), texture="paint"
    )
    scene = make_scene(extra_parts=[blocker], yaw_deg=0.0)
    cam = still_camera(host, scene, [(eye, centre), (eye + np.array([0.0, 0.0, 0.6]), centre)])
    frame = cam.read()
    el = frame.truth["elements"]["test-rig/big"]
    assert el["in_view"] and not el["visible"]
    assert not np.any(el["corners_visible"])
    assert el["visible_fraction"] == 0.0
    for u, v in np.round(el["corners_px"]).astype(int):
        b, g, r = frame.image[v, u].astype(int)
        assert r > 120 and r > 2 * g and r > 2 * b, f"pixel {u},{v} is {b, g, r}, not the red box"
    assert 3 not in detect(frame.gray)
    # From higher up the camera looks over the box: visible again and detected.
    frame = cam.read()
    el = frame.truth["elements"]["test-rig/big"]
    assert el["visible"] and el["visible_fraction"] == 1.0
    assert 3 in detect(frame.gray)


def test_clean_view_has_no_marker_and_matches_elsewhere(host):
    scene = make_scene()
    centre = scene.primary.t_world_mcs
    cam = still_camera(
        host, scene, view_points(centre, [0.5]), render_clean=True, width=512, height=384
    )
    frame = cam.read()
    clean = frame.truth["clean_image"]
    el = frame.truth["elements"]["test-rig/big"]
    assert clean.shape == frame.image.shape
    poly = np.round(el["corners_px"]).astype(np.int32)
    mask = np.zeros(frame.image.shape[:2], np.uint8)
    cv2.fillConvexPoly(mask, poly, 255)
    inner = cv2.erode(mask, np.ones((5, 5), np.uint8)) > 0
    g_img = frame.gray[inner].astype(float)
    g_clean = cv2.cvtColor(clean, cv2.COLOR_BGR2GRAY)[inner].astype(float)
    assert g_img.std() > 40  # black and white marker cells
    assert g_clean.std() < 3  # homogeneous sheet
    outside = cv2.dilate(mask, np.ones((9, 9), np.uint8)) == 0
    assert np.array_equal(frame.image[outside], clean[outside])
    assert 3 not in detect(cv2.cvtColor(clean, cv2.COLOR_BGR2GRAY))


def test_nested_children_drawn_on_top(host):
    """A 40 mm element inside the 100 mm one (largest first): both are detected where the
    truth says, with their own ids."""
    elements = (
        RigElement("big", f"aruco:{DICT}", 3, 0.100),
        RigElement("small", f"aruco:{DICT}", 7, 0.020, t=np.array([0.0, 0.0, 0.0]), parent="big"),
        RigElement("extra", f"aruco:{DICT}", 9, 0.040, t=np.array([0.0, 0.075, 0.0])),
    )
    scene = make_scene(elements=elements)
    centre = scene.primary.t_world_mcs
    cam = still_camera(host, scene, view_points(centre, [0.35]))
    frame = cam.read()
    found = detect(frame.gray)
    for key, mid in (("big", 3), ("extra", 9)):
        el = frame.truth["elements"][f"test-rig/{key}"]
        assert mid in found, key
        assert np.median(np.linalg.norm(found[mid] - el["corners_px"], axis=1)) < 0.5
    # the small one sits over the big one's centre cells: big's pattern there is replaced
    small = frame.truth["elements"]["test-rig/small"]["corners_px"]
    assert small[:, 0].min() > frame.truth["elements"]["test-rig/big"]["corners_px"][:, 0].min()


def test_builtin_scenes_load_and_bad_scene_is_named(tmp_path):
    names = builtin_scenes()
    assert {"pump-room", "narrow-bay"} <= set(names)
    for name in names:
        s = Scene.load(name)
        lo, hi = s.camera_bounds()
        assert np.all(lo < hi)
        assert s.primary.rig.element("big").size_m == pytest.approx(0.100)
        assert s.primary.rig.element("small").size_m == pytest.approx(0.040)
        layout = s.layout()
        assert np.allclose(layout.T_world_mcs[:3, 2], [0, 0, 1])  # face up
    narrow = Scene.load("narrow-bay")
    assert narrow.camera_bounds()[1][1] - narrow.camera_bounds()[0][1] < 2.0  # cramped
    bad = tmp_path / "bad.toml"
    bad.write_text(names["pump-room"].read_text().replace('shape = "box"', 'shape = "sphere"', 1))
    with pytest.raises(ConfigError, match="shape"):
        Scene.load(bad)
    with pytest.raises(ConfigError, match="not a built-in scene"):
        Scene.load("no-such-scene")
    bad.write_text('name = "x"\ncolor = 1\n')
    with pytest.raises(ConfigError, match="unknown key 'color'"):
        Scene.load(bad)


def test_depth_buffer_handles_intersecting_boxes(host):
    """Two boxes crossing each other (painter's order cannot draw this): each wins where it
    is nearer."""
    a = Part(
        "a",
        "box",
        np.array([0.6, 0.05, 0.3]),
        np.array([0.0, 1.0, 1.0]),
        R=geometry.rodrigues([0, 0, 0.5]),
        colour_bgr=(230, 30, 30),
        texture="paint",
    )
    b = Part(
        "b",
        "box",
        np.array([0.6, 0.05, 0.3]),
        np.array([0.0, 1.0, 1.0]),
        R=geometry.rodrigues([0, 0, -0.5]),
        colour_bgr=(30, 230, 30),
        texture="paint",
    )
    scene = make_scene(extra_parts=[a, b])
    scene.parts = [a, b]
    intr = Intrinsics.from_fov(320, 240, 65)
    r = Renderer(SceneModel.build(scene, host), intr)
    eye = np.array([0.0, 0.0, 1.0])
    out = r.render(geometry.look_at(eye, [0.0, 1.0, 1.0]), eye)
    row = out.image[120]
    # a (turned +0.5 rad) is nearer on the left (image x = world x), b on the right
    left, right = row[100:150].mean(axis=0), row[170:220].mean(axis=0)
    assert left[0] > 2 * left[1] and right[1] > 2 * right[0], (left, right)
