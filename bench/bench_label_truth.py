"""Label accuracy of a whole collection session on the simulator: every tracked frame's
rig pose against the simulator's truth, and how many of the flipped ones the gates let
into the dataset.

Runs ``watchpose collect`` in-process with one more sink, ``label-trace`` (this module),
which writes one JSON line per tracked frame to ``OUT/trace.jsonl``: frame index,
distance to the rig origin (m), the rig pose's elements and reliability, its camera
position error (mm) and rotation error (``2·acos|⟨q₁,q₂⟩|``, degrees) against
``frame.truth["rigs"][rig]["camera_pose_mcs"]``, the first gate that rejected the frame
and whether it was kept. Both errors are those of the kept sample's label (a rigid change
of frame, MCS → object, leaves them as they are). Then it prints, per shell, the kept
samples' label errors and the frames the reliability gate would have let through
(reliability ≥ ``collect.min_reliability``) that are more than 5° off, and every tracked
frame's error in % of the distance against its predicted σ (``position_std_pct``,
``rotation_std_deg``: the share within 2σ, median σ / median error)::

    .venv/bin/python -m bench.bench_label_truth --out /tmp/labels -- \\
        --config configs/demo.toml --set camera.sim.width=640 --set camera.sim.height=480 \\
        --max-frames 1700 --set collect.object_calibration=runs/demo/object_calibration.json

Everything after ``--`` is ``watchpose collect``'s own flags (``--out`` and the sinks are
set here: ``OUT/dataset``, the dataset sink and this one).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from pathlib import Path
from typing import Any

import numpy as np

from edge import geometry
from edge.host.hookspecs import PluginContext, Registration, hookimpl
from edge.host.registry import PluginHost
from edge.host.session_info import FrameResult, SessionInfo, SessionSummary
from edge.pipeline.goal import true_camera_pose
from edge.types import Frame, Sample

SINK_NAME = "label-trace"
SHELLS_M = (0.5, 1.0, 2.0)
WRONG_DEG = 5.0


class LabelTrace:
    """Writes every tracked frame's pose error against the simulator's truth (see module)."""

    wants_frames = True
    wants_overlay = False
    drop_frames = False  # every frame, or the counts are not the session's

    def __init__(self, ctx: PluginContext, path: str = "") -> None:
        self.path = Path(path)
        self.rig = ""
        self._fh: Any = None

    def open(self, info: SessionInfo) -> None:
        self.rig = info.rig.name if info.rig is not None else ""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "w")  # noqa: SIM115 (closed in close)

    def on_frame(self, frame: Frame, result: FrameResult) -> None:
        rp = result.tracking.rig_pose
        true = true_camera_pose(frame, self.rig)
        if rp is None or true is None:
            return
        cam = rp.camera_pose()
        rec = {
            "frame_index": frame.index,
            "distance_m": float(np.linalg.norm(true.position)),
            "elements": list(rp.elements),
            "reliability": rp.reliability,
            "rotation_std_deg": rp.rotation_std_deg,
            "position_std_pct": getattr(rp, "position_std_pct", math.nan),  # nan: before #29
            "position_error_mm": 1000.0 * geometry.translation_error(cam.position, true.position),
            "rotation_error_deg": geometry.rotation_error_deg(cam.quaternion, true.quaternion),
            "reprojection_error_px": rp.reprojection_error,
            "rejected": result.rejected,
            "kept": result.sample is not None,
        }
        self._fh.write(json.dumps(rec) + "\n")

    def on_sample(self, sample: Sample, frame: Frame) -> None:
        pass

    def close(self, summary: SessionSummary) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


@hookimpl
def watchpose_register_sinks() -> list[Registration]:
    return [Registration(SINK_NAME, LabelTrace, "every tracked frame against the truth")]


def summarise(
    rows: list[dict[str, Any]], min_reliability: float, max_rotation_std_deg: float = math.inf
) -> dict[str, Any]:
    """Per shell (nearest of :data:`SHELLS_M` to the true distance) and overall: the kept
    samples' label errors and the gate-eligible frames (the tracking gate's pose checks:
    reliability ≥ ``min_reliability``, predicted rotation σ ≤ ``max_rotation_std_deg``)
    more than :data:`WRONG_DEG` off."""

    def eligible_pose(r: dict[str, Any]) -> bool:
        std = r.get("rotation_std_deg")
        vague = std is not None and math.isfinite(std) and std > max_rotation_std_deg
        return r["reliability"] >= min_reliability and not vague

    def stats(group: list[dict[str, Any]]) -> dict[str, Any]:
        kept = [r for r in group if r["kept"]]
        pos = [r["position_error_mm"] for r in kept]
        rot = [r["rotation_error_deg"] for r in kept]
        eligible = [r for r in group if eligible_pose(r)]
        out: dict[str, Any] = {
            "tracked": len(group),
            "kept": len(kept),
            "eligible": len(eligible),
            "eligible_wrong": sum(r["rotation_error_deg"] > WRONG_DEG for r in eligible),
            "kept_wrong": sum(r > WRONG_DEG for r in rot),
        }
        if kept:
            out |= {
                "position_mm": {"median": statistics.median(pos), "mean": statistics.fmean(pos),
                                "max": max(pos)},
                "rotation_deg": {"median": statistics.median(rot), "mean": statistics.fmean(rot),
                                 "max": max(rot)},
            }  # fmt: skip
        out |= calibration(group)
        return out

    def shell(r: dict[str, Any]) -> float:
        return min(SHELLS_M, key=lambda s: abs(s - r["distance_m"]))

    per = {f"{s:g}m": stats([r for r in rows if shell(r) == s]) for s in SHELLS_M}
    return {"all": stats(rows), "shells": per, "min_reliability": min_reliability,
            "max_rotation_std_deg": max_rotation_std_deg}  # fmt: skip


def calibration(group: list[dict[str, Any]]) -> dict[str, Any]:
    """Every tracked frame's error against its predicted σ (issue 29): camera position
    error in % of the distance (median, p95, max), the share within 2 ``position_std_pct``
    and of the rotation errors within 2 ``rotation_std_deg``, and median σ / median error
    (goal: 90–99 % within 2σ, the ratio ≤ 2). Frames without a σ (traces from before
    issue 29) are left out of the σ figures."""
    pct = [100 * r["position_error_mm"] / 1000 / max(r["distance_m"], 1e-9) for r in group]
    if not pct:
        return {}
    out: dict[str, Any] = {"position_pct": {
        "median": float(np.median(pct)), "p95": float(np.percentile(pct, 95)),
        "max": float(np.max(pct))}}  # fmt: skip
    with_sigma = [(p, r) for p, r in zip(pct, group, strict=True)
                  if math.isfinite(r.get("position_std_pct", math.nan))]  # fmt: skip
    if with_sigma:
        e = np.array([p for p, _ in with_sigma])
        sp = np.array([r["position_std_pct"] for _, r in with_sigma])
        q = np.array([r["rotation_error_deg"] for _, r in with_sigma])
        sq = np.array([r["rotation_std_deg"] for _, r in with_sigma])
        out |= {
            "position_within_2sigma": float(np.mean(e <= 2 * sp)),
            "rotation_within_2sigma": float(np.mean(q <= 2 * sq)),
            "position_sigma_over_error": float(np.median(sp) / max(float(np.median(e)), 1e-12)),
            "rotation_sigma_over_error": float(np.median(sq) / max(float(np.median(q)), 1e-12)),
        }
    return out


def _print(summary: dict[str, Any]) -> None:
    print(f"{'shell':>6} {'tracked':>8} {'kept':>5} {'pos mean/median/max mm':>24} "
          f"{'rot mean/max °':>15} {'kept >5°':>9} {'eligible >5°':>13}")  # fmt: skip
    for name, s in [*summary["shells"].items(), ("all", summary["all"])]:
        p, q = s.get("position_mm"), s.get("rotation_deg")
        pos = f"{p['mean']:.1f} / {p['median']:.1f} / {p['max']:.0f}" if p else "-"
        rot = f"{q['mean']:.2f} / {q['max']:.1f}" if q else "-"
        print(f"{name:>6} {s['tracked']:>8} {s['kept']:>5} {pos:>24} {rot:>15} "
              f"{s['kept_wrong']:>9} {s['eligible_wrong']:>7} of {s['eligible']}")  # fmt: skip
    print(f"{'shell':>6} {'tracked: position % median/p95/max':>36} {'in 2σ pos/rot':>14} "
          f"{'median σ/err pos/rot':>21}")  # fmt: skip
    for name, s in [*summary["shells"].items(), ("all", summary["all"])]:
        p = s.get("position_pct")
        if p is None:
            continue
        cal = (f"{s['position_within_2sigma']:.2f} / {s['rotation_within_2sigma']:.2f}"
               if "position_within_2sigma" in s else "-")  # fmt: skip
        ratio = (f"{s['position_sigma_over_error']:.2f} / {s['rotation_sigma_over_error']:.2f}"
                 if "position_sigma_over_error" in s else "-")  # fmt: skip
        print(f"{name:>6} {p['median']:>14.3f} / {p['p95']:.3f} / {p['max']:.2f} {cal:>14} "
              f"{ratio:>21}")  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ours, collect_args = (
        (argv[: argv.index("--")], argv[argv.index("--") + 1 :]) if "--" in argv else (argv, [])
    )
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, required=True, help="folder for the dataset and trace")
    ap.add_argument("--json", action="store_true", help="print the summary as JSON")
    args = ap.parse_args(ours)

    from edge.cli.app import setup_logging
    from edge.cli.new_object import command
    from edge.errors import WatchPoseError

    setup_logging("info")  # the session's progress lines, as `watchpose collect` prints them
    trace = args.out / "trace.jsonl"
    host = PluginHost()
    host.register(sys.modules[__name__], name=SINK_NAME)
    argv_collect = ["collect", *collect_args, "--out", str(args.out / "dataset"),
                    "--sink", "dataset", "--sink", SINK_NAME, "--no-live-view",
                    "--set", f"sink.{SINK_NAME}.path={trace}"]  # fmt: skip
    try:
        command(argparse.Namespace(host=host), argv_collect)
    except WatchPoseError as exc:
        print(f"bench_label_truth: {exc}", file=sys.stderr)
        return 2
    rows = [json.loads(line) for line in trace.read_text().splitlines()]
    manifest = json.loads((args.out / "dataset" / "manifest.json").read_text())
    gates = manifest["gates"]
    summary = summarise(rows, float(gates["min_reliability"]),
                        float(gates.get("max_rotation_std_deg", math.inf)))  # fmt: skip
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        _print(summary)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
