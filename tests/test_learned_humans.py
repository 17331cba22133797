"""Learned humans: the humans-only env, its SuperSuit vectorisation (agents leaving mid-episode,
seeds across processes), the policy network, PPO pieces, training/resume and the shipped model."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from pettingzoo.test import parallel_api_test

from crowdnav_mz import policies
from crowdnav_mz.human_env import (PARKED_ROBOT, HumanCrowdEnv, KeepLeftAgents, evaluate_crowd,
                                   make_vec_env, reset_vec_env)
from crowdnav_mz.policies.base import GX, GY, PX, PY, V_PREF
from crowdnav_mz.policies.learned import (CrowdPolicyNet, Learned, _np_deepset, features,
                                          load_checkpoint)
from crowdnav_mz.train_humans import Options, gae, train


def walk_to_goal(obs: np.ndarray, dt: float = 0.25) -> np.ndarray:
    """Straight at the goal, never overshooting it (the linear model), for stacked obs."""
    obs = np.atleast_2d(obs).astype(np.float64)
    d = obs[:, [GX, GY]] - obs[:, [PX, PY]]
    n = np.hypot(d[:, 0], d[:, 1])
    speed = np.minimum(obs[:, V_PREF], n / dt)
    return d * np.where(n > 0, speed / np.maximum(n, 1e-12), 0.0)[:, None]


def run_direct(seed: int, policy, episodes: int = 1):
    """Step a HumanCrowdEnv by hand; per step the dicts it returns."""
    env = HumanCrowdEnv("complex")
    out = []
    env.reset(seed=seed)
    for ep in range(episodes):
        if ep:
            env.reset()
        steps = []
        while env.agents:
            obs = env.human_obs_array
            acts = {a: policy(obs[env.index_of(a)])[0].astype(np.float32) for a in env.agents}
            steps.append(env.step(acts))
        out.append(steps)
    return out, env


# --------------------------------------------------------------------------- the humans env

def test_humans_env_passes_the_pettingzoo_parallel_api_test():
    parallel_api_test(HumanCrowdEnv("complex"), num_cycles=200)


def test_a_human_leaves_on_the_step_it_reaches_its_goal_with_the_success_reward():
    env = HumanCrowdEnv("complex")
    env.reset(seed=3)
    assert np.allclose(env.env.world.position[0], PARKED_ROBOT)
    left_at = {}
    step, checked = 0, False
    while env.agents:
        obs = env.human_obs_array
        before = list(env.agents)
        _, rew, term, trunc, info = env.step({a: walk_to_goal(obs[env.index_of(a)])[0]
                                              for a in env.agents})
        step += 1
        assert set(rew) == set(before)                    # only agents that were in the step
        for a in before:
            assert info[a]["goal_reached"] == term[a]
            if term[a]:
                assert not trunc[a]
                left_at[a] = step
                # success + progress; overlaps would add the collision weight
                assert rew[a] >= env.scenario.reward.success - 0.26
                assert a not in env.agents
        if left_at and env.agents and not checked:
            gone = next(iter(left_at))
            with pytest.raises(ValueError, match=f"left the episode: {gone}"):
                env.step({**{a: np.zeros(2) for a in env.agents}, gone: np.zeros(2)})
            checked = True
    assert checked
    assert len(left_at) == env.n_humans                   # linear walkers all arrive
    assert len(set(left_at.values())) > 1                 # at different steps
    # A left human stands at its goal.
    i = env.index_of(max(left_at, key=left_at.get))
    assert np.linalg.norm(env.env.world.position[1 + i] - env.env.human_goals[i]) < env.env.human_radius[i]


def test_humans_standing_still_are_truncated_at_the_time_limit():
    env = HumanCrowdEnv("complex")
    env.reset(seed=0)
    steps = 0
    while env.agents:
        _, _, term, trunc, _ = env.step({a: np.zeros(2) for a in env.agents})
        steps += 1
    assert steps == env.scenario.max_steps
    assert all(trunc.values()) and not any(term.values())


def test_humans_env_speed_limit_and_errors():
    env = HumanCrowdEnv("complex")
    env.reset(seed=1)
    p0 = env.env.world.position[1].copy()
    v_max = env.v_max
    acts = {a: np.zeros(2) for a in env.agents}
    acts["human_0"] = np.array([v_max, v_max])          # in the box, longer than v_pref
    env.step(acts)
    moved = env.env.world.position[1] - p0
    assert np.linalg.norm(moved) == pytest.approx(env.human_v_pref[0] * env.env.dt, rel=1e-9)
    for bad, match in ((np.array([1.5 * v_max, 0.0]), "outside its space"),
                       (np.array([np.nan, 0.0]), "not finite"), (np.zeros(3), "shape")):
        with pytest.raises(ValueError, match=match):
            env.step({**{a: np.zeros(2) for a in env.agents}, "human_2": bad})
    with pytest.raises(KeyError, match="missing"):
        env.step({"human_0": np.zeros(2)})
    with pytest.raises(KeyError, match="unknown agent"):
        env.step({**{a: np.zeros(2) for a in env.agents}, "robot_0": 0})


# ------------------------------------------------------------------ SuperSuit vectorisation

def test_vectorised_rollout_matches_the_env_stepped_by_hand():
    """Agents leave at different steps: each row's done flag comes on its own arrival step, later
    rows are inactive zeros, and the copy resets on the step the last one arrives, not later."""
    seeds = (13, 14)
    direct = [run_direct(s, walk_to_goal, episodes=2)[0] for s in seeds]
    vec = make_vec_env("complex", num_envs=2)
    n = vec.rows_per_copy
    obs, _ = reset_vec_env(vec, seeds[0])
    for c, s in enumerate(seeds):
        env = HumanCrowdEnv("complex")
        first, _ = env.reset(seed=s)
        assert np.array_equal(obs[c * n:(c + 1) * n], np.stack([first[a] for a in env.possible_agents]))
    length = [len(d[0]) for d in direct]
    assert length[0] != length[1]
    for t in range(max(length) + 3):
        obs, rew, term, trunc, infos = vec.step(walk_to_goal(obs).astype(np.float32))
        for c in range(2):
            ep = 0 if t < length[c] else 1
            k = t if ep == 0 else t - length[c]
            d_obs, d_rew, d_term, d_trunc, d_info = direct[c][ep][k]
            for i in range(n):
                a, row = f"human_{i}", c * n + i
                if a in d_rew:
                    assert infos[row]["active"]
                    assert rew[row] == pytest.approx(d_rew[a])
                    assert bool(term[row]) == d_term[a] and bool(trunc[row]) == d_trunc[a]
                else:                                  # left earlier in this episode
                    assert not infos[row]["active"]
                    assert rew[row] == 0.0 and term[row] and not trunc[row]
            rows = slice(c * n, (c + 1) * n)
            last_step = ep == 0 and k == length[c] - 1
            assert np.all(term[rows] | trunc[rows]) == last_step
            if last_step:       # reset at once; the true last observations are in the infos
                for i in range(n):
                    a = f"human_{i}"
                    if a in d_obs:
                        assert np.array_equal(infos[c * n + i]["terminal_observation"], d_obs[a])
    vec.close()


def test_time_limit_ends_a_vectorised_episode_on_its_last_step():
    vec = make_vec_env("complex", num_envs=1)
    obs, _ = reset_vec_env(vec, 0)
    max_steps = HumanCrowdEnv("complex").scenario.max_steps
    for t in range(max_steps):
        obs, rew, term, trunc, infos = vec.step(np.zeros((obs.shape[0], 2), np.float32))
        assert (t == max_steps - 1) == bool(np.all(trunc))
        assert not np.any(term)
        assert all(inf["active"] for inf in infos)
    fresh, _ = HumanCrowdEnv("complex").reset(seed=0)
    assert not np.array_equal(obs[0], fresh["human_0"])   # the next episode has begun
    vec.close()


def test_seeds_do_not_overlap_across_processes_and_do_not_depend_on_them():
    one = make_vec_env("complex", num_envs=4, num_cpus=0)
    two = make_vec_env("complex", num_envs=4, num_cpus=2)
    try:
        o1, _ = reset_vec_env(one, 7)
        o2, _ = reset_vec_env(two, 7)
        n = one.rows_per_copy
        assert np.array_equal(o1, o2)
        firsts = {o1[c * n].tobytes() for c in range(4)}
        assert len(firsts) == 4                          # four different episodes
        act = np.zeros((o1.shape[0], 2), np.float32)
        s1, s2 = one.step(act), two.step(act)
        assert np.array_equal(s1[0], s2[0]) and np.array_equal(s1[1], s2[1])
    finally:
        one.close()
        two.close()


def test_keep_left_agents_requires_box_observations_and_reset_vec_env_checks_its_input():
    with pytest.raises(ValueError, match="seed"):
        reset_vec_env(make_vec_env("complex", 1), -1)
    with pytest.raises(TypeError, match="make_vec_env"):
        reset_vec_env(object(), 0)
    with pytest.raises(ValueError, match="num_envs"):
        make_vec_env("complex", 0)
    wrapped = KeepLeftAgents(HumanCrowdEnv("complex"))
    obs, infos = wrapped.reset(seed=0)
    assert set(obs) == set(wrapped.possible_agents) and "active" not in infos["human_0"]


# ------------------------------------------------------------------------- the policy network

def _random_net(seed: int = 0):
    torch.manual_seed(seed)
    net = CrowdPolicyNet()
    with torch.no_grad():
        for p in net.parameters():
            p.normal_(0.0, 0.4)
    return net


def test_numpy_inference_equals_the_torch_actor():
    env = HumanCrowdEnv("generalization")
    env.reset(seed=2)
    net = _random_net()
    own, nb, mask, _ = features(env.human_obs_array)
    with torch.no_grad():
        mean, value = net(torch.from_numpy(own), torch.from_numpy(nb), torch.from_numpy(mask))
    pol = Learned.from_weights(net.actor.state_dict())
    assert np.allclose(_np_deepset(pol._w, "", own, nb, mask), mean.numpy(), atol=2e-5)
    assert value.shape == (env.n_humans,)


@pytest.mark.parametrize("neighbours", [0, 1, 12])
def test_the_acting_forward_pass_equals_the_numpy_and_torch_ones(neighbours):
    """:func:`actor_mean` (numba, fixed summation order: the crowd's actions) is the deep set of
    the torch actor and of :func:`_np_deepset` to float32 rounding, masked neighbours and humans
    with no neighbour included; its ``tanh`` is float64's rounded to float32."""
    from crowdnav_mz.policies.learned import _tanh32, actor_arrays, actor_mean

    rng = np.random.default_rng(neighbours)
    net = _random_net()
    own = rng.normal(size=(9, 5)).astype(np.float32)
    nb = rng.normal(size=(9, neighbours, 8)).astype(np.float32)
    mask = (rng.random((9, neighbours)) > 0.3).astype(np.float32)
    if neighbours:
        mask[0] = 0.0                                   # one human sees nobody
    with torch.no_grad():
        want = net.actor(torch.from_numpy(own), torch.from_numpy(nb), torch.from_numpy(mask)).numpy()
    pol = Learned.from_weights(net.actor.state_dict())
    got = actor_mean(actor_arrays(pol._w), own, nb, mask)
    assert got.dtype == np.float32 and got.shape == (9, 2)
    assert np.abs(got - want).max() < 2e-5
    assert np.abs(got - _np_deepset(pol._w, "", own, nb, mask)).max() < 1e-5
    x = np.concatenate([np.linspace(-12, 12, 20001), np.geomspace(1e-30, 12, 2001)]).astype(np.float32)
    x = np.concatenate([x, -x])
    assert np.array_equal([_tanh32(v) for v in x], np.tanh(x.astype(np.float64)).astype(np.float32))


@pytest.mark.parametrize("name", ["generalization", "doorway"])
def test_the_numba_features_equal_the_numpy_ones(name):
    from crowdnav_mz.policies.learned import fast_features

    env = HumanCrowdEnv(name)
    env.reset(seed=4)
    for _ in range(6):
        env.step({a: np.full(2, 0.4) for a in env.agents})
    obs = env.human_obs_array
    obs[3, 5:7] = obs[3, 0:2]                        # a human standing on its goal
    walls = env.crowd_spec().walls
    for a, b in zip(features(obs, walls), fast_features(obs, walls)):
        assert a.shape == b.shape
        assert np.allclose(a, b, atol=1e-6)
    with pytest.raises(ValueError, match="not 8"):
        fast_features(obs[:, :12])
    with pytest.raises(ValueError, match="walls"):
        fast_features(obs, [[0.0, 1.0, 2.0]])


def test_a_wall_is_a_standing_neighbour_at_its_closest_point():
    from crowdnav_mz.policies.learned import WALL_RANGE_M

    # A human at the origin walking to (0, 5) (its goal frame: x = +y of the world) at 0.5 m/s,
    # a wall from (1, -1) to (1, 1) and a far one.
    obs = np.array([[0, 0, 0, 0.5, 0.3, 0, 5, 1.0]], np.float32)
    walls = [(1.0, -1.0, 1.0, 1.0), (20.0, 0.0, 21.0, 0.0)]
    _, nb, mask, frame = features(obs, walls)
    assert np.allclose(frame, [[0.0, 1.0]])
    assert mask.tolist() == [[1.0, 0.0]]                 # the far wall is out of range
    # closest point (1, 0): goal frame x = 0, y = -1 (to the right); relative velocity -v.
    assert np.allclose(nb[0, 0], [0.0, -1 / 3, -0.5, 0.0, 1.0 - 0.3, 0.3, 0.0, 1.0], atol=1e-6)
    assert np.all(nb[0, 1] == 0.0)
    assert WALL_RANGE_M == 3.0


def test_touching_a_wall_costs_the_collision_weight_in_the_humans_env():
    env = HumanCrowdEnv("corridor")
    env.reset(seed=0)
    walls = env.scenario.wall_segments()
    x1, y1, x2, y2 = walls[0]
    pos = env.env.world.position[1:].copy()
    pos[0] = [(x1 + x2) / 2, (y1 + y2) / 2]              # centred on a wall
    env.env.set_state(human_positions=pos, human_velocities=np.zeros_like(pos))
    _, rew, _, _, info = env.step({a: np.zeros(2) for a in env.agents})
    assert info["human_0"]["hit_wall"] and not any(info[a]["hit_wall"] for a in env.agents[1:])
    assert rew["human_0"] == pytest.approx(env.scenario.reward.collision, abs=1e-12)


def test_learned_policy_turns_with_the_scene_and_keeps_to_v_pref():
    env = HumanCrowdEnv("complex")
    env.reset(seed=5)
    obs = env.human_obs_array.astype(np.float64)
    pol = Learned.from_weights(_random_net(1).actor.state_dict())
    v = pol.act(obs.astype(np.float32))
    th = 0.7
    R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    rot = obs.copy()
    for cols in ((0, 1), (2, 3), (5, 6)):
        rot[:, cols] = obs[:, cols] @ R.T
    for k in range(env.n_humans):
        base = 8 + 7 * k
        for cols in ((base, base + 1), (base + 2, base + 3)):
            rot[:, cols] = obs[:, cols] @ R.T
    v_rot = pol.act(rot.astype(np.float32))
    assert np.allclose(v_rot, v @ R.T, atol=1e-4)
    assert np.all(np.hypot(v[:, 0], v[:, 1]) <= obs[:, V_PREF] + 1e-9)


def test_a_lone_human_with_no_neighbours_gets_an_action():
    obs = np.array([[0, 0, 0, 0, 0.3, 3, 4, 1.2]], np.float32)       # K = 0
    v = Learned.from_weights(_random_net().actor.state_dict()).act(obs)
    assert v.shape == (1, 2) and np.all(np.isfinite(v))


# ----------------------------------------------------------------------------------- PPO

def test_gae_by_hand():
    r = np.array([[1.0], [2.0], [3.0]], np.float32)
    v = np.array([[0.5], [0.4], [0.3]], np.float32)
    nv = np.array([[0.4], [0.0], [0.9]], np.float32)     # step 1 terminal
    done = np.array([[False], [True], [False]])
    g, lam = 0.9, 0.8
    d2 = 3.0 + g * 0.9 - 0.3
    d1 = 2.0 + 0.0 - 0.4
    d0 = 1.0 + g * 0.4 - 0.5
    want = [d0 + g * lam * d1, d1, d2]
    assert np.allclose(gae(r, v, nv, done, g, lam)[:, 0], want, atol=1e-6)


def _opts(out, **kw):
    base = dict(scenario="simple,doorway", updates=2, num_envs=2, rollout=24, epochs=2, minibatches=2,
                validate_every=2, val_episodes=2, checkpoint_every=1, out=str(out), progress=False)
    base.update(kw)
    return Options(**base)


def test_training_writes_checkpoints_that_load_and_resume_equals_an_unbroken_run(tmp_path):
    train(_opts(tmp_path / "a", updates=3))
    train(_opts(tmp_path / "b", updates=2))
    train(_opts(tmp_path / "b", updates=3, resume=True))
    a = load_checkpoint(tmp_path / "a" / "last.pt")
    b = load_checkpoint(tmp_path / "b" / "last.pt")
    assert a["update"] == b["update"] == 3
    for k in a["actor"]:
        assert torch.equal(a["actor"][k], b["actor"][k]), k
    from crowdnav_mz.plot import draw, load_curves

    kind, curves = load_curves([tmp_path / "a", tmp_path / "b"])
    assert kind == "crowd" and [len(c[1]) for c in curves[0]["panels"]] == [2, 2, 2, 3]
    assert draw(kind, curves).shape[2] == 3
    rows = (tmp_path / "b" / "train.csv").read_text().strip().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["1", "2", "3"]
    assert a["scenario"] == "simple,doorway"
    crowd = policies.make("learned", checkpoint=tmp_path / "a" / "best.pt")
    s = evaluate_crowd(crowd, "doorway", episodes=1)
    assert 0.0 <= s["goal_rate"] <= 1.0 and 0.0 <= s["wall_hit_rate"] <= 1.0
    with pytest.raises(ValueError, match="different options"):
        train(_opts(tmp_path / "b", updates=4, resume=True, lr=1e-3))
    with pytest.raises(FileExistsError):
        train(_opts(tmp_path / "a"))


def test_learned_checkpoint_errors(tmp_path):
    with pytest.raises(ValueError, match="neither a shipped model"):
        Learned(checkpoint=tmp_path / "none.pt")
    torch.save({"format": "crowdnav-mz/checkpoint"}, tmp_path / "robot.pt")
    with pytest.raises(ValueError, match="not a learned-crowd checkpoint"):
        Learned(checkpoint=tmp_path / "robot.pt")
    state = {k: v for k, v in CrowdPolicyNet().actor.state_dict().items()}
    state["nb1.weight"] = state["nb1.weight"][:, :7]            # an older feature layout
    with pytest.raises(ValueError, match="input sizes"):
        Learned.from_weights(state)


def test_parallel_env_reports_which_humans_collided():
    import crowdnav_mz

    env = crowdnav_mz.parallel_env("complex")
    env.reset(seed=0)
    pos = np.array([[x, 0.0] for x in np.linspace(-4.5, 4.5, env.n_humans)])
    pos[1] = pos[0] + [0.5, 0.0]                       # 0.5 m apart < 0.3 + 0.3
    env.set_state(human_positions=pos, human_velocities=np.zeros_like(pos))
    acts = {a: np.zeros(2) for a in env.human_agents}
    _, rew, _, _, info = env.step({"robot_0": 0, **acts})
    hit = [info[a]["collided"] for a in env.human_agents]
    assert hit == [True, True] + [False] * (env.n_humans - 2)
    assert rew["human_0"] == pytest.approx(env.scenario.reward.collision)


def test_rollout_masks_left_humans_and_bootstraps_only_where_it_should():
    from crowdnav_mz.train_humans import collect

    o = _opts("unused", num_envs=2, rollout=130)
    vec = make_vec_env("complex", num_envs=2)
    torch.manual_seed(0)
    net = CrowdPolicyNet()
    with torch.no_grad():      # walk slowly at the goal: some arrive, some meet the time limit
        net.actor.head2.bias[:] = torch.tensor([0.35, 0.0])
    b = collect(vec, net, o, 0, np.random.default_rng(0))
    vec.close()
    act, term, trunc = b["active"], b["terminated"], b["truncated"]
    assert act.shape == (130, 2 * 10)
    # A row is inactive exactly after its human terminated, until its copy's episode ends.
    for row in range(act.shape[1]):
        alive = True
        for t in range(130):
            assert act[t, row] == alive
            if alive and term[t, row]:
                alive = False
            if not alive and not act[t, row]:
                assert b["reward"][t, row] == 0.0 and term[t, row]
            copy = slice(row // 10 * 10, row // 10 * 10 + 10)
            if np.all(term[t, copy] | trunc[t, copy]):
                alive = True                                  # the copy starts a new episode
    assert (~act).any() and trunc.any()                       # both cases occurred
    assert np.all(b["next_value"][term] == 0.0)
    running = ~(term | trunc)
    running[-1] = False
    t_idx, r_idx = np.nonzero(running)
    assert np.allclose(b["next_value"][t_idx, r_idx], b["value"][t_idx + 1, r_idx])


# ------------------------------------------------------------------------ the shipped model

def test_shipped_learned_crowd_walks_to_its_goals_and_avoids_better_than_linear():
    crowd = policies.make("learned")
    assert crowd.info["scenario"] == "complex,corridor,doorway"
    assert crowd.info["manifest"]["command"].startswith("python -m crowdnav_mz.train_humans")
    learned = evaluate_crowd(crowd, "complex", episodes=10, split="val")
    linear = evaluate_crowd("linear", "complex", episodes=10, split="val")
    assert learned["goal_rate"] >= 0.9
    assert learned["collision_rate"] < linear["collision_rate"] / 2
    corridor = evaluate_crowd(crowd, "corridor", episodes=10, split="val")
    assert corridor["goal_rate"] >= 0.6 and corridor["wall_hit_rate"] == 0.0
