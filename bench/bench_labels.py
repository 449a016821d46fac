"""Label accuracy on independently rendered views: every tracker beside the raw library.

The views do **not** go through the project's renderers (``edge.markers.synth``,
``plugins/sim``): the artwork is OpenCV's ``cv2.aruco.generateImageMarker`` (``DICT_4X4_50``
and ``DICT_APRILTAG_36h11``, the AprilTag library's tag36h11 codes, drawn by OpenCV) or the
printed sheet PNG that ``watchpose marker make`` writes (the Nestmarkers, the Hiro pattern
marker), placed on a sheet of paper and warped with ``cv2.warpPerspective`` onto a 4×
super-sampled canvas (from a mip level of the artwork no finer than the canvas), brought
down with ``INTER_AREA``, then Gaussian blur and sensor noise. Camera 1024×768, 65°
horizontal field of view (f = 804 px, the paper's webcam), no distortion.

    .venv/bin/python -m bench.bench_labels                 # everything (~10 min)
    .venv/bin/python -m bench.bench_labels --only single   # single-tag views
    .venv/bin/python -m bench.bench_labels --only nest     # the Nestmarkers by distance
    .venv/bin/python -m bench.bench_labels --quick         # fewer views, a smoke run

* **single**: one 100 mm square (the black square) per view, 0.3–2.5 m, tilt 0–55°,
  random azimuth, roll and aim (the marker anywhere in the middle 60 % of the image), blur
  σ 0.4–1.0 px, noise σ 2; the same poses for the ``DICT_4X4_50`` marker, the tag36h11
  tag and the Hiro marker. Trackers (reset for every view: no temporal help) and raw
  libraries (corners solved by ``SOLVEPNP_IPPE_SQUARE`` unless they pose the tag
  themselves) side by side.
* **nest**: the printed Nestmarker of each tracker (nested ArUco, nested AprilTag
  tagCustom48h12, ARToolKit), 0.3–4 m, tilt 0–55°, the same blur and noise.

Figures per row: views, misses (no pose), camera position error in % of the distance
(median, p95), rotation error in degrees (median, p95). The camera position is
``−Rᵀt`` in the marker's frame; its error is what a label's position error is.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import cv2
import numpy as np

from bench.harness import imread
from edge import geometry
from edge.host.hookspecs import PluginContext
from edge.host.registry import PluginHost
from edge.markers.synth import look_at_pose
from edge.rig import Rig, RigElement
from edge.types import Frame, Intrinsics

WIDTH, HEIGHT, HFOV = 1024, 768, 65.0
SUPERSAMPLE = 4
NOISE = 2.0
BLUR = (0.4, 1.0)
PAPER, INK, BACKGROUND = 215.0, 25.0, 120.0  # grey levels of white paper, black ink, table
SINGLE_SIDE_M = 0.100
SINGLE_DISTANCES = (0.3, 0.5, 0.8, 1.2, 1.7, 2.5)
NEST_DISTANCES = (0.3, 0.5, 0.8, 1.2, 1.6, 2.0, 2.5, 3.0, 4.0)
MAX_TILT = 55.0
PAGE_MM = (210.0, 297.0)  # A4: the sheet is printed on it
# ../shared/data next to the repository (as the tests find it), or WATCHPOSE_SHARED_DATA
SHARED_DATA = Path(
    os.environ.get("WATCHPOSE_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared/data")
)
HIRO_PATT = SHARED_DATA / "real-markers/artoolkitx_patt"


@dataclass
class Artwork:
    """A printed sheet: grey uint8 image (0 ink, 255 paper), the affine map from its
    pixel centres to the MCS plane (3×3, rows x, y in metres, 1) and the marker's size."""

    image: np.ndarray
    png_to_mcs: np.ndarray
    half_m: float  # half the side of the largest marker square (m)
    levels: list[tuple[np.ndarray, np.ndarray]] | None = None

    def mips(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Mip levels (image, png_to_mcs), each half the previous size (``INTER_AREA``)."""
        if self.levels is None:
            img, A = self.image, self.png_to_mcs
            # white paper to a multiple of 2^8 px on each axis, so that every halving is
            # exact (an odd size would rescale a level by (2n + 1) / 2n)
            h, w = img.shape
            img = cv2.copyMakeBorder(img, 0, -h % 256, 0, -w % 256, cv2.BORDER_CONSTANT, value=255)
            self.levels = [(img, A)]
            while min(img.shape) > 64:
                img = cv2.resize(img, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
                # level pixel centre u' ↔ level-0 coordinate 2u' + 0.5
                A = A @ np.array([[2.0, 0, 0.5], [0, 2.0, 0.5], [0, 0, 1]])
                self.levels.append((img, A))
        return self.levels


def on_page(
    img: np.ndarray, A: np.ndarray, half_m: float, page_mm: tuple[float, float] = PAGE_MM
) -> Artwork:
    """``img`` (pixel → MCS map ``A``) centred on a white page of ``page_mm`` (a printed
    sheet lies on paper larger than its own margins)."""
    s = A[0, 0]  # metres per pixel
    w, h = (round(v / 1000.0 / s) for v in page_mm)
    left, top = max(0, (w - img.shape[1]) // 2), max(0, (h - img.shape[0]) // 2)
    right = max(0, w - img.shape[1] - left)
    bottom = max(0, h - img.shape[0] - top)
    page = cv2.copyMakeBorder(img, top, bottom, left, right, cv2.BORDER_CONSTANT, value=255)
    shift = np.array([[1.0, 0, -left], [0, 1.0, -top], [0, 0, 1]])
    return Artwork(page, A @ shift, half_m)


def opencv_marker(dictionary: int, marker_id: int, side_m: float) -> Artwork:
    """``generateImageMarker`` artwork (border of 1 cell, ≤ 0.1 mm per pixel, exact binary
    cells) on a white page; the MCS origin at the marker's centre, y up."""
    d = cv2.aruco.getPredefinedDictionary(dictionary)
    cells = d.markerSize + 2
    px_per_cell = int(np.ceil(side_m / cells / 1e-4))
    n = cells * px_per_cell
    marker = cv2.aruco.generateImageMarker(d, marker_id, n, borderBits=1)
    s = side_m / n  # metres per pixel
    c = (n - 1) / 2.0
    A = np.array([[s, 0, -c * s], [0, -s, c * s], [0, 0, 1.0]])
    return on_page(marker, A, side_m / 2)


def printed_sheet(rig: Rig, host: PluginHost, dpi: float = 300.0) -> Artwork:
    """The PNG ``watchpose marker make`` writes for ``rig`` on a white page, and its pixel
    → MCS map (from the sheet layout: MCS x0, y0 at the top-left margin corner, pixel
    centres at ``(i + 0.5) / k`` mm)."""
    from edge.cli import marker
    from edge.cli.sheet import MARGIN_MM

    with tempfile.TemporaryDirectory() as tmp:
        marker.make(rig, host, Path(tmp), dpi, ["png"], "sheet")
        img = imread(str(Path(tmp) / "sheet.png"), cv2.IMREAD_GRAYSCALE)
    sheet = marker.layout(rig)
    k = dpi / 25.4  # px per mm
    mm = 1e-3
    A = np.array(
        [
            [mm / k, 0, (0.5 / k - MARGIN_MM) * mm + sheet.x0_m],
            [0, -mm / k, sheet.y0_m - (0.5 / k - MARGIN_MM) * mm],
            [0, 0, 1.0],
        ]
    )
    return on_page(img, A, max(float(np.abs(e.corners_mcs()).max()) for e in rig.elements))


def render(
    art: Artwork,
    R: np.ndarray,
    t: np.ndarray,
    intr: Intrinsics,
    blur_px: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """The sheet seen by a camera at ``T_cam←MCS = (R, t)``: grey uint8 of ``intr.size``."""
    w, h = intr.size
    ss = SUPERSAMPLE
    # supersampled pixel centre i ↔ image coordinate (i + 0.5) / ss − 0.5
    S = np.array([[ss, 0, 0.5 * ss - 0.5], [0, ss, 0.5 * ss - 0.5], [0, 0, 1.0]])
    P = intr.K @ np.column_stack([R[:, 0], R[:, 1], np.reshape(t, 3)])  # MCS plane → image
    depth = float(np.reshape(t, 3)[2])
    canvas_px_per_m = ss * intr.fx / depth
    img, A = art.mips()[0]
    for lvl_img, lvl_A in art.mips():
        if lvl_A[0, 0] * canvas_px_per_m > 1.0:  # this level is coarser than the canvas
            break
        img, A = lvl_img, lvl_A
    H = S @ P @ A
    # warp only the bounding box of the page (the rest of the image is the table), from
    # the part of the page that lands there
    sh, sw = img.shape
    edge = np.array(
        [[-0.5, -0.5, 1], [sw - 0.5, -0.5, 1], [sw - 0.5, sh - 0.5, 1], [-0.5, sh - 0.5, 1]]
    )
    q = edge @ H.T
    q = q[:, :2] / q[:, 2:]
    x0, y0 = (max(0, int(np.floor(v / ss)) * ss - ss) for v in q.min(axis=0))
    x1, y1 = (int(np.ceil(v / ss)) * ss + ss for v in q.max(axis=0))
    x1, y1 = min(x1, w * ss), min(y1, h * ss)
    out: np.ndarray = np.full((h, w), BACKGROUND, np.float32)
    if x1 > x0 and y1 > y0:
        roi = np.array([[x0, y0, 1], [x1, y0, 1], [x1, y1, 1], [x0, y1, 1]], np.float64)
        back = roi @ np.linalg.inv(H).T
        back = back[:, :2] / back[:, 2:]
        u0, v0 = (max(0, int(np.floor(v)) - 2) for v in back.min(axis=0))
        u1, v1 = (int(np.ceil(v)) + 3 for v in back.max(axis=0))
        crop = img[v0 : min(v1, sh), u0 : min(u1, sw)].astype(np.float32)
        T = np.array([[1.0, 0, -x0], [0, 1.0, -y0], [0, 0, 1]])
        U = np.array([[1.0, 0, u0], [0, 1.0, v0], [0, 0, 1]])
        big = cv2.warpPerspective(
            crop,
            T @ H @ U,
            (x1 - x0, y1 - y0),
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=-1.0,
        )
        grey = np.where(big < 0, BACKGROUND, INK + (PAPER - INK) * big / 255.0)
        out[y0 // ss : y1 // ss, x0 // ss : x1 // ss] = cv2.resize(
            grey.astype(np.float32),
            ((x1 - x0) // ss, (y1 - y0) // ss),
            interpolation=cv2.INTER_AREA,
        )
    if blur_px > 0:
        out = cv2.GaussianBlur(out, (0, 0), blur_px)
    out = out + rng.normal(0.0, NOISE, out.shape)
    return cast("np.ndarray", np.clip(np.rint(out), 0, 255).astype(np.uint8))


def random_view(
    distance: float, rng: np.random.Generator, intr: Intrinsics, half_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """``T_cam←MCS`` at ``distance`` from the marker centre, tilt 0–55°, random azimuth
    and roll, aimed so that the centre lands in the middle 60 % of the image; drawn again
    until the square of half-side ``half_m`` (m, the marker with its quiet zone) is wholly
    inside the image."""
    w, h = intr.size
    corners = np.array([[-1, 1, 0], [1, 1, 0], [1, -1, 0], [-1, -1, 0]], np.float64) * half_m
    while True:
        R, t = look_at_pose(
            distance, rng.uniform(0, MAX_TILT), rng.uniform(0, 360), rng.uniform(0, 360)
        )
        # turn the camera a little about its own centre: the marker leaves the image centre
        du, dv = rng.uniform(-0.3, 0.3) * w, rng.uniform(-0.3, 0.3) * h
        turn = geometry.rodrigues(
            np.array([-np.arctan2(dv, intr.fy), np.arctan2(du, intr.fx), 0.0])
        )
        R, t = turn @ R, turn @ t
        cam = corners @ R.T + t
        uv = cam[:, :2] / cam[:, 2:] * [intr.fx, intr.fy] + intr.K[:2, 2]
        if np.all(cam[:, 2] > 0) and np.all((uv > 2) & (uv < [w - 3, h - 3])):
            return R, t


def errors(
    R_est: np.ndarray, t_est: np.ndarray, R: np.ndarray, t: np.ndarray
) -> tuple[float, float]:
    """(camera position error in % of the distance, rotation error in degrees)."""
    c_est = -np.asarray(R_est).T @ np.reshape(t_est, 3)
    c = -R.T @ np.reshape(t, 3)
    return (
        100.0 * float(np.linalg.norm(c_est - c) / np.linalg.norm(c)),
        geometry.rotation_error_deg_matrices(R_est, R),
    )


def ippe(
    corners: np.ndarray, side_m: float, intr: Intrinsics
) -> tuple[np.ndarray, np.ndarray] | None:
    """Raw-library pose: ``SOLVEPNP_IPPE_SQUARE`` (OpenCV's best solution) of 4 corners."""
    h = side_m / 2
    obj = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], np.float64)
    ok, rvec, tvec = cv2.solvePnP(
        obj,
        np.asarray(corners, np.float64).reshape(4, 2),
        intr.K,
        intr.dist,
        flags=cv2.SOLVEPNP_IPPE_SQUARE,
    )
    if not ok:
        return None
    return cv2.Rodrigues(rvec)[0], tvec.reshape(3)


# -- the methods: each maps (grey image, intrinsics) → (R, t) of T_cam←MCS or None -------

Method = Callable[[np.ndarray, Intrinsics], tuple[np.ndarray, np.ndarray] | None]


def tracker_method(host: PluginHost, name: str, rig: Rig, **options: Any) -> Method:
    tr = host.create("tracker", name, PluginContext(host=host, rig=rig), options)

    def run(gray: np.ndarray, intr: Intrinsics) -> tuple[np.ndarray, np.ndarray] | None:
        tr.close() if not hasattr(tr, "reset") else tr.reset()
        tk = tr.track(Frame(gray, 0, intr, "bench", 0))
        rp = tk.rig_pose
        return None if rp is None else (rp.R, rp.t)

    run.tracker = tr  # type: ignore[attr-defined]
    return run


def opencv_aruco_method(dictionary: int, refinement: int, side_m: float) -> Method:
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = refinement
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(dictionary), params)

    def run(gray: np.ndarray, intr: Intrinsics) -> tuple[np.ndarray, np.ndarray] | None:
        corners, ids, _ = det.detectMarkers(gray)
        if ids is None or 0 not in ids.ravel():
            return None
        j = int(np.flatnonzero(ids.ravel() == 0)[0])
        return ippe(corners[j], side_m, intr)

    return run


def pupil_method(side_m: float, own_pose: bool) -> Method:
    from plugins.apriltag.detector import DetectorParams, shared_detector

    det = shared_detector()
    flip = np.diag([-1.0, 1.0, -1.0])

    def run(gray: np.ndarray, intr: Intrinsics) -> tuple[np.ndarray, np.ndarray] | None:
        if own_pose:
            found = det.detect_raw(
                gray,
                ("tag36h11",),
                DetectorParams(),
                camera_params=(intr.fx, intr.fy, intr.K[0, 2] + 0.5, intr.K[1, 2] + 0.5),
                tag_size=side_m,
            )
            found = [d for d in found if d.tag_id == 0]
            if not found:
                return None
            return np.asarray(found[0].pose_R) @ flip, np.asarray(found[0].pose_t).reshape(3)
        found = [d for d in det.detect(gray, ("tag36h11",), DetectorParams()) if d.tag_id == 0]
        return ippe(found[0].corners, side_m, intr) if found else None

    return run


def artoolkit_raw_method(host: PluginHost, rig: Rig, side_m: float) -> Method:
    tr = host.create("tracker", "artoolkit", PluginContext(host=host, rig=rig), {})

    def run(gray: np.ndarray, intr: Intrinsics) -> tuple[np.ndarray, np.ndarray] | None:
        found = tr.raw_detect(gray)
        return ippe(found[0].corners, side_m, intr) if found else None

    return run


# -- running and printing -------------------------------------------------------------


@dataclass
class Row:
    views: int
    misses: int
    wrong: int
    pos: np.ndarray
    rot: np.ndarray

    def as_dict(self) -> dict[str, Any]:
        p, r = self.pos, self.rot
        out: dict[str, float] = {
            "views": self.views, "misses": self.misses, "wrong_over_10deg": self.wrong
        }  # fmt: skip
        if p.size:
            out.update(
                pos_median_pct=float(np.median(p)),
                pos_p95_pct=float(np.percentile(p, 95)),
                rot_median_deg=float(np.median(r)),
                rot_p95_deg=float(np.percentile(r, 95)),
            )
        return out


def evaluate(
    art: Artwork,
    methods: dict[str, Method],
    distances: tuple[float, ...],
    views: int,
    seed: int,
) -> dict[str, dict[float, Row]]:
    """Every method on the same rendered views (the same seed gives the same poses, blur
    and noise for every artwork)."""
    intr = Intrinsics.from_fov(WIDTH, HEIGHT, HFOV)
    res: dict[str, dict[float, list[Any]]] = {m: {} for m in methods}
    half_m = 1.2 * art.half_m
    for d in distances:
        rng = np.random.default_rng([seed, round(d * 1000)])
        for _ in range(views):
            R, t = random_view(d, rng, intr, half_m)
            gray = render(art, R, t, intr, rng.uniform(*BLUR), rng)
            for name, m in methods.items():
                out = m(gray, intr)
                res[name].setdefault(d, []).append(None if out is None else errors(*out, R, t))
    table: dict[str, dict[float, Row]] = {}
    for name, by_d in res.items():
        table[name] = {}
        for d, errs in by_d.items():
            ok = np.array([e for e in errs if e is not None]).reshape(-1, 2)
            table[name][d] = Row(
                len(errs),
                sum(e is None for e in errs),
                int(np.sum(ok[:, 1] > 10.0)),
                ok[:, 0],
                ok[:, 1],
            )
    return table


def pooled(rows: dict[float, Row], upto: float = np.inf) -> Row:
    sel = [r for d, r in rows.items() if d <= upto]
    return Row(
        sum(r.views for r in sel),
        sum(r.misses for r in sel),
        sum(r.wrong for r in sel),
        np.concatenate([r.pos for r in sel]),
        np.concatenate([r.rot for r in sel]),
    )


def print_table(title: str, table: dict[str, dict[float, Row]]) -> None:
    print(f"\n== {title}")
    dists = sorted(next(iter(table.values())))
    print(f"{'method':44s} " + " ".join(f"{d:>15.2f}" for d in dists) + f" {'all':>22s}")
    for name, rows in table.items():
        cells = []
        for d in dists:
            r = rows[d]
            cells.append(
                f"{np.median(r.pos):6.3f}/{np.percentile(r.pos, 95):5.2f}"
                + (f"m{r.misses}" if r.misses else "  ")
                if r.pos.size
                else f"{'—':>13s}m{r.misses}"
            )
        p = pooled(rows)
        print(
            f"{name:44s} "
            + " ".join(f"{c:>15s}" for c in cells)
            + f"  {np.median(p.pos):6.3f}/{np.percentile(p.pos, 95):5.2f} "
            f"{np.median(p.rot):5.3f}° m{p.misses} w{p.wrong}"
        )


def single_rig(family: str, marker_id: int | str, params: dict[str, Any] | None = None) -> Rig:
    return Rig(
        "single", (RigElement("tag", family, marker_id, SINGLE_SIDE_M, params=params or {}),)
    )


def bench_single(host: PluginHost, views: int, raw: bool = True) -> dict[str, Any]:
    A = cv2.aruco
    art_aruco = opencv_marker(A.DICT_4X4_50, 0, SINGLE_SIDE_M)
    art_tag = opencv_marker(A.DICT_APRILTAG_36h11, 0, SINGLE_SIDE_M)
    hiro_rig = single_rig("artoolkit", "hiro", {"pattern": str(HIRO_PATT / "hiro.patt")})
    art_hiro = printed_sheet(hiro_rig, host)
    s = SINGLE_SIDE_M
    out = {}
    sets = {
        "DICT_4X4_50 id 0 (generateImageMarker)": (
            art_aruco,
            {
                "aruco tracker": tracker_method(host, "aruco", single_rig("aruco:DICT_4X4_50", 0)),
                "OpenCV CORNER_REFINE_NONE + IPPE": opencv_aruco_method(
                    A.DICT_4X4_50, A.CORNER_REFINE_NONE, s
                ),
                "OpenCV CORNER_REFINE_SUBPIX + IPPE": opencv_aruco_method(
                    A.DICT_4X4_50, A.CORNER_REFINE_SUBPIX, s
                ),
                "OpenCV CORNER_REFINE_CONTOUR + IPPE": opencv_aruco_method(
                    A.DICT_4X4_50, A.CORNER_REFINE_CONTOUR, s
                ),
            },
        ),
        "tag36h11 id 0 (generateImageMarker)": (
            art_tag,
            {
                "apriltag tracker": tracker_method(
                    host, "apriltag", single_rig("apriltag:tag36h11", 0), families="tag36h11"
                ),
                "aruco tracker (DICT_APRILTAG_36h11)": tracker_method(
                    host,
                    "aruco",
                    single_rig("aruco:DICT_APRILTAG_36H11", 0),
                    dictionary="DICT_APRILTAG_36H11",
                ),
                "pupil_apriltags own pose": pupil_method(s, own_pose=True),
                "pupil_apriltags corners + IPPE": pupil_method(s, own_pose=False),
                "OpenCV CORNER_REFINE_SUBPIX + IPPE": opencv_aruco_method(
                    A.DICT_APRILTAG_36h11, A.CORNER_REFINE_SUBPIX, s
                ),
                "OpenCV CORNER_REFINE_APRILTAG + IPPE": opencv_aruco_method(
                    A.DICT_APRILTAG_36h11, A.CORNER_REFINE_APRILTAG, s
                ),
            },
        ),
        "Hiro pattern marker (marker make PNG)": (
            art_hiro,
            {
                "artoolkit tracker": tracker_method(host, "artoolkit", hiro_rig),
                "arGetLine corners + IPPE (raw)": artoolkit_raw_method(host, hiro_rig, s),
            },
        ),
    }
    for title, (art, methods) in sets.items():
        if not raw:
            methods = {k: v for k, v in methods.items() if "tracker" in k}
        table = evaluate(art, methods, SINGLE_DISTANCES, views, seed=14)
        print_table(f"single {title}: position error % of distance median/p95 (mN = misses)", table)
        out[title] = {
            m: {str(d): r.as_dict() for d, r in rows.items()} | {"all": pooled(rows).as_dict()}
            for m, rows in table.items()
        }
    return out


def bench_nest(
    host: PluginHost, views: int, trackers: list[str], compare: list[tuple[str, object]]
) -> dict[str, Any]:
    """Each tracker on its printed Nestmarker; every ``compare`` option (key, value) adds a
    row of the same tracker with that option, on the same views."""
    from edge.rig import nestmarker
    from plugins.apriltag.families import nested_rig
    from plugins.artoolkit.family import default_rig

    rigs = {
        "aruco": nestmarker("aruco:DICT_4X4_50", "nested-aruco:DICT_4X4_50", 0),
        "apriltag": nested_rig(),
        "artoolkit": default_rig(),
    }
    out = {}
    for name in trackers:
        rig = rigs[name]
        art = printed_sheet(rig, host)
        methods = {f"{name} tracker": tracker_method(host, name, rig)}
        for key, value in compare:
            methods[f"{name} tracker, {key}={json.dumps(value)}"] = tracker_method(
                host, name, rig, **{key: value}
            )
        table = evaluate(art, methods, NEST_DISTANCES, views, seed=15)
        print_table(f"Nestmarker {name} (marker make PNG)", table)
        for m, rows in table.items():
            out[m] = {str(d): r.as_dict() for d, r in rows.items()} | {
                "upto_3m": pooled(rows, 3.0).as_dict()
            }
    return out


# -- the real Hiro photo: why its corners do not fit a square --------------------------

HIRO_DIR = HIRO_PATT.parent / "nyartoolkit_hiro"
HIRO_SIDE_M = 0.080


def _hiro_crossings(
    gray: np.ndarray, corners: np.ndarray, light_inside: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Edge crossings of a quad along 5–95 % of each edge: ``(points N×2, edge N, fraction
    along the edge N)``."""
    from edge.markers import refine, side_length_px

    img = gray.astype(np.float32)
    img = 255.0 - img if light_inside else img
    side = side_length_px(corners)
    r = min(max(side / 9.0, 1.5), 6.0)
    steps = np.arange(-r, r + 0.125, 0.25)
    frac = np.linspace(0.05, 0.95, 60)
    prof, base, nrm = refine.edge_profiles(img, corners, steps, frac)
    pos, _c = refine._edge_crossings(prof, steps, groups=4)
    pos = pos.reshape(4, -1)
    ok = np.isfinite(pos)
    pts = base + np.where(ok, pos, 0.0)[:, :, None] * nrm[:, None, :]
    e = np.nonzero(ok)
    return pts[e], e[0], frac[e[1]]


def _folded_residuals(
    x: np.ndarray,
    model: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    K: np.ndarray,
    folded: bool,
) -> np.ndarray:
    """Signed px distances of every crossing to its model edge under the pose ``x[:6]``
    (rvec, t) of a square whose part beyond the hinge line ``n·p = d`` (``n`` at angle
    ``x[6]``, ``d = x[7]`` m, in the marker plane) is folded by ``x[8]`` rad about it."""
    from scipy.spatial.transform import Rotation

    R = Rotation.from_rotvec(x[:3]).as_matrix()
    t = x[3:6]
    A, B, f, P = model
    if folded:
        n = np.array([np.cos(x[6]), np.sin(x[6]), 0.0])
        d, alpha = x[7], x[8]

        def fold(X: np.ndarray) -> np.ndarray:
            s = X @ n - d
            s = np.where(s > 0, s, 0.0)[:, None]
            return cast(
                "np.ndarray",
                X - s * n + s * (np.cos(alpha) * n + np.sin(alpha) * np.array([0, 0, 1.0])),
            )

        sa, sb = A @ n - d, B @ n - d
        u = np.where(np.abs(sb - sa) > 1e-12, -sa / np.where(sb != sa, sb - sa, 1.0), -1.0)
        cross = (u > 0) & (u < 1)
        H = A + np.clip(u, 0, 1)[:, None] * (B - A)
        first = f < u  # the crossing lies on the A side of the hinge
        A2 = np.where((cross & ~first)[:, None], H, A)
        B2 = np.where((cross & first)[:, None], H, B)
        A, B = fold(A2), fold(B2)
    Ac, Bc = A @ R.T + t, B @ R.T + t
    lin = np.cross(Ac, Bc) @ np.linalg.inv(K)
    return cast(
        "np.ndarray",
        (lin[:, 0] * P[:, 0] + lin[:, 1] * P[:, 1] + lin[:, 2]) / np.hypot(lin[:, 0], lin[:, 1]),
    )


def bench_hiro(host: PluginHost) -> dict[str, Any]:
    """The real Hiro photo under each camera model: RMS of the 4 corners' square fit and
    of every edge crossing (outer square and inner white square) for a flat and for a
    folded square (hinge line, fold angle free), and the tracker's own figures."""
    from scipy.optimize import least_squares

    from edge.markers import pose, refine
    from plugins.artoolkit.camparam import load_camera_param

    image = imread(str(HIRO_DIR / "320x240ABGR.png"), cv2.IMREAD_COLOR)
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    cam = HIRO_DIR / "camera_para4.dat"
    rig = Rig(
        "hiro",
        (
            RigElement(
                "hiro",
                "artoolkit",
                "hiro",
                HIRO_SIDE_M,
                params={"pattern": str(HIRO_DIR / "patt.hiro")},
            ),
        ),
    )
    scaled = load_camera_param(cam, (320, 240))
    crop = load_camera_param(cam, crop=(320, 240))
    models = {
        "640x480 file scaled to 320x240 (arParamChangeSize)": scaled,
        "centre 320x240 crop of the 640x480 frame": crop,
        "centre crop, distortion ignored": Intrinsics(crop.K, np.zeros(5), crop.size),
    }
    tr = host.create("tracker", "artoolkit", PluginContext(host=host, rig=rig), {})
    corners = tr.detect(image, scaled)[0].corners
    # the inner white square (pattern ratio 0.5), from the outer quad, refined light-inside
    H = cv2.getPerspectiveTransform(
        np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32), corners.astype(np.float32)
    )
    inner0 = cv2.perspectiveTransform(
        np.array([[[0.25, 0.25], [0.75, 0.25], [0.75, 0.75], [0.25, 0.75]]], np.float32), H
    )[0].astype(np.float64)
    inner, _ = refine.refine_lines(gray, inner0, light_inside=True)
    po, eo, fo = _hiro_crossings(gray, corners, False)
    pi, ei, fi = _hiro_crossings(gray, inner, True)
    h = HIRO_SIDE_M / 2
    sq = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]])
    A = np.vstack([sq[eo], 0.5 * sq[ei]])
    B = np.vstack([sq[(eo + 1) % 4], 0.5 * sq[(ei + 1) % 4]])
    frac = np.concatenate([fo, fi])
    out = {}
    print("\n== the real Hiro photo (nyartoolkit_hiro/320x240ABGR, 80 mm marker)")
    print(
        f"{'camera model':52s} {'corners':>8s} {'edges flat':>10s} {'edges folded':>12s} "
        f"{'fold':>6s} {'distance':>9s}  tracker: rig RMS, reliability"
    )
    for name, intr in models.items():
        P = cv2.undistortPoints(
            np.vstack([po, pi]).reshape(-1, 1, 2), intr.K, intr.dist, P=intr.K
        ).reshape(-1, 2)
        model = (A, B, frac, P)
        sqp = pose.solve_square(corners, HIRO_SIDE_M, intr)
        x0 = np.concatenate([cv2.Rodrigues(sqp.R)[0].ravel(), sqp.t])
        flat = least_squares(_folded_residuals, x0, args=(model, intr.K, False))
        best = None
        for phi in np.radians(np.arange(0.0, 180.0, 15.0)):
            for alpha in np.radians((-15.0, 15.0)):
                fit = least_squares(
                    _folded_residuals,
                    np.concatenate([flat.x, [phi, 0.0, alpha]]),
                    args=(model, intr.K, True),
                )
                if best is None or fit.cost < best.cost:
                    best = fit
        assert best is not None  # 24 starts were tried
        tk = tr.track(Frame(image, 0, intr, "hiro", 0))
        rp = tk.rig_pose
        row = {
            "corners_rms_px": sqp.reprojection_error,
            "edges_flat_rms_px": float(np.sqrt(np.mean(flat.fun**2))),
            "edges_folded_rms_px": float(np.sqrt(np.mean(best.fun**2))),
            "fold_deg": float(np.degrees(abs(best.x[8]))),
            "distance_mm": float(1000 * np.linalg.norm(flat.x[3:6])),
            "tracker_rms_px": rp.reprojection_error if rp else None,
            "tracker_reliability": rp.reliability if rp else None,
            "edge_crossings": len(P),
        }
        out[name] = row
        print(
            f"{name:52s} {row['corners_rms_px']:8.2f} {row['edges_flat_rms_px']:10.3f} "
            f"{row['edges_folded_rms_px']:12.3f} {row['fold_deg']:5.1f}° "
            f"{row['distance_mm']:7.1f}mm  {row['tracker_rms_px']:.2f} px, "
            f"{row['tracker_reliability']:.2f}"
        )
    return out


def _cell(r: dict[str, Any]) -> str:
    """One markdown cell of a row dict (``Row.as_dict``): position median / p95 (% of the
    distance), rotation median (°), misses and > 10° errors when there are any."""
    if "pos_median_pct" not in r:
        return f"— m{r['misses']}"
    out = f"{r['pos_median_pct']:.3f} / {r['pos_p95_pct']:.2f}, {r['rot_median_deg']:.3f}°"
    if r["misses"]:
        out += f" **m{r['misses']}**"
    if r["wrong_over_10deg"]:
        out += f" w{r['wrong_over_10deg']}"
    return out


def _pooled_cell(r: dict[str, Any]) -> str:
    return (
        f"{r['pos_median_pct']:.3f} / {r['pos_p95_pct']:.2f} %, "
        f"{r['rot_median_deg']:.3f} / {r['rot_p95_deg']:.2f}°, "
        f"m{r['misses']} w{r['wrong_over_10deg']} of {r['views']}"
    )


def markdown(result: dict[str, Any]) -> str:
    """The tables of docs/trackers.md from a ``--json`` result: per method and distance
    ``position median / p95 % of distance, rotation median °`` (mN misses, wN rotation
    errors over 10°), and the pooled figures."""
    lines: list[str] = []
    for part, pooled_key in (("single", "all"), ("nest", "upto_3m")):
        if part not in result:
            continue
        groups = result[part].items() if part == "single" else [("Nestmarker", result[part])]
        for title, methods in groups:
            dists = [k for k in next(iter(methods.values())) if k not in ("all", "upto_3m")]
            label = "all distances" if pooled_key == "all" else "pooled ≤ 3 m"
            lines += [
                "",
                f"**{title}**" if part == "single" else "**Nestmarker (printed sheet)**",
                "",
                f"| method | {' | '.join(f'{float(d):g} m' for d in dists)} | {label} |",
                "| --- " * (len(dists) + 2) + "|",
            ]
            for name, rows in methods.items():
                cells = [_cell(rows[d]) for d in dists]
                lines.append(f"| {name} | {' | '.join(cells)} | {_pooled_cell(rows[pooled_key])} |")
    if "hiro" in result:
        lines += [
            "",
            "| camera model | 4 corners RMS px | edges, flat square RMS px | edges, folded "
            "RMS px (fold) | tracker: rig RMS px, reliability |",
            "| --- | --- | --- | --- | --- |",
        ]
        for name, r in result["hiro"].items():
            lines.append(
                f"| {name} | {r['corners_rms_px']:.2f} | {r['edges_flat_rms_px']:.3f} | "
                f"{r['edges_folded_rms_px']:.3f} ({r['fold_deg']:.1f}°) | "
                f"{r['tracker_rms_px']:.2f}, {r['tracker_reliability']:.2f} |"
            )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--only", choices=["single", "nest", "hiro"], action="append")
    p.add_argument("--quick", action="store_true", help="6 views per distance (smoke run)")
    p.add_argument(
        "--no-raw", action="store_true", help="single: the trackers only (an A/B of them)"
    )
    p.add_argument("--views", type=int, default=24, help="views per distance")
    p.add_argument("--json", metavar="FILE", help="write all figures as JSON")
    p.add_argument(
        "--tracker",
        action="append",
        choices=["aruco", "apriltag", "artoolkit"],
        help="nest: only these trackers (default all three)",
    )
    p.add_argument(
        "--compare",
        action="append",
        default=[],
        metavar="KEY=JSON",
        help="nest: also run each tracker with this option (same views)",
    )
    p.add_argument(
        "--markdown",
        metavar="JSON",
        help="print the docs/trackers.md tables of a --json result (no run)",
    )
    args = p.parse_args(argv)
    if args.markdown:
        print(markdown(json.loads(Path(args.markdown).read_text())), end="")
        return 0
    compare = [(k, json.loads(v)) for k, v in (c.split("=", 1) for c in args.compare)]
    views = 6 if args.quick else args.views
    host = PluginHost()
    parts = args.only or ["single", "nest", "hiro"]
    result: dict[str, Any] = {"views_per_distance": views}
    if "single" in parts:
        result["single"] = bench_single(host, views, raw=not args.no_raw)
    if "nest" in parts:
        trackers = args.tracker or ["aruco", "apriltag", "artoolkit"]
        result["nest"] = bench_nest(host, views, trackers, compare)
    if "hiro" in parts:
        result["hiro"] = bench_hiro(host)
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
