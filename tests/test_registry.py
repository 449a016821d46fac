"""The model registry: one search path (user registry first, then the shipped one), cards
verified on load (sizes, SHA-256, paths confined to the card's folder), ``watchpose
models``. Every test has its own ``WATCHPOSE_HOME`` (conftest)."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest

from edge.cli import main
from edge.errors import InputError
from edge.localization import (
    ModelCard,
    card_files,
    find_cards,
    registry_search_path,
    shipped_registry,
    user_registry,
)

SHIPPED = shipped_registry() / "pump-room"


def _entry(root: Path, name: str, *, files_list: bool = True) -> Path:
    """A registry entry ``root/name`` with a small stand-in model file (the card checks
    bytes, not ONNX)."""
    folder = root / name
    folder.mkdir(parents=True)
    (folder / "model.onnx").write_bytes(os.urandom(4096))
    card = {"format": "watchpose-model-card/1", "object_id": name, "model": "model.onnx"}
    if files_list:
        card["files"] = card_files(folder, ["model.onnx"])
    (folder / "card.json").write_text(json.dumps(card))
    return folder


def test_the_search_path_is_the_user_registry_then_the_shipped_one(watchpose_home: Path) -> None:
    assert user_registry() == watchpose_home / "models"
    assert registry_search_path() == [("user", user_registry()), ("shipped", shipped_registry())]
    assert registry_search_path("elsewhere") == [("given", Path("elsewhere"))]
    assert find_cards()["pump-room"].registry == "shipped"  # no user registry yet: skipped
    with pytest.raises(InputError, match="model registry elsewhere: no such folder"):
        find_cards("elsewhere")


def test_xdg_data_home_without_watchpose_home(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    monkeypatch.delenv("WATCHPOSE_HOME")
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path))
    assert user_registry() == tmp_path / "watchpose" / "models"


def test_a_user_entry_shadows_the_shipped_one_and_is_removed(capsys) -> None:
    user = user_registry()
    shutil.copytree(SHIPPED, user / "pump-room")
    cards = find_cards()
    assert cards["pump-room"].registry == "user" and cards["pump-room"].folder == user / "pump-room"
    assert main(["models", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [(r["registry"], r["in_use"]) for r in rows] == [("user", True), ("shipped", False)]
    assert main(["models", "remove", "pump-room"]) == 0
    assert not (user / "pump-room").exists() and SHIPPED.is_dir()
    assert find_cards()["pump-room"].registry == "shipped"
    assert main(["models", "remove", "pump-room"]) == 2  # now the shipped one: refused
    assert "read-only, not removed" in capsys.readouterr().err


def test_an_older_card_without_a_files_list_is_checked_by_model_sha256(tmp_path: Path) -> None:
    folder = tmp_path / "reg" / "old"
    shutil.copytree(SHIPPED, folder)
    card = json.loads((folder / "card.json").read_text())
    card.pop("files", None)
    (folder / "card.json").write_text(json.dumps(card))
    assert ModelCard.load(folder / "card.json").object_id == "pump-room"
    with open(folder / "model.onnx", "ab") as fh:
        fh.write(b"\0")
    with pytest.raises(InputError, match="model.onnx has 15116435 bytes, the card says 15116434"):
        ModelCard.load(folder / "card.json")


def test_a_tampered_file_is_refused(tmp_path: Path) -> None:
    folder = _entry(tmp_path, "obj")
    ModelCard.load(folder / "card.json")
    data = bytearray((folder / "model.onnx").read_bytes())
    data[100] ^= 0xFF  # same size, other bytes
    (folder / "model.onnx").write_bytes(bytes(data))
    with pytest.raises(InputError, match="model.onnx does not match its SHA-256 in the card"):
        ModelCard.load(folder / "card.json")


@pytest.mark.parametrize("bad", ["../../etc/passwd", "/etc/passwd", "sub/../../x", ""])
def test_a_card_path_out_of_its_folder_is_refused(tmp_path: Path, bad: str) -> None:
    folder = _entry(tmp_path, "obj", files_list=False)
    card = json.loads((folder / "card.json").read_text())
    card["model"] = bad
    (folder / "card.json").write_text(json.dumps(card))
    with pytest.raises(InputError, match="is not a path inside"):
        ModelCard.load(folder / "card.json")


def test_a_symlinked_model_is_refused(tmp_path: Path) -> None:
    folder = _entry(tmp_path, "obj")
    outside = tmp_path / "outside.onnx"
    (folder / "model.onnx").rename(outside)
    os.symlink(outside, folder / "model.onnx")  # same bytes, but out of the folder
    with pytest.raises(InputError, match="model.onnx is a symbolic link"):
        ModelCard.load(folder / "card.json")


def test_a_card_whose_model_is_not_in_its_files_list_is_refused(tmp_path: Path) -> None:
    folder = _entry(tmp_path, "obj")
    (folder / "other.bin").write_bytes(b"x")
    card = json.loads((folder / "card.json").read_text())
    card["files"] = card_files(folder, ["other.bin"])
    (folder / "card.json").write_text(json.dumps(card))
    with pytest.raises(InputError, match="its model 'model.onnx' is not in its files list"):
        ModelCard.load(folder / "card.json")


def test_the_onnx_estimator_refuses_a_tampered_user_entry_in_one_line(capsys) -> None:
    entry = user_registry() / "pump-room"
    shutil.copytree(SHIPPED, entry)
    with open(entry / "model.onnx", "r+b") as fh:
        fh.seek(5000)
        fh.write(b"\x00\x01")
    rc = main(["localize", "--camera", "sim", "--max-frames", "1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "does not match its SHA-256" in err[0]
