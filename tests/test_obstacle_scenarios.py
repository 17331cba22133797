"""The corridor and doorway scenarios: spawning clear of walls, crowds that keep out of them, and
the world's wall distances against a reference."""

import numpy as np
import pytest

import crowdnav_mz
from crowdnav_mz.scenario import load_scenario, spawn_humans


def _wall_gaps(points, radius, walls, closed):
    """Distance from each centre to the nearest wall minus the radius; -1 inside a polygon."""
    from crowdnav_mz._kernels import clear_of_obstacles

    gaps = []
    for (x, y), r in zip(points, radius):
        a, b = walls[:, :2], walls[:, 2:]
        e = b - a
        t = np.clip(((np.array([x, y]) - a) * e).sum(1) / (e * e).sum(1), 0, 1)
        d = np.hypot(*(np.array([x, y]) - a - t[:, None] * e).T).min()
        gaps.append(d - r if clear_of_obstacles(x, y, 0.0, walls, closed) else -1.0)
    return np.array(gaps)


@pytest.mark.parametrize("name", ["corridor", "doorway"])
def test_spawns_and_goals_are_clear_of_the_walls(name):
    s = load_scenario(name)
    walls, closed = s.wall_segments(), s.wall_closed()
    r = s.human_radii()
    for seed in range(200):
        starts, goals = spawn_humans(s, np.random.default_rng(seed))
        for pts in (starts, goals):
            assert (_wall_gaps(pts, r, walls, closed) >= s.crowd.spawn_clearance_m - 1e-9).all()
        if name == "corridor":                       # inside the corridor, one half to the other
            assert (np.abs(starts[:, 1]) <= 1.1).all() and (np.abs(goals[:, 1]) <= 1.1).all()
            assert (np.sign(starts[:, 0]) != np.sign(goals[:, 0])).all()


def test_polygon_interiors_are_rejected():
    from crowdnav_mz._kernels import clear_of_obstacles

    s = load_scenario("doorway")
    w, c = s.wall_segments(), s.wall_closed()
    assert w.shape == (8, 4) and c.tolist() == [1] * 4 + [2] * 4      # obstacles[i] -> i + 1
    assert load_scenario("corridor").wall_closed().tolist() == [0, 0]  # walls bound no polygon
    assert not clear_of_obstacles(-3.0, 0.0, 0.0, w, c)        # inside the left box
    assert clear_of_obstacles(0.0, 0.0, 0.5, w, c)             # in the door, 0.7 from both boxes
    assert not clear_of_obstacles(0.0, 0.0, 0.8, w, c)
    assert clear_of_obstacles(-3.0, 1.0, 0.3, w, c)


@pytest.mark.parametrize("name,crowd", [("corridor", "orca"), ("corridor", "social_force"),
                                        ("corridor", "linear"), ("corridor", "learned"),
                                        ("doorway", "orca"), ("doorway", "social_force"),
                                        ("doorway", "learned")])
def test_crowds_keep_humans_out_of_the_walls(name, crowd):
    env = crowdnav_mz.make_robot_env(name, humans=crowd)
    s = env.env.scenario
    walls, closed = s.wall_segments(), s.wall_closed()
    worst = np.inf
    for seed in range(3):
        env.reset(seed=seed)
        for _ in range(120):
            _, _, term, trunc, _ = env.step(0)
            ref = _wall_gaps(env.env.world.position[1:], env.env.human_radius, walls, closed)
            gaps = env.env.world.obstacle_gaps(slice(1, None))   # the world's one wall path
            outside = ref > -1.0
            assert gaps[outside] == pytest.approx(ref[outside], abs=1e-12)
            assert (gaps[~outside] < 0).all()
            worst = min(worst, ref.min())
            if term or trunc:
                break
    assert worst > -0.02, worst                      # never inside a wall (ORCA: within rounding)
