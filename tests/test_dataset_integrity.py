"""Issue 27: datasets are closed and nothing corrupt passes through.

Each test builds the failure the issue found (a symlinked image, a FIFO, a journal path
out of the folder, a bad CRC, an undecodable image with a matching CRC, ``"K": "abc"``,
malformed pack lists, bad prediction files) and runs the real commands through
:func:`edge.cli.main`: one line on stderr, exit 2, no traceback, and no output that
holds a link. Hard links with the right bytes keep working (merge and export make them).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import stat
import tarfile
import zlib
from pathlib import Path

import pytest
from conftest import write_tiny_dataset

from edge.cli import main
from edge.dataset import Dataset
from edge.dataset.tools import check, verify


@pytest.fixture
def ds(tmp_path: Path) -> Path:
    root = tmp_path / "ds"
    write_tiny_dataset(root, n=3)
    return root


def one_line(argv: list[str], capfd) -> str:
    """Run ``watchpose ARGV``; assert exit 2 and exactly one stderr line, no traceback."""
    capfd.readouterr()
    rc = main(argv)
    err = capfd.readouterr().err
    assert "Traceback" not in err, err
    assert rc == 2, (argv, rc, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def no_links(root: Path) -> None:
    """Nothing under ``root`` is a symbolic link (outputs never hold one)."""
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            assert not os.path.islink(os.path.join(dirpath, name)), (dirpath, name)


def first_image(root: Path) -> Path:
    return root / Dataset.open(root)[0].image


def test_a_symlinked_image_is_refused_by_every_reader(ds, tmp_path, capfd) -> None:
    """Even a link to a file with exactly the journalled bytes (it passed every command
    before): export, merge and pack refuse it, check reports it."""
    img = first_image(ds)
    outside = tmp_path / "outside.png"
    outside.write_bytes(img.read_bytes())
    img.unlink()
    img.symlink_to(outside)
    for argv in (
        ["export", str(ds), "--format", "cambridge", "--out", str(tmp_path / "e")],
        ["dataset", "merge", str(ds), str(ds), "--out", str(tmp_path / "m")],
        ["dataset", "pack", str(ds), "--out", str(tmp_path / "p.tar")],
        ["dataset", "review", str(ds), "--out", str(tmp_path / "r")],
    ):
        line = one_line(argv, capfd)
        assert "symbolic link" in line and img.name in line, line
    assert not (tmp_path / "e").exists() and not (tmp_path / "m").exists()
    assert not (tmp_path / "p.tar").exists()
    assert not any(p.name.startswith(".tmp-") for p in tmp_path.iterdir())
    assert any("symbolic link" in p and img.name in p for p in check(ds))
    assert main(["dataset", "check", str(ds)]) == 1


def test_a_link_to_etc_passwd_and_a_fifo_and_a_path_out_are_reported(ds, capfd) -> None:
    records = Dataset.open(ds).records
    (ds / records[1].image).unlink()
    (ds / records[1].image).symlink_to("/etc/passwd")
    (ds / records[2].image).unlink()
    os.mkfifo(ds / records[2].image)  # opening it to read would hang a naive reader
    (ds / "dataset_train.txt").symlink_to("/etc/hostname")  # a link beside the images
    journal = ds / "samples.jsonl"
    obj = json.loads(journal.read_text().splitlines()[0])
    obj.update(index=9, image="../../etc/passwd")
    journal.write_text(journal.read_text() + json.dumps(obj) + "\n")
    problems = check(ds)
    text = "\n".join(problems)
    assert "symbolic link" in text and "FIFO" in text, text
    assert "dataset_train.txt is a symbolic link" in text, text
    assert "image: expected images/NNNNNN.png|jpg inside the dataset" in text, text
    line = one_line(["dataset", "pack", str(ds), "--out", str(ds.parent / "p.tar")], capfd)
    assert "is a" in line


def test_hard_links_with_matching_bytes_work_and_outputs_hold_no_link(ds, tmp_path) -> None:
    """The dataset's own images as hard links of files elsewhere (as merge/export make
    them): read like any other once size and CRC match."""
    store = tmp_path / "store"
    store.mkdir()
    for rec in Dataset.open(ds):
        src = ds / rec.image
        os.link(src, store / src.name)
    assert main(["export", str(ds), "--format", "colmap", "--out", str(tmp_path / "e")]) == 0
    assert main(["dataset", "merge", str(ds), str(ds), "--out", str(tmp_path / "m")]) == 0
    for out in (tmp_path / "e", tmp_path / "m"):
        no_links(out)
    merged = tmp_path / "m" / Dataset.open(tmp_path / "m")[0].image
    assert os.stat(merged).st_nlink >= 3  # still hard-linked, not copied
    assert verify(tmp_path / "m") == []  # intact (check would add: duplicates, by design)
    # the same inode changed through the other name: a read refuses it (CRC), even
    # where the caller did not ask for verification
    (store / first_image(ds).name).write_bytes(b"\x89PNG not the journalled bytes")
    with pytest.raises(Exception, match="truncated or replaced|CRC"):
        Dataset.open(ds).read_image_bytes(0, verify=False)


def corrupt_same_size(img: Path) -> None:
    data = bytearray(img.read_bytes())
    data[len(data) // 2] ^= 0xFF
    img.write_bytes(bytes(data))


def test_a_bad_crc_is_refused_by_export_merge_and_pack(ds, tmp_path, capfd) -> None:
    img = first_image(ds)
    corrupt_same_size(img)
    for argv in (
        ["export", str(ds), "--format", "7scenes", "--out", str(tmp_path / "e")],
        ["dataset", "merge", str(ds), str(ds), "--out", str(tmp_path / "m")],
        ["dataset", "pack", str(ds), "--out", str(tmp_path / "p.tar")],
    ):
        assert "fails its CRC-32" in one_line(argv, capfd)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


def test_an_undecodable_image_with_a_matching_crc_is_refused(ds, tmp_path, capfd) -> None:
    journal = ds / "samples.jsonl"
    lines = journal.read_text().splitlines()
    obj = json.loads(lines[0])
    junk = b"\x89PNG\r\n\x1a\n" + b"\x00" * 40
    (ds / obj["image"]).write_bytes(junk)
    obj.update(bytes=len(junk), crc32=zlib.crc32(junk))
    journal.write_text("\n".join([json.dumps(obj), *lines[1:]]) + "\n")
    for argv in (
        ["export", str(ds), "--format", "nerfstudio", "--out", str(tmp_path / "e")],
        ["dataset", "merge", str(ds), str(ds), "--out", str(tmp_path / "m")],
        ["dataset", "pack", str(ds), "--out", str(tmp_path / "p.tar")],
    ):
        assert "does not decode" in one_line(argv, capfd)


def write_tar(path: Path, members: dict[str, bytes]) -> None:
    with tarfile.open(path, "w") as tar:
        for name, data in members.items():
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))


def listing_of(files: dict[str, bytes]) -> bytes:
    return json.dumps(
        {
            "format": "watchpose-pack/1",
            "files": {
                k: {"bytes": len(v), "sha256": hashlib.sha256(v).hexdigest()}
                for k, v in files.items()
            },
        }
    ).encode()


def dataset_files(root: Path) -> dict[str, bytes]:
    return {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name != ".lock"
    }


def test_unpack_verifies_the_dataset_before_it_says_verified(ds, tmp_path, capfd) -> None:
    """A bad image with a consistent pack list (hashes of the corrupt bytes) passes the
    SHA-256 check: unpack must still refuse it — and leave nothing it extracted."""
    corrupt_same_size(first_image(ds))
    files = dataset_files(ds)
    tar = tmp_path / "bad.tar"
    write_tar(tar, {**{f"ds/{k}": v for k, v in files.items()},
                    "ds/.watchpose-pack.json": listing_of(files)})  # fmt: skip
    dest = tmp_path / "dest"
    line = one_line(["dataset", "unpack", str(tar), "--out", str(dest)], capfd)
    assert "not intact" in line and "CRC-32" in line, line
    assert not dest.exists()


MALFORMED = {
    "not JSON": b"{not json",
    "a list": b"[1, 2]",
    "no files": b'{"format": "watchpose-pack/1"}',
    "files a string": b'{"format": "watchpose-pack/1", "files": "x"}',
    "bad hash": b'{"format": "watchpose-pack/1", "files": {"a": {"bytes": 1, "sha256": 5}}}',
    "a path out": b'{"format": "watchpose-pack/1", "files": {"../a": {"bytes": 1, '
    b'"sha256": "' + b"0" * 64 + b'"}}}',
    "nested": b"[" * 100_000,
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_pack_lists_are_one_line(case, tmp_path, capfd) -> None:
    tar = tmp_path / "x.tar"
    write_tar(tar, {"ds/a": b"x", "ds/.watchpose-pack.json": MALFORMED[case]})
    dest = tmp_path / "dest"
    assert ".watchpose-pack.json" in one_line(
        ["dataset", "unpack", str(tar), "--out", str(dest)], capfd
    )
    assert not dest.exists()


def test_a_tar_holding_only_a_pack_list_is_not_verified(tmp_path, capfd) -> None:
    tar = tmp_path / "x.tar"
    empty = json.dumps({"format": "watchpose-pack/1", "files": {}}).encode()
    write_tar(tar, {"ds/.watchpose-pack.json": empty})
    (tmp_path / "dest").mkdir()  # an empty folder given: left empty
    one_line(["dataset", "unpack", str(tar), "--out", str(tmp_path / "dest")], capfd)
    assert list((tmp_path / "dest").iterdir()) == []


def test_a_link_member_in_a_tar_is_refused(ds, tmp_path, capfd) -> None:
    files = dataset_files(ds)
    tar = tmp_path / "x.tar"
    with tarfile.open(tar, "w") as t:
        for k, v in {**files, ".watchpose-pack.json": listing_of(files)}.items():
            info = tarfile.TarInfo(f"ds/{k}")
            info.size = len(v)
            t.addfile(info, io.BytesIO(v))
        link = tarfile.TarInfo("ds/images/evil.png")
        link.type, link.linkname = tarfile.SYMTYPE, "000000.png"
        t.addfile(link)
    assert "is a link" in one_line(
        ["dataset", "unpack", str(tar), "--out", str(tmp_path / "d")], capfd
    )
    assert not (tmp_path / "d").exists()


def test_pack_and_unpack_round_trip_with_regular_files_only(ds, tmp_path) -> None:
    assert main(["dataset", "pack", str(ds), "--out", str(tmp_path / "p.tar")]) == 0
    with tarfile.open(tmp_path / "p.tar") as t:
        assert all(m.isreg() for m in t.getmembers())
        assert all(stat.S_IMODE(m.mode) == 0o644 for m in t.getmembers())
    assert main(["dataset", "unpack", str(tmp_path / "p.tar"), "--out", str(tmp_path / "u")]) == 0
    assert check(tmp_path / "u" / "ds") == []
    no_links(tmp_path / "u")


def test_manifest_intrinsics_k_abc_is_one_line_everywhere(ds, tmp_path, capfd) -> None:
    manifest = json.loads((ds / "manifest.json").read_text())
    manifest["intrinsics"]["K"] = "abc"
    (ds / "manifest.json").write_text(json.dumps(manifest))
    for argv in (
        ["dataset", "check", str(ds)],
        ["postprocess", str(ds), "--out", str(tmp_path / "pp"), "--no-progress"],
        ["export", str(ds), "--format", "cambridge", "--out", str(tmp_path / "e")],
        ["train", str(ds), "--out", str(tmp_path / "t")],
        ["eval", str(tmp_path / "none.onnx"), str(ds)],
        ["coverage", str(ds)],
    ):
        line = one_line(argv, capfd)
        assert "intrinsics.K: expected a 3×3 array of finite numbers, got str 'abc'" in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


def test_bad_prediction_files_are_one_line(tmp_path, capfd) -> None:
    binary = tmp_path / "bin.jsonl"
    binary.write_bytes(bytes(range(256)) * 4)
    strings = tmp_path / "str.jsonl"
    head = {"format": "watchpose-predictions/1", "baseline_mean_pose": None}
    row = {"name": "a", "truth": ["1"] * 7, "pred": [0, 0, 0, 1, 0, 0, 0]}
    strings.write_text(json.dumps(head) + "\n" + json.dumps(row) + "\n")
    for f in (binary, strings):
        assert "not a predictions file" in one_line(["eval", "--predictions", str(f)], capfd)


def test_old_datasets_still_load(ds) -> None:
    """A dataset from before object ids, journal/images keys and CRCs in the journal."""
    manifest = json.loads((ds / "manifest.json").read_text())
    for key in ("object_id", "journal", "images_dir", "durability"):
        manifest.pop(key, None)
    (ds / "manifest.json").write_text(json.dumps(manifest))
    journal = ds / "samples.jsonl"
    rows = [json.loads(x) for x in journal.read_text().splitlines()]
    for r in rows:
        r.pop("bytes"), r.pop("crc32")
    journal.write_text("".join(json.dumps(r) + "\n" for r in rows))
    loaded = Dataset.open(ds)
    assert len(loaded) == 3 and loaded.report.clean
    assert loaded.load_image(0).shape == (120, 160, 3)
