"""``episode_end="time_limit"``: the robot leaves at its termination, the humans walk on."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import crowdnav_mz
from crowdnav_mz import policies
from crowdnav_mz.agents import ORCARobot
from crowdnav_mz.env import ROBOT


def play(episode_end: str, seed: int = 0):
    """An ORCA robot among ORCA humans on simple; every step's returned dicts."""
    env = crowdnav_mz.parallel_env("simple", episode_end=episode_end, robot__kinematics="velocity")
    crowd, robot = policies.make("orca"), ORCARobot()
    crowd.bind(env.crowd_spec())
    robot.bind(env)
    obs, _ = env.reset(seed=seed)
    crowd.reset(seed)
    robot.reset(seed)
    steps = []
    while env.agents:
        v = crowd.act(np.stack([obs[a] for a in env.human_agents]))
        actions = dict(zip(env.human_agents, v))
        if ROBOT in env.agents:
            actions[ROBOT] = robot.act(obs[ROBOT])
        obs, rew, term, trunc, info = env.step(actions)
        steps.append((obs, rew, term, trunc, info, env.world.position.copy(), list(env.agents)))
    return env, steps


def test_the_robot_leaves_and_the_humans_walk_on_until_the_time_limit():
    env, steps = play("time_limit")
    ended = [k for k, s in enumerate(steps) if ROBOT in s[2] and s[2][ROBOT]]
    assert len(ended) == 1
    k = ended[0]
    assert steps[k][4][ROBOT]["event"] == "success"
    assert len(steps) == env.scenario.max_steps          # the humans walk to the time limit
    assert ROBOT in steps[k][0] and ROBOT not in steps[k][6]
    for obs, rew, term, trunc, info, _, agents in steps[k + 1:]:
        assert ROBOT not in obs and ROBOT not in rew and ROBOT not in info and ROBOT not in term
        assert agents == env.human_agents or agents == []
    assert all(s[4]["human_0"]["event"] == "running" for s in steps[:-1])
    assert steps[-1][4]["human_0"]["event"] == "timeout"
    assert all(steps[-1][3][a] for a in env.human_agents)
    # The robot stands where it stopped.
    stopped = steps[k][5][0]
    assert all(np.array_equal(s[5][0], stopped) for s in steps[k:])


def test_until_the_robot_ends_both_modes_play_the_same_steps():
    _, by_robot = play("robot")
    _, by_time = play("time_limit")
    assert len(by_robot) < len(by_time)
    for a, b in zip(by_robot, by_time):
        assert a[1] == b[1] and a[2] == b[2]
        np.testing.assert_array_equal(a[5], b[5])
    assert by_robot[-1][4]["human_0"]["event"] == "success"     # the episode's end, for all


def test_after_the_robot_has_left_its_action_is_refused():
    env = crowdnav_mz.parallel_env("simple", episode_end="time_limit")
    env.reset(seed=0)
    env.set_state(robot_position=env.robot_goal)     # arrives on the first step
    stand = {a: np.zeros(2, np.float32) for a in env.human_agents}
    env.step({ROBOT: 0, **stand})
    assert env.agents == env.human_agents
    with pytest.raises(KeyError, match="robot_0 has left the episode"):
        env.step({ROBOT: 0, **stand})
    with pytest.raises(KeyError, match="missing action"):
        env.step({a: stand[a] for a in env.human_agents[1:]})
    env.step(stand)


def test_the_time_limit_mode_passes_the_parallel_api_test():
    parallel_api_test(crowdnav_mz.parallel_env("simple", episode_end="time_limit"), num_cycles=200)


def test_an_unknown_episode_end_is_refused():
    with pytest.raises(ValueError, match="episode_end must be one of 'robot', 'time_limit'"):
        crowdnav_mz.parallel_env("simple", episode_end="never")
