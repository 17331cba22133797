"""Crowds trained with the robot present: the crowd's env driving ``robot_0`` with a robot of a
mix, the robot in the humans' observations, the near-miss and collision terms, the still and
linear robots, robot names, and training with ``--robots`` (resumed exactly)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from pettingzoo.test import parallel_api_test

from crowdnav_mz.agents.orca_robot import ORCARobot
from crowdnav_mz.agents.simple_robots import LinearRobot, StillRobot
from crowdnav_mz.env import ROBOT, CrowdNavParallelEnv
from crowdnav_mz.evaluation import robot_by_name, robot_mix
from crowdnav_mz.human_env import (PARKED_ROBOT, ROBOT_NEAR_MISS, HumanCrowdEnv, evaluate_crowd,
                                   make_vec_env, reset_vec_env)
from crowdnav_mz.policies.learned import load_checkpoint
from crowdnav_mz.spaces import N_DX, N_DY, N_IS_ROBOT, N_MASK, N_RADIUS, NEIGHBOR_DIM, SELF_DIM
from crowdnav_mz.train_humans import Options, train


def _robot_slots(obs: np.ndarray) -> np.ndarray:
    """The neighbour slots ``(m, K, 7)`` of stacked human observations that hold the robot."""
    slots = obs[:, SELF_DIM:].reshape(len(obs), -1, NEIGHBOR_DIM)
    return slots[(slots[..., N_IS_ROBOT] == 1.0) & (slots[..., N_MASK] == 1.0)]


def test_the_crowd_env_is_the_main_env_with_the_robot_driven_inside_and_seen():
    env = HumanCrowdEnv("complex", robots=[LinearRobot()])
    assert isinstance(env.env, CrowdNavParallelEnv) and env.env.episode_end == "time_limit"
    assert env.crowd_spec().robot_visible
    env.reset(seed=4)
    start = env.env.world.position[0].copy()
    assert np.allclose(start, env.scenario.robot.start)           # in the scene, not parked
    for _ in range(6):
        env.step({a: np.zeros(2) for a in env.agents})
    world = env.env.world
    # The linear robot walked towards its goal: 6 steps at v_pref.
    moved = np.linalg.norm(world.position[0] - start)
    assert moved == pytest.approx(6 * env.env.dt * env.env.robot_v_pref, rel=1e-5)
    # Every human sees it, where it is, flagged as the robot.
    obs = env.human_obs_array
    slots = _robot_slots(obs)
    assert len(slots) == env.n_humans
    rel = world.position[0] - world.position[1:]
    assert np.allclose(slots[:, [N_DX, N_DY]], rel, atol=1e-5)
    assert np.allclose(slots[:, N_RADIUS], env.scenario.robot.radius_m)


def test_the_package_entry_point_builds_the_crowd_env_from_robot_names():
    import crowdnav_mz

    env = crowdnav_mz.crowd_env("complex", robots="still,linear")
    assert [type(r).__name__ for r in env.robots] == ["StillRobot", "LinearRobot"]
    assert crowdnav_mz.crowd_env("simple").robots is None


def test_the_robot_blind_crowd_env_parks_the_robot_out_of_sight():
    env = HumanCrowdEnv("complex")
    env.reset(seed=4)
    assert np.allclose(env.env.world.position[0], PARKED_ROBOT)
    assert len(_robot_slots(env.human_obs_array)) == 0 and not env.robot_present
    assert env.robot_event is None


def test_the_crowd_env_with_a_robot_passes_the_pettingzoo_parallel_api_test():
    parallel_api_test(HumanCrowdEnv("complex", robots=[ORCARobot(), StillRobot()]), num_cycles=200)


def test_each_episode_draws_its_robot_from_its_seed():
    robots = [ORCARobot(), StillRobot(), LinearRobot()]
    env = HumanCrowdEnv("complex", robots=robots)
    drawn = []
    for seed in range(30):
        env.reset(seed=seed)
        drawn.append(env.robot_index)
        assert env.robot is robots[env.robot_index]
    assert set(drawn) == {0, 1, 2}
    again = HumanCrowdEnv("complex", robots=[ORCARobot(), StillRobot(), LinearRobot()])
    assert [again.reset(seed=s) and again.robot_index for s in range(30)] == drawn
    # The humans' episode does not depend on which robot was drawn: same spawns as without one.
    blind = HumanCrowdEnv("complex")
    for seed in (0, 7):
        env.reset(seed=seed)
        blind.reset(seed=seed)
        assert np.array_equal(env.env.world.position[1:], blind.env.world.position[1:])
    # Kinematics: the ORCA, still and linear robots act with velocities, the D3QN robot with
    # unicycle actions; each kind gets its own copy of the env.
    mixed = HumanCrowdEnv("complex", robots=robot_mix("still,hyp2nav-e2-complex"))
    assert sorted(e.kinematics for e in mixed._envs.values()) == ["unicycle", "velocity"]


def _still_robot_env(**kw) -> HumanCrowdEnv:
    """One human, the still robot, and the human placed beside the robot at a chosen gap."""
    env = HumanCrowdEnv("simple", robots=[StillRobot()], **kw)
    env.reset(seed=0)
    return env


def _place(env: HumanCrowdEnv, gap: float) -> None:
    e = env.env
    r = e.scenario.robot.radius_m + e.human_radius[0]
    robot = np.asarray(e.scenario.robot.start, float)
    human = robot + np.array([r + gap, 0.0])
    positions = e.world.position[1:].copy()
    positions[0] = human
    positions[1:] = robot + np.array([0.0, 50.0]) + 3.0 * np.arange(1, e.n_humans)[:, None]
    goals = positions.copy()
    goals[0] = human + np.array([0.0, 5.0])                       # a goal away from the robot
    e.set_state(human_positions=positions, human_goals=goals,
                human_velocities=np.zeros_like(positions))


@pytest.mark.parametrize("gap", [0.05, 0.15, 0.5])
def test_a_near_miss_with_the_robot_costs_its_weight_per_metre_inside_the_distance(gap):
    env = _still_robot_env(robot_near_miss=3.0, near_miss_m=0.2)
    _place(env, gap)
    free = _still_robot_env(robot_near_miss=0.0, near_miss_m=0.2)
    _place(free, gap)
    act = {a: np.zeros(2) for a in env.agents}
    _, rew, _, _, info = env.step(act)
    _, rew0, _, _, info0 = free.step(act)
    assert info["human_0"]["robot_gap_m"] == pytest.approx(gap, abs=1e-9)
    assert not info["human_0"]["robot_collided"] and not info["human_0"]["collided"]
    assert rew["human_0"] - rew0["human_0"] == pytest.approx(3.0 * min(0.0, gap - 0.2), abs=1e-12)


def test_overlapping_the_robot_costs_the_collision_weight():
    env = _still_robot_env(robot_near_miss=0.0)
    _place(env, -0.05)
    _, rew, _, _, info = env.step({a: np.zeros(2) for a in env.agents})
    assert info["human_0"]["robot_collided"] and info["human_0"]["collided"]
    assert not info["human_0"]["human_collided"]
    assert rew["human_0"] == pytest.approx(env.scenario.reward.collision, abs=1e-12)
    assert env.robot_event == "collision"                  # the robot's episode ended ...
    assert ROBOT not in env.env.agents and env.agents       # ... the humans' goes on


def test_a_near_miss_between_humans_is_charged_only_when_weighted():
    env = HumanCrowdEnv("complex", robots=[StillRobot()], human_near_miss=5.0, robot_near_miss=0.0)
    free = HumanCrowdEnv("complex", robots=[StillRobot()], robot_near_miss=0.0)
    for e in (env, free):
        e.reset(seed=1)
        pos = e.env.world.position[1:].copy()
        pos[1] = pos[0] + np.array([e.env.human_radius[0] + e.env.human_radius[1] + 0.1, 0.0])
        e.env.set_state(human_positions=pos)
    act = {a: np.zeros(2) for a in env.agents}
    rew = env.step(act)[1]
    rew0 = free.step(act)[1]
    gap = env.env.world.human_gap
    assert gap[0] == pytest.approx(0.1, abs=1e-9)
    for a in ("human_0", "human_1"):
        i = env.index_of(a)
        expected = 5.0 * min(0.0, gap[i] - env.near_miss_m)
        assert rew[a] - rew0[a] == pytest.approx(expected, abs=1e-12)
    assert rew["human_0"] < rew0["human_0"]


def test_crowd_env_argument_errors():
    with pytest.raises(ValueError, match="at least one robot"):
        HumanCrowdEnv("complex", robots=[])
    with pytest.raises(ValueError, match=r"robots\[1\].*no reset and no act"):
        HumanCrowdEnv("complex", robots=[StillRobot(), object()])
    for kw in ({"robot_near_miss": -1.0}, {"human_near_miss": float("nan")}, {"near_miss_m": -0.1}):
        with pytest.raises(ValueError, match=next(iter(kw))):
            HumanCrowdEnv("complex", **kw)


def test_the_still_robot_stands_and_the_linear_robot_walks_to_its_goal_and_stops():
    from crowdnav_mz.wrappers import RobotEnv

    for robot in (StillRobot(), LinearRobot()):
        env = RobotEnv("simple", humans="linear", robot__kinematics="velocity",
                       robot__visible=False)
        if hasattr(robot, "bind"):
            robot.bind(env.env)
        obs, _ = env.reset(seed=0)
        e = env.env
        far = e.world.position[1:] + 100.0          # the humans out of the way, standing
        obs = e.set_state(human_positions=far, human_goals=far)[ROBOT]
        start = e.world.position[0].copy()
        steps = 0
        while True:
            obs, _, term, trunc, info = env.step(robot.act(obs))
            steps += 1
            if term or trunc:
                break
        if isinstance(robot, StillRobot):
            assert info["event"] == "timeout" and np.allclose(e.world.position[0], start)
        else:
            # Straight at v_pref: success on the first step that ends within its radius of the
            # goal, on the line to it.
            d = np.linalg.norm(e.robot_goal - start)
            r = e.scenario.robot.radius_m
            assert info["event"] == "success"
            assert steps == int(np.ceil((d - r) / (e.robot_v_pref * e.dt)))
            gap = e.robot_goal - e.world.position[0]
            assert np.linalg.norm(gap) < r
            assert abs(np.cross(gap, e.robot_goal - start)) < 1e-9
    batch = LinearRobot(time_step_s=0.25).act(np.tile(obs, (3, 1)))
    assert batch.shape == (3, 2)
    with pytest.raises(ValueError, match="at least 9 columns"):
        StillRobot().act(np.zeros(4))
    with pytest.raises(ValueError, match="time_step_s"):
        LinearRobot(time_step_s=0)


def test_robot_names_resolve_to_robots_or_name_the_choices():
    assert isinstance(robot_by_name("still"), StillRobot)
    assert isinstance(robot_by_name("linear"), LinearRobot)
    assert robot_by_name("hyp2nav-e2-complex").name == "hyp2nav-e2-complex"
    assert [type(r).__name__ for r in robot_mix("orca, still")] == ["ORCARobot", "StillRobot"]
    with pytest.raises(ValueError, match="unknown robot 'nobody'.*hyp2nav-e2-complex"):
        robot_by_name("nobody")
    with pytest.raises(ValueError, match="twice"):
        robot_mix("orca,orca")
    with pytest.raises(ValueError, match="comma-separated"):
        robot_mix("orca,,still")
    with pytest.raises(FileNotFoundError):
        robot_by_name("no/such/file.pt")


def test_a_vectorised_crowd_env_with_robots_shows_each_copy_its_robot():
    vec = make_vec_env("complex", 3, 0, robots=[LinearRobot()])
    try:
        obs, _ = reset_vec_env(vec, 11)
        n = vec.rows_per_copy
        for _ in range(4):
            obs, *_ = vec.step(np.zeros((3 * n, 2), np.float32))
        for j in range(3):
            assert len(_robot_slots(obs[j * n:(j + 1) * n])) == n
    finally:
        vec.close()


def test_evaluate_crowd_with_a_robot_counts_robot_overlaps_and_near_misses():
    blind = evaluate_crowd("linear", "complex", episodes=4)
    seen = evaluate_crowd("linear", "complex", episodes=4, robots=[StillRobot()])
    assert blind["robot_collision_rate"] == 0.0 and blind["robot_near_miss_rate"] == 0.0
    # Linear humans walk through the robot standing at the edge of the circle when it is on
    # their line; counted among the collisions, apart from the human-human ones.
    assert seen["robots"] == ["still"]
    assert seen["robot_collision_rate"] > 0 and seen["robot_near_miss_rate"] > 0
    assert seen["collision_rate"] >= seen["human_collision_rate"]
    assert seen["collision_rate"] <= seen["human_collision_rate"] + seen["robot_collision_rate"]


def _opts(out, **kw):
    base = dict(scenario="simple", updates=2, num_envs=2, rollout=24, epochs=2, minibatches=2,
                validate_every=2, val_episodes=2, checkpoint_every=1, out=str(out), progress=False,
                robots="orca,still,linear")
    base.update(kw)
    return Options(**base)


def test_training_with_a_robot_mix_resumes_exactly_and_records_the_mix(tmp_path):
    train(_opts(tmp_path / "a", updates=3))
    train(_opts(tmp_path / "b", updates=2))
    train(_opts(tmp_path / "b", updates=3, resume=True))
    a = load_checkpoint(tmp_path / "a" / "last.pt")
    b = load_checkpoint(tmp_path / "b" / "last.pt")
    for k in a["actor"]:
        assert torch.equal(a["actor"][k], b["actor"][k]), k
    assert a["config"]["robots"] == "orca,still,linear"
    assert a["config"]["robot_near_miss"] == ROBOT_NEAR_MISS
    with pytest.raises(ValueError, match="different options.*robots"):
        train(_opts(tmp_path / "b", updates=4, resume=True, robots="still"))
    # Without the mix the same run is a different run (the robot is parked).
    train(_opts(tmp_path / "c", updates=1, robots=""))
    train(_opts(tmp_path / "c1", updates=1))
    c, c1 = load_checkpoint(tmp_path / "c" / "last.pt"), load_checkpoint(tmp_path / "c1" / "last.pt")
    assert "robots" not in c["config"]
    assert not all(torch.equal(c1["actor"][k], c["actor"][k]) for k in c["actor"])
    with pytest.raises(ValueError, match="unknown robot 'nobody'"):
        train(_opts(tmp_path / "d", robots="nobody"))
    with pytest.raises(ValueError, match="robot_near_miss"):
        train(_opts(tmp_path / "e", robot_near_miss=-1.0))


def test_the_shipped_reactive_crowd_was_trained_with_robots_and_keeps_away_from_them():
    from crowdnav_mz import policies

    crowd = policies.make("learned_reactive")
    assert crowd.name == "learned_reactive"
    assert crowd.info["config"]["robots"] == "orca,still,linear"
    assert "--robots orca,still,linear" in crowd.info["manifest"]["command"]
    blind = policies.make("learned")
    assert "robots" not in blind.info["config"]                  # the robot-blind one stays
    robot = [ORCARobot()]
    reactive = evaluate_crowd(crowd, "complex", episodes=20, split="val", robots=robot)
    seen_by_blind = evaluate_crowd(blind, "complex", episodes=20, split="val", robots=robot)
    assert reactive["goal_rate"] >= 0.9
    assert reactive["robot_near_miss_rate"] < seen_by_blind["robot_near_miss_rate"] / 3
    assert reactive["robot_collision_rate"] <= seen_by_blind["robot_collision_rate"]


def test_training_can_start_from_a_trained_crowd(tmp_path):
    from crowdnav_mz.crowd_training import crowd_net_from

    start = load_checkpoint("default")
    train(_opts(tmp_path / "a", updates=1, init="default", lr=1e-6))
    a = load_checkpoint(tmp_path / "a" / "last.pt")
    assert a["config"]["init"] == "default"
    # One update at a tiny learning rate moves the weights a little from the file's, not from
    # a fresh network's.
    assert any(not torch.equal(a["actor"][k], v) for k, v in start["actor"].items())
    for k, v in start["actor"].items():
        assert torch.allclose(a["actor"][k], v, atol=1e-4), k
    net, has_critic, _ = crowd_net_from("default")
    assert not has_critic and net.hidden == 64
    with pytest.raises(ValueError, match="--hidden 32 differs from the 64"):
        train(_opts(tmp_path / "b", updates=1, init="default", hidden=32))
    with pytest.raises(ValueError, match="neither a shipped model"):
        train(_opts(tmp_path / "c", updates=1, init="nobody"))
