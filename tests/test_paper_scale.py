"""The paper-scale experiment's parts (bench/paper_scale.py): skip, schema, the pieces.

No part is run for real here (each takes tens of minutes); the driver is checked with a
tiny runner, and the geometry it relies on (Umeyama, the traditional pick) on exact data.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bench import paper_scale
from edge import geometry


def test_parts_listed() -> None:
    assert paper_scale.PARTS == [
        "pump-sets", "pump-sfm", "pump-regressor", "pump-map",
        "narrow-bay-sets", "narrow-bay-sfm", "narrow-bay-regressor", "narrow-bay-map", "report",
    ]  # fmt: skip


def test_part_writes_schema_then_skips(tmp_path: Path) -> None:
    calls: list[str] = []

    def runner(part: str, out: Path, settings: dict[str, Any]) -> dict[str, Any]:
        calls.append(part)
        return {"kept": 3, "out": str(out), "settings": settings}

    kw: dict[str, Any] = {"results": tmp_path, "runner": runner, "argv": ["--part", "pump-sets"]}
    path = paper_scale.run_part("pump-sets", tmp_path / "runs", settings={"lam": 0.1}, **kw)
    assert path == tmp_path / "paper-pump-sets.json"
    doc = json.loads(path.read_text())
    assert set(doc) == {"part", "scale", "commit", "command", "settings", "seconds", "load",
                        "finished_utc", "results"}  # fmt: skip
    assert doc["part"] == "pump-sets" and doc["scale"] == "paper"
    assert doc["command"].endswith("bench.bench_paper_experiment --part pump-sets")
    assert doc["settings"] == {"lam": 0.1} and doc["results"]["kept"] == 3
    assert doc["seconds"] >= 0 and len(doc["load"]["before"]) == 3 and doc["load"]["cpus"] >= 1
    # exists: skipped, the file untouched
    before = path.read_bytes()
    assert paper_scale.run_part("pump-sets", tmp_path / "runs", **kw) is None
    assert calls == ["pump-sets"] and path.read_bytes() == before
    # --force: run again
    assert paper_scale.run_part("pump-sets", tmp_path / "runs", force=True, **kw) == path
    assert calls == ["pump-sets", "pump-sets"]


def test_umeyama_recovers_similarity() -> None:
    rng = np.random.default_rng(0)
    src = rng.normal(size=(40, 3))
    R = geometry.rodrigues([0.3, -0.7, 1.1])
    t = np.array([0.2, -1.0, 3.0])
    s, R_hat, t_hat = paper_scale.umeyama(src, 0.37 * (R @ src.T).T + t)
    assert s == pytest.approx(0.37, rel=1e-12)
    np.testing.assert_allclose(R_hat, R, atol=1e-12)
    np.testing.assert_allclose(t_hat, t, atol=1e-12)


def test_robust_similarity_ignores_flipped_marker_poses() -> None:
    rng = np.random.default_rng(1)
    src = rng.normal(size=(50, 3))
    R = geometry.rodrigues([-0.2, 0.4, 2.0])
    dst = 2.5 * (R @ src.T).T + np.array([1.0, 0.0, -0.5]) + rng.normal(scale=0.002, size=(50, 3))
    dst[[3, 17, 40]] += np.array([3.0, -1.0, 0.5])  # three poses metres off
    s, R_hat, _, keep = paper_scale.robust_similarity(src, dst)
    assert keep.sum() == 47 and not keep[[3, 17, 40]].any()
    assert s == pytest.approx(2.5, rel=1e-3)
    assert geometry.rotation_error_deg_matrices(R_hat, R) < 0.1


def test_traditional_pick_uniform_and_bounded() -> None:
    pick = paper_scale.traditional_pick(2250, 1800)
    assert len(pick) == 1800 == len(set(pick.tolist()))
    assert pick[0] == 0 and pick[-1] == 2249
    with pytest.raises(ValueError):
        paper_scale.traditional_pick(10, 11)


def test_labels_hash_is_order_and_value_sensitive() -> None:
    a, b = np.arange(7.0), np.arange(7.0) + 1e-6
    h = paper_scale.sha256_rows
    assert h([a, b]) == h([a.copy(), b.copy()])
    assert h([a, b]) != h([b, a]) and h([a]) != h([b])


def _summary(mm: float, deg: float) -> dict[str, Any]:
    return {"n": 200, "position_mm": {"median": mm, "mean": mm},
            "rotation_deg": {"median": deg, "mean": deg},
            "within": {"10mm_1deg": 0.0, "20mm_2deg": 0.25, "50mm_5deg": 0.5}}  # fmt: skip


def test_report_tables_and_ratios(tmp_path: Path) -> None:
    runs = {name: {"test_clean": {"model": _summary(mm, deg)},
                   "test_marker": {"model": _summary(mm + 1, deg + 1)}}
            for name, mm, deg in (("traditional_sfm", 300.0, 6.0), ("watchpose", 100.0, 2.0),
                                  ("watchpose_with_marker", 120.0, 3.0))}  # fmt: skip
    doc = {"seconds": 12.0, "load": {"before": [1.0, 1.0, 1.0], "after": [2.0, 2.0, 2.0]},
           "results": {"runs": runs}}  # fmt: skip
    (tmp_path / "paper-pump-regressor.json").write_text(json.dumps(doc))
    lines = paper_scale.report(tmp_path)
    assert "| pump | regressor | 12 | 1.0 → 2.0 |" in lines
    assert "| WatchPose | 200 | 100.0 | 2.00 | 100.0 | 2.00 | 0 % | 25 % | 50 % |" in lines
    assert "| with / with | 200 | 121.0 | 4.00 | 121.0 | 4.00 | 0 % | 25 % | 50 % |" in lines
    ratio = [x for x in lines if "traditional / WatchPose" in x]
    assert ratio == ["\npump, original: traditional / WatchPose mean error 3.00× location, "
                     "3.00× orientation (paper 4.7×, 3.9×)"]  # fmt: skip
    assert not any("Table 4" in x for x in lines)  # no augmented run: no table


def test_missing_sets_regenerated_and_checked(tmp_path: Path, monkeypatch: Any) -> None:
    """A later part regenerates missing sets with the committed settings and refuses sets
    whose labels differ from the committed ones."""
    spec = paper_scale.OBJECTS["pump"]
    committed = {"settings": {"target": 60},
                 "results": {k: {"labels_sha256": "abc"} for k in ("watchpose", "traditional", "test")}}  # fmt: skip
    (tmp_path / "paper-pump-sets.json").write_text(json.dumps(committed))
    seen: list[dict[str, Any]] = []

    def fake_sets(s: Any, out: Path, settings: dict[str, Any]) -> dict[str, Any]:
        seen.append(settings)
        return {k: {"labels_sha256": sha} for k, sha in
                (("watchpose", "abc"), ("traditional", "abc"), ("test", hashes.pop(0)))}  # fmt: skip

    hashes = ["abc", "other"]
    monkeypatch.setattr(paper_scale, "part_sets", fake_sets)
    paper_scale.ensure_sets(spec, tmp_path / "runs", tmp_path)  # same labels: fine
    with pytest.raises(RuntimeError, match="test labels differ"):
        paper_scale.ensure_sets(spec, tmp_path / "runs", tmp_path)
    assert seen == [{"target": 60}, {"target": 60}]
    # present: nothing regenerated
    d = tmp_path / "runs" / "pump"
    for f in ("watchpose/manifest.json", "watchpose-truth.jsonl", "traditional/manifest.json",
              "test/manifest.json"):  # fmt: skip
        (d / f).parent.mkdir(parents=True, exist_ok=True)
        (d / f).write_text("{}")
    paper_scale.ensure_sets(spec, tmp_path / "runs", tmp_path)
    assert len(seen) == 2


def test_runs_split_into_pieces_merged_by_report(tmp_path: Path) -> None:
    def runner(part: str, out: Path, settings: dict[str, Any]) -> dict[str, Any]:
        return {"runs": {name: {"test_clean": {"model": _summary(mm, 2.0)}}
                         for name, mm in (("traditional_sfm", 300.0), ("watchpose", 100.0))
                         if name in settings["runs"]}}  # fmt: skip

    for run in ("watchpose", "traditional_sfm"):
        path = paper_scale.run_part("pump-regressor", tmp_path, settings={"runs": [run]},
                                    results=tmp_path, runner=runner)  # fmt: skip
        assert path == tmp_path / f"paper-pump-regressor.{run}.json"
    # a piece done is skipped
    assert paper_scale.run_part("pump-regressor", tmp_path, settings={"runs": ["watchpose"]},
                                results=tmp_path, runner=runner) is None  # fmt: skip
    merged = paper_scale.load_part("pump-regressor", tmp_path)
    assert merged is not None and set(merged["results"]["runs"]) == {"traditional_sfm", "watchpose"}
    assert any("3.00× location" in x for x in paper_scale.report(tmp_path))
