"""Virtual balls: shells, the λ gate's neighbour search, incremental coverage, the hint."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from edge.collection.balls import (
    Ball,
    RegionSpec,
    SphereGrid,
    VirtualBalls,
    angle_from_chord,
    chord_from_angle,
    fibonacci_sphere,
    nearest_brute_force,
    shell_intervals,
)
from edge.collection.navigation import navigation_hint, nearest_uncovered, tangent_towards
from edge.errors import ConfigError


def random_unit(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_fibonacci_sphere_is_even() -> None:
    t = fibonacci_sphere(1000)
    assert np.allclose(np.linalg.norm(t, axis=1), 1.0)
    d = np.linalg.norm(t[:, None] - t[None], axis=2)
    np.fill_diagonal(d, 9)
    nn = d.min(axis=1)
    # an even spread: nearest-neighbour distances within a narrow band around sqrt(4π/n)
    spacing = math.sqrt(4 * math.pi / 1000)
    assert 0.75 * spacing < nn.min() and nn.max() < 1.25 * spacing
    assert abs(t.mean(axis=0)).max() < 1e-2


def test_chord_angle_round_trip() -> None:
    for a in (0.0, 0.1, 1.0, math.pi):
        assert angle_from_chord(chord_from_angle(a)) == pytest.approx(a)
    assert chord_from_angle(math.radians(60)) == pytest.approx(1.0)


def test_shell_intervals() -> None:
    geo = shell_intervals([0.5, 1.0, 2.0])
    assert geo[0][0] == pytest.approx(0.5 / math.sqrt(2))
    assert geo[0][1] == pytest.approx(math.sqrt(0.5)) == pytest.approx(geo[1][0])
    assert geo[2][1] == pytest.approx(2 * math.sqrt(2))
    mid = shell_intervals([0.5, 1.0, 2.0], "midpoints")
    assert mid == [(0.25, 0.75), (0.75, 1.5), (1.5, 2.5)]
    exp = shell_intervals([0.5, 1.0], explicit=[[0.3, 0.7], [0.8, 1.2]])
    assert exp == [(0.3, 0.7), (0.8, 1.2)]
    with pytest.raises(ConfigError, match="increasing"):
        shell_intervals([1.0, 0.5])
    with pytest.raises(ConfigError, match="overlap"):
        shell_intervals([0.5, 1.0], explicit=[[0.3, 0.9], [0.8, 1.2]])
    with pytest.raises(ConfigError, match="does not hold"):
        shell_intervals([0.5, 1.0], explicit=[[0.6, 0.7], [0.8, 1.2]])
    with pytest.raises(ConfigError, match="shell_bounds"):
        shell_intervals([0.5], "nearest")


def test_locate_maps_position_to_shell_and_viewpoint() -> None:
    vb = VirtualBalls(centre=(0.1, 0.0, 0.0))
    shell, vp, dist = vb.locate(np.array([0.1, 0.0, 1.2]))
    assert shell == 1 and dist == pytest.approx(1.2)
    assert np.allclose(vp, [0, 0, 1])
    assert vb.locate(np.array([0.1, 0.0, 3.5]))[0] is None
    assert vb.locate(np.array([0.1, 0.2, 0.0]))[0] is None  # 0.2 m: inside every shell
    assert vb.nearest_shell(3.5) == 2 and vb.nearest_shell(0.1) == 0


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(0, 400),
    radius=st.floats(0.01, 0.5),
)
def test_grid_nearest_equals_brute_force(seed: int, n: int, radius: float) -> None:
    rng = np.random.default_rng(seed)
    pts = random_unit(rng, n)
    grid = SphereGrid(radius)
    for p in pts:
        grid.add(p)
    for q in random_unit(rng, 30):
        got = grid.nearest_within(q, radius)
        ref = nearest_brute_force(pts, q)
        if ref is None or ref[1] >= radius:
            assert got is None
        else:
            assert got is not None
            assert got[1] == pytest.approx(ref[1], abs=1e-12)
        within = sorted(grid.indices_within(q, radius))
        if n:
            d = np.linalg.norm(pts - q, axis=1)
            assert within == sorted(np.flatnonzero(d <= radius).tolist())


@pytest.mark.parametrize("lam", [0.0, 0.05, 0.2, 0.4])
def test_lambda_gate_keeps_viewpoints_at_least_lambda_apart(lam: float) -> None:
    rng = np.random.default_rng(3)
    ball = Ball(1.0, (0.7, 1.4), lam, 0.25, fibonacci_sphere(500))
    candidates = random_unit(rng, 3000)
    kept = []
    for v in candidates:
        if ball.passes_lambda(v):
            ball.add(v)
            kept.append(v)
        else:
            # a refused viewpoint really is closer than λ to a kept one
            assert np.linalg.norm(np.asarray(kept) - v, axis=1).min() < lam
    kept = np.asarray(kept)
    assert ball.n_kept == len(kept)
    if lam == 0:
        assert len(kept) == len(candidates)
    else:
        d = np.linalg.norm(kept[:, None] - kept[None], axis=2)
        np.fill_diagonal(d, 9)
        assert d.min() >= lam
        # disjoint caps of half the separation angle: the packing bound holds
        half = angle_from_chord(lam) / 2
        assert len(kept) <= 4 * math.pi / (2 * math.pi * (1 - math.cos(half)))


def test_incremental_coverage_equals_full_recount() -> None:
    rng = np.random.default_rng(4)
    targets = fibonacci_sphere(800)
    ball = Ball(1.0, (0.7, 1.4), 0.1, 0.3, targets)
    for k, v in enumerate(random_unit(rng, 120)):
        if ball.passes_lambda(v):
            ball.add(v)
        if k % 20 == 0 or k == 119:
            kept = ball.kept()
            d = np.linalg.norm(targets[:, None] - kept[None], axis=2).min(axis=1)
            covered = d <= 0.3
            assert np.array_equal(covered, ball.covered)
            assert ball.coverage == pytest.approx(covered.mean())


def test_regions() -> None:
    dirs = fibonacci_sphere(2000)
    upper = RegionSpec("upper").contains(dirs)
    assert upper.mean() == pytest.approx(0.5, abs=0.01) and (dirs[upper][:, 2] >= -1e-12).all()
    cone = RegionSpec("cone", (1.0, 0.0, 0.0), 60.0)
    inside = cone.contains(dirs)
    assert inside.mean() == pytest.approx((1 - math.cos(math.radians(60))) / 2, abs=0.01)
    assert (dirs[inside][:, 0] >= 0.5 - 1e-12).all()
    assert RegionSpec("full").contains(dirs).all()
    vb = VirtualBalls(region=RegionSpec("upper"), n_targets=1000)
    assert all(len(b.targets) == pytest.approx(500, abs=5) for b in vb.balls)
    with pytest.raises(ConfigError, match="region"):
        RegionSpec("sideways")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="axis"):
        RegionSpec("cone", (0.0, 0.0, 0.0), 30.0)


def test_virtual_balls_config_errors() -> None:
    with pytest.raises(ConfigError, match=r"lambdas \(--lambda\) has 2 values for 3 shells"):
        VirtualBalls(lambdas=(0.1, 0.2))
    with pytest.raises(ConfigError, match="chords"):
        VirtualBalls(lambdas=(3.0,))
    with pytest.raises(ConfigError, match="reach"):
        VirtualBalls(reach=0.0)
    vb = VirtualBalls(lambdas=(0.1, 0.2, 0.3))
    assert [b.lam for b in vb.balls] == [0.1, 0.2, 0.3]
    cov = vb.coverage()
    assert set(cov) == {"0.5m", "1.0m", "2.0m"} and cov["1.0m"]["coverage"] == 0.0


def test_nearest_uncovered_is_the_great_circle_nearest() -> None:
    rng = np.random.default_rng(5)
    targets = fibonacci_sphere(600)
    ball = Ball(1.0, (0.7, 1.4), 0.2, 0.3, targets)
    for v in random_unit(rng, 40):
        if ball.passes_lambda(v):
            ball.add(v)
    for q in random_unit(rng, 20):
        found = nearest_uncovered(ball, q)
        assert found is not None
        i, angle = found
        unc = np.flatnonzero(~ball.covered)
        angles = np.arccos(np.clip(targets[unc] @ q, -1, 1))
        assert not ball.covered[i]
        assert angle == pytest.approx(angles.min())
        hint = navigation_hint(ball, q, np.array([0.0, 0.0, 0.2]))
        assert hint is not None
        assert np.allclose(hint.position_m, [0, 0, 0.2] + 1.0 * targets[i])
        assert hint.coverage == ball.coverage
        tan = tangent_towards(q, targets[i])
        assert abs(float(tan @ q)) < 1e-9  # tangent to the ball at q
        assert float(tan @ targets[i]) > 0  # and pointing towards the target


def test_full_ball_gives_no_hint() -> None:
    targets = fibonacci_sphere(50)
    ball = Ball(1.0, (0.7, 1.4), 0.0, 2.0, targets)
    ball.add(np.array([0.0, 0.0, 1.0]))  # reach 2 covers the whole sphere
    assert ball.coverage == 1.0
    assert navigation_hint(ball, np.array([0.0, 0.0, 1.0]), np.zeros(3)) is None


def test_hint_avoids_targets_the_lambda_gate_would_refuse() -> None:
    # λ > reach: the ring of targets between reach and λ around a kept viewpoint is
    # uncovered but unreachable for a kept frame; the hint must skip it
    rng = np.random.default_rng(6)
    targets = fibonacci_sphere(1500)
    ball = Ball(1.0, (0.7, 1.4), 0.4, 0.2, targets)
    for v in random_unit(rng, 30):
        if ball.passes_lambda(v):
            ball.add(v)
    kept = ball.kept()
    d = np.linalg.norm(targets[:, None] - kept[None], axis=2).min(axis=1)
    assert np.array_equal(ball.blocked, d < 0.4)  # incremental = brute force
    trap = np.flatnonzero(~ball.covered & ball.blocked)
    assert len(trap) > 0
    for q in random_unit(rng, 20):
        i, _ = nearest_uncovered(ball, q)
        assert not ball.covered[i] and ball.passes_lambda(targets[i])
    # next to a kept viewpoint the plain nearest uncovered target is a trap; the hint is not
    q = kept[0]
    i, _ = nearest_uncovered(ball, q)
    plain = np.flatnonzero(~ball.covered)[np.argmax(targets[~ball.covered] @ q)]
    assert ball.blocked[plain] and not ball.blocked[i]
