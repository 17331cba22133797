"""Obstacles mean their real shape to everything, and scenarios that load but cannot work are
refused at load, naming the key and the bound."""

import math

import numpy as np
import pytest

import crowdnav_mz
from crowdnav_mz import ScenarioError, load_scenario
from crowdnav_mz._kernels import signed_wall_distance
from crowdnav_mz.evaluate import make_robot
from crowdnav_mz.policies.orca import ORCA
from crowdnav_mz.rendering import draw_frame, world_to_pixel
from crowdnav_mz.scenario import obstacle_edges
from crowdnav_mz.world import World

# A U open towards +y around the point (0, -8): arms 0.2 m thick, the inner walls 0.8 m from
# the point, so a 0.3 m robot standing there has 0.5 m of clearance; the point is inside the
# U's convex hull.
U = [[-1.0, -9.0], [1.0, -9.0], [1.0, -7.0], [0.8, -7.0], [0.8, -8.8], [-0.8, -8.8], [-0.8, -7.0],
     [-1.0, -7.0]]
U_START = [0.0, -8.0]


def _u_scenario(**overrides):
    return load_scenario("simple", robot__start=U_START, robot__goal=[0.0, 8.0],
                         obstacles=[{"vertices": U}], **overrides)


@pytest.mark.parametrize("crowd", ["orca", "social_force", "linear", "learned"])
def test_standing_robot_in_a_u_shaped_obstacle_does_not_collide(crowd):
    env = crowdnav_mz.make_robot_env(_u_scenario(), humans=crowd)
    env.reset(seed=0)
    world = env.env.world
    assert world.obstacle_distance(0) == pytest.approx(0.5)
    for _ in range(10):
        _, _, term, trunc, info = env.step(0)            # unicycle action 0: stand still
        assert info["event"] == "running", info
        assert not term and not trunc
    assert world.position[0].tolist() == U_START


def test_orca_robot_leaves_the_u_without_touching_it():
    robot = make_robot("orca")
    env = crowdnav_mz.make_robot_env(_u_scenario(robot__kinematics="velocity"), humans="orca")
    robot.bind(env.env)
    obs, _ = env.reset(seed=0)
    robot.reset(0)
    for _ in range(10):
        obs, _, _, _, info = env.step(robot.act(obs))
        assert info["event"] == "running", info
        assert env.env.world.obstacle_distance(0) > 0.0
    assert env.env.world.position[0, 1] > -6.5              # out through the opening


def test_world_queries_use_the_real_polygon():
    w = World(np.array([0.3, 0.05]), obstacles=[U])
    w.set_state(np.array([U_START, [0.0, -8.9]]))            # agent 1 wholly inside the bottom bar
    w.step(np.zeros((2, 2)))
    assert not w.obstacle_contact_during_step(0)
    assert w.obstacle_contact_during_step(1)
    assert w.obstacle_distance(1) == pytest.approx(-0.1 - 0.05)
    up, right, down = w.ray_cast(U_START, np.array([math.pi / 2, 0.0, -math.pi / 2]), 5.0,
                                 include_agents=False)
    assert (up, right, down) == pytest.approx((5.0, 0.8, 0.8))   # up leaves through the opening
    assert w.ray_cast([0.0, -8.9], np.array([0.0, 1.0]), 5.0, include_agents=False).tolist() == [0, 0]
    # the humans' kernels and the spawn rules read the same edges
    walls, polygon = obstacle_edges([U])
    assert walls.shape == (8, 4) and polygon.tolist() == [1] * 8
    assert signed_wall_distance(*U_START, walls, polygon) == pytest.approx(0.8)
    assert signed_wall_distance(0.0, -8.9, walls, polygon) == pytest.approx(-0.1)


def test_rendering_draws_the_polygon_not_its_hull():
    kw = dict(extent_m=(-2.0, 2.0, -10.0, -6.0), size_px=(200, 200))
    frame = draw_frame(positions=np.array([[5.0, 5.0]]), radii=np.array([0.1]), obstacles=[U], **kw)
    cavity, arm = world_to_pixel(np.array([[0.37, -7.63], [0.9, -7.63]]), **kw).astype(int)
    assert frame[cavity[1], cavity[0]].tolist() == [255, 255, 255]   # the notch stays empty
    assert frame[arm[1], arm[0]].tolist() == [150, 150, 150]         # the arm is filled


def test_humans_spawn_clear_of_a_non_convex_obstacle():
    s = load_scenario("simple", obstacles=[{"vertices": [[x, y + 4.0] for x, y in U]}])
    w = World(np.concatenate([[s.robot.radius_m], s.human_radii()]),
              [o.vertices for o in s.obstacles])
    from crowdnav_mz.scenario import spawn_humans

    for seed in range(30):
        starts, goals = spawn_humans(s, np.random.default_rng(seed))
        for pts in (starts, goals):
            w.set_state(np.vstack([[0.0, -20.0], pts]))
            gaps = [w.obstacle_distance(i) for i in range(1, w.n_agents)]
            assert min(gaps) >= s.crowd.spawn_clearance_m - 1e-9


BAD_SHAPES = [
    ([[1.0, 1.0], [1.0, 1.0], [1.0, 1.0]],
     r"vertices\[1\] repeats vertices\[0\] \(\[1.0, 1.0\]\): a zero-length edge"),
    ([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 0.0]],
     r"vertices\[3\] repeats vertices\[0\] \(\[0.0, 0.0\]\): a polygon closes by itself,"
     r" leave the repeated first vertex out"),
    ([[3.0, 3.0], [3.0, 3.0]], r"zero-length wall: vertices\[1\] equals vertices\[0\] \(\[3.0, 3.0\]\)"),
    ([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]], r"zero area: all its vertices lie on one line"),
    ([[0.0, 0.0], [0.1, 0.3], [1.0, 3.0]], r"zero area"),          # collinear up to round-off
    ([[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]],
     r"self-intersecting: edge vertices\[0\]-vertices\[1\] meets edge vertices\[2\]-vertices\[3\]"),
    ([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [2.0, 0.0], [0.0, 3.0]],   # a vertex touching an edge
     r"self-intersecting: edge vertices\[0\]-vertices\[1\] meets edge vertices\[2\]-vertices\[3\]"),
    ([[0.0, 0.0], [2.0, 0.0], [1.0, 0.0], [1.0, 1.0]],
     r"self-intersecting: it folds back on itself at vertices\[1\]"),
]
WALLS = [{"vertices": [[-6.0, 6.0], [-5.0, 6.0]]}, {"vertices": [[-6.0, 7.0], [-5.0, 7.0]]}]


@pytest.mark.parametrize("verts,match", BAD_SHAPES)
def test_degenerate_obstacles_are_refused_by_name_everywhere(verts, match):
    with pytest.raises(ScenarioError, match=r"^obstacles\[2\]\.vertices: " + match):
        load_scenario("simple", obstacles=WALLS + [{"vertices": verts}])
    with pytest.raises(ValueError, match=r"^obstacles\[1\]: " + match):
        World(np.array([0.3]), obstacles=[WALLS[0]["vertices"], verts])
    with pytest.raises(ValueError, match=r"^ORCA obstacles: obstacles\[0\]: " + match):
        ORCA(obstacles=[verts])
    with pytest.raises(ValueError, match=r"^obstacles\[0\]: " + match):
        draw_frame(positions=np.zeros((1, 2)), radii=np.array([0.3]), obstacles=[np.array(verts)])


def test_social_force_refuses_a_zero_length_wall_as_the_world_does():
    from crowdnav_mz.policies.social_force import SocialForce

    with pytest.raises(ValueError, match=r"SocialForce walls\[1\] has zero length \(\[1.0, 1.0, 1.0, 1.0\]\)"):
        SocialForce(walls=[[0.0, 0.0, 1.0, 0.0], [1.0, 1.0, 1.0, 1.0]])


def test_non_finite_vertices_are_refused_by_name(scenario_file):
    path = scenario_file('name = "x"\n[[obstacles]]\nvertices = [[0.0, 0.0], [nan, 1.0], [1.0, 1.0]]\n')
    with pytest.raises(ScenarioError, match=r"obstacles\[0\]\.vertices\[1\]\[0\] must be finite, got nan"):
        load_scenario(path)
    with pytest.raises(ValueError, match=r"obstacles\[0\]: vertices\[1\] is not finite \(\[inf, 1.0\]\)"):
        World(np.array([0.3]), obstacles=[[[0.0, 0.0], [math.inf, 1.0], [1.0, 1.0]]])


def test_valid_shapes_load_in_either_orientation():
    for verts in (U, U[::-1], [[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.5], [1.0, 0.0]]):
        load_scenario("simple", obstacles=[{"vertices": verts}])
        World(np.array([0.3]), obstacles=[verts])


UNWORKABLE = [
    (dict(robot__start=[-3.0, 0.0]), r"robot.start \[-3.0, 0.0\] is inside obstacles\[0\]"),
    (dict(robot__goal=[-3.0, 0.25]),
     r"robot.goal \[-3.0, 0.25\] is 0.15 m from obstacles\[0\], closer than robot.radius_m = 0.3"),
    (dict(robot__start=[5.0, -0.35]),
     r"robot.start \[5.0, -0.35\] is 0.25 m from obstacles\[1\], closer than robot.radius_m = 0.3"),
    (dict(robot__goal=[0.0, 1e300]),
     r"robot.goal\[1\] must be within ±10000 m \(scenario.COORDINATE_LIMIT_M\), got 1e\+300"),
    (dict(time_step_s=1e-300),
     r"time_step_s must be between 0.001 and 10 s \(scenario.TIME_STEP_RANGE_S\), got 1e-300"),
    (dict(time_step_s=60.0, time_limit_s=600.0),
     r"time_step_s must be between 0.001 and 10 s \(scenario.TIME_STEP_RANGE_S\), got 60.0"),
    (dict(time_step_s=0.001, time_limit_s=1000.0),
     r"time_limit_s / time_step_s = 1000 / 0.001 = 1e\+06 steps; an episode may have at most"
     r" 100000 \(scenario.MAX_EPISODE_STEPS\)"),
    (dict(robot__radius_m=1e5), r"robot.radius_m must be <= 10000 m \(scenario.COORDINATE_LIMIT_M\)"),
    (dict(robot__v_pref_mps=1e300), r"robot.v_pref_mps must be <= 100 m/s \(scenario.MAX_SPEED_MPS\)"),
    (dict(obstacles=[{"vertices": [[0.0, 0.0], [2e4, 0.0]]}]),
     r"obstacles\[0\].vertices\[1\]\[0\] must be within ±10000 m \(scenario.COORDINATE_LIMIT_M\)"),
    (dict(humans=[{"count": 2, "spawn": "circle", "circle_radius_m": 9999.8}]),
     r"humans\[0\].circle_radius_m \+ humans\[0\].noise_m = 10000.3 m must be <= 10000 m"
     r" \(scenario.COORDINATE_LIMIT_M\)"),
    (dict(humans=[{"count": 2, "spawn": "square", "square_height_m": 1e300}]),
     r"humans\[0\].square_height_m must be <= 10000 m"),
    (dict(humans=[{"count": 2, "spawn": "circle", "radius_range_m": [0.2, 1e9]}]),
     r"humans\[0\].radius_range_m\[1\] must be <= 10000 m"),
    (dict(humans=[{"count": 2, "spawn": "circle", "v_pref_range_mps": [0.5, 1e3]}]),
     r"humans\[0\].v_pref_range_mps\[1\] must be <= 100 m/s \(scenario.MAX_SPEED_MPS\)"),
    (dict(crowd__new_goal_circle_radius_m=1e6),
     r"crowd.new_goal_circle_radius_m must be <= 10000 m"),
]


@pytest.mark.parametrize("overrides,match", UNWORKABLE)
def test_scenarios_that_cannot_work_are_refused_naming_key_and_bound(overrides, match):
    with pytest.raises(ScenarioError, match="^" + match):
        load_scenario("doorway", **overrides)


def test_the_bounds_are_inclusive_and_shipped_scenarios_are_inside_them():
    s = load_scenario("doorway", robot__goal=[-3.0, 0.4], time_step_s=0.01, time_limit_s=1000.0)
    assert s.max_steps == 100_000
    load_scenario("simple", robot__goal=[1e4, -1e4], time_step_s=10.0, time_limit_s=10.0)
    for name in crowdnav_mz.available_scenarios():
        load_scenario(name)


def test_unworkable_scenario_file_is_refused_at_load(scenario_file):
    path = scenario_file('name = "x"\ntime_step_s = 1e-300\n')
    with pytest.raises(ScenarioError, match=r"time_step_s must be between 0.001 and 10 s"):
        crowdnav_mz.parallel_env(path)


def test_a_directory_is_not_a_scenario_file(tmp_path):
    folder = tmp_path / "x.toml"
    folder.mkdir()
    with pytest.raises(ScenarioError, match=r"scenario file '.*x\.toml' is a directory, not a scenario file$"):
        load_scenario(folder)
    with pytest.raises(ScenarioError, match=r"scenario file '.*x\.toml' is a directory"):
        crowdnav_mz.parallel_env(str(folder))
    with pytest.raises(ScenarioError, match=r"'.*plain' is a directory, not a scenario file; shipped scenarios: "):
        (tmp_path / "plain").mkdir()
        load_scenario(tmp_path / "plain")
    with pytest.raises(ScenarioError, match=r"scenario file '.*y\.toml' does not exist"):
        load_scenario(tmp_path / "y.toml")
