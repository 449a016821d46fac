"""Every hook is documented and called (as datasette's test_plugins checks its hooks).

* each hook specification in ``edge/host/hookspecs.py`` has a docstring and appears in
  ``docs/architecture.md`` with its exact signature;
* each hook has a caller in ``edge/`` (``fire("name", …)`` or ``call_each("name", …)``),
  so no documented hook is dead.
"""

from __future__ import annotations

import inspect
import re
from pathlib import Path

import pytest

from edge.host import hookspecs

ROOT = Path(__file__).resolve().parents[1]
HOOKS = sorted(n for n, f in vars(hookspecs).items() if n.startswith("watchpose_") and callable(f))
DOC = (ROOT / "docs" / "architecture.md").read_text()
SOURCES = "\n".join(p.read_text() for p in (ROOT / "edge").rglob("*.py"))


def signature(name: str) -> str:
    params = inspect.signature(getattr(hookspecs, name)).parameters
    return f"{name}({', '.join(params)})"


def test_there_are_hooks() -> None:
    assert len(HOOKS) >= 12, HOOKS


@pytest.mark.parametrize("name", HOOKS)
def test_hook_is_documented_with_its_signature(name: str) -> None:
    assert (getattr(hookspecs, name).__doc__ or "").strip(), f"{name} has no docstring"
    assert f"`{signature(name)}`" in DOC, f"docs/architecture.md lacks `{signature(name)}`"


@pytest.mark.parametrize("name", HOOKS)
def test_hook_has_a_caller(name: str) -> None:
    calls = re.findall(rf"(?:fire|call_each)\(\s*[\"']{name}[\"']", SOURCES)
    registration = re.search(rf"_KIND_HOOK\s*=\s*{{[^}}]*[\"']{name}[\"']", SOURCES)
    assert calls or registration, f"nothing in edge/ calls {name}"


def test_documented_hooks_exist() -> None:
    """The doc names no hook that the specifications lack (a renamed or removed hook)."""
    named = set(re.findall(r"`(watchpose_\w+)\(", DOC))
    assert named <= set(HOOKS), named - set(HOOKS)
