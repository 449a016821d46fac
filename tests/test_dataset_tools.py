"""Dataset tools (issue 11): object id, check, flag/remove, merge, pack/unpack, review."""

from __future__ import annotations

import json
import shutil
import tarfile
from pathlib import Path

import numpy as np
import pytest

from edge.cli import main
from edge.dataset import Dataset, resolve_object_id
from edge.errors import ConfigError


@pytest.fixture
def copy(pp_raw, tmp_path) -> Path:
    root = tmp_path / "ds"
    shutil.copytree(pp_raw[0], root)
    return root


def journal(root: Path) -> list[dict]:
    return [json.loads(ln) for ln in (root / "samples.jsonl").read_text().splitlines()]


def test_object_id_rules():
    assert (
        resolve_object_id({"collect": {"object_id": "pump-101"}}, {"object_id": "x"}, "sim")
        == "pump-101"
    )
    assert resolve_object_id({}, {"object_id": "valve-7"}) == "valve-7"
    assert (
        resolve_object_id({"camera": {"sim": {"scene": "narrow-bay"}}}, None, "sim") == "narrow-bay"
    )
    assert (
        resolve_object_id({"camera": {"sim": {"scene": "/x/my-bay.toml"}}}, None, "sim") == "my-bay"
    )
    assert resolve_object_id({}, None, "sim") == "unnamed"
    with pytest.raises(ConfigError, match="collect.object_id"):
        resolve_object_id({"collect": {"object_id": "a b/c"}})


def test_writer_records_the_object_id(pp_raw):
    assert Dataset.open(pp_raw[0]).manifest["object_id"] == "pump-room"


def test_check_is_clean_then_names_every_problem(copy, capsys):
    assert main(["dataset", "check", str(copy)]) == 0
    capsys.readouterr()
    recs = journal(copy)
    # a corrupt image (same size, other bytes), a non-unit quaternion, a pose far outside
    # every shell, a duplicated image
    img = copy / recs[0]["image"]
    data = bytearray(img.read_bytes())
    data[100] ^= 0xFF
    img.write_bytes(bytes(data))
    recs[1]["pose"][3:] = [0.9, 0.0, 0.0, 0.0]
    recs[2]["pose"][:3] = [9000.0, 0.0, 0.0]
    shutil.copy(copy / recs[4]["image"], copy / recs[3]["image"])
    recs[3]["bytes"], recs[3]["crc32"] = recs[4]["bytes"], recs[4]["crc32"]
    (copy / "samples.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    assert main(["dataset", "check", str(copy)]) == 1
    err = capsys.readouterr().err
    assert f"sample {recs[0]['index']}" in err and "CRC-32" in err
    assert "not a unit quaternion" in err
    assert "outside every shell" in err
    assert "duplicate" in err
    assert "4 problem(s)" in err


def test_flag_then_remove_flagged(copy, capsys):
    recs = journal(copy)
    a, b = recs[0]["index"], recs[2]["index"]
    assert main(["dataset", "flag", str(copy), f"{a},{b}", "--reason", "blurry"]) == 0
    assert Dataset.open(copy).manifest["flags"] == {str(a): "blurry", str(b): "blurry"}
    assert main(["dataset", "review", str(copy), "--out", str(copy.parent / "rev")]) == 0
    sheets = sorted((copy.parent / "rev").glob("review-shell-*.jpg"))
    assert sheets and all(s.stat().st_size > 1000 for s in sheets)
    assert main(["dataset", "remove", str(copy), "--flagged"]) == 0
    ds = Dataset.open(copy)
    assert ds.report.clean and len(ds) == len(recs) - 2
    assert {a, b}.isdisjoint(r.index for r in ds)
    assert not (copy / recs[0]["image"]).exists()
    assert ds.manifest["removed"][0]["indices"] == sorted([a, b])
    assert main(["dataset", "remove", str(copy), "999999"]) == 2  # bad input
    assert "no sample with index 999999" in capsys.readouterr().err


def test_merge_same_object_and_refuse_another(pp_raw, copy, tmp_path, capsys):
    n = len(Dataset.open(copy))
    assert main(["dataset", "merge", str(pp_raw[0]), str(copy), "--out", str(tmp_path / "m")]) == 0
    m = Dataset.open(tmp_path / "m")
    assert m.report.clean and len(m) == 2 * n and [r.index for r in m] == list(range(2 * n))
    np.testing.assert_array_equal(m.load_image(n), Dataset.open(copy).load_image(0))
    assert main(["dataset", "check", str(tmp_path / "m")]) == 1  # the same images twice
    assert "duplicate" in capsys.readouterr().err
    manifest = json.loads((copy / "manifest.json").read_text())
    manifest["object_id"] = "other-pump"
    (copy / "manifest.json").write_text(json.dumps(manifest))
    assert main(["dataset", "merge", str(pp_raw[0]), str(copy), "--out", str(tmp_path / "m2")]) == 2
    assert "different object id" in capsys.readouterr().err


def test_pack_unpack_elsewhere_passes_check_and_tampering_is_caught(pp_raw, tmp_path, capsys):
    archive = tmp_path / "run.tar"
    assert main(["dataset", "pack", str(pp_raw[0]), "--out", str(archive)]) == 0
    assert main(["dataset", "unpack", str(archive), "--out", str(tmp_path / "else")]) == 0
    root = tmp_path / "else" / pp_raw[0].name
    assert main(["dataset", "check", str(root)]) == 0
    src, got = Dataset.open(pp_raw[0]), Dataset.open(root)
    np.testing.assert_array_equal(got.poses(), src.poses())
    # a tampered archive: one image's bytes changed inside the tar
    bad = tmp_path / "bad.tar"
    with tarfile.open(archive) as tin, tarfile.open(bad, "w") as tout:
        for m in tin.getmembers():
            data = tin.extractfile(m).read()
            if m.name.endswith("000001.png"):
                data = data[:-10] + bytes(10)
            m.size = len(data)
            import io

            tout.addfile(m, io.BytesIO(data))
    capsys.readouterr()
    assert main(["dataset", "unpack", str(bad), "--out", str(tmp_path / "bad")]) == 2
    assert "SHA-256" in capsys.readouterr().err
    assert (
        main(["dataset", "unpack", str(pp_raw[0] / "manifest.json"), "--out", str(tmp_path / "x")])
        == 2
    )
