"""Docstrings as text for people: ``--help`` pages and ``watchpose plugins`` lines.

Docstrings are written in reStructuredText for the code's readers (````--views FILE````,
``:class:`edge.types.Frame```); a person at a terminal should see ``--views FILE`` and
``edge.types.Frame``.
"""

from __future__ import annotations

import re

# ``literal`` → literal; :role:`target` (Sphinx cross-references) → target
_LITERAL = re.compile(r"``(.+?)``", re.DOTALL)
_ROLE = re.compile(r":[a-z]+(?::[a-z]+)?:`~?(.+?)`")
# a sentence ends at . ! ? followed by white space (not "e.g. x", not "0.5 m")
_SENTENCE_END = re.compile(r"(?<!\be\.g)(?<!\bi\.e)(?<!\bvs)[.!?](?=\s|$)")


def plain_text(text: str) -> str:
    """``text`` without reStructuredText inline markup (literals and roles)."""
    return _ROLE.sub(r"\1", _LITERAL.sub(r"\1", text))


def first_sentence(doc: str | None) -> str:
    """The first sentence of a docstring's first paragraph, on one line, as plain text
    (a summary never cut in the middle of a sentence); "" for no docstring."""
    if not doc:
        return ""
    paragraph = doc.strip().split("\n\n", 1)[0]
    text = plain_text(" ".join(paragraph.split()))
    end = _SENTENCE_END.search(text)
    return text[: end.end()] if end else text
