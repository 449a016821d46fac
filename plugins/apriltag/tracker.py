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
from edge.markers import REFINE_METHODS, Detection, Rig, RigTracker, refine_corners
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
        corner_refinement: str = "none",
    ) -> None:
        """Options (the ``[tracker.apriltag]`` config table):

        ``families``: AprilTag 3 families to detect (spaces or commas); the rig's AprilTag
        families are added. ``rig``: rig file (JSON); default the session's rig, else
        :func:`plugins.apriltag.families.nested_rig` (tagCustom48h12 ids 0 in 1, 100 mm).
        ``tag_size_m``: printed side (metres) of tags that the rig does not list (posed
        alone, not part of the rig pose); 0 ignores such tags. ``nthreads``, ``quad_decimate``, ``quad_sigma``, ``refine_edges``,
        ``decode_sharpening``: AprilTag 3 detector settings. ``max_hamming``: decodes with
        more corrected bits are dropped (0–2; capped per family at ``(h − 1) // 2 − 1``
        for a family of minimum distance ``h``, so tag16h5 accepts at most 1, and at what the shared detector loaded, see
        :func:`plugins.apriltag.detector.bits_corrected`). ``corner_refinement``: ``none`` (AprilTag's
        own edge-refined quad) or a method of :func:`edge.markers.refine.refine_corners`.
        """
        fams = parse_families(families)
        if rig:
            self.rig: Rig = Rig.load(Path(rig))
        else:
            self.rig = getattr(ctx, "rig", None) or fam_mod.nested_rig()
        rig_fams: list[str] = []
        for e in self.rig.elements:
            if e.family_name == fam_mod.FAMILY_KEY:
                rig_fams.append(fam_mod.split_family(e.family))
                fam_mod.layout(rig_fams[-1]).check_id(e.marker_id)
        if not rig_fams:
            log.warning(
                "rig %r has no AprilTag element (families: %s): the apriltag tracker will "
                "report tags but never a rig pose",
                self.rig.name,
                ", ".join(sorted(self.rig.families)),
            )
        self.families = tuple(dict.fromkeys(fams + tuple(rig_fams)))
        if not self.families:
            raise ConfigError("tracker.apriltag.families: no AprilTag family given")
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
        self.tag_size_m = float(tag_size_m)
        self.params = DetectorParams(
            nthreads=int(nthreads),
            quad_decimate=float(quad_decimate),
            quad_sigma=float(quad_sigma),
            refine_edges=bool(refine_edges),
            decode_sharpening=float(decode_sharpening),
        )
        self.max_hamming = int(max_hamming)
        # never correct so many bits that a decode is within one bit error of another code
        self._hamming_cap = {
            f: min(
                self.max_hamming,
                max((fam_mod.layout(f).hamming - 1) // 2 - 1, 0),
                bits_corrected(f),
            )
            for f in self.families
        }
        self.corner_refinement = corner_refinement
        self.default_intrinsics: Intrinsics | None = getattr(ctx, "intrinsics", None)
        self._detector = shared_detector()
        self._detector.add_families(self.families)
        self._view = _quad_view(self.rig)
        self.rig_tracker = RigTracker(self._view, TRACKER_NAME)
        self._loose: dict[float, RigTracker] = {}
        self._closed = False

    # -- per frame ---------------------------------------------------------------------

    def raw_detect(self, gray: np.ndarray) -> list:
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
        for d in self.detect(gray):
            family = f"{fam_mod.FAMILY_KEY}:{d.family}"
            corners = d.corners
            if self.corner_refinement != "none":
                corners = refine_corners(gray, corners, self.corner_refinement)
            det = Detection(
                family,
                d.tag_id,
                corners,
                {"hamming": d.hamming, "decision_margin": d.decision_margin},
            )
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

    def reset(self) -> None:
        """Forget the temporal state (previous poses used for flips): a new sequence."""
        self.rig_tracker.reset()
        self._loose.clear()

    def close(self) -> None:
        """Forget per-session state. The shared detector stays (one per process)."""
        self._closed = True
        self.reset()
