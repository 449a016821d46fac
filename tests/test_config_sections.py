"""Whether a config table validates does not depend on what was imported (issue 28): the
wings' tables are registered at start-up (edge.cli.startup), never by an import."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def fresh(code: str, *args: str) -> subprocess.CompletedProcess[str]:
    """``code`` (or ``-m edge.cli ARGS``) in a new interpreter: nothing imported yet."""
    argv = [sys.executable, "-c", textwrap.dedent(code)] if code else [sys.executable, *args]
    return subprocess.run(argv, capture_output=True, text=True, cwd=REPO, timeout=120)


def test_collect_and_localize_keys_validate_in_a_fresh_interpreter() -> None:
    r = fresh(
        """
        from edge.cli.startup import register_config_sections
        from edge.errors import ConfigError
        from edge.host import config

        register_config_sections()
        cfg = config.load(None, ["collect.n_targets=70", "localize.smoothing_s=0.5"])
        print(cfg.section("collect").n_targets, cfg.section("localize").smoothing_s)
        for bad in ("collect.n_targetz=1", "localize.smoothing_s=-1"):
            try:
                config.load(None, [bad])
            except ConfigError as exc:
                print("refused:", exc)
        """
    )
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0] == "70 0.5"
    assert lines[1].startswith("refused: unknown key 'collect.n_targetz'; valid keys in [collect]")
    assert lines[2] == "refused: localize.smoothing_s must be ≥ 0, got -1.0"


def test_importing_a_wing_registers_no_table() -> None:
    r = fresh(
        """
        import edge.collection.processor, edge.localization.processor
        from edge.host import config

        print(sorted(config.sections()))
        """
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "['plugins', 'session']"


def test_the_command_line_registers_them_first() -> None:
    r = fresh("", "-m", "edge.cli", "config", "show", "--set", "localize.smoothing_s=0.5",
              "--set", "collect.n_targets=70")  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "[localize]\nestimator" in r.stdout and "smoothing_s = 0.5" in r.stdout
    assert "n_targets = 70" in r.stdout
    bad = fresh("", "-m", "edge.cli", "config", "show", "--set", "localize.smoothing_z=1")
    assert bad.returncode == 2
    assert bad.stderr.startswith("watchpose: error: unknown key 'localize.smoothing_z'")
