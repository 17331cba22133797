"""A visible robot is a neighbour to every crowd model; ``evaluate --robot-visible`` makes it one."""

from __future__ import annotations

import json

import numpy as np
import pytest

import crowdnav_mz
import crowdnav_mz.evaluate
from crowdnav_mz import policies


def first_velocity(crowd: str, visible: bool, robot_at=(0.0, -1.8)) -> np.ndarray:
    """Human 0's velocity in a hand-built scene: it walks at 1 m/s from (0, −3) to its goal at
    (0, 3); the robot stands at ``robot_at``; the four other humans stand at their goals, 3.5 m
    to either side of its path."""
    env = crowdnav_mz.parallel_env("simple", robot__visible=visible)
    model = policies.make(crowd)
    model.bind(env.crowd_spec())
    env.reset(seed=0)
    model.reset(0)
    side = np.array([[3.5, 2.0], [-3.5, 2.0], [3.5, -2.0], [-3.5, -2.0]])
    positions = np.vstack([[0.0, -3.0], side])
    goals = np.vstack([[0.0, 3.0], side])
    velocities = np.zeros((env.n_humans, 2))
    velocities[0] = (0.0, 1.0)
    obs = env.set_state(robot_position=robot_at, robot_velocity=(0.0, 0.0),
                        human_positions=positions, human_velocities=velocities, human_goals=goals)
    return model.act(np.stack([obs[a] for a in env.human_agents]))[0]


@pytest.mark.parametrize("crowd", ["orca", "social_force", "learned", "learned_reactive"])
def test_a_visible_robot_in_a_humans_path_changes_what_each_crowd_model_does(crowd):
    unseen = first_velocity(crowd, visible=False)
    seen = first_velocity(crowd, visible=True)
    # Without the robot in its observation the human heads for its goal, up (the robot-blind
    # learned crowd about 6 degrees off; the reactive one, trained to keep its distance from
    # other humans too, 26 degrees away from the two standing 3.5 m to its side).
    assert unseen[1] > 0.85 and abs(unseen[0]) < 0.5, unseen
    # With it, the robot standing 1.2 m ahead holds the human back (measured: ORCA 0.87 m/s
    # towards the goal and turning aside, social force 0.97, the robot-blind learned crowd 0.93,
    # the reactive one steps back, -0.20 m/s).
    assert seen[1] < unseen[1] - 0.02, (seen, unseen)


@pytest.mark.parametrize("crowd", ["orca", "social_force", "social_force_body"])
def test_a_visible_robot_far_from_everyone_changes_nothing_for_the_local_models(crowd):
    # ORCA and social force react to neighbours near them only. (The learned crowd pools every
    # filled slot, so a visible robot 16 m away still turns its humans by about 0.2 m/s.)
    far = (-14.0, -14.0)
    np.testing.assert_allclose(first_velocity(crowd, True, far), first_velocity(crowd, False, far),
                               atol=1e-6)


def test_the_linear_crowd_ignores_a_visible_robot():
    np.testing.assert_array_equal(first_velocity("linear", True), first_velocity("linear", False))


def test_evaluate_robot_visible_makes_the_robot_visible_whatever_the_scenario(tmp_path, capsys):
    out = tmp_path / "m.json"
    args = ["--robot", "orca", "--scenario", "simple", "--episodes", "3", "--no-progress"]
    assert crowdnav_mz.evaluate.main([*args, "--robot-visible", "--json", str(out)]) == 0
    assert "robot orca (visible to the crowd)" in capsys.readouterr().out
    assert json.loads(out.read_text())["summary"]["robot_visible"] is True
    assert crowdnav_mz.evaluate.main([*args, "--json", str(out)]) == 0
    assert "(invisible to the crowd)" in capsys.readouterr().out
    assert json.loads(out.read_text())["summary"]["robot_visible"] is False


def test_paper_tables_refuse_a_visible_robot(capsys):
    with pytest.raises(SystemExit) as e:
        crowdnav_mz.evaluate.main(["--paper-tables", "--robot-visible"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("python -m crowdnav_mz.evaluate: error: --paper-tables follows the paper's")
    assert "\n" not in err
