"""The shipped entry's feature map: built from a **marker-labelled collection** on the
simulator's ``pump-room`` scene (the labels a user's collection would have, not the
simulator's truth), then attached to ``models/registry/pump-room/`` (``map/`` beside
``model.onnx``, every file in the card's list, the commands and the dataset's hash in the
card's ``map_build``)::

    .venv/bin/python -m models.build_shipped --map-only     # collect + map + attach

The collection and the map are made by the ``watchpose`` commands themselves, in child
processes (``models/`` reaches the host only through its commands).
"""

from __future__ import annotations

import hashlib
import json
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from edge.files import write_json_atomic
from edge.localization import CARD_NAME, card_files

# the collection: the guided operator on pump-room, as the README's main job collects
# (configs/pump-room-map.toml: its seed, the balls around the scene's reference point)
CONFIG = Path(__file__).resolve().parents[1] / "configs" / "pump-room-map.toml"
COLLECT_FRAMES = 3000


def _watchpose(argv: list[str]) -> None:
    cmd = [sys.executable, "-m", "edge.cli", "--log-level", "warning", *argv]
    print("$ watchpose " + " ".join(shlex.quote(a) for a in argv), flush=True)
    subprocess.run(cmd, check=True)


def dataset_sha256(dataset: Path) -> str:
    """SHA-256 of the dataset's journal (its labels and the images' CRCs)."""
    return hashlib.sha256((dataset / "samples.jsonl").read_bytes()).hexdigest()


def collect_argv(dataset: Path, scene: str, frames: int) -> list[str]:
    return ["collect", "--config", str(CONFIG), "--scene", scene, "--out", str(dataset),
            "--max-frames", str(frames)]  # fmt: skip


def attach_map(entry: Path, work: Path, scene: str, frames: int = COLLECT_FRAMES) -> dict[str, Any]:
    """Collect (unless ``work/dataset`` holds it already), build the map, copy it into
    ``entry/map`` and list it in the entry's card. Returns the card's ``map_build``."""
    dataset, map_dir = work / "dataset", work / "map"
    t0 = time.monotonic()
    collect = collect_argv(dataset, scene, frames)
    if not (dataset / "samples.jsonl").is_file():
        _watchpose(collect)
    t1 = time.monotonic()
    shutil.rmtree(map_dir, ignore_errors=True)
    build = ["map", str(dataset), "--out", str(map_dir), "--json", str(work / "map_report.json"),
             "--no-progress"]  # fmt: skip
    _watchpose(build)
    t2 = time.monotonic()
    card_path = entry / CARD_NAME
    card = json.loads(card_path.read_text())
    shutil.rmtree(entry / "map", ignore_errors=True)
    shutil.copytree(map_dir, entry / "map")
    mapped = sorted(p.relative_to(entry).as_posix() for p in (entry / "map").rglob("*")
                    if p.is_file())  # fmt: skip
    listed = [card["model"], *mapped]
    card["map"] = "map"
    card["files"] = card_files(entry, listed)
    card["map_build"] = {
        "commands": [
            "watchpose " + " ".join(shlex.quote(a) for a in collect),
            "watchpose " + " ".join(shlex.quote(a) for a in build),
        ],
        "labels": "marker",
        "dataset_sha256": dataset_sha256(dataset),
        "report": json.loads((work / "map_report.json").read_text()),
        "collect_seconds": round(t1 - t0, 1),
        "map_seconds": round(t2 - t1, 1),
        "map_bytes": sum(p.stat().st_size for p in (entry / "map").rglob("*") if p.is_file()),
    }
    write_json_atomic(card_path, card)
    return dict(card["map_build"])
