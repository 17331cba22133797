"""crowdnav_mz.agents.route: the stalled robot's route round standing humans and walls."""

import json
import math

import numpy as np
import pytest
import torch

from crowdnav_mz.agents.checkpoint import load_robot_ref
from crowdnav_mz.agents.route import RouteConfig, RouteRecovery, field_at, route_field
from crowdnav_mz.spaces import (H_PX, H_PY, H_RADIUS_SUM, H_VX, HUMAN_DIM, R_GOAL_DIST, R_RADIUS,
                                R_V_PREF, ROBOT_DIM, W_AHEAD, W_BACK, W_DX, W_MASK, W_PY,
                                WALL_DIM, robot_obs_dim)

N_HUMANS, N_WALLS = 6, 6          # the corridor's robot observation


def corridor_obs(humans, goal=4.0, far=(-20.0, 0.0)):
    """A hand-built corridor observation: the robot at the origin facing its goal ``goal`` m
    ahead, walls at y = ±1.5 from x = −7 to 7, the given humans ``(x, y, vx)`` standing or
    walking, the rest parked ``far`` behind (radius sum 0.6 m each)."""
    obs = np.zeros(robot_obs_dim(N_HUMANS, N_WALLS), dtype=np.float32)
    obs[R_RADIUS], obs[R_GOAL_DIST], obs[R_V_PREF] = 0.3, goal, 1.0
    rows = list(humans) + [(far[0], far[1], 0.0)] * (N_HUMANS - len(humans))
    for i, (x, y, vx) in enumerate(rows):
        h = ROBOT_DIM + HUMAN_DIM * i
        obs[h + H_PX], obs[h + H_PY], obs[h + H_VX], obs[h + H_RADIUS_SUM] = x, y, vx, 0.6
    for k, (y, dx) in enumerate(((1.5, -1.0), (-1.5, 1.0))):   # the robot on each edge's left
        w = ROBOT_DIM + HUMAN_DIM * N_HUMANS + WALL_DIM * k
        obs[w + W_PY], obs[w + W_DX], obs[w + W_MASK] = y, dx, 1.0
        obs[w + W_BACK] = obs[w + W_AHEAD] = 7.0
    return obs


def at(field, xs, ys, x, y):
    return float(field_at(field, xs, ys, np.array([[x, y]]))[0])


def test_an_open_corridor_routes_straight_to_the_goal():
    f, xs, ys = route_field(corridor_obs([]), N_WALLS)
    assert at(f, xs, ys, 0, 0) == pytest.approx(4.0 - 0.3, abs=0.06)
    # the walls, inflated by the robot's radius and 0.05 m, are blocked; beyond them too
    assert math.isinf(at(f, xs, ys, 0, 1.2)) and math.isinf(at(f, xs, ys, 0, -1.2))
    assert math.isfinite(at(f, xs, ys, 0, 1.1)) and math.isinf(at(f, xs, ys, 0, 2.5))


def test_a_standing_human_ahead_makes_the_route_go_round_it():
    f, xs, ys = route_field(corridor_obs([(2.0, 0.0, 0.0)]), N_WALLS)
    straight = 4.0 - 0.3
    around = at(f, xs, ys, 0, 0)
    assert straight + 0.1 < around < straight + 1.0
    # blocked out to its radius sum plus the margin, free just beyond
    assert math.isinf(at(f, xs, ys, 2.0, 0.65)) and math.isfinite(at(f, xs, ys, 2.0, 0.75))


def test_a_walking_human_blocks_without_the_margin():
    f, xs, ys = route_field(corridor_obs([(2.0, 0.0, 1.0)]), N_WALLS)
    assert math.isfinite(at(f, xs, ys, 2.0, 0.65)) and math.isinf(at(f, xs, ys, 2.0, 0.55))


def test_a_wall_of_standing_humans_leaves_no_route_and_a_narrow_gap_only_a_squeeze():
    barrier = [(2.0, -1.0, 0.0), (2.0, 0.0, 0.0), (2.0, 1.0, 0.0)]      # gaps of 0.4 m
    f, xs, ys = route_field(corridor_obs(barrier), N_WALLS)
    assert math.isinf(at(f, xs, ys, 0, 0))
    gap = [(2.0, -0.63, 0.0), (2.0, 0.63, 0.0)]       # 0.66 m between them: 0.03 m to spare
    f, xs, ys = route_field(corridor_obs(gap), N_WALLS)
    assert math.isinf(at(f, xs, ys, 0, 0))
    f, xs, ys = route_field(corridor_obs(gap), N_WALLS, RouteConfig(margin_m=0.0))
    assert math.isfinite(at(f, xs, ys, 0, 0))


def test_the_route_field_rejects_bad_settings():
    with pytest.raises(ValueError, match="route cell_m must be finite and > 0"):
        RouteConfig(cell_m=0.0)
    with pytest.raises(ValueError, match="route margin_m must be finite and >= 0"):
        RouteConfig(margin_m=-0.1)


@pytest.fixture(scope="module")
def corridor_robot():
    return load_robot_ref("hyp2nav-e128-corridor")


def test_the_routes_action_steps_round_a_standing_human_without_contact(corridor_robot):
    robot = RouteRecovery(corridor_robot)
    la = robot.learner.lookahead
    obs = corridor_obs([(0.75, 0.0, 0.0)])          # 0.15 m clear of the robot, dead ahead
    a = robot.route_action(obs)
    assert a is not None
    x = torch.as_tensor(obs[None])
    _, _, p = la.displacement(x, torch.tensor([a]))
    end = p[0].numpy()
    assert np.hypot(end[0] - 0.75, end[1]) > 0.6          # no contact at the step's end
    f, xs, ys = route_field(obs, N_WALLS)
    assert at(f, xs, ys, *end) < at(f, xs, ys, 0.0, 0.0) < math.inf
    assert abs(end[1]) > 0.01                              # it steps sideways, not on


def test_a_stalled_robot_takes_the_route_and_hands_back_once_it_has_gained(corridor_robot):
    robot = RouteRecovery(corridor_robot, RouteConfig(stall_s=2.0, release_m=1.0))
    calls = []
    plain = corridor_robot.act
    robot.robot = type("Counting", (), {
        "act": lambda self, o: calls.append(1) or plain(o), "reset": lambda self, s=None: None,
        "bind": lambda self, env: None})()
    robot.reset(7)
    obs = corridor_obs([(2.0, 0.0, 0.0)])
    steps = int(round(2.0 / robot.learner.time_step_s))
    for _ in range(steps):                      # under 2 s without progress: the learner acts
        robot.act(obs)
    assert len(calls) == steps and robot.route_steps == 0
    robot.act(obs)                              # 2 s without progress: the route acts
    assert len(calls) == steps and robot.route_steps == 1
    assert robot.routed_seeds == [7]
    gained = corridor_obs([(1.0, 0.0, 0.0)], goal=4.0 - 1.05)
    robot.act(gained)                           # 1 m closer: the learner again
    assert len(calls) == steps + 1 and robot.route_steps == 1
    robot.reset(8)
    assert robot.route_steps == 0 and robot.routed_seeds == [7]


def test_the_shield_swaps_an_action_that_leaves_too_little_time_for_a_safe_one(corridor_robot):
    from crowdnav_mz.agents.planning import time_to_contact

    robot = RouteRecovery(corridor_robot, RouteConfig(shield_s=0.25))
    la = robot.learner.lookahead
    obs = corridor_obs([(0.9, 0.0, -1.0)])          # a human 0.3 m clear, walking at the robot
    stop = 0
    ends, unsafe = robot._unsafe(obs, 0.25)
    assert unsafe[stop] and not unsafe.all()
    a = robot.shielded(obs, stop)
    assert a != stop and not unsafe[a]
    # the action taken leaves at least 0.25 s to contact once the step is over
    x = torch.as_tensor(obs[None])
    vel, _, p = la.displacement(x, torch.tensor([a]))
    with torch.inference_mode():
        hn = robot.learner.predictor(x)
    tau = time_to_contact(hn[0, 0, :2] - p[0], hn[0, 0, 2:4] - vel[0], torch.tensor(0.6))
    assert float(tau) >= 0.25
    assert robot.shielded(obs, a) == a               # a safe action is kept
    assert robot.shielded(corridor_obs([]), stop) == stop


def test_the_route_robot_plays_one_observation_at_a_time(corridor_robot):
    robot = RouteRecovery(corridor_robot)
    assert robot.acts_on_batches is False
    with pytest.raises(ValueError, match="one observation at a time"):
        robot.act(np.zeros((2, robot_obs_dim(N_HUMANS, N_WALLS)), dtype=np.float32))


def test_evaluate_cli_plays_a_trained_robot_with_foresight_and_the_route(tmp_path, capsys):
    from crowdnav_mz.evaluate import main as evaluate_main

    j = tmp_path / "r.json"
    assert evaluate_main(["--pretrained", "hyp2nav-e128-corridor", "--scenario", "corridor",
                          "--episodes", "2", "--plan-foresight", "0.5:2", "--route-recovery",
                          "--json", str(j), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "hyp2nav-e128-corridor+route" in out and "planner foresight 0.5 s, weight 2" in out
    assert "route recovery after 5 s without 0.3 m of progress, 0.1 m clear" in out
    s = json.loads(j.read_text())["summary"]
    assert s["planning_foresight"] == {"horizon_s": 0.5, "weight": 2.0}
    assert s["route_recovery"]["stall_s"] == 5.0 and s["route_recovery"]["margin_m"] == 0.1
    assert s["route_recovery"]["shield_s"] == 0.25 and "shield 0.25 s" in out
    for argv, message in (
            (["--robot", "orca", "--route-recovery"], "--route-recovery applies to a trained robot"),
            (["--robot", "orca", "--plan-foresight", "0.5:2"],
             "--plan-foresight applies to a trained robot"),
            (["--pretrained", "hyp2nav-e128-corridor", "--route-recovery", "5"],
             "--route-recovery takes 2 or 3 numbers as A:B or A:B:C"),
            (["--pretrained", "hyp2nav-e128-corridor", "--route-recovery", "0:0.1"],
             "--route-recovery: route stall_s must be finite and > 0"),
            (["--pretrained", "hyp2nav-e128-corridor", "--plan-foresight", "0.5:nan"],
             "--plan-foresight takes 2 numbers as A:B"),
            (["--pretrained", "hyp2nav-e128-corridor", "--route-recovery", "--compile"],
             "leave out --compile")):
        with pytest.raises(SystemExit):
            evaluate_main(argv + ["--scenario", "corridor", "--episodes", "1", "--no-progress"])
        assert message in capsys.readouterr().err
