"""Pattern unwarping, sampling, zero-mean normalised correlation matching and learning.

The marker's interior inside the black border — the central ``border_ratio`` of its side
(ARToolKit's *pattern ratio*: inner width / outer width, default 0.5) — is unwarped through
the homography of the quad's corners, sampled on a ``size × size`` grid (each cell the mean
of ``oversample²`` bilinear samples, like ``arPattGetImage2``), and compared with every
orientation of every pattern by zero-mean normalised correlation (ZNCC, ARToolKit's
``arPattGetID``: colour over the B, G, R planes, or mono over their mean).

Corner convention: a quad's corners ``c[0..3]`` are taken as the marker's TL, TR, BR, BL
when sampling, so a sample equals orientation ``h`` of a pattern (orientation 0 turned
counter-clockwise by ``h · 90°``) exactly when the marker's true TL is ``c[(−h) mod 4]``:
:func:`upright_corners` returns ``numpy.roll(c, h, axis=0)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import cv2
import numpy as np

from edge import ConfigError, InputError
from plugins.artoolkit.detect import Quad, detect_quads
from plugins.artoolkit.patt import DEFAULT_PATTERN_SIZE, Pattern

DEFAULT_BORDER_RATIO = 0.5
DEFAULT_OVERSAMPLE = 4
# A sample whose grey standard deviation is below this (levels of 255) is a flat patch, not
# a pattern; ARToolKit rejects such candidates as "low contrast" before matching.
MIN_SAMPLE_STD = 8.0


def check_border_ratio(ratio: float, where: str = "artoolkit border_ratio") -> float:
    """Pattern ratio must be in (0, 1): inner width over outer width."""
    if not 0.0 < float(ratio) < 1.0:
        raise ConfigError(f"{where}: {ratio} must be between 0 and 1 (ARToolKit default 0.5)")
    return float(ratio)


def pattern_homography(corners: np.ndarray, border_ratio: float, out_px: int) -> np.ndarray:
    """3×3 homography from the pixel grid of an ``out_px × out_px`` unwarped pattern image to
    the image, for a quad whose corners ``corners`` (4×2 px) are read as TL, TR, BR, BL."""
    unit = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=np.float32)
    H_marker = cv2.getPerspectiveTransform(unit, np.asarray(corners, dtype=np.float32))
    r = border_ratio
    off = (1.0 - r) / 2.0 + r * 0.5 / out_px
    A = np.array([[r / out_px, 0.0, off], [0.0, r / out_px, off], [0.0, 0.0, 1.0]])
    return cast("np.ndarray", H_marker @ A)


def sample_pattern(
    image: np.ndarray,
    corners: np.ndarray,
    border_ratio: float = DEFAULT_BORDER_RATIO,
    size: int = DEFAULT_PATTERN_SIZE,
    oversample: int = DEFAULT_OVERSAMPLE,
) -> np.ndarray:
    """The unwarped pattern, float32 ``size × size`` (grey image) or ``size × size × 3``
    (BGR image), grey levels 0–255."""
    S = size * oversample
    H = pattern_homography(corners, border_ratio, S)
    patch = cv2.warpPerspective(
        image,
        H,
        (S, S),
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_REPLICATE,
    )
    if oversample > 1:
        patch = cv2.resize(patch, (size, size), interpolation=cv2.INTER_AREA)
    return patch.astype(np.float32)


def upright_corners(corners: np.ndarray, orientation: int) -> np.ndarray:
    """Corners reordered to the marker's own TL, TR, BR, BL for a sample that matched
    pattern orientation ``orientation`` (see module docstring)."""
    return np.roll(np.asarray(corners, dtype=np.float64), orientation, axis=0)


@dataclass(frozen=True)
class Match:
    """Best match of one sample: pattern index and name, orientation 0–3, ZNCC confidence
    in [−1, 1], and the runner-up confidence of any *other* pattern (−1 if none)."""

    index: int
    name: str
    orientation: int
    confidence: float
    second_confidence: float


class PatternMatcher:
    """ZNCC against every orientation of every pattern, as one matrix product.

    ``mono=True`` matches grey (mean of B, G, R) — ARToolKit's ``AR_TEMPLATE_MATCHING_MONO``
    — and is what grey frames always use; ``mono=False`` matches the three planes.
    """

    def __init__(self, patterns: Sequence[Pattern], mono: bool = False) -> None:
        if not patterns:
            raise ConfigError("artoolkit: no patterns to match")
        sizes = {p.size for p in patterns}
        if len(sizes) != 1:
            raise ConfigError(f"artoolkit: patterns of different resolutions {sorted(sizes)}")
        self.patterns = list(patterns)
        self.size = sizes.pop()
        self.mono = mono
        rots = np.stack([p.rotations for p in patterns]).astype(np.float64)  # P×4×3×N×N
        self._colour = self._normalise(rots.reshape(len(patterns) * 4, -1))
        self._gray = self._normalise(rots.mean(axis=2).reshape(len(patterns) * 4, -1))

    @staticmethod
    def _normalise(rows: np.ndarray) -> np.ndarray:
        rows = rows - rows.mean(axis=1, keepdims=True)
        norm = np.linalg.norm(rows, axis=1, keepdims=True)
        return cast("np.ndarray", rows / np.maximum(norm, 1e-9))

    def correlations(self, sample: np.ndarray) -> np.ndarray | None:
        """ZNCC of ``sample`` with every (pattern, orientation): array P×4, or None for a
        flat (low contrast) sample."""
        s = np.asarray(sample, dtype=np.float64)
        if s.shape[:2] != (self.size, self.size):
            raise InputError(f"sample is {s.shape}, patterns are {self.size}×{self.size}")
        grey = s if s.ndim == 2 else s.mean(axis=2)
        if grey.std() < MIN_SAMPLE_STD:
            return None
        if s.ndim == 3 and not self.mono:
            v = np.moveaxis(s, -1, 0).ravel()
            T = self._colour
        else:
            v = grey.ravel()
            T = self._gray
        v = v - v.mean()
        v /= max(float(np.linalg.norm(v)), 1e-9)
        return cast("np.ndarray | None", (T @ v).reshape(len(self.patterns), 4))

    def match(self, sample: np.ndarray) -> Match | None:
        """The best (pattern, orientation) for ``sample``; None for a flat sample."""
        cc = self.correlations(sample)
        if cc is None:
            return None
        flat = int(np.argmax(cc))
        p, h = divmod(flat, 4)
        best_per_pattern = cc.max(axis=1)
        others = np.delete(best_per_pattern, p)
        return Match(
            index=p,
            name=self.patterns[p].name,
            orientation=h,
            confidence=float(cc[p, h]),
            second_confidence=float(others.max()) if others.size else -1.0,
        )


def zncc(a: np.ndarray, b: np.ndarray) -> float:
    """Zero-mean normalised correlation of two equally shaped arrays, in [−1, 1]."""
    x = np.asarray(a, dtype=np.float64).ravel()
    y = np.asarray(b, dtype=np.float64).ravel()
    x = x - x.mean()
    y = y - y.mean()
    d = float(np.linalg.norm(x) * np.linalg.norm(y))
    return float(x @ y / d) if d > 0 else 0.0


def _start_top_left(corners: np.ndarray) -> np.ndarray:
    """Clockwise corners rolled so that the first is nearest the image's top-left."""
    k = int(np.argmin(corners[:, 0] + corners[:, 1]))
    return np.roll(corners, -k, axis=0)


def learn_pattern(
    image: np.ndarray,
    name: str,
    border_ratio: float = DEFAULT_BORDER_RATIO,
    size: int = DEFAULT_PATTERN_SIZE,
    corners: np.ndarray | None = None,
    index: int = 0,
    threshold: str | int = "adaptive",
) -> Pattern:
    """Learn a pattern from an image of the printed marker, held upright.

    The marker quad is ``corners`` (4×2 px, TL, TR, BR, BL) if given, else the dark quad
    ``index`` in order of area (0 = the largest; 1 = the next, e.g. the small marker of a
    Nestmarker); its TL is taken as the corner nearest the image's top-left. The interior inside ``border_ratio`` is sampled at ``size``² (B,
    G, R; a grey image gives three equal planes) and the four orientations are its exact
    90° turns, as ``arPattSave`` stores them. Raises :class:`InputError` if no quad is found.
    """
    check_border_ratio(border_ratio)
    if size < 4:
        raise ConfigError(f"pattern size (--size) must be ≥ 4 cells, got {size}")
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim not in (2, 3):
        raise InputError(
            f"learn_pattern: need a uint8 grey or BGR image, got {img.dtype} {img.shape}"
        )
    if img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    if corners is None:
        gray = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        quads: list[Quad] = detect_quads(gray, threshold=threshold)
        if not quads:
            raise InputError("learn_pattern: no dark square marker found in the image")
        if not 0 <= index < len(quads):
            raise InputError(
                f"learn_pattern: asked for dark square {index} (0 = largest) but the image "
                f"holds {len(quads)}"
            )
        quad = quads[index]
        c = _start_top_left(quad.corners)
    else:
        c = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    sample = sample_pattern(img, c, border_ratio, size)
    return Pattern.from_upright(name, sample)
