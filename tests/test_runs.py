"""The run scaffold's directory and resume checks, the commands' one-line errors, and the
trainers' options, declared once for the parser, the options and the command line."""

from __future__ import annotations

import argparse
import dataclasses
import shlex
from pathlib import Path

import pytest

from crowdnav_mz import cli, crowd_training, robot_training, runs


def test_run_dir_and_resume_option_checks(tmp_path):
    out = runs.prepare_run_dir(tmp_path / "run", resume=False)
    assert out.is_dir()
    (out / "x.csv").write_text("a\n")
    with pytest.raises(FileExistsError, match="not empty; pass --resume"):
        runs.prepare_run_dir(out, resume=False)
    assert runs.prepare_run_dir(out, resume=True) == Path(out)
    runs.check_resume_options({"a": 1}, {"a": 1}, out)
    with pytest.raises(ValueError, match=r"different options \(a, b\)"):
        runs.check_resume_options({"a": 1, "b": 2}, {"a": 2}, out)
    saved = {"options": {"lr": 1}, "model": {"E": 2}}
    with pytest.raises(ValueError, match=r"\(model/train config\)"):
        runs.check_resume_options(saved, {"options": {"lr": 1}, "model": {"E": 8}}, out,
                                  "options", "model/train config")
    with pytest.raises(ValueError, match=r"\(lr\)"):
        runs.check_resume_options(saved, {"options": {"lr": 2}, "model": {"E": 2}}, out, "options")


def test_prepare_run_dir_refuses_a_file_and_removes_stale_temporaries_on_resume(tmp_path):
    a_file = tmp_path / "notes.txt"
    a_file.write_text("mine")
    with pytest.raises(FileExistsError, match="notes.txt' is a file, not a directory"):
        runs.prepare_run_dir(a_file, resume=True)
    with pytest.raises(FileExistsError, match="cannot create output directory .*notes.txt/run"):
        runs.prepare_run_dir(a_file / "run", resume=False)
    out = runs.prepare_run_dir(tmp_path / "run", resume=False)
    (out / "tb").mkdir()
    keep = [out / "train.csv", out / "notes.tmp.txt", out / "tb" / "events.out.tfevents.1.h.2"]
    stale = [out / "last.ptq7w_x2ab.tmp", out / ".validation.csv.k3j1.tmp", out / "tb" / "x.tmp"]
    for p in keep + stale:
        p.write_text("x")
    runs.prepare_run_dir(out, resume=True)
    assert all(p.exists() for p in keep) and not any(p.exists() for p in stale)
    (out / "resume.ptabc.tmp").write_text("x")
    with pytest.raises(FileExistsError, match="not empty"):
        runs.prepare_run_dir(out, resume=False)          # a new run touches nothing
    assert (out / "resume.ptabc.tmp").exists()


def test_user_errors_are_one_line(capsys):
    p = argparse.ArgumentParser(prog="prog")
    with pytest.raises(SystemExit) as exc:
        cli.fail(p, KeyError("unknown key 'x'\n  in table y"))
    assert exc.value.code == 2
    assert capsys.readouterr().err.splitlines()[-1] == "prog: error: unknown key 'x' in table y"


def _parser(options_class) -> cli.CommandParser:
    parser = cli.CommandParser(prog="prog")
    cli.add_options(parser, options_class)
    return parser


def test_the_parser_is_the_options_and_a_command_line_parses_back_to_them():
    """Without flags the parser gives the fields' defaults (but ``--out``, which the command
    fills in); the shortest command line of any options parses back to the same options."""
    Options = robot_training.Options
    parser = _parser(Options)
    assert cli.options_from_args(Options, parser.parse_args([]), out="runs/hyp2nav") == Options()
    assert robot_training.command_line(Options(out="x")) == "python -m crowdnav_mz.train --out x"
    o = Options(scenario="simple", agent="sgd3qn", embedding_dim=8, curiosity="none", humans="linear",
                episodes=7, seed=2, out="runs/my run", validate_every=3, target_update_episodes=4,
                lr=5e-4, centre_intrinsic=False, intrinsic_cap=0.01, intrinsic_fade=None,
                timeouts="terminal", threads=1, compile=False, progress=False)
    for options in (o, dataclasses.replace(o, intrinsic_fade=(10, 20), centre_intrinsic=True)):
        argv = shlex.split(robot_training.command_line(options))[3:]
        assert cli.options_from_args(Options, parser.parse_args(argv)) == options, argv
    assert "--target-update 4" in robot_training.command_line(o)

    Crowd = crowd_training.Options
    parser = _parser(Crowd)
    assert cli.options_from_args(Crowd, parser.parse_args([]), out="runs/humans") == Crowd()
    c = Crowd(scenario="simple,corridor", updates=3, lr=1e-3, out="x", resume=True, progress=False,
              overrides={"reward__collision": -0.5, "robot__visible": False, "crowd__policy": "a b"})
    argv = shlex.split(cli.command_line(crowd_training.PROG, c))[3:]
    assert cli.options_from_args(Crowd, parser.parse_args(argv)) == c
    with pytest.raises(ValueError, match="--collision-reward cannot be None"):
        cli.command_line(crowd_training.PROG, Crowd(collision_reward=None))
