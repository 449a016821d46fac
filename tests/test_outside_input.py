"""Issue 27: a config file is outside input too — binary or nested deeper than the TOML
parser's stack is one line, exit 2 (a ``UnicodeDecodeError`` / ``RecursionError``
traceback before)."""

from __future__ import annotations

from pathlib import Path

import pytest

from edge.cli import main


@pytest.mark.parametrize(
    "content",
    [bytes(range(256)), b"a = " + b"[" * 5000 + b"]" * 5000 + b"\n"],
    ids=["binary", "nested"],
)
def test_a_bad_config_file_is_one_line(content: bytes, tmp_path: Path, capfd) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_bytes(content)
    assert main(["config", "show", "--config", str(cfg)]) == 2
    err = capfd.readouterr().err
    assert "Traceback" not in err and err.count("\n") == 1, err
    assert "not valid TOML" in err and str(cfg) in err


def test_a_deeply_nested_override_is_a_plain_string() -> None:
    from edge.host.config import parse_override

    assert parse_override("camera.sim.scene=" + "[" * 5000) == (
        ["camera", "sim", "scene"],
        "[" * 5000,
    )
