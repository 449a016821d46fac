"""What the frame loop tells plugins about a session, and what it reports at the end."""

from __future__ import annotations

import collections
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from edge.types import Alert, Intrinsics, NavigationHint, Sample, Tracking

if TYPE_CHECKING:
    from edge.rig import Rig


@dataclass
class SessionInfo:
    """Handed to ``watchpose_session_started`` and to every sink's ``open``."""

    session_id: str
    started_unix_s: float
    camera: str
    tracker: str | None
    sinks: list[str]
    intrinsics: Intrinsics | None
    rig: Rig | None
    out_dir: Path | None
    config: dict[str, Any]
    resume: bool = False
    motion_source: str | None = None


@dataclass
class FrameResult:
    """What the processor made of one frame; sinks with ``wants_frames`` receive it.

    ``rejected`` names the first gate that refused the frame (None when kept or when no
    collection logic runs); ``overlay`` is the AR view drawn on the frame, if any;
    ``state`` is the processor's session state for views, drawn with the overlay (only when
    a sink takes the frame): plain JSON-able values and read-only numpy arrays that later
    frames do not change (the collection's: counts, coverage per shell, λ, ρ, paused, the
    balls' targets and kept viewpoints; see ``CollectionProcessor.view_state``);
    ``overlay_complete`` is False when the overlay lacks part of what the processor draws
    (a localization frame without the marker: no truth box), so that a still picks a
    frame that shows it all.
    """

    tracking: Tracking
    sample: Sample | None = None
    rejected: str | None = None
    overlay: np.ndarray | None = None
    hint: NavigationHint | None = None
    alerts: list[Alert] = field(default_factory=list)
    metrics: dict[str, float] = field(default_factory=dict)
    state: dict[str, Any] = field(default_factory=dict)
    overlay_complete: bool = True


@dataclass
class SessionSummary:
    """Counters of one session. Invariant: ``captured == processed + dropped``."""

    session_id: str
    end_reason: str = "running"
    captured: int = 0
    processed: int = 0
    dropped: int = 0
    tracked: int = 0
    accepted: int = 0
    rejected: collections.Counter[str] = field(default_factory=collections.Counter)
    sink_frames_dropped: dict[str, int] = field(default_factory=dict)
    # per sink that failed to take some kept samples: how many it did take (a dataset
    # sink stopped by a full disk stores fewer than the gates accepted)
    sink_samples_stored: dict[str, int] = field(default_factory=dict)
    plugin_errors: dict[str, int] = field(default_factory=dict)
    duration_s: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)
    keeps_samples: bool = True  # the processor's: without, the report has no "kept"

    @property
    def fps(self) -> float:
        return self.processed / self.duration_s if self.duration_s > 0 else 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "session_id": self.session_id,
            "end_reason": self.end_reason,
            "captured": self.captured,
            "processed": self.processed,
            "dropped": self.dropped,
            "tracked": self.tracked,
            "accepted": self.accepted,
            "rejected": dict(self.rejected),
            "sink_frames_dropped": dict(self.sink_frames_dropped),
            "sink_samples_stored": dict(self.sink_samples_stored),
            "plugin_errors": dict(self.plugin_errors),
            "duration_s": round(self.duration_s, 3),
            "fps": round(self.fps, 2),
            **self.extra,
        }

    def kept_words(self) -> str:
        """``kept 4``, or, when a sink stored fewer than the gates accepted, what it
        stored: ``kept 2 (4 passed the gates; sink 'dataset' stored 2)``."""
        if not self.sink_samples_stored:
            return f"kept {self.accepted}"
        least = min(self.sink_samples_stored.values())
        stored = ", ".join(f"sink '{k}' stored {v}" for k, v in self.sink_samples_stored.items())
        return f"kept {least} ({self.accepted} passed the gates; {stored})"

    def lines(self) -> list[str]:
        """A short human-readable report."""
        out = [
            f"session {self.session_id} ended: {self.end_reason}",
            f"  frames: captured {self.captured}, processed {self.processed}, "
            f"dropped {self.dropped} ({self.fps:.1f} fps over {self.duration_s:.1f} s)",
            f"  tracked {self.tracked}" + (f", {self.kept_words()}" if self.keeps_samples else ""),
        ]
        if self.rejected:
            reasons = ", ".join(f"{k} {v}" for k, v in self.rejected.most_common())
            out.append(f"  rejected: {reasons}")
        if any(self.sink_frames_dropped.values()):
            out.append(f"  frames dropped by slow sinks: {self.sink_frames_dropped}")
        if self.plugin_errors:
            out.append(f"  plugin errors: {self.plugin_errors}")
        for k, v in self.extra.items():
            out.append(f"  {k}: {_readable(v)}")
        return out


def _readable(value: Any) -> str:
    """A summary value for people: nested tables as ``key value`` pairs, floats to 4
    significant digits (the JSON summary keeps every digit)."""
    if isinstance(value, dict):
        return ", ".join(
            f"{k} ({_readable(v)})" if isinstance(v, dict) else f"{k} {_readable(v)}"
            for k, v in value.items()
        )
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_readable(v) for v in value) + "]"
    return str(value)
