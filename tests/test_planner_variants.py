"""benchmarks/planner_variants.py: the robot's networks under other planners."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from crowdnav_mz.agents.checkpoint import load_robot_ref
from crowdnav_mz.agents.planning import Lookahead, time_to_contact
from crowdnav_mz.metrics import time_to_collision
from crowdnav_mz.spaces import (H_PX, H_RADIUS_SUM, H_VX, R_GOAL_DIST, R_RADIUS, R_V_PREF,
                                ROBOT_DIM, unicycle_actions)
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


def _head_on():
    """A robot (radius 0.3, v_pref 1, goal 4 m ahead) and a human 1.5 m ahead walking at it at
    1 m/s (radius sum 0.6), with the human's true next state."""
    obs = torch.zeros(1, ROBOT_DIM + 5)
    obs[0, R_RADIUS], obs[0, R_GOAL_DIST], obs[0, R_V_PREF] = 0.3, 4.0, 1.0
    obs[0, ROBOT_DIM + H_PX], obs[0, ROBOT_DIM + H_VX] = 1.5, -1.0
    obs[0, ROBOT_DIM + H_RADIUS_SUM] = 0.6
    humans_next = obs[:, ROBOT_DIM:].reshape(1, 1, 5).clone()
    humans_next[0, 0, H_PX] = 1.25
    return obs, humans_next


def _action(rotation: float, speed: float) -> torch.Tensor:
    rot, spd = unicycle_actions(1.0)
    return torch.tensor([int(np.flatnonzero(np.isclose(rot, rotation) & np.isclose(spd, speed))[0])])


def _risk(obs, action, humans_next, horizon_s):
    la = Lookahead()
    la.foresight_s = horizon_s
    return la.foresight_risk(obs, action, humans_next).item()


def test_foresight_charges_the_contact_a_standing_robot_meets_after_the_step():
    obs, humans_next = _head_on()
    stop = torch.tensor([0])
    # after the step the human is 1.25 m ahead, closing at 1 m/s: contact 0.65 s later
    assert _risk(obs, stop, humans_next, 1.0) == pytest.approx(0.35, abs=1e-6)
    assert _risk(obs, stop, humans_next, 0.5) == 0.0
    # stepping aside at full speed (a quarter turn) leaves the human's lane: no contact ahead
    aside = _action(np.pi / 2, 1.0)
    assert _risk(obs, aside, humans_next, 2.0) == 0.0
    # walking on at the human makes the contact come sooner: (1.0 - 0.6) / 2 = 0.2 s
    on = _action(0.0, 1.0)
    assert _risk(obs, on, humans_next, 1.0) == pytest.approx(0.8, abs=1e-6)


def test_foresight_charges_a_colliding_step_in_full_and_a_winning_one_nothing():
    la = Lookahead()
    obs, humans_next = _head_on()
    humans_next[0, 0, H_PX] = 0.5                     # the human lunges 1 m: contact in the step
    on = _action(0.0, 1.0)
    plain, done = la.estimate_reward(obs, on, humans_next)
    la.foresight_s, la.foresight_weight = 1.0, 2.0
    charged, _ = la.estimate_reward(obs, on, humans_next)
    assert bool(done) and (charged - plain).item() == pytest.approx(2.0 * -0.25, abs=1e-6)
    obs[0, R_GOAL_DIST] = 0.4                         # the step now ends on the goal
    obs[0, ROBOT_DIM + H_PX] = 3.0
    humans_next[0, 0, H_PX] = 2.75
    la.foresight_weight = 0.0
    plain, won = la.estimate_reward(obs, on, humans_next)
    la.foresight_weight = 2.0
    assert bool(won) and torch.equal(la.estimate_reward(obs, on, humans_next)[0], plain)


def test_the_foresight_variant_adds_its_charge_to_the_planners_reward_estimate():
    learner = load_robot_ref("hyp2nav-e128-corridor").learner
    obs = torch.zeros(1, learner.lookahead.wall_nodes * 7 + ROBOT_DIM + 5 * 6)
    head_on, humans_next = _head_on()
    obs[:, :ROBOT_DIM + 5] = head_on
    humans_next = torch.cat([humans_next, torch.zeros(1, 5, 5)], 1)
    humans_next[0, 1:, H_PX] = 50.0                      # the other five far away, standing
    obs[0, ROBOT_DIM + 5::5][:5] = 50.0
    obs[0, ROBOT_DIM + 5 + H_RADIUS_SUM:ROBOT_DIM + 30:5] = 0.6
    humans_next[0, 1:, H_RADIUS_SUM] = 0.6
    stop = torch.tensor([0])
    plain, done = learner.lookahead.estimate_reward(obs, stop, humans_next)
    learner.set_planning_foresight(1.0, 2.0)
    assert learner.planning_foresight == {"horizon_s": 1.0, "weight": 2.0}
    charged, done2 = learner.lookahead.estimate_reward(obs, stop, humans_next)
    assert torch.equal(done, done2) and not bool(done)
    assert (charged - plain).item() == pytest.approx(2.0 * -0.25 * 0.35, abs=1e-6)
    with pytest.raises(ValueError, match="foresight horizon must be a finite number > 0"):
        learner.set_planning_foresight(0.0, 1.0)
    with pytest.raises(ValueError, match="foresight weight must be a finite number >= 0"):
        learner.set_planning_foresight(1.0, -1.0)


@pytest.mark.parametrize("seed", range(3))
def test_time_to_contact_is_the_metrics_time_to_collision(seed):
    rng = np.random.default_rng(seed)
    p, v = rng.normal(size=(500, 2)) * 2, rng.normal(size=(500, 2))
    reach = rng.uniform(0.3, 1.0, 500)
    ours = time_to_contact(torch.tensor(p), torch.tensor(v), torch.tensor(reach)).numpy()
    theirs = time_to_collision(p, v, reach)
    assert np.array_equal(np.isinf(ours), np.isinf(theirs))
    assert np.isinf(theirs).any() and (theirs == 0).any() and np.isfinite(theirs[theirs > 0]).any()
    np.testing.assert_allclose(ours[np.isfinite(ours)], theirs[np.isfinite(theirs)], atol=1e-9)


@pytest.mark.parametrize("text, message", [
    ("width", "expected KIND=VALUE"), ("width=0", "1 … 81"), ("width=82", "1 … 81"),
    ("depth=2:10", "depth D needs D widths"), ("depth=1:100", "1 … 81"),
    ("margin=-1:0.2", ">= 0"), ("breadth=3", "width, depth, margin, foresight or route"),
    ("width=x", "'width=x'"), ("foresight=0:1", "horizon must be finite and > 0"),
    ("foresight=1:-2", "weight must be finite and >= 0"),
    ("route=0:0.1", "route stall_s must be finite and > 0"),
    ("route=5:-1", "route margin_m must be finite and >= 0"),
    ("route=5", "route=S:M or route=S:M:T"), ("route=5:0.1:-1", "route shield_s must be")])
def test_a_bad_variant_is_named(pv, text, message):
    with pytest.raises(ValueError, match=message):
        pv.parse_variant(text)


def test_variants_combine_and_a_route_wraps_the_robot(pv):
    from crowdnav_mz.agents.route import RouteRecovery
    robot = pv.robot_for("hyp2nav-e128-corridor", "width=20+route=4:0.05")
    assert isinstance(robot, RouteRecovery)
    assert robot.config.stall_s == 4.0 and robot.config.margin_m == 0.05
    assert robot.config.shield_s == 0.0
    assert pv.robot_for("hyp2nav-e128-corridor", "route=5:0.1:0.25").config.shield_s == 0.25
    assert robot.learner.train_config.planning_width == 20
    assert not isinstance(pv.robot_for("hyp2nav-e128-corridor", "width=20"), RouteRecovery)
    with pytest.raises(ValueError, match="each kind at most once"):
        pv.parse_variants("width=3+width=5")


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
        assert set(v["stuck_timeouts"]) <= set(v["failed_seeds"])
    with pytest.raises(SystemExit):
        pv.main(["--robot", "hyp2nav-e128-corridor", "--variants", "width=0"])


def test_a_stuck_time_out_is_one_where_the_robot_ends_where_it_was_10_s_before(pv):
    from crowdnav_mz.agents.simple_robots import StillRobot
    assert pv.stuck_timeouts(StillRobot(), "corridor", "val", [0, 1]) == [0, 1]
    moving = load_robot_ref("hyp2nav-e128-corridor")
    assert pv.stuck_timeouts(moving, "corridor", "val", [0]) == []    # it reaches the goal
