"""PettingZoo API conformance, spaces against the documented layouts, import hygiene."""

import subprocess
import sys

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test
from pettingzoo.utils.conversions import parallel_to_aec

import crowdnav_mz
from crowdnav_mz.env import ROBOT


@pytest.mark.parametrize("scenario", crowdnav_mz.available_scenarios())
def test_parallel_api_every_scenario(scenario):
    parallel_api_test(crowdnav_mz.parallel_env(scenario), num_cycles=200)


@pytest.mark.parametrize("kinematics", ["holonomic", "velocity"])
def test_parallel_api_other_kinematics(kinematics):
    parallel_api_test(crowdnav_mz.parallel_env("simple", robot__kinematics=kinematics),
                      num_cycles=200)


def test_aec_api_through_converter():
    api_test(parallel_to_aec(crowdnav_mz.parallel_env("complex")), num_cycles=200)
    api_test(crowdnav_mz.env("simple"), num_cycles=100)


def test_shipped_scenarios_are_the_papers():
    assert crowdnav_mz.available_scenarios() == ["cluttered", "complex", "complex_square", "corridor",
                                                 "corridor_room", "doorway", "generalization",
                                                 "simple"]
    counts = {name: [(g.spawn, g.count) for g in crowdnav_mz.load_scenario(name).humans]
              for name in crowdnav_mz.available_scenarios()}
    assert counts == {"simple": [("circle", 5)], "complex": [("circle", 5), ("square", 5)],
                      "complex_square": [("square", 10)],
                      "generalization": [("circle", 5), ("square", 15)],
                      "corridor": [("square", 6)], "doorway": [("circle", 5)],
                      "cluttered": [("circle", 4), ("square", 4)],
                      "corridor_room": [("square", 6), ("circle", 3)]}
    assert [len(crowdnav_mz.load_scenario(n).obstacles) for n in ("corridor", "doorway")] == [2, 2]
    assert not any(crowdnav_mz.load_scenario(n).obstacles
                   for n in ("simple", "complex", "complex_square", "generalization"))
    s = crowdnav_mz.load_scenario("complex")
    assert (s.time_step_s, s.time_limit_s, s.max_steps) == (0.25, 30.0, 120)
    assert s.robot.start == (0.0, -4.0) and s.robot.goal == (0.0, 4.0)
    assert s.robot.heading_rad == pytest.approx(np.pi / 2) and not s.robot.visible
    assert (s.reward.success, s.reward.collision, s.reward.progress) == (0.25, -0.25, 0.2)


@pytest.mark.parametrize("scenario,n", [("simple", 5), ("complex", 10), ("generalization", 20)])
def test_spaces_match_documented_layout(scenario, n):
    env = crowdnav_mz.parallel_env(scenario)
    assert env.possible_agents == [ROBOT] + [f"human_{i}" for i in range(n)]
    assert env.observation_space(ROBOT).shape == (9 + 5 * n,)
    assert env.observation_space("human_0").shape == (8 + 7 * n,)
    assert env.action_space(ROBOT).n == 81
    assert env.action_space("human_0").shape == (2,)
    obs, _ = env.reset(seed=0)
    for agent, o in obs.items():
        assert o.dtype == np.float32 and o.shape == env.observation_space(agent).shape
    assert env.observation_space(ROBOT) is env.observation_space(ROBOT)


def test_velocity_mode_space():
    env = crowdnav_mz.parallel_env("simple", robot__kinematics="velocity")
    space = env.action_space(ROBOT)
    assert space.shape == (2,) and space.high.tolist() == [1.0, 1.0]


def test_import_and_env_construction_do_not_import_torch():
    code = ("import sys, crowdnav_mz; e = crowdnav_mz.parallel_env('complex'); e.reset(seed=0);"
            "r = crowdnav_mz.make_robot_env('complex', humans='linear'); r.reset(seed=0);"
            "print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_render_rgb_array_and_gif(tmp_path):
    from PIL import Image

    from crowdnav_mz.rendering import write_gif

    env = crowdnav_mz.make_robot_env("simple", humans="linear", render_mode="rgb_array")
    env.reset(seed=1)
    frames = [env.render()]
    for _ in range(3):
        env.step(0)
        frames.append(env.render())
    assert frames[0].dtype == np.uint8 and frames[0].ndim == 3 and frames[0].shape[2] == 3
    assert not np.array_equal(frames[0], frames[-1])
    path = tmp_path / "ep.gif"
    write_gif(frames, path)
    assert Image.open(path).n_frames == len(frames)


def test_render_without_mode_warns_and_returns_none():
    env = crowdnav_mz.parallel_env("simple")
    env.reset(seed=0)
    assert env.render() is None


def test_gymnasium_registration_and_checker():
    import gymnasium
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make(crowdnav_mz.ROBOT_ENV_ID, scenario="simple", humans="orca")
    obs, info = env.reset(seed=0)
    assert obs.shape == (9 + 5 * 5,) and info["event"] == "running"
    obs, reward, term, trunc, info = env.step(0)
    assert isinstance(reward, float)
    check_env(crowdnav_mz.make_robot_env("simple", humans="orca"), skip_render_check=True)


def test_render_human_mode_opens_a_window(monkeypatch):
    pytest.importorskip("pygame")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    env = crowdnav_mz.make_robot_env("simple", humans="linear", render_mode="human")
    env.reset(seed=0)
    assert env.step(0)[0].shape == (34,)
    assert env.env._window is not None
    env.close()
    assert env.env._window is None
