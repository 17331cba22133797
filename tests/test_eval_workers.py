"""Evaluation in worker processes gives the same records as one process."""

from __future__ import annotations

import json

import pytest

from crowdnav_mz.evaluate import main as evaluate_main
from crowdnav_mz.evaluate import make_robot, run_episodes


def test_records_do_not_depend_on_the_number_of_workers():
    robot = make_robot("orca")
    one = run_episodes(robot, "simple", "social_force", 7, first_seed=3, progress=False)
    two = run_episodes(robot, "simple", "social_force", 7, first_seed=3, progress=False, workers=2)
    assert [r.seed for r in two] == list(range(3, 10))
    # JSON: NaN fields (time to goal of a failed episode) compare equal there
    assert json.dumps([r.to_dict() for r in one]) == json.dumps([r.to_dict() for r in two])


def test_worker_option_errors(capsys):
    with pytest.raises(ValueError, match="workers"):
        run_episodes(make_robot("orca"), "simple", None, 2, workers=0, progress=False)
    with pytest.raises(SystemExit):
        evaluate_main(["--checkpoint", "x.pt", "--compile", "--workers", "2"])
    assert "do not combine" in capsys.readouterr().err
