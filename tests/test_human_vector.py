"""The batched crowd env (HumanVectorEnv) gives the SuperSuit pipeline's rows to the bit, and
the crowd learner's rollouts from it are the same."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import data_equivalence

from crowdnav_mz import policies
from crowdnav_mz.human_env import HumanVectorEnv, make_vec_env, reset_vec_env
from crowdnav_mz.policies.learned import CrowdPolicyNet
from crowdnav_mz.train_humans import Options, collect


@pytest.mark.parametrize("scenario,kw", [("complex", {}), ("doorway", {}),
                                         ("corridor", {"human_near_miss": 1.0})])
def test_batched_crowd_env_equals_the_supersuit_pipeline(scenario, kw):
    fast = make_vec_env(scenario, 3, **kw)
    slow = make_vec_env(scenario, 3, batched=False, **kw)
    assert isinstance(fast, HumanVectorEnv) and not isinstance(slow, HumanVectorEnv)
    assert fast.observation_space == slow.observation_space
    assert fast.action_space == slow.action_space
    a, b = reset_vec_env(fast, 5), reset_vec_env(slow, 5)
    assert data_equivalence(a, b, exact=True)
    crowd = policies.make("orca")
    crowd.bind(fast.crowd_spec())
    rng = np.random.default_rng(0)
    obs, ends = a[0], 0
    for _ in range(260):
        v = crowd.act(obs) + rng.normal(0.0, 0.3, (obs.shape[0], 2))
        v = v.clip(-fast.v_max, fast.v_max).astype(np.float32)
        a, b = fast.step(v), slow.step(v)
        for x, y in zip(a, b):
            assert data_equivalence(x, y, exact=True)
        ends += sum("terminal_observation" in info for info in a[4])
        obs = a[0]
    assert ends >= 3 * fast.rows_per_copy              # every copy ended an episode
    slow.close()


def test_rollouts_for_the_crowd_learner_are_the_same_both_ways():
    o = Options(scenario="complex", num_envs=2, rollout=140, progress=False)
    batches = []
    for batched in (True, False):
        torch.manual_seed(0)
        net = CrowdPolicyNet()
        vec = make_vec_env("complex", 2, batched=batched)
        batches.append(collect(vec, net, o, 3, np.random.default_rng(1)))
        vec.close()
    assert batches[0].keys() == batches[1].keys()
    for key in batches[0]:
        assert data_equivalence(batches[0][key], batches[1][key], exact=True), key


def test_batched_crowd_env_errors():
    env = HumanVectorEnv("simple", 2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions must have shape \(10, 2\)"):
        env.step(np.zeros((9, 2), np.float32))
    bad = np.zeros((10, 2), np.float32)
    bad[7] = [np.nan, 0.0]
    with pytest.raises(ValueError, match=r"action for human_2 of copy 1 \(row 7\) is not finite"):
        env.step(bad)
    bad[7] = [9.0, 0.0]
    with pytest.raises(ValueError, match=r"action for human_2 of copy 1 \(row 7\) is outside its space"):
        env.step(bad)
    with pytest.raises(ValueError, match="the batched crowd env is robot-blind"):
        make_vec_env("simple", 2, batched=True, robots=[object()])
