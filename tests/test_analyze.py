"""The radius analysis: correlation code on synthetic data with known answers, and the command."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from crowdnav_mz.analyze import (correlations, fisher_interval, main, pearson, rankdata,
                                 spearman)


def test_rank_and_correlation_closed_forms():
    assert rankdata(np.array([3.0, 1.0, 2.0, 2.0])).tolist() == [4.0, 1.0, 2.5, 2.5]
    x = np.arange(10.0)
    assert pearson(x, -2 * x + 1) == pytest.approx(-1.0)
    assert spearman(x, np.exp(x)) == pytest.approx(1.0)         # monotone, not linear
    assert pearson(x, np.exp(x)) < 0.9
    # Spearman of 1..5 against (2,1,4,3,5): 1 - 6·Σd²/(n(n²-1)) = 1 - 6·4/120 = 0.8
    assert spearman(np.arange(1, 6.0), np.array([2, 1, 4, 3, 5.0])) == pytest.approx(0.8)
    assert math.isnan(pearson(x, np.ones(10)))
    with pytest.raises(ValueError, match="same length"):
        pearson(x, x[:5])


def test_intervals_cover_a_known_correlation():
    rng = np.random.default_rng(0)
    rho, n = -0.55, 4000
    cov = [[1, rho], [rho, 1]]
    x, y = rng.multivariate_normal([0, 0], cov, size=n).T
    groups = np.repeat(np.arange(100), n // 100)
    s = correlations(x, y, groups, n_boot=300)
    lo, hi = s["pearson_ci95"]
    assert lo < rho < hi and hi - lo < 0.06
    blo, bhi = s["pearson_bootstrap_ci95"]
    assert blo < rho < bhi
    # Spearman of a bivariate normal: (6/π) asin(ρ/2)
    want = 6 / math.pi * math.asin(rho / 2)
    slo, shi = s["spearman_ci95"]
    assert slo < want < shi and s["groups"] == 100
    # Fisher-z interval of r = 0.5 with n = 28: tanh(atanh(.5) ± 1.96/5)
    lo, hi = fisher_interval(0.5, 28)
    assert lo == pytest.approx(math.tanh(math.atanh(0.5) - 1.959963984540054 / 5))
    assert hi == pytest.approx(math.tanh(math.atanh(0.5) + 1.959963984540054 / 5))


def test_radius_command_on_an_untrained_robot(tmp_path, capsys):
    from crowdnav_mz.agents.checkpoint import save_checkpoint
    from crowdnav_mz.agents.d3qn import D3QNLearner
    from crowdnav_mz.agents.networks import ModelConfig
    from crowdnav_mz.scenario import _scenario_to_dict, load_scenario

    learner = D3QNLearner(ModelConfig(), time_step_s=0.25)
    ckpt = tmp_path / "robot.pt"
    save_checkpoint(ckpt, learner, label="hyp2nav", scenario=_scenario_to_dict(load_scenario("simple")),
                    episode=0)
    out, js = tmp_path / "radius.png", tmp_path / "radius.json"
    assert main(["radius", "--checkpoint", str(ckpt), "--scenario", "simple", "--episodes", "2",
                 "--out", str(out), "--json", str(js)]) == 0
    assert "Pearson r" in capsys.readouterr().out
    data = json.loads(js.read_text())
    radius = np.array(data["samples"]["radius"])
    att = np.array(data["samples"]["attention_to_others"])
    assert data["n"] == len(radius) > 2 and np.all(radius >= 0) and np.all((att >= 0) & (att <= 1))
    from PIL import Image

    assert Image.open(out).size == (640, 480)
