"""RobotVectorEnv: gymnasium's SyncVectorEnv over RobotEnv, to the bit, in every autoreset mode,
with every shipped crowd model; gymnasium's vector wrappers accept it."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from crowdnav_mz.vector import RobotVectorEnv
from crowdnav_mz.wrappers import RobotEnv

CASES = [("complex", "orca", AutoresetMode.NEXT_STEP), ("complex", "orca", AutoresetMode.SAME_STEP),
         ("doorway", None, AutoresetMode.NEXT_STEP), ("complex", "social_force", AutoresetMode.SAME_STEP),
         ("complex", "learned", AutoresetMode.NEXT_STEP), ("generalization", "linear", AutoresetMode.NEXT_STEP),
         ("cluttered", "social_force_body", AutoresetMode.NEXT_STEP)]


@pytest.mark.parametrize("scenario,humans,mode", CASES)
def test_vector_env_equals_sync_vector_env_of_robot_envs(scenario, humans, mode):
    K = 3
    vec = RobotVectorEnv(scenario, K, humans, split="test", autoreset_mode=mode)
    ref = SyncVectorEnv([lambda: RobotEnv(scenario, humans=humans, split="test")] * K,
                        autoreset_mode=mode)
    assert vec.single_observation_space == ref.single_observation_space
    assert vec.action_space == ref.action_space
    a, b = vec.reset(seed=11), ref.reset(seed=11)
    assert data_equivalence(a, b, exact=True)
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(150):
        act = rng.integers(0, 81, K)
        a, b = vec.step(act), ref.step(act)
        for x, y in zip(a, b):
            assert data_equivalence(x, y, exact=True)
        ends += int((a[2] | a[3]).sum())
    assert ends >= 2


def test_disabled_autoreset_and_velocity_kinematics():
    K = 2
    kw = {"robot__kinematics": "velocity"}
    vec = RobotVectorEnv("simple", K, split="val", autoreset_mode="disabled", **kw)
    ref = SyncVectorEnv([lambda: RobotEnv("simple", split="val", **kw)] * K,
                        autoreset_mode=AutoresetMode.DISABLED)
    assert data_equivalence(vec.reset(seed=[4, 8]), ref.reset(seed=[4, 8]), exact=True)
    rng = np.random.default_rng(1)
    restarted = 0
    for _ in range(200):
        act = rng.uniform(-0.5, 0.5, (K, 2)).astype(np.float32)
        a, b = vec.step(act), ref.step(act)
        for x, y in zip(a, b):
            assert data_equivalence(x, y, exact=True)
        done = a[2] | a[3]
        if done.any():
            with pytest.raises(RuntimeError, match=r"ended and autoreset is disabled"):
                vec.step(act)
            opts = {"reset_mask": done}
            assert data_equivalence(vec.reset(options=opts), ref.reset(options=opts), exact=True)
            restarted += 1
    assert restarted >= 1


def test_gymnasium_vector_wrappers_run_on_it():
    from gymnasium.wrappers.vector import NormalizeObservation, RecordEpisodeStatistics

    env = RecordEpisodeStatistics(NormalizeObservation(RobotVectorEnv("simple", 4)))
    env.reset(seed=0)
    returns = []
    for _ in range(120):
        _, _, term, trunc, info = env.step(env.action_space.sample())
        if "episode" in info:
            returns.extend(info["episode"]["r"][info["_episode"]].tolist())
    assert returns and all(np.isfinite(returns))


def test_bad_autoreset_mode_and_options():
    with pytest.raises(ValueError, match="autoreset_mode must be one of NEXT_STEP, SAME_STEP, DISABLED"):
        RobotVectorEnv("simple", 2, autoreset_mode="sometimes")
    env = RobotVectorEnv("simple", 2)
    with pytest.raises(ValueError, match="reset\\(\\) options are 'reset_mask' only"):
        env.reset(options={"split": "test"})


def test_gymnasium_make_vec_builds_it_from_the_registered_id():
    """gymnasium.make_vec(ROBOT_ENV_ID, vectorization_mode="vector_entry_point") is the batched
    RobotVectorEnv, and it runs what the "sync" mode (SyncVectorEnv of the registered env) runs."""
    import gymnasium

    import crowdnav_mz

    vec = gymnasium.make_vec(crowdnav_mz.ROBOT_ENV_ID, num_envs=3,
                             vectorization_mode="vector_entry_point", scenario="simple")
    ref = gymnasium.make_vec(crowdnav_mz.ROBOT_ENV_ID, num_envs=3, vectorization_mode="sync",
                             scenario="simple")
    assert isinstance(vec, RobotVectorEnv)
    assert data_equivalence(vec.reset(seed=1), ref.reset(seed=1), exact=True)
    straight = np.full(3, 1 + 5 * 8 + 4)
    for _ in range(80):
        assert data_equivalence(vec.step(straight), ref.step(straight), exact=True)
    assert isinstance(crowdnav_mz.make_robot_vector_env("simple", 2), RobotVectorEnv)
    assert crowdnav_mz.batched_env("simple", 2).num_worlds == 2
