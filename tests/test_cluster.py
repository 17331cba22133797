"""Ray: ``evaluate --ray`` gives ``--workers 1``'s records; failed tasks are retried and reported."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest

ray = pytest.importorskip("ray", reason="Ray is the optional extra .[ray] (the test extra installs it)")

from crowdnav_mz import cluster  # noqa: E402
from crowdnav_mz.evaluate import main as evaluate_main  # noqa: E402
from crowdnav_mz.study import main as study_main  # noqa: E402

# The task functions below live in this test module, which Ray's workers cannot import: send them
# by value.
ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])


@pytest.fixture(scope="module")
def local_ray():
    """One local two-CPU Ray instance for the module; the commands join it, not start their own."""
    with cluster.ray_session(None, num_cpus=2):
        yield


def _episodes(path: Path) -> str:
    # JSON text: NaN fields (time to goal of a failed episode) compare equal there
    return json.dumps(json.loads(path.read_text())["episodes"])


@pytest.mark.parametrize("robot", [["--robot", "orca", "--humans", "social_force"],
                                   ["--pretrained", "hyp2nav-e2-complex"]])
def test_evaluate_with_ray_gives_the_records_of_one_process(local_ray, tmp_path, robot):
    common = [*robot, "--scenario", "simple", "--episodes", "6", "--first-seed", "4",
              "--per-episode", "--no-progress"]
    assert evaluate_main([*common, "--json", str(tmp_path / "one.json")]) == 0
    assert evaluate_main([*common, "--ray", "--json", str(tmp_path / "ray.json")]) == 0
    one, on_ray = _episodes(tmp_path / "one.json"), _episodes(tmp_path / "ray.json")
    assert [e["seed"] for e in json.loads(on_ray)] == list(range(4, 10))
    assert one == on_ray


def test_several_crowds_and_the_study_run_on_ray(local_ray, tmp_path, capsys):
    assert evaluate_main(["--robot", "orca", "--humans", "orca,linear", "--scenario", "simple",
                          "--episodes", "3", "--ray", "--no-progress",
                          "--json", str(tmp_path / "crowds.json")]) == 0
    summaries = json.loads((tmp_path / "crowds.json").read_text())["summaries"]
    assert [s["humans"] for s in summaries] == ["orca", "linear"]
    assert all(s["episodes"] == 3 for s in summaries)
    assert study_main(["embedding", "hyp2nav-e2-complex", "--scenario", "simple", "--episodes", "2",
                       "--ray", "--no-progress", "--out", str(tmp_path / "s.png"),
                       "--json", str(tmp_path / "s.json")]) == 0
    rows = json.loads((tmp_path / "s.json").read_text())["rows"]
    assert rows[0]["summary"]["episodes"] == 2


def _fails_once(marker: str, x: int) -> int:
    """Fails the first time it runs for ``x`` (a marker file remembers), then returns x²."""
    path = Path(marker) / f"{x}"
    if not path.exists():
        path.touch()
        raise RuntimeError(f"flaky block {x}")
    return x * x


def _dies_once(marker: str, x: int) -> int:
    """Kills its worker process the first time it runs, then returns x + 1."""
    path = Path(marker) / f"died-{x}"
    if not path.exists():
        path.touch()
        os._exit(3)
    return x + 1


def _always_fails(x: int) -> int:
    raise ValueError(f"bad block {x}")


def test_failed_tasks_are_retried_reported_and_kept_in_order(local_ray, tmp_path):
    reports: list[str] = []
    seen: list[int] = []
    out = cluster.run_tasks(_fails_once, [(str(tmp_path), x) for x in (3, 1, 2)],
                            describe=lambda call: f"block {call[1]}",
                            done=lambda i, r: seen.append(i), report=reports.append)
    assert out == [9, 1, 4]
    assert seen == [0, 1, 2]
    assert len(reports) == 3
    assert all("failed (RuntimeError: flaky block" in r and "retry 1 of 2" in r for r in reports)
    assert sorted(r.split("Ray task ")[1].split(" failed")[0] for r in reports) == \
        ["block 1", "block 2", "block 3"]


def test_a_dead_worker_is_retried(local_ray, tmp_path):
    reports: list[str] = []
    assert cluster.run_tasks(_dies_once, [(str(tmp_path), 5)], describe=lambda c: "block 5",
                             report=reports.append) == [6]
    assert len(reports) == 1 and "block 5 failed" in reports[0]


def test_a_task_that_keeps_failing_is_an_error_naming_it(local_ray):
    reports: list[str] = []
    with pytest.raises(cluster.TaskFailed, match=r"block 7 failed 2 time\(s\); last: ValueError: bad block 7"):
        cluster.run_tasks(_always_fails, [(7,)], describe=lambda c: f"block {c[0]}", retries=1,
                          report=reports.append)
    assert len(reports) == 1


def test_ray_option_errors(capsys):
    with pytest.raises(SystemExit):
        evaluate_main(["--robot", "orca", "--ray", "--workers", "2"])
    assert "--ray and --workers > 1 do not combine" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        evaluate_main(["--robot", "orca", "--ray-cpus", "2"])
    assert "--ray-cpus sizes a local Ray instance" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        evaluate_main(["--pretrained", "hyp2nav-e2-complex", "--compile", "--ray"])
    assert "--compile and --ray do not combine" in capsys.readouterr().err
    with pytest.raises(ValueError, match="--ray address"):
        cluster.check_address("  ")
    with pytest.raises(ValueError, match="--ray-cpus must be a positive integer"):
        with cluster.ray_session(None, num_cpus=0):
            pass


def test_a_missing_ray_names_the_extra(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_ray(name, *args, **kwargs):
        if name == "ray":
            raise ImportError("No module named 'ray'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    with pytest.raises(ValueError, match=r'--ray needs Ray, an optional extra: pip install -e "\.\[ray\]"'):
        cluster.import_ray()
