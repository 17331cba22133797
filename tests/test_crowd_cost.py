"""The robot's cost to the crowd: each seed with the robot and without it."""

from __future__ import annotations

import math

import numpy as np

from crowdnav_mz.evaluation import crowd_cost, crowd_cost_summary, make_robot


class StillRobot:
    """Stands where it starts (unicycle action 0, stop)."""

    kinematics = "unicycle"

    def reset(self, seed=None):
        pass

    def act(self, obs):
        return 0


def test_a_robot_the_crowd_does_not_see_costs_it_nothing():
    records = [crowd_cost(make_robot("orca"), "complex", seed=k) for k in range(3)]
    humans = [h for r in records for h in r["humans"]]
    assert len(humans) == 30
    arrived = [h for h in humans if h["extra_time_s"] is not None]
    assert len(arrived) >= 25
    assert all(h["extra_time_s"] == 0.0 and h["extra_path_m"] == 0.0 for h in arrived)
    assert not any(h["censored"] for h in humans)
    # The invisible robot still passes close to humans: the humans' side counts it.
    assert sum(h["intrusion_steps"] for h in humans) > 0
    s = crowd_cost_summary(records)
    assert s["extra_time_to_goal_s"] == 0.0 and s["extra_time_to_goal_ci95"] == [0.0, 0.0]
    assert s["delayed_frac"] == 0.0


def test_a_visible_robot_far_from_everyone_costs_nothing():
    records = [crowd_cost(StillRobot(), "simple", seed=k, robot__visible=True,
                          robot__start=[20.0, 20.0], robot__goal=[25.0, 20.0]) for k in range(3)]
    humans = [h for r in records for h in r["humans"]]
    assert all(r["event"] == "timeout" for r in records)
    assert all(h["extra_time_s"] == 0.0 for h in humans if h["extra_time_s"] is not None)
    assert min(h["min_distance_to_robot_m"] for h in humans) > 10.0
    assert sum(h["intrusion_steps"] for h in humans) == 0


def test_a_visible_robot_standing_in_a_corridor_delays_the_crowd():
    records = [crowd_cost(StillRobot(), "corridor", seed=k, robot__visible=True) for k in range(6)]
    s = crowd_cost_summary(records)
    both = [h for r in records for h in r["humans"] if h["extra_time_s"] is not None]
    assert len(both) >= 20
    assert s["extra_time_to_goal_s"] > 0.0 and s["delayed_frac"] > 0.0
    assert max(h["extra_time_s"] for h in both) >= 1.0
    assert s["extra_time_to_goal_ci95"][0] <= s["extra_time_to_goal_s"] <= s["extra_time_to_goal_ci95"][1]
    assert not math.isnan(s["extra_path_m"])


def test_the_summary_pools_episodes_as_clusters():
    def rec(extra):
        return {"humans": [{"extra_time_s": x, "extra_path_m": 0.0 if x is not None else None,
                            "censored": x is None, "min_distance_to_robot_m": 1.0,
                            "intrusion_steps": 2} for x in extra]}
    s = crowd_cost_summary([rec([0.0, 2.0]), rec([1.0, None]), rec([3.0, 3.0])])
    # Episode means 1, 1, 3: their mean and a t interval over the three.
    assert s["extra_time_to_goal_s"] == np.mean([1.0, 1.0, 3.0])
    lo, hi = s["extra_time_to_goal_ci95"]
    half = 4.302652729911275 * np.std([1.0, 1.0, 3.0], ddof=1) / np.sqrt(3)
    assert np.isclose(lo, 5 / 3 - half) and np.isclose(hi, 5 / 3 + half)
    assert s["humans"] == 6 and s["humans_arrived_both"] == 5 and s["censored"] == 1
    assert s["delayed_frac"] == 4 / 5 and s["intrusion_steps_per_human"] == 2.0


def test_evaluate_reports_the_cost_in_json_and_table(tmp_path, capsys):
    import json

    import crowdnav_mz.evaluate

    out = tmp_path / "m.json"
    assert crowdnav_mz.evaluate.main(["--robot", "orca", "--scenario", "corridor", "--robot-visible",
                                      "--crowd-cost", "--episodes", "3", "--no-progress",
                                      "--per-episode", "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "cost to the crowd" in printed and "extra time to goal" in printed
    data = json.loads(out.read_text())
    cost = data["summary"]["crowd_cost"]
    assert cost["episodes"] == 3 and cost["humans"] == 18
    assert len(data["episodes"][0]["crowd_cost"]) == 6
    assert crowdnav_mz.evaluate.main(["--robot", "orca", "--scenario", "simple", "--humans",
                                      "orca,linear", "--crowd-cost", "--episodes", "2",
                                      "--no-progress"]) == 0
    assert "crowd extra time s [95% CI]" in capsys.readouterr().out
    # Without --crowd-cost the records and summaries carry no cost at all.
    assert crowdnav_mz.evaluate.main(["--robot", "orca", "--scenario", "simple", "--episodes", "2",
                                      "--no-progress", "--per-episode", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert "crowd_cost" not in data["summary"] and "crowd_cost" not in data["episodes"][0]


def test_the_cost_is_the_same_for_any_number_of_workers():
    from crowdnav_mz.evaluation import run_episodes

    one = run_episodes(make_robot("orca"), "corridor", episodes=4, progress=False, crowd_cost=True,
                       robot__visible=True)
    two = run_episodes(make_robot("orca"), "corridor", episodes=4, progress=False, crowd_cost=True,
                       workers=2, robot__visible=True)
    assert [r.crowd_cost for r in one] == [r.crowd_cost for r in two]


def test_paper_tables_refuse_the_crowd_cost(capsys):
    import pytest

    import crowdnav_mz.evaluate

    with pytest.raises(SystemExit) as e:
        crowdnav_mz.evaluate.main(["--paper-tables", "--crowd-cost"])
    assert e.value.code == 2
    assert "--crowd-cost applies to one robot" in capsys.readouterr().err
