"""Files are data, and every error a user causes is one line.

A crafted pickle runs no code through any loader or command; a file that is not the kind asked
for is refused by name; each command reports bad input as ``prog: error: …`` with a non-zero
exit and no traceback; a full disk is an error naming the file; a resumed run leaves no stale
temporary files and logs each TensorBoard step once.
"""

import csv
import resource
import shutil
import signal
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import FEW_HUMANS

from crowdnav_mz import train_humans
from crowdnav_mz.agents import checkpoint
from crowdnav_mz.agents.checkpoint import (CROWD_FORMAT, CROWD_RESUME_FORMAT, FORMAT,
                                           RESUME_FORMAT, CheckpointWriteError, load_data,
                                           save_torch_atomic)
from crowdnav_mz.runlog import TensorBoardWriter
from crowdnav_mz.train import Options, train

SHIPPED_CROWD = Path(checkpoint.__file__).resolve().parents[1] / "policies" / "data" / "learned_default.pt"


class _Payload:
    """Unpickling this creates ``marker``: what a malicious checkpoint would do."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _tiny(out, scenario, **kw):
    base = dict(scenario=str(scenario), out=str(out), episodes=4, validate_every=2,
                val_episodes=1, checkpoint_every=2, batches_per_episode=1, batch_size=8,
                buffer_size=500, target_update_episodes=2, progress=False, threads=1,
                compile=False)
    base.update(kw)
    return Options(**base)


def _tiny_argv(scenario, out, episodes=4):
    return ["--scenario", str(scenario), "--out", str(out), "--episodes", str(episodes),
            "--validate-every", "2", "--val-episodes", "1", "--checkpoint-every", "2",
            "--batches-per-episode", "1", "--batch-size", "8", "--buffer-size", "500",
            "--target-update", "2", "--threads", "1", "--no-compile", "--no-progress"]


def _crowd_opts(out, **kw):
    base = dict(scenario="simple", updates=2, num_envs=1, rollout=8, epochs=1, minibatches=1,
                validate_every=2, val_episodes=1, checkpoint_every=1, out=str(out), progress=False)
    base.update(kw)
    return train_humans.Options(**base)


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished 4-episode robot run and a finished 2-update crowd run (copy before changing)."""
    root = tmp_path_factory.mktemp("finished")
    sc = root / "two_circle.toml"
    sc.write_text(FEW_HUMANS)
    train(_tiny(root / "robot", sc))
    train_humans.train(_crowd_opts(root / "crowd"))
    return {"scenario": sc, "robot": root / "robot", "crowd": root / "crowd"}


@pytest.fixture
def robot_run(finished, tmp_path):
    out = tmp_path / "robot"
    shutil.copytree(finished["robot"], out)
    return out


@pytest.fixture
def crafted(tmp_path):
    """A torch file that creates ``marker`` when unpickled with ``weights_only=False``."""
    marker = tmp_path / "created-by-the-file"
    path = tmp_path / "crafted.pt"
    torch.save({"format": FORMAT, "version": 1, "x": _Payload(marker)}, path)
    return path, marker


def _one_line_error(capsys, *needles):
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "error:" in lines[0], err     # one line: no traceback, no usage
    message = lines[-1]
    for n in needles:
        assert str(n) in message, (n, message)
    return message


def _exits_with_error(main, argv, capsys, *needles):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code not in (0, None)
    return _one_line_error(capsys, *needles)


# --- files are data --------------------------------------------------------------------------


def test_the_crafted_file_really_runs_code_when_loaded_unsafely(crafted, tmp_path):
    path, marker = crafted
    torch.load(path, weights_only=False)
    assert marker.exists()                  # so the tests below would notice a loader running it


@pytest.mark.parametrize("fmt", [FORMAT, CROWD_FORMAT, RESUME_FORMAT, CROWD_RESUME_FORMAT])
def test_a_crafted_pickle_runs_no_code_in_load_data(crafted, fmt):
    path, marker = crafted
    with pytest.raises(ValueError, match="loaded as data only") as exc:
        load_data(path, fmt)
    assert str(path) in str(exc.value) and "\n" not in str(exc.value)
    assert not marker.exists()


def test_a_crafted_pickle_runs_no_code_in_any_loader(crafted, finished, tmp_path, monkeypatch):
    from crowdnav_mz import pretrained
    from crowdnav_mz.agents import shipped
    from crowdnav_mz.analyze import intrinsic_by_goal_distance
    from crowdnav_mz.policies.learned import Learned, load_checkpoint as load_crowd

    path, marker = crafted
    run = tmp_path / "run"
    shutil.copytree(finished["robot"], run)
    shutil.copy(path, run / "best.pt")
    shipped_dir = tmp_path / "shipped"
    shipped_dir.mkdir()
    shutil.copy(path, shipped_dir / "evil.pt")
    monkeypatch.setattr(shipped, "data_dir", lambda: shipped_dir)
    loaders = [lambda: checkpoint.load_checkpoint(path), lambda: checkpoint.load_robot(path),
               lambda: load_crowd(path), lambda: Learned(checkpoint=path),
               lambda: intrinsic_by_goal_distance(str(path)), lambda: pretrained.manifest("evil"),
               lambda: checkpoint.load_robot(pretrained="evil"),
               lambda: pretrained.export(run, "x", out_dir=tmp_path)]
    for load in loaders:
        with pytest.raises(ValueError, match="data only"):
            load()
    assert not marker.exists()


def test_a_crafted_pickle_runs_no_code_through_the_commands(crafted, finished, tmp_path, capsys):
    from crowdnav_mz.analyze import main as analyze_main
    from crowdnav_mz.evaluate import main as evaluate_main
    from crowdnav_mz.render import main as render_main
    from crowdnav_mz.train import main as train_main

    path, marker = crafted
    robot_dir, crowd_dir = tmp_path / "robot", tmp_path / "crowd"
    shutil.copytree(finished["robot"], robot_dir)
    shutil.copytree(finished["crowd"], crowd_dir)
    shutil.copy(path, robot_dir / "resume.pt")
    shutil.copy(path, crowd_dir / "resume.pt")
    ev = ["--episodes", "1", "--no-progress"]
    cases = [
        (evaluate_main, ["--checkpoint", str(path), *ev], path),
        (evaluate_main, ["--humans", "learned", "--humans-checkpoint", str(path), *ev], path),
        (analyze_main, ["radius", "--checkpoint", str(path), "--episodes", "1"], path),
        (analyze_main, ["bonus", "--resume", str(path)], path),
        (render_main, ["--checkpoint", str(path), "--out", str(tmp_path / "x.gif")], path),
        (train_main, _tiny_argv(finished["scenario"], robot_dir, episodes=6) + ["--resume"],
         robot_dir / "resume.pt"),
        (train_humans.main, ["--scenario", "simple", "--updates", "3", "--num-envs", "1",
                             "--rollout", "8", "--epochs", "1", "--minibatches", "1",
                             "--validate-every", "2", "--val-episodes", "1",
                             "--checkpoint-every", "1", "--out", str(crowd_dir), "--resume",
                             "--no-progress"], crowd_dir / "resume.pt"),
    ]
    for main, argv, named in cases:
        _exits_with_error(main, argv, capsys, named, "open) that would have to run code",
                          "loaded as data only")
    assert not marker.exists()


def test_files_that_are_not_ours_are_refused_by_name(finished, tmp_path):
    last = finished["robot"] / "last.pt"
    blob = last.read_bytes()
    (tmp_path / "truncated.pt").write_bytes(blob[: len(blob) // 2])
    (tmp_path / "random.pt").write_bytes(np.random.default_rng(0).bytes(4000))
    (tmp_path / "empty.pt").write_bytes(b"")
    torch.save({"weights": torch.zeros(3)}, tmp_path / "foreign.pt")
    cases = [
        (tmp_path / "truncated.pt", FORMAT, "is not a robot checkpoint: it is truncated or corrupt"),
        (tmp_path / "random.pt", FORMAT, "is not a robot checkpoint: it is not a torch file"),
        (tmp_path / "empty.pt", RESUME_FORMAT, "is not a robot training run's resume.pt: it is empty"),
        (tmp_path / "foreign.pt", FORMAT, "no file of this suite"),
        (tmp_path, FORMAT, "it is a directory"),
        (SHIPPED_CROWD, FORMAT, "is a learned-crowd checkpoint, not a robot checkpoint"),
        (last, CROWD_FORMAT, "is a robot checkpoint, not a learned-crowd checkpoint"),
        (last, RESUME_FORMAT, "is a robot checkpoint, not a robot training run's resume.pt"),
        (finished["robot"] / "resume.pt", FORMAT, "is a robot training run's resume.pt, not a robot"),
        (finished["crowd"] / "resume.pt", RESUME_FORMAT,
         "is a crowd training run's resume.pt, not a robot training run's resume.pt"),
        (finished["crowd"] / "last.pt", FORMAT, "is a learned-crowd checkpoint, not a robot"),
    ]
    for path, fmt, message in cases:
        with pytest.raises(ValueError, match=message) as exc:
            load_data(path, fmt)
        assert str(path) in str(exc.value) and "\n" not in str(exc.value)
    with pytest.raises(FileNotFoundError, match="robot checkpoint .*missing.pt' does not exist"):
        load_data(tmp_path / "missing.pt", FORMAT)


def test_resume_files_hold_only_tensors_and_plain_data(finished):
    for run in ("robot", "crowd"):
        assert torch.serialization.get_unsafe_globals_in_checkpoint(finished[run] / "resume.pt") == []
    st = load_data(finished["robot"] / "resume.pt", RESUME_FORMAT)
    assert st["format"] == RESUME_FORMAT and isinstance(st["buffer"]["obs"], torch.Tensor)


def test_a_resume_file_from_before_tensors_still_resumes(robot_run, finished, tmp_path):
    """Old resume.pt files hold numpy arrays and no format; they load through the numpy
    allow-list and the run goes on as one from a new file does."""
    new = tmp_path / "new"
    shutil.copytree(robot_run, new)
    path = robot_run / "resume.pt"
    st = torch.load(path, weights_only=True)
    del st["format"], st["version"]
    st["buffer"] = {k: v.numpy() if isinstance(v, torch.Tensor) else v for k, v in st["buffer"].items()}
    torch.save(st, path)
    assert "numpy.ndarray" in torch.serialization.get_unsafe_globals_in_checkpoint(path)
    old = load_data(path, RESUME_FORMAT)
    assert isinstance(old["buffer"]["obs"], np.ndarray)
    train(_tiny(robot_run, finished["scenario"], episodes=6, resume=True))
    train(_tiny(new, finished["scenario"], episodes=6, resume=True))
    a = checkpoint.load_checkpoint(robot_run / "last.pt").learner.q.state_dict()
    b = checkpoint.load_checkpoint(new / "last.pt").learner.q.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)


# --- one line per user error -----------------------------------------------------------------


def test_train_out_naming_a_file(finished, tmp_path, capsys):
    from crowdnav_mz.train import main

    target = tmp_path / "notes.txt"
    target.write_text("mine")
    _exits_with_error(main, _tiny_argv(finished["scenario"], target), capsys,
                      "notes.txt", "is a file, not a directory")
    _exits_with_error(main, _tiny_argv(finished["scenario"], target / "run"), capsys,
                      "cannot create output directory", "notes.txt")
    assert target.read_text() == "mine"


def test_train_humans_out_naming_a_file(tmp_path, capsys):
    target = tmp_path / "notes.txt"
    target.write_text("mine")
    _exits_with_error(train_humans.main, ["--out", str(target), "--updates", "1", "--no-progress"],
                      capsys, "notes.txt", "is a file, not a directory")


@pytest.mark.parametrize("bad", ["truncated", "robot checkpoint", "crowd resume"])
def test_train_resume_with_a_truncated_or_foreign_resume_file(robot_run, finished, capsys, bad):
    from crowdnav_mz.train import main

    resume = robot_run / "resume.pt"
    if bad == "truncated":
        blob = resume.read_bytes()
        resume.write_bytes(blob[: len(blob) // 3])
        needle = "truncated or corrupt"
    elif bad == "robot checkpoint":
        shutil.copy(robot_run / "last.pt", resume)
        needle = "is a robot checkpoint, not a robot training run's resume.pt"
    else:
        shutil.copy(finished["crowd"] / "resume.pt", resume)
        needle = "is a crowd training run's resume.pt"
    _exits_with_error(main, _tiny_argv(finished["scenario"], robot_run, episodes=6) + ["--resume"],
                      capsys, str(resume), needle)


def test_train_humans_resume_with_a_robot_resume_file(finished, tmp_path, capsys):
    out = tmp_path / "crowd"
    shutil.copytree(finished["crowd"], out)
    shutil.copy(finished["robot"] / "resume.pt", out / "resume.pt")
    with pytest.raises(ValueError, match="is a robot training run's resume.pt, not a crowd"):
        train_humans.train(_crowd_opts(out, updates=3, resume=True))


def test_resuming_with_fewer_episodes_than_trained_is_an_error_naming_both(robot_run, finished, capsys):
    from crowdnav_mz.train import main

    before = (robot_run / "train.csv").read_text()
    _exits_with_error(main, _tiny_argv(finished["scenario"], robot_run, episodes=2) + ["--resume"],
                      capsys, "--episodes 2 is fewer than the 4 episodes")
    assert (robot_run / "train.csv").read_text() == before
    assert main(_tiny_argv(finished["scenario"], robot_run, episodes=4) + ["--resume"]) == 0
    assert "already trained its 4 episodes; nothing to do" in capsys.readouterr().err


def test_resuming_a_crowd_run_with_fewer_updates_is_an_error(finished, tmp_path):
    out = tmp_path / "crowd"
    shutil.copytree(finished["crowd"], out)
    with pytest.raises(ValueError, match="--updates 1 is fewer than the 2 updates"):
        train_humans.train(_crowd_opts(out, updates=1, resume=True))


def test_evaluate_negative_first_seed(capsys):
    from crowdnav_mz.evaluate import main

    _exits_with_error(main, ["--first-seed", "-1", "--episodes", "1", "--no-progress"], capsys,
                      "--first-seed must be >= 0", "-1")


def test_evaluate_refuses_two_robots_instead_of_ignoring_one(capsys):
    from crowdnav_mz.evaluate import main

    _exits_with_error(main, ["--pretrained", "hyp2nav-e2-simple", "--robot", "orca", "--episodes",
                             "1", "--no-progress"], capsys, "give one of --robot, --checkpoint")


def test_evaluate_humans_that_are_not_a_crowd_model(capsys):
    from crowdnav_mz.evaluate import main

    msg = _exits_with_error(main, ["--humans", "collections:OrderedDict", "--episodes", "1",
                                   "--no-progress"], capsys, "collections:OrderedDict",
                            "is not a crowd model")
    assert "reset(seed)" in msg and "act(obs)" in msg
    _exits_with_error(main, ["--humans", "os:getcwd", "--episodes", "1", "--no-progress"], capsys,
                      "os:getcwd", "not a class")
    _exits_with_error(main, ["--robot", "collections:OrderedDict", "--episodes", "1",
                             "--no-progress"], capsys, "is not a robot agent")


def test_the_plugin_loader_checks_the_protocol_before_building():
    from crowdnav_mz import policies

    with pytest.raises(ValueError, match=r"OrderedDict is not a crowd model: it has no reset\(seed\)"
                                         r" and no act\(obs\) method"):
        policies.resolve("collections:OrderedDict")
    with pytest.raises(ValueError, match="crowd policy 'orca': got an unexpected keyword argument 'speed'"):
        policies.make("orca", speed=2.0)


def test_humans_checkpoint_that_is_not_a_crowd_checkpoint(finished, capsys):
    from crowdnav_mz.evaluate import main

    last = finished["robot"] / "last.pt"
    _exits_with_error(main, ["--humans", "learned", "--humans-checkpoint", str(last),
                             "--episodes", "1", "--no-progress"], capsys,
                      str(last), "is a robot checkpoint, not a learned-crowd checkpoint")


def test_render_before_reset_says_so():
    import crowdnav_mz

    env = crowdnav_mz.parallel_env("simple", render_mode="rgb_array")
    with pytest.raises(RuntimeError, match=r"call reset\(\) before render\(\)"):
        env.render()
    env.reset(seed=0)
    assert env.render().shape[2] == 3


def test_other_commands_report_bad_paths_in_one_line(finished, tmp_path, capsys):
    from crowdnav_mz.analyze import main as analyze_main
    from crowdnav_mz.plot import main as plot_main
    from crowdnav_mz.pretrained import main as pretrained_main
    from crowdnav_mz.study import main as study_main

    a_file = tmp_path / "a_file"
    a_file.write_text("")
    _exits_with_error(plot_main, [str(finished["robot"]), "--out", str(a_file / "p.png")], capsys,
                      "cannot write", "p.png")
    _exits_with_error(analyze_main, ["bonus", "--resume", str(tmp_path / "none.pt")], capsys,
                      "none.pt' does not exist")
    _exits_with_error(study_main, ["embedding", str(finished["robot"]), "--first-seed", "-1"],
                      capsys, "--first-seed must be >= 0")
    _exits_with_error(pretrained_main, ["export", str(finished["robot"]), "x", "--out-dir",
                                        str(a_file)], capsys, "cannot write", "x.pt")


# --- full disk -------------------------------------------------------------------------------


def test_save_torch_atomic_on_a_full_disk_names_the_path_and_leaves_no_temporary(tmp_path):
    """A real failed write: the file-size limit stands in for a full disk (torch.save then
    raises its own RuntimeError, as on a full disk)."""
    target = tmp_path / "resume.pt"
    save_torch_atomic({"a": torch.zeros(2)}, target)
    old_limit = resource.getrlimit(resource.RLIMIT_FSIZE)
    old_handler = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    try:
        resource.setrlimit(resource.RLIMIT_FSIZE, (4096, old_limit[1]))
        with pytest.raises(CheckpointWriteError,
                           match=r"cannot write '.*resume.pt' \(is the disk full\?\)") as exc:
            save_torch_atomic({"a": torch.zeros(100_000)}, target)
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, old_limit)
        signal.signal(signal.SIGXFSZ, old_handler)
    assert isinstance(exc.value, OSError) and "\n" not in str(exc.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["resume.pt"]
    assert torch.equal(torch.load(target, weights_only=True)["a"], torch.zeros(2))  # intact


def test_train_on_a_full_disk_is_one_line(finished, tmp_path, capsys, monkeypatch):
    from crowdnav_mz.train import main

    real_save = torch.save

    def full_disk(obj, f, *args, **kwargs):
        name = Path(getattr(f, "name", f)).name
        if name.endswith(".tmp") and name.startswith(".resume.pt."):
            f.write(b"partial")
            raise RuntimeError("[enforce fail at inline_container.cc:672] . PytorchStreamWriter"
                               " failed writing file data/3: file write failed\nbasic_ios::clear:"
                               " iostream error")
        return real_save(obj, f, *args, **kwargs)

    monkeypatch.setattr(torch, "save", full_disk)
    out = tmp_path / "run"
    _exits_with_error(main, _tiny_argv(finished["scenario"], out), capsys,
                      "cannot write", "resume.pt", "is the disk full?")
    assert not list(out.glob("*.tmp")) and not (out / "resume.pt").exists()


# --- leftovers of a killed run ---------------------------------------------------------------


def test_resume_removes_stale_temporary_files(robot_run, finished):
    stale = [robot_run / "resume.ptk1l2m3n4.tmp", robot_run / ".train.csv.abc123.tmp",
             robot_run / "tb" / ".events.out.tfevents.1.host.1.from0.xyz.tmp"]
    for p in stale:
        p.write_bytes(b"half a file")
    train(_tiny(robot_run, finished["scenario"], episodes=6, resume=True))
    assert not any(p.exists() for p in stale)
    assert not list(robot_run.rglob("*.tmp"))


def _shown(tb_dir, tag) -> list[tuple[int, float]]:
    """``(step, value)`` of ``tag`` as TensorBoard shows ``tb_dir`` (every event file in name
    order, purges applied)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    accumulator = EventAccumulator(str(tb_dir))
    accumulator.Reload()
    if tag not in accumulator.Tags()["scalars"]:
        return []
    return [(e.step, e.value) for e in accumulator.Scalars(tag)]


def test_a_resumed_run_logs_each_tensorboard_step_once(robot_run, finished):
    """Killed after episode 7 with the last checkpoint at 4: the killed run's event file holds
    episodes 5 to 7; the resumed run logs 5 and 6 again, and TensorBoard shows each step once,
    with the values of train.csv, and nothing of the killed run after the checkpoint."""
    with TensorBoardWriter(robot_run / "tb", filename_suffix=".killed") as killed:
        for step in (5, 6, 7):
            killed.add_scalars({"charts/return": 99.0, "val/success_rate": 99.0}, step)
    files = {p.name: p.stat().st_size for p in (robot_run / "tb").iterdir()}
    train(_tiny(robot_run, finished["scenario"], episodes=6, resume=True))
    returns = [float(np.float32(r["return"])) for r in _csv_rows(robot_run / "train.csv")]
    assert _shown(robot_run / "tb", "charts/return") == list(zip(range(1, 7), returns))
    assert [step for step, _ in _shown(robot_run / "tb", "val/success_rate")] == [2, 4, 6]
    assert all((robot_run / "tb" / name).stat().st_size == size for name, size in files.items())


def test_a_resumed_crowd_run_logs_each_tensorboard_step_once(finished, tmp_path):
    out = tmp_path / "crowd"
    shutil.copytree(finished["crowd"], out)
    with TensorBoardWriter(out / "tb", filename_suffix=".killed") as w:   # a killed run's update 3
        w.add_scalars({"charts/goal_rate": 99.0}, 3)
    train_humans.train(_crowd_opts(out, updates=3, resume=True))
    shown = _shown(out / "tb", "charts/goal_rate")
    assert [step for step, _ in shown] == [1, 2, 3] and shown[-1][1] != 99.0
    assert len(list((out / "tb").glob("*.killed"))) == 1          # kept, not rewritten


def _csv_rows(path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))
