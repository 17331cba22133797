"""Body-force social force (Helbing, Farkas & Vicsek 2000): the three pair forces on hand-built
pairs, walls, the sub-stepped integration, and crowds that keep their bodies apart."""

import math

import numpy as np
import pytest

import crowdnav_mz
from crowdnav_mz import policies
from crowdnav_mz.human_env import evaluate_crowd
from crowdnav_mz.policies.base import CrowdSpec
from crowdnav_mz.policies.body_force import (BodySocialForce, body_force_step, match_neighbors,
                                             pair_force, wall_force)

DT = 0.25
A, B, K, KAPPA = 2000.0, 0.08, 1.2e5, 2.4e5


def rows(states, radius=0.3, v_pref=1.0, robot=None):
    """Stacked observations of humans ``states = [(pos, vel, goal), …]`` that see each other
    (nearest first), and optionally a robot ``(pos, vel)`` in a neighbour slot."""
    n = len(states)
    slots = n - 1 + (robot is not None)
    out = []
    for i, (p, v, g) in enumerate(states):
        row = [*p, *v, radius, *g, v_pref]
        others = [(q, w, 0.0) for j, (q, w, _) in enumerate(states) if j != i]
        if robot is not None:
            others.append((robot[0], robot[1], 1.0))
        others.sort(key=lambda o: math.dist(o[0], p))
        for q, w, is_robot in others:
            row += [q[0] - p[0], q[1] - p[1], *w, radius, is_robot, 1.0]
        row += [0.0] * 7 * (slots - len(others))
        out.append(row)
    return np.array(out, dtype=np.float64)


def model(**kw):
    return BodySocialForce(time_step_s=DT, **kw)


def split(f):
    return np.array(f[0:2]), np.array(f[2:4]), np.array(f[4:6])


def test_body_force_and_friction_are_zero_apart_and_grow_with_compression():
    # radii 0.3 + 0.3: contact at 0.6 m
    for d in (0.61, 0.8, 2.0):
        social, body, friction = split(pair_force(d, 0.0, 0.0, 1.0, 0.3, 0.3, A, B, K, KAPPA))
        assert np.all(body == 0.0) and np.all(friction == 0.0)
        # the social term pushes i away from j (along +x) and decays by e every B of gap
        np.testing.assert_allclose(social, [A * math.exp((0.6 - d) / B), 0.0], rtol=1e-12)
    bodies = []
    for g in (0.01, 0.02, 0.05):
        social, body, friction = split(pair_force(0.6 - g, 0.0, 0.0, 0.0, 0.3, 0.3, A, B, K,
                                                  KAPPA))
        np.testing.assert_allclose(body, [K * g, 0.0], rtol=1e-9)
        assert np.all(friction == 0.0)              # no relative tangential motion
        bodies.append(body[0])
    assert bodies[0] < bodies[1] < bodies[2]
    # a neighbour sliding past at +1 m/s along the tangent drags i along, κ g Δv
    _, _, friction = split(pair_force(0.0, -(0.6 - 0.02), 1.0, 0.0, 0.3, 0.3, A, B, K, KAPPA))
    # n = (0, −1) from j to i, t = (1, 0): (v_j − v_i)·t = 1
    np.testing.assert_allclose(friction, [KAPPA * 0.02 * 1.0, 0.0], rtol=1e-9)
    # coincident centres: no direction, no force
    assert pair_force(0.0, 0.0, 1.0, 0.0, 0.3, 0.3, A, B, K, KAPPA) == (0.0,) * 6


def test_wall_force_pushes_out_along_the_normal_and_compresses_on_contact():
    wall = np.array([-5.0, 0.0, 5.0, 0.0])
    fx, fy = wall_force(1.0, 0.5, 0.0, 0.0, 0.3, wall, A, B, K, KAPPA)
    np.testing.assert_allclose([fx, fy], [0.0, A * math.exp(-0.2 / B)], atol=1e-9)
    fx, fy = wall_force(1.0, 0.25, 0.0, 0.0, 0.3, wall, A, B, K, KAPPA)
    np.testing.assert_allclose([fx, fy], [0.0, A * math.exp(0.05 / B) + K * 0.05], rtol=1e-9)
    # sliding along the wall while in contact: friction against the motion
    fx, _ = wall_force(1.0, 0.25, 0.5, 0.0, 0.3, wall, A, B, K, KAPPA)
    assert fx == pytest.approx(-KAPPA * 0.05 * 0.5)
    # past the segment's end the nearest point is the end point
    fx, fy = wall_force(6.0, 0.0, 0.0, 0.0, 0.3, wall, A, B, K, KAPPA)
    assert fx > 0.0 and fy == 0.0


def test_rows_that_see_each_other_are_matched_and_the_robot_is_not():
    obs = rows([((0.0, 0.0), (0.1, 0.0), (5.0, 0.0)), ((1.0, 0.0), (0.0, 0.0), (-5.0, 0.0)),
                ((0.0, 2.0), (0.0, -0.5), (0.0, -5.0))], robot=((3.0, 3.0), (0.0, 0.0)))
    partner = match_neighbors(obs.astype(np.float32).astype(np.float64), 1e-3, 1e-4, 1e-6)
    # row 0 sees row 1 (1 m), then row 2 (2 m), then the robot
    assert partner[0].tolist() == [1, 2, -1]
    assert partner[1].tolist() == [0, 2, -1]
    assert partner[2].tolist() == [0, 1, -1]
    # two rows in the same state (another world stacked in the same call): ambiguous, not paired
    twice = np.vstack([obs, obs])
    assert (match_neighbors(twice, 1e-3, 1e-4, 1e-6) == -1).all()


def test_two_humans_pushed_together_separate_with_equal_and_opposite_steps():
    m = model()
    # both stand at their goals, overlapping by 10 cm
    obs = rows([((-0.25, 0.0), (0.0, 0.0), (-0.25, 0.0)), ((0.25, 0.0), (0.0, 0.0), (0.25, 0.0))])
    v = m.act(obs)
    assert v[0, 0] < 0.0 < v[1, 0]
    np.testing.assert_allclose(v[0], -v[1], atol=1e-12)      # action = reaction
    np.testing.assert_allclose(v[:, 1], 0.0, atol=1e-12)
    # walked on for a few steps the gap opens and then the goals pull them back towards contact
    pos = np.array([[-0.25, 0.0], [0.25, 0.0]])
    gaps = []
    for _ in range(8):
        obs = rows([(tuple(pos[0]), (0.0, 0.0), (-0.25, 0.0)),
                    (tuple(pos[1]), (0.0, 0.0), (0.25, 0.0))])
        pos = pos + DT * m.act(obs)
        gaps.append(pos[1, 0] - pos[0, 0] - 0.6)
    assert gaps[0] > -0.1 and min(gaps[1:]) >= 0.0, gaps


def test_a_neighbour_outside_the_call_walks_on_and_is_not_pushed():
    m = model()
    # one human at its goal; a robot 0.5 m to its right (overlapping by 0.1 m) standing still
    lone = rows([((0.0, 0.0), (0.0, 0.0), (0.0, 0.0))], robot=((0.5, 0.0), (0.0, 0.0)))
    v = m.act(lone)
    assert v[0, 0] < -0.1 and abs(v[0, 1]) < 1e-12
    # the same neighbour as a human row of the call is pushed too, so the overlap closes from
    # both sides and each of the two moves less than the lone human did
    pair = rows([((0.0, 0.0), (0.0, 0.0), (0.0, 0.0)), ((0.5, 0.0), (0.0, 0.0), (0.5, 0.0))])
    assert abs(m.act(pair)[0, 0]) < abs(v[0, 0])


def test_a_visible_robot_ahead_holds_a_walker_back_only_at_close_range():
    m = model()
    walker = ((0.0, 0.0), (1.0, 0.0), (6.0, 0.0))
    free = m.act(rows([walker]))[0]
    np.testing.assert_allclose(free, [1.0, 0.0], atol=1e-12)
    # the repulsion's range is B = 8 cm of gap: a robot with a 0.2 m gap ahead slows the walker
    # (the walker ends the step short of contact), one with a 0.6 m gap barely does
    near = m.act(rows([walker], robot=((0.8, 0.0), (0.0, 0.0))))[0]
    far = m.act(rows([walker], robot=((1.2, 0.0), (0.0, 0.0))))[0]
    assert near[0] < 0.7 and DT * near[0] < 0.8 - 0.6
    assert 0.97 < far[0] < 1.0


def test_speed_is_limited_to_v_pref_and_the_step_is_the_sub_steps_mean():
    m = model()
    # pressed hard into a neighbour and a wall at once: the push would exceed v_pref
    obs = rows([((0.0, 0.0), (0.0, 0.0), (5.0, 0.0)), ((0.3, 0.0), (0.0, 0.0), (-5.0, 0.0))],
               v_pref=0.8)
    v = m.act(obs)
    assert np.all(np.linalg.norm(v, axis=1) <= 0.8 + 1e-12)
    # free walking from rest: the velocity relaxes towards v_pref e with τ = 0.5 s. Semi-implicit
    # Euler with h = 0.01 s gives v_n = 1 − (1 − h/τ)^n after n sub-steps, and the step is their
    # mean; within 5 % of the exact relaxation's mean 1 − (τ/Δt)(1 − e^(−Δt/τ))
    free = m.act(rows([((0.0, 0.0), (0.0, 0.0), (9.0, 0.0))], v_pref=1.0))[0]
    discrete = np.mean([1.0 - (1.0 - 0.01 / 0.5) ** n for n in range(1, 26)])
    assert free[0] == pytest.approx(discrete, rel=1e-12) and free[1] == 0.0
    assert free[0] == pytest.approx(1.0 - (0.5 / DT) * (1.0 - math.exp(-DT / 0.5)), rel=0.05)


def test_more_sub_steps_converge_to_the_same_push():
    obs = rows([((-0.27, 0.0), (0.2, 0.05), (3.0, 0.0)), ((0.27, 0.0), (-0.2, 0.0), (-3.0, 0.0))])
    fine = BodySocialForce(time_step_s=DT, sub_step_s=0.001).act(obs)
    default = BodySocialForce(time_step_s=DT).act(obs)
    coarse = BodySocialForce(time_step_s=DT, sub_step_s=0.05).act(obs)
    assert np.abs(default - fine).max() < 0.02
    assert np.abs(default - fine).max() < np.abs(coarse - fine).max()


def test_stacked_worlds_act_as_each_world_alone():
    m = model()
    a = rows([((0.0, 0.0), (0.5, 0.0), (4.0, 0.0)), ((0.55, 0.1), (-0.5, 0.0), (-4.0, 0.0))])
    b = rows([((2.0, 1.0), (0.0, 0.3), (2.0, 5.0)), ((2.2, 1.6), (0.0, -0.3), (2.0, -4.0))])
    both = m.act(np.vstack([a, b]))
    np.testing.assert_array_equal(both, np.vstack([m.act(a), m.act(b)]))


def test_parameters_time_step_and_shapes_are_checked_by_name():
    with pytest.raises(ValueError, match="BodySocialForce k_kg_s2 must be >= 0"):
        BodySocialForce(k_kg_s2=-1.0)
    with pytest.raises(ValueError, match="BodySocialForce mass_kg must be > 0"):
        BodySocialForce(mass_kg=0.0)
    with pytest.raises(ValueError, match="BodySocialForce sub_step_s must be > 0"):
        BodySocialForce(sub_step_s=0.0)
    with pytest.raises(ValueError, match=r"walls\[1\] has zero length"):
        BodySocialForce(walls=[[0, 0, 1, 0], [2, 2, 2, 2]])
    with pytest.raises(ValueError, match="needs the time step"):
        BodySocialForce().act(rows([((0.0, 0.0), (0.0, 0.0), (1.0, 0.0))]))
    m = BodySocialForce()
    m.bind(CrowdSpec(time_step_s=0.2, n_humans=2, n_neighbor_slots=2, robot_visible=False))
    assert m.n_sub_steps == 20
    with pytest.raises(ValueError, match=r"shape \(m, 22\), got \(1, 15\)"):
        m.act(rows([((0.0, 0.0), (0.0, 0.0), (1.0, 0.0)), ((1.0, 0.0), (0.0, 0.0), (0.0, 0.0))])[:1])
    bad = rows([((0.0, 0.0), (0.0, 0.0), (1.0, 0.0)), ((1.0, 0.0), (0.0, 0.0), (0.0, 0.0)),
                ((2.0, 0.0), (0.0, 0.0), (0.0, 0.0))])
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite observation"):
        m.act(bad)
    assert BodySocialForce(time_step_s=0.25, sub_step_s=0.1).n_sub_steps == 3


def test_registered_and_the_kernel_is_what_act_runs():
    m = policies.make("social_force_body")
    assert isinstance(m, BodySocialForce) and m.params()["k_kg_s2"] == K
    m = model()
    obs = rows([((0.0, 0.0), (0.5, 0.0), (4.0, 0.0)), ((0.55, 0.1), (-0.5, 0.0), (-4.0, 0.0))])
    partner = match_neighbors(obs, 1e-3, 1e-4, 1e-6)
    direct = body_force_step(obs, partner, DT, 25, 80.0, 0.5, A, B, K, KAPPA, np.zeros((0, 4)))
    np.testing.assert_array_equal(m.act(obs), direct)


def test_complex_crowd_keeps_apart_and_reaches_its_goals():
    # measured on 200 test episodes from seed 20000: no overlaps, 99.4 % of goals (ORCA: 3.9 %
    # of humans overlap; the point-potential social force 83 %)
    s = evaluate_crowd("social_force_body", "complex", episodes=12, first_seed=20000,
                       keep_times=True)
    assert s["human_collision_rate"] <= 0.05 and s["overlap_steps_per_human"] < 0.2
    assert s["goal_rate"] >= 0.95
    # the time-to-goal distribution: every reaching human's time, its mean and percentiles
    times = s["times_to_goal_s"]
    assert len(times) == round(s["goal_rate"] * s["humans"])
    assert s["time_to_goal_s"] == pytest.approx(np.mean(times))
    np.testing.assert_allclose(s["time_to_goal_quantiles_s"], np.percentile(times, [10, 25, 50, 75, 90]))
    assert 4.0 < s["time_to_goal_quantiles_s"][0] < s["time_to_goal_quantiles_s"][-1] < 30.0


@pytest.mark.parametrize("scenario", ["corridor", "doorway"])
def test_no_human_ends_a_step_inside_a_wall(scenario):
    s = evaluate_crowd("social_force_body", scenario, episodes=6, first_seed=20000)
    assert s["wall_hit_rate"] == 0.0 and s["human_collision_rate"] <= 0.05
    assert s["goal_rate"] > 0.3


def test_the_env_drives_it_like_any_crowd_model():
    env = crowdnav_mz.make_robot_env("complex", humans="social_force_body")
    obs, _ = env.reset(seed=3)
    for _ in range(10):
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            break
    assert np.isfinite(obs).all()
