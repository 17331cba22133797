"""The RLlib example (examples/rllib_ppo.py): PPO trains a robot policy and a shared human
policy on the parallel env through RLlib's PettingZoo wrapper."""

import importlib.util
import math
import sys
from pathlib import Path

import pytest

ray = pytest.importorskip("ray", reason="Ray is the optional extra .[ray] (the test extra installs it)")
pytest.importorskip("ray.rllib", reason="RLlib is part of the optional extra .[ray]")

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "rllib_ppo.py"
ITERATIONS = 3
# Two humans and 5 s episodes (at most 20 steps): every 160-step iteration finishes at least 7
# episodes, so each iteration has a mean return for both policies, and the means of different
# episodes (fresh spawns, continuous progress rewards) differ. The numbers themselves depend on
# PYTHONHASHSEED (RLlib batches a module's agents in set order), the assertions do not.
SIZES = dict(train_batch_size=160, minibatch_size=80, num_epochs=2, hidden=(16, 16))


def _load_example():
    spec = importlib.util.spec_from_file_location("rllib_ppo_example", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def example():
    return _load_example()


@pytest.fixture(scope="module")
def rows(example):
    import os

    os.environ.setdefault("RAY_worker_niceness", "0")
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        yield example.train("simple", ITERATIONS, seed=0,
                            overrides=example.scenario_overrides(5.0, 2), verbose=False, **SIZES)
    finally:
        ray.shutdown()


def test_wrapper_ends_the_episode_for_everyone(example):
    """When the robot collides it terminates and the humans are truncated in the same step;
    the example's wrapper then ends the episode (RLlib's own reports neither ``__all__``)."""
    env = example.make_env({"scenario": "simple"})
    assert env.get_observation_space("robot_0").shape == (9 + 5 * 5,)
    assert env.get_observation_space("human_0").shape == (8 + 7 * 5,)
    assert {example.policy_mapping_fn(a) for a in env.possible_agents} == {"robot", "human"}
    env.action_space.seed(0)
    for seed in range(20):      # random robots: the first episodes the robot ends by colliding
        obs, _ = env.reset(seed=seed)
        for _ in range(200):
            actions = {a: env.action_space[a].sample() for a in obs}
            obs, _, terminateds, truncateds, _ = env.step(actions)
            if terminateds["__all__"] or truncateds["__all__"]:
                break
        if terminateds["robot_0"]:
            break
    assert terminateds["robot_0"] and not truncateds["robot_0"]     # the robot ended it
    assert all(truncateds[a] for a in env.possible_agents if a != "robot_0")
    assert truncateds["__all__"] and not terminateds["__all__"]
    assert not env.par_env.agents


def test_train_reports_a_changing_finite_reward_per_policy(rows):
    assert [r["iteration"] for r in rows] == list(range(1, ITERATIONS + 1))
    for policy in ("robot", "human"):
        column = [r[policy] for r in rows]
        assert all(isinstance(v, float) and math.isfinite(v) for v in column), (policy, column)
        assert column[0] != column[-1], (policy, column)
    assert all(r["episodes"] > 0 for r in rows)
