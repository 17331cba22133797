"""The robot's wall nodes: what the environment writes, how the look-ahead moves and scores them,
and how the graph encoder reads them."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from crowdnav_mz.agents import networks
from crowdnav_mz.agents.d3qn import D3QNLearner, D3QNRobot, TrainConfig
from crowdnav_mz.agents.networks import GraphEncoder, ModelConfig, QNetwork, StatePredictor
from crowdnav_mz.agents.planning import Lookahead, segment_distance
from crowdnav_mz.env import ROBOT, CrowdNavParallelEnv
from crowdnav_mz.scenario import ScenarioError, load_scenario
from crowdnav_mz.spaces import (HUMAN_DIM, ROBOT_DIM, W_AHEAD, W_BACK, W_DX, W_DY, W_MASK, W_PX,
                                W_PY, WALL_DIM, robot_obs_dim, robot_obs_n_humans)


def _scene(obstacles, *, nodes=4, range_m=8.0, start=(0.0, -4.0), goal=(0.0, 4.0), humans=0,
           heading=math.pi / 2):
    """An env of ``simple`` with the given obstacles (and ``humans`` circle crossers)."""
    groups = [{"count": humans, "spawn": "circle", "circle_radius_m": 4.0}] if humans else []
    return CrowdNavParallelEnv("simple", obstacles=[{"vertices": o} for o in obstacles],
                               humans=groups, **{"robot.wall_nodes": nodes,
                                                 "robot.wall_range_m": range_m,
                                                 "robot.start": list(start), "robot.goal": list(goal),
                                                 "robot.heading_rad": heading})


def _nodes(env, obs):
    return obs[ROBOT][robot_obs_dim(env.n_humans):].reshape(env.wall_nodes, WALL_DIM)


def test_open_floor_observations_keep_their_layout_and_obstacle_scenarios_add_nodes():
    for name in ("simple", "complex", "complex_square", "generalization"):
        env = CrowdNavParallelEnv(name)
        assert env.wall_nodes == 0
        assert env.observation_space(ROBOT).shape == (ROBOT_DIM + HUMAN_DIM * env.n_humans,)
    for name in ("corridor", "doorway"):
        env = CrowdNavParallelEnv(name)
        assert env.wall_nodes == 6
        assert env.observation_space(ROBOT).shape == (robot_obs_dim(env.n_humans, 6),)
        obs, _ = env.reset(seed=0)
        assert obs[ROBOT].shape == env.observation_space(ROBOT).shape
    assert CrowdNavParallelEnv("corridor", robot__wall_nodes=0).observation_space(ROBOT).shape == (
        robot_obs_dim(6),)


def test_a_wall_ahead_gives_the_expected_node():
    """A wall along y = 2 from x = -3 to 3, the robot at (0, -4) facing its goal at (0, 4): the
    node is 6 m straight ahead, the wall runs across the frame with the robot on its left, 3 m
    either side."""
    env = _scene([[[-3.0, 2.0], [3.0, 2.0]]])
    obs, _ = env.reset(seed=0)
    node = _nodes(env, obs)
    np.testing.assert_allclose(node[0], [6.0, 0.0, 0.0, 1.0, 3.0, 3.0, 1.0], atol=1e-6)
    assert not node[1:].any()                   # padding nodes are zeros, mask 0


def test_a_wall_at_an_angle_gives_the_expected_node():
    """The robot off the wall's middle and turned away from the goal direction: the node's
    point and direction are the world geometry turned into the goal-aligned frame."""
    env = _scene([[[-3.0, 2.0], [3.0, 2.0]]])
    env.reset(seed=0)
    obs = env.set_state(robot_position=[2.0, -1.0], robot_heading=0.3)
    node = _nodes(env, obs)[0]
    angle = math.atan2(4.0 - -1.0, 0.0 - 2.0)                  # the frame's x axis: to the goal
    c, s = math.cos(angle), math.sin(angle)
    rel = np.array([0.0, 3.0])                                 # closest point (2, 2) minus (2, -1)
    direction = np.array([-1.0, 0.0])                          # the robot (below) on its left
    np.testing.assert_allclose(node[[W_PX, W_PY]], [rel[0] * c + rel[1] * s, -rel[0] * s + rel[1] * c],
                               atol=1e-5)
    np.testing.assert_allclose(node[[W_DX, W_DY]], [direction[0] * c + direction[1] * s,
                                                    -direction[0] * s + direction[1] * c], atol=1e-6)
    np.testing.assert_allclose(node[[W_BACK, W_AHEAD, W_MASK]], [1.0, 5.0, 1.0], atol=1e-6)


def test_rotating_the_scene_leaves_the_wall_nodes_unchanged():
    """The nodes are in the robot's frame: turning the walls, the robot's start, goal and heading
    about the origin by any angle gives the same nodes."""
    walls = [[[-3.0, 2.0], [3.0, 2.0]], [[1.5, -1.0], [2.5, -1.0], [2.5, 0.0], [1.5, 0.0]]]
    base = _nodes(*(lambda e: (e, e.reset(seed=0)[0]))(_scene(walls)))

    def turn(p, a):
        return [p[0] * math.cos(a) - p[1] * math.sin(a), p[0] * math.sin(a) + p[1] * math.cos(a)]

    for a in (0.7, 2.0, -2.9):
        env = _scene([[turn(p, a) for p in o] for o in walls], start=turn((0.0, -4.0), a),
                     goal=turn((0.0, 4.0), a), heading=math.pi / 2 + a)
        obs, _ = env.reset(seed=0)
        np.testing.assert_allclose(_nodes(env, obs), base, atol=1e-5)


def test_nodes_beyond_range_are_masked_and_nodes_come_nearest_first():
    walls = [[[-3.0, 2.0], [3.0, 2.0]], [[-3.0, -2.0], [-2.0, -2.0]], [[3.0, -6.0], [3.0, -3.0]]]
    env = _scene(walls, range_m=4.5)
    obs, _ = env.reset(seed=0)
    node = _nodes(env, obs)
    # distances from (0, -4): (-2, -2) at 2.83 m, (3, -4) at 3 m; the wall at y = 2 is 6 m away
    dist = np.hypot(node[:, W_PX], node[:, W_PY])
    np.testing.assert_allclose(dist[:2], [math.hypot(2, 2), 3.0], atol=1e-5)
    np.testing.assert_array_equal(node[:, W_MASK], [1, 1, 0, 0])
    assert not node[2:].any()


def test_a_polygon_shows_only_the_edges_facing_the_robot():
    """A square in front of the robot: only its near edge; seen across a corner, its two near
    edges, both at the corner."""
    square = [[-0.5, 1.0], [0.5, 1.0], [0.5, 2.0], [-0.5, 2.0]]
    for verts in (square, square[::-1]):                      # either orientation
        env = _scene([verts])
        obs, _ = env.reset(seed=0)
        node = _nodes(env, obs)
        assert node[:, W_MASK].tolist() == [1, 0, 0, 0]
        np.testing.assert_allclose(node[0, [W_PX, W_PY]], [5.0, 0.0], atol=1e-6)
        obs = env.set_state(robot_position=[-2.0, -1.0])
        node = _nodes(env, obs)
        assert node[:, W_MASK].tolist() == [1, 1, 0, 0]
        np.testing.assert_allclose(node[0, [W_PX, W_PY]], node[1, [W_PX, W_PY]], atol=1e-6)


def test_wall_node_options_are_checked():
    with pytest.raises(ScenarioError, match="robot.wall_nodes"):
        load_scenario("corridor", **{"robot.wall_nodes": -1})
    with pytest.raises(ScenarioError, match="robot.wall_range_m"):
        load_scenario("corridor", **{"robot.wall_range_m": 0.0})
    with pytest.raises(ValueError, match="wall_nodes"):
        ModelConfig(wall_nodes=-2)
    assert robot_obs_n_humans(robot_obs_dim(6, 4), 4) == 6
    with pytest.raises(ValueError, match=r"9 \+ 5n \+ 7·4"):
        robot_obs_n_humans(robot_obs_dim(6, 4) - 1, 4)


# ------------------------------------------------------------------------------- look-ahead
def _step_both(env, action):
    """The env's step with ``action`` for the robot and standing humans, and the look-ahead's
    next observation and reward from the same observation and the humans' true next states."""
    obs = env._observe()[ROBOT]
    la = Lookahead(env.dt, env.scenario.reward, env.wall_nodes)
    acts = {ROBOT: action, **{h: np.zeros(2, np.float32) for h in env.human_agents}}
    nxt, rewards, terminated, _, infos = env.step(acts)
    x = torch.as_tensor(obs[None])
    a = torch.tensor([action])
    x_next = torch.as_tensor(nxt[ROBOT][None])
    humans_next = la.previous_frame_humans(x, a, x_next)
    est = la.next_observation(x, a, humans_next)
    r, done = la.estimate_reward(x, a, humans_next)
    return nxt[ROBOT], rewards[ROBOT], terminated[ROBOT], infos[ROBOT], est[0].numpy(), float(r), bool(done)


def test_the_look_ahead_moves_wall_nodes_as_the_environment_does():
    """Over several steps along and around walls (a segment the robot passes the end of, a
    polygon), the look-ahead's next wall nodes equal the environment's while the set of nearest
    edges does not change."""
    walls = [[[-0.5, -2.0], [-0.5, 1.5]], [[1.0, 0.5], [2.0, 0.5], [2.0, 1.5], [1.0, 1.5]]]
    env = _scene(walls, nodes=6, range_m=10.0, humans=2)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    compared = 0
    for _ in range(20):
        action = int(rng.integers(1, 81))
        before = _nodes(env, {ROBOT: env._observe()[ROBOT]})
        nxt, _, done, _, est, _, _ = _step_both(env, action)
        if done:
            break
        after = _nodes(env, {ROBOT: nxt})
        n0 = robot_obs_dim(env.n_humans)
        same_set = np.array_equal(before[:, W_MASK], after[:, W_MASK])
        if same_set:
            got = est[n0:].reshape(env.wall_nodes, WALL_DIM)
            order = [int(np.argmin(np.abs(got - row).sum(1))) for row in after]
            np.testing.assert_allclose(got[order], after, atol=1e-4)
            compared += 1
    assert compared >= 5


def test_the_planned_reward_of_driving_into_a_wall_is_the_environments_collision_reward():
    """The robot 0.2 m (surface to wall) below a wall, its goal beyond it: full speed ahead collides (−0.25 plus
    the step's progress, terminal) in the environment and in the look-ahead; turning back does
    not, and both give the same reward."""
    # 1 + 5·8 + 4: no turn (rotation 8 is 0 rad) at full speed; 1 + 5·0 + 4: turn by −π, full
    # speed (straight back); 0: stop
    for a, collides in ((1 + 5 * 8 + 4, True), (1 + 5 * 0 + 4, False), (0, False)):
        env = _scene([[[-3.0, 0.0], [3.0, 0.0]]], start=(0.0, -0.5), goal=(0.0, 3.0))
        env.reset(seed=0)
        _, reward, terminated, info, _, est_reward, est_done = _step_both(env, a)
        assert terminated == collides == est_done
        assert (info["collided_with"] == "obstacle") == collides
        assert est_reward == pytest.approx(reward, abs=1e-5)
        if collides:
            assert reward == pytest.approx(-0.25 + 0.2 * 0.25, abs=1e-6)


def test_segment_distance():
    z = torch.zeros(2)
    cases = [((0, 0), (1, 0), (0, 1), (1, 1), 1.0), ((0, 0), (2, 2), (0, 2), (2, 0), 0.0),
             ((0, 0), (0, 0), (3, -1), (3, 1), 3.0), ((0, 0), (1, 0), (2, 0), (3, 0), 1.0)]
    for p0, p1, a, b, d in cases:
        t = [torch.tensor(v, dtype=torch.float32) + z for v in (p0, p1, a, b)]
        assert float(segment_distance(*t)) == pytest.approx(d, abs=1e-6)


# ---------------------------------------------------------------------------------- networks
def _wall_obs(b=4, n=3, w=5, valid=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(b, robot_obs_dim(n, w), generator=g)
    walls = obs[:, robot_obs_dim(n):].view(b, w, WALL_DIM)
    walls[..., W_MASK] = 0.0
    walls[:, :valid, W_MASK] = 1.0
    walls[:, valid:] = 0.0
    return obs


@pytest.mark.parametrize("fused", [True, False])
def test_an_untrained_encoder_ignores_the_order_of_wall_nodes_and_their_padding(fused, monkeypatch):
    monkeypatch.setattr(networks, "FUSED_ATTENTION", fused)
    torch.manual_seed(0)
    enc = GraphEncoder(5)
    obs = _wall_obs()
    base = enc.embed(obs)
    n0 = robot_obs_dim(3)
    shuffled = obs.clone()
    walls = shuffled[:, n0:].view(4, 5, WALL_DIM)
    walls[:] = walls[:, [4, 2, 0, 3, 1]]
    torch.testing.assert_close(enc.embed(shuffled), base, atol=1e-5, rtol=1e-5)
    padded = obs.clone()
    padded[:, n0:].view(4, 5, WALL_DIM)[:, 3:, :W_MASK] = 7.0   # garbage in masked nodes
    torch.testing.assert_close(enc.embed(padded), base, atol=1e-6, rtol=1e-6)
    moved = obs.clone()
    moved[:, n0:].view(4, 5, WALL_DIM)[:, 0, W_PX] += 1.0       # a real wall node counts
    assert not torch.allclose(enc.embed(moved), base, atol=1e-4)


def test_the_fused_and_plain_attention_agree_with_wall_nodes_and_gradients_flow(monkeypatch):
    torch.manual_seed(1)
    q = QNetwork(ModelConfig(wall_nodes=5))
    obs = _wall_obs(b=6)
    outs, grads = [], []
    for fused in (True, False):
        monkeypatch.setattr(networks, "FUSED_ATTENTION", fused)
        q.zero_grad()
        out = q(obs)
        out.sum().backward()
        outs.append(out.detach())
        grads.append(q.encoder.wall_mlp[0].weight.grad.clone())
    torch.testing.assert_close(outs[0], outs[1], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(grads[0], grads[1], atol=1e-4, rtol=1e-4)
    assert grads[0].abs().sum() > 0


def test_walls_add_the_wall_mlp_to_each_encoder_and_leave_open_floor_models_as_they_were():
    wall_mlp = (6 * 64 + 64) + (64 * 32 + 32)
    for cfg in (ModelConfig("hyp2nav", 2, "hyper"), ModelConfig("hyp2nav", 128, "hyper"),
                ModelConfig("sgd3qn", None, "icm"), ModelConfig("sgd3qn", None, "re3")):
        open_floor = D3QNLearner(cfg).parameter_counts()
        walls = D3QNLearner(ModelConfig(**{**cfg.to_dict(), "wall_nodes": 6})).parameter_counts()
        assert open_floor["encoder"] == 13_634
        assert walls["encoder"] == 13_634 + wall_mlp
        assert walls["state_predictor"] == open_floor["state_predictor"] + wall_mlp
        assert walls["curiosity"] == open_floor["curiosity"] + wall_mlp
        assert walls["head"] == open_floor["head"]


def test_the_state_predictor_predicts_the_humans_only():
    pred = StatePredictor(wall_nodes=5)
    assert pred(_wall_obs(n=3)).shape == (4, 3, HUMAN_DIM)
    assert pred(_wall_obs(n=0)).shape == (4, 0, HUMAN_DIM)


def test_a_robot_refuses_observations_with_other_wall_nodes():
    learner = D3QNLearner(ModelConfig())
    robot = D3QNRobot(learner)
    with pytest.raises(ValueError, match="0 wall nodes; the scenario's robot observation has 6"):
        robot.bind(CrowdNavParallelEnv("corridor"))
    robot.bind(CrowdNavParallelEnv("corridor", robot__wall_nodes=0))
    walls = D3QNRobot(D3QNLearner(ModelConfig(wall_nodes=6)))
    env = CrowdNavParallelEnv("doorway")
    walls.bind(env)
    obs, _ = env.reset(seed=0)
    assert 0 <= walls.act(obs[ROBOT]) < 81


@pytest.mark.parametrize("model", [("hyp2nav", 2, "hyper"), ("hyp2nav", 128, "hyper"),
                                   ("sgd3qn", None, "icm"), ("sgd3qn", None, "none")])
def test_hyp2nav_and_the_baselines_train_on_corridor_transitions_with_walls(model):
    from crowdnav_mz.agents.d3qn import ReplayBuffer
    from crowdnav_mz.wrappers import RobotEnv

    sc = load_scenario("corridor")
    torch.manual_seed(0)
    learner = D3QNLearner(ModelConfig(*model, wall_nodes=sc.robot.wall_nodes),
                          TrainConfig(batch_size=16),
                          time_step_s=sc.time_step_s, reward_weights=sc.reward)
    env = RobotEnv(sc, humans="orca")
    robot = D3QNRobot(learner)
    robot.bind(env.env)
    buf = ReplayBuffer(500, env.observation_space.shape[0])
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    for t in range(60):
        a = int(rng.integers(81))
        nxt, r, term, trunc, _ = env.step(a)
        buf.add(obs, a, r, term, nxt)
        obs = nxt if not (term or trunc) else env.reset(seed=t + 1)[0]
    for _ in range(3):
        losses = learner.update(buf.sample(rng, 16))
        assert all(math.isfinite(v) for v in losses.values())


def test_evaluation_reports_obstacle_collisions_apart_from_human_collisions():
    """The straight-line robot in the cluttered room runs into furniture: its collisions are
    split by what it hit, and the split adds up to the collision rate."""
    from crowdnav_mz.evaluation import evaluate, format_summary, format_table, robot_by_name

    out = evaluate(robot_by_name("linear"), "cluttered", episodes=6, progress=False)
    s = out["summary"]
    assert s["collision_obstacle_rate"] > 0
    assert s["collision_human_rate"] + s["collision_obstacle_rate"] == pytest.approx(s["collision_rate"])
    hits = [e.get("collided_with") for e in out["episodes"]]
    assert all((h is not None) == (e["event"] == "collision") for h, e in zip(hits, out["episodes"]))
    assert set(hits) - {None} <= {"human", "obstacle"}
    assert "with an obstacle" in format_summary(s)
    assert "of which obstacle %" in format_table([s])
    open_floor = evaluate(robot_by_name("linear"), "simple", episodes=2, progress=False)["summary"]
    assert "with an obstacle" not in format_summary(open_floor)


def test_a_render_marks_the_edges_the_robot_sees():
    from crowdnav_mz.render import frames, record_episode
    from crowdnav_mz.rendering import draw_frame

    torch.manual_seed(0)
    robot = D3QNRobot(D3QNLearner(ModelConfig(wall_nodes=6)))
    ep = record_episode(robot, "doorway", seed=0)
    first = ep["steps"][0]
    assert first["wall_points"].shape == (4, 2)          # the door's four facing edges
    np.testing.assert_allclose(np.abs(first["wall_points"]), [[0.7, 0.1]] * 4, atol=1e-5)
    assert len(first["attention"]) == 1 + 5 and len(first["wall_attention"]) == 4
    assert len(frames(ep)) == len(ep["steps"])
    base = dict(positions=[[0.0, -4.0]], radii=[0.3], robot_index=0)
    plain = draw_frame(**base)
    marked = draw_frame(**base, wall_points=[[0.7, -0.1]], wall_colors=[[0.9, 0.1, 0.1]])
    assert (plain != marked).any()
    with pytest.raises(ValueError, match="wall_colors"):
        draw_frame(**base, wall_points=[[0.7, -0.1]], wall_colors=[[0.9, 0.1]])


def test_render_writes_one_frame_as_png(tmp_path):
    from PIL import Image

    from crowdnav_mz.agents.checkpoint import save_checkpoint
    from crowdnav_mz.render import main

    torch.manual_seed(0)
    ckpt = tmp_path / "walls.pt"
    sc = load_scenario("doorway")
    save_checkpoint(ckpt, D3QNLearner(ModelConfig(wall_nodes=6), time_step_s=sc.time_step_s),
                    label="walls", scenario={}, episode=0)
    out = tmp_path / "frame.png"
    assert main(["--checkpoint", str(ckpt), "--scenario", "doorway", "--out", str(out),
                 "--frame", "0"]) == 0
    assert Image.open(out).size == (600, 600)
    with pytest.raises(SystemExit):
        main(["--checkpoint", str(ckpt), "--scenario", "doorway", "--out", str(out), "--frame", "999"])
