"""Co-training: a robot and a crowd learning in alternating rounds in the one environment, their
files, their logs, and an exact resume (after a finished round and after a crash mid-round)."""

from __future__ import annotations

import csv

import pytest
import torch

from crowdnav_mz.agents.checkpoint import load_robot
from crowdnav_mz.cotrain import Options, main, train
from crowdnav_mz.policies.learned import Learned, load_checkpoint


def _opts(out, **kw):
    base = dict(scenario="simple", rounds=2, robot_episodes=2, crowd_updates=2, critic_warmup=1,
                robot_batches=2, num_envs=2, rollout=16, epochs=1, minibatches=2, val_episodes=2,
                crowd_init="default", robot_init="hyp2nav-e2-simple", out=str(out), progress=False)
    base.update(kw)
    return Options(**base)


def _tensors(d, prefix=""):
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_tensors(v, f"{prefix}{k}."))
        elif isinstance(v, torch.Tensor):
            out[prefix + k] = v
    return out


def _same(a, b) -> bool:
    ta, tb = _tensors(a), _tensors(b)
    return ta.keys() == tb.keys() and all(torch.equal(ta[k], tb[k]) for k in ta)


def test_cotraining_trains_both_sides_and_resumes_exactly(tmp_path, monkeypatch):
    train(_opts(tmp_path / "a"))
    # b: one round, then resumed for the second.
    train(_opts(tmp_path / "b", rounds=1))
    train(_opts(tmp_path / "b", resume=True))
    # c: the second round crashes half-way through its crowd phase; the resume redoes the round.
    from crowdnav_mz import crowd_training

    calls = {"n": 0}
    original = crowd_training.crowd_update

    def crashing(*args, **kw):
        calls["n"] += 1
        if calls["n"] == 5:                      # round 1: 1 warm-up + 2 updates; round 2: 2nd
            raise KeyboardInterrupt
        return original(*args, **kw)

    monkeypatch.setattr(crowd_training, "crowd_update", crashing)
    with pytest.raises(KeyboardInterrupt):
        train(_opts(tmp_path / "c"))
    monkeypatch.setattr(crowd_training, "crowd_update", original)
    train(_opts(tmp_path / "c", resume=True))

    a_robot = torch.load(tmp_path / "a" / "robot.pt", weights_only=True)
    a_crowd = torch.load(tmp_path / "a" / "crowd.pt", weights_only=True)
    for run in ("b", "c"):
        assert _same(a_robot["networks"], torch.load(tmp_path / run / "robot.pt",
                                                     weights_only=True)["networks"]), run
        crowd = torch.load(tmp_path / run / "crowd.pt", weights_only=True)
        assert _same(a_crowd["actor"], crowd["actor"]) and _same(a_crowd["critic"], crowd["critic"])
        rows = list(csv.DictReader(open(tmp_path / run / "train.csv")))
        assert [r["round"] for r in rows] == ["1", "2"]
        assert [r["round"] for r in csv.DictReader(open(tmp_path / run / "validation.csv"))] == ["1", "2"]

    # Both sides changed from where they started, and the files load as a robot and a crowd.
    start_robot = load_robot(pretrained="hyp2nav-e2-simple")
    trained = load_robot(checkpoint=tmp_path / "a" / "robot.pt")
    assert not _same(start_robot.learner.networks_state()["q"], trained.learner.networks_state()["q"])
    start_crowd = load_checkpoint("default")
    assert not _same(start_crowd["actor"], a_crowd["actor"])
    from crowdnav_mz.agents import shipped
    from crowdnav_mz.agents.checkpoint import load_checkpoint as load_robot_checkpoint

    start_episodes = load_robot_checkpoint(shipped.path("hyp2nav-e2-simple")).episode
    assert a_robot["metrics"]["round"] == 2 and a_robot["episode"] == start_episodes + 4
    Learned(checkpoint=tmp_path / "a" / "crowd.pt")
    assert (tmp_path / "a" / "rounds" / "robot-1.pt").is_file()
    assert (tmp_path / "a" / "rounds" / "crowd-2.pt").is_file()
    # A resume with other options is refused, and so is starting over a finished run.
    with pytest.raises(ValueError, match="different options.*crowd_updates"):
        train(_opts(tmp_path / "a", rounds=3, crowd_updates=3, resume=True))
    with pytest.raises(FileExistsError):
        train(_opts(tmp_path / "a"))


def test_cotrain_command_reports_bad_options_on_one_line(tmp_path, capsys):
    for args, message in ((["--rounds", "0"], "rounds must be an integer >= 1"),
                          (["--robot-init", "nobody"], "robot_init 'nobody' is neither"),
                          (["--crowd-init", "nobody"], "neither a shipped model"),
                          (["--robots", "nobody"], "unknown robot 'nobody'"),
                          (["--robot-batches", "0"], "robot_batches must be an integer >= 1, got 0"),
                          (["--near-miss-m", "-1"], "near_miss_m must be a finite number >= 0")):
        with pytest.raises(SystemExit) as exc:
            main([*args, "--out", str(tmp_path / "x"), "--no-progress"])
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, err
