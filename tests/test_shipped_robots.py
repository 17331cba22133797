"""The robots that ship with the suite: size, manifest, and that they still navigate."""

import pytest

from crowdnav_mz import pretrained
from crowdnav_mz.evaluate import evaluate

# name -> (agent, E, curiosity, training scenario, parameters as trained)
EXPECTED = {
    "hyp2nav-e2-simple": ("hyp2nav", 2, "hyper", "simple", 55_492),
    "hyp2nav-e2-simple-seed1": ("hyp2nav", 2, "hyper", "simple", 55_492),
    "hyp2nav-e2-simple-seed2": ("hyp2nav", 2, "hyper", "simple", 55_492),
    "hyp2nav-e2-complex": ("hyp2nav", 2, "hyper", "complex", 55_492),
    "hyp2nav-e2-complex-seed1": ("hyp2nav", 2, "hyper", "complex", 55_492),
    "hyp2nav-e2-complex-seed2": ("hyp2nav", 2, "hyper", "complex", 55_492),
    "hyp2nav-e2-complex-full": ("hyp2nav", 2, "hyper", "complex", 55_492),
    "hyp2nav-e2-complex-d2": ("hyp2nav", 2, "hyper", "complex", 55_492),
    "hyp2nav-e2-complex-d2-seed1": ("hyp2nav", 2, "hyper", "complex", 55_492),
    "hyp2nav-e2-complex-d2-seed2": ("hyp2nav", 2, "hyper", "complex", 55_492),
    "hyp2nav-e128-simple": ("hyp2nav", 128, "hyper", "simple", 143_566),
    "hyp2nav-e128-simple-seed1": ("hyp2nav", 128, "hyper", "simple", 143_566),
    "hyp2nav-e128-simple-seed2": ("hyp2nav", 128, "hyper", "simple", 143_566),
    "hyp2nav-e128-complex": ("hyp2nav", 128, "hyper", "complex", 143_566),
    "hyp2nav-e128-complex-seed1": ("hyp2nav", 128, "hyper", "complex", 143_566),
    "hyp2nav-e128-complex-seed2": ("hyp2nav", 128, "hyper", "complex", 143_566),
    "sgd3qn-icm-complex": ("sgd3qn", None, "icm", "complex", 361_326),
    "sgd3qn-icm-complex-seed1": ("sgd3qn", None, "icm", "complex", 361_326),
    "sgd3qn-icm-complex-seed2": ("sgd3qn", None, "icm", "complex", 361_326),
    "hyp2nav-e2-doorway": ("hyp2nav", 2, "hyper", "doorway", 63_076),
    "hyp2nav-e2-cluttered": ("hyp2nav", 2, "hyper", "cluttered", 63_076),
    "hyp2nav-e2-corridor-room": ("hyp2nav", 2, "hyper", "corridor_room", 63_076),
    "hyp2nav-e128-corridor": ("hyp2nav", 128, "hyper", "corridor", 151_150),
    "hyp2nav-e2-obstacles": ("hyp2nav", 2, "hyper", "doorway+cluttered+corridor_room+corridor", 63_076),
}
WALL_NODES = {"hyp2nav-e2-doorway": 6, "hyp2nav-e2-cluttered": 6, "hyp2nav-e2-corridor-room": 6,
              "hyp2nav-e128-corridor": 6, "hyp2nav-e2-obstacles": 6}
"""The shipped robots that see walls, and their wall nodes (the others read open floors)."""
MIN_SUCCESS = {"hyp2nav-e2-doorway": 0.8, "hyp2nav-e2-cluttered": 0.8,
               "hyp2nav-e2-corridor-room": 0.8, "hyp2nav-e128-corridor": 0.6,
               "hyp2nav-e2-obstacles": 0.7, "sgd3qn-icm-complex-seed2": 0.6}
"""Success floors on the 30 test episodes below 0.9: a robot whose 1000-episode rate is near
0.9 (doorway: 96 %, cluttered: 94 %, corridor_room: 97 %) would fail 0.9 on another CPU's
rounding now and then. The corridor robot succeeds in 89.7 % of 1000 (it falls short of the
95 % aimed at); 30 episodes at that rate fall below 0.6 with probability under 0.01 %. The robot
trained on all four obstacle scenarios plays 10 episodes of each (40 in all); at its 200-episode
rates (96.5, 95.5, 96.5 and 62.5 %, 88 % pooled) 40 fall below 0.7 with probability under 0.1 %.
SG-D3QN-ICM's third training seed is the recipe's weak seed (82.3 % and 81.0 % of 1000 on complex);
30 episodes at 81 % fall below 0.6 with probability about 0.2 %."""
MIN_VALIDATION = {"hyp2nav-e2-obstacles": 0.8, "sgd3qn-icm-complex-seed2": 0.8}
"""Validation success floors below 0.9: the robot for all four obstacle scenarios, whose
validation pools them, corridor included (0.865), and SG-D3QN-ICM's third training seed, whose
best validation was 0.80."""
SHIPPED = [n for n in EXPECTED if n in pretrained.available()]


def test_the_shipped_robots_are_the_expected_ones():
    assert set(pretrained.available()) <= set(EXPECTED) | {"hyp2nav-e8-complex", "sgd3qn-icm-e2-complex",
                                                           "sgd3qn-icm-e8-complex"}
    assert "hyp2nav-e2-simple" in SHIPPED


@pytest.mark.parametrize("name", SHIPPED)
def test_a_shipped_robot_is_small_and_describes_itself(name):
    assert pretrained.path(name).stat().st_size < 1_000_000
    m = pretrained.manifest(name)
    agent, e, curiosity, scenario, params = EXPECTED[name]
    assert (m["agent"], m["embedding_dim"], m["curiosity"], m["scenario"]) == (agent, e, curiosity, scenario)
    assert m["parameters"] == params and m["crowd"] == "orca"
    assert m["episodes"] > 0 and m["wall_clock_s"] > 0 and m["commits"] and m["command"]
    assert m["validation"]["success_rate"] >= MIN_VALIDATION.get(name, 0.9)
    assert pretrained.load(name).learner.model_config.wall_nodes == WALL_NODES.get(name, 0)
    # a robot trained again with another seed is NAME-seedK, and its manifest says K
    base, _, k = name.rpartition("-seed")
    if base and k.isdigit():
        first = pretrained.manifest(base)
        assert m["seed"] == int(k) != first["seed"] and m["run_episodes"] == first["run_episodes"]
        # the same recipe (options the older run predates are absent from its manifest)
        assert all(m["recipe"][o] == v for o, v in first["recipe"].items() if v is not None)


@pytest.mark.parametrize("name", SHIPPED)
def test_a_shipped_robot_still_navigates(name):
    """30 test episodes of its own scenario (10 of each, for a robot trained on several): a broken
    loader or a changed environment shows here."""
    robot, scenarios = pretrained.load(name), pretrained.manifest(name)["scenario"].split("+")
    summaries = [evaluate(robot, sc, None, 30 if len(scenarios) == 1 else 10, progress=False)["summary"]
                 for sc in scenarios]
    wins = sum(round(s["success_rate"] * s["episodes"]) for s in summaries)
    assert wins / sum(s["episodes"] for s in summaries) >= MIN_SUCCESS.get(name, 0.9), summaries
