"""benchmarks/feasibility.py: the oracle's bound and a robot's failures set against it."""

import importlib.util
import json
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "feasibility.py"


def _feasibility():
    spec = importlib.util.spec_from_file_location("feasibility", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_robots_failures_are_set_against_the_oracles_unwinnable_seeds(tmp_path, capsys):
    out = tmp_path / "f.json"
    assert _feasibility().main(["--scenarios", "corridor", "--episodes", "6", "--cell", "0.1",
                                "--margin", "0.2", "--robot", "hyp2nav-e128-corridor",
                                "--out", str(out)]) == 0
    c = json.loads(out.read_text())["scenarios"]["corridor"]
    r = c["robot"]
    failed = [s for seeds in r["failed_seeds"].values() for s in seeds]
    assert r["success_rate"] == pytest.approx(1 - len(failed) / 6) and set(failed) <= set(range(6))
    assert set(r["failed_not_winnable"]) == set(r["failed_seeds"])
    for event, seeds in r["failed_seeds"].items():
        assert event in ("collision", "timeout")
        assert r["failed_not_winnable"][event] == len(set(seeds) & set(c["not_winnable_seeds"]))


def test_the_robot_option_names_a_robot_that_does_not_exist():
    with pytest.raises((ValueError, FileNotFoundError), match="no-such-robot"):
        _feasibility().main(["--scenarios", "corridor", "--episodes", "1", "--cell", "0.2",
                             "--robot", "no-such-robot"])
