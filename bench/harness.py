"""A tiny benchmark harness: medians of repeated timings and ratios to a baseline that is
measured in the same run (absolute times are machine noise; ratios are the result).

Usage in a benchmark script::

    from bench.harness import Bench
    b = Bench("frame loop overhead")
    base = b.time("read frames directly", read_direct, repeat=200)
    loop = b.time("through the loop", read_via_loop, repeat=200, baseline=base)
    b.report()                       # prints a table; b.results holds the numbers
"""

from __future__ import annotations

import json
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np


def imread(path: str | Path, flags: int = cv2.IMREAD_COLOR) -> np.ndarray:
    """``cv2.imread`` that raises :class:`FileNotFoundError` where OpenCV returns None."""
    img = cv2.imread(str(path), flags)
    if img is None:
        raise FileNotFoundError(f"cannot read image {path}")
    return img


@dataclass
class Timing:
    label: str
    samples_s: list[float]
    baseline: Timing | None = None
    per: int = 1  # items processed per call (to report per-item figures)

    @property
    def median_ms(self) -> float:
        return statistics.median(self.samples_s) * 1e3 / self.per

    @property
    def p90_ms(self) -> float:
        s = sorted(self.samples_s)
        return s[min(len(s) - 1, int(0.9 * len(s)))] * 1e3 / self.per

    @property
    def ratio(self) -> float | None:
        return self.median_ms / self.baseline.median_ms if self.baseline else None


@dataclass
class Bench:
    title: str
    results: list[Timing] = field(default_factory=list)

    def time(
        self,
        label: str,
        fn: Callable[[], object],
        repeat: int = 50,
        warmup: int = 3,
        baseline: Timing | None = None,
        per: int = 1,
    ) -> Timing:
        for _ in range(warmup):
            fn()
        samples = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            fn()
            samples.append(time.perf_counter() - t0)
        t = Timing(label, samples, baseline, per)
        self.results.append(t)
        return t

    def report(self, json_path: str | None = None) -> None:
        print(f"\n== {self.title}")
        print(f"{'case':<48} {'median ms':>10} {'p90 ms':>9} {'ratio':>8}")
        for t in self.results:
            ratio = f"{t.ratio:8.2f}x" if t.ratio is not None else " baseline"
            print(f"{t.label:<48} {t.median_ms:10.3f} {t.p90_ms:9.3f} {ratio}")
        if json_path:
            with open(json_path, "w") as fh:
                json.dump(
                    [
                        {
                            "label": t.label,
                            "median_ms": t.median_ms,
                            "p90_ms": t.p90_ms,
                            "ratio": t.ratio,
                        }
                        for t in self.results
                    ],
                    fh,
                    indent=2,
                )
