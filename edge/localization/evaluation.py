"""Pose-regression errors the way the paper reports them (Tables 2 and 4).

* position error: Euclidean distance in millimetres;
* rotation error: ``2·acos|⟨q₁,q₂⟩|`` in degrees, computed in float64 on normalised
  quaternions (q and −q are the same rotation);
* per set: median and mean of both, and the share of views within 10 mm/1°, 20 mm/2°
  and 50 mm/5° (both conditions at once);
* the trivial baseline: always predict the training set's mean pose (mean position,
  average rotation = principal eigenvector of ``Σ q qᵀ``, Markley et al. 2007).

Predictions are saved as JSON lines (:func:`save_predictions`) so that every figure can be
recomputed from the file alone (:func:`load_predictions`, ``watchpose eval --predictions``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from edge.errors import InputError
from edge.files import write_bytes_atomic, write_text_atomic

THRESHOLDS = ((10.0, 1.0), (20.0, 2.0), (50.0, 5.0))  # (mm, degrees)
PREDICTIONS_FORMAT = "watchpose-predictions/1"


def position_errors_mm(pred: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Per-row Euclidean distance of N×3 (or N×7) positions, both in millimetres."""
    p = np.asarray(pred, dtype=np.float64)[:, :3]
    t = np.asarray(truth, dtype=np.float64)[:, :3]
    return cast("np.ndarray", np.linalg.norm(p - t, axis=1))


def rotation_errors_deg(pred: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Per-row ``2·acos|⟨q₁,q₂⟩|`` in degrees of N×4 quaternions (or the last 4 columns of
    N×7 poses), float64, each quaternion normalised first."""
    a = np.asarray(pred, dtype=np.float64)[:, -4:]
    b = np.asarray(truth, dtype=np.float64)[:, -4:]
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    b = b / np.linalg.norm(b, axis=1, keepdims=True)
    d = np.clip(np.abs(np.sum(a * b, axis=1)), 0.0, 1.0)
    return cast("np.ndarray", np.degrees(2.0 * np.arccos(d)))


def mean_pose(poses: np.ndarray) -> np.ndarray:
    """The mean pose of N×7 ``[x, y, z, qw, qx, qy, qz]``: mean position and the average
    rotation (principal eigenvector of ``Σ q qᵀ``, sign-independent), ``w ≥ 0``."""
    p = np.asarray(poses, dtype=np.float64)
    if len(p) == 0:
        raise InputError("mean pose of an empty set")
    q = p[:, 3:] / np.linalg.norm(p[:, 3:], axis=1, keepdims=True)
    _, vecs = np.linalg.eigh(q.T @ q)
    qm = vecs[:, -1]
    if qm[0] < 0:
        qm = -qm
    return np.concatenate([p[:, :3].mean(axis=0), qm])


@dataclass(frozen=True)
class ErrorSummary:
    """Median and mean errors of one set and the shares within :data:`THRESHOLDS`."""

    n: int
    median_mm: float
    mean_mm: float
    median_deg: float
    mean_deg: float
    within: tuple[float, ...]  # share of views within each (mm, deg) threshold pair

    def to_dict(self) -> dict[str, Any]:
        return {
            "n": self.n,
            "position_mm": {"median": self.median_mm, "mean": self.mean_mm},
            "rotation_deg": {"median": self.median_deg, "mean": self.mean_deg},
            "within": {f"{mm:g}mm_{deg:g}deg": s for (mm, deg), s in zip(THRESHOLDS, self.within)},
        }


def summarise(pos_mm: np.ndarray, rot_deg: np.ndarray) -> ErrorSummary:
    """Figures of one set of per-view errors (millimetres, degrees)."""
    pos = np.asarray(pos_mm, dtype=np.float64)
    rot = np.asarray(rot_deg, dtype=np.float64)
    if len(pos) == 0 or len(pos) != len(rot):
        raise InputError(f"cannot summarise {len(pos)} position and {len(rot)} rotation errors")
    within = tuple(float(np.mean((pos <= mm) & (rot <= deg))) for mm, deg in THRESHOLDS)
    return ErrorSummary(
        n=len(pos),
        median_mm=float(np.median(pos)),
        mean_mm=float(np.mean(pos)),
        median_deg=float(np.median(rot)),
        mean_deg=float(np.mean(rot)),
        within=within,
    )


@dataclass
class Evaluation:
    """A model's predictions on one labelled set, with the mean-pose baseline beside it.

    Poses are N×7 with positions in millimetres. ``baseline_pose`` is the training set's
    mean pose (from the model's metadata), or None when unknown.
    """

    truth: np.ndarray
    pred: np.ndarray
    baseline_pose: np.ndarray | None = None
    names: list[str] | None = None

    def errors(self) -> tuple[np.ndarray, np.ndarray]:
        return position_errors_mm(self.pred, self.truth), rotation_errors_deg(self.pred, self.truth)

    def summary(self) -> ErrorSummary:
        return summarise(*self.errors())

    def baseline_errors(self) -> tuple[np.ndarray, np.ndarray] | None:
        if self.baseline_pose is None:
            return None
        base = np.broadcast_to(np.asarray(self.baseline_pose, dtype=np.float64), self.truth.shape)
        return position_errors_mm(base, self.truth), rotation_errors_deg(base, self.truth)

    def baseline_summary(self) -> ErrorSummary | None:
        errs = self.baseline_errors()
        return None if errs is None else summarise(*errs)

    def report(self) -> dict[str, Any]:
        """Model and baseline figures, and how many times better the model is (means)."""
        model = self.summary()
        out: dict[str, Any] = {"model": model.to_dict()}
        base = self.baseline_summary()
        if base is not None:
            out["mean_pose_baseline"] = base.to_dict()
            out["better_than_baseline"] = {
                "position_mean": _ratio(base.mean_mm, model.mean_mm),
                "rotation_mean": _ratio(base.mean_deg, model.mean_deg),
            }
        return out


def _ratio(a: float, b: float) -> float:
    return float(a / b) if b > 0 else math.inf


def table_rows(rows: Sequence[tuple[str, ErrorSummary]]) -> list[str]:
    """A Markdown table like the paper's Tables 2 and 4 (plus medians and shares)."""
    head = "| set | n | mean mm | mean ° | median mm | median ° | " + " | ".join(
        f"≤{mm:g} mm/{deg:g}°" for mm, deg in THRESHOLDS
    )
    lines = [head + " |", "|" + " --- |" * (6 + len(THRESHOLDS))]
    for name, s in rows:
        shares = " | ".join(f"{v:.0%}" for v in s.within)
        lines.append(
            f"| {name} | {s.n} | {s.mean_mm:.1f} | {s.mean_deg:.2f} | {s.median_mm:.1f} | "
            f"{s.median_deg:.2f} | {shares} |"
        )
    return lines


# -- saved predictions ---------------------------------------------------------------


def save_predictions(path: str | Path, ev: Evaluation, meta: dict[str, Any]) -> Path:
    """Write ``ev`` as JSON lines: a header object (format, units, ``meta``, baseline) and
    one object per view (``name``, ``truth``, ``pred``: 7-vectors, mm and unit quaternions
    w-first camera-to-world)."""
    path = Path(path)
    head = {
        "format": PREDICTIONS_FORMAT,
        "units": {"position": "mm", "orientation": "unit quaternion w, x, y, z (camera-to-world)"},
        "baseline_mean_pose": None
        if ev.baseline_pose is None
        else [float(v) for v in ev.baseline_pose],
        **meta,
    }
    names = ev.names or [str(i) for i in range(len(ev.truth))]
    lines = [json.dumps(head)]
    for name, t, p in zip(names, ev.truth, ev.pred):
        row = {"name": name, "truth": [float(v) for v in t], "pred": [float(v) for v in p]}
        lines.append(json.dumps(row))
    return write_text_atomic(path, "\n".join(lines) + "\n")


def load_predictions(path: str | Path) -> tuple[Evaluation, dict[str, Any]]:
    """Read a file written by :func:`save_predictions`; :class:`InputError` if it is not one."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise InputError(f"predictions {path}: cannot read: {exc.strerror}") from exc
    except UnicodeDecodeError:
        raise InputError(f"predictions {path}: not a predictions file (not UTF-8 text)") from None
    try:
        head, rows = _parse_predictions(text.splitlines())
    except (ValueError, RecursionError) as exc:  # json's errors are ValueErrors
        raise InputError(f"predictions {path}: not a predictions file: {exc}") from None
    base = head.get("baseline_mean_pose")
    ev = Evaluation(
        truth=np.array([r["truth"] for r in rows], dtype=np.float64).reshape(-1, 7),
        pred=np.array([r["pred"] for r in rows], dtype=np.float64).reshape(-1, 7),
        baseline_pose=None if base is None else np.asarray(base, dtype=np.float64),
        names=[str(r.get("name", i)) for i, r in enumerate(rows)],
    )
    return ev, head


def _pose7(v: Any) -> bool:
    """Seven finite JSON numbers (no strings, no booleans)."""
    return (
        isinstance(v, list)
        and len(v) == 7
        and all(
            isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) for x in v
        )
    )


def _parse_predictions(lines: list[str]) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The header and rows of a predictions file, validated; ``ValueError`` naming the
    first problem (line numbers 1-based)."""
    if not lines:
        raise ValueError("empty")
    head = json.loads(lines[0])
    if not isinstance(head, dict) or head.get("format") != PREDICTIONS_FORMAT:
        found = head.get("format") if isinstance(head, dict) else type(head).__name__
        raise ValueError(f"format {found!r}, expected {PREDICTIONS_FORMAT!r}")
    base = head.get("baseline_mean_pose")
    if base is not None and not _pose7(base):
        raise ValueError("line 1: baseline_mean_pose must be null or 7 numbers")
    rows = []
    for lineno, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        row = json.loads(line)
        if not isinstance(row, dict) or not _pose7(row.get("truth")) or not _pose7(row.get("pred")):
            raise ValueError(f"line {lineno}: needs 'truth' and 'pred', 7 numbers each")
        rows.append(row)
    if not rows:
        raise ValueError("no predictions")
    return head, rows


# -- CDF plot ------------------------------------------------------------------------


def cdf_plot(
    path: str | Path,
    curves: Sequence[tuple[str, np.ndarray, np.ndarray]],
    size: tuple[int, int] = (900, 380),
) -> Path:
    """Error CDFs as a PNG: position (mm, log axis) left, rotation (degrees, log axis)
    right; one line per ``(label, position errors, rotation errors)``."""
    import cv2

    w, h = size
    img = np.full((h, w, 3), 255, np.uint8)
    colours = [(200, 80, 0), (0, 0, 200), (0, 150, 0), (150, 0, 150), (0, 140, 200)]
    panels = [("position error (mm)", 1.0, 1000.0, 1), ("rotation error (deg)", 0.1, 100.0, 2)]
    pw = w // 2
    for k, (title, lo, hi, col) in enumerate(panels):
        x0, x1 = k * pw + 50, (k + 1) * pw - 15
        y0, y1 = 30, h - 45
        cv2.rectangle(img, (x0, y0), (x1, y1), (0, 0, 0), 1)
        for dec in range(int(math.log10(lo)), int(math.log10(hi)) + 1):
            x = x0 + (x1 - x0) * (dec - math.log10(lo)) / (math.log10(hi) - math.log10(lo))
            cv2.line(img, (int(x), y0), (int(x), y1), (220, 220, 220), 1)
            cv2.putText(img, f"{10.0**dec:g}", (int(x) - 10, y1 + 16),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)  # fmt: skip
        for frac in (0.25, 0.5, 0.75, 1.0):
            y = y1 - (y1 - y0) * frac
            cv2.line(img, (x0, int(y)), (x1, int(y)), (220, 220, 220), 1)
            cv2.putText(img, f"{frac:.2f}", (x0 - 40, int(y) + 4),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)  # fmt: skip
        cv2.putText(img, title, (x0 + 5, h - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1,
                    cv2.LINE_AA)  # fmt: skip
        for i, (label, pos, rot) in enumerate(curves):
            e = np.sort(np.asarray(pos if col == 1 else rot, dtype=np.float64))
            if len(e) == 0:
                continue
            share = np.arange(1, len(e) + 1) / len(e)
            lx = (np.log10(np.clip(e, lo, hi)) - math.log10(lo)) / (math.log10(hi) - math.log10(lo))
            pts = np.stack([x0 + lx * (x1 - x0), y1 - share * (y1 - y0)], axis=1)
            colour = colours[i % len(colours)]
            cv2.polylines(img, [np.rint(pts).astype(np.int32)], False, colour, 2, cv2.LINE_AA)
            if k == 0:
                cv2.putText(img, label, (x0 + 8, y0 + 18 + 18 * i), cv2.FONT_HERSHEY_SIMPLEX,
                            0.45, colour, 1, cv2.LINE_AA)  # fmt: skip
    path = Path(path)
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise InputError(f"cannot encode the CDF plot {path}")
    return write_bytes_atomic(path, buf.tobytes())
