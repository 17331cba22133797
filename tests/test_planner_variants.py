"""benchmarks/planner_variants.py: the robot's networks under other planners."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from crowdnav_mz.agents.checkpoint import load_robot_ref
from crowdnav_mz.wrappers import RobotEnv

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "planner_variants.py"


@pytest.fixture(scope="module")
def pv():
    spec = importlib.util.spec_from_file_location("planner_variants", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def observations():
    """Robot observations of a few corridor episodes, walked with random actions."""
    env = RobotEnv("corridor", split="val")
    rng = np.random.default_rng(0)
    obs = []
    for seed in range(4):
        o, _ = env.reset(seed=seed)
        for _ in range(8):
            obs.append(o)
            o, _, term, trunc, _ = env.step(int(rng.integers(81)))
            if term or trunc:
                break
    env.close()
    return torch.as_tensor(np.stack(obs), dtype=torch.float32)


def test_depth_one_width_ten_is_the_robots_own_planner(pv, observations):
    learner = load_robot_ref("hyp2nav-e128-corridor").learner
    mine = pv.plan_depth(learner, observations, (10,))
    assert torch.equal(mine, learner.plan_blocks(observations))


def test_width_one_acts_on_q_alone_and_a_deeper_look_changes_some_decisions(pv, observations):
    learner = load_robot_ref("hyp2nav-e128-corridor").learner
    with torch.inference_mode():
        greedy = learner.q(observations).argmax(-1)
    assert torch.equal(pv.plan_depth(learner, observations, (1,)), greedy)
    assert torch.equal(pv.plan_depth(learner, observations, (1, 10)), greedy)
    deeper = pv.plan_depth(learner, observations, (10, 10))
    # the planned actions are among each state's top ten by Q
    top = learner.q(observations).topk(10, -1).indices
    assert bool((top == deeper[:, None]).any(-1).all())
    assert not torch.equal(deeper, greedy)


def test_a_width_variant_plans_wider_and_a_margin_variant_sets_the_planners_discomfort(pv):
    robot = pv.robot_with("hyp2nav-e128-corridor", *pv.parse_variant("width=20"))
    assert robot.learner.train_config.planning_width == 20
    robot = pv.robot_with("hyp2nav-e128-corridor", *pv.parse_variant("margin=0.5:0.3"))
    assert robot.learner.planning_discomfort["discomfort"] == 0.5
    assert robot.learner.planning_discomfort["discomfort_dist_m"] == 0.3


@pytest.mark.parametrize("text, message", [
    ("width", "expected KIND=VALUE"), ("width=0", "1 … 81"), ("width=82", "1 … 81"),
    ("depth=2:10", "depth D needs D widths"), ("depth=1:100", "1 … 81"),
    ("margin=-1:0.2", ">= 0"), ("breadth=3", "width, depth or margin"), ("width=x", "'width=x'")])
def test_a_bad_variant_is_named(pv, text, message):
    with pytest.raises(ValueError, match=message):
        pv.parse_variant(text)


def test_the_script_reports_each_variant_on_the_same_seeds(pv, tmp_path, capsys):
    out = tmp_path / "v.json"
    assert pv.main(["--robot", "hyp2nav-e128-corridor", "--episodes", "3",
                    "--variants", "width=10", "depth=2:3,2", "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result == json.loads(capsys.readouterr().out)
    assert [v["variant"] for v in result["variants"]] == ["width=10", "depth=2:3,2"]
    for v in result["variants"]:
        rates = [v[k]["rate"] for k in ("success", "human_collision", "wall_collision", "timeout")]
        assert sum(rates) == pytest.approx(1.0)
        assert len(v["failed_seeds"]) == round((1 - v["success"]["rate"]) * 3)
    with pytest.raises(SystemExit):
        pv.main(["--robot", "hyp2nav-e128-corridor", "--variants", "width=0"])
