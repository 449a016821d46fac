"""Tracker-neutral step from raw detections to a :class:`edge.types.Tracking`.

Every tracker plugin detects squares its own way and hands a list of
:class:`Detection` (family, id, corners in px — TL, TR, BR, BL upright — and extras) to
:class:`RigTracker.update`, which

1. matches detections to rig elements (``rig.find(family, id)``), skipping a quad that an
   occluder bounds on one side (:attr:`Detection.occluded`);
2. solves every element alone with :func:`edge.markers.pose.solve_square` (both IPPE solutions);
3. solves the rig jointly, ``T_cam←MCS``, with :func:`edge.markers.pose.solve_rig` over the
   corners of every visible element of known pose, started from each element's two
   solutions mapped through ``T_element←MCS`` and from the previous frame's rig pose; the
   lowest reprojection error wins unless the choice is ambiguous, then the candidate
   nearest the previous rig rotation wins (temporal flip handling);
4. drops an element that disagrees with the joint pose (reprojection error above
   ``outlier_px`` and 3× the others'; or, when the joint error itself is above
   ``outlier_px``, the element with the largest error per pixel of side) and solves again;
5. refines that joint pose on the elements' edge crossings when the tracker measured them
   (``Detection.edges``: outer edges and interior cell boundaries,
   :func:`edge.markers.pose.refine_on_edges`), the common erosion solved with it;
6. scales the rig pose's reliability by how clearly the image backs its flip branch
   against the best competing candidate (:meth:`RigTracker._flip_margin`): a pose the
   previous frame's rotation held against a better-fitting rival is reported, but it is
   no label (reliability ≤ 0.2);
7. reports each element's own pose with the IPPE solution that agrees with the rig.

Without a rig (or for a marker the rig does not list) each detection is posed alone with
``default_size_m``. Frames and units as in :mod:`edge.types`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from edge import geometry
from edge.markers import pose, refine
from edge.markers.cells import EdgeSet
from edge.rig import Rig, RigElement
from edge.types import Intrinsics, MarkerObservation, RigPose, Tracking

# Hysteresis only holds a rotation that is still this close (deg) to the previous frame's:
# a camera that really turned that far is not held back.
FLIP_HOLD_MAX_DEG = 15.0
# A quad edge with less than this share of the contrast (light plateau over ink) of the
# quad's best edge is not the marker's own: a marker half hidden behind a part of the
# object is still detected, bounded there by the occluder's edge (measured on the kept
# images of four collections: 0.37–0.43 where the pump's volute hides a marker, 0.65 and
# more for every whole marker of at least the side below; docs/trackers.md) ...
EDGE_SUPPORT_MIN = 0.5
# ... on quads at least this wide (px): the profiles across a smaller one's edges end
# within the blur (2 px outside), and a nested inner marker's 5 mm gap, foreshortened,
# never shows its light level there (whole 13–20 px inner markers measured 0.50–0.58).
EDGE_SUPPORT_MIN_SIDE_PX = 24.0
# The edge refinement may turn a corner solution by at most this (deg): a 20-px quad's
# corners leave its tilt a few degrees off, its flip is twice the tilt away.
EDGE_POLISH_MAX_DEG = 10.0
# An element whose corners miss the joint pose by more than this many times their own
# noise (RMS per point over √2·σ, σ = pose.flip_noise_px of its side: about 1 for corners
# as noisy as the model says) while the rest fit within half of that is dropped from the
# joint solve, and the drop is logged.
ELEMENT_OUTLIER_SIGMAS = 6.0

log = logging.getLogger(__name__)


@dataclass
class Detection:
    """One square found by a detector: ``corners`` 4×2 px, TL, TR, BR, BL in the marker's
    upright reading; ``family`` as in rig files (``"aruco:DICT_4X4_50"``); ``extra`` holds
    detector-specific data (bit errors, decision margin, …); ``edges`` the element's edge
    crossings (:func:`edge.markers.cells.element_edges`, in quad units) when the tracker
    measured them: the joint solve is then refined on them; ``edge_contrast`` the contrast
    (grey levels) across each of the quad's 4 edges when the corner refinement measured it
    (:attr:`edge.markers.refine.QuadEdges.contrast`)."""

    family: str
    marker_id: int | str
    corners: np.ndarray
    extra: dict[str, Any] = field(default_factory=dict)
    edges: EdgeSet | None = None
    edge_contrast: tuple[float, float, float, float] | None = None

    @property
    def occluded(self) -> bool:
        """True when one edge of a quad at least :data:`EDGE_SUPPORT_MIN_SIDE_PX` wide has
        less than :data:`EDGE_SUPPORT_MIN` of the contrast of its best edge: that edge is
        not the marker's (ink against paper) but an occluder's against the ink, and the
        quad's corners there are wrong."""
        c = self.edge_contrast
        return (
            c is not None
            and min(c) < EDGE_SUPPORT_MIN * max(c)
            and pose.side_length_px(self.corners) >= EDGE_SUPPORT_MIN_SIDE_PX
        )


@dataclass
class _Solved:
    """A detection matched to its rig element, with its square pose."""

    det: Detection
    element: RigElement
    square: pose.SquarePose


@dataclass
class _Loose:
    """A detection of no rig element (reported, not used for the rig pose)."""

    det: Detection
    element: None
    square: pose.SquarePose


def _corner_noise(known: list[_Solved]) -> np.ndarray:
    """Each corner's noise (px RMS per axis), element by element as
    :func:`_correspondences`: the trackers' corner-noise model
    (:func:`edge.markers.pose.flip_noise_px` of the element's mean side)."""
    return np.repeat([pose.flip_noise_px(s.square.side_px) for s in known], 4)


def _correspondences(known: list[_Solved]) -> tuple[np.ndarray, np.ndarray]:
    """Every element's corners, element by element: ``(N×3 in the MCS, metres; N×2 px)``."""
    obj = np.vstack([s.element.corners_mcs() for s in known])
    img = np.vstack([np.asarray(s.det.corners, dtype=np.float64).reshape(4, 2) for s in known])
    return obj, img


def _to_mcs(R_ce: np.ndarray, t_ce: np.ndarray, el: RigElement) -> tuple[np.ndarray, np.ndarray]:
    """``T_cam←MCS = T_cam←element · T_element←MCS``."""
    R_em, t_em = geometry.invert(el.R, el.t)
    return geometry.compose(R_ce, t_ce, R_em, t_em)


# The erosion correction is applied only if it lowers the joint RMS error to this fraction.
_EROSION_GAIN = 2.0 / 3.0
# ... and it is only tried (one LM solve) if the linear prediction is below GAIN × this.
_EROSION_PREDICT_MARGIN = 1.15


def _erosion_vertex(
    obj: np.ndarray,
    q0: np.ndarray,
    dq: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    intr: Intrinsics,
    max_px: float,
) -> tuple[float, float]:
    """``(δ, rms)``: the common edge offset ``δ`` (px, clipped to ±``max_px``) that
    minimises the RMS error (px) of a pose refitted to the corners ``q0 + δ·dq`` (N×2 px;
    ``obj`` N×3 m), and that predicted RMS, both to first order about the pose ``(R, t)``.

    With ``J`` the 2N×6 Jacobian of the projection at ``(R, t)`` and ``P`` the projector
    onto the complement of its columns, the refitted residual is ``P(r0 − δ·dq)`` (``r0``
    the residual at ``(R, t)``): a parabola in ``δ``, minimised in closed form."""
    rvec, _ = cv2.Rodrigues(np.asarray(R, dtype=np.float64))
    proj, jac = cv2.projectPoints(obj, rvec, np.asarray(t, dtype=np.float64), intr.K, intr.dist)
    Q, _ = np.linalg.qr(jac[:, :6])
    r0 = (proj.reshape(-1, 2) - q0).ravel()
    b = dq.ravel()
    a = r0 - Q @ (Q.T @ r0)
    b = b - Q @ (Q.T @ b)
    bb = float(b @ b)
    delta = float(np.clip(float(a @ b) / bb, -max_px, max_px)) if bb > 1e-12 else 0.0
    res = a - delta * b
    return delta, float(np.sqrt(float(res @ res) / len(obj)))


class RigTracker:
    """Stateful (one per camera stream): keeps the previous rig rotation for flips.

    ``tracker`` names the producing plugin in the output; ``default_size_m`` is the side
    (metres) used for markers that no rig element describes; ``history_timeout_s`` is how
    long (by frame timestamps) the previous pose is trusted for flip decisions;
    ``outlier_px`` the reprojection error (px) above which an element is dropped from the
    joint solve when others agree. A rig rotation that would flip away from the previous
    frame's (the other IPPE branch fitting better, error ratio between ``flip_keep_ratio``
    and the ambiguity threshold) is only accepted after winning ``flip_confirm_frames``
    frames in a row. ``erosion_max_px`` > 0 (px) lets the joint solve undo a common inward
    shift of every element's edges (:meth:`_erosion_corrected`; off by default: the aruco
    tracker turns it on for its nested pair, where it was measured).
    """

    def __init__(
        self,
        rig: Rig | None,
        tracker: str,
        default_size_m: float = 0.05,
        history_timeout_s: float = 0.5,
        outlier_px: float = 1.0,
        flip_confirm_frames: int = 3,
        flip_keep_ratio: float = 0.1,
        erosion_max_px: float = 0.0,
    ) -> None:
        self.rig = rig
        self.tracker = tracker
        self.default_size_m = default_size_m
        self.history_timeout_s = history_timeout_s
        self.outlier_px = outlier_px
        self.erosion_max_px = erosion_max_px
        self._prev: tuple[np.ndarray, np.ndarray] | None = None
        self._prev_t_ns: int | None = None
        self._prev_el: dict[str, np.ndarray] = {}
        self.flip_confirm_frames = flip_confirm_frames
        self.flip_keep_ratio = flip_keep_ratio
        self._switch_votes = 0
        self.flips_resolved_by_history = 0
        # elements dropped from the joint solve for disagreeing beyond their noise: count
        # per element name, and the ones dropped in the last frame (a drop is logged when
        # it starts)
        self.elements_dropped: dict[str, int] = {}
        self._dropped_last: set[str] = set()

    def reset(self) -> None:
        """Forget the temporal state (new sequence)."""
        self._prev = None
        self._prev_t_ns = None
        self._prev_el.clear()
        self._switch_votes = 0

    # ------------------------------------------------------------------------------

    def _history(self, t_ns: int | None) -> tuple[np.ndarray, np.ndarray] | None:
        if self._prev is None:
            return None
        stale = (
            t_ns is not None
            and self._prev_t_ns is not None
            and abs(t_ns - self._prev_t_ns) > self.history_timeout_s * 1e9
        )
        if stale:
            self.reset()
            return None
        return self._prev

    def update(
        self, detections: list[Detection], intrinsics: Intrinsics, t_ns: int | None = None
    ) -> Tracking:
        """Turn one frame's detections into observations and the joint rig pose."""
        prev = self._history(t_ns)
        solved: dict[str, _Solved] = {}
        loose: list[_Loose] = []
        for det in detections:
            if det.occluded:  # a wrong quad: no observation of its marker
                continue
            el = self.rig.find(det.family, det.marker_id) if self.rig is not None else None
            size = el.size_m if el is not None else self.default_size_m
            prev_R = None
            if el is not None:
                if prev is not None and el.known:
                    prev_R = prev[0] @ el.R
                else:
                    prev_R = self._prev_el.get(el.name)
            try:
                sq = pose.solve_square(det.corners, size, intrinsics, previous_R=prev_R)
            except Exception:  # degenerate quad: not a usable observation
                continue
            if el is None:
                loose.append(_Loose(det, None, sq))
            elif el.name not in solved or sq.reliability > solved[el.name].square.reliability:
                solved[el.name] = _Solved(det, el, sq)  # the same id twice: keep the more reliable

        rig_pose = self._solve_rig(list(solved.values()), intrinsics, prev)
        observations = []
        for s in solved.values():
            R, t, err = s.square.R, s.square.t, s.square.reprojection_error
            if rig_pose is not None and s.element.known and s.square.alternative is not None:
                R_want = rig_pose.R @ s.element.R
                Ra, ta = s.square.alternative
                if pose.rotation_angle_deg(Ra, R_want) < pose.rotation_angle_deg(R, R_want):
                    R, t, err = Ra, ta, s.square.alternative_error
            self._prev_el[s.element.name] = R
            observations.append(self._observation(s, R, t, err))
        observations += [
            self._observation(s, s.square.R, s.square.t, s.square.reprojection_error) for s in loose
        ]
        if rig_pose is not None:
            self._prev = (rig_pose.R, rig_pose.t)
            self._prev_t_ns = t_ns
        return Tracking(observations=observations, rig_pose=rig_pose)

    def _observation(
        self, s: _Solved | _Loose, R: np.ndarray, t: np.ndarray, err: float
    ) -> MarkerObservation:
        rel = pose.reliability_score(err, s.square.ambiguity, s.square.side_px)
        return MarkerObservation(
            marker_id=s.det.marker_id,
            element=s.element.name if s.element is not None else "",
            corners=np.asarray(s.det.corners, dtype=np.float64).reshape(4, 2),
            R=R,
            t=t,
            reprojection_error=float(err),
            reliability=rel,
            tracker=self.tracker,
            family=s.det.family,
        )

    def _solve_rig(
        self, solved: list[_Solved], intr: Intrinsics, prev: tuple[np.ndarray, np.ndarray] | None
    ) -> RigPose | None:
        known = [s for s in solved if s.element is not None and s.element.known]
        if not known or self.rig is None:
            return None
        dropped: list[str] = []
        while True:
            result = self._joint(known, intr, prev)
            if result is None or len(known) == 1:
                break
            R, t = result[0], result[1]
            errs = [
                pose.reprojection_rms(s.element.corners_mcs(), s.det.corners, R, t, intr)
                for s in known
            ]
            # beyond its own noise: the corners of one element disagree with the rest
            z = [
                e / (np.sqrt(2.0) * pose.flip_noise_px(s.square.side_px))
                for e, s in zip(errs, known)
            ]
            worst_z = int(np.argmax(z))
            rest_z = max((v for i, v in enumerate(z) if i != worst_z), default=0.0)
            if z[worst_z] > ELEMENT_OUTLIER_SIGMAS and rest_z <= 0.5 * z[worst_z]:
                dropped.append(known[worst_z].element.name)
                known = [s for i, s in enumerate(known) if i != worst_z]
                continue
            worst = int(np.argmax(errs))
            others = np.median([e for i, e in enumerate(errs) if i != worst])
            if errs[worst] > self.outlier_px and errs[worst] > 3.0 * max(others, 0.2):
                dropped.append(known[worst].element.name)
                known = [s for i, s in enumerate(known) if i != worst]
                continue
            if result[2] > self.outlier_px:
                # the elements disagree and the joint pose fits none of them: drop the one
                # with the largest error relative to its size (small quads have the least
                # reliable corners), then solve again
                rel = [e / max(s.square.side_px, 1.0) for e, s in zip(errs, known)]
                drop = int(np.argmax(rel))
                dropped.append(known[drop].element.name)
                known = [s for i, s in enumerate(known) if i != drop]
                continue
            break
        self._log_drops(dropped)
        if result is None:
            return None
        R, t, rms, ambiguity, delta, rival = result
        side = max(s.square.side_px for s in known)
        margin = self._flip_margin(known, intr, (R, t), rival, side)
        # solved on edge crossings (delta not None): rms is their RMS distance (px), the
        # reprojection error of the correspondences the pose rests on
        if delta is None and self.erosion_max_px > 0:
            R, t, rms = self._erosion_corrected(known, intr, R, t, rms)
        reliability = pose.reliability_score(rms, ambiguity, side) * margin
        obj, img = _correspondences(known)
        noise = _corner_noise(known)
        cov = pose.pose_covariance(obj, R, t, intr, noise)
        cov = cov * pose.variance_factor(obj, img, R, t, intr, noise)
        return RigPose(
            rig=self.rig.name,
            R=R,
            t=t,
            reprojection_error=rms,
            reliability=reliability,
            elements=tuple(s.element.name for s in known),
            tracker=self.tracker,
            rotation_std_deg=pose.rotation_std_from_covariance(cov),
            position_std_pct=pose.position_std_pct(cov, R, t),
            covariance=cov,
        )

    def _log_drops(self, dropped: list[str]) -> None:
        """Count the elements dropped from this frame's joint solve and log each drop
        when it starts (not on every frame of a run of drops)."""
        for name in dropped:
            self.elements_dropped[name] = self.elements_dropped.get(name, 0) + 1
            if name not in self._dropped_last:
                log.info(
                    "rig %s: element %s dropped from the joint pose (its corners disagree "
                    "with the other elements beyond their noise)",
                    self.rig.name if self.rig is not None else "",
                    name,
                )
        self._dropped_last = set(dropped)

    @staticmethod
    def _flip_margin(
        known: list[_Solved],
        intr: Intrinsics,
        chosen: tuple[np.ndarray, np.ndarray],
        rival: tuple[np.ndarray, np.ndarray] | None,
        side_px: float,
    ) -> float:
        """How clearly the image backs the chosen joint pose's flip branch against the
        best-fitting competing pose ``rival`` (None: every start converged to one pose,
        1.0): :func:`edge.markers.pose.flip_margin_factor` of the two poses' RMS errors on
        every element's corners (px; both poses as the joint solve left them, polished on
        the edges where it was), with the noise of the largest square (``side_px``). A
        coplanar rig (one square, the nested pair) has a flip the image may hardly tell
        apart; a pose that fits worse than its rival was held by the previous frame's
        rotation (hysteresis or ambiguity) and gets 0.2: the image does not back it, so it
        is no label."""
        if rival is None:
            return 1.0
        obj, img = _correspondences(known)
        e_chosen = pose.reprojection_rms(obj, img, chosen[0], chosen[1], intr)
        e_rival = pose.reprojection_rms(obj, img, rival[0], rival[1], intr)
        return pose.flip_margin_factor(e_chosen, e_rival, pose.flip_noise_px(side_px))

    def _edge_polished(
        self, known: list[_Solved], intr: Intrinsics, R: np.ndarray, t: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, float, float] | None:
        """The joint pose ``(R, t)`` refined on every element's edge crossings
        (:func:`edge.markers.pose.refine_on_edges`: outer edges and interior cell
        boundaries, each crossing one measurement), with the common erosion ``δ`` solved
        when ``erosion_max_px`` > 0: ``(R, t, edge RMS px, δ px)`` — or ``None`` if some
        element has no crossings or the refinement failed or moved the rotation by more
        than :data:`EDGE_POLISH_MAX_DEG` (a different minimum, not a polish)."""
        if not known:
            return None
        pts, nrm, lines, line_of, weights = [], [], [], [], []
        n_lines = 0
        for s in known:
            e = s.det.edges
            if e is None:
                return None
            el = s.element
            L = e.lines.reshape(-1, 3) * el.size_m @ np.asarray(el.R).T + np.asarray(el.t)
            weights.append(np.full(len(e.points_px), pose.flip_noise_px(s.square.side_px) ** -2))
            pts.append(e.points_px)
            nrm.append(e.normals)
            lines.append(L.reshape(-1, 2, 3))
            line_of.append(e.line_of + n_lines)
            n_lines += len(e.lines)
        out = pose.refine_on_edges(
            R,
            t,
            np.vstack(pts),
            np.vstack(nrm),
            np.concatenate(lines),
            intr,
            self.erosion_max_px,
            line_of=np.concatenate(line_of),
            weights=np.concatenate(weights),
        )
        if out is None or pose.rotation_angle_deg(out[0], R) > EDGE_POLISH_MAX_DEG:
            return None
        return out[0], out[1], out[3], out[2]

    def _erosion_corrected(
        self, known: list[_Solved], intr: Intrinsics, R: np.ndarray, t: np.ndarray, rms: float
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """The joint pose with every element's quad grown by one common ``δ`` px (edge lines
        moved outwards, :func:`edge.markers.refine.offset_quad`), ``δ`` in ±``erosion_max_px``
        chosen by the lowest reprojection error.

        Over-exposure (a clipped light surround) or a neighbouring dark edge shrinks every
        dark square's detected edges by about the same amount: ``δ`` is a scale error per
        element, so it is observable only from ≥ 2 elements of different sizes (the
        Nestmarker pair), and then it is applied only if it lowers the RMS error by a third
        or more. Otherwise ``(R, t, rms)`` is returned unchanged.

        The offset corners are linear in ``δ`` (``q(δ) = q + δ·(q(1) − q)``, ``q`` the
        detected corners, px), so the squared error of the pose refitted to them is, to
        first order, a parabola in ``δ`` whose vertex and value come in closed form from
        the projection Jacobian at ``(R, t)`` (:func:`_erosion_vertex`). Only when that
        predicts the required gain (with a margin) is the pose solved at the vertex (one
        Levenberg–Marquardt run) and the gain checked on the real refit."""
        sizes = {round(s.element.size_m, 6) for s in known}
        if len(known) < 2 or len(sizes) < 2:
            return R, t, rms
        obj, q0 = _correspondences(known)
        try:
            dq = np.vstack([refine.offset_quad(s.det.corners, 1.0) for s in known]) - q0
            delta, predicted = _erosion_vertex(obj, q0, dq, R, t, intr, self.erosion_max_px)
            # the linear model is accurate to a few % here; refit only where it can pay
            if predicted > _EROSION_PREDICT_MARGIN * _EROSION_GAIN * rms:
                return R, t, rms
            R2, t2, rms2 = pose.solve_rig(obj, q0 + delta * dq, intr, initial=(R, t))
        except Exception:  # a degenerate (offset) quad: keep the plain solve
            return R, t, rms
        if rms2 < _EROSION_GAIN * rms and t2[2] > 0:
            return R2, t2, rms2
        return R, t, rms

    def _joint(
        self, known: list[_Solved], intr: Intrinsics, prev: tuple[np.ndarray, np.ndarray] | None
    ) -> tuple[np.ndarray, np.ndarray, float, float, float | None, Any] | None:
        obj, img = _correspondences(known)
        noise = _corner_noise(known)
        weighted = len(known) > 1 and float(noise.max()) > float(noise.min())
        starts = []
        for s in known:
            starts.append(_to_mcs(s.square.R, s.square.t, s.element))
            if s.square.alternative is not None:
                starts.append(_to_mcs(*s.square.alternative, s.element))
        if prev is not None:
            starts.append(prev)
        cands: list[tuple[np.ndarray, np.ndarray, float]] = []
        unique: list[tuple[np.ndarray, np.ndarray]] = []
        for R0, t0 in starts:  # starts within 2° of an earlier one converge to the same pose
            if all(pose.rotation_angle_deg(R0, u[0]) > 2.0 for u in unique):
                unique.append((R0, t0))
        for R0, t0 in unique:
            try:
                R, t, err = pose.solve_rig(obj, img, intr, initial=(R0, t0))
                if weighted and all(pose.rotation_angle_deg(R, c[0]) >= 1.0 for c in cands):
                    # elements of different sizes: each corner by its own noise, from the
                    # plain minimum (one weighted solve per distinct minimum, ~0.9 ms each
                    # against 0.07 ms for solvePnPRefineLM)
                    R, t, err = pose.solve_rig_weighted(obj, img, noise, intr, (R, t))
            except Exception:
                continue
            if t[2] <= 0 or not np.isfinite(err):
                continue
            if any(pose.rotation_angle_deg(R, c[0]) < 1.0 for c in cands):
                continue
            cands.append((R, t, err))
        if not cands:
            return None
        # with edge crossings, rank (and refine) the candidates on them: far more
        # measurements than 8 corners, so the image tells the flip apart more often
        # (only the candidates that may compete: within 5× and 0.5 px of the best corner
        # fit; the edges never turn a 5× worse one into the better one)
        deltas: list[float | None] = [None] * len(cands)
        best_err = min(c[2] for c in cands)
        cands = [c for c in cands if c[2] <= max(5.0 * best_err, best_err + 0.5)]
        polished = [self._edge_polished(known, intr, R, t) for R, t, _e in cands]
        done = [p for p in polished if p is not None]
        if len(done) == len(polished):
            cands = [(p[0], p[1], p[2]) for p in done]
            deltas = [p[3] for p in done]
        order = sorted(range(len(cands)), key=lambda i: cands[i][2])
        kept: list[int] = []
        for i in order:  # polishing may bring two starts to one pose: keep it once
            if all(pose.rotation_angle_deg(cands[i][0], cands[j][0]) >= 1.0 for j in kept):
                kept.append(i)
        cands = [cands[i] for i in kept]
        deltas = [deltas[i] for i in kept]
        best = cands[0]
        second = cands[1] if len(cands) > 1 else None
        if second is None:  # every start converged to one pose: no second minimum
            ambiguity = pose.MERGED_AMBIGUITY
        else:
            ambiguity = pose.error_ratio(best[2], second[2])
        if second is not None and prev is not None:
            nearest = min(cands[:2], key=lambda c: pose.rotation_angle_deg(c[0], prev[0]))
            if nearest is best:
                self._switch_votes = 0
            elif ambiguity > pose.AMBIGUITY_THRESHOLD:
                best = nearest  # ambiguous: keep the rotation of the previous frame
                self.flips_resolved_by_history += 1
            elif (
                pose.error_ratio(best[2], nearest[2]) > self.flip_keep_ratio
                and pose.rotation_angle_deg(nearest[0], prev[0]) < FLIP_HOLD_MAX_DEG
                and self._switch_votes + 1 < self.flip_confirm_frames
            ):
                # the other solution fits better, but not overwhelmingly: switch only once
                # it has won flip_confirm_frames frames in a row (hysteresis)
                self._switch_votes += 1
                best = nearest
                self.flips_resolved_by_history += 1
            else:
                self._switch_votes = 0
        i_best = next(i for i, c in enumerate(cands) if c is best)
        rivals = [c for c in cands if c is not best]  # best fit first
        rival = (rivals[0][0], rivals[0][1]) if rivals else None
        return best[0], best[1], best[2], ambiguity, deltas[i_best], rival
