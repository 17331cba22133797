"""ORCA's static obstacles against RVO2's own results, the obstacle tree, and walls in the env."""

import json
from pathlib import Path

import numpy as np
import pytest

import crowdnav_mz
from crowdnav_mz.policies.orca import ORCA, agent_new_velocity
from crowdnav_mz.policies.orca_obstacles import build_obstacles, obstacle_lines_for, scratch

from conftest import WALLED

DATA = json.loads((Path(__file__).parent / "data" / "rvo2_orca_obstacles.json").read_text())


def _step(ob, agents, dt):
    """One RVO2 doStep for agents given as dicts (position, velocity, pref_velocity, radius, ...)."""
    n = len(agents)
    lines, o_idx, o_dsq, sn, ss = scratch(ob, n)
    proj = np.empty_like(lines)
    k = max(n - 1, 1)
    cand, ai, ad = np.empty((k, 5)), np.empty(k, np.int64), np.empty(k)
    out = []
    for a, A in enumerate(agents):
        (px, py), (vx, vy) = A["position"], A["velocity"]
        n_obst = obstacle_lines_for(px, py, vx, vy, A["radius"], A["max_speed"],
                                    A["time_horizon_obst"], ob.point, ob.unit_dir, ob.next, ob.prev,
                                    ob.convex, ob.node_obstacle, ob.node_left, ob.node_right,
                                    ob.root, lines, o_idx, o_dsq, sn, ss)
        c = 0
        for b, B in enumerate(agents):
            if b != a:
                cand[c] = [B["position"][0] - px, B["position"][1] - py, *B["velocity"], B["radius"]]
                c += 1
        out.append(agent_new_velocity(vx, vy, A["radius"], *A["pref_velocity"], A["max_speed"],
                                      A["neighbor_dist"], A["max_neighbors"], A["time_horizon"], dt,
                                      cand, c, lines, n_obst, proj, ai, ad))
    return np.array(out)


def test_obstacle_scenes_match_rvo2():
    """300 random RVO2 scenes (1–8 agents, 1–3 walls or convex/non-convex polygons): every new
    velocity within 1e-5 m/s of RVO2's (its float32 rounding; measured worst 6.5e-7). A few of
    the random polygons self-intersect, which RVO2 takes and the scenario refuses."""
    worst = 0.0
    for scene in DATA["scenes"]:
        ob = build_obstacles(scene["obstacles"], check_shapes=False)
        got = _step(ob, scene["agents"], scene["time_step"])
        worst = max(worst, float(np.abs(got - np.array(scene["rvo2_new_velocities"])).max()))
    assert worst < 1e-5


def test_doorway_and_corridor_episodes_match_rvo2_one_step_at_a_time():
    for ep in DATA["episodes"]:
        ob = build_obstacles(ep["obstacles"])
        p = np.array([ep["starts"]] + ep["rvo2_positions"])
        goals, dt, prm = np.array(ep["goals"]), ep["time_step"], ep["params"]
        worst = 0.0
        for t in range(len(p) - 1):
            v = np.zeros_like(p[0]) if t == 0 else (p[t] - p[t - 1]) / dt
            pref = goals - p[t]
            norm = np.hypot(*pref.T)[:, None]
            pref = np.where(norm > 1, pref / np.maximum(norm, 1e-12), pref)
            agents = [{"position": p[t, i], "velocity": v[i], "pref_velocity": pref[i],
                       "radius": prm["radius"], "max_speed": prm["max_speed"],
                       "neighbor_dist": prm["neighbor_dist"], "max_neighbors": prm["max_neighbors"],
                       "time_horizon": prm["time_horizon"],
                       "time_horizon_obst": prm["time_horizon_obst"]} for i in range(len(goals))]
            worst = max(worst, float(np.abs(p[t] + _step(ob, agents, dt) * dt - p[t + 1]).max()))
        # velocities re-derived from float32 positions: ~1e-6 m/s of input noise per step
        assert worst < 2e-4, (ep["name"], worst)


def test_tree_splits_edges_that_cross_a_supporting_line_and_orientation_is_normalised():
    # a pinwheel of four walls: whichever edge the tree splits at, its supporting line cuts
    # another wall, so RVO2 adds split vertices
    pinwheel = [[[-1.5, 1.0], [1.0, 1.0]], [[1.0, 1.5], [1.0, -1.0]], [[1.5, -1.0], [-1.0, -1.0]],
                [[-1.0, -1.5], [-1.0, 1.0]]]
    box = [[2.0, 0.0], [3.0, 0.0], [3.0, 1.0], [2.0, 1.0]]
    ob = build_obstacles(pinwheel + [box])
    assert ob.n_vertices > 12                           # split points were added
    new = np.arange(12, ob.n_vertices)
    assert ob.convex[new].all()
    for i in new:                                       # each split point lies on its edge
        a, b = ob.point[ob.prev[i]], ob.point[ob.next[i]]
        d, e = b - a, ob.point[i] - a
        assert abs(d[0] * e[1] - d[1] * e[0]) < 1e-12
    # clockwise input is turned counter-clockwise: the same vertices and velocities
    cw = build_obstacles(pinwheel + [box[::-1]])
    agent = {"position": [2.5, -1.0], "velocity": [0.0, 0.8], "pref_velocity": [0.0, 1.0],
             "radius": 0.3, "max_speed": 1.0, "neighbor_dist": 10.0, "max_neighbors": 10,
             "time_horizon": 5.0, "time_horizon_obst": 5.0}
    np.testing.assert_allclose(_step(cw, [agent], 0.25), _step(ob, [agent], 0.25))
    # walking straight at the box, the agent is slowed before it (a hard constraint)
    assert _step(ob, [agent], 0.25)[0, 1] < 0.8
    with pytest.raises(ValueError, match=r"obstacles\[0\]: needs at least two \[x, y\] vertices, got 1"):
        build_obstacles([[[0.0, 0.0]]])
    with pytest.raises(ValueError, match=r"ORCA obstacles: obstacles\[0\]: zero-length wall: vertices\[1\]"
                                         r" equals vertices\[0\] \(\[0.0, 0.0\]\)"):
        ORCA(obstacles=[[[0.0, 0.0], [0.0, 0.0]]])




def test_orca_humans_keep_out_of_scenario_walls(scenario_file):
    env = crowdnav_mz.make_robot_env(scenario_file(WALLED, "walled"), humans="orca")
    env.reset(seed=0)
    inner = env.env
    inner.set_state(human_positions=[[0.3, 2.0], [3.0, 3.0]], human_goals=[[0.3, -2.0], [3.0, -3.0]])
    closest_wall = np.inf
    closest_box = np.inf
    final = None
    for _ in range(100):
        _, _, term, trunc, _ = env.step(0)
        p = inner.world.position[1:]
        t = np.clip(p[0, 0], -2.0, 2.0)
        closest_wall = min(closest_wall, float(np.hypot(p[0, 0] - t, p[0, 1])))
        qx, qy = np.clip(p[1, 0], 2.5, 3.5), np.clip(p[1, 1], -1.0, 1.0)
        closest_box = min(closest_box, float(np.hypot(p[1, 0] - qx, p[1, 1] - qy)))
        final = p.copy()
        if term or trunc:
            break
    assert closest_wall > 0.3 - 1e-6 and closest_box > 0.3 - 1e-6   # human radius 0.3
    # they walked up to the obstacles (ORCA is local: a goal straight behind a wall is a trap)
    assert final[0, 1] < 0.5 and final[1, 1] < 1.5
    # a linear walker goes through the wall segment
    env = crowdnav_mz.make_robot_env(scenario_file(WALLED, "walled2"), humans="linear")
    env.reset(seed=0)
    env.env.set_state(human_positions=[[0.3, 2.0], [3.0, 3.0]], human_goals=[[0.3, -2.0], [3.0, -3.0]])
    for _ in range(20):
        env.step(0)
    assert env.env.world.position[1, 1] < -0.5
