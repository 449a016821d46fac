"""Generate the built-in ARToolKit Nestmarker patterns (deterministic; re-run to rebuild).

    .venv/bin/python plugins/artoolkit/patterns/make_patterns.py

Writes, next to this script:

* ``nest_small.png`` — the small marker's pattern artwork (grey, 4×4 blocks);
* ``nest_small.patt`` — that pattern learned from the small marker's artwork (40 mm,
  pattern ratio 0.5);
* ``nest_big.patt`` — the big marker's pattern learned from the composited Nestmarker
  artwork (100 mm black border with white interior, the 40 mm small marker on top, pattern
  ratio 0.5: the centre 50 mm = 5 mm gap + small marker), as the paper learns it.

The block design is the one, among seeded random 4×4 designs with 6–10 black blocks, whose
worst correlation between different orientations — of the small pattern and of the big
composite, at the 16×16 pattern resolution — is lowest, so that both elements can be told
apart from their own rotations (the paper's "rotationally asymmetric" requirement).
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[2]))

from plugins.artoolkit.family import draw_marker  # noqa: E402
from plugins.artoolkit.patt import save_patt  # noqa: E402
from plugins.artoolkit.pattern import learn_pattern, zncc  # noqa: E402

SEED = 20240613
CANDIDATES = 3000
BLOCKS = 4
ART_PX = 160  # pattern artwork resolution (40 px per block)
PX_PER_M = 10000.0  # 0.1 mm per pixel for learning
SMALL_M, BIG_M, RATIO = 0.040, 0.100, 0.5


def _corners(side: int) -> np.ndarray:
    """Outer corners of an artwork image, TL, TR, BR, BL (pixel-centre convention)."""
    a, b = -0.5, side - 0.5
    return np.array([[a, a], [b, a], [b, b], [a, b]])


def block_art(design: np.ndarray) -> np.ndarray:
    """Grey pattern artwork of a 0/1 block design (1 = black)."""
    img = np.where(design > 0, 0, 255).astype(np.uint8)
    return cv2.resize(img, (ART_PX, ART_PX), interpolation=cv2.INTER_NEAREST)


def small_artwork(art: np.ndarray) -> np.ndarray:
    return draw_marker(art, round(SMALL_M * PX_PER_M), RATIO)


def big_composite(small: np.ndarray) -> np.ndarray:
    big = draw_marker(None, round(BIG_M * PX_PER_M), RATIO)
    o = (big.shape[0] - small.shape[0]) // 2
    big[o : o + small.shape[0], o : o + small.shape[0]] = small
    return big


def rotation_score(p: np.ndarray) -> float:
    """Worst ZNCC between a 16×16 pattern and its own 90°, 180°, 270° turns."""
    return max(zncc(p, np.rot90(p, k)) for k in (1, 2, 3))


def evaluate(design: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    small = small_artwork(block_art(design))
    ps = learn_pattern(small, "s", RATIO, corners=_corners(small.shape[0])).upright_gray()
    big = big_composite(small)
    pb = learn_pattern(big, "b", RATIO, corners=_corners(big.shape[0])).upright_gray()
    return max(rotation_score(ps), rotation_score(pb)), small, big


def main() -> None:
    rng = np.random.default_rng(SEED)
    best = None
    for _ in range(CANDIDATES):
        design = (rng.random((BLOCKS, BLOCKS)) < 0.5).astype(np.uint8)
        if not 6 <= int(design.sum()) <= 10:
            continue
        small = small_artwork(block_art(design))
        ps = learn_pattern(small, "s", RATIO, corners=_corners(small.shape[0])).upright_gray()
        score = rotation_score(ps)
        if best is not None and score >= best[0]:
            continue  # the big composite can only be more symmetric; skip early
        total, _, _ = evaluate(design)
        if best is None or total < best[0]:
            best = (total, design)
    assert best is not None
    score, design = best
    _, small, big = evaluate(design)
    cv2.imwrite(str(HERE / "nest_small.png"), block_art(design))
    save_patt(
        learn_pattern(small, "nest_small", RATIO, corners=_corners(small.shape[0])),
        HERE / "nest_small.patt",
    )
    save_patt(
        learn_pattern(big, "nest_big", RATIO, corners=_corners(big.shape[0])),
        HERE / "nest_big.patt",
    )
    print(f"design (1 = black):\n{design}\nworst orientation ZNCC: {score:.3f}")


if __name__ == "__main__":
    main()
