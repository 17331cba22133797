"""The radius analysis: correlation code on synthetic data with known answers, and the command."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from crowdnav_mz.analyze import (correlations, fisher_interval, main, pearson, rankdata,
                                 scatter_figure, spearman)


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


def test_the_bootstrap_resamples_whole_groups_and_pools_their_steps():
    """The interval is the 2.5 and 97.5 percentiles of the correlations of resamples of whole
    groups, each resample drawn as ``rng.integers(groups, size=groups)`` from the seed's
    generator: the same numbers as that loop written out."""
    rng = np.random.default_rng(3)
    sizes = rng.integers(5, 40, size=12)
    groups = np.repeat(np.arange(12) * 7, sizes)                # ids need not be 0 … n-1
    x = rng.normal(size=len(groups)) + np.repeat(rng.normal(size=12), sizes)
    y = 0.4 * x + rng.normal(size=len(groups))
    s = correlations(x, y, groups, n_boot=200, seed=5)
    members = [np.flatnonzero(groups == g) for g in np.unique(groups)]
    draws = np.random.default_rng(5)
    r, rho = [], []
    for _ in range(200):
        idx = np.concatenate([members[k] for k in draws.integers(12, size=12)])
        r.append(pearson(x[idx], y[idx]))
        rho.append(spearman(x[idx], y[idx]))
    assert s["groups"] == 12
    assert s["pearson_bootstrap_ci95"] == pytest.approx(np.percentile(r, [2.5, 97.5]), abs=1e-12)
    assert s["spearman_bootstrap_ci95"] == pytest.approx(np.percentile(rho, [2.5, 97.5]), abs=1e-12)
    # Tied values (counts of humans, say) take their average rank in each pooled resample.
    xt = np.round(x).clip(-2, 2)
    s = correlations(xt, y, groups, n_boot=200, seed=5)
    draws = np.random.default_rng(5)
    rho = []
    for _ in range(200):
        idx = np.concatenate([members[k] for k in draws.integers(12, size=12)])
        rho.append(spearman(xt[idx], y[idx]))
    assert s["spearman_bootstrap_ci95"] == pytest.approx(np.percentile(rho, [2.5, 97.5]), abs=1e-12)
    # a resample whose drawn steps are constant in x has no correlation
    from crowdnav_mz.stats import _weighted_pearson
    w = np.zeros((2, len(x)))
    w[0, groups == 0] = 2.0                                      # one group, twice
    w[1] = 1.0
    xc = np.where(groups == 0, 0.1, x)                           # constant within group 0
    r = _weighted_pearson(xc, y, w)
    assert math.isnan(r[0]) and r[1] == pytest.approx(pearson(xc, y))
    one = correlations(x, y, np.zeros(len(x)), n_boot=10)        # one group: nothing to resample
    assert one["groups"] == 1 and all(math.isnan(v) for v in one["pearson_bootstrap_ci95"])


def test_the_scatter_plot_shows_every_step_and_rings_and_labels_the_picked_ones():
    rng = np.random.default_rng(0)
    x, y = rng.random(300), rng.random(300) * 2
    picks = [(int(np.argmin(y)), "seed 4, t=1.00 s"), (int(np.argmax(y)), "seed 9, t=7.25 s")]
    fig = scatter_figure(x, y, picks, "r = 0.01, rho = 0.02 (300 steps)")
    (ax,) = fig.axes
    dots, *rings = ax.collections
    assert np.array_equal(dots.get_offsets(), np.column_stack([x, y]))
    assert [ring.get_offsets().tolist() for ring in rings] == [[[x[i], y[i]]] for i, _ in picks]
    assert [t.get_text() for t in ax.texts] == [text for _, text in picks]
    assert ax.get_xlabel() == "attention to others" and ax.get_ylabel() == "hyperbolic radius"
    assert ax.get_title().endswith("\nr = 0.01, rho = 0.02 (300 steps)")
    assert tuple(fig.get_size_inches() * fig.dpi) == (640, 480)


def test_radius_command_on_an_untrained_robot(tmp_path, capsys):
    from crowdnav_mz.agents.checkpoint import save_checkpoint
    from crowdnav_mz.agents.d3qn import D3QNLearner
    from crowdnav_mz.agents.networks import ModelConfig
    from crowdnav_mz.scenario import scenario_to_dict, load_scenario

    learner = D3QNLearner(ModelConfig(), time_step_s=0.25)
    ckpt = tmp_path / "robot.pt"
    save_checkpoint(ckpt, learner, label="hyp2nav", scenario=scenario_to_dict(load_scenario("simple")),
                    episode=0)
    out, js = tmp_path / "radius.png", tmp_path / "radius.json"
    assert main(["radius", "--checkpoint", str(ckpt), "--scenario", "simple", "--episodes", "2",
                 "--out", str(out), "--json", str(js)]) == 0
    assert "Pearson r" in capsys.readouterr().out
    data = json.loads(js.read_text())
    radius = np.array(data["samples"]["radius"])
    att = np.array(data["samples"]["against"])
    assert att.tolist() == data["samples"]["attention:others"]
    assert data["n"] == len(radius) > 2 and np.all(radius >= 0) and np.all((att >= 0) & (att <= 1))
    from PIL import Image

    assert Image.open(out).size == (640, 480)


def test_bonus_table_splits_a_runs_intrinsic_reward_by_goal_distance(tmp_path, scenario_file, capsys):
    """``analyze bonus`` on a run's resume.pt: every sampled transition lands in one band, each
    real transition brings its ``simulated_width`` simulated ones, and with centring what the
    bands add to the targets sums to zero over all transitions (the run's scale applied)."""
    from conftest import FEW_HUMANS

    from crowdnav_mz.train import Options, train

    sc = scenario_file(FEW_HUMANS, "two_circle")
    train(Options(scenario=str(sc), out=str(tmp_path / "run"), episodes=3, validate_every=3,
                  val_episodes=1, checkpoint_every=3, batches_per_episode=2, batch_size=16,
                  buffer_size=2000, target_update_episodes=2, progress=False, threads=1,
                  compile=False, intrinsic_cap=1e-4))
    out = tmp_path / "bonus.json"
    assert main(["bonus", "--resume", str(tmp_path / "run" / "resume.pt"), "--batches", "3",
                 "--json", str(out)]) == 0
    assert "goal distance" in capsys.readouterr().out
    t = json.loads(out.read_text())
    bands = t["bands"]
    assert [b["from_m"] for b in bands] == [0.0, 0.6, 1.5, 4.0] and bands[-1]["to_m"] is None
    assert sum(b["real_n"] for b in bands) == 3 * 16
    assert all(b["simulated_n"] == 5 * b["real_n"] for b in bands)
    assert t["centre_intrinsic"] and 0 < t["scale"] < 1          # the cap is below the raw bonus
    added = sum(b["real_n"] * b["real_in_targets"] + b["simulated_n"] * b["simulated_in_targets"]
                for b in bands if b["real_n"])
    assert abs(added) < 1e-6 * 6 * 48
    assert t["real_mean"] > 0 and t["simulated_mean"] > 0


def test_bonus_table_names_a_file_that_is_not_a_resume_state(tmp_path, capsys):
    import torch

    bad = tmp_path / "best.pt"
    torch.save({"format": "a checkpoint"}, bad)
    with pytest.raises(SystemExit) as exc:
        main(["bonus", "--resume", str(bad)])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "Traceback" not in err
    assert f"{str(bad)!r} is not a robot training run's resume.pt" in err
    torch.save({"format": "crowdnav-mz/checkpoint", "version": 1}, bad)      # a robot checkpoint
    with pytest.raises(SystemExit):
        main(["bonus", "--resume", str(bad)])
    assert "is a robot checkpoint, not a robot training run's resume.pt" in capsys.readouterr().err
