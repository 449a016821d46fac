"""Read and write ARToolKit ``.patt`` pattern files.

Layout (from the real files ``hiro.patt`` / ``kanji.patt`` and artoolkitX ``arPattLoad`` /
``arPattSave``): four orientations, each three planes in the order **B, G, R**, each plane
``size`` rows of ``size`` integers 0–255 (``size`` = 16 by default), whitespace separated.
``arPattSave`` writes every value as ``"%4d"``, a newline after every row and one more
after every orientation. Orientation ``h`` is orientation 0 turned counter-clockwise by
``h · 90°`` (``numpy.rot90(p0, h)``, checked on the real files); orientation 0 is the
pattern read upright, row 0 at the top, column 0 at the left.

Values are the image intensities as printed (dark = small). ARToolKit stores ``255 − v``
internally, which does not change a zero-mean normalised correlation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np

from edge import ConfigError

DEFAULT_PATTERN_SIZE = 16
ORIENTATIONS = 4
PLANES = ("B", "G", "R")


@dataclass(frozen=True)
class Pattern:
    """One learned square pattern.

    ``rotations``: uint8 array of shape ``(4, 3, size, size)``: orientation, plane (B, G, R),
    row, column — exactly the order of the file. ``name`` is the pattern's identity (the
    file stem for files). The pattern covers the marker's interior inside the black border
    (the pattern ratio is a property of the marker, not of the file).
    """

    name: str
    rotations: np.ndarray

    def __post_init__(self) -> None:
        rot = np.asarray(self.rotations)
        if rot.ndim != 4 or rot.shape[0] != ORIENTATIONS or rot.shape[1] != 3:
            raise ValueError(f"pattern {self.name!r}: rotations must be 4×3×N×N, got {rot.shape}")
        if rot.shape[2] != rot.shape[3]:
            raise ValueError(f"pattern {self.name!r}: planes must be square, got {rot.shape}")
        object.__setattr__(self, "rotations", rot.astype(np.uint8, copy=False))

    @property
    def size(self) -> int:
        """Pattern resolution (cells on a side)."""
        return int(self.rotations.shape[2])

    def upright_bgr(self) -> np.ndarray:
        """Orientation 0 as a ``size × size × 3`` BGR image."""
        return np.ascontiguousarray(np.moveaxis(self.rotations[0], 0, -1))

    def upright_gray(self) -> np.ndarray:
        """Orientation 0 as grey (mean of B, G, R, as ARToolKit's mono matching), float."""
        return cast("np.ndarray", self.rotations[0].astype(np.float64).mean(axis=0))

    @classmethod
    def from_upright(cls, name: str, image: np.ndarray) -> Pattern:
        """A pattern whose four orientations are exact 90° turns of ``image`` (N×N grey or
        N×N×3 BGR, uint8) — what ``arPattSave`` writes for a sampled marker."""
        img = np.asarray(image)
        if img.ndim == 2:
            img = np.repeat(img[:, :, None], 3, axis=2)
        if img.ndim != 3 or img.shape[2] != 3 or img.shape[0] != img.shape[1]:
            raise ValueError(f"pattern {name!r}: need an N×N or N×N×3 image, got {img.shape}")
        planes = np.moveaxis(np.clip(np.rint(img), 0, 255).astype(np.uint8), -1, 0)
        rots = np.stack([np.rot90(planes, h, axes=(1, 2)) for h in range(ORIENTATIONS)])
        return cls(name=name, rotations=rots)


def loads_patt(text: str, name: str = "pattern", source: str = "<string>") -> Pattern:
    """Parse the text of a ``.patt`` file. The resolution is inferred from the value count
    (``4 · 3 · N²``). Raises :class:`ConfigError` naming ``source`` and the problem."""
    tokens = text.split()
    if not tokens:
        raise ConfigError(f"pattern file {source}: empty, expected 4×3×N×N integers")
    values = np.empty(len(tokens), dtype=np.int64)
    line_of_token = None
    for i, tok in enumerate(tokens):
        try:
            values[i] = int(tok)
        except ValueError:
            line_of_token = _line_of(text, i)
            raise ConfigError(
                f"pattern file {source}: line {line_of_token}: {tok!r} is not an integer "
                f"(value {i + 1})"
            ) from None
    n2 = len(values) / (ORIENTATIONS * 3)
    size = math.isqrt(int(n2)) if n2 == int(n2) else 0
    if size < 2 or size * size * ORIENTATIONS * 3 != len(values):
        raise ConfigError(
            f"pattern file {source}: holds {len(values)} numbers; a pattern needs 4 "
            f"orientations × 3 colour planes × N×N (768 for the default 16×16)"
        )
    bad = np.flatnonzero((values < 0) | (values > 255))
    if bad.size:
        i = int(bad[0])
        raise ConfigError(
            f"pattern file {source}: line {_line_of(text, i)}: value {values[i]} is outside 0..255"
        )
    rots = values.reshape(ORIENTATIONS, 3, size, size).astype(np.uint8)
    return Pattern(name=name, rotations=rots)


def _line_of(text: str, token_index: int) -> int:
    """1-based line number of the ``token_index``-th whitespace-separated token."""
    count = -1
    for lineno, line in enumerate(text.splitlines(), start=1):
        count += len(line.split())
        if count >= token_index:
            return lineno
    return text.count("\n") + 1


def load_patt(path: str | Path, name: str | None = None) -> Pattern:
    """Read a ``.patt`` file; the pattern's name defaults to the file stem."""
    path = Path(path)
    try:
        text = path.read_text(encoding="ascii")
    except OSError as exc:
        raise ConfigError(f"pattern file {path}: cannot read: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"pattern file {path}: not a text .patt file (byte {exc.start} is not ASCII)"
        ) from exc
    return loads_patt(text, name=name or path.stem, source=str(path))


def dumps_patt(pattern: Pattern) -> str:
    """The ``.patt`` text exactly as ``arPattSave`` writes it (``%4d``, newline per row,
    blank line after each orientation)."""
    out = []
    for h in range(ORIENTATIONS):
        for plane in range(3):
            for row in pattern.rotations[h, plane]:
                out.append("".join(f"{int(v):4d}" for v in row))
                out.append("\n")
        out.append("\n")
    return "".join(out)


def save_patt(pattern: Pattern, path: str | Path) -> None:
    """Write ``pattern`` to ``path`` in ARToolKit's format."""
    Path(path).write_text(dumps_patt(pattern), encoding="ascii")
