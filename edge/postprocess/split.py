"""Train/test split rules for exports (``--split RULE``).

A rule assigns **source samples**; every image post-processed from a sample follows it
(``derived.source_index``), so no augmented twin of a test image is trained on.

* ``none`` — everything is training data;
* ``random:F[:SEED]`` — a share ``F`` of the samples, drawn with ``SEED`` (default 0);
* ``shell:R`` — the samples of the shell of radius ``R`` m are the test set (a held-out
  distance);
* ``time:F`` — the last share ``F`` of the samples in time (``t_ns``, per session in
  the dataset's order): the later part of the capture;
* ``viewpoints:F[:SEED]`` — held-out viewpoints: a random direction on the ball
  (``SEED``) and the share ``F`` of samples whose viewpoints are nearest to it, a cap of
  the ball that training never sees.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from edge.dataset import DatasetRecord
from edge.errors import ConfigError

RULES = ("none", "random", "shell", "time", "viewpoints")


def source_key(rec: DatasetRecord) -> int:
    """The raw sample a record comes from (itself for raw datasets)."""
    if rec.derived and rec.derived.get("source_index") is not None:
        return int(rec.derived["source_index"])
    return rec.index


def _on_shell(shell_m: float | None, radius: float) -> bool:
    return shell_m is not None and abs(shell_m - radius) < 1e-9


def _fraction(text: str, rule: str) -> float:
    try:
        f = float(text)
    except ValueError:
        raise ConfigError(f"--split {rule}: {text!r} is not a number") from None
    if not 0.0 < f < 1.0:
        raise ConfigError(f"--split {rule}: the test share must be in (0, 1), got {f}")
    return f


def split(records: Sequence[DatasetRecord], rule: str) -> list[bool]:
    """``True`` for each record in the test set under ``rule`` (see the module doc)."""
    name, _, rest = rule.partition(":")
    args = [a for a in rest.split(":") if a] if rest else []
    if name not in RULES:
        raise ConfigError(
            f"--split must be one of {', '.join(RULES)} (with arguments), got {rule!r}"
        )
    keys = [source_key(r) for r in records]
    first: dict[int, DatasetRecord] = {}
    for k, r in zip(keys, records):
        first.setdefault(k, r)
    sources = sorted(first)
    test: set[int] = set()
    if name == "none":
        pass
    elif name == "shell":
        if len(args) != 1:
            raise ConfigError("--split shell:R needs the test shell's radius in metres")
        try:
            radius = float(args[0])
        except ValueError:
            raise ConfigError(f"--split shell: {args[0]!r} is not a radius in metres") from None
        test = {k for k in sources if _on_shell(first[k].sample.shell_m, radius)}
        if not test:
            shells = sorted(
                {r.sample.shell_m for r in first.values() if r.sample.shell_m is not None}
            )
            raise ConfigError(
                f"--split shell:{radius:g}: no sample on that shell (shells: {shells})"
            )
    else:
        if not args:
            raise ConfigError(f"--split {name}:F needs the test share F")
        f = _fraction(args[0], name)
        seed = int(args[1]) if len(args) > 1 else 0
        n_test = max(1, round(f * len(sources)))
        if name == "random":
            rng = np.random.default_rng(seed)
            test = {sources[i] for i in rng.permutation(len(sources))[:n_test]}
        elif name == "time":
            order = sorted(sources, key=lambda k: (first[k].session_id, first[k].sample.t_ns, k))
            test = set(order[-n_test:])
        else:  # viewpoints
            with_vp = [k for k in sources if first[k].sample.viewpoint is not None]
            if not with_vp:
                raise ConfigError("--split viewpoints: the samples carry no viewpoints")
            rng = np.random.default_rng(seed)
            d = rng.normal(size=3)
            d /= np.linalg.norm(d)
            dots = [float(np.dot(np.asarray(first[k].sample.viewpoint), d)) for k in with_vp]
            order = [with_vp[i] for i in np.argsort(dots)[::-1]]
            test = set(order[:n_test])
    return [k in test for k in keys]
