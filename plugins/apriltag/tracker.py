"""The ``apriltag`` tracker: AprilTag 3 (``pupil_apriltags``) detections → ``Tracking``.

Per frame: detect every tag of the configured families with the process-wide detector
(:mod:`plugins.apriltag.detector`, corners in upright TL, TR, BR, BL order, OpenCV pixel
centres), then hand them to the tracker-neutral :class:`edge.markers.tracking.RigTracker` (the
same code every tracker uses): each tag's ``T_cam←element`` by IPPE-square + LM, the rig
jointly from the corners of every visible rig element, flips resolved by error ratio and
the previous frame. Reliabilities are the pose score times the decode score
(:func:`decode_reliability`: bit errors corrected and decision margin).

Sizes: a rig element's ``size_m`` (and ``tag_size_m``) is the *printed* side — the black
square for classic families, the whole tag for reversed-border ones; poses are solved on
the detected border quad, ``size_m · quad_fraction`` (see :mod:`plugins.apriltag.families`).
"""

from __future__ import annotations

import logging
import re
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from edge import ConfigError, Frame, InputError, Intrinsics, Tracking
from edge.markers import (
    EDGES_MAX_SIDE_PX,
    REFINE_METHODS,
    CellGrid,
    Detection,
    Rig,
    RigTracker,
    element_edges,
    refine_corners,
    refine_lines,
    side_length_px,
    square_fit_rms,
)
from plugins.apriltag import families as fam_mod
from plugins.apriltag.detector import (
    DetectorParams,
    TagDetection,
    bits_corrected,
    shared_detector,
)

log = logging.getLogger("watchpose.apriltag")

TRACKER_NAME = "apriltag"
# Decision margin (grey levels) below which a decode counts as doubtful, and at which it
# counts as sure: smoothstep in between. Rendered tags score 60–130; the real photos in
# shared/data/real-markers/pupil_apriltags score 52–136.
MARGIN_LOW = 10.0
MARGIN_HIGH = 40.0
# Refined corners are dropped for the library's when they fit a square worse by this much
# (px RMS): on synthetic views the refinement never does; on the real test photo one
# 20-px tag against a dark background did (0.46 px vs 0.11 px).
REFINE_GUARD_PX = 0.1


def decode_reliability(hamming: int, decision_margin: float) -> float:
    """Reliability in [0, 1] of one decode: ``(1 − 0.25 · hamming)`` times a smoothstep
    of the decision margin from :data:`MARGIN_LOW` (0) to :data:`MARGIN_HIGH` (1)."""
    s = float(np.clip((decision_margin - MARGIN_LOW) / (MARGIN_HIGH - MARGIN_LOW), 0.0, 1.0))
    return float(np.clip(1.0 - 0.25 * hamming, 0.0, 1.0) * s * s * (3.0 - 2.0 * s))


def _quad_view(rig: Rig) -> Rig:
    """``rig`` with every AprilTag element's ``size_m`` set to its detected quad's side
    (what the corners span); other elements unchanged. Element family strings are
    normalised to ``apriltag:NAME``."""
    out = []
    for e in rig.elements:
        if e.family_name == fam_mod.FAMILY_KEY:
            name = fam_mod.split_family(e.family)
            e = replace(e, family=f"{fam_mod.FAMILY_KEY}:{name}", size_m=fam_mod.quad_size_m(e))
        out.append(e)
    return Rig(name=rig.name, elements=tuple(out))


def _check_options(
    tag_size_m: float,
    nthreads: int,
    quad_decimate: float,
    max_hamming: int,
    corner_refinement: str,
) -> None:
    """One :class:`ConfigError` naming the first bad ``[tracker.apriltag]`` option."""
    if tag_size_m < 0:
        raise ConfigError(f"tracker.apriltag.tag_size_m must be ≥ 0 metres, got {tag_size_m}")
    if nthreads < 1:
        raise ConfigError(f"tracker.apriltag.nthreads must be ≥ 1, got {nthreads}")
    if quad_decimate < 1.0:
        raise ConfigError(f"tracker.apriltag.quad_decimate must be ≥ 1, got {quad_decimate}")
    if not 0 <= max_hamming <= 2:
        raise ConfigError(f"tracker.apriltag.max_hamming must be 0, 1 or 2, got {max_hamming}")
    if corner_refinement not in REFINE_METHODS:
        raise ConfigError(
            f"tracker.apriltag.corner_refinement: {corner_refinement!r} is not one of "
            + ", ".join(REFINE_METHODS)
        )


def _rig_grids(view: Rig) -> dict[tuple[str, int], CellGrid]:
    """Cell patterns of the rig's AprilTag elements, by ``(family, id)`` (the family as
    ``apriltag:NAME``): nested children's holes and surroundings as their rig says."""
    parents = {e.parent for e in view.elements if e.parent is not None}
    out = {}
    for e in view.elements:
        if e.family_name == fam_mod.FAMILY_KEY:
            out[(e.family, int(e.marker_id))] = fam_mod.cell_grid(
                fam_mod.split_family(e.family),
                int(e.marker_id),
                nested_child=e.parent is not None,
                has_child=e.name in parents,
            )
    return out


def parse_families(spec: str) -> tuple[str, ...]:
    """``"tag36h11 tagCustom48h12"`` (spaces or commas) → validated family names."""
    names = tuple(n for n in re.split(r"[\s,]+", spec.strip()) if n)
    return tuple(dict.fromkeys(fam_mod.check_family(n) for n in names))


class AprilTagTracker:
    """AprilTag 3 tracker. See the module docstring; options are the factory's keywords."""

    def __init__(
        self,
        ctx: Any,
        families: str = "tag36h11",
        rig: str = "",
        tag_size_m: float = 0.05,
        nthreads: int = 1,
        quad_decimate: float = 1.0,
        quad_sigma: float = 0.0,
        refine_edges: bool = True,
        decode_sharpening: float = 0.25,
        max_hamming: int = 2,
        corner_refinement: str = "lines",
        edges: bool = True,
    ) -> None:
        """Options (the ``[tracker.apriltag]`` config table):

        ``families``: AprilTag 3 families to detect (spaces or commas); the rig's AprilTag
        families are added. ``rig``: rig file (JSON); default the session's rig, else
        :func:`plugins.apriltag.families.nested_rig` (tagCustom48h12 ids 0 in 1, 100 mm).
        ``tag_size_m``: printed side (metres) of tags that the rig does not list (posed
        alone, not part of the rig pose); 0 ignores such tags. ``nthreads``,
        ``quad_decimate``, ``quad_sigma``, ``refine_edges``, ``decode_sharpening``:
        AprilTag 3 detector settings. ``max_hamming``: decodes with more corrected bits
        are dropped (0–2; capped per family at ``(h − 1) // 2 − 1`` for a family of
        minimum distance ``h``, so tag16h5 accepts at most 1, and at what the shared
        detector loaded, see :func:`plugins.apriltag.detector.bits_corrected`).
        ``corner_refinement``: a method of :func:`edge.markers.refine.refine_corners`
        applied to AprilTag's own edge-refined quad (``lines`` by default, chosen by
        measurement: docs/trackers.md; ``none`` keeps the library's corners). ``edges``
        (with ``lines``): refine the rig pose on every rig tag's edge crossings — its quad
        edges and its interior cell boundaries (:func:`edge.markers.cells.element_edges`).
        """
        self.rig = self._load_rig(ctx, rig)
        rig_fams = self._rig_families(self.rig)
        self.families = tuple(dict.fromkeys(parse_families(families) + rig_fams))
        _check_options(tag_size_m, nthreads, quad_decimate, max_hamming, corner_refinement)
        if not self.families:
            raise ConfigError("tracker.apriltag.families: no AprilTag family given")
        self.tag_size_m = float(tag_size_m)
        self.params = DetectorParams(
            nthreads=int(nthreads),
            quad_decimate=float(quad_decimate),
            quad_sigma=float(quad_sigma),
            refine_edges=bool(refine_edges),
            decode_sharpening=float(decode_sharpening),
        )
        self.max_hamming = int(max_hamming)
        self._hamming_cap = {f: self._hamming_cap_of(f) for f in self.families}
        self.corner_refinement = corner_refinement
        self.edges = bool(edges) and corner_refinement == "lines"
        self.default_intrinsics: Intrinsics | None = getattr(ctx, "intrinsics", None)
        self._detector = shared_detector()
        self._detector.add_families(self.families)
        self._view = _quad_view(self.rig)
        self._grids = _rig_grids(self._view)
        self.rig_tracker = RigTracker(self._view, TRACKER_NAME)
        self._loose: dict[float, RigTracker] = {}
        self._closed = False

    @staticmethod
    def _load_rig(ctx: Any, rig: str) -> Rig:
        """The ``rig`` file, else the session's rig, else the nested tagCustom48h12 rig."""
        if rig:
            return Rig.load(Path(rig))
        return getattr(ctx, "rig", None) or fam_mod.nested_rig()

    @staticmethod
    def _rig_families(rig: Rig) -> tuple[str, ...]:
        """The AprilTag families of ``rig``'s elements (ids checked against them); a
        warning when there is none (tags are then reported, never a rig pose)."""
        found: list[str] = []
        for e in rig.elements:
            if e.family_name == fam_mod.FAMILY_KEY:
                found.append(fam_mod.split_family(e.family))
                fam_mod.layout(found[-1]).check_id(e.marker_id)
        if not found:
            log.warning(
                "rig %r has no AprilTag element (families: %s): the apriltag tracker will "
                "report tags but never a rig pose",
                rig.name,
                ", ".join(sorted(rig.families)),
            )
        return tuple(found)

    def _hamming_cap_of(self, family: str) -> int:
        """Most corrected bits accepted for ``family``: never so many that a decode is
        within one bit error of another code, nor more than the detector loaded."""
        return min(
            self.max_hamming,
            max((fam_mod.layout(family).hamming - 1) // 2 - 1, 0),
            bits_corrected(family),
        )

    # -- per frame ---------------------------------------------------------------------

    def raw_detect(self, gray: np.ndarray) -> list[Any]:
        """The raw ``pupil_apriltags.Detector.detect`` call with this tracker's settings
        (what benchmarks compare the whole tracker with)."""
        return self._detector.detect_raw(gray, self.families, self.params)

    def detect(self, gray: np.ndarray) -> list[TagDetection]:
        """Raw decoded tags of this tracker's families (upright corner order)."""
        dets = self._detector.detect(gray, self.families, self.params)
        return [d for d in dets if d.hamming <= self._hamming_cap[d.family]]

    def track(self, frame: Frame) -> Tracking:
        """Observations of every tag seen, and the rig pose when rig elements are seen.

        Poses come from :class:`edge.markers.tracking.RigTracker` (shared by every tracker), fed
        with a view of the rig whose AprilTag elements have the detected quad's side
        (:func:`plugins.apriltag.families.quad_size_m`) instead of the printed side. Each
        reliability is then multiplied by :func:`decode_reliability` of its tag(s).
        """
        if self._closed:
            raise InputError("apriltag tracker used after close()")
        intr = frame.intrinsics or self.default_intrinsics
        if intr is None:
            raise InputError(
                f"frame {frame.index} from {frame.source!r} has no intrinsics; calibrate the "
                "camera or pass --intrinsics"
            )
        gray = frame.gray
        in_rig: list[Detection] = []
        loose: dict[float, list[Detection]] = {}
        decode: dict[tuple[str, int], float] = {}
        tags = self.detect(gray)
        edges = self.edges and all(side_length_px(d.corners) <= EDGES_MAX_SIDE_PX for d in tags)
        for d in tags:
            det = self._refined(gray, d, intr, edges)
            family = det.family
            rel = decode_reliability(d.hamming, d.decision_margin)
            decode[(family, d.tag_id)] = max(rel, decode.get((family, d.tag_id), 0.0))
            if self._view.find(family, d.tag_id) is not None:
                in_rig.append(det)
            elif self.tag_size_m > 0:
                loose.setdefault(fam_mod.layout(d.family).quad_fraction, []).append(det)
        tracking = self.rig_tracker.update(in_rig, intr, frame.t_ns)
        for fraction, dets in loose.items():
            if fraction not in self._loose:
                self._loose[fraction] = RigTracker(
                    None, TRACKER_NAME, default_size_m=self.tag_size_m * fraction
                )
            tracking.observations += self._loose[fraction].update(dets, intr).observations
        for o in tracking.observations:
            o.reliability = float(o.reliability * decode[(o.family, int(o.marker_id))])
        rp = tracking.rig_pose
        if rp is not None:
            by_name = {e.name: e for e in self._view.elements}
            rp.reliability = float(
                rp.reliability
                * max(decode[(by_name[n].family, int(by_name[n].marker_id))] for n in rp.elements)
            )
        return tracking

    def _refined(
        self, gray: np.ndarray, d: TagDetection, intr: Intrinsics, edges: bool = True
    ) -> Detection:
        """A decoded tag as a :class:`Detection`: corners refined (``corner_refinement``;
        the ``lines`` refinement sees the reversed-border families' light quad in its dark
        frame) and, with ``edges`` (the tracker's option and this call's), the edge
        crossings of a rig tag. The library's own
        corners are kept where the refined ones fit a square worse by more than
        :data:`REFINE_GUARD_PX` (real photos: a 20-px tag whose 1-cell quiet zone runs into
        a dark background, docs/trackers.md)."""
        family = f"{fam_mod.FAMILY_KEY}:{d.family}"
        extra = {"hamming": d.hamming, "decision_margin": d.decision_margin}
        if self.corner_refinement == "none":
            return Detection(family, d.tag_id, d.corners, extra)
        crossings = None
        contrast = None
        if self.corner_refinement == "lines":
            light_inside = fam_mod.layout(d.family).reversed_border
            corners, outer = refine_lines(gray, d.corners, light_inside=light_inside)
            grid = self._grids.get((family, d.tag_id)) if self.edges and edges else None
            if grid is not None:
                crossings = element_edges(gray, corners, outer, grid)
            contrast = outer.contrast if outer is not None else None
        else:
            corners = refine_corners(gray, d.corners, self.corner_refinement)
        if square_fit_rms(corners, intr) > square_fit_rms(d.corners, intr) + REFINE_GUARD_PX:
            extra = {**extra, "refined": False}
            return Detection(family, d.tag_id, d.corners, extra, edge_contrast=contrast)
        return Detection(family, d.tag_id, corners, extra, edges=crossings, edge_contrast=contrast)

    def reset(self) -> None:
        """Forget the temporal state (previous poses used for flips): a new sequence."""
        self.rig_tracker.reset()
        self._loose.clear()

    def close(self) -> None:
        """Forget per-session state. The shared detector stays (one per process)."""
        self._closed = True
        self.reset()
