"""Shipped robots: export with a manifest, loading by name, and the paper-tables command."""

import math
import shlex

import numpy as np
import pytest
import torch
from conftest import FEW_HUMANS

from crowdnav_mz import paper, pretrained
from crowdnav_mz.agents import shipped
from crowdnav_mz.agents.checkpoint import load_checkpoint, load_robot
from crowdnav_mz.cli import CommandParser, add_options, options_from_args
from crowdnav_mz.evaluate import main as evaluate_main
from crowdnav_mz.robot_training import command_line, saved_options
from crowdnav_mz.train import Options, train


@pytest.fixture
def run_dir(tmp_path, scenario_file):
    sc = scenario_file(FEW_HUMANS, "two_circle")
    out = tmp_path / "run"
    train(Options(scenario=str(sc), out=str(out), episodes=4, validate_every=2, val_episodes=2,
                  checkpoint_every=2, batches_per_episode=2, batch_size=16, buffer_size=2000,
                  target_update_episodes=2, progress=False, threads=1, compile=False, seed=3))
    return out


@pytest.fixture
def shipped_dir(tmp_path, monkeypatch):
    d = tmp_path / "pretrained"
    d.mkdir()
    monkeypatch.setattr(shipped, "data_dir", lambda: d)
    return d


def test_export_writes_a_small_robot_with_its_manifest(run_dir, shipped_dir):
    target = pretrained.export(run_dir, "tiny")
    assert target == shipped_dir / "tiny.pt" and target.stat().st_size < 1_000_000
    assert pretrained.available() == ["tiny"]
    m = pretrained.manifest("tiny")
    best = load_checkpoint(run_dir / "best.pt")
    assert (m["agent"], m["embedding_dim"], m["curiosity"]) == ("hyp2nav", 2, "hyper")
    assert (m["scenario"], m["crowd"], m["seed"], m["episodes"]) == ("two_circle", "orca", 3, best.episode)
    assert m["run_episodes"] == 4 and m["parameters"] == 55_492 and m["wall_clock_s"] > 0
    assert m["recipe"]["target_update_episodes"] == 2 and m["recipe"]["centre_intrinsic"] is True
    assert len(m["commits"]) == 1 and m["commits"][0]["from_episode"] == 0
    assert "--scenario" in m["command"] and "--episodes 4" in m["command"]
    assert [v["episode"] for v in m["validation_curve"]] == [2, 4]
    assert all(isinstance(v["best"], bool) and 0 <= v["success_rate"] <= 1 for v in m["validation_curve"])
    assert torch.load(target, weights_only=True)["networks"]["curiosity"] is None
    # The shipped robot plans exactly as the run's checkpoint does.
    robot = pretrained.load("tiny")
    obs = np.random.default_rng(0).normal(size=(20, 9 + 5 * 2)).astype(np.float32)
    from crowdnav_mz.agents.d3qn import D3QNRobot
    np.testing.assert_array_equal(robot.act(obs), D3QNRobot(best.learner).act(obs))


def test_export_commands_name_the_fade_unless_it_is_the_default():
    """A run's command reproduces it under today's defaults: a run without a fade says
    ``--no-intrinsic-fade``, the default fade is left out, another one is spelled out."""
    opts = dict(scenario="complex", agent="hyp2nav", embedding_dim=None, curiosity="hyper", humans=None,
                seed=0, target_update_episodes=500, validate_every=500, centre_intrinsic=True)
    none, default, other = (command_line(saved_options(opts | {"intrinsic_fade": f}, out="runs/x",
                                                       episodes=10_000))
                            for f in (None, [3000, 6000], [2000, 5000]))
    assert none.split().count("--no-intrinsic-fade") == 1 and "--intrinsic-fade" not in none.split()
    assert "intrinsic-fade" not in default
    assert "--intrinsic-fade 2000 5000" in other and "--no-intrinsic-fade" not in other


def test_an_old_runs_command_gives_back_its_options():
    """The options of a run from before centring, the cap, the fade and the time-out choice
    existed (none saved) are those it trained with, and its command line parses back to them."""
    old = dict(scenario="complex", agent="sgd3qn", embedding_dim=None, curiosity="icm",
               curvature=1.0, humans=None, seed=0, validate_every=250, val_episodes=100,
               checkpoint_every=100, batches_per_episode=50, batch_size=100, buffer_size=100_000,
               target_update_episodes=100, lr=1e-3, threads=2)
    o = saved_options(old, episodes=1500, out="runs/old")
    assert (o.centre_intrinsic, o.intrinsic_cap, o.intrinsic_fade, o.timeouts) == (False, None, None,
                                                                                   "truncate")
    cmd = command_line(o)
    assert cmd == ("python -m crowdnav_mz.train --agent sgd3qn --curiosity icm --episodes 1500"
                   " --out runs/old --validate-every 250 --target-update 100 --no-centre-intrinsic"
                   " --no-intrinsic-fade")
    parser = CommandParser()
    add_options(parser, Options)
    assert options_from_args(Options, parser.parse_args(shlex.split(cmd)[3:])) == o


def test_load_robot_takes_one_of_a_checkpoint_and_a_name(run_dir, shipped_dir):
    pretrained.export(run_dir, "tiny")
    assert load_robot(run_dir / "best.pt").name == "hyp2nav(E=2, curiosity=hyper)"
    assert load_robot(pretrained="tiny").name == pretrained.load("tiny").name == "tiny"
    for bad in ({}, {"checkpoint": run_dir / "best.pt", "pretrained": "tiny"}):
        with pytest.raises(ValueError, match="a robot checkpoint or the name of a shipped robot"):
            load_robot(**bad)
    with pytest.raises(FileNotFoundError, match="missing.pt' does not exist"):
        load_robot(run_dir / "missing.pt")


def test_bad_names_and_runs_are_named(run_dir, shipped_dir, tmp_path):
    pretrained.export(run_dir, "tiny")
    with pytest.raises(ValueError, match="no pretrained robot 'nope'; shipped: tiny"):
        pretrained.load("nope")
    with pytest.raises(ValueError, match="plain name"):
        pretrained.path("../tiny")
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        pretrained.export(run_dir, "x", checkpoint="missing.pt")


def test_evaluate_loads_a_shipped_robot_by_name(run_dir, shipped_dir, capsys):
    pretrained.export(run_dir, "tiny")
    assert evaluate_main(["--pretrained", "tiny", "--scenario", "simple", "--episodes", "2",
                          "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "robot tiny" in out and "success" in out
    with pytest.raises(SystemExit):
        evaluate_main(["--pretrained", "nope", "--episodes", "1", "--no-progress"])
    assert "shipped: tiny" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        evaluate_main(["--pretrained", "tiny", "--checkpoint", "x.pt", "--no-progress"])
    assert "one of --robot, --checkpoint, --pretrained and --paper-tables" in capsys.readouterr().err


def test_paper_tables_put_our_rows_beside_the_papers(run_dir, shipped_dir, tmp_path, capsys):
    pretrained.export(run_dir, "hyp2nav-e2-simple")
    rows = paper.paper_tables(episodes=2, progress=False, scenarios=["simple"])
    by = {r["method"]: r for r in rows}
    assert list(by) == ["ORCA robot", "Hyp²Nav-128", "Hyp²Nav (E=2)"]
    assert by["Hyp²Nav-128"]["ours"] is None and "not shipped" in by["Hyp²Nav-128"]["note"]
    ours = by["Hyp²Nav (E=2)"]["ours"]
    assert ours["episodes"] == 2 and ours["scenario"] == "simple" and ours["parameters"] == 55_492
    assert by["Hyp²Nav (E=2)"]["paper"]["success_pct"] == 99.5
    assert by["ORCA robot"]["ours"]["robot"] == "orca"
    text = paper.format_tables(rows)
    assert "simple (5 humans)" in text and "99.5" in text and "not shipped" in text
    md = tmp_path / "tables.md"
    assert evaluate_main(["--paper-tables", "--scenario", "simple", "--episodes", "2",
                          "--markdown", str(md), "--no-progress"]) == 0
    assert "| Hyp²Nav (E=2) | 55K / 55,492 |" in md.read_text()
    with pytest.raises(ValueError, match="no scenario corridor"):
        paper.paper_tables(episodes=1, scenarios=["corridor"])


def test_paper_tables_over_training_seeds(run_dir, shipped_dir, tmp_path, capsys):
    """``--seeds`` evaluates each row's robot and its ``NAME-seedK`` siblings (and nothing else
    that starts with the name) and shows the mean over seeds with Student's t interval."""
    pretrained.export(run_dir, "hyp2nav-e2-simple")
    pretrained.export(run_dir, "hyp2nav-e2-simple-seed2", checkpoint="last.pt")
    pretrained.export(run_dir, "hyp2nav-e2-simple-seed10")
    pretrained.export(run_dir, "hyp2nav-e2-simple-seedy")           # not a seed: ignored
    assert paper.seed_variants("hyp2nav-e2-simple") == ["hyp2nav-e2-simple", "hyp2nav-e2-simple-seed2",
                                                        "hyp2nav-e2-simple-seed10"]
    assert paper.seed_variants("hyp2nav-e128-simple") == []
    rows = paper.paper_tables(episodes=3, progress=False, scenarios=["simple"], seeds=True)
    e2 = next(r for r in rows if r["method"] == "Hyp²Nav (E=2)")
    assert [s["robot"] for s in e2["seeds"]] == paper.seed_variants("hyp2nav-e2-simple")
    assert [s["seed"] for s in e2["seeds"]] == [3, 3, 3]                  # the manifests' seed
    rates = [s["summary"]["success_rate"] for s in e2["seeds"]]
    over = e2["ours"]["over_seeds"]["success_rate"]
    assert over["seeds"] == 3 and over["mean"] == pytest.approx(np.mean(rates))
    assert e2["ours"]["success_rate"] == rates[0]                          # the seed-0 robot's own
    orca = next(r for r in rows if r["method"] == "ORCA robot")
    assert "seeds" not in orca and "over_seeds" not in orca["ours"]
    text = paper.format_tables(rows)
    assert "(3 seeds)" in text and "per training seed" in text
    md = tmp_path / "seeds.md"
    assert evaluate_main(["--paper-tables", "--seeds", "--scenario", "simple", "--episodes", "2",
                          "--markdown", str(md), "--no-progress"]) == 0
    assert "(seed 3) / " in md.read_text()
    with pytest.raises(SystemExit):
        evaluate_main(["--pretrained", "hyp2nav-e2-simple", "--seeds", "--no-progress"])
    assert "--seeds applies to --paper-tables" in capsys.readouterr().err


def test_the_interval_across_seeds_is_students_t_of_the_mean():
    s = paper.across_seeds([0.99, 0.995, 1.0])
    half = 4.302652729911275 * 0.005 / math.sqrt(3)
    assert s["mean"] == pytest.approx(0.995) and s["seeds"] == 3
    assert s["ci95"] == pytest.approx([0.995 - half, 0.995 + half])
    one = paper.across_seeds([0.9])
    assert one["mean"] == 0.9 and all(math.isnan(v) for v in one["ci95"])


def test_every_paper_row_names_a_known_scenario_and_figures_match_spec():
    assert {r.scenario for r in paper.PAPER} == set(paper.SCENARIO_TITLES)
    e2 = {r.scenario: r for r in paper.PAPER if r.method == "Hyp²Nav (E=2)"}
    assert (e2["complex"].success_pct, e2["complex"].average_return, e2["complex"].nav_time_s) == (99.3, 0.698, 12.04)
    assert (e2["complex_square"].success_pct, e2["generalization"].success_pct) == (99.8, 94.6)
