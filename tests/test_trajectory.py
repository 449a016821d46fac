"""Handheld trajectories of the simulator: free space, determinism, each kind's behaviour."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from edge import geometry
from edge.errors import ConfigError
from edge.types import NavigationHint
from plugins.sim.trajectory import (
    MARKER_AIM_CONE_RAD,
    TRAJECTORY_KINDS,
    SceneLayout,
    look_at_fast,
    make_trajectory,
    minimum_jerk,
)


def _T_world_mcs(yaw_deg: float, xy: tuple[float, float]) -> np.ndarray:
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:2, 3] = xy
    return T


def open_room() -> SceneLayout:
    """A 5.6 × 5.6 m room, an object box around the target, a cabinet."""
    return SceneLayout(
        target_world=np.array([0.0, 0.0, 0.45]),
        T_world_mcs=_T_world_mcs(30.0, (0.6, -0.2)),
        bounds_min=np.array([-2.8, -2.8, 0.15]),
        bounds_max=np.array([2.8, 2.8, 2.4]),
        obstacles=[
            (np.array([-0.2, -0.2, 0.0]), np.array([0.2, 0.2, 0.75])),
            (np.array([-1.2, 0.6, 0.0]), np.array([-0.8, 0.9, 1.0])),
        ],
    )


def cramped_bay() -> SceneLayout:
    """Object6-like: the object in a 1.5 m wide bay, a wall 0.45 m behind the target."""
    return SceneLayout(
        target_world=np.array([-0.7, 0.0, 0.55]),
        T_world_mcs=_T_world_mcs(0.0, (-0.3, -0.35)),
        bounds_min=np.array([-1.15, -0.75, 0.15]),
        bounds_max=np.array([2.9, 0.75, 2.2]),
        obstacles=[(np.array([-1.0, -0.3, 0.0]), np.array([-0.45, 0.3, 1.0]))],
    )


LAYOUTS = {"open": open_room, "cramped": cramped_bay}


class CyclingHints:
    """A live view stand-in: asks for a new shell/direction every few polls (MCS)."""

    def __init__(self, layout: SceneLayout) -> None:
        T_mcs_world = np.linalg.inv(layout.T_world_mcs)
        self.centre_mcs = T_mcs_world[:3, :3] @ layout.target_world + T_mcs_world[:3, 3]
        self.R_mcs_world = T_mcs_world[:3, :3]
        rng = np.random.default_rng(4)
        self.targets = []
        for k in range(40):
            shell = layout.shells_m[k % 3]
            az, el = rng.uniform(0, 2 * np.pi), rng.uniform(0.1, 1.2)
            d_world = np.array(
                [math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)]
            )
            self.targets.append((shell, self.R_mcs_world @ d_world))
        self.polls = 0

    def __call__(self) -> NavigationHint | None:
        self.polls += 1
        k = self.polls // 4
        if k % 5 == 4:
            return None  # the view sometimes has nothing to ask for
        shell, d = self.targets[k % len(self.targets)]
        return NavigationHint(shell, d, self.centre_mcs + shell * d, 0.5, 0.1)


def _sample(traj, t_end: float, step: float = 0.02):
    ts = np.arange(0.0, t_end, step)
    poses = [traj.pose(t) for t in ts]
    return ts, poses


@pytest.mark.parametrize("room", sorted(LAYOUTS))
@pytest.mark.parametrize("kind", ["traditional", "random", "guided"])
def test_camera_stays_in_free_space_and_looks_at_target(kind: str, room: str) -> None:
    layout = LAYOUTS[room]()
    hints = CyclingHints(layout) if kind == "guided" else None
    traj = make_trajectory(kind, layout, seed=3, hint_source=hints)
    t_end = traj.duration_s if math.isfinite(traj.duration_s) else 90.0
    step = 0.02 if kind != "random" else 0.5
    ts, poses = _sample(traj, t_end, step)
    swings = traj.swing_times(t_end) if hasattr(traj, "swing_times") else []
    for t, (R, p) in zip(ts, poses):
        assert layout.is_free(p, margin_m=0.0), f"{kind}/{room}: camera at {p} (t={t:.2f})"
        assert p[2] > 0.0
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-9) and np.linalg.det(R) > 0
        d = float(np.linalg.norm(p - layout.target_world))
        assert 0.25 < d < 2.7, f"{kind}/{room}: distance {d:.2f} m at t={t:.2f}"
        in_swing = any(a - 0.05 <= t <= b + 0.05 for a, b in swings)
        if not in_swing:
            aim = layout.target_world
            if kind == "guided":  # the operator aims between the object and a marker
                aim = traj.look_point(t)
            to_target = (aim - p) / np.linalg.norm(aim - p)
            off = math.degrees(math.acos(min(1.0, float(R[:, 2] @ to_target))))
            assert off < 8.0, f"{kind}/{room}: looks {off:.1f}° off the target at t={t:.2f}"
    if kind == "guided":
        assert hints is not None and hints.polls > 10 and traj.hints_followed > 5


@pytest.mark.parametrize("kind", TRAJECTORY_KINDS)
def test_same_seed_same_path_other_seed_other_path(kind: str, tmp_path) -> None:
    layout = open_room()
    kw = {}
    if kind == "scripted":
        kw = {
            "waypoints": [
                {"t": 0, "position": [1.0, 0.0, 1.0], "look_at": [0, 0, 0.45]},
                {"t": 4, "position": [0.0, 1.2, 1.1], "look_at": [0, 0, 0.45]},
            ]
        }
    a = make_trajectory(kind, layout, seed=5, **kw)
    b = make_trajectory(kind, layout, seed=5, **kw)
    c = make_trajectory(kind, layout, seed=6, **kw)
    ts = np.linspace(0.0, 3.9, 40)
    pa = np.array([np.concatenate([a.pose(t)[0].ravel(), a.pose(t)[1]]) for t in ts])
    pb = np.array([np.concatenate([b.pose(t)[0].ravel(), b.pose(t)[1]]) for t in ts])
    pc = np.array([np.concatenate([c.pose(t)[0].ravel(), c.pose(t)[1]]) for t in ts])
    assert np.array_equal(pa, pb)
    assert not np.allclose(pa, pc)


def test_traditional_walks_one_loop_per_shell_subsampled_at_2hz() -> None:
    layout = open_room()
    traj = make_trajectory("traditional", layout, seed=1)
    assert traj.fps == 2.0
    frames = traj.frame_times()
    assert np.allclose(np.diff(frames), 0.5) and frames[-1] <= traj.duration_s
    ts, poses = _sample(traj, traj.duration_s, 0.05)
    c = layout.target_world
    for shell in layout.shells_m:
        az = [
            math.atan2(p[1] - c[1], p[0] - c[0])
            for _, p in poses
            if abs(np.linalg.norm(p - c) - shell) < 0.02
        ]
        assert len(az) > 20, f"no time spent on the {shell} m shell"
        covered = np.unique(np.floor((np.array(az) + np.pi) / (2 * np.pi) * 36))
        assert len(covered) >= 34, f"{shell} m loop covers {len(covered)}/36 sectors"
    heights = np.array([p[2] for _, p in poses])
    assert heights.max() - heights.min() > 0.1  # hand-held height variation


def test_cramped_traditional_films_the_free_arcs() -> None:
    layout = cramped_bay()
    traj = make_trajectory("traditional", layout, seed=0)
    ts, poses = _sample(traj, traj.duration_s, 0.05)
    c = layout.target_world
    dist = np.array([np.linalg.norm(p - c) for _, p in poses])
    az = np.array([math.atan2(p[1] - c[1], p[0] - c[0]) for _, p in poses])
    assert dist.min() < 0.55 and dist.max() > 1.6  # every shell is reached
    near, far = az[dist < 0.55], az[dist > 1.6]
    # the wall behind the object and the bay's side walls leave only a front arc far out
    assert np.all(np.abs(far) < math.radians(60))
    assert np.ptp(np.unwrap(near)) > np.ptp(np.unwrap(far)) + math.radians(60)


def test_random_views_are_static_discrete_and_within_range() -> None:
    layout = open_room()
    traj = make_trajectory("random", layout, seed=9, n_views=60, fps=2.0)
    assert traj.static_views and traj.duration_s == 30.0
    frames = traj.frame_times()
    assert len(frames) == 60
    c = layout.target_world
    positions = []
    for k, t in enumerate(frames):
        R0, p0 = traj.pose(k / 2.0)
        R1, p1 = traj.pose(k / 2.0 + 0.49)
        assert np.array_equal(R0, R1) and np.array_equal(p0, p1)  # static during a view
        kin = traj.kinematics(t)
        assert not kin.velocity.any() and not kin.omega_cam.any() and not kin.accel.any()
        d = np.linalg.norm(p0 - c)
        assert 0.5 <= d <= 2.0
        off = math.degrees(math.acos(float(R0[:, 2] @ (c - p0) / d)))
        assert off < 8.0
        positions.append(p0)
    steps = np.linalg.norm(np.diff(np.array(positions), axis=0), axis=1)
    assert np.median(steps) > 0.3  # views jump: independent positions


def test_guided_operator_walks_to_the_hinted_position() -> None:
    layout = open_room()
    T_mcs_world = np.linalg.inv(layout.T_world_mcs)
    centre_mcs = T_mcs_world[:3, :3] @ layout.target_world + T_mcs_world[:3, 3]
    d_world = np.array([-math.cos(0.5), 0.0, math.sin(0.5)])  # behind the object, raised
    d_mcs = T_mcs_world[:3, :3] @ d_world
    hint = NavigationHint(2.0, d_mcs, centre_mcs + 2.0 * d_mcs, 1.0, 0.2)
    traj = make_trajectory("guided", layout, seed=1, speed_mps=0.5)
    traj.set_hint(hint)
    goal_world = layout.target_world + 2.0 * d_world
    t = 0.0
    dist = []
    while t < 40.0:
        _, p = traj.pose(t)
        dist.append(np.linalg.norm(p - goal_world))
        t += 0.05
    assert dist[0] > 1.0
    assert min(dist) < 0.02, f"closest approach {min(dist):.3f} m"
    # with no hint it wanders around on the nearest shell
    traj.set_hint(None)
    radii = [np.linalg.norm(traj.pose(t + 0.1 * k)[1] - layout.target_world) for k in range(300)]
    assert abs(np.median(radii) - 2.0) < 0.05
    assert np.ptp([traj.pose(t + 0.1 * k)[1][0] for k in range(300)]) > 0.3


@pytest.mark.parametrize("room", ["pump-plinth", "narrow-bay"])
def test_guided_operator_keeps_the_marker_in_view_close_up(room: str) -> None:
    """Wandering on the 0.5 m shell (no hint), the operator looks at the object and keeps a
    marker it can see within MARKER_AIM_CONE_RAD of the view's centre (plus hand tremor and
    aim jitter), and the object's centre near it, wherever both can be seen: in pump-plinth the Nestmarker lies next to the pump
    and two extra markers of the rig cover the views where it is hidden or too steep
    (issue 10)."""
    from plugins.sim.scene import Scene
    from plugins.sim.trajectory.guided import MARKER_MAX_TILT_RAD

    layout = Scene.load(room).layout()
    traj = make_trajectory("guided", layout, seed=2, start_shell_m=0.5)
    swings = traj.swing_times(60.0)
    off_marker, off_object = [], []
    for t in np.arange(0.0, 60.0, 0.1):
        if any(a - 0.05 <= t <= b + 0.05 for a, b in swings):
            continue
        R, p = traj.pose(float(t))
        best = 180.0
        for centre, normal, _ in layout.markers:
            v = p - centre
            seen = float(v @ normal) / float(np.linalg.norm(v)) >= math.cos(MARKER_MAX_TILT_RAD)
            if seen and not layout.occluded(p, centre + 0.01 * normal):
                cos_m = float(R[:, 2] @ (-v)) / float(np.linalg.norm(v))
                best = min(best, math.degrees(math.acos(min(1.0, cos_m))))
        if best == 180.0 or layout.occluded(p, layout.target_world):
            continue  # no marker, or not the object's centre, can be seen from here
        off_marker.append(best)
        to_obj = layout.target_world - p
        cos_o = float(R[:, 2] @ to_obj) / float(np.linalg.norm(to_obj))
        off_object.append(math.degrees(math.acos(min(1.0, cos_o))))
    assert len(off_marker) > 0.5 * 600  # the check is not vacuous
    cone = math.degrees(MARKER_AIM_CONE_RAD)
    m95, o95 = np.percentile(off_marker, 95), np.percentile(off_object, 95)
    assert m95 < cone + 6.0, f"{room}: marker {m95:.1f}° off the view's centre"
    # the object's centre stays inside the central 60 % of a 65° webcam's ±25° vertical field
    assert o95 < 15.0, f"{room}: object {o95:.1f}° off the view's centre"
    print(f"{room}: 95th percentile marker {m95:.1f}°, object {o95:.1f}° off the centre")


def test_hurried_operator_moves_faster_and_jerks_between_frames() -> None:
    """rush_prob: the same path as the calm operator (same seed), hurried moves
    rush_factor times shorter, each ending in a jerk (listed with the swings) whose peak
    rate is ~3.75·amplitude/duration; at 10 frames per second the poses of consecutive
    frames miss some of the smear it makes — the case the blur gate ρ is for (issue 10)."""
    layout = open_room()
    calm = make_trajectory("guided", layout, seed=4, pause_prob=0.0)
    rushed = make_trajectory("guided", layout, seed=4, pause_prob=0.0, rush_prob=1.0)
    for traj in (calm, rushed):
        traj.pose(30.0)  # plan 30 s of moves
    n = min(len(calm.moves()), len(rushed.moves())) - 1
    d_calm = [b - a for a, b, _ in calm.moves()[1:n]]
    d_rush = [b - a for a, b, _ in rushed.moves()[1:n]]
    np.testing.assert_allclose(np.array(d_calm) / np.array(d_rush), rushed.rush_factor)
    assert rushed.rushed_moves == len(rushed.moves()) - 1 and calm.rushed_moves == 0
    jerks = [(a, b) for a, b in rushed.swing_times(30.0) if b - a == rushed.rush_jerk_s]
    assert len(jerks) >= n - 1
    a, b = jerks[3]
    peak = max(float(np.linalg.norm(rushed.kinematics(t).omega_cam))
               for t in np.linspace(a, b, 41))  # fmt: skip
    assert peak > 0.8 * 3.75 * rushed.rush_jerk_rad / rushed.rush_jerk_s
    f_px, exposure, fps = 804.0, 1.0 / 120.0, 10.0
    missed = 0
    prev = rushed.pose(0.0)[0]
    for k in range(1, int(30 * fps)):
        R = rushed.pose(k / fps)[0]
        smear = float(np.linalg.norm(rushed.kinematics(k / fps).omega_cam)) * f_px * exposure
        seen = float(np.linalg.norm(geometry.axis_angle(prev.T @ R))) * fps * f_px * exposure
        missed += smear > 8.0 and seen < 3.0
        prev = R
    assert missed >= 1


def test_scripted_passes_waypoints_and_pauses(tmp_path) -> None:
    path = tmp_path / "path.toml"
    path.write_text(
        "frame = 'world'\n"
        "[[waypoint]]\nt = 0.0\nposition = [1.5, 0.0, 1.0]\nlook_at = [0.0, 0.0, 0.45]\n"
        "[[waypoint]]\nt = 3.0\nposition = [0.0, 1.5, 1.2]\nlook_at = [0.0, 0.0, 0.45]\n"
        "[[waypoint]]\nt = 4.0\nposition = [0.0, 1.5, 1.2]\nlook_at = [0.0, 0.0, 0.45]\n"
        "[[waypoint]]\nt = 6.0\nposition = [-1.2, -0.6, 0.8]\nlook_at = [0.0, 0.0, 0.3]\n"
    )
    still = {
        "tremor_m": 0.0,
        "tremor_rad": 0.0,
        "aim_jitter_rad": 0.0,
        "roll_jitter_rad": 0.0,
        "swing_rate_hz": 0.0,
    }
    layout = open_room()
    traj = make_trajectory("scripted", layout, path=str(path), **still)
    assert traj.duration_s == 6.0
    for wp in traj.waypoints:
        R, p = traj.pose(wp.t)
        assert np.allclose(p, wp.position, atol=1e-12)
        assert np.allclose(R, geometry.look_at(wp.position, wp.look_at), atol=1e-9)
    kin = traj.kinematics(3.5)  # the pause between t = 3 and 4
    assert np.linalg.norm(kin.velocity) < 1e-9 and np.linalg.norm(kin.omega_cam) < 1e-9
    # minimum-jerk between waypoints: the analytic velocity at mid-move is 1.875·Δp/T
    kin = traj.kinematics(1.5)
    expected = 1.875 * (traj.waypoints[1].position - traj.waypoints[0].position) / 3.0
    assert np.allclose(kin.velocity, expected, atol=1e-6)
    spline = make_trajectory("scripted", layout, path=str(path), interp="spline", **still)
    assert np.allclose(spline.pose(3.0)[1], [0.0, 1.5, 1.2], atol=1e-12)
    assert np.linalg.norm(spline.kinematics(0.0).velocity) < 1e-3  # clamped: at rest at t0


def test_scripted_path_through_an_obstacle_is_refused() -> None:
    wps = [
        {"t": 0, "position": [1.0, 0.0, 0.5], "look_at": [0, 0, 0.45]},
        {"t": 2, "position": [-1.0, 0.0, 0.5], "look_at": [0, 0, 0.45]},
    ]
    with pytest.raises(ConfigError, match=r"leaves the free space .* t = "):
        make_trajectory("scripted", open_room(), waypoints=wps)
    # without a layout the same path is accepted (a layout-free scripted path)
    traj = make_trajectory("scripted", None, waypoints=wps)
    assert np.allclose(traj.pose(2.0)[1], [-1.0, 0.0, 0.5], atol=1e-3)


def test_human_motion_speed_tremor_and_swings() -> None:
    layout = open_room()
    traj = make_trajectory("traditional", layout, seed=4, speed_mps=0.4, swing_rate_hz=0.2)
    # speed: where walking (not turning) sets the pace, the mean speed equals speed_mps
    lengths, durations = [], []
    c = layout.target_world
    for t0, t1, pause in traj.moves()[1:]:
        pts = [traj.pose(t)[1] for t in np.linspace(t0, t1, 60)]
        length = sum(np.linalg.norm(b - a) for a, b in itertools.pairwise(pts))
        da, db = pts[0] - c, pts[-1] - c
        turn = math.acos(np.clip(da @ db / np.linalg.norm(da) / np.linalg.norm(db), -1, 1))
        assert turn / (t1 - t0) <= 0.5 + 1e-3  # never turns faster than turn_rate_rad_s
        if pause or t1 - t0 <= 0.55 or turn / 0.5 > length / 0.4:
            continue
        lengths.append(length)
        durations.append(t1 - t0)
    assert len(lengths) >= 5
    assert sum(lengths) / sum(durations) == pytest.approx(0.4, rel=0.05)
    # swings: fast, and rare
    swings = traj.swing_times(traj.duration_s)
    assert len(swings) >= 5
    for a, b in swings[:5]:
        peak = max(np.linalg.norm(traj.kinematics(t).omega_cam) for t in np.linspace(a, b, 25))
        assert peak > 2.0, f"swing at {a:.1f} s peaks at {peak:.2f} rad/s"
    calm = [
        t for t in np.arange(1.0, 30.0, 0.25) if not any(a - 0.1 < t < b + 0.1 for a, b in swings)
    ]
    calm_speed = [np.linalg.norm(traj.kinematics(t).omega_cam) for t in calm]
    assert max(calm_speed) < 1.3  # 1.875 × turn_rate_rad_s at the minimum-jerk peak + jitter
    # tremor: during a pause the angular velocity is dominated by the 8–12 Hz band
    pause = next((t0, t1) for t0, t1, p in traj.moves() if p and t1 - t0 > 0.8)
    stamps = [
        t
        for t in np.arange(pause[0], pause[1], 1 / 200)
        if not any(a - 0.1 < t < b + 0.1 for a, b in swings)
    ]
    assert len(stamps) > 128
    w = np.array([traj.kinematics(t).omega_cam[0] for t in stamps[:128]])
    spec = np.abs(np.fft.rfft((w - w.mean()) * np.hanning(len(w)))) ** 2
    freqs = np.fft.rfftfreq(len(w), 1 / 200)
    band = spec[(freqs >= 6) & (freqs <= 14)].sum()
    assert band > 0.8 * spec[freqs > 0.5].sum()


def test_minimum_jerk_and_fast_look_at() -> None:
    assert minimum_jerk(0.0) == 0.0 and minimum_jerk(1.0) == 1.0 and minimum_jerk(0.5) == 0.5
    rng = np.random.default_rng(0)
    for _ in range(50):
        eye, target = rng.normal(size=3), rng.normal(size=3)
        assert np.allclose(look_at_fast(eye, target), geometry.look_at(eye, target), atol=1e-12)


def test_bad_input_gives_one_clear_error() -> None:
    layout = open_room()
    with pytest.raises(ConfigError, match="unknown trajectory kind 'spiral'"):
        make_trajectory("spiral", layout)
    with pytest.raises(ConfigError, match="unknown option.*n_views.*'traditional'"):
        make_trajectory("traditional", layout, n_views=3)
    with pytest.raises(ConfigError, match="speed_mps must be > 0"):
        make_trajectory("guided", layout, speed_mps=0.0)
    with pytest.raises(ConfigError, match="needs a scene layout"):
        make_trajectory("random", None)
    with pytest.raises(ConfigError, match="times must increase"):
        make_trajectory(
            "scripted",
            layout,
            waypoints=[
                {"t": 1, "position": [1, 0, 1], "look_at": [0, 0, 0]},
                {"t": 1, "position": [1, 1, 1], "look_at": [0, 0, 0]},
            ],
        )
    with pytest.raises(ConfigError, match="bounds_max"):
        SceneLayout(np.zeros(3), np.eye(4), np.ones(3), np.zeros(3))
