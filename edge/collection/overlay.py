"""The AR overlay of a collection session, drawn with OpenCV on a BGR copy of the frame.

* **Virtual box** on each tracked rig element: the element's square extruded along its
  face normal by its own edge length, projected with the camera's K and distortion.
  Colour tells the element, as in the paper's Figure 4c: blue = small, red = big (also
  for extra elements named ``…-small`` / ``…-big``), other elements green.
* **Object box** (cyan): the object's box from the object calibration (``object_box_m``,
  ball frame), projected with the tracked pose — the paper's AR check that the object is
  where the labels say — with the object's centre as a cross (green inside the object
  gate's central box, drawn thin grey, red outside it).
* **Ball inset** (top-right corner): the current shell's ball turned to the current view —
  a wireframe sphere rotated by ``R_cam←ball`` and drawn orthographically (image x right,
  y down, so the inset shows the ball as the camera sees it; the current viewpoint sits
  at the centre, facing the viewer). Kept viewpoints are red points, uncovered targets
  grey points, the current viewpoint a green ring, the hint target yellow with an arrow.
  Far-side points are drawn dimmer.
* **Hint arrow** on the frame: the direction (in the image plane) in which to move the
  camera to reach the hint position.
* **Status lines** (bottom-left): shell, coverage per shell, kept/rejected with the main
  reason, the last decision and any warnings.

Cost is kept small (vectorised point drawing, one ``polylines`` call per colour) since
the overlay is drawn for every frame a sink takes.
"""

from __future__ import annotations

import math
from typing import Any, cast

import cv2
import numpy as np

from edge.collection.balls import Ball, RegionSpec, VirtualBalls
from edge.host.session_info import FrameResult
from edge.rig import Rig
from edge.types import Frame, Intrinsics

BLUE = (255, 80, 0)
RED = (0, 0, 255)
GREEN = (0, 200, 0)
ORANGE = (0, 140, 255)
YELLOW = (0, 220, 255)
WHITE = (255, 255, 255)
GREY = (150, 150, 150)
DARK = (40, 40, 40)
ELEMENT_COLOURS = {"small": BLUE, "big": RED}


CYAN = (230, 210, 0)


def element_colour(name: str) -> tuple[int, int, int]:
    """BGR colour of a rig element's virtual box (paper: blue small, red big; an extra
    element named ``…-small`` / ``…-big`` like its kind)."""
    return ELEMENT_COLOURS.get(name, ELEMENT_COLOURS.get(name.rsplit("-", 1)[-1], GREEN))


def box_corners(box: np.ndarray) -> np.ndarray:
    """The 8 corners of an axis-aligned box ``[[x0, y0, z0], [x1, y1, z1]]`` in the order of
    :data:`BOX_EDGES` (bottom face z0 then top face z1, each counter-clockwise)."""
    (x0, y0, z0), (x1, y1, z1) = np.asarray(box, dtype=np.float64).reshape(2, 3)
    base = [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]
    return np.array([[x, y, z0] for x, y in base] + [[x, y, z1] for x, y in base])


def box_points_mcs(corners_mcs: np.ndarray, normal: np.ndarray, height_m: float) -> np.ndarray:
    """The 8 corners (MCS, metres) of a box standing on a square: base TL, TR, BR, BL, then
    the top in the same order, ``height_m`` along ``normal``."""
    base = np.asarray(corners_mcs, dtype=np.float64).reshape(4, 3)
    top = base + height_m * np.asarray(normal, dtype=np.float64).reshape(3)
    return np.vstack([base, top])


BOX_EDGES = ((0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4),
             (0, 4), (1, 5), (2, 6), (3, 7))  # fmt: skip


def project_points(
    points_mcs: np.ndarray, R: np.ndarray, t: np.ndarray, intrinsics: Intrinsics
) -> np.ndarray:
    """Project MCS points (N×3, metres) with ``T_cam←MCS`` to pixels (N×2)."""
    rvec, _ = cv2.Rodrigues(np.asarray(R, dtype=np.float64))
    px, _ = cv2.projectPoints(
        np.asarray(points_mcs, dtype=np.float64).reshape(-1, 1, 3),
        rvec,
        np.asarray(t, dtype=np.float64).reshape(3, 1),
        intrinsics.K,
        intrinsics.dist,
    )
    return px.reshape(-1, 2)


def _wireframe(n_lat: int = 5, n_lon: int = 8, samples: int = 48) -> np.ndarray:
    """Circles of latitude and longitude on the unit sphere (C×samples×3)."""
    t = np.linspace(0.0, 2.0 * math.pi, samples, endpoint=False)
    circles = []
    for k in range(1, n_lat + 1):
        lat = -math.pi / 2 + k * math.pi / (n_lat + 1)
        z = math.sin(lat)
        r = math.cos(lat)
        circles.append(np.stack([r * np.cos(t), r * np.sin(t), np.full_like(t, z)], axis=1))
    for k in range(n_lon):
        lon = k * math.pi / n_lon
        c, s = math.cos(lon), math.sin(lon)
        circles.append(np.stack([np.cos(t) * c, np.cos(t) * s, np.sin(t)], axis=1))
    return np.asarray(circles)


_WIREFRAME = _wireframe()


def region_boundary(region: RegionSpec, n: int = 180) -> np.ndarray:
    """``n`` unit directions (n×3, ball frame) on the edge of the reachable region: the
    circle at the cone's half angle (90° for ``upper``) around its axis."""
    a = np.asarray(region.axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    u = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(a, u)
    half = math.radians(90.0 if region.kind == "upper" else region.half_angle_deg)
    phi = np.linspace(0.0, 2.0 * math.pi, n + 1)[:, None]
    return cast(
        "np.ndarray", math.cos(half) * a + math.sin(half) * (np.cos(phi) * u + np.sin(phi) * v)
    )


def _runs(mask: np.ndarray) -> list[np.ndarray]:
    """Index arrays of the consecutive True stretches of ``mask`` (at least 2 long)."""
    idx = np.flatnonzero(mask)
    if len(idx) == 0:
        return []
    parts = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
    return [p for p in parts if len(p) >= 2]


def _put_points(img: np.ndarray, uv: np.ndarray, colour: tuple[int, int, int], r: int) -> None:
    """Stamp (2r+1)² squares at pixel positions (vectorised: one mask, one dilation)."""
    if len(uv) == 0:
        return
    h, w = img.shape[:2]
    u = np.rint(uv[:, 0]).astype(np.intp)
    v = np.rint(uv[:, 1]).astype(np.intp)
    ok = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    if r <= 0:
        img[v[ok], u[ok]] = colour
        return
    mask = np.zeros((h, w), np.uint8)
    mask[v[ok], u[ok]] = 255
    grown = cv2.dilate(mask, np.ones((2 * r + 1, 2 * r + 1), np.uint8))
    img[grown > 0] = colour


def draw_sphere(
    roi: np.ndarray,
    ball: Ball,
    R_view_ball: np.ndarray,
    viewpoint: np.ndarray | None = None,
    hint_direction: np.ndarray | None = None,
    label: str = "",
    point_radius: int = 1,
    region: RegionSpec | None = None,
) -> None:
    """Draw ``ball`` into the square image ``roi`` as seen through ``R_view_ball``
    (rotation ball frame → view frame: x right, y down, z away from the viewer;
    orthographic). Wireframe, uncovered targets grey, kept viewpoints red (far side
    dimmer), optional current viewpoint (green ring) and hint target (yellow, arrow),
    and with ``region`` the edge of the reachable region (:func:`region_boundary`) as a
    yellow line (dimmer on the far side)."""
    size = roi.shape[0]
    c = size / 2.0
    r = size * 0.42
    R = np.asarray(R_view_ball, dtype=np.float64)

    def to_px(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q = p @ R.T
        return np.stack([c + r * q[..., 0], c + r * q[..., 1]], axis=-1), q[..., 2]

    cv2.circle(roi, (int(c * 16), int(c * 16)), int(r * 16), GREY, 1, cv2.LINE_AA, shift=4)
    uv, z = to_px(_WIREFRAME)
    pix = np.rint(uv * 16).astype(np.int32)  # C×n×2, 4 fractional bits
    segs = np.stack([pix, np.roll(pix, -1, axis=1)], axis=2).reshape(-1, 2, 2)
    front = ((z < 0) & (np.roll(z, -1, axis=1) < 0)).reshape(-1)
    cv2.polylines(roi, list(segs[~front]), False, (70, 70, 70), 1, cv2.LINE_AA, shift=4)
    cv2.polylines(roi, list(segs[front]), False, (130, 130, 130), 1, cv2.LINE_AA, shift=4)
    unc = ball.uncovered()
    if len(unc):
        uv_t, z_t = to_px(unc)
        _put_points(roi, uv_t[z_t >= 0], (90, 90, 90), 0)
        _put_points(roi, uv_t[z_t < 0], (190, 190, 190), 0)
    if region is not None and region.kind != "full":
        uv_b, z_b = to_px(region_boundary(region))
        pix_b = np.rint(uv_b * 16).astype(np.int32)
        for near, colour in ((False, (0, 110, 128)), (True, YELLOW)):
            seg = (z_b < 0) if near else (z_b >= 0)
            for run in _runs(seg):
                cv2.polylines(roi, [pix_b[run]], False, colour, 2, cv2.LINE_AA, shift=4)
    kept = ball.kept()
    if len(kept):
        uv_k, z_k = to_px(kept)
        _put_points(roi, uv_k[z_k >= 0], (0, 0, 140), point_radius)
        _put_points(roi, uv_k[z_k < 0], RED, point_radius)
    if viewpoint is not None:
        (pu, pv), _ = to_px(np.asarray(viewpoint))
        cv2.circle(roi, (int(pu * 16), int(pv * 16)), 6 * 16, GREEN, 2, cv2.LINE_AA, shift=4)
        if hint_direction is not None:
            (hu, hv), _ = to_px(np.asarray(hint_direction))
            cv2.circle(roi, (int(hu * 16), int(hv * 16)), 5 * 16, YELLOW, 2, cv2.LINE_AA, shift=4)
            if math.hypot(hu - pu, hv - pv) > 8:
                cv2.arrowedLine(roi, (int(pu), int(pv)), (int(hu), int(hv)), YELLOW, 2,
                                cv2.LINE_AA, tipLength=0.25)  # fmt: skip
    if label:
        cv2.putText(roi, label, (6, size - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45, WHITE, 1,
                    cv2.LINE_AA)  # fmt: skip


class OverlayRenderer:
    """Draws the AR overlay. ``inset_px`` is the side of the ball inset (pixels)."""

    def __init__(self, inset_px: int = 220) -> None:
        self.inset_px = int(inset_px)

    # -- parts ---------------------------------------------------------------------------

    def draw_boxes(
        self,
        img: np.ndarray,
        rig: Rig,
        R: np.ndarray,
        t: np.ndarray,
        elements: tuple[str, ...],
        intrinsics: Intrinsics,
        colour: tuple[int, int, int] | None = None,
    ) -> list[tuple[str, np.ndarray]]:
        """Draw the virtual box of each named element (in ``colour``, default the
        element's own, :func:`element_colour`); returns the projected corners."""
        drawn = []
        for name in elements:
            try:
                e = rig.element(name)
            except KeyError:
                continue
            normal = np.asarray(e.R)[:, 2]
            pts = box_points_mcs(e.corners_mcs(), normal, e.size_m)
            depth = (np.asarray(R) @ pts.T).T + np.asarray(t).reshape(3)
            if np.any(depth[:, 2] <= 1e-3):
                continue  # behind the camera: nothing sensible to draw
            px = project_points(pts, R, t, intrinsics)
            segs = [np.array([px[a], px[b]]) for a, b in BOX_EDGES]
            cv2.polylines(
                img,
                [np.rint(s * 16).astype(np.int32) for s in segs],
                False,
                colour or element_colour(name),
                2,
                cv2.LINE_AA,
                shift=4,
            )
            drawn.append((name, px))
        return drawn

    def draw_ball(
        self,
        img: np.ndarray,
        balls: VirtualBalls,
        shell: int,
        R_cam_ball: np.ndarray,
        viewpoint: np.ndarray | None,
        hint_direction: np.ndarray | None,
    ) -> tuple[int, int, int]:
        """The inset with the current shell's ball; returns its (x0, y0, size) in ``img``."""
        h, w = img.shape[:2]
        size = min(self.inset_px, h // 2, w // 2)
        margin = 8
        x0, y0 = w - size - margin, margin
        roi = img[y0 : y0 + size, x0 : x0 + size]
        cv2.addWeighted(roi, 0.35, np.full_like(roi, 20), 0.65, 0.0, dst=roi)
        ball = balls.balls[shell]
        draw_sphere(
            roi, ball, R_cam_ball, viewpoint, hint_direction,
            label=f"ball {ball.radius_m:g} m  {ball.coverage:.0%}",
        )  # fmt: skip
        cv2.rectangle(roi, (0, 0), (size - 1, size - 1), GREY, 1)
        return x0, y0, size

    def draw_hint_arrow(self, img: np.ndarray, move_cam: np.ndarray, angle_rad: float) -> None:
        """An arrow from the image centre along the image-plane part of ``move_cam`` (the
        camera displacement towards the hint, camera frame)."""
        h, w = img.shape[:2]
        d = np.asarray(move_cam[:2], dtype=np.float64)
        n = float(np.linalg.norm(d))
        if n < 1e-9:
            return
        d /= n
        length = 0.12 * min(w, h)
        start = np.array([w / 2.0, h / 2.0])
        end = start + length * d
        cv2.arrowedLine(
            img,
            tuple(int(x) for x in start),
            tuple(int(x) for x in end),
            YELLOW,
            3,
            cv2.LINE_AA,
            tipLength=0.3,
        )
        cv2.putText(
            img,
            f"{math.degrees(angle_rad):.0f} deg",
            (int(end[0]) + 6, int(end[1])),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.5,
            YELLOW,
            1,
            cv2.LINE_AA,
        )

    def draw_object(
        self,
        img: np.ndarray,
        box: np.ndarray | None,
        centre: np.ndarray,
        R: np.ndarray,
        t: np.ndarray,
        intrinsics: Intrinsics,
        view_box: float,
    ) -> bool | None:
        """The object's box and centre (ball frame, metres) with ``T_cam←ball`` = ``R, t``,
        and the object gate's central box (``view_box`` share of the image; 0 = none).
        Returns whether the centre lies in that box (None when it is behind the camera).
        Box edges with an end behind the camera are left out."""
        h, w = img.shape[:2]
        if view_box > 0:
            x0, y0 = round((w - 1) / 2 - view_box * w / 2), round((h - 1) / 2 - view_box * h / 2)
            x1, y1 = round((w - 1) / 2 + view_box * w / 2), round((h - 1) / 2 + view_box * h / 2)
            cv2.rectangle(img, (x0, y0), (x1, y1), GREY, 1, cv2.LINE_AA)
        R = np.asarray(R, dtype=np.float64)
        t = np.asarray(t, dtype=np.float64).reshape(3)
        if box is not None:
            pts = box_corners(box)
            front = (pts @ R.T + t)[:, 2] > 1e-3
            px = project_points(pts, R, t, intrinsics)
            segs = [np.array([px[a], px[b]]) for a, b in BOX_EDGES if front[a] and front[b]]
            if segs:
                cv2.polylines(img, [np.rint(s * 16).astype(np.int32) for s in segs], False,
                              CYAN, 2, cv2.LINE_AA, shift=4)  # fmt: skip
        c = np.asarray(centre, dtype=np.float64).reshape(3)
        if (R @ c + t)[2] <= 1e-3:
            return None
        ((u, v),) = project_points(c.reshape(1, 3), R, t, intrinsics)
        inside = view_box <= 0 or (
            abs(u - (w - 1) / 2) <= view_box * w / 2 and abs(v - (h - 1) / 2) <= view_box * h / 2
        )
        if abs(u) < 4 * w and abs(v) < 4 * h:
            cv2.drawMarker(img, (round(u), round(v)), GREEN if inside else RED,
                           cv2.MARKER_CROSS, 22, 2, cv2.LINE_AA)  # fmt: skip
        return bool(inside)

    @staticmethod
    def draw_status(img: np.ndarray, lines: list[str]) -> None:
        """Status lines on a dark band at the bottom-left."""
        if not lines:
            return
        h, w = img.shape[:2]
        scale, thick, step = 0.5, 1, 20
        width = max(cv2.getTextSize(s, cv2.FONT_HERSHEY_SIMPLEX, scale, thick)[0][0] for s in lines)
        top = h - step * len(lines) - 8
        band = img[max(0, top) : h, 0 : min(w, width + 12)]
        cv2.addWeighted(band, 0.4, np.zeros_like(band), 0.6, 0.0, dst=band)
        for i, s in enumerate(lines):
            cv2.putText(
                img,
                s,
                (6, top + step * (i + 1)),
                cv2.FONT_HERSHEY_SIMPLEX,
                scale,
                WHITE,
                thick,
                cv2.LINE_AA,
            )

    # -- everything --------------------------------------------------------------------

    def draw(
        self,
        frame: Frame,
        result: FrameResult,
        rig: Rig | None,
        balls: VirtualBalls,
        shell: int | None,
        candidate: Any = None,
        calibration: Any = None,
        status: list[str] | None = None,
        hint: Any = None,
        object_box: np.ndarray | None = None,
        object_centre: np.ndarray | None = None,
        object_view_box: float = 0.0,
    ) -> np.ndarray:
        """The overlay for one frame as a new BGR image. ``hint`` is the navigation hint in
        the ball frame (default: ``result.hint``, which is in the MCS — the same without an
        object calibration); ``object_box`` / ``object_centre`` the object's box and centre
        in the ball frame (metres), ``object_view_box`` the object gate's central share."""
        img = frame.image
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img.copy()
        rp = result.tracking.rig_pose
        intr = frame.intrinsics
        if rp is not None and intr is not None and object_centre is not None:
            R_cb, t_cb = np.asarray(rp.R), np.asarray(rp.t).reshape(3)
            if calibration is not None:  # T_cam←object = T_cam←MCS · T_MCS←object
                t_cb = R_cb @ calibration.t_mcs_object + t_cb
                R_cb = R_cb @ calibration.R_mcs_object
            self.draw_object(img, object_box, object_centre, R_cb, t_cb, intr, object_view_box)
        if rp is not None and intr is not None and rig is not None:
            self.draw_boxes(img, rig, rp.R, rp.t, tuple(rp.elements), intr)
        if rp is None:
            for obs in result.tracking.observations:
                pts = np.rint(np.asarray(obs.corners, float) * 16).astype(np.int32)
                cv2.polylines(
                    img, [pts], True, element_colour(obs.element), 1, cv2.LINE_AA, shift=4
                )
        if shell is not None:
            R_cam_ball = np.asarray(rp.R) if rp is not None else np.eye(3)
            if rp is not None and calibration is not None:
                R_cam_ball = R_cam_ball @ calibration.R_mcs_object
            viewpoint = getattr(candidate, "viewpoint", None) if rp is not None else None
            hint = hint if hint is not None else result.hint
            self.draw_ball(
                img, balls, shell, R_cam_ball, viewpoint, None if hint is None else hint.direction
            )
            pose = getattr(candidate, "pose", None)
            if hint is not None and pose is not None and rp is not None:
                move_ball = np.asarray(hint.position_m) - pose.position
                self.draw_hint_arrow(img, R_cam_ball @ move_ball, hint.angle_rad)
        self.draw_status(img, status or [])
        return img
