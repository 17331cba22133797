"""The anatomy of a collision (crowdnav_mz.metrics.collision_geometry) on hand-built last steps,
and on the environment's own collisions replayed by episode_trajectory."""

from __future__ import annotations

import numpy as np
import pytest

from crowdnav_mz.metrics import STOPPED_SPEED_MPS, collision_geometry

DT = 0.25


def step(robot0, robot1, *humans):
    """Positions (2, 1 + n, 2): the robot's and each human's (start, end) of one step."""
    starts = [robot0] + [h[0] for h in humans]
    ends = [robot1] + [h[1] for h in humans]
    return np.array([starts, ends], dtype=float)


def test_a_human_walking_into_the_robot_from_behind():
    # Robot going up at 0.4 m/s, human 0.7 m behind it coming up at 1.6 m/s.
    pos = step((0, 0), (0, 0.1), ((0, -0.7), (0, -0.3)))
    g = collision_geometry(pos, np.array([0.3, 0.3]), DT)
    assert g["human"] == 0 and g["where"] == "behind"
    assert g["bearing_deg"] == pytest.approx(180.0)
    assert g["robot_speed_mps"] == pytest.approx(0.4) and g["human_speed_mps"] == pytest.approx(1.6)
    # The gap closed at 1.2 m/s, all of it the human's doing (the robot moved away).
    assert g["closing_speed_mps"] == pytest.approx(1.2)
    assert g["human_share"] == pytest.approx(1.0)
    assert g["surface_gap_m"] == pytest.approx(0.4 - 0.6)


def test_the_robot_driving_into_a_standing_human_ahead():
    pos = step((0, 0), (0.25, 0), ((0.8, 0.0), (0.8, 0.0)))
    g = collision_geometry(pos, np.array([0.3, 0.3]), DT)
    assert g["where"] == "ahead" and g["bearing_deg"] == pytest.approx(0.0)
    assert g["human_share"] == pytest.approx(0.0)
    assert g["closing_speed_mps"] == pytest.approx(1.0)


def test_beside_and_shared_closing():
    # Robot going +x at 1 m/s; human 0.55 m to its left (+y) coming down at 1 m/s.
    pos = step((0, 0), (0.25, 0), ((0, 0.55), (0, 0.30)))
    g = collision_geometry(pos, np.array([0.3, 0.2]), DT)
    assert g["where"] == "beside" and g["bearing_deg"] == pytest.approx(90.0)
    assert g["human_share"] == pytest.approx(1.0)     # the robot's motion is across u, not along it
    pos = step((0, 0), (0.25, 0), ((1.0, 0), (0.75, 0)))   # head-on, both at 1 m/s
    assert collision_geometry(pos, np.array([0.3, 0.3]), DT)["human_share"] == pytest.approx(0.5)


def test_a_standing_robot_has_no_bearing():
    slow = STOPPED_SPEED_MPS * DT / 2
    pos = step((0, 0), (slow, 0), ((0, -0.7), (0, -0.45)))
    g = collision_geometry(pos, np.array([0.3, 0.3]), DT)
    assert g["where"] == "standing" and g["bearing_deg"] is None


def test_the_human_is_the_closest_during_the_step_by_surface_and_motion():
    # Human 0 ends the step nearer the robot's start but is small; human 1 is large and, passing
    # through the robot's path mid-step, comes closest during the step.
    pos = step((0, 0), (0, 0.25),
               ((1.0, 0.0), (0.9, 0.0)),                 # radius 0.1, never nearer than about 0.5 m
               ((-0.6, 0.4), (0.6, 0.4)))                # crosses y = 0.4 at the step's middle
    g = collision_geometry(pos, np.array([0.3, 0.1, 0.3]), DT)
    assert g["human"] == 1
    # Relative motion: (−0.6, 0.4) + (1.2, −0.25)·s over the step, closest at s ≈ 0.55.
    d = np.array([-0.6, 0.4]); v = np.array([1.2, -0.25])
    s = -(d @ v) / (v @ v)
    assert g["surface_gap_m"] == pytest.approx(np.hypot(*(d + v * s)) - 0.6)


@pytest.mark.parametrize("positions, radii, dt, match", [
    (np.zeros((1, 2, 2)), np.ones(2), DT, "steps"),
    (np.zeros((2, 1, 2)), np.ones(1), DT, "at least one human"),
    (np.zeros((2, 2, 3)), np.ones(2), DT, "shape"),
    (np.zeros((2, 2, 2)), np.ones(3), DT, "radii"),
    (np.zeros((2, 2, 2)), np.ones(2), 0.0, "time_step_s"),
])
def test_bad_input_is_named(positions, radii, dt, match):
    with pytest.raises(ValueError, match=match):
        collision_geometry(positions, radii, dt)


@pytest.mark.parametrize("robot_name, expected", [("still", {"standing"}),
                                                  ("linear", {"ahead", "beside", "behind"})])
def test_the_environments_collisions_replayed(robot_name, expected):
    """Every collision of a robot that stands (or drives straight) is described as such, and its
    last step's closest approach is inside the radii: the environment's rule, recomputed."""
    from crowdnav_mz.evaluation import episode_trajectory, make_robot

    robot = make_robot(robot_name)
    seen = 0
    for seed in range(4):
        ep = episode_trajectory(robot, "complex_square", seed=seed)
        if ep["event"] != "collision":
            continue
        seen += 1
        g = collision_geometry(ep["positions"], ep["radii"], ep["time_step_s"])
        assert g["surface_gap_m"] < 0
        assert g["where"] in expected
        if robot_name == "still":
            assert g["human_share"] == pytest.approx(1.0) and g["robot_speed_mps"] == 0.0
        else:
            assert g["robot_speed_mps"] == pytest.approx(1.0)
    assert seen >= 2


def test_the_benchmark_describes_every_human_collision_of_a_trained_robot():
    """benchmarks/collision_geometry.py: the evaluation's collisions (played in a batched world)
    replay one by one to the same end, and each is described."""
    import importlib.util
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "collision_geometry.py"
    spec = importlib.util.spec_from_file_location("collision_geometry_benchmark", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    out = module.describe("hyp2nav-e2-complex", "complex_square", None, episodes=5, first_seed=0,
                          split="test", workers=1, margin=(2.0, 0.2))
    # (On this machine one of the five collides; another CPU may play them otherwise.)
    assert out["human_collisions"] == len(out["collisions"])
    assert out["plan_discomfort"] == [2.0, 0.2]
    assert sum(out["where"].values()) == out["human_collisions"]
    for row in out["collisions"]:
        assert row["surface_gap_m"] < 0 and 0 <= row["seed"] < 5
    with pytest.raises(ValueError, match="trained robot"):
        module.describe("linear", "complex_square", None, 1, 0, "test", 1, margin=(2.0, None))
