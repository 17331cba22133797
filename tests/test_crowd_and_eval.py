"""ORCA crowd in the environment, the ORCA robot, metrics, the evaluation CLI, the wheel."""

import json
import math
import subprocess
import sys
import zipfile

import numpy as np
import pytest

import crowdnav_mz
import crowdnav_mz.evaluate
from crowdnav_mz import metrics, policies
from crowdnav_mz.agents import ORCARobot
from crowdnav_mz.env import ROBOT


def test_registry_builds_models_by_name_and_by_path():
    assert {"orca", "linear"} <= set(policies.available())
    orca = policies.make("orca", time_horizon_s=4.0)
    assert type(orca).__name__ == "ORCA" and orca.params()["time_horizon_s"] == 4.0
    by_path = policies.make("crowdnav_mz.policies.orca:ORCA")
    assert type(by_path) is type(orca)
    assert policies.make(orca) is orca


def test_orca_humans_keep_their_gaps_over_100_circle_crossings():
    """SPEC: ORCA keeps human-human gaps >= 0.02 m (radius margin 0.01 m each).

    Over 100 noisy 5-human circle crossings this holds on all but a handful of steps; on those,
    ORCA's linear programme is infeasible (3rd programme) and RVO2 itself lets the gap dip to
    about 0.016 m -- the test checks that the worst step is exactly what RVO2 computes.
    """
    from test_orca import _rvo2_reference, pref_velocity

    env = crowdnav_mz.parallel_env("simple")
    crowd = policies.make("orca")
    crowd.bind(env.crowd_spec())
    radii = env.human_radius
    worst, worst_state, steps, below = np.inf, None, 0, 0
    for seed in range(100):
        env.reset(seed=seed)
        for _ in range(120):
            state = (env.world.position[1:].copy(), env.world.velocity[1:].copy(),
                     env.human_goals.copy())
            v = crowd.act(env.human_obs_array)
            actions = {ROBOT: 0}
            actions.update(zip(env.human_agents, v))
            env.step(actions)
            p = env.world.position[1:]
            d = np.hypot(*(p[:, None] - p[None]).transpose(2, 0, 1)) - radii[:, None] - radii[None]
            np.fill_diagonal(d, np.inf)
            steps += 1
            below += d.min() < 0.02
            if d.min() < worst:
                worst, worst_state = d.min(), (state, v)
            if not env.agents:
                break
    assert worst > 0.01, worst
    assert below / steps < 2e-3, (below, steps)
    (p, vel, goals), ours = worst_state
    scene = {"time_step": 0.25, "agents": [
        {"position": p[i].tolist(), "velocity": vel[i].tolist(),
         "pref_velocity": pref_velocity(goals, p)[i].tolist(), "radius": 0.31, "max_speed": 1.0,
         "neighbor_dist": 10.0, "max_neighbors": 10, "time_horizon": 5.0,
         "time_horizon_obst": 5.0} for i in range(len(p))]}
    rvo2 = np.asarray(_rvo2_reference(scene, np.float32), dtype=float)
    assert np.abs(rvo2 - ours).max() < 1e-5


def test_orca_crowd_reaches_goals_in_the_env():
    env = crowdnav_mz.make_robot_env("simple", humans="orca")
    env.reset(seed=0)
    for _ in range(12):
        _, _, term, trunc, _ = env.step(0)
        if term or trunc:
            break
    # Every human walks towards its goal: the crowd's mean goal distance shrinks.
    d = np.hypot(*(env.env.human_goals - env.env.world.position[1:]).T)
    assert d.mean() < 8.0 - 1.5


@pytest.mark.parametrize("scenario", crowdnav_mz.available_scenarios())
def test_orca_robot_runs_through_every_scenario(scenario):
    """Every shipped scenario is solvable by the scripted ORCA robot: on open floors it reaches
    the goal in at least 4 of 10 test episodes, among walls (corridor, doorway: measured 2 and 3
    of 10, 6 and 13 of 30) in at least one; a time-out lasts exactly the time limit, and nothing
    ends later."""
    robot = ORCARobot()
    records = crowdnav_mz.evaluate.run_episodes(robot, scenario, episodes=10, progress=False)
    events = [r.event for r in records]
    sc = crowdnav_mz.load_scenario(scenario)
    assert set(events) <= {"success", "collision", "timeout"}
    assert events.count("success") >= (1 if sc.obstacles else 4), events
    assert all(r.time_s == pytest.approx(sc.time_limit_s) for r in records if r.event == "timeout")
    assert all(r.time_s <= sc.time_limit_s + 1e-9 for r in records)


@pytest.mark.parametrize("scenario", ["corridor", "doorway"])
def test_orca_robot_uses_the_map_and_never_hits_a_wall(scenario):
    env = crowdnav_mz.make_robot_env(scenario, humans="orca", robot__kinematics="velocity",
                                     split="test")
    robot = ORCARobot()
    robot.bind(env.env)
    ends = []
    for seed in range(10):
        obs, _ = env.reset(seed=seed)
        while True:
            obs, _, term, trunc, info = env.step(robot.act(obs))
            if term or trunc:
                break
        ends.append(info["collided_with"])
    assert "obstacle" not in ends, ends
    with pytest.raises(ValueError, match="one observation at a time"):
        robot.act(np.stack([obs, obs]))


def test_orca_robot_avoids_a_static_human_in_its_way(scenario_file):
    path = scenario_file('name = "x"\n[robot]\nkinematics = "velocity"\n'
                         '[[humans]]\ncount = 1\nspawn = "static"\n')
    env = crowdnav_mz.make_robot_env(path, humans="linear")
    obs, _ = env.reset(seed=0)
    env.env.set_state(human_positions=[[0.05, 0.0]], human_goals=[[0.05, 0.0]])
    obs = env.env._observe()[ROBOT]
    robot = ORCARobot()
    robot.bind(env.env)
    dmin = np.inf
    for _ in range(120):
        obs, _, term, trunc, info = env.step(robot.act(obs))
        dmin = min(dmin, info["min_distance_m"])
        if term or trunc:
            break
    assert info["event"] == "success"
    assert dmin > 0.15  # safety space 0.2 m minus ORCA's one-step slack


def test_orca_robot_layout_and_errors():
    robot = ORCARobot()
    env = crowdnav_mz.parallel_env("simple", robot__kinematics="velocity")
    obs, _ = env.reset(seed=2)
    rows = robot.joint_state_rows(obs[ROBOT])
    assert rows.shape == (1, 8 + 7 * 5)
    assert rows[0, 5] == pytest.approx(obs[ROBOT][5]) and rows[0, 6] == 0.0
    assert rows[0, 8 + 4] == pytest.approx(0.3 + 0.2)  # human radius + safety space
    v = robot.act(obs[ROBOT])
    assert v.shape == (2,) and np.hypot(*v) <= 1.0 + 1e-9
    assert v[0] > 0.5  # heads for the goal (x axis of its frame) at the start
    with pytest.raises(ValueError, match="9 \\+ 5n"):
        robot.act(np.zeros(10))
    with pytest.raises(ValueError, match="safety_on"):
        ORCARobot(safety_on="robot")


def test_wilson_interval_and_returns():
    lo, hi = metrics.wilson_interval(50, 100)
    assert lo == pytest.approx(0.4038, abs=1e-4) and hi == pytest.approx(0.5962, abs=1e-4)
    assert metrics.wilson_interval(0, 10)[0] == 0.0
    g = metrics.discounted_returns([1.0, 0.0, 2.0], 0.5)
    assert g.tolist() == [1.5, 1.0, 2.0]
    gamma = metrics.step_discount(0.25)
    assert gamma == pytest.approx(0.9 ** 0.25)
    # Timeout: the last reward is lowered by 0.25 for the metric.
    assert metrics.average_return([0.0, 0.0], "timeout", 1.0) == pytest.approx(-0.25)
    assert metrics.average_return([0.0, 0.25], "success", 1.0) == pytest.approx(0.25)


def test_summarize_counts_and_discomfort():
    recs = [metrics.EpisodeRecord(0, "success", 10.0, [0.1, 0.25], [0.5, 0.1]),
            metrics.EpisodeRecord(1, "collision", 2.0, [-0.25], [-0.1]),
            metrics.EpisodeRecord(2, "success", 12.0, [0.3], [1.0])]
    s = metrics.summarize(recs, 0.9)
    assert s["success_rate"] == pytest.approx(2 / 3) and s["collision_rate"] == pytest.approx(1 / 3)
    assert s["success_rate"] + s["collision_rate"] + s["timeout_rate"] == pytest.approx(1.0)
    assert s["navigation_time_s"] == pytest.approx(11.0)
    assert s["discomfort_frequency"] == pytest.approx(2 / 4)
    assert s["discomfort_mean_min_distance_m"] == pytest.approx(0.0)
    expected = np.mean([np.mean([0.1 + 0.9 * 0.25, 0.25]), -0.25, 0.3])
    assert s["average_return"] == pytest.approx(expected)
    with pytest.raises(ValueError, match="unfinished or unknown"):
        metrics.summarize([metrics.EpisodeRecord(0, "running", 1.0, [0.0], [1.0])], 0.9)


def test_evaluate_cli_prints_and_writes_json(tmp_path):
    out = tmp_path / "res" / "orca.json"
    proc = subprocess.run([sys.executable, "-m", "crowdnav_mz.evaluate", "--robot", "orca",
                           "--scenario", "simple", "--episodes", "6", "--json", str(out),
                           "--per-episode", "--no-progress"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "success" in proc.stdout and "average return" in proc.stdout
    data = json.loads(out.read_text())
    s = data["summary"]
    assert s["episodes"] == 6 and len(data["episodes"]) == 6
    assert math.isclose(s["success_rate"] + s["collision_rate"] + s["timeout_rate"], 1.0)
    bad = subprocess.run([sys.executable, "-m", "crowdnav_mz.evaluate", "--robot", "nobody",
                          "--episodes", "1"], capture_output=True, text=True)
    assert bad.returncode == 2 and "unknown robot 'nobody'" in bad.stderr


def test_evaluate_against_several_crowds_gives_one_row_each_on_the_same_seeds(tmp_path, capsys):
    out = tmp_path / "crowds.json"
    assert crowdnav_mz.evaluate.main(["--robot", "orca", "--scenario", "simple", "--episodes", "4",
                                      "--humans", "orca, linear,social_force", "--json", str(out),
                                      "--per-episode", "--no-progress"]) == 0
    lines = capsys.readouterr().out.splitlines()
    rows = [ln.split()[0] for ln in lines[2:5]]
    assert lines[1].split()[0] == "crowd" and rows == ["orca", "linear", "social_force"]
    data = json.loads(out.read_text())
    assert [s["humans"] for s in data["summaries"]] == ["orca", "linear", "social_force"]
    # the same test seeds for every crowd, and each row is that crowd's own evaluation
    for name in ("orca", "linear", "social_force"):
        assert [e["seed"] for e in data["episodes"][name]] == [0, 1, 2, 3]
    single = crowdnav_mz.evaluate.evaluate(ORCARobot(), "simple", "linear", episodes=4, progress=False)
    assert data["summaries"][1]["success_rate"] == single["summary"]["success_rate"]
    assert data["summaries"][1]["average_return"] == pytest.approx(single["summary"]["average_return"])
    with pytest.raises(SystemExit):
        crowdnav_mz.evaluate.main(["--humans", "orca,,linear", "--episodes", "1", "--no-progress"])
    assert "empty crowd name" in capsys.readouterr().err


def test_evaluation_is_reproducible():
    a = crowdnav_mz.evaluate.evaluate(ORCARobot(), "complex", episodes=5, progress=False)
    b = crowdnav_mz.evaluate.evaluate(ORCARobot(), "complex", episodes=5, progress=False)
    assert a["episodes"] == b["episodes"]


def test_wheel_contains_the_mapped_packages(tmp_path):
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run([sys.executable, "-m", "build", "--wheel", "--no-isolation",
                           "--outdir", str(tmp_path), str(root)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    wheel = next(tmp_path.glob("crowdnav_mz-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    for required in ["crowdnav_mz/__init__.py", "crowdnav_mz/env.py", "crowdnav_mz/world.py",
                     "crowdnav_mz/policies/__init__.py", "crowdnav_mz/policies/orca.py",
                     "crowdnav_mz/policies/base.py", "crowdnav_mz/agents/__init__.py",
                     "crowdnav_mz/agents/orca_robot.py", "crowdnav_mz/scenarios/complex.toml",
                     "crowdnav_mz/scenarios/simple.toml", "crowdnav_mz/scenarios/complex_square.toml",
                     "crowdnav_mz/scenarios/generalization.toml",
                     "crowdnav_mz/policies/learned.py", "crowdnav_mz/policies/data/learned_default.pt",
                     "crowdnav_mz/human_env.py", "crowdnav_mz/train_humans.py",
                     "crowdnav_mz/pretrained.py", "crowdnav_mz/paper.py", "crowdnav_mz/cli.py",
                     "crowdnav_mz/runs.py", "crowdnav_mz/evaluation.py", "crowdnav_mz/datafiles.py",
                     "crowdnav_mz/robot_training.py", "crowdnav_mz/crowd_training.py",
                     "crowdnav_mz/agents/ppo.py", "crowdnav_mz/agents/shipped.py",
                     *(f"crowdnav_mz/agents/pretrained/{p.name}"
                       for p in (root / "agents" / "pretrained").glob("*.pt"))]:
        assert required in names, required
    assert "crowdnav_mz/agents/pretrained/hyp2nav-e2-simple.pt" in names
    assert not any(n.startswith(("agents/", "policies/", "scenarios/", "tests/")) for n in names)
