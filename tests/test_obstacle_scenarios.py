"""The corridor and doorway scenarios: spawning clear of walls, crowds that keep out of them, and
the world's wall distances against a reference."""

import numpy as np
import pytest

import crowdnav_mz
from crowdnav_mz.scenario import load_scenario, spawn_humans


def _wall_gaps(points, radius, walls, closed):
    """Distance from each centre to the nearest wall minus the radius; -1 inside a polygon."""
    from crowdnav_mz._kernels import clear_of_obstacles

    gaps = []
    for (x, y), r in zip(points, radius):
        a, b = walls[:, :2], walls[:, 2:]
        e = b - a
        t = np.clip(((np.array([x, y]) - a) * e).sum(1) / (e * e).sum(1), 0, 1)
        d = np.hypot(*(np.array([x, y]) - a - t[:, None] * e).T).min()
        gaps.append(d - r if clear_of_obstacles(x, y, 0.0, walls, closed) else -1.0)
    return np.array(gaps)


@pytest.mark.parametrize("name", ["corridor", "doorway"])
def test_spawns_and_goals_are_clear_of_the_walls(name):
    s = load_scenario(name)
    walls, closed = s.wall_segments(), s.wall_closed()
    r = s.human_radii()
    for seed in range(200):
        starts, goals = spawn_humans(s, np.random.default_rng(seed))
        for pts in (starts, goals):
            assert (_wall_gaps(pts, r, walls, closed) >= s.crowd.spawn_clearance_m - 1e-9).all()
        if name == "corridor":                       # inside the corridor, one half to the other
            assert (np.abs(starts[:, 1]) <= 1.1).all() and (np.abs(goals[:, 1]) <= 1.1).all()
            assert (np.sign(starts[:, 0]) != np.sign(goals[:, 0])).all()


def test_polygon_interiors_are_rejected():
    from crowdnav_mz._kernels import clear_of_obstacles

    s = load_scenario("doorway")
    w, c = s.wall_segments(), s.wall_closed()
    assert w.shape == (8, 4) and c.tolist() == [1] * 4 + [2] * 4      # obstacles[i] -> i + 1
    assert load_scenario("corridor").wall_closed().tolist() == [0, 0]  # walls bound no polygon
    assert not clear_of_obstacles(-3.0, 0.0, 0.0, w, c)        # inside the left box
    assert clear_of_obstacles(0.0, 0.0, 0.5, w, c)             # in the door, 0.7 from both boxes
    assert not clear_of_obstacles(0.0, 0.0, 0.8, w, c)
    assert clear_of_obstacles(-3.0, 1.0, 0.3, w, c)


@pytest.mark.parametrize("name,crowd", [("corridor", "orca"), ("corridor", "social_force"),
                                        ("corridor", "linear"), ("corridor", "learned"),
                                        ("doorway", "orca"), ("doorway", "social_force"),
                                        ("doorway", "learned")])
def test_crowds_keep_humans_out_of_the_walls(name, crowd):
    env = crowdnav_mz.make_robot_env(name, humans=crowd)
    s = env.env.scenario
    walls, closed = s.wall_segments(), s.wall_closed()
    worst = np.inf
    for seed in range(3):
        env.reset(seed=seed)
        for _ in range(120):
            _, _, term, trunc, _ = env.step(0)
            ref = _wall_gaps(env.env.world.position[1:], env.env.human_radius, walls, closed)
            gaps = env.env.world.obstacle_gaps(slice(1, None))   # the world's one wall path
            outside = ref > -1.0
            assert gaps[outside] == pytest.approx(ref[outside], abs=1e-12)
            assert (gaps[~outside] < 0).all()
            worst = min(worst, ref.min())
            if term or trunc:
                break
    assert worst > -0.02, worst                      # never inside a wall (ORCA: within rounding)


# ---------------------------------------------------------------- cluttered and corridor_room
# Two room scenarios with furniture. The ORCA robot's rates on 300 test episodes (ORCA crowd)
# were measured when the scenarios were designed: cluttered 69.7 % success, 19.3 % collisions
# with humans, 0 with obstacles; corridor_room 66.3 / 24.7 / 0. The linear robot collides in
# every episode of both: cluttered 93 % with obstacles, corridor_room 99 % with humans, and
# with no humans 100 % with obstacles in both. These tests hold the geometry those numbers
# depend on.

ROOMS = ["cluttered", "corridor_room"]
MIN_FURNITURE_GAP_M = 1.2
"""Every gap between two obstacles of the room scenarios: room for a 0.3 m robot or human."""


def _segments_cross(p, q, walls):
    """Whether segment ``p``-``q`` meets any of ``walls`` ``(k, 4)`` (touching included)."""
    a, b = walls[:, :2], walls[:, 2:]

    def orient(u, v, w):
        return np.sign((v[..., 0] - u[..., 0]) * (w[..., 1] - u[..., 1])
                       - (v[..., 1] - u[..., 1]) * (w[..., 0] - u[..., 0]))

    p, q = np.broadcast_to(p, a.shape), np.broadcast_to(q, a.shape)
    return bool(((orient(p, q, a) != orient(p, q, b)) & (orient(a, b, p) != orient(a, b, q))).any())


def _segment_distance(s, t):
    """Distance between two segments ``x1, y1, x2, y2`` that do not cross."""
    def to_segment(p, seg):
        a, b = seg[:2], seg[2:]
        e = b - a
        u = np.clip(np.dot(p - a, e) / np.dot(e, e), 0.0, 1.0)
        return np.hypot(*(p - a - u * e))

    return min(to_segment(s[:2], t), to_segment(s[2:], t), to_segment(t[:2], s),
               to_segment(t[2:], s))


@pytest.mark.parametrize("name", ROOMS)
def test_room_scenarios_load_by_name(name):
    assert name in crowdnav_mz.available_scenarios()
    s = load_scenario(name)
    assert s.name == name and s.obstacles and s.n_humans >= 8
    assert (s.time_step_s, s.time_limit_s) == (0.25, 30.0)
    assert not s.robot.visible and s.crowd.non_stop


@pytest.mark.parametrize("name", ROOMS)
def test_room_start_and_goal_are_clear_but_the_straight_line_is_blocked(name):
    from crowdnav_mz._kernels import signed_wall_distance

    s = load_scenario(name)
    walls, closed = s.wall_segments(), s.wall_closed()
    start, goal = np.array(s.robot.start), np.array(s.robot.goal)
    for p in (start, goal):
        assert signed_wall_distance(p[0], p[1], walls, closed) >= s.robot.radius_m + 0.5
    assert _segments_cross(start, goal, walls)
    line = start + np.linspace(0.0, 1.0, 2001)[:, None] * (goal - start)       # 5 mm apart
    inside = [signed_wall_distance(x, y, walls, closed) < 0.0 for x, y in line]
    assert any(inside)                           # the line runs through a solid piece


@pytest.mark.parametrize("name", ROOMS)
def test_room_furniture_leaves_passable_gaps(name):
    s = load_scenario(name)
    walls, closed = s.wall_segments(), s.wall_closed()
    for i, j in ((i, j) for i in range(len(s.obstacles)) for j in range(i + 1, len(s.obstacles))):
        a, b = walls[closed == i + 1], walls[closed == j + 1]
        gap = min(_segment_distance(e, f) for e in a for f in b)
        assert gap >= MIN_FURNITURE_GAP_M - 1e-3, (name, i, j, gap)


@pytest.mark.parametrize("name", ROOMS)
def test_room_spawns_keep_every_human_clear_of_the_furniture(name):
    from crowdnav_mz._kernels import signed_wall_distance
    from crowdnav_mz.env import CrowdNavParallelEnv

    env = CrowdNavParallelEnv(name, split="test")
    s = env.scenario
    walls, closed = s.wall_segments(), s.wall_closed()
    margin = env.human_radius + s.crowd.spawn_clearance_m
    for seed in range(20):
        env.reset(seed=seed)
        gaps = env.world.obstacle_gaps(slice(1, None))
        assert (gaps >= s.crowd.spawn_clearance_m - 1e-9).all(), (seed, gaps.min())
        goal_gaps = [signed_wall_distance(x, y, walls, closed) for x, y in env.human_goals]
        assert (np.array(goal_gaps) >= margin - 1e-9).all(), seed


def _walls_above_and_below(s, x, y):
    """Nearest obstacle edge straight above and straight below ``(x, y)`` (inf: none)."""
    walls = s.wall_segments()
    up, down = np.inf, np.inf
    for x1, y1, x2, y2 in walls:
        if min(x1, x2) <= x <= max(x1, x2) and x1 != x2:
            wy = y1 + (x - x1) / (x2 - x1) * (y2 - y1)
            if wy > y:
                up = min(up, wy - y)
            else:
                down = min(down, y - wy)
    return up, down


def test_corridor_room_robot_starts_in_the_corridor_and_ends_in_the_room():
    s = load_scenario("corridor_room")
    up, down = _walls_above_and_below(s, *s.robot.start)
    assert up < 1.5 and down < 1.5                       # walls either side, close
    assert 2.5 <= up + down <= 3.0                       # a 2.5-3 m corridor
    assert up == pytest.approx(down)                     # on its axis
    up, down = _walls_above_and_below(s, *s.robot.goal)
    assert min(up, down) > 1.5                           # the goal is out in the room


def test_corridor_room_humans_start_in_the_corridor_or_the_room_never_behind_it():
    """The corridor's walls are solid blocks, so the spawn rule rejects every draw of the
    origin-centred regions that falls behind them. Corridor walkers start along it, and room
    crossers start in the room or on the corridor's axis."""
    s = load_scenario("corridor_room")
    mouth_x = -3.0
    corridor = [g.spawn for g in s.humans].index("square")
    first = sum(g.count for g in s.humans[:corridor])
    walkers = slice(first, first + s.humans[corridor].count)
    in_corridor = 0
    for seed in range(200):
        starts, goals = spawn_humans(s, np.random.default_rng(seed))
        for pts in (starts, goals):
            behind = pts[:, 0] < mouth_x
            assert (np.abs(pts[behind, 1]) <= 1.4 - 0.5 + 1e-9).all()   # inside, 0.5 m clear
        assert (np.abs(starts[walkers, 1]) <= 0.9).all()
        assert (np.sign(starts[walkers, 0]) != np.sign(goals[walkers, 0])).all()
        in_corridor += int((starts[walkers, 0] < mouth_x).sum())
    assert in_corridor > 200                     # walkers do start inside the corridor
