"""The batched world: K worlds stepped together give each world the ParallelEnv's episodes, to the
bit, whatever the number of threads; resets, idle worlds and bad inputs."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from crowdnav_mz import policies
from crowdnav_mz._kernels import swept_wall_contact
from crowdnav_mz.batched import EVENTS, BatchedCrowdEnv, using_threads
from crowdnav_mz.env import ROBOT, CrowdNavParallelEnv
from crowdnav_mz.scenario import available_scenarios
from crowdnav_mz.wrappers import RobotEnv

THREADS = min(2, numba.config.NUMBA_NUM_THREADS)


def _crowd(env, name=None):
    crowd = policies.make(name or env.scenario.crowd.policy)
    crowd.bind(env.crowd_spec())
    return crowd


def _actions(rng, env, k):
    if env.kinematics == "velocity":
        return rng.uniform(-0.7, 0.7, (k, 2)) * env.robot_v_pref
    return rng.integers(0, 81, k)


def _compare_with_parallel_envs(scenario, k, steps, first_seed=40, threads=1, **overrides):
    """Drive K single envs and one batched env with the same actions; assert equality."""
    batch = BatchedCrowdEnv(scenario, k, split="test", threads=threads, **overrides)
    crowd = _crowd(batch)
    robot_obs, human_obs = batch.reset(seed=first_seed)
    envs = [CrowdNavParallelEnv(scenario, split="test", **overrides) for _ in range(k)]
    obs = [e.reset(seed=first_seed + i)[0] for i, e in enumerate(envs)]
    rng = np.random.default_rng(1)
    n = batch.n_humans
    episodes = 0
    for t in range(steps):
        for i, e in enumerate(envs):
            assert np.array_equal(obs[i][ROBOT], robot_obs[i]), (t, i)
            assert np.array_equal(e.human_obs_array, human_obs[i]), (t, i)
        acts = _actions(rng, batch, k)
        with using_threads(threads):
            hv = np.asarray(crowd.act(human_obs.reshape(k * n, -1))).reshape(k, n, 2)
        res = batch.step(acts, hv)
        for i, e in enumerate(envs):
            a = {ROBOT: acts[i]}
            a.update(zip(e.human_agents, hv[i]))
            o, r, term, trunc, info = e.step(a)
            assert r[ROBOT] == res.robot_reward[i]
            assert [r[h] for h in e.human_agents] == res.human_reward[i].tolist()
            assert info[ROBOT]["event"] == EVENTS[res.event[i]]
            assert (term[ROBOT], trunc[ROBOT]) == (res.terminated[i], res.truncated[i])
            assert info[ROBOT]["min_distance_m"] == res.min_distance_m[i]
            assert info[ROBOT]["progress_m"] == res.progress_m[i]
            assert info[ROBOT]["speed_limited"] == res.speed_limited[i]
            assert info[ROBOT]["time_s"] == res.time_s[i]
            hit = info[ROBOT]["collided_with"]
            assert res.hit[i] == (-1 if hit is None else -2 if hit == "obstacle"
                                  else int(hit.split("_")[1]))
            assert [info[h]["goal_reached"] for h in e.human_agents] == res.goal_reached[i].tolist()
            assert [info[h]["collided"] for h in e.human_agents] == res.collided[i].tolist()
            if not e.agents:                       # ended: the batched world reset itself
                episodes += 1
                j = res.ended.tolist().index(i)
                assert np.array_equal(o[ROBOT], res.final_robot_obs[j])
                assert np.array_equal(e.human_obs_array, res.final_human_obs[j])
                assert res.reset[i]
                o, _ = e.reset()                   # the stream goes on, as in the batch
            obs[i] = o
        assert set(res.ended.tolist()) == {i for i in range(k) if res.done[i]}
        robot_obs, human_obs = res.robot_obs, res.human_obs
    return episodes


@pytest.mark.parametrize("scenario", available_scenarios())
def test_batched_worlds_equal_parallel_envs_step_for_step(scenario):
    """Every scenario, obstacles included: the same observations, rewards, flags and infos as
    K ParallelEnvs with the same seeds and actions, across episode ends (autoreset)."""
    episodes = _compare_with_parallel_envs(scenario, 4, 130)
    assert episodes >= 1


@pytest.mark.parametrize("kinematics", ["holonomic", "velocity"])
def test_batched_worlds_equal_parallel_envs_for_every_kinematics(kinematics):
    _compare_with_parallel_envs("doorway", 3, 90, robot__kinematics=kinematics)
    _compare_with_parallel_envs("complex", 3, 60, robot__kinematics=kinematics,
                                robot__visible=True)


def test_batched_randomised_humans_equal_parallel_envs(scenario_file):
    from tests.test_env_dynamics import RANDOMISED

    path = scenario_file(RANDOMISED, "randomised")
    assert _compare_with_parallel_envs(path, 3, 150) >= 1


@pytest.mark.parametrize("scenario", ["doorway", "complex"])
def test_time_limit_episodes_equal_parallel_envs(scenario):
    """episode_end="time_limit": the robot leaves at its success or collision and stands still,
    the humans walk on to the time limit — the ParallelEnv's episodes, with the distances the
    crowd's env reads (robot approach, human gaps, wall gaps)."""
    k = 3
    batch = BatchedCrowdEnv(scenario, k, split="val", episode_end="time_limit")
    crowd = _crowd(batch)
    batch.reset(seed=2)
    envs = [CrowdNavParallelEnv(scenario, split="val", episode_end="time_limit") for _ in range(k)]
    for i, e in enumerate(envs):
        e.reset(seed=2 + i)
    rng = np.random.default_rng(4)
    n = batch.n_humans
    left = 0
    straight = 1 + 5 * 8 + 4              # no turn, full speed: the robot heads for its goal
    for t in range(2 * batch.max_steps):
        acts = np.where(rng.random(k) < 0.8, straight, rng.integers(0, 81, k))
        hv = np.asarray(crowd.act(batch.human_obs.reshape(k * n, -1))).reshape(k, n, 2)
        was_in = batch.robot_in.copy()
        res = batch.step(acts, hv)
        for i, e in enumerate(envs):
            a = dict(zip(e.human_agents, hv[i]))
            if ROBOT in e.agents:
                a[ROBOT] = acts[i]
            assert (ROBOT in e.agents) == was_in[i]
            o, r, term, trunc, info = e.step(a)
            w = e.world
            assert np.array_equal(w.position, batch.position[i] if not res.reset[i]
                                  else w.position)
            assert [r[h] for h in e.human_agents] == res.human_reward[i].tolist()
            assert np.array_equal(w.robot_approach, res.robot_gap[i])
            assert np.array_equal(w.human_gap, res.human_gap[i])
            assert np.array_equal(w.obstacle_gaps(slice(1, None)), res.wall_gap[i])
            if ROBOT in r:
                assert r[ROBOT] == res.robot_reward[i]
                assert term[ROBOT] == res.terminated[i]
                left += bool(term[ROBOT])
            if not e.agents:
                assert res.done[i] and res.reset[i]
                e.reset()
            else:
                assert not res.done[i]
                assert np.array_equal(e.human_obs_array, res.human_obs[i])
    assert left >= 1


@pytest.mark.skipif(THREADS < 2, reason="needs two numba threads")
def test_thread_count_does_not_change_results():
    """64 worlds (640 human rows: ORCA splits them across threads too) on one and two threads."""
    runs = []
    for threads in (1, THREADS):
        env = BatchedCrowdEnv("complex", 64, threads=threads)
        crowd = _crowd(env)
        env.reset(seed=5)
        rng = np.random.default_rng(0)
        trace = []
        for _ in range(60):
            with using_threads(threads):
                hv = crowd.act(env.human_obs.reshape(640, -1)).reshape(64, 10, 2)
            res = env.step(rng.integers(0, 81, 64), hv)
            trace.append((res.robot_obs, res.human_obs, res.robot_reward, res.human_reward,
                          res.event.copy(), res.ended))
        runs.append(trace)
    for a, b in zip(*runs):
        for x, y in zip(a, b):
            assert np.array_equal(x, y)
    assert sum(len(t[5]) for t in runs[0]) > 0            # some episodes ended and restarted


def test_queued_seeds_start_the_next_episodes_and_idle_worlds_wait():
    env = BatchedCrowdEnv("simple", 2, split="val", autoreset=True)
    env.reset(seed=[3, 9])
    env.queue_seeds([11])
    ref = CrowdNavParallelEnv("simple", split="val")
    ref_obs, _ = ref.reset(seed=11)
    crowd = _crowd(env)
    started = None
    for _ in range(env.max_steps + 1):
        res = env.step(np.zeros(2, dtype=np.int64), crowd.act(env.human_obs.reshape(10, -1))
                       .reshape(2, 5, 2))
        if len(res.ended):
            started = int(res.ended[0])
            break
    assert started is not None
    assert env.queued == 0 and env.episode_seeds[started] == 11
    assert np.array_equal(res.robot_obs[started], ref_obs[ROBOT])

    idle = BatchedCrowdEnv("simple", 2, autoreset=False)
    idle.reset(seed=0)
    idle.deactivate([1])
    before = idle.position[1].copy()
    res = idle.step(np.array([0, 999]), np.zeros((2, 5, 2)))   # world 1's bad action is ignored
    assert res.active.tolist() == [True, False]
    assert np.array_equal(idle.position[1], before)
    idle.deactivate([0])
    with pytest.raises(RuntimeError, match="no active world"):
        idle.step(np.zeros(2, dtype=np.int64), np.zeros((2, 5, 2)))
    idle.reset_worlds([1], seeds=[4])
    single = CrowdNavParallelEnv("simple")
    assert np.array_equal(idle.robot_obs[1], single.reset(seed=4)[0][ROBOT])


def test_crowd_seed_draws_match_robot_env():
    """draw_crowd_seeds: a world's episodes are RobotEnv's (which draws its crowd's seed)."""
    env = BatchedCrowdEnv("complex", 2, split="test", draw_crowd_seeds=True)
    crowd = _crowd(env)
    env.reset(seed=7)
    ref = RobotEnv("complex", split="test")
    obs, _ = ref.reset(seed=7)
    ended = False
    for _ in range(200):
        res = env.step(np.zeros(2, dtype=np.int64),
                       crowd.act(env.human_obs.reshape(20, -1)).reshape(2, 10, 2))
        o, r, term, trunc, _ = ref.step(0)
        assert r == res.robot_reward[0]
        if term or trunc:
            o, _ = ref.reset()
            ended = True
            assert res.reset[0]
            assert np.array_equal(o, res.robot_obs[0])
            break
    assert ended


def test_bad_inputs_name_the_world_and_the_agent():
    env = BatchedCrowdEnv("simple", 3)
    env.reset(seed=0)
    ok_h = np.zeros((3, 5, 2))
    with pytest.raises(ValueError, match=r"robot actions must be integers in \[0, 81\) of shape \(3,\)"):
        env.step(np.zeros(2, dtype=np.int64), ok_h)
    with pytest.raises(ValueError, match=r"robot actions must be integers"):
        env.step(np.zeros(3), ok_h)
    with pytest.raises(ValueError, match=r"action for robot_0 of world 2 must be an integer in \[0, 81\), got 81"):
        env.step(np.array([0, 5, 81]), ok_h)
    with pytest.raises(ValueError, match=r"human velocities must have shape \(3, 5, 2\)"):
        env.step(np.zeros(3, dtype=np.int64), np.zeros((3, 4, 2)))
    bad = ok_h.copy()
    bad[1, 3] = [np.nan, 0.0]
    with pytest.raises(ValueError, match=r"action for human_3 of world 1 is not finite"):
        env.step(np.zeros(3, dtype=np.int64), bad)
    bad = ok_h.copy()
    bad[2, 0] = [1.5, 0.0]
    with pytest.raises(ValueError, match=r"action for human_0 of world 2 is outside its space"):
        env.step(np.zeros(3, dtype=np.int64), bad)
    vel = BatchedCrowdEnv("simple", 2, robot__kinematics="velocity")
    vel.reset(seed=0)
    with pytest.raises(ValueError, match=r"robot actions must have shape \(2, 2\)"):
        vel.step(np.zeros(2), np.zeros((2, 5, 2)))
    with pytest.raises(ValueError, match=r"action for robot_0 of world 1 is outside its space"):
        vel.step(np.array([[0.0, 0.0], [2.0, 0.0]]), np.zeros((2, 5, 2)))
    with pytest.raises(ValueError, match="num_worlds must be an integer >= 1"):
        BatchedCrowdEnv("simple", 0)
    with pytest.raises(ValueError, match="threads must be an integer >= 1"):
        BatchedCrowdEnv("simple", 2, threads=0)
    with pytest.raises(ValueError, match=r"reset\(\) takes one seed per world \(3\), got 2"):
        env.reset(seed=[1, 2])
    with pytest.raises(ValueError, match=r"world index must be an integer in \[0, 3\), got 3"):
        env.reset_worlds([3])
    with pytest.raises(ValueError, match="seed must be a non-negative integer"):
        env.queue_seeds([-1])


def test_swept_wall_contact_agrees_with_pymunk():
    """The compiled swept-circle test against pymunk's segment query with a radius, on random
    sweeps past random walls (the ParallelEnv and the batched world both use it)."""
    import pymunk

    rng = np.random.default_rng(3)
    hits = 0
    for _ in range(3000):
        a, b = rng.uniform(-2, 2, 2), rng.uniform(-2, 2, 2)
        p0 = rng.uniform(-3, 3, 2)
        p1 = p0 + rng.uniform(-0.4, 0.4, 2)
        r = 0.3
        space = pymunk.Space()
        space.add(pymunk.Segment(space.static_body, tuple(a), tuple(b), 0.0))
        walls = np.array([[*a, *b]])
        start_clear = swept_wall_contact(p0[0], p0[1], p0[0], p0[1], r, walls, np.zeros(1))
        if start_clear:
            continue                                   # the sweep starts in contact: not a sweep
        end_d = space.point_query_nearest(tuple(p1), 1e3, pymunk.ShapeFilter()).distance
        ref = (space.segment_query_first(tuple(p0), tuple(p1), r, pymunk.ShapeFilter())
               is not None or end_d < r)
        got = swept_wall_contact(p0[0], p0[1], p1[0], p1[1], r, walls, np.zeros(1))
        assert got == ref, (a, b, p0, p1)
        hits += got
    assert hits > 20
