"""Training sweeps on Ray Tune: the grid, the table over seeds, and a sweep killed and started again."""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from crowdnav_mz import sweep
from conftest import FEW_HUMANS

TINY = ["--episodes", "8", "--checkpoint-every", "2", "--validate-every", "4", "--val-episodes", "2",
        "--batches-per-episode", "2", "--batch-size", "8", "--buffer-size", "200", "--no-compile",
        "--threads", "1"]


def test_seeds_and_grid_are_parsed_and_checked():
    assert sweep.parse_seeds("0-2,9") == [0, 1, 2, 9]
    assert sweep.parse_seeds("4") == [4]
    for bad, match in [("3-1", "range"), ("a", "not a seed"), ("1,1", "twice"), ("0,,2", "not a seed")]:
        with pytest.raises(ValueError, match=match):
            sweep.parse_seeds(bad)
    axes = sweep.parse_grid(["embedding-dim=2,128", "centre_intrinsic=true,false",
                             "intrinsic_fade=500 1000,3000 6000"])
    assert axes == [("embedding_dim", [("2", ["--embedding-dim", "2"]), ("128", ["--embedding-dim", "128"])]),
                    ("centre_intrinsic", [("true", ["--centre-intrinsic"]),
                                          ("false", ["--no-centre-intrinsic"])]),
                    ("intrinsic_fade", [("500 1000", ["--intrinsic-fade", "500", "1000"]),
                                        ("3000 6000", ["--intrinsic-fade", "3000", "6000"])])]
    for bad, match in [(["lr"], "KEY=V1,V2"), (["speed=1,2"], "not an option"),
                       (["seed=1,2"], "use --seeds"), (["out=a,b"], "sets --out itself"),
                       (["lr=0.1,0.1"], "twice"), (["compile=yes"], "true and false"),
                       (["lr=0.1,"], "empty value"), (["lr=1", "lr=2"], "names lr twice")]:
        with pytest.raises(ValueError, match=match):
            sweep.parse_grid(bad)


def test_the_trials_are_the_grid_times_the_seeds(tmp_path, scenario_file):
    path = scenario_file(FEW_HUMANS)
    s = sweep.build(tmp_path, [0, 1], sweep.parse_grid(["agent=hyp2nav,sgd3qn", "lr=0.001,0.0005"]),
                    ["--scenario", str(path), *TINY], test_episodes=2)
    assert [t["name"] for t in s.trials][:3] == ["agent=hyp2nav,lr=0.001,seed=0",
                                                 "agent=hyp2nav,lr=0.001,seed=1",
                                                 "agent=hyp2nav,lr=0.0005,seed=0"]
    assert len(s.trials) == 8
    o = sweep.trainer_options(s.trials[-1]["argv"])
    assert (o.agent, o.lr, o.seed, o.resume, o.episodes) == ("sgd3qn", 0.0005, 1, True, 8)
    assert Path(o.out) == tmp_path.resolve() / "trials" / "agent=sgd3qn,lr=0.0005,seed=1"
    for fixed, match in [(["--seed", "3"], "use --seeds"), (["--out", "x"], "sets --out"),
                         (["--resume"], "sets --resume"), (["--episodes", "0"], "--episodes must be"),
                         (["--bogus", "1"], "unrecognized arguments: --bogus")]:
        with pytest.raises(ValueError, match=match):
            sweep.build(tmp_path, [0], [], ["--scenario", str(path), *TINY, *fixed], 0)


def test_the_table_is_success_over_seeds():
    rows = sweep.table([{"setting": {"lr": "0.1"}, "seed": s, "success_rate": x}
                        for s, x in [(1, 0.8), (0, 0.6), (2, 0.7)]]
                       + [{"setting": {"lr": "0.2"}, "seed": 0, "success_rate": 0.5}])
    a, b = rows
    assert a["seeds"] == [0, 1, 2] and a["success_rate"] == [0.6, 0.8, 0.7]
    assert a["mean"] == pytest.approx(0.7)
    half = 4.302652729911275 * 0.1 / math.sqrt(3)        # t(0.975, 2) · sd / √n
    assert a["ci95"] == pytest.approx([0.7 - half, min(1.0, 0.7 + half)])
    assert b["ci95"] is None and b["mean"] == 0.5
    text = sweep.format_table(rows, tested=True)
    assert "| lr=0.1 | 3 | 70.0 [45.2, 94.8] | 60.0 / 80.0 / 70.0 |" in text


def test_command_errors_are_one_line(capsys):
    for argv, match in [(["--seeds", "x"], "--seeds 'x'"), (["--grid", "nope=1"], "not an option"),
                        (["--cpus-per-trial", "0"], "--cpus-per-trial must be"),
                        (["--test-episodes", "-1"], "--test-episodes must be")]:
        with pytest.raises(SystemExit) as exc:
            sweep.main(argv)
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert match in err and err.count("\n") == 1, err


ray = pytest.importorskip("ray", reason="Ray is the optional extra .[ray] (the test extra installs it)")


@pytest.fixture(scope="module")
def ray_address():
    from crowdnav_mz.cluster import ray_session

    with ray_session(None, num_cpus=2):
        yield ray.get_runtime_context().gcs_address


def _rows_without_timing(path: Path) -> list[dict[str, str]]:
    return [{k: v for k, v in r.items() if k not in sweep.TIMING} for r in csv.DictReader(path.open())]


def test_a_sweep_killed_and_started_again_ends_as_an_uninterrupted_one(ray_address, tmp_path,
                                                                          scenario_file):
    path = scenario_file(FEW_HUMANS)
    args = ["--scenario", str(path), *TINY, "--seeds", "0-1", "--grid", "lr=0.001,0.0005",
            "--test-episodes", "2", "--ray", ray_address]
    assert sweep.main([*args, "--out", str(tmp_path / "whole")]) == 0
    whole = tmp_path / "whole" / "trials"
    names = sorted(p.name for p in whole.iterdir())
    assert len(names) == 4
    table = json.loads((tmp_path / "whole" / "sweep.json").read_text())["rows"]
    assert [r["seeds"] for r in table] == [[0, 1], [0, 1]]

    out = tmp_path / "killed"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.Popen([sys.executable, "-m", "crowdnav_mz.sweep", *args, "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
                            start_new_session=True)
    deadline = time.monotonic() + 300
    while not list(out.glob(f"trials/*/{sweep.RESULT_FILE}")):
        assert proc.poll() is None, "the sweep ended before it could be killed"
        assert time.monotonic() < deadline, "no trial finished within 300 s"
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    time.sleep(3)                      # Ray reaps the killed driver's trial actors
    finished = {p.parent.name: p.read_bytes() for p in out.glob(f"trials/*/{sweep.RESULT_FILE}")}
    assert 1 <= len(finished) < 4

    assert sweep.main([*args, "--out", str(out)]) == 0
    for name in names:
        assert _rows_without_timing(out / "trials" / name / "train.csv") == \
            _rows_without_timing(whole / name / "train.csv"), name
    for name, before in finished.items():        # finished trials were not run again
        assert (out / "trials" / name / sweep.RESULT_FILE).read_bytes() == before
    assert json.loads((out / "sweep.json").read_text())["rows"] == table


def test_a_sweep_directory_of_other_trials_is_refused(ray_address, tmp_path, scenario_file, capsys):
    path = scenario_file(FEW_HUMANS)
    s = sweep.build(tmp_path, [0], [], ["--scenario", str(path), *TINY], 0)
    (tmp_path / sweep.SPEC_FILE).write_text(json.dumps({**s.spec(), "test_episodes": 5}))
    with pytest.raises(SystemExit):
        sweep.main(["--scenario", str(path), *TINY, "--test-episodes", "0", "--ray", ray_address,
                    "--out", str(tmp_path)])
    assert "holds a sweep of other trials" in capsys.readouterr().err
