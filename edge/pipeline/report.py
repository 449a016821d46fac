"""The new-object run's report, from what its stages left in the work folder.

:func:`build_report` reads the artefacts (nothing is recomputed that a stage already
measured) and :func:`write_report` writes ``report.json`` and ``report.md``:

* **stages** — status, attempts, seconds (interrupted attempts included), the time from
  the command's start to the registered model, and the slowest stage before it (the one
  to make faster next);
* **calibration** — the object calibration's error against the simulator's truth;
* **collection** — frames, end reason, coverage and kept samples per shell;
* **images** — samples kept, images after post-processing;
* **labels** — tracked labels against the simulator's truth per shell (mm, degrees);
* **training** — epochs, seconds, the validation error of the last epoch;
* **heldout** — the registered model through onnxruntime on random views never used in
  training, without and with the marker: the paper's figures, the mean-pose baseline,
  and **weak spots**: the error per shell × azimuth sector of the ball (object frame,
  azimuth from its +x axis), with each cell marked inside or outside the collection's
  region;
* **live** — the live error against the tracked marker, the model's latency and rate;
* **goals** — the issue's goals (≤ 30 min to a registered model, ≤ 20 mm and ≤ 3° mean on
  held-out views, ≥ 30 frames/s) with the measured value and measured/goal.

Lengths in millimetres, angles in degrees, times in seconds.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from edge import geometry
from edge.collection.balls import shell_key
from edge.collection.object_calibration import ObjectCalibration
from edge.collection.processor import CollectConfig
from edge.errors import InputError
from edge.files import read_json, write_json_atomic
from edge.localization.evaluation import load_predictions, summarise
from edge.pipeline.state import RunState
from edge.types import CameraPose

# the stages up to the registered model (the "≤ 30 minutes" is measured on them)
TO_MODEL = ("calibrate", "collect", "map", "postprocess", "train", "register")
# to a localizing map: what the map needs (the entry is registered once the regressor is
# trained, or right after the map with --no-regressor)
TO_MAP = ("calibrate", "collect", "map")
SECTORS = 8  # azimuth sectors of 45°
AT_LEAST = ("model_fps", "heldout_map_confident_share")  # goals met from above
GOALS = {"minutes_to_model": 30.0, "heldout_mean_mm": 20.0, "heldout_mean_deg": 3.0,
         "model_fps": 30.0, "minutes_to_map": 10.0, "heldout_map_confident_share": 0.97,
         "heldout_map_mean_mm": 5.0, "heldout_map_mean_deg": 0.5,
         "heldout_map_max_confident_mm": 50.0, "refined_labels_mean_mm": 1.0}  # fmt: skip


def _stats(values: list[float]) -> dict[str, float]:
    a = np.asarray(values, dtype=np.float64)
    if len(a) == 0:
        return {}
    return {"median": float(np.median(a)), "mean": float(np.mean(a)), "max": float(np.max(a))}


def _jsonl(path: Path) -> list[dict[str, Any]]:
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def stage_times(state: RunState) -> dict[str, Any]:
    stages = {
        name: {"status": st.status, "attempts": st.attempts, "seconds": st.total_seconds,
               "interrupted_seconds": st.interrupted_seconds, "note": st.note}
        for name, st in state.stages.items()
    }  # fmt: skip
    to_model = sum(state.stages[n].total_seconds for n in TO_MODEL if n in state.stages)
    to_map = sum(state.stages[n].total_seconds for n in TO_MAP if n in state.stages)
    slowest = max((n for n in TO_MODEL if n in state.stages),
                  key=lambda n: state.stages[n].total_seconds)  # fmt: skip
    return {"stages": stages, "seconds_to_registered_model": to_model,
            "seconds_to_map": to_map, "slowest_stage_to_model": slowest}  # fmt: skip


def refined_label_accuracy(work: Path) -> dict[str, Any]:
    """The feature map's refined labels against the simulator's truth (``true_pose_mm``
    of the label trace), beside the marker's on the same samples."""
    from edge.dataset import Dataset
    from edge.dataset.labels import read_label_set

    rows = {r["frame_index"]: r for r in _jsonl(work / "label_truth.jsonl") if "true_pose_mm" in r}
    if not rows or not (work / "dataset" / "manifest.json").is_file():
        return {}
    ds = Dataset.open(work / "dataset")
    try:
        refined = read_label_set(ds, "refined")
    except InputError:
        return {}
    out: dict[str, list[float]] = {"marker_mm": [], "refined_mm": [], "marker_deg": [],
                                   "refined_deg": []}  # fmt: skip
    for s in ds.samples():
        truth = rows.get(s.frame_index)
        pose = refined.get(s.index)
        if truth is None or pose is None:
            continue
        t = np.asarray(truth["true_pose_mm"], dtype=np.float64)
        for kind, p in (("marker", s.pose), ("refined", pose)):
            v = p.as_vector("mm")
            out[f"{kind}_mm"].append(float(np.linalg.norm(v[:3] - t[:3])))
            out[f"{kind}_deg"].append(geometry.rotation_error_deg(v[3:], t[3:]))
    if not out["marker_mm"]:
        return {}
    return {k: {"n": len(v), "mean": float(np.mean(v)), "median": float(np.median(v)),
                "max": float(np.max(v))} for k, v in out.items()}  # fmt: skip


def label_accuracy(path: Path) -> dict[str, Any]:
    """Per shell and overall: the tracked labels' errors against the truth."""
    rows = _jsonl(path)
    if not rows:
        return {}
    out: dict[str, Any] = {"all": _label_stats(rows)}
    for key in sorted({shell_key(r["shell_m"]) for r in rows if r.get("shell_m")}):
        out[key] = _label_stats([r for r in rows if r.get("shell_m") and
                                 shell_key(r["shell_m"]) == key])  # fmt: skip
    return out


def _label_stats(rows: list[dict[str, Any]]) -> dict[str, Any]:
    return {"n": len(rows),
            "position_mm": _stats([r["position_error_mm"] for r in rows]),
            "rotation_deg": _stats([r["rotation_error_deg"] for r in rows])}  # fmt: skip


def weak_spots(truth_mcs_mm: np.ndarray, pos_err: np.ndarray, rot_err: np.ndarray,
               cfg: CollectConfig, cal: ObjectCalibration | None) -> list[dict[str, Any]]:  # fmt: skip
    """Error per shell × azimuth sector of the views (see the module doc), worst first."""
    centre = cal.ball_centre_object if cal is not None else np.asarray(cfg.ball_centre_m)
    balls = cfg.build_balls(centre)
    region = cfg.region_spec()
    cells: dict[tuple[int, int], list[int]] = {}
    inside: dict[tuple[int, int], list[bool]] = {}
    for i, v in enumerate(truth_mcs_mm):
        pose = CameraPose(position=v[:3] / 1000.0, quaternion=v[3:])
        if cal is not None:
            pose = cal.to_object(pose)
        _shell, vp, dist = balls.locate(pose.position)
        shell = balls.nearest_shell(dist)
        az = math.degrees(math.atan2(vp[1], vp[0])) % 360.0
        key = (shell, int(az // (360.0 / SECTORS)))
        cells.setdefault(key, []).append(i)
        inside.setdefault(key, []).append(bool(region.contains(vp[None, :])[0]))
    out = []
    width = 360.0 / SECTORS
    for (shell, sector), idx in cells.items():
        s = summarise(pos_err[idx], rot_err[idx])
        out.append({"shell": shell_key(balls.balls[shell].radius_m),
                    "azimuth_deg": [sector * width, (sector + 1) * width], "n": s.n,
                    "mean_mm": s.mean_mm, "mean_deg": s.mean_deg,
                    "in_region_share": float(np.mean(inside[(shell, sector)]))})  # fmt: skip
    return sorted(out, key=lambda c: -c["mean_mm"])


def heldout(work: Path, cfg: CollectConfig | None, cal: ObjectCalibration | None) -> dict[str, Any]:
    out: dict[str, Any] = {}
    kinds = (("map_without_marker", "eval-map-clean"), ("without_marker", "eval-clean"),
             ("with_marker", "eval-marker"))  # fmt: skip
    for kind, folder in kinds:
        path = work / folder / "predictions.jsonl"
        if not path.is_file():
            continue
        ev, meta = load_predictions(path)
        rep = ev.report()
        rep["views"], rep["localized"] = meta.get("views"), meta.get("localized")
        rep["confident"] = meta.get("confident")
        if meta.get("confident_errors"):  # the feature map's promise: its confident poses
            rep["confident_errors"] = meta["confident_errors"]
        if kind == "without_marker" and cfg is not None:
            pe, re = ev.errors()
            rep["weak_spots"] = weak_spots(ev.truth, pe, re, cfg, cal)
            if cal is not None:  # the views inside the region the collection covered
                flags = _in_region(ev.truth, cfg, cal)
                if flags.any():
                    rep["in_region"] = summarise(pe[flags], re[flags]).to_dict()
        out[kind] = rep
    return out


def _in_region(truth_mcs_mm: np.ndarray, cfg: CollectConfig, cal: ObjectCalibration) -> np.ndarray:
    balls = cfg.build_balls(cal.ball_centre_object)
    region = cfg.region_spec()
    vps = []
    for v in truth_mcs_mm:
        pose = cal.to_object(CameraPose(position=v[:3] / 1000.0, quaternion=v[3:]))
        vps.append(balls.locate(pose.position)[1])
    return np.asarray(region.contains(np.asarray(vps)), dtype=bool)


def live(path: Path) -> dict[str, Any]:
    if not path.is_file():
        return {}
    s = read_json(path, "live summary", InputError)
    loc = s.get("localization") or {}
    lat = (loc.get("latency_ms") or {}).get("median")
    return {"frames": s.get("processed"), "loop_fps": s.get("fps"),
            "live_error": loc.get("live_error"), "latency_ms": loc.get("latency_ms"),
            "sources": loc.get("sources"), "confident": loc.get("confident"),
            "model_fps": 1000.0 / lat if lat else None}  # fmt: skip


def goals(report: dict[str, Any]) -> dict[str, Any]:
    """Each goal: the measured value, the goal, met, measured/goal."""
    held = (report.get("heldout") or {}).get("without_marker", {}).get("model", {})
    held_map = (report.get("heldout") or {}).get("map_without_marker", {})
    mapped = held_map.get("confident_errors") or {}  # the map's goals: its confident poses
    views = held_map.get("views")
    refined = (report.get("refined_labels") or {}).get("refined_mm") or {}
    measured = {
        "minutes_to_model": report["time"]["seconds_to_registered_model"] / 60.0,
        "heldout_mean_mm": (held.get("position_mm") or {}).get("mean"),
        "heldout_mean_deg": (held.get("rotation_deg") or {}).get("mean"),
        "model_fps": (report.get("live") or {}).get("model_fps"),
        "minutes_to_map": report["time"].get("seconds_to_map", 0.0) / 60.0,
        "heldout_map_confident_share": held_map.get("confident", 0) / views if views else None,
        "heldout_map_mean_mm": (mapped.get("position_mm") or {}).get("mean"),
        "heldout_map_mean_deg": (mapped.get("rotation_deg") or {}).get("mean"),
        "heldout_map_max_confident_mm": (mapped.get("position_mm") or {}).get("max"),
        "refined_labels_mean_mm": refined.get("mean"),
    }
    out = {}
    for key, target in GOALS.items():
        value = measured[key]
        if value is None:
            out[key] = {"goal": target, "measured": None, "met": None}
            continue
        met = value >= target if key in AT_LEAST else value <= target
        out[key] = {"goal": target, "measured": value, "met": bool(met),
                    "ratio": value / target}  # fmt: skip
    return out


def build_report(work: Path, state: RunState, registry: Path, name: str) -> dict[str, Any]:
    from edge.dataset import Dataset

    work = Path(work)
    report: dict[str, Any] = {"object_id": name, "work": str(work),
                              "registry_entry": str(Path(registry) / name)}  # fmt: skip
    report["time"] = stage_times(state)
    check = work / "object_calibration.check.json"
    report["calibration"] = read_json(check, "calibration check") if check.is_file() else {}
    coll = work / "collect_summary.json"
    cs = read_json(coll, "collect summary", InputError) if coll.is_file() else {}
    report["collection"] = {k: cs.get(k) for k in ("captured", "processed", "tracked",
                            "accepted", "fps", "duration_s", "end_reason", "goal",
                            "coverage", "kept_per_shell")}  # fmt: skip
    cfg = cal = None
    images: dict[str, Any] = {}
    if (work / "dataset" / "manifest.json").is_file():
        ds = Dataset.open(work / "dataset")
        cfg = CollectConfig(**CollectConfig.recorded(ds.manifest))
        if ds.object_calibration:
            cal = ObjectCalibration.from_dict(ds.object_calibration)
        images["samples_kept"] = len(ds)
    if (work / "train_data" / "manifest.json").is_file():
        images["training_images"] = len(Dataset.open(work / "train_data"))
    report["images"] = images
    report["labels"] = label_accuracy(work / "label_truth.jsonl")
    tj = work / "model" / "training.json"
    if tj.is_file():
        t = read_json(tj, "training.json", InputError)
        tr = t.get("training", {})
        report["training"] = {"epochs": len(t.get("history", [])), "seconds": tr.get("seconds"),
                              "epoch_seconds_median": tr.get("epoch_seconds_median"),
                              "feature_cache_seconds": tr.get("feature_cache_seconds"),
                              "final_epoch": tr.get("final_epoch"),
                              "architecture": t.get("architecture"),
                              "parity_torch_onnxruntime": t.get("parity_torch_onnxruntime")}  # fmt: skip
    report["heldout"] = heldout(work, cfg, cal)
    report["refined_labels"] = refined_label_accuracy(work)
    mr = work / "map_report.json"
    report["map"] = read_json(mr, "map report", InputError) if mr.is_file() else {}
    report["live"] = live(work / "live_summary.json")
    report["live_map"] = live(work / "live_map_summary.json")
    report["goals"] = goals(report)
    return report


# -- writing -------------------------------------------------------------------------------


def collection_end_words(c: dict[str, Any]) -> str:
    """How the collection ended, in plain words: the goal sink's reason when it stopped
    the session (``coverage goal 0.9 reached on every shell``), else the session's own
    (``max_frames 6000 reached``: the frame limit)."""
    goal, end = c.get("goal"), str(c.get("end_reason") or "")
    if goal and goal != "not reached":
        return f"ended: {goal}"
    if end.startswith("max_frames"):
        return f"ended by the frame limit ({end.split()[1]} frames) before the coverage goal"
    return f"ended: {end or 'unknown'} (coverage goal not reached)"


def _f(x: Any, nd: int = 1) -> str:
    return "–" if x is None else f"{x:.{nd}f}"


def markdown(r: dict[str, Any]) -> str:
    """The report for people (the JSON has every figure)."""
    t = r["time"]
    lines = [f"# New object {r['object_id']}: report", "",
             f"Registered entry: `{r['registry_entry']}`; time from the start to the "
             f"feature map {t.get('seconds_to_map', 0.0) / 60:.1f} min, to the registered "
             f"entry {t['seconds_to_registered_model'] / 60:.1f} min (slowest stage: "
             f"{t['slowest_stage_to_model']}).", "",
             "| stage | status | attempts | seconds |", "| --- | --- | ---: | ---: |"]  # fmt: skip
    for name, s in t["stages"].items():
        if name == "report":  # this stage: it is writing these lines
            continue
        note = f" ({s['note']})" if s["note"] else ""
        lines.append(f"| {name} | {s['status']}{note} | {s['attempts']} | {s['seconds']:.1f} |")
    cal = r.get("calibration") or {}
    if cal:
        lines += ["", f"Object calibration against the truth: origin "
                  f"{_f(cal.get('origin_error_mm'), 2)} mm, axes {_f(cal.get('axes_error_deg'), 3)}°."]  # fmt: skip
    c = r["collection"]
    cov, kept = c.get("coverage") or {}, c.get("kept_per_shell") or {}
    lines += ["", f"Collection: {c.get('processed')} frames at {_f(c.get('fps'))} frames/s, "
              f"{collection_end_words(c)}.", "",
              "| shell | coverage | kept | label error median mm / ° |",
              "| --- | ---: | ---: | --- |"]  # fmt: skip
    labels = r.get("labels") or {}
    for key in cov:
        lab = labels.get(key) or {}
        le = (f"{_f(lab['position_mm'].get('median'), 2)} / "
              f"{_f(lab['rotation_deg'].get('median'), 3)}") if lab else "–"  # fmt: skip
        lines.append(f"| {key} | {cov[key]:.0%} | {kept.get(key, 0)} | {le} |")
    rl = r.get("refined_labels") or {}
    if rl:
        lines += ["", "Labels against the truth, the marker's and the map's refined ones "
                  f"({rl['marker_mm']['n']} samples): mean {_f(rl['marker_mm']['mean'], 2)} → "
                  f"{_f(rl['refined_mm']['mean'], 2)} mm, max {_f(rl['marker_mm']['max'], 1)} → "
                  f"{_f(rl['refined_mm']['max'], 1)} mm; rotation mean "
                  f"{_f(rl['marker_deg']['mean'], 3)} → {_f(rl['refined_deg']['mean'], 3)}°."]  # fmt: skip
    im = r.get("images") or {}
    lines += ["", f"Images: {im.get('samples_kept')} samples kept, "
              f"{im.get('training_images')} training images after post-processing."]  # fmt: skip
    h = r.get("heldout") or {}
    if h:
        lines += ["", "| held-out random views 0.5–2 m | n | mean mm | mean ° | median mm | "
                  "median ° |", "| --- | ---: | ---: | ---: | ---: | ---: |"]  # fmt: skip

        rows = [(_heldout_label(k, v), v["model"]) for k, v in h.items()]
        if "in_region" in h.get("without_marker", {}):
            rows.append(("regressor, without marker, inside the collected region",
                         h["without_marker"]["in_region"]))  # fmt: skip
        if "mean_pose_baseline" in h.get("without_marker", {}):
            rows.append(("mean-pose baseline", h["without_marker"]["mean_pose_baseline"]))
        for label, m in rows:
            lines.append(f"| {label} | {m['n']} | {_f(m['position_mm']['mean'])} | "
                         f"{_f(m['rotation_deg']['mean'], 2)} | {_f(m['position_mm']['median'])} "
                         f"| {_f(m['rotation_deg']['median'], 2)} |")  # fmt: skip
        weak = h.get("without_marker", {}).get("weak_spots") or []
        if weak:
            lines += ["", "Where the model is weak (held-out views without the marker, per shell "
                      "and azimuth sector of the ball, worst first):", "",
                      "| shell | azimuth ° | n | mean mm | mean ° | in collected region |",
                      "| --- | --- | ---: | ---: | ---: | ---: |"]  # fmt: skip
            for w in weak:
                a0, a1 = w["azimuth_deg"]
                lines.append(f"| {w['shell']} | {a0:.0f}–{a1:.0f} | {w['n']} | "
                             f"{_f(w['mean_mm'])} | {_f(w['mean_deg'], 2)} | "
                             f"{w['in_region_share']:.0%} |")  # fmt: skip
    for title, key in (("Live check, feature map", "live_map"), ("Live check, regressor", "live")):
        lines += _live_lines(title, r.get(key) or {})
    lines += ["", "| goal | target | measured | met | measured / target |",
              "| --- | ---: | ---: | --- | ---: |"]  # fmt: skip
    for key, g in r["goals"].items():
        met = "–" if g["met"] is None else ("yes" if g["met"] else "**no**")
        lines.append(f"| {key} | {g['goal']:g} | {_f(g['measured'], 2)} | {met} | "
                     f"{_f(g.get('ratio'), 2)} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def _heldout_label(kind: str, rep: dict[str, Any]) -> str:
    if kind.startswith("map_"):
        ce = (rep.get("confident_errors") or {}).get("position_mm") or {}
        sure = f": mean {_f(ce.get('mean'))}, max {_f(ce.get('max'))} mm" if ce else ""
        return (f"feature map, {kind[4:].replace('_', ' ')} (a pose for {rep.get('localized')}"
                f" of {rep.get('views')}, {rep.get('confident')} confident{sure}; the rest "
                "the regressor's)")  # fmt: skip
    return f"regressor, {kind.replace('_', ' ')}"


def _live_lines(title: str, lv: dict[str, Any]) -> list[str]:
    lines: list[str] = []
    if lv:
        err: dict[str, Any] = lv.get("live_error") or {}
        pos, rot = err.get("position_mm") or {}, err.get("rotation_deg") or {}
        lines += ["", f"{title}: {lv.get('frames')} frames, marker tracked on "
                  f"{err.get('frames')}; live error mean {_f(pos.get('mean'))} mm, "
                  f"{_f(rot.get('mean'), 2)}° (median {_f(pos.get('median'))} mm, "
                  f"{_f(rot.get('median'), 2)}°); model latency median "
                  f"{_f((lv.get('latency_ms') or {}).get('median'))} ms = "
                  f"{_f(lv.get('model_fps'))} frames/s; whole loop {_f(lv.get('loop_fps'))} "
                  "frames/s."]  # fmt: skip
    return lines


def write_report(work: Path, report: dict[str, Any]) -> dict[str, Path]:
    work = Path(work)
    paths = {"json": work / "report.json", "markdown": work / "report.md"}
    write_json_atomic(paths["json"], report)
    tmp = work / ".tmp-report.md"
    tmp.write_text(markdown(report))
    tmp.replace(paths["markdown"])
    return paths
