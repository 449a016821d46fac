"""The ``artoolkit`` tracker: square pattern markers matched by ZNCC, posed by
:mod:`edge.markers.pose`.

Per frame: dark quads (:mod:`plugins.artoolkit.detect`) → interior sampled for every
pattern ratio in use → best (pattern, orientation) by ZNCC (:mod:`plugins.artoolkit.pattern`)
→ kept if the confidence reaches ``min_confidence`` (one observation per pattern: the
highest confidence wins) → per-element pose, joint rig pose ``T_cam←MCS`` and temporal
flip handling by :class:`edge.markers.tracking.RigTracker` (:mod:`edge.markers.pose` underneath).

``reliability`` of an observation = pose reliability (:func:`edge.markers.pose.reliability_score`)
× :func:`match_reliability` of its ZNCC confidence; the rig's = its pose reliability × the
mean match reliability of its elements.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from edge import ConfigError, Frame, InputError, Intrinsics, PluginContext, Tracking
from edge.markers import (
    EDGES_MAX_SIDE_PX,
    EDGES_OFF_SQUARE_PX,
    REFINE_METHODS,
    Detection,
    EdgeSet,
    Rig,
    RigElement,
    RigTracker,
    element_edges,
    refine_corners,
    refine_lines,
    side_length_px,
    square_corners,
    square_fit_rms,
)
from plugins.artoolkit.detect import detect_quads, parse_threshold
from plugins.artoolkit.family import (
    FAMILY,
    default_rig,
    element_border_ratio,
    load_element_pattern,
    resolve_pattern,
)
from plugins.artoolkit.patt import Pattern, load_patt
from plugins.artoolkit.pattern import (
    DEFAULT_BORDER_RATIO,
    PatternMatcher,
    check_border_ratio,
    sample_pattern,
    upright_corners,
)

TRACKER = "artoolkit"
# Chosen by measurement (bench/bench_artoolkit.py, figures in docs/trackers.md): on
# synthetic views no right match scored below 0.88; the real Hiro photo (shadowed, folded
# paper) scores 0.64; adversarial clutter (dark squares holding light blocks) gives 0.14
# false matches per frame at 0.5, 0.017 at 0.6 and none at 0.7. A false pose is worse than
# a missed frame for data collection, so 0.6 rather than ARToolKit's 0.5.
DEFAULT_MIN_CONFIDENCE = 0.6
# See shape_error: true squares ≤ 0.01, real Hiro photo 0.027, artefact 0.105.
DEFAULT_MAX_SHAPE_ERROR = 0.04


# ZNCC confidences at which a match counts as doubtful (0) and as sure (1), smoothstep in
# between (bench/bench_artoolkit.py: false matches per frame in adversarial clutter 0.14 at
# 0.5, 0.017 at 0.6, none at 0.7; right matches on synthetic views ≥ 0.88, the real Hiro
# photo 0.64).
MATCH_DOUBTFUL = 0.5
MATCH_SURE = 0.7


def match_reliability(confidence: float) -> float:
    """Reliability in [0, 1] of a pattern match of ZNCC ``confidence``: smoothstep from
    :data:`MATCH_DOUBTFUL` to :data:`MATCH_SURE` (the AprilTag tracker does the same with
    its decision margin). Before issue 14 the confidence itself was the factor, so a sure
    0.75 match capped the pose reliability at 0.75."""
    s = min(1.0, max(0.0, (confidence - MATCH_DOUBTFUL) / (MATCH_SURE - MATCH_DOUBTFUL)))
    return s * s * (3.0 - 2.0 * s)


def shape_error(corners: np.ndarray, size_m: float, intr: Intrinsics) -> float:
    """How far a quad is from the perspective image of a square: the RMS reprojection
    error (px) of the better ``SOLVEPNP_IPPE_SQUARE`` solution over the quad's mean side
    (px). Measured: true markers in synthetic views ≤ 0.010 (p95 0.003), the real Hiro
    photo (folded paper) 0.027, a threshold artefact that matched a pattern at 0.50 in a
    5 cm view 0.105. IPPE alone (no refinement) keeps it cheap; the pose itself is solved
    by :class:`edge.markers.tracking.RigTracker`."""
    n, _r, _t, errs = cv2.solvePnPGeneric(
        square_corners(size_m), corners, intr.K, intr.dist, flags=cv2.SOLVEPNP_IPPE_SQUARE
    )
    if n == 0 or errs is None:
        return float("inf")
    return float(np.min(errs)) / max(side_length_px(corners), 1e-9)


@dataclass(frozen=True)
class PatternDetection:
    """A matched quad: pattern id, corners (4×2 px, the marker's TL, TR, BR, BL), ZNCC
    confidence, orientation index (0–3), the best confidence of any other pattern, the
    border ratio it matched at, its edge crossings and its edges' contrast (see
    :class:`edge.markers.tracking.Detection`)."""

    marker_id: str
    corners: np.ndarray
    confidence: float
    orientation: int
    second_confidence: float
    border_ratio: float
    edges: EdgeSet | None = None
    edge_contrast: tuple[float, float, float, float] | None = None


@dataclass(frozen=True)
class _Target:
    pattern: Pattern
    element: RigElement | None  # None: a pattern without a rig element (size from option)
    border_ratio: float


class ArtoolkitTracker:
    """ARToolKit-style square pattern tracker (see module docstring).

    Options (the config schema of ``[tracker.artoolkit]``):

    * ``patterns`` — extra ``.patt`` files or built-in names to look for besides the rig's
      elements; reported with id = file stem and posed as squares of ``marker_size_m``;
    * ``border_ratio`` — pattern ratio (inner / outer width) for rig elements without
      ``params.border_ratio`` and for ``patterns``; default 0.5 (ARToolKit's, and the
      Nestmarker's: 40 mm + 2 × 5 mm gap = 50 mm of 100 mm);
    * ``min_confidence`` — ZNCC cut-off, default 0.6;
    * ``threshold`` — ``"adaptive"``, ``"otsu"`` or a grey level 0–255;
    * ``mono`` — match grey instead of B, G, R (grey frames are always matched mono);
    * ``refine`` — corner refinement after the ``arGetLine`` fit: ``"lines"``, ``"subpix"``
      or ``"none"`` (:func:`edge.markers.refine.refine_corners`);
    * ``min_side_px`` — smallest quad side considered, pixels;
    * ``rig`` — rig file; default: the session's rig, else the ARToolKit Nestmarker;
    * ``marker_size_m`` — outer side of markers given through ``patterns``, metres;
    * ``max_shape_error`` — largest RMS reprojection error of the square fit, as a share
      of the quad's mean side, for a match to count (default 0.04);
    * ``edges`` — with ``refine = "lines"``, refine the rig pose on the elements' outer
      edge crossings rather than their corners (:func:`edge.markers.pose.refine_on_edges`;
      the pattern inside is not a cell grid, so there are no interior boundaries).
    """

    def __init__(
        self,
        ctx: PluginContext,
        patterns: list[str] | None = None,
        border_ratio: float = DEFAULT_BORDER_RATIO,
        min_confidence: float = DEFAULT_MIN_CONFIDENCE,
        threshold: str | int = "adaptive",
        mono: bool = False,
        refine: str = "lines",
        min_side_px: float = 8.0,
        rig: str = "",
        marker_size_m: float = 0.08,
        max_shape_error: float = DEFAULT_MAX_SHAPE_ERROR,
        edges: bool = True,
    ) -> None:
        self.border_ratio = check_border_ratio(border_ratio)
        if not -1.0 <= min_confidence <= 1.0:
            raise ConfigError(f"tracker.artoolkit.min_confidence: {min_confidence} not in [-1, 1]")
        if not marker_size_m > 0:
            raise ConfigError("tracker.artoolkit.marker_size_m must be positive metres")
        if not max_shape_error > 0:
            raise ConfigError("tracker.artoolkit.max_shape_error must be positive")
        self.max_shape_error = float(max_shape_error)
        self.min_confidence = float(min_confidence)
        self.threshold = parse_threshold(threshold)
        self.mono = bool(mono)
        if refine not in REFINE_METHODS:
            raise ConfigError(
                f"tracker.artoolkit.refine: {refine!r}; valid: {', '.join(REFINE_METHODS)}"
            )
        self.refine = refine
        self.edges = bool(edges) and refine == "lines"
        self.min_side_px = float(min_side_px)
        self.intrinsics: Intrinsics | None = getattr(ctx, "intrinsics", None)
        if rig:
            self.rig = Rig.load(rig)
        elif (ctx_rig := getattr(ctx, "rig", None)) is not None:
            self.rig = ctx_rig
        else:
            self.rig = default_rig()
        self._targets: dict[str, _Target] = {}
        for e in self.rig.elements:
            if e.family_name != FAMILY:
                continue
            ratio = element_border_ratio(e, self.border_ratio)
            self._add(_Target(load_element_pattern(e), e, ratio))
        for ref in patterns or []:
            p = load_patt(resolve_pattern(ref))
            if p.name not in self._targets:
                self._add(_Target(p, None, self.border_ratio))
        if not self._targets:
            raise ConfigError(
                f"tracker.artoolkit: rig {self.rig.name!r} has no 'artoolkit' element and no "
                "'patterns' were given: nothing to look for"
            )
        sizes = {t.pattern.size for t in self._targets.values()}
        if len(sizes) != 1:
            raise ConfigError(f"tracker.artoolkit: patterns of different resolutions {sizes}")
        self._matchers: dict[float, tuple[PatternMatcher, list[str]]] = {}
        by_ratio: dict[float, list[_Target]] = {}
        for t in self._targets.values():
            by_ratio.setdefault(t.border_ratio, []).append(t)
        for ratio, targets in by_ratio.items():
            self._matchers[ratio] = (
                PatternMatcher([t.pattern for t in targets], mono=self.mono),
                [t.pattern.name for t in targets],
            )
        self._element_ids = {e.name: e.marker_id for e in self.rig.elements}
        self.rig_tracker = RigTracker(self.rig, TRACKER, default_size_m=float(marker_size_m))

    def _add(self, target: _Target) -> None:
        name = target.pattern.name
        if name in self._targets:
            raise ConfigError(f"tracker.artoolkit: two rig elements use pattern id {name!r}")
        self._targets[name] = target

    @property
    def pattern_names(self) -> list[str]:
        return sorted(self._targets)

    # -- detection -------------------------------------------------------------------

    def detect(
        self, image: np.ndarray, intrinsics: Intrinsics | None = None
    ) -> list[PatternDetection]:
        """Matched patterns in ``image`` (grey or BGR uint8), one per pattern id (highest
        confidence), most confident first, corners refined. No pose; with ``intrinsics``
        the shape check (``max_shape_error``) applies as in :meth:`track`."""
        img = np.asarray(image)
        if img.dtype != np.uint8 or img.ndim not in (2, 3):
            raise InputError(
                f"artoolkit: need a uint8 grey or BGR image, got {img.dtype} {img.shape}"
            )
        if img.ndim == 3 and img.shape[2] == 4:
            img = img[:, :, :3]
        gray = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        return self._detect(img, gray, intr=intrinsics)

    def raw_detect(self, gray: np.ndarray) -> list[PatternDetection]:
        """What ARToolKit's ``arDetectMarker`` does — labelling, quads, ``arGetLine``
        corners, pattern ID by ZNCC — without the sub-pixel refinement and pose: the
        baseline ``bench/bench_trackers.py`` compares the whole tracker with."""
        return self._detect(gray, gray, refine=False)

    def _detect(
        self,
        img: np.ndarray,
        gray: np.ndarray,
        refine: bool = True,
        intr: Intrinsics | None = None,
    ) -> list[PatternDetection]:
        """Matches above ``min_confidence``; with ``intr``, only those that pass the shape
        check (before the one-per-id choice, so an artefact cannot hide the real marker)."""
        # match on the arGetLine corners (about 1 px accurate, plenty for a 16×16 sample)
        # and refine only the corners of quads that matched: most quads in a cluttered
        # frame are not markers, and the refinement costs more than the matching
        quads = detect_quads(gray, self.threshold, self.min_side_px, refine="none")
        size = next(iter(self._targets.values())).pattern.size
        best: dict[str, PatternDetection] = {}
        for q in quads:
            found: PatternDetection | None = None
            for ratio, (matcher, _names) in self._matchers.items():
                m = matcher.match(sample_pattern(img, q.corners, ratio, size))
                if m is None or m.confidence < self.min_confidence:
                    continue
                if found is None or m.confidence > found.confidence:
                    found = PatternDetection(
                        marker_id=m.name,
                        corners=upright_corners(q.corners, m.orientation),
                        confidence=m.confidence,
                        orientation=m.orientation,
                        second_confidence=m.second_confidence,
                        border_ratio=ratio,
                    )
            if found is not None and (intr is None or self._is_square(found, intr)):
                prev = best.get(found.marker_id)
                if prev is None or found.confidence > prev.confidence:
                    best[found.marker_id] = found
        if refine and self.edges:
            best = self._with_edges(gray, best, intr)
        elif refine and self.refine != "none":
            best = {
                k: replace(d, corners=refine_corners(gray, d.corners, self.refine))
                for k, d in best.items()
            }
        return sorted(best.values(), key=lambda d: -d.confidence)

    @staticmethod
    def _with_edges(
        gray: np.ndarray, best: dict[str, PatternDetection], intr: Intrinsics | None
    ) -> dict[str, PatternDetection]:
        """Every match with ``lines``-refined corners and, where they pay, their outer
        edge crossings: all quads at most :data:`~edge.markers.EDGES_MAX_SIDE_PX` wide, or
        some quad's refined corners off a square by more than
        :data:`~edge.markers.EDGES_OFF_SQUARE_PX` (a bent sheet: the real Hiro photo)."""
        refined = {k: refine_lines(gray, d.corners) for k, d in best.items()}
        small = all(side_length_px(c) <= EDGES_MAX_SIDE_PX for c, _o in refined.values())
        off = intr is not None and any(
            square_fit_rms(c, intr) > EDGES_OFF_SQUARE_PX for c, _o in refined.values()
        )
        return {
            k: replace(
                best[k],
                corners=c,
                edges=element_edges(gray, c, o) if small or off else None,
                edge_contrast=o.contrast if o is not None else None,
            )
            for k, (c, o) in refined.items()
        }

    # -- Tracker protocol ------------------------------------------------------------

    def track(self, frame: Frame) -> Tracking:
        """Observations of every matched element and, if a known rig element is among
        them, the rig pose ``T_cam←MCS`` (joint solve and flip handling by
        :class:`edge.markers.tracking.RigTracker`). Reliabilities are scaled by the ZNCC
        confidence: the observation's by its own, the rig's by its elements' mean."""
        intr = frame.intrinsics or self.intrinsics
        if intr is None:
            raise InputError(
                f"artoolkit: frame {frame.index} from {frame.source!r} has no intrinsics; "
                "calibrate the camera or pass --intrinsics"
            )
        img = frame.image
        if img.ndim == 3 and img.shape[2] == 4:
            img = img[:, :, :3]
        found = self._detect(img, frame.gray, intr=intr)
        confidence = {d.marker_id: match_reliability(d.confidence) for d in found}
        detections = [
            Detection(
                family=FAMILY,
                marker_id=self._rig_id(d.marker_id),
                corners=d.corners,
                extra={"confidence": d.confidence, "orientation": d.orientation},
                edges=d.edges,
                edge_contrast=d.edge_contrast,
            )
            for d in found
        ]
        tracking = self.rig_tracker.update(detections, intr, frame.t_ns)
        for o in tracking.observations:
            o.reliability = float(np.clip(o.reliability * confidence[str(o.marker_id)], 0, 1))
            if not o.element:
                o.element = str(o.marker_id)
        rp = tracking.rig_pose
        if rp is not None:
            ids = {str(self._element_ids[name]) for name in rp.elements}
            rp.reliability = float(
                np.clip(rp.reliability * np.mean([confidence[i] for i in ids]), 0, 1)
            )
        return tracking

    def _is_square(self, d: PatternDetection, intr: Intrinsics) -> bool:
        """True if :func:`shape_error` of the match is at most ``max_shape_error``."""
        el = self._targets[d.marker_id].element
        size = el.size_m if el is not None else self.rig_tracker.default_size_m
        return shape_error(d.corners, size, intr) <= self.max_shape_error

    def _rig_id(self, pattern_name: str) -> int | str:
        """The id as the rig writes it (an element's id may be an integer)."""
        el = self._targets[pattern_name].element
        return el.marker_id if el is not None else pattern_name

    def close(self) -> None:
        self.rig_tracker.reset()


def learn_to_file(
    image_path: str | Path,
    out: str | Path,
    border_ratio: float,
    size: int,
    index: int = 0,
    threshold: str | int = "adaptive",
) -> Pattern:
    """``watchpose artoolkit learn``: learn a pattern from a photo or artwork and save it."""
    import cv2

    from plugins.artoolkit.patt import save_patt
    from plugins.artoolkit.pattern import learn_pattern

    if not Path(image_path).is_file():  # before OpenCV, which warns on stderr about it
        raise InputError(f"{image_path}: no such file")
    image = cv2.imread(str(image_path), cv2.IMREAD_COLOR)
    if image is None:
        raise InputError(f"{image_path}: cannot read as an image")
    pattern = learn_pattern(
        image, Path(out).stem, border_ratio, size, index=index, threshold=threshold
    )
    save_patt(pattern, out)
    return pattern
