"""A trained robot's planning margin: the look-ahead's discomfort term chosen at deployment
(``evaluate --plan-discomfort W --plan-discomfort-dist M``)."""

import json
import math

import numpy as np
import pytest
import torch

from crowdnav_mz import paper
from crowdnav_mz.agents.checkpoint import checkpoint_dict, load_robot
from crowdnav_mz.agents.d3qn import D3QNLearner
from crowdnav_mz.agents.networks import ModelConfig
from crowdnav_mz.evaluate import main as evaluate_main
from crowdnav_mz.evaluation import evaluate, format_summary
from crowdnav_mz.scenario import RewardSpec
from crowdnav_mz.wrappers import RobotEnv


def _transitions(steps=600, seed=5, **overrides):
    """Random-action transitions of ``complex`` (ten humans: many close passes)."""
    env = RobotEnv("complex", split="train", **overrides)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    out = []
    for _ in range(steps):
        a = int(rng.integers(81))
        nxt, r, term, trunc, info = env.step(a)
        out.append((obs, a, r, nxt, info))
        obs = nxt
        if term or trunc:
            obs, _ = env.reset()
    return out


def _estimate(learner, trans):
    obs = torch.tensor(np.array([t[0] for t in trans]))
    act = torch.tensor([t[1] for t in trans])
    nxt = torch.tensor(np.array([t[3] for t in trans]))
    la = learner.lookahead
    return la.estimate_reward(obs, act, la.previous_frame_humans(obs, act, nxt))[0]


def test_the_margin_estimates_the_reward_of_a_scenario_that_charges_it():
    """With weight 2 within 0.3 m the planner's r̂ is the environment's reward of the scenario
    whose reward charges exactly that, while the trained weights stay in the checkpoint."""
    trans = _transitions(reward__discomfort=2.0, reward__discomfort_dist_m=0.3)
    env_reward = torch.tensor([t[2] for t in trans], dtype=torch.float32)
    learner = D3QNLearner(ModelConfig())
    plain = _estimate(learner, trans)
    used = learner.set_planning_discomfort(2.0, 0.3)
    assert (used.discomfort, used.discomfort_dist_m) == (2.0, 0.3)
    margin = _estimate(learner, trans)
    torch.testing.assert_close(margin, env_reward, atol=1e-4, rtol=0)
    # The check covered steps the two reward models charge differently.
    assert int((plain - margin).abs().gt(1e-3).sum()) >= 10
    assert learner.reward_weights == RewardSpec()
    assert checkpoint_dict(learner, label="x", scenario={}, episode=0)["reward_weights"] == \
        {"success": 0.25, "collision": -0.25, "progress": 0.2, "discomfort_dist_m": 0.2,
         "discomfort": 1.0}
    assert learner.planning_discomfort == {"discomfort": 2.0, "discomfort_dist_m": 0.3,
                                           "trained_discomfort": 1.0,
                                           "trained_discomfort_dist_m": 0.2}


def test_one_part_of_the_margin_keeps_the_other():
    learner = D3QNLearner(ModelConfig())
    assert learner.planning_discomfort is None
    learner.set_planning_discomfort(distance_m=0.35)
    assert (learner.lookahead.w.discomfort, learner.lookahead.w.discomfort_dist_m) == (1.0, 0.35)
    learner.set_planning_discomfort(weight=3)
    assert (learner.lookahead.w.discomfort, learner.lookahead.w.discomfort_dist_m) == (3.0, 0.35)
    learner.set_planning_discomfort(1.0, 0.2)            # back to the trained ones
    assert learner.planning_discomfort is None


@pytest.mark.parametrize("weight, distance, message", [
    (-1.0, None, "discomfort weight must be a finite number >= 0, got -1.0"),
    (math.nan, None, "discomfort weight must be a finite number >= 0, got nan"),
    (True, None, "discomfort weight must be a finite number >= 0, got True"),
    (None, math.inf, "discomfort distance must be a finite number >= 0, got inf"),
    (None, "0.3", "discomfort distance must be a finite number >= 0, got '0.3'"),
])
def test_bad_margins_are_named(weight, distance, message):
    learner = D3QNLearner(ModelConfig())
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        learner.set_planning_discomfort(weight, distance)
    assert learner.lookahead.w == RewardSpec()


def test_a_compiled_planner_refuses_a_new_margin():
    learner = D3QNLearner(ModelConfig())
    learner.compiled = True                  # what compile() sets before tracing the planner
    with pytest.raises(ValueError, match="before compiling"):
        learner.set_planning_discomfort(2.0)
    learner.set_planning_discomfort()        # nothing to change: no error


def test_a_shipped_robot_plays_with_the_margin_and_says_so():
    robot = load_robot(pretrained="hyp2nav-e2-simple", plan_discomfort=2.0,
                       plan_discomfort_dist_m=0.3)
    out = evaluate(robot, "simple", episodes=2, progress=False)
    s = out["summary"]
    assert s["planning_discomfort"]["discomfort"] == 2.0
    assert s["planning_discomfort"]["discomfort_dist_m"] == 0.3
    assert "planned with discomfort weight 2 within 0.3 m (trained with 1 within 0.2 m)" in \
        format_summary(s)
    plain = evaluate(load_robot(pretrained="hyp2nav-e2-simple"), "simple", episodes=1,
                     progress=False)["summary"]
    assert "planning_discomfort" not in plain and "planned with" not in format_summary(plain)


def test_evaluate_cli_takes_the_margin_and_checks_it(tmp_path, capsys):
    j = tmp_path / "m.json"
    assert evaluate_main(["--pretrained", "hyp2nav-e2-simple", "--scenario", "simple",
                          "--episodes", "2", "--plan-discomfort", "2", "--plan-discomfort-dist",
                          "0.3", "--json", str(j), "--no-progress"]) == 0
    assert "planned with discomfort weight 2 within 0.3 m" in capsys.readouterr().out
    assert json.loads(j.read_text())["summary"]["planning_discomfort"]["discomfort"] == 2.0
    for argv, message in (
            (["--robot", "orca", "--plan-discomfort", "2"],
             "--plan-discomfort applies to a trained robot"),
            (["--pretrained", "hyp2nav-e2-simple", "--plan-discomfort-dist", "-0.1"],
             "--plan-discomfort-dist must be a finite number >= 0, got -0.1"),
            (["--pretrained", "hyp2nav-e2-simple", "--plan-discomfort", "nan"],
             "--plan-discomfort must be a finite number >= 0, got nan")):
        with pytest.raises(SystemExit):
            evaluate_main(argv + ["--no-progress"])
        assert message in capsys.readouterr().err


def test_paper_tables_say_the_trained_robots_planned_with_the_margin():
    rows = paper.paper_tables(episodes=1, progress=False, scenarios=["simple"],
                              plan_discomfort=2.0, plan_discomfort_dist_m=0.3)
    by = {r["method"]: r["ours"] for r in rows}
    assert by["Hyp²Nav (E=2)"]["planning_discomfort"]["discomfort"] == 2.0
    assert "planning_discomfort" not in by["ORCA robot"]
    assert "planned with discomfort weight 2 within 0.3 m" in paper.format_tables(rows)
    plain = paper.paper_tables(episodes=1, progress=False, scenarios=["simple"])
    assert "planned with" not in paper.format_tables(plain)


def test_worker_processes_play_with_the_margin():
    """The margin travels with the robot to worker processes: their records are the in-process
    ones, and differ from the same robot's without the margin."""
    def records(robot, workers):
        return [(r["event"], r["time_s"], r["rewards"])
                for r in evaluate(robot, "complex", episodes=4, first_seed=7, progress=False,
                                  workers=workers)["episodes"]]

    margin = load_robot(pretrained="hyp2nav-e2-complex", plan_discomfort=4.0,
                        plan_discomfort_dist_m=0.4)
    in_process = records(margin, 1)
    assert records(margin, 2) == in_process
    assert records(load_robot(pretrained="hyp2nav-e2-complex"), 1) != in_process
