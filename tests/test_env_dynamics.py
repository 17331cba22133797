"""Hand-built reward, collision, success, timeout and non-stop cases; determinism; spawn rules."""

import math

import numpy as np
import pytest

import crowdnav_mz
from crowdnav_mz._kernels import closest_approach as _closest_approach
from crowdnav_mz.env import ROBOT, holonomic_actions, unicycle_actions

from conftest import ONE_HUMAN

DT = 0.25
UP_FULL = 1 + 5 * 8 + 4  # unicycle: rotation 0 (index 8 of linspace(-pi, pi, 16)), speed 1.0


def one_human_env(scenario_file, kinematics="unicycle", **overrides):
    path = scenario_file(ONE_HUMAN.replace('"holonomic"', f'"{kinematics}"'))
    env = crowdnav_mz.parallel_env(path, **overrides)
    env.reset(seed=0)
    return env


def step(env, robot_action, human_velocity=(0.0, 0.0)):
    actions = {ROBOT: robot_action}
    actions.update({a: np.asarray(human_velocity, dtype=float) for a in env.human_agents})
    return env.step(actions)


def test_action_tables_follow_spec():
    rot, speed = unicycle_actions(1.0)
    assert len(rot) == 81 and rot[0] == 0 and speed[0] == 0
    assert rot[1 + 5 * 0] == pytest.approx(-math.pi) and rot[1 + 5 * 15] == pytest.approx(7 * math.pi / 8)
    assert speed[1:6].tolist() == pytest.approx([0.2, 0.4, 0.6, 0.8, 1.0])
    head, hspeed = holonomic_actions(1.0)
    assert head[1 + 5 * 4] == pytest.approx(math.pi / 2)
    assert hspeed[1:6].tolist() == pytest.approx([(math.exp((k + 1) / 5) - 1) / (math.e - 1) for k in range(5)])
    assert hspeed[5] == pytest.approx(1.0)


def test_progress_reward_and_exact_integration(scenario_file):
    env = one_human_env(scenario_file)
    env.set_state(human_positions=[[4.0, 4.0]], human_goals=[[4.0, 4.0]])
    obs, rew, term, trunc, info = step(env, UP_FULL)
    assert env.world.position[0].tolist() == pytest.approx([0.0, -4.0 + 1.0 * DT], abs=1e-15)
    assert rew[ROBOT] == pytest.approx(0.2 * 0.25)
    assert info[ROBOT]["event"] == "running" and not term[ROBOT] and not trunc[ROBOT]
    # unicycle: turning by -pi/2 (index 4 of the rotations) then moving heads along +x
    obs, rew, *_ = step(env, 1 + 5 * 4 + 4)
    assert env.world.heading[0] == pytest.approx(0.0, abs=1e-12)
    assert env.world.position[0].tolist() == pytest.approx([0.25, -3.75])


def test_discomfort_penalty_uses_closest_surface_distance(scenario_file):
    env = one_human_env(scenario_file)
    # A standing human 0.3 + 0.3 + 0.1 m to the right of the robot: surface distance 0.1 m.
    env.set_state(human_positions=[[0.7, -4.0]], human_goals=[[0.7, -4.0]])
    _, rew, _, _, info = step(env, 0)
    assert info[ROBOT]["min_distance_m"] == pytest.approx(0.1)
    assert info[ROBOT]["discomfort"]
    assert rew[ROBOT] == pytest.approx(0.1 - 0.2)


def test_collision_detected_mid_step_by_closest_approach(scenario_file):
    env = one_human_env(scenario_file)
    # Robot moves +x, the human -x, 0.55 m apart in y: 0.604 m apart (clear) at both ends of
    # the step, 0.55 m (overlapping, radii sum 0.6) half-way through it.
    env.set_state(human_positions=[[0.25, -3.45]], human_goals=[[-3.0, -3.45]])
    start_gap = np.hypot(*(env.world.position[1] - env.world.position[0])) - 0.6
    _, rew, term, trunc, info = step(env, 1 + 5 * 4 + 4, human_velocity=(-1.0, 0.0))
    end_gap = np.hypot(*(env.world.position[1] - env.world.position[0])) - 0.6
    assert start_gap > 0 and end_gap > 0
    assert info[ROBOT]["event"] == "collision" and term[ROBOT] and not trunc[ROBOT]
    assert info[ROBOT]["collided_with"] == "human_0"
    assert all(trunc[a] for a in env.human_agents) and not any(term[a] for a in env.human_agents)
    assert env.agents == []
    d = info[ROBOT]["min_distance_m"]
    assert d == pytest.approx(-0.05)
    progress = 8.0 - math.hypot(0.25, 8.0)  # moving sideways: slightly away from the goal
    assert info[ROBOT]["progress_m"] == pytest.approx(progress)
    assert rew[ROBOT] == pytest.approx(-0.25 + 0.2 * progress + (d - 0.2))
    assert rew["human_0"] == pytest.approx(0.2 * 0.25 - 0.25)


def closest_approach(p_a, v_a, p_b, v_b, dt):
    """The step's closest centre distance between agents a and b (the one kernel)."""
    dp, dv = np.subtract(p_b, p_a), np.subtract(v_b, v_a)
    return _closest_approach(dp[0], dp[1], dv[0], dv[1], dt)


def test_closest_approach_closed_forms():
    # Parallel motion keeps the distance; head-on motion meets at the midpoint in time.
    assert closest_approach(np.zeros(2), np.array([1.0, 0]), np.array([0, 1.0]), np.array([1.0, 0]), 1.0) == pytest.approx(1.0)
    assert closest_approach(np.zeros(2), np.array([1.0, 0]), np.array([2.0, 0.5]), np.array([-1.0, 0]), 2.0) == pytest.approx(0.5)
    # Closest point after the step: clipped at dt.
    assert closest_approach(np.zeros(2), np.zeros(2), np.array([3.0, 0]), np.array([-1.0, 0]), 1.0) == pytest.approx(2.0)
    # Moving apart: closest at t.
    assert closest_approach(np.zeros(2), np.zeros(2), np.array([1.0, 0]), np.array([1.0, 0]), 1.0) == pytest.approx(1.0)


def test_success_reward_and_termination(scenario_file):
    env = one_human_env(scenario_file)
    env.set_state(robot_position=[0.0, 3.6], human_positions=[[4.0, -4.0]], human_goals=[[4.0, -4.0]])
    _, rew, term, trunc, info = step(env, UP_FULL)
    assert info[ROBOT]["event"] == "success" and term[ROBOT] and not trunc[ROBOT]
    assert rew[ROBOT] == pytest.approx(0.25 + 0.2 * 0.25)


def test_collision_takes_priority_over_success(scenario_file):
    env = one_human_env(scenario_file)
    env.set_state(robot_position=[0.0, 3.6], human_positions=[[0.0, 4.3]], human_goals=[[0.0, 4.3]])
    _, _, _, _, info = step(env, UP_FULL)
    assert info[ROBOT]["event"] == "collision"


def test_timeout_is_truncation_for_everyone(scenario_file):
    env = one_human_env(scenario_file)
    env.set_state(human_positions=[[4.0, 4.0]], human_goals=[[4.0, 4.0]])
    for k in range(120):
        _, rew, term, trunc, info = step(env, 0)
        if k < 119:
            assert info[ROBOT]["event"] == "running"
    assert info[ROBOT]["event"] == "timeout" and info[ROBOT]["time_s"] == pytest.approx(30.0)
    assert trunc == {ROBOT: True, "human_0": True} and term == {ROBOT: False, "human_0": False}
    assert rew[ROBOT] == pytest.approx(0.0)
    with pytest.raises(RuntimeError, match="reset"):
        step(env, 0)


def test_non_stop_human_gets_new_goal_after_two_steps_and_stops(scenario_file):
    env = one_human_env(scenario_file)
    env.set_state(human_positions=[[2.0, 2.0]], human_goals=[[2.0, 2.1]],
                  human_velocities=[[0.3, 0.0]])
    _, rew, _, _, info = step(env, 0)
    assert info["human_0"]["goal_reached"] and rew["human_0"] == pytest.approx(0.25 + 0.0)
    assert env.human_goals[0].tolist() == [2.0, 2.1]
    _, rew, _, _, info = step(env, 0)
    assert not info["human_0"]["goal_reached"]
    new_goal = env.human_goals[0]
    assert not np.allclose(new_goal, [2.0, 2.1])
    r = np.hypot(*new_goal)
    assert 4.0 - 0.5 * math.sqrt(2) - 1e-9 <= r <= 4.0 + 0.5 * math.sqrt(2) + 1e-9
    assert np.hypot(*(new_goal - np.array([0.0, 4.0]))) >= 0.8
    assert env.world.velocity[1].tolist() == [0.0, 0.0]
    obs = env._observe()
    assert obs["human_0"][5:7].tolist() == pytest.approx(new_goal.tolist())


def test_human_reward_progress(scenario_file):
    env = one_human_env(scenario_file)
    env.set_state(human_positions=[[3.0, 0.0]], human_goals=[[-3.0, 0.0]])
    _, rew, _, _, _ = step(env, 0, human_velocity=(-1.0, 0.0))
    assert rew["human_0"] == pytest.approx(0.2 * 0.25)


def test_human_human_overlap_costs_the_collision_penalty(scenario_file):
    env = crowdnav_mz.parallel_env(scenario_file(ONE_HUMAN.replace("count = 1", "count = 2")))
    env.reset(seed=0)
    # Two standing humans 0.5 m apart (radii 0.3 + 0.3): both overlap; robot far away.
    env.set_state(human_positions=[[2.0, 0.0], [2.5, 0.0]], human_goals=[[-3.0, 3.0], [3.0, -3.0]])
    _, rew, term, _, info = env.step({ROBOT: 0, "human_0": np.zeros(2), "human_1": np.zeros(2)})
    assert rew["human_0"] == pytest.approx(-0.25) and rew["human_1"] == pytest.approx(-0.25)
    assert info[ROBOT]["event"] == "running" and not term[ROBOT]  # human-human is not terminal
    env.set_state(human_positions=[[2.0, 0.0], [2.7, 0.0]])
    _, rew, *_ = env.step({ROBOT: 0, "human_0": np.zeros(2), "human_1": np.zeros(2)})
    assert rew["human_0"] == pytest.approx(0.0) and rew["human_1"] == pytest.approx(0.0)


def test_observations_are_the_documented_frames(scenario_file):
    env = one_human_env(scenario_file)
    obs = env.set_state(robot_position=[1.0, 0.0], robot_velocity=[0.0, 0.5], robot_heading=0.0,
                        human_positions=[[1.0, 2.0]], human_velocities=[[0.5, 0.0]],
                        human_goals=[[-2.0, 2.0]])
    # Goal (0, 4) seen from (1, 0): direction atan2(4, -1).
    rot = math.atan2(4.0, -1.0)
    c, s = math.cos(rot), math.sin(rot)
    robot = obs[ROBOT]
    assert robot[:2].tolist() == [0.0, 0.0]
    assert robot[2:4].tolist() == pytest.approx([0.5 * s, 0.5 * c], abs=1e-6)
    assert robot[4] == pytest.approx(0.3) and robot[5] == pytest.approx(math.hypot(1, 4))
    assert robot[6] == 0.0 and robot[7] == 1.0
    assert robot[8] == pytest.approx((0.0 - rot + math.pi) % (2 * math.pi) - math.pi)
    rel = np.array([0.0, 2.0])
    assert robot[9:11].tolist() == pytest.approx([rel[0] * c + rel[1] * s, -rel[0] * s + rel[1] * c], abs=1e-6)
    assert robot[11:13].tolist() == pytest.approx([0.5 * c, -0.5 * s], abs=1e-6)
    assert robot[13] == pytest.approx(0.6)
    human = obs["human_0"]
    assert human[:8].tolist() == pytest.approx([1.0, 2.0, 0.5, 0.0, 0.3, -2.0, 2.0, 1.0])
    assert human[8:].tolist() == [0.0] * 7  # invisible robot: the only slot is padding


def test_visible_robot_fills_a_sorted_neighbour_slot():
    env = crowdnav_mz.parallel_env("simple", robot__visible=True)
    obs, _ = env.reset(seed=4)
    p = env.world.position
    for i, agent in enumerate(env.human_agents):
        o = obs[agent]
        slots = o[8:].reshape(5, 7)
        assert slots[:, 6].tolist() == [1.0] * 5
        assert slots[:, 5].sum() == 1.0
        dist = np.hypot(slots[:, 0], slots[:, 1])
        assert np.all(np.diff(dist) >= -1e-6)
        robot_slot = slots[slots[:, 5] == 1.0][0]
        assert robot_slot[:2].tolist() == pytest.approx((p[0] - p[i + 1]).tolist(), abs=1e-5)
        assert robot_slot[4] == pytest.approx(0.3)
    env_hidden = crowdnav_mz.parallel_env("simple")
    obs, _ = env_hidden.reset(seed=4)
    slots = obs["human_0"][8:].reshape(5, 7)
    assert slots[:, 5].sum() == 0.0 and slots[:, 6].tolist() == [1.0, 1.0, 1.0, 1.0, 0.0]


def rollout(env, seed, n=60):
    from crowdnav_mz.policies.linear import Linear

    crowd = Linear()
    crowd.bind(env.crowd_spec())
    obs, _ = env.reset(seed=seed)
    trace = [np.concatenate([obs[a] for a in env.possible_agents])]
    rng = np.random.default_rng(123)
    rewards = []
    for _ in range(n):
        if not env.agents:
            break
        v = crowd.act(env.human_obs_array)
        actions = {ROBOT: int(rng.integers(81))}
        actions.update(zip(env.human_agents, v))
        obs, rew, *_ = env.step(actions)
        trace.append(np.concatenate([obs[a] for a in env.possible_agents]))
        rewards.append([rew[a] for a in env.possible_agents])
    return np.concatenate(trace), np.array(rewards)


def test_two_seeded_rollouts_are_identical_and_seeds_differ():
    a = rollout(crowdnav_mz.parallel_env("complex"), seed=7)
    b = rollout(crowdnav_mz.parallel_env("complex"), seed=7)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    c = rollout(crowdnav_mz.parallel_env("complex"), seed=8)
    assert not np.array_equal(a[0][:50], c[0][:50])
    # Re-seeding the same env reproduces too (no state leaks across episodes).
    env = crowdnav_mz.parallel_env("complex")
    rollout(env, seed=3)
    d = rollout(env, seed=7)
    assert np.array_equal(a[0], d[0])


def test_splits_draw_disjoint_episodes():
    starts = {}
    for split in ("train", "val", "test"):
        env = crowdnav_mz.parallel_env("complex", split=split)
        starts[split] = []
        for seed in range(30):
            env.reset(seed=seed)
            starts[split].append(env.world.position[1:].round(12).tobytes())
    assert len(set(starts["train"]) | set(starts["val"]) | set(starts["test"])) == 90
    env = crowdnav_mz.parallel_env("complex")
    env.reset(seed=5, options={"split": "test"})
    assert env.world.position[1:].round(12).tobytes() == starts["test"][5]


@pytest.mark.parametrize("scenario", ["simple", "complex", "complex_square", "generalization"])
def test_spawn_rules(scenario):
    env = crowdnav_mz.parallel_env(scenario)
    s = env.scenario
    rules = s.human_spawn_rules()
    r = env.world.radius
    for seed in range(60):
        env.reset(seed=seed)
        starts = env.world.position
        goals = np.vstack([env.robot_goal[None], env.human_goals])
        for pts in (starts, goals):
            d = np.hypot(*(pts[:, None] - pts[None]).transpose(2, 0, 1))
            np.fill_diagonal(d, np.inf)
            assert np.all(d >= r[:, None] + r[None] + 0.2 - 1e-12)
        for i, rule in enumerate(rules):
            p, g = starts[i + 1], env.human_goals[i]
            if rule == "circle":
                assert g.tolist() == (-p).tolist()
                assert abs(np.hypot(*p) - 4.0) <= 0.5 * math.sqrt(2) + 1e-9
            else:
                assert p[0] * g[0] <= 0 and abs(p[0]) <= 5 and abs(g[0]) <= 5
                assert abs(p[1]) <= 5 and abs(g[1]) <= 5
    if scenario == "complex":
        assert rules == ["circle"] * 5 + ["square"] * 5


RANDOMISED = """
name = "randomised"
time_step_s = 0.25
time_limit_s = 30.0
[[humans]]
count = 4
spawn = "circle"
radius_range_m = [0.2, 0.5]
v_pref_range_mps = [0.5, 1.5]
[[humans]]
count = 2
spawn = "square"
"""


def test_randomised_humans_draw_radius_and_speed_per_episode(scenario_file):
    path = scenario_file(RANDOMISED, "randomised")
    env = crowdnav_mz.parallel_env(path)
    draws = []
    for seed in (0, 1, 0):
        obs, _ = env.reset(seed=seed)
        r, vp = env.human_radius.copy(), env.human_v_pref.copy()
        draws.append((r, vp))
        assert ((0.2 <= r[:4]) & (r[:4] <= 0.5)).all() and (r[4:] == 0.3).all()
        assert ((0.5 <= vp[:4]) & (vp[:4] <= 1.5)).all() and (vp[4:] == 1.0).all()
        # the world, both observation layouts and the spawn use this episode's values
        np.testing.assert_array_equal(env.world.radius[1:], r)
        np.testing.assert_allclose(env.human_obs_array[:, 4], r, rtol=1e-6)
        np.testing.assert_allclose(env.human_obs_array[:, 7], vp, rtol=1e-6)
        np.testing.assert_allclose(obs[ROBOT][9 + 4::5], r + 0.3, rtol=1e-6)
        p = env.world.position
        gaps = np.hypot(*(p[:, None] - p[None]).transpose(2, 0, 1)) - env.world.radius[:, None] \
            - env.world.radius[None]
        assert gaps[~np.eye(len(p), dtype=bool)].min() >= 0.2 - 1e-9   # spawn clearance
    assert not np.allclose(draws[0][0], draws[1][0]) and not np.allclose(draws[0][1], draws[1][1])
    np.testing.assert_array_equal(draws[0][0], draws[2][0])          # same seed, same crowd
    np.testing.assert_array_equal(draws[0][1], draws[2][1])
    # the action space allows the fastest a human can be (any action in it is valid); each human
    # is held to its own v_pref by the speed limit; beyond the space is an error naming the human
    assert env.action_space("human_0").high[0] == pytest.approx(1.5)
    env.reset(seed=0)
    slow = int(np.argmin(env.human_v_pref[:4]))
    vp = env.human_v_pref[slow]
    assert vp < 1.4
    for action in ([0.9 * vp, 0.9 * vp], [0.0, 1.4]):
        env.step({ROBOT: 0, **{a: np.zeros(2) for a in env.human_agents},
                  f"human_{slow}": np.array(action)})
        assert np.hypot(*env.world.velocity[1 + slow]) == pytest.approx(vp)
    with pytest.raises(ValueError, match=f"action for human_{slow} is outside its space"):
        env.step({ROBOT: 0, **{a: np.zeros(2) for a in env.human_agents},
                  f"human_{slow}": np.array([0.0, 1.6])})
    env.reset(seed=0)
    # a bigger radius collides sooner: collisions use the drawn radii
    big = int(np.argmax(env.human_radius))
    env.set_state(robot_position=[0.0, 0.0],
                  human_positions=[[0.0, 0.3 + env.human_radius[big] - 0.01] if i == big
                                   else [-5.0 + 1.5 * i, 5.0] for i in range(6)])
    _, _, term, _, info = env.step({ROBOT: 0, **{a: np.zeros(2) for a in env.human_agents}})
    assert info[ROBOT]["event"] == "collision" and info[ROBOT]["collided_with"] == f"human_{big}"


def test_randomised_scenario_passes_the_parallel_api_test(scenario_file):
    from pettingzoo.test import parallel_api_test

    parallel_api_test(crowdnav_mz.parallel_env(scenario_file(RANDOMISED, "randomised")),
                      num_cycles=200)


def test_fixed_humans_draw_nothing_extra(scenario_file):
    """A scenario without ranges keeps its episodes (no extra draws from the episode stream)."""
    from crowdnav_mz.env import SPLITS
    from crowdnav_mz.scenario import load_scenario, spawn_humans

    s = load_scenario("simple")
    assert not s.randomised_humans
    env = crowdnav_mz.parallel_env("simple")
    env.reset(seed=5)
    starts, goals = spawn_humans(s, np.random.default_rng(
        np.random.SeedSequence(5, spawn_key=(SPLITS[env.split],))))
    np.testing.assert_array_equal(env.world.position[1:], starts)
    np.testing.assert_array_equal(env.human_goals, goals)


@pytest.mark.parametrize("value,message", [
    ("[0.5, 0.2]", "radius_range_m must have low <= high"),
    ("[0.0, 0.2]", r"radius_range_m\[0\] must be > 0"),
    ("0.3", r"radius_range_m must be a pair \[low, high\]"),
])
def test_bad_ranges_are_named(scenario_file, value, message):
    from crowdnav_mz.scenario import ScenarioError, load_scenario

    path = scenario_file(f'name = "x"\n[[humans]]\ncount = 1\nspawn = "circle"\nradius_range_m = {value}\n')
    with pytest.raises(ScenarioError, match=message):
        load_scenario(path)
