"""Social-navigation metrics (Francis et al. 2023) on hand-built trajectories with known values."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from crowdnav_mz import metrics
from crowdnav_mz.evaluate import main as evaluate_main


def _straight(T=8, dt=0.25, speed=1.0):
    t = np.arange(T + 1)[:, None]
    pos = np.hstack([np.zeros((T + 1, 1)), speed * dt * t])
    vel = np.tile([0.0, speed], (T + 1, 1))
    vel[0] = 0.0
    return pos, vel


def test_path_length_jerk_and_personal_space_of_a_straight_walk():
    dt, T = 0.25, 8
    pos, vel = _straight(T, dt)
    hp = np.array([[[3.0, 0.0]]] * (T + 1))               # one human, standing far to the side
    hv = np.zeros_like(hp)
    d = [1.0, 0.4, 0.3, 0.5, 2.0, 2.0, 2.0, 0.44]
    m = metrics.social_metrics(pos, vel, hp, hv, np.array([0.6]), d, dt, "success", 2.0)
    assert m["path_length_m"] == pytest.approx(T * dt)
    # velocities 0, 1, 1, …: one acceleration of 1/dt, then a jerk of -1/dt² once over T-1 values
    assert m["mean_abs_jerk"] == pytest.approx((1 / dt ** 2) / (T - 1))
    assert m["personal_space_frac"] == pytest.approx(3 / 8)     # 0.4, 0.3, 0.44 < 0.45
    assert m["min_distance_to_human_m"] == 0.3
    assert m["time_to_goal_s"] == 2.0
    assert m["min_ttc_s"] == math.inf                           # moving parallel, never meets
    failed = metrics.social_metrics(pos, vel, hp, hv, np.array([0.6]), d, dt, "timeout", 30.0)
    assert math.isnan(failed["time_to_goal_s"])


def test_jerk_is_zero_at_constant_acceleration():
    dt, T = 0.25, 10
    t = np.arange(T + 1) * dt
    pos = np.stack([0.5 * 2.0 * t ** 2, np.zeros_like(t)], axis=1)   # a = 2 m/s² from rest
    vel = np.stack([2.0 * t, np.zeros_like(t)], axis=1)
    m = metrics.social_metrics(pos, vel, np.zeros((T + 1, 0, 2)), np.zeros((T + 1, 0, 2)),
                               np.zeros(0), [1.0] * T, dt, "success", T * dt)
    # finite-difference velocities (t_k - dt/2)·2 grow linearly after the rest state, so the
    # jerk is zero except at the first difference, where the rest state enters: a jump of
    # a·dt/2 / dt in acceleration.
    acc = np.diff(np.vstack([[0, 0], np.diff(pos, axis=0) / dt]), axis=0) / dt
    want = np.hypot(*(np.diff(acc, axis=0) / dt).T).mean()
    assert m["mean_abs_jerk"] == pytest.approx(want)
    assert np.allclose(np.diff(acc, axis=0)[1:], 0.0, atol=1e-9)
    assert m["min_ttc_s"] == math.inf


def test_time_to_collision_closed_forms():
    ttc = metrics.time_to_collision
    # head on: gap 5 - 0.6 = 4.4 m closing at 2 m/s
    assert ttc(np.array([5.0, 0.0]), np.array([-2.0, 0.0]), 0.6) == pytest.approx(2.2)
    assert ttc(np.array([5.0, 0.0]), np.array([2.0, 0.0]), 0.6) == math.inf      # leaving
    assert ttc(np.array([0.5, 0.0]), np.array([1.0, 0.0]), 0.6) == 0.0           # overlapping
    assert ttc(np.array([5.0, 0.0]), np.array([0.0, 0.0]), 0.6) == math.inf      # both still
    # passing 1 m to the side of a 0.6 m sum of radii: never touching
    assert ttc(np.array([5.0, 1.0]), np.array([-1.0, 0.0]), 0.6) == math.inf
    # grazing at 0.5 m offset: |(5 - t, 0.5)| = 0.6 → t = 5 - sqrt(0.11)
    assert ttc(np.array([5.0, 0.5]), np.array([-1.0, 0.0]), 0.6) == pytest.approx(5 - math.sqrt(0.11))


def test_social_metrics_min_ttc_uses_the_states_after_each_step():
    dt = 0.25
    pos = np.array([[0.0, 0.0], [0.25, 0.0], [0.5, 0.0]])
    vel = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    hp = np.array([[[4.0, 0.0]], [[3.75, 0.0]], [[3.5, 0.0]]])
    hv = np.array([[[0.0, 0.0]], [[-1.0, 0.0]], [[-1.0, 0.0]]])
    m = metrics.social_metrics(pos, vel, hp, hv, np.array([0.6]), [3.0, 2.8], dt, "timeout", 0.5)
    assert m["min_ttc_s"] == pytest.approx((3.0 - 0.6) / 2.0)   # after step 2: gap 2.4, closing 2


def test_summarize_aggregates_the_social_metrics():
    def rec(event, path, dmin, ttc):
        return metrics.EpisodeRecord(0, event, 10.0, [0.0], [dmin], social={
            "path_length_m": path, "time_to_goal_s": 10.0 if event == "success" else math.nan,
            "min_distance_to_human_m": dmin, "personal_space_frac": 0.5, "mean_abs_jerk": 2.0,
            "min_ttc_s": ttc})

    s = metrics.summarize([rec("success", 8.0, 0.2, math.inf), rec("collision", 3.0, -0.1, 0.0),
                           rec("success", 10.0, 0.4, 2.0)], 0.9)["social"]
    assert s["path_length_m"] == 9.0                            # successful episodes only
    assert s["min_distance_to_human_m"] == pytest.approx(0.5 / 3)
    assert s["median_min_ttc_s"] == 2.0
    assert s["ttc_below_1s_frac"] == pytest.approx(1 / 3)
    with pytest.raises(ValueError, match="2 values for 1 steps"):
        metrics.social_metrics(np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((2, 0, 2)),
                               np.zeros((2, 0, 2)), np.zeros(0), [1.0, 1.0], 0.25, "success", 1.0)


def test_evaluate_writes_social_metrics_per_episode(tmp_path, capsys):
    out = tmp_path / "eval.json"
    evaluate_main(["--robot", "orca", "--scenario", "simple", "--episodes", "2", "--no-progress",
                   "--json", str(out), "--per-episode"])
    text = capsys.readouterr().out
    assert "personal space" in text and "time to collision" in text
    data = json.loads(out.read_text())
    assert set(metrics.SOCIAL_KEYS) <= set(data["episodes"][0]["social"])
    ep = data["episodes"][0]
    assert ep["social"]["min_distance_to_human_m"] == pytest.approx(min(ep["min_distances_m"]))
    assert data["summary"]["social"]["episodes"] == 2
