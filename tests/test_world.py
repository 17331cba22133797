"""The pymunk world: exact integration, obstacle contacts (swept circles), distances, ray casts."""

import math

import numpy as np
import pytest

import crowdnav_mz
from crowdnav_mz.env import ROBOT
from crowdnav_mz.world import World


def test_integration_is_exact_and_state_is_a_copy():
    w = World(np.array([0.3, 0.3]), time_step_s=0.25)
    w.set_state(np.array([[0.1, 0.2], [1.0, -1.0]]))
    v = np.array([[0.3, -0.7], [1e-3, 0.9]])
    w.step(v)
    assert w.position.tolist() == [[0.1 + 0.3 * 0.25, 0.2 + -0.7 * 0.25], [1.0 + 1e-3 * 0.25, -1.0 + 0.9 * 0.25]]
    st = w.state()
    st["position"][0] = 99.0
    assert w.position[0, 0] != 99.0


def test_pymunk_bodies_follow_the_arrays_lazily():
    w = World(np.array([0.3, 0.2]))
    w.set_state(np.array([[0.0, 0.0], [2.0, 0.0]]))
    w.step(np.array([[1.0, 0.0], [0.0, 0.0]]))
    w.sync()
    assert tuple(w.bodies[0].position) == pytest.approx((0.25, 0.0))
    assert len(w.space.shapes) == 2


def test_wall_contact_with_swept_circle_and_distance():
    wall = [(1.0, -5.0), (1.0, 5.0)]
    w = World(np.array([0.3]), obstacles=[wall], time_step_s=0.25)
    w.set_state(np.array([[0.0, 0.0]]))
    assert w.obstacle_distance(0) == pytest.approx(0.7)
    w.step(np.array([[1.0, 0.0]]))      # to x = 0.25: 0.45 m of clearance left
    assert not w.obstacle_contact_during_step(0)
    w.set_state(np.array([[0.5, 0.0]]))
    w.step(np.array([[1.0, 0.0]]))      # x 0.5 -> 0.75: the circle reaches x = 1.05
    assert w.obstacle_contact_during_step(0)
    assert w.obstacle_distance(0) == pytest.approx(-0.05)


def test_jumping_through_a_thin_wall_is_a_contact():
    w = World(np.array([0.05]), obstacles=[[(0.0, -1.0), (0.0, 1.0)]], time_step_s=1.0)
    w.set_state(np.array([[-0.5, 0.0]]))
    w.step(np.array([[1.0, 0.0]]))      # ends at x = +0.5, clear of the wall at both ends
    assert w.obstacle_distance(0) > 0
    assert w.obstacle_contact_during_step(0)


def test_polygon_obstacle_and_starting_inside():
    square = [(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)]
    w = World(np.array([0.1]), obstacles=[square], time_step_s=0.25)
    w.set_state(np.array([[0.0, 0.0]]))
    w.step(np.array([[0.0, 0.0]]))
    assert w.obstacle_contact_during_step(0)
    w.set_state(np.array([[2.0, 0.0]]))
    assert w.obstacle_distance(0) == pytest.approx(1.4)


def test_ray_cast_hits_agents_and_walls():
    wall = [(3.0, -5.0), (3.0, 5.0)]
    w = World(np.array([0.3, 0.5]), obstacles=[wall])
    w.set_state(np.array([[0.0, 0.0], [0.0, 2.0]]))
    d = w.ray_cast((0.0, 0.0), np.array([0.0, math.pi / 2, math.pi]), 10.0, exclude=0)
    assert d.tolist() == pytest.approx([3.0, 1.5, 10.0])
    d = w.ray_cast((0.0, 0.0), np.array([math.pi / 2]), 10.0, include_agents=False, exclude=0)
    assert d.tolist() == pytest.approx([10.0])


def test_bad_world_input():
    with pytest.raises(ValueError, match="radii"):
        World(np.array([0.3, -0.1]))
    with pytest.raises(ValueError, match=r"obstacles\[0\] needs at least two \(x, y\) vertices"):
        World(np.array([0.3]), obstacles=[[(0.0, 0.0)]])
    with pytest.raises(ValueError, match=r"obstacles\[1\]: vertices\[1\] repeats vertices\[0\]"):
        World(np.array([0.3]), obstacles=[[(0.0, 0.0), (1.0, 0.0)], [(1, 1), (1, 1), (1, 1)]])


def test_convex_polygons_behave_as_pymunk_polys_did():
    """Edges plus the exact inside test give a convex polygon the contacts and signed distances
    of a pymunk Poly (the world's former shape): the shipped doorway's boxes are unchanged."""
    import pymunk

    box = [(0.7, -0.1), (6.0, -0.1), (6.0, 0.1), (0.7, 0.1)]
    space = pymunk.Space()
    poly = pymunk.Poly(space.static_body, box)
    space.add(poly)
    w = World(np.array([0.3]), obstacles=[box], time_step_s=0.25)
    rng = np.random.default_rng(0)
    for p0, v in zip(rng.uniform([0.0, -1.0], [7.0, 1.0], (400, 2)), rng.uniform(-1, 1, (400, 2))):
        w.set_state(p0[None])
        w.step(v[None])
        ref_d = space.point_query_nearest(tuple(w.position[0]), 1e3, pymunk.ShapeFilter()).distance
        assert w.obstacle_distance(0) == pytest.approx(ref_d - 0.3, abs=1e-9)
        ref_hit = (space.segment_query_first(tuple(p0), tuple(w.position[0]), 0.3,
                                             pymunk.ShapeFilter()) is not None or ref_d < 0.3)
        assert w.obstacle_contact_during_step(0) == ref_hit


def test_overlapping_polygons_mean_their_union():
    a = [(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0)]
    b = [(1.0, 0.0), (3.0, 0.0), (3.0, 2.0), (1.0, 2.0)]
    w = World(np.array([0.05]), obstacles=[a, b])
    for x, inside in ((0.5, True), (1.5, True), (2.5, True), (3.5, False)):
        w.set_state(np.array([[x, 1.0]]))
        w.step(np.zeros((1, 2)))
        assert w.obstacle_contact_during_step(0) == inside, x


def test_robot_hitting_a_scenario_wall_is_a_collision(scenario_file):
    path = scenario_file('name = "walled"\n[robot]\nkinematics = "holonomic"\n'
                         '[[obstacles]]\nvertices = [[-2.0, -3.5], [2.0, -3.5]]\n')
    env = crowdnav_mz.parallel_env(path)
    env.reset(seed=0)
    up = 1 + 5 * 4 + 4  # holonomic heading pi/2, full speed
    events = []
    for _ in range(4):
        _, _, term, _, info = env.step({ROBOT: up})
        events.append(info[ROBOT]["event"])
        if term[ROBOT]:
            break
    assert events == ["collision"]   # from y=-4 to -3.75: the circle reaches -3.45 > -3.5
    assert info[ROBOT]["collided_with"] == "obstacle"


def _reference_closest_approach(p_a, v_a, p_b, v_b, dt):
    """Closest centre distance over [0, dt] under linear relative motion, in numpy (broadcast)."""
    dp, dv = p_b - p_a, v_b - v_a
    a = (dv * dv).sum(-1)
    b = (dp * dv).sum(-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        tau = np.where(a > 0.0, np.clip(-b / np.where(a > 0.0, a, 1.0), 0.0, dt), 0.0)
    closest = dp + dv * tau[..., None]
    return np.sqrt((closest * closest).sum(-1))


def test_step_integrates_once_and_measures_the_step():
    """World.step integrates bit for bit as p + v·dt and returns the robot's closest approaches
    (those of World.closest_approach_to, and of an independent numpy formula) and the humans'
    end-of-step gaps; the env's goal distances come from the same positions."""
    from crowdnav_mz import _kernels

    rng = np.random.default_rng(0)
    n = 12
    pos = rng.uniform(-4, 4, (n + 1, 2))
    vel = rng.uniform(-1, 1, (n + 1, 2))
    vel[3] = vel[0]                                   # no relative motion: closest at t
    radius = rng.uniform(0.2, 0.4, n + 1)
    goals = rng.uniform(-4, 4, (n, 2))
    w = World(radius, time_step_s=0.25)
    w.set_state(pos)
    d_robot, gap = w.step(vel)
    assert np.array_equal(w.position, pos + vel * 0.25) and np.array_equal(w.prev_position, pos)
    assert np.array_equal(w.velocity, vel) and w.velocity is not vel
    assert np.array_equal(d_robot, w.closest_approach_to(0, slice(1, None)))
    ref = _reference_closest_approach(pos[0], vel[0], pos[1:], vel[1:], 0.25) - radius[0] - radius[1:]
    assert d_robot == pytest.approx(ref, abs=1e-12)
    assert d_robot[2] == pytest.approx(np.hypot(*(pos[3] - pos[0])) - radius[0] - radius[3], abs=1e-15)
    d = np.hypot(*(w.position[1:, None] - w.position[None, 1:]).transpose(2, 0, 1)) \
        - radius[1:, None] - radius[None, 1:]
    np.fill_diagonal(d, np.inf)
    assert gap == pytest.approx(d.min(axis=1), abs=1e-12)
    gb, ga = np.empty(n), np.empty(n)
    robot_before, robot_after = _kernels.goal_distances(w.prev_position, w.position,
                                                        np.array([0.0, 4.0]), goals, gb, ga)
    assert ga == pytest.approx(np.hypot(*(goals - w.position[1:]).T), abs=1e-15)
    assert gb == pytest.approx(np.hypot(*(goals - pos[1:]).T), abs=1e-15)
    assert robot_after == pytest.approx(np.hypot(*(np.array([0.0, 4.0]) - w.position[0])), abs=1e-15)
    assert robot_before == pytest.approx(np.hypot(*(np.array([0.0, 4.0]) - pos[0])), abs=1e-15)
    with pytest.raises(ValueError, match="velocity must have shape"):
        w.step(vel[1:])


def test_one_wall_contact_path_for_every_agent():
    """obstacle_gaps (end of step) and obstacle_contact_during_step (swept) take any agents:
    a human jumping through a thin wall touched it during the step but does not overlap it at
    the end; one ending across the wall overlaps it; the sweep includes the end-of-step overlap."""
    wall = [(0.0, -1.0), (0.0, 1.0)]
    w = World(np.array([0.3, 0.05, 0.2, 0.1]), obstacles=[wall], time_step_s=1.0)
    w.set_state(np.array([[-3.0, 0.0], [-0.5, 0.0], [-0.5, 0.5], [2.0, 0.0]]))
    w.step(np.array([[0.0, 0.0], [1.0, 0.0], [0.4, 0.0], [0.0, 0.0]]))
    gaps = w.obstacle_gaps()
    assert gaps == pytest.approx([2.7, 0.45, 0.1 - 0.2, 1.9])
    assert w.obstacle_gaps(slice(1, None)) == pytest.approx(gaps[1:])
    assert w.obstacle_distance(2) == pytest.approx(gaps[2])
    assert w.obstacle_contact_during_step([0, 1, 2, 3]).tolist() == [False, True, True, False]
    assert w.obstacle_contact_during_step(1) is True
    free = World(np.array([0.3, 0.3]))
    assert free.obstacle_gaps().tolist() == [math.inf, math.inf]
    assert free.obstacle_contact_during_step([0, 1]).tolist() == [False, False]


def test_the_env_time_step_is_the_worlds_and_the_scenarios():
    env = crowdnav_mz.parallel_env("simple", time_step_s=0.1)
    assert env.dt == env.world.time_step_s == env.scenario.time_step_s == 0.1
    assert env.crowd_spec().time_step_s == 0.1
    env.reset(seed=0)
    env.step({ROBOT: 0, **{a: np.zeros(2) for a in env.human_agents}})
    assert env.time_s == pytest.approx(0.1)
    with pytest.raises(AttributeError):
        env.world.time_step_s = 0.5
