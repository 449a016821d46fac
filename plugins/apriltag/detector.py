"""One ``pupil_apriltags.Detector`` per process, shared by every tracker and thread.

``pupil_apriltags`` is known to abort the whole process when a second ``Detector`` is
created after a first one has detected tags (the C library's global state is not meant
for several detectors). So this module creates exactly one, lazily, and every user goes
through :func:`shared_detector`:

* **families** are added to that one detector as they are asked for
  (``apriltag_detector_add_family_bits``, never removed; the binding's constructor adds
  only the first family of its ``families`` string) and detections of families a caller
  did not ask for are dropped from its results. Large families are loaded with one
  correctable bit instead of two (:func:`bits_corrected`): with two, tagCustom48h12's
  decode table alone takes 4.5 GB;
* **parameters** (``nthreads``, ``quad_decimate``, ``quad_sigma``, ``refine_edges``,
  ``decode_sharpening``) are plain fields of the C detector struct: they are set from the
  caller's :class:`DetectorParams` under the lock before each call, so two trackers with
  different settings can share the detector. (This also works around the binding
  truncating ``decode_sharpening`` to an integer.)

Every detection call holds one lock: the C detector is not re-entrant.

Corner order: the library returns the quad corners counter-clockwise in the image,
starting at the corner that is bottom-left in the library's own tag image
(``apriltag_to_image``). This project reads tags upright the way OpenCV draws its
``DICT_APRILTAG_*`` dictionaries, which is the library's image turned by 180° (see
:meth:`plugins.apriltag.families.TagLayout.upright`); in that reading the library's
corners are TR, TL, BL, BR, so :data:`CORNER_ORDER` picks them as TL, TR, BR, BL.
Coordinates are shifted by :data:`PIXEL_OFFSET` onto OpenCV's pixel-centre convention.
"""

from __future__ import annotations

import atexit
import ctypes
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np

from edge import InputError
from plugins.apriltag.families import check_family, layout

# Index into the library's 4 corners for TL, TR, BR, BL of the upright (OpenCV) reading.
CORNER_ORDER = (1, 0, 3, 2)
MAX_BITS_CORRECTED = 2
# AprilTag puts pixel (0, 0)'s centre at (0.5, 0.5); OpenCV (and this project) at (0, 0).
# Measured on exactly warped tags: corners are off by (+0.50, +0.50) px on average
# without this shift, within 0.03 px with it.
PIXEL_OFFSET = 0.5
# The quick-decode table holds ncodes · (1 + n + n(n−1)/2) entries of 16 bytes for 2
# correctable bits of an n-bit family: 4.5 GB for tagCustom48h12 (measured RSS). Above
# this many entries a family is loaded with 1 correctable bit instead (0.8 M entries).
MAX_DECODE_ENTRIES = 4_000_000
BOOTSTRAP_FAMILY = "tag16h5"


def bits_corrected(family: str) -> int:
    """Correctable bit errors the shared detector loads ``family`` with (2 or 1)."""
    lay = layout(family)
    n = lay.nbits
    two = lay.ncodes * (1 + n + n * (n - 1) // 2)
    return MAX_BITS_CORRECTED if two <= MAX_DECODE_ENTRIES else 1


@dataclass(frozen=True)
class DetectorParams:
    """Settings of one ``apriltag_detector_detect`` call (AprilTag 3 meanings).

    ``quad_decimate``: quads are found on an image decimated by this factor (decoding is
    at full resolution); ``quad_sigma``: Gaussian blur (px) of the segmentation image;
    ``refine_edges``: snap quad edges to strong gradients; ``decode_sharpening``:
    sharpening of the sampled bits; ``nthreads``: worker threads.
    """

    nthreads: int = 1
    quad_decimate: float = 1.0
    quad_sigma: float = 0.0
    refine_edges: bool = True
    decode_sharpening: float = 0.25


@dataclass(frozen=True)
class TagDetection:
    """One decoded tag. ``corners`` are the detected border quad's corners in pixels
    (4×2, TL, TR, BR, BL in the upright reading; OpenCV pixel centres). ``hamming`` is
    the number of corrected bit errors, ``decision_margin`` the mean distance of the
    bits' intensities from the threshold (grey levels)."""

    family: str
    tag_id: int
    hamming: int
    decision_margin: float
    corners: np.ndarray
    center: np.ndarray


class SharedDetector:
    """The process-wide detector. Get it with :func:`shared_detector`."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._det: Any = None  # pupil_apriltags.Detector (no type hints), created on first use
        self._families: list[str] = []
        self.created = 0  # how many pupil Detectors this process made (always ≤ 1)
        self._released = False

    @property
    def families(self) -> tuple[str, ...]:
        """Families loaded into the detector so far."""
        return tuple(self._families)

    def _ensure(self, families: tuple[str, ...]) -> None:
        # caller holds the lock
        from pupil_apriltags.bindings import _ApriltagFamily

        if self._released:
            raise InputError("the AprilTag detector was released at interpreter exit")

        if self._det is None:
            from pupil_apriltags import Detector

            # The constructor loads its family with 2 correctable bits, which for the large
            # families costs gigabytes; so start with tiny tag16h5 and swap it out below.
            self._det = Detector(families=BOOTSTRAP_FAMILY, nthreads=1, quad_decimate=1.0)
            self.created += 1
            self._det.libc.apriltag_detector_remove_family.restype = None
            self._det.libc.apriltag_detector_remove_family(
                self._det.tag_detector_ptr, self._det.tag_families[BOOTSTRAP_FAMILY]
            )
        libc = self._det.libc
        for name in families:
            if name in self._families:
                continue
            fam = self._det.tag_families.get(name)
            if fam is None:
                create = getattr(libc, f"{name}_create")
                create.restype = ctypes.POINTER(_ApriltagFamily)
                fam = create()
                # pupil's Detector.__del__ destroys every family in this dict by name.
                self._det.tag_families[name] = fam
            libc.apriltag_detector_add_family_bits.restype = None
            libc.apriltag_detector_add_family_bits(
                self._det.tag_detector_ptr, fam, bits_corrected(name)
            )
            self._families.append(name)

    def release(self) -> None:
        """Free the C detector and its families (registered with :mod:`atexit`).

        The binding's own ``Detector.__del__`` destroys the families *before* the
        detector, and ``apriltag_detector_destroy`` then touches the freed families (a
        use-after-free that crashes at exit or corrupts the heap); here the detector goes
        first and the binding's destructor is disarmed. No detection may follow.
        """
        with self._lock:
            det = self._det
            if det is None or det.tag_detector_ptr is None:
                return
            libc = det.libc
            libc.apriltag_detector_destroy.restype = None
            libc.apriltag_detector_destroy(det.tag_detector_ptr)
            det.tag_detector_ptr = None
            for name, fam in det.tag_families.items():
                destroy = getattr(libc, f"{name}_destroy")
                destroy.restype = None
                destroy(fam)
            det.tag_families = {}
            self._families.clear()
            self._released = True

    def add_families(self, families: tuple[str, ...]) -> None:
        """Load ``families`` (validated names) now rather than on the first detection;
        large families (tagCustom48h12, tagStandard52h13) take a while to index."""
        fams = tuple(check_family(f) for f in families)
        with self._lock:
            self._ensure(fams)

    def _configure(self, p: DetectorParams) -> None:
        c = self._det.tag_detector_ptr.contents
        c.nthreads = int(p.nthreads)
        c.quad_decimate = float(p.quad_decimate)
        c.quad_sigma = float(p.quad_sigma)
        c.refine_edges = int(bool(p.refine_edges))
        c.decode_sharpening = float(p.decode_sharpening)

    def detect_raw(
        self,
        gray: np.ndarray,
        families: tuple[str, ...],
        params: DetectorParams,
        camera_params: tuple[float, float, float, float] | None = None,
        tag_size: float | None = None,
    ) -> list[Any]:
        """The library's own ``Detector.detect(gray)`` result (pupil ``Detection`` list),
        all loaded families included; for benchmarks against the raw call. With
        ``camera_params`` (fx, fy, cx, cy in the library's pixel convention) and
        ``tag_size`` (metres) the library also poses every tag (``pose_R``, ``pose_t``)."""
        gray = _check_gray(gray)
        families = tuple(check_family(f) for f in families)
        with self._lock:
            self._ensure(families)
            self._configure(params)
            found: list[Any] = (
                self._det.detect(gray)
                if camera_params is None
                else self._det.detect(gray, True, camera_params, tag_size)
            )
            return found

    def detect(
        self, gray: np.ndarray, families: tuple[str, ...], params: DetectorParams
    ) -> list[TagDetection]:
        """Every tag of ``families`` in ``gray`` (H×W uint8), corners in upright order."""
        wanted = set(families)
        out = []
        for d in self.detect_raw(gray, families, params):
            fam = d.tag_family.decode() if isinstance(d.tag_family, bytes) else str(d.tag_family)
            if fam not in wanted:
                continue
            corners = np.asarray(d.corners, dtype=np.float64)[list(CORNER_ORDER)] - PIXEL_OFFSET
            out.append(
                TagDetection(
                    family=fam,
                    tag_id=int(d.tag_id),
                    hamming=int(d.hamming),
                    decision_margin=float(d.decision_margin),
                    corners=corners,
                    center=np.asarray(d.center, dtype=np.float64) - PIXEL_OFFSET,
                )
            )
        return out


def _check_gray(gray: np.ndarray) -> np.ndarray:
    if not isinstance(gray, np.ndarray) or gray.ndim != 2 or gray.dtype != np.uint8:
        shape = getattr(gray, "shape", None)
        dtype = getattr(gray, "dtype", type(gray).__name__)
        raise InputError(f"AprilTag detector needs an H×W uint8 grey image, got {shape} {dtype}")
    if gray.shape[0] < 8 or gray.shape[1] < 8:
        raise InputError(f"AprilTag detector: image {gray.shape} is too small")
    return np.ascontiguousarray(gray)


_SHARED = SharedDetector()
atexit.register(_SHARED.release)


def shared_detector() -> SharedDetector:
    """The one detector of this process."""
    return _SHARED
