"""Batched evaluation: a trained robot plays many episodes at once and every record is the one it
plays alone; its planner's decisions do not depend on the batch."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from crowdnav_mz.evaluate import main as evaluate_main
from crowdnav_mz.evaluation import batch_size, make_robot, robot_by_name, run_episodes
from crowdnav_mz.wrappers import RobotEnv


def _json(records):
    return json.dumps([r.to_dict() for r in records])        # NaN fields compare equal here


@pytest.mark.parametrize("robot,scenario,humans,episodes", [
    ("hyp2nav-e2-complex", "complex", None, 6),
    ("hyp2nav-e2-obstacles", "doorway", "learned", 4),
])
def test_batched_records_equal_one_by_one_records(robot, scenario, humans, episodes):
    r = robot_by_name(robot)
    one = run_episodes(r, scenario, humans, episodes, first_seed=2, progress=False, batch=1)
    for batch in (3, None):
        many = run_episodes(r, scenario, humans, episodes, first_seed=2, progress=False,
                            batch=batch)
        assert [x.seed for x in many] == list(range(2, 2 + episodes))
        assert _json(many) == _json(one)


def test_worlds_ending_together_with_few_seeds_left():
    """A 1 s time limit: every running episode times out on the same step, with fewer seeds
    queued than worlds to restart."""
    r = robot_by_name("hyp2nav-e2-complex")
    many = run_episodes(r, "complex", None, 5, progress=False, batch=3, time_limit_s=1.0)
    one = run_episodes(r, "complex", None, 5, progress=False, batch=1, time_limit_s=1.0)
    assert [x.event for x in many] == ["timeout"] * 5
    assert _json(many) == _json(one)


def test_batched_blocks_in_workers_equal_one_by_one():
    r = robot_by_name("hyp2nav-e2-complex")
    one = run_episodes(r, "simple", None, 5, progress=False, batch=1)
    two = run_episodes(r, "simple", None, 5, progress=False, batch=2, workers=2)
    assert _json(two) == _json(one)


def test_block_planning_does_not_depend_on_the_batch():
    """plan_blocks gives each observation the same Q-based decision in a batch of 1 as in a
    batch of 40 (bit-equal scores underneath; see its docstring)."""
    robot = robot_by_name("hyp2nav-e128-complex")
    env = RobotEnv("complex", split="test")
    robot.bind(env.env)
    obs = []
    for seed in range(4):
        o, _ = env.reset(seed=seed)
        for _ in range(10):
            obs.append(o)
            o, _, term, trunc, _ = env.step(robot.act(o))
            if term or trunc:
                break
    x = torch.as_tensor(np.array(obs))
    together = robot.learner.plan_blocks(x)
    alone = torch.cat([robot.learner.plan_blocks(x[i:i + 1]) for i in range(len(x))])
    assert torch.equal(together, alone)


def test_batch_errors(capsys):
    orca = make_robot("orca")
    assert batch_size(orca, None) == 1
    with pytest.raises(ValueError, match="plays one episode at a time"):
        run_episodes(orca, "simple", None, 2, progress=False, batch=4)
    trained = robot_by_name("hyp2nav-e2-complex")
    assert batch_size(trained, None) == 64 and batch_size(trained, None, crowd_cost=True) == 1
    with pytest.raises(ValueError, match="--crowd-cost plays episodes one by one"):
        run_episodes(trained, "simple", None, 2, progress=False, batch=4, crowd_cost=True)
    with pytest.raises(ValueError, match="batch must be an integer >= 1"):
        run_episodes(trained, "simple", None, 2, progress=False, batch=0)
    with pytest.raises(SystemExit):
        evaluate_main(["--pretrained", "hyp2nav-e2-complex", "--batch", "0"])
    assert "--batch must be a positive integer" in capsys.readouterr().err
