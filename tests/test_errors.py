"""Bad input fails loudly, naming the agent, key or value."""

import numpy as np
import pytest

import crowdnav_mz
from crowdnav_mz import ScenarioError, load_scenario, policies
from crowdnav_mz.env import ROBOT


def valid_actions(env):
    acts = {a: np.zeros(2) for a in env.human_agents}
    acts[ROBOT] = 0
    return acts


@pytest.fixture
def env():
    e = crowdnav_mz.parallel_env("simple")
    e.reset(seed=0)
    return e


def test_unknown_agent(env):
    acts = valid_actions(env)
    acts["human_9"] = np.zeros(2)
    with pytest.raises(KeyError, match="unknown agent.*'human_9'"):
        env.step(acts)
    with pytest.raises(KeyError, match="unknown agent 'robot_1'"):
        env.action_space("robot_1")


def test_missing_action(env):
    acts = valid_actions(env)
    del acts["human_3"]
    with pytest.raises(KeyError, match="missing action.*human_3"):
        env.step(acts)


@pytest.mark.parametrize("bad", [81, -1, 1.5, True, "3", None, np.array([1, 2])])
def test_discrete_robot_action_outside_space(env, bad):
    acts = valid_actions(env)
    acts[ROBOT] = bad
    with pytest.raises(ValueError, match=r"action for robot_0 must be an integer in \[0, 81\)"):
        env.step(acts)


def test_numpy_integer_actions_accepted(env):
    acts = valid_actions(env)
    acts[ROBOT] = np.int64(7)
    env.step(acts)
    acts[ROBOT] = np.array(7)
    env.step(acts)


@pytest.mark.parametrize("bad,match", [
    (np.array([np.nan, 0.0]), "human_2 is not finite"),
    (np.array([0.0, np.inf]), "human_2 is not finite"),
    (np.array([1.5, 0.0]), r"human_2 is outside its space.*±1.0"),
    (np.zeros(3), r"human_2 must be a \(vx, vy\) velocity of shape \(2,\)"),
    ("fast", r"human_2 must be a \(vx, vy\) velocity"),
])
def test_human_action_errors(env, bad, match):
    acts = valid_actions(env)
    acts["human_2"] = bad
    with pytest.raises(ValueError, match=match):
        env.step(acts)


def test_human_speed_inside_box_is_limited_to_v_pref(env):
    acts = valid_actions(env)
    acts["human_1"] = np.array([1.0, 1.0])
    p0 = env.world.position[2].copy()
    env.step(acts)
    moved = env.world.position[2] - p0
    assert np.hypot(*moved) == pytest.approx(0.25)
    assert moved[0] == pytest.approx(moved[1])


def test_velocity_robot_errors():
    env = crowdnav_mz.parallel_env("simple", robot__kinematics="velocity")
    env.reset(seed=0)
    acts = valid_actions(env)
    acts[ROBOT] = np.array([np.nan, 0.0])
    with pytest.raises(ValueError, match="robot_0 is not finite"):
        env.step(acts)
    acts[ROBOT] = np.array([0.0, -2.0])
    with pytest.raises(ValueError, match="robot_0 is outside its space"):
        env.step(acts)
    acts[ROBOT] = np.array([1.0, 1.0])
    _, _, _, _, info = env.step(acts)
    assert info[ROBOT]["speed_limited"]


def test_bad_reset_arguments(env):
    with pytest.raises(ValueError, match="seed must be a non-negative integer"):
        env.reset(seed=-1)
    with pytest.raises(ValueError, match="split must be one of train, val, test"):
        env.reset(seed=0, options={"split": "holdout"})
    with pytest.raises(ValueError, match="split must be one of"):
        crowdnav_mz.parallel_env("simple", split="dev")
    with pytest.raises(ValueError, match="render_mode"):
        crowdnav_mz.parallel_env("simple", render_mode="ascii")


def test_unknown_scenario_name():
    with pytest.raises(ScenarioError, match="unknown scenario 'crowded'.*complex, complex_square"):
        load_scenario("crowded")
    with pytest.raises(ScenarioError, match="does not exist"):
        load_scenario("/nonexistent/dir/mine.toml")


def test_unknown_keys_name_the_key(scenario_file):
    with pytest.raises(ScenarioError, match="unknown key 'robot.radius'"):
        load_scenario(scenario_file('name = "x"\n[robot]\nradius = 0.3\n'))
    with pytest.raises(ScenarioError, match=r"unknown key 'humans\[0\].speed'"):
        load_scenario(scenario_file('name = "x"\n[[humans]]\ncount = 2\nspawn = "circle"\nspeed = 1\n'))
    with pytest.raises(ScenarioError, match="unknown key 'timestep'"):
        load_scenario(scenario_file('name = "x"\ntimestep = 0.1\n'))
    with pytest.raises(ScenarioError, match="unknown key 'reward.succes'"):
        crowdnav_mz.parallel_env("simple", reward__succes=1.0)


@pytest.mark.parametrize("body,match", [
    ('name = "x"\n[[humans]]\ncount = 2\nspawn = "circle"\nradius_m = -0.3\n', r"humans\[0\].radius_m must be > 0"),
    ('name = "x"\n[robot]\nradius_m = 0\n', r"robot.radius_m must be > 0"),
    ('name = "x"\n[[humans]]\ncount = 200\nspawn = "circle"\n', r"humans\[0\].count = 200.*at most \d+ fit"),
    ('name = "x"\n[[humans]]\ncount = 2\nspawn = "spiral"\n', r"humans\[0\].spawn must be one of 'circle', 'square', 'static'"),
    ('name = "x"\n[[humans]]\ncount = 2.5\nspawn = "circle"\n', r"humans\[0\].count must be an integer"),
    ('name = "x"\ntime_step_s = 0.0\n', "time_step_s must be > 0"),
    ('name = "x"\ntime_step_s = 1.0\ntime_limit_s = 0.5\n', "time_limit_s .* must be at least time_step_s"),
    ('name = "x"\n[robot]\nkinematics = "diff"\n', "robot.kinematics must be one of 'unicycle', 'holonomic', 'velocity'"),
    ('name = "x"\n[robot]\nstart = [0.0]\n', r"robot.start must be a pair \[x, y\]"),
    ('name = "x"\n[robot]\nvisible = 1\n', "robot.visible must be true or false"),
    ('name = "x"\n[crowd]\ngoal_reach_steps = 0\n', "crowd.goal_reach_steps must be >= 1"),
    ('name = "x"\n[reward]\ndiscomfort_dist_m = -1.0\n', "reward.discomfort_dist_m must be >= 0"),
    ('name = "x"\n[[obstacles]]\nvertices = [[0.0, 0.0]]\n', r"obstacles\[0\].vertices must list at least two"),
    ('description = "no name"\n', "missing key 'name'"),
    ('name = "x"\n[robot\n', "not valid TOML"),
])
def test_impossible_values_name_the_key(scenario_file, body, match):
    with pytest.raises(ScenarioError, match=match):
        load_scenario(scenario_file(body))


def test_crowd_that_cannot_be_placed_fails_at_reset_naming_the_group(scenario_file):
    # Passes the packing bound but random sequential placement cannot fit it.
    path = scenario_file('name = "x"\n[[humans]]\ncount = 14\nspawn = "circle"\nnoise_m = 0.0\n')
    env = crowdnav_mz.parallel_env(path)
    with pytest.raises(ScenarioError, match=r"humans\[0\]: could not place human"):
        for seed in range(20):
            env.reset(seed=seed)


def test_policy_registry_errors():
    with pytest.raises(ValueError, match="unknown crowd policy 'orcaa'; registered: jupedsim_avm, jupedsim_cfsm, jupedsim_cfsm_weidmann, jupedsim_sfm, learned, learned_reactive, linear, orca, social_force, social_force_body;"):
        policies.make("orcaa")
    with pytest.raises(ValueError, match="cannot import module 'no_such_pkg.mod'"):
        policies.make("no_such_pkg.mod:Cls")
    with pytest.raises(ValueError, match="has no 'Nope'"):
        policies.make("crowdnav_mz.policies.linear:Nope")
    with pytest.raises(TypeError, match="reset\\(seed\\) and act\\(obs\\)"):
        policies.make(object())
    with pytest.raises(ValueError, match="time_step_s must be > 0"):
        policies.make("linear", time_step_s=-1.0)


def test_draw_seed_needs_an_episode_and_follows_its_seed():
    e = crowdnav_mz.parallel_env("simple")
    with pytest.raises(RuntimeError, match="call reset"):
        e.draw_seed()
    e.reset(seed=3)
    first = e.draw_seed()
    e.reset(seed=3)
    assert e.draw_seed() == first                      # the episode's seed fixes it
    e.reset(seed=4)
    assert e.draw_seed() != first
    assert e.human_speed_bounds.tolist() == [1.0] * e.n_humans
