"""One raw sample → its post-processed outputs: the marker inpainted, then the
augmentations of :mod:`edge.postprocess.augment`.

The paper's counts by default: the inpainted image itself, then every image rotated
about the optical axis by each of ``rotations_deg`` and, for each, zoomed to each of
``zoom_steps`` distances evenly inside the sample's shell interval — for a 1.0 m sample
of the 0.5/1/2 m shells the distances 0.6, 0.7, 0.8 and 0.9 m (the interval from the
next smaller shell, split in ``zoom_steps + 1``; the smallest shell's interval starts at
its lower shell bound). 1 + 4 × 4 = 17 images per sample. A zoom above ``max_zoom`` is
left out (its label error grows as ``1 − 1/s``, see the augment module).

:func:`process_sample` is pure: the same sample, image bytes and settings give the same
output bytes in any process on any machine (no clocks, no global random state; random
photometric changes are drawn from ``(seed, sample index, variant)``), which is what
makes the batch engine's local and Ray runs identical.
"""

from __future__ import annotations

import hashlib
import json
import math
import zlib
from dataclasses import asdict, dataclass, field
from typing import Any

import cv2
import numpy as np

from edge.dataset import (
    IMAGE_EXTENSIONS,
    DatasetRecord,
    ball_centre,
    decode_image,
    decode_record,
    encode_record,
    frame_to_mcs,
    image_name,
)
from edge.errors import ConfigError, InputError
from edge.postprocess.augment import (
    Photometric,
    View,
    augment,
    object_depth,
    photometric,
    zoom_for_distance,
)
from edge.postprocess.exemplar import ExemplarSettings
from edge.postprocess.inpaint import InpaintSettings, inpaint
from edge.postprocess.mask import MaskSettings, cam_from_mcs, marker_mask
from edge.rig import Rig
from edge.types import Intrinsics

SETTINGS_FORMAT = "watchpose-postprocess/1"


@dataclass(frozen=True)
class PostprocessSettings:
    """What a post-processing run does; recorded in the output's manifest.

    ``rotations_deg`` about the optical axis (positive = counter-clockwise on screen);
    ``zoom_steps`` distances per shell interval; ``zoom_mode`` ``"pose"`` (intrinsics
    kept, camera moved forward; the paper's) or ``"focal"`` (pose kept, focal scaled,
    exact); ``max_zoom``; ``zoom_ranges_m`` per shell key (``"1.0"``) the distances
    ``[from, to]`` the zooms imitate (filled from the dataset's shells by the CLI);
    ``photometric``: brightness/contrast/white-balance changes on every augmented
    image; ``border`` fill of the rotation's corners; ``image_format`` / ``jpeg_quality``
    of the outputs; ``seed`` of the photometric draws.
    """

    inpaint: InpaintSettings = field(default_factory=InpaintSettings)
    mask: MaskSettings = field(default_factory=MaskSettings)
    rotations_deg: tuple[float, ...] = (-10.0, -5.0, 5.0, 10.0)
    zoom_steps: int = 4
    zoom_mode: str = "pose"
    max_zoom: float = 1.7
    zoom_ranges_m: dict[str, tuple[float, float]] = field(default_factory=dict)
    photometric: bool = False
    border: str = "reflect"
    image_format: str = "jpeg"
    jpeg_quality: int = 90
    seed: int = 0

    def __post_init__(self) -> None:
        if self.zoom_steps < 0:
            raise ConfigError(f"--zooms must be >= 0, got {self.zoom_steps}")
        if self.zoom_mode not in ("pose", "focal"):
            raise ConfigError(f"--zoom-mode must be 'pose' or 'focal', got {self.zoom_mode!r}")
        if not self.max_zoom >= 1.0:
            raise ConfigError(f"--max-zoom must be >= 1, got {self.max_zoom}")
        if self.image_format not in IMAGE_EXTENSIONS:
            raise ConfigError(
                f"--image-format must be one of {sorted(IMAGE_EXTENSIONS)}, got {self.image_format!r}"
            )
        if not 1 <= self.jpeg_quality <= 100:
            raise ConfigError(f"--jpeg-quality must be 1..100, got {self.jpeg_quality}")
        if self.border not in ("reflect", "constant"):
            raise ConfigError(f"--border must be 'reflect' or 'constant', got {self.border!r}")

    @property
    def slots(self) -> int:
        """Output indices reserved per source sample: ``1 + rotations × zooms`` (each at
        least 1); output index = source position × slots + slot."""
        return 1 + max(1, len(self.rotations_deg)) * max(1, self.zoom_steps)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["format"] = SETTINGS_FORMAT
        d["rotations_deg"] = list(self.rotations_deg)
        d["zoom_ranges_m"] = {k: list(v) for k, v in sorted(self.zoom_ranges_m.items())}
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PostprocessSettings:
        d = {k: v for k, v in d.items() if k != "format"}
        ip = dict(d.pop("inpaint"))
        ip["exemplar"] = ExemplarSettings(**ip["exemplar"])
        return cls(
            inpaint=InpaintSettings(**ip),
            mask=MaskSettings(**d.pop("mask")),
            rotations_deg=tuple(d.pop("rotations_deg")),
            zoom_ranges_m={
                k: (float(v[0]), float(v[1])) for k, v in d.pop("zoom_ranges_m").items()
            },
            **d,
        )

    def digest(self) -> str:
        """SHA-256 of the settings' canonical JSON (a resumed run must match it)."""
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()


@dataclass(frozen=True)
class Context:
    """What every task needs besides its sample: settings and the source's manifest."""

    settings: PostprocessSettings
    manifest: dict[str, Any]

    @property
    def intrinsics(self) -> Intrinsics:
        k = self.manifest.get("intrinsics")
        if k is None:
            raise InputError("the dataset's manifest has no intrinsics: cannot post-process")
        return Intrinsics.from_dict(k)

    @property
    def rig(self) -> Rig:
        r = self.manifest.get("rig")
        if r is None:
            raise InputError("the dataset's manifest has no rig: the marker cannot be located")
        return Rig.from_dict(r, source="manifest rig")


@dataclass
class Variant:
    """One output of a sample: its slot, rotation, zoom and imitated distance."""

    slot: int
    angle_deg: float = 0.0
    zoom: float = 1.0
    target_m: float | None = None


def variants(ctx: Context, rec: DatasetRecord, depth_m: float, distance_m: float) -> list[Variant]:
    """The outputs of one sample: slot 0 is the inpainted image, slot
    ``1 + i·n + j`` rotation ``i`` with zoom ``j`` (``n`` = ``max(1, zoom_steps)``).
    Zooms that cannot be made (target not nearer than the sample, object behind the
    camera, zoom above ``max_zoom``) leave their slot empty; a sample whose shell has no
    zoom interval gets one unzoomed image per rotation."""
    s = ctx.settings
    out = [Variant(0)]
    angles = list(s.rotations_deg) or [0.0]
    n = max(1, s.zoom_steps)
    key = None if rec.sample.shell_m is None else _shell_key(rec.sample.shell_m)
    targets: list[float] | None = None
    if s.zoom_steps and key in s.zoom_ranges_m:
        lo, hi = s.zoom_ranges_m[key]
        targets = [lo + j * (hi - lo) / (s.zoom_steps + 1) for j in range(1, s.zoom_steps + 1)]
    for i, angle in enumerate(angles):
        for j in range(n):
            slot = 1 + i * n + j
            target = None if targets is None else targets[j]
            zoom = 1.0
            if target is None and j > 0:
                continue
            if target is not None:
                if not (0 < target < distance_m and depth_m > 0):
                    continue
                zoom = zoom_for_distance(distance_m, target, depth_m)
                if not math.isfinite(zoom) or zoom > s.max_zoom:
                    continue
            if angle == 0.0 and zoom == 1.0:
                continue
            out.append(Variant(slot, float(angle), float(zoom), target))
    return out


def _shell_key(radius_m: float) -> str:
    return f"{float(radius_m):g}"


@dataclass
class TaskResult:
    """What a task returns to the driver: files to write and their journal lines."""

    position: int
    files: list[tuple[str, bytes]]
    records: list[dict[str, Any]]
    mask_px: int


def encode(image: np.ndarray, settings: PostprocessSettings) -> bytes:
    ext = IMAGE_EXTENSIONS[settings.image_format]
    params = (
        [cv2.IMWRITE_JPEG_QUALITY, settings.jpeg_quality]
        if settings.image_format == "jpeg"
        else [cv2.IMWRITE_PNG_COMPRESSION, 1]
    )
    ok, buf = cv2.imencode(ext, image, params)
    if not ok:
        raise InputError(f"cannot encode a {image.shape} image as {settings.image_format}")
    return buf.tobytes()


def process_sample(ctx: Context, position: int, record: dict[str, Any], data: bytes) -> TaskResult:
    """Inpaint and augment one sample (``record``: its journal object; ``data``: its
    image file). Returns the encoded outputs and their journal objects."""
    s = ctx.settings
    unit = ctx.manifest["pose_unit"]
    rec = decode_record(record, unit)
    image = decode_image(data)
    if image is None:
        raise InputError(f"image of sample {rec.index} does not decode")
    K = ctx.intrinsics
    R_mf, t_mf = frame_to_mcs(ctx.manifest, rec.sample.pose_frame)
    R_cm, t_cm = cam_from_mcs(rec.sample.pose, R_mf, t_mf)
    extra = _finite(rec.sample.reprojection_error) + _finite(
        rec.sample.motion.get("motion_blur_px", 0.0)
    )
    mask = marker_mask(K, ctx.rig, R_cm, t_cm, s.mask, extra_px=extra)
    clean = inpaint(image, mask, s.inpaint, K, (R_cm, t_cm))
    centre = ball_centre(ctx.manifest, rec.sample.pose_frame)
    depth = object_depth(rec.sample.pose, centre)
    distance = float(np.linalg.norm(rec.sample.pose.position - centre))
    view = View(clean, K, rec.sample.pose)
    files: list[tuple[str, bytes]] = []
    records: list[dict[str, Any]] = []
    for v in variants(ctx, rec, depth, distance):
        out = view
        if v.slot:
            out = augment(view, v.angle_deg, v.zoom, s.zoom_mode, depth, s.border)
        photo = None
        if v.slot and s.photometric:
            rng = np.random.default_rng([s.seed, rec.index, v.slot])
            photo = Photometric.draw(rng)
            out = photometric(out, photo)
        index = position * s.slots + v.slot
        name = image_name(index, s.image_format)
        blob = encode(out.image, s)
        sample = rec.sample
        moved = out.pose
        viewpoint = moved.position - centre
        norm = float(np.linalg.norm(viewpoint))
        new = type(sample)(
            frame_index=sample.frame_index,
            t_ns=sample.t_ns,
            pose=moved,
            pose_frame=sample.pose_frame,
            shell_m=sample.shell_m,
            viewpoint=viewpoint / norm if norm > 0 else sample.viewpoint,
            tracker=sample.tracker,
            elements=sample.elements,
            reprojection_error=sample.reprojection_error,
            reliability=sample.reliability,
            blur=sample.blur,
            motion=dict(sample.motion),
        )
        obj = encode_record(
            new,
            index=index,
            image=name,
            session_id=rec.session_id,
            pose_unit=unit,
            nbytes=len(blob),
            crc32=zlib.crc32(blob),
        )
        obj["derived"] = {
            "source_index": rec.index,
            "source_image": rec.image,
            "inpaint": s.inpaint.method,
            "rotation_deg": v.angle_deg,
            "zoom": v.zoom,
            "zoom_mode": s.zoom_mode if v.zoom != 1.0 else None,
            "imitated_distance_m": v.target_m,
            "object_depth_m": depth,
            "photometric": None if photo is None else photo.to_dict(),
        }
        if out.intrinsics is not K:
            obj["intrinsics"] = out.intrinsics.to_dict()
        files.append((name, blob))
        records.append(obj)
    return TaskResult(position, files, records, int(np.count_nonzero(mask)))


def _finite(x: float) -> float:
    return float(x) if x is not None and math.isfinite(float(x)) else 0.0
