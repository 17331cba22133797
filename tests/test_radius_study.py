"""The radius study: each reading on hand-built observations, the grid's filters, and the
command end to end on a short run with kept checkpoints."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from conftest import FEW_HUMANS

from crowdnav_mz import radius_study as rs
from crowdnav_mz.agents import hyperbolic as hyp
from crowdnav_mz.agents.d3qn import D3QNLearner
from crowdnav_mz.agents.networks import (ModelConfig, NEAR_M, embedding_readings,
                                         radius_and_attention)
from crowdnav_mz.analyze import main


def _obs(humans):
    """A robot row (goal 4 m ahead, radius 0.3 m) and one row per ``(px, py)`` human of radius
    0.3 m, standing still."""
    robot = np.array([4.0, 0.0, 0.0, 0.0, 0.3, 4.0, 1.0, 0.0, 0.0], np.float32)
    rows = [np.array([px, py, 0.0, 0.0, 0.6], np.float32) for px, py in humans]
    return np.concatenate([robot, *rows]).astype(np.float32)


def test_each_reading_on_a_hand_built_scene():
    torch.manual_seed(0)
    learner = D3QNLearner(ModelConfig(), time_step_s=0.25)
    q = learner.q
    # humans 1.0, 2.5 and 4.0 m away (centre to centre); the second is beside the robot
    scenes = np.stack([_obs([(2.5, 0.0), (0.0, 1.0), (-4.0, 0.0)]),
                       _obs([(3.0, 0.0), (0.0, -1.9), (1.0, 1.0)])])
    read = embedding_readings(q, scenes, learner.curiosity)
    assert read["nearest_gap_m"] == pytest.approx([1.0 - 0.6, math.sqrt(2) - 0.6], abs=1e-6)
    assert read["humans_near"].tolist() == [1.0, 2.0]
    for k, obs in enumerate(scenes):
        radius, att = radius_and_attention(q, obs)
        assert read["radius:head"][k] == pytest.approx(radius, rel=1e-5)
        assert read["attention:others"][k] == pytest.approx(1 - att[0], abs=1e-6)
        humans = att[1:]
        nearest = [1, 2][k]                     # index of the smallest gap in each scene
        assert read["attention:nearest"][k] == pytest.approx(humans[nearest], abs=1e-6)
        assert read["attention:max"][k] == pytest.approx(humans.max(), abs=1e-6)
        with torch.no_grad():
            s = q.encoder.embed(torch.as_tensor(obs[None]))
            a2 = q.encoder.last_attention_layer2[0]
        assert read["attention:others-layer2"][k] == pytest.approx(1 - float(a2[0]), abs=1e-6)
        # the state embedding's radius in closed form; the input point is the same point clamped
        norm = float(torch.linalg.vector_norm(s))
        assert read["radius:state"][k] == pytest.approx(2 * norm, rel=1e-5)
        clamp = float(hyp.dist(torch.zeros(1, 2), torch.tensor([[1 - hyp.BALL_EPS[torch.float32],
                                                                  0.0]]), 1.0)[0])
        assert read["radius:input"][k] == pytest.approx(min(2 * norm, clamp), rel=1e-3)
        assert np.isfinite(read["radius:curiosity"][k]) and read["radius:curiosity"][k] >= 0
    assert NEAR_M == 2.0


def test_euclidean_heads_read_norms_and_curiosity_needs_trained_weights():
    torch.manual_seed(1)
    obs = _obs([(1.5, 0.5)])[None]
    for mc in (ModelConfig(agent="sgd3qn", embedding_dim=None, curiosity="icm"),
               ModelConfig(agent="sgd3qn", embedding_dim=8, curiosity="none")):
        learner = D3QNLearner(mc, time_step_s=0.25)
        read = embedding_readings(learner.q, obs, learner.curiosity)
        with torch.no_grad():
            s = learner.q.encoder.embed(torch.as_tensor(obs))
            z = learner.q.head.embed(s)
        assert read["radius:state"][0] == pytest.approx(float(s.norm()), rel=1e-5)
        assert read["radius:head"][0] == pytest.approx(float(z.norm()), rel=1e-5)
        assert np.isfinite(read["radius:curiosity"][0]) == (mc.curiosity == "icm")
    # a shipped robot's file has no curiosity weights: its module is untrained and not read
    learner = D3QNLearner(ModelConfig(), time_step_s=0.25)
    learner.load_networks({**learner.networks_state(), "curiosity": None})
    assert not learner.curiosity_loaded
    with pytest.raises(ValueError, match=r"must be \(B, D\)"):
        embedding_readings(learner.q, obs[0])


def test_cells_filter_states_and_skip_missing_readings():
    rng = np.random.default_rng(0)
    n = 400
    near = rng.integers(0, 3, n).astype(float)
    data = {"seed": np.repeat(np.arange(20.0), n // 20), "humans_near": near,
            "attention:others": rng.random(n), "radius:head": rng.random(n),
            "radius:curiosity": np.full(n, np.nan)}
    data["radius:head"] -= 0.5 * data["attention:others"] * (near >= 1)
    everything = rs.cell(data, "head", "attention:others", "all", n_boot=50)
    only_near = rs.cell(data, "head", "attention:others", "near", n_boot=50)
    assert everything["n"] == n and only_near["n"] == int((near >= 1).sum())
    assert only_near["pearson"] < everything["pearson"] < 0
    assert rs.cell(data, "curiosity", "attention:others") is None
    with pytest.raises(ValueError, match="states must be one of all, near"):
        rs.cell(data, "head", "attention:others", "far")


def test_radius_study_command_on_robots_and_along_a_run(tmp_path, scenario_file, capsys):
    from crowdnav_mz.train import Options, train

    sc = scenario_file(FEW_HUMANS, "two_circle")
    run = tmp_path / "run"
    train(Options(scenario=str(sc), out=str(run), episodes=4, validate_every=2, val_episodes=1,
                  checkpoint_every=2, batches_per_episode=2, batch_size=16, buffer_size=2000,
                  target_update_episodes=2, progress=False, threads=1, compile=False,
                  keep_checkpoints=True))
    with pytest.raises(SystemExit):
        main(["radius-study", "--along", str(tmp_path)])
    assert "has no kept checkpoints" in capsys.readouterr().err
    md, js, fig = tmp_path / "study.md", tmp_path / "study.json", tmp_path / "along.png"
    assert main(["radius-study", str(run), "--along", str(run), "--scenario", str(sc),
                 "--episodes", "3", "--along-episodes", "2", "--n-boot", "20", "--controls",
                 "--markdown", str(md), "--json", str(js), "--figure", str(fig)]) == 0
    data = json.loads(js.read_text())
    assert list(data["robots"]) == ["run", "run, untrained"]
    cells, fresh = data["robots"].values()
    assert {c["radius"] for c in cells} == set(rs.RADII)      # a run's best.pt keeps curiosity
    # the control reads the same states with an untrained network of the model
    assert [c["n"] for c in fresh] == [c["n"] for c in cells]
    assert [c["pearson"] for c in fresh] != [c["pearson"] for c in cells]
    assert {c["against"] for c in cells} <= set(rs.AGAINST)
    assert sorted({r["episode"] for r in data["along"]}) == [2, 4]
    assert "| head | attention:others | all |" in md.read_text()
    from PIL import Image

    assert Image.open(fig).size == (800, 480)
    # the one-pair command reads any definition
    out = tmp_path / "one.json"
    assert main(["radius", "--checkpoint", str(run / "best.pt"), "--scenario", str(sc),
                 "--episodes", "2", "--radius", "state", "--against", "humans_near",
                 "--json", str(out)]) == 0
    assert "radius of state against humans_near" in capsys.readouterr().out
    one = json.loads(out.read_text())
    assert one["radius"] == "state" and len(one["samples"]["radius"]) == one["n"]
