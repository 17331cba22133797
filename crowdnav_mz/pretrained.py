"""Trained robots that ship with the suite: ``python -m crowdnav_mz.evaluate --pretrained NAME``.

Each shipped robot is a small checkpoint in ``crowdnav_mz/agents/pretrained/`` (the format of
:mod:`crowdnav_mz.agents.checkpoint`, without the curiosity module's weights: a robot acts with
its Q network and state predictor only) with a **manifest** inside: agent, embedding size,
curiosity, training scenario, crowd, episodes, seed, the training recipe's options, the
wall-clock of training up to the shipped checkpoint, the parameter count of the whole model as
trained (curiosity included — the paper's count), validation metrics, the commits that trained
it (one per resumed stretch of the run) and the shortest command that trains the run
(:func:`crowdnav_mz.robot_training.command_line`). ``manifest(name)`` reads it; ``available()``
lists the names; ``load(name)`` loads the robot (:mod:`crowdnav_mz.agents.shipped`,
:func:`crowdnav_mz.agents.checkpoint.load_robot`).

Export a training run's best checkpoint as a shipped robot (run from a checkout)::

    python -m crowdnav_mz.pretrained export runs/complex-e2 hyp2nav-e2-complex

``python -m crowdnav_mz.pretrained list`` prints the shipped robots and their manifests.
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

from crowdnav_mz.agents import shipped
from crowdnav_mz.agents.checkpoint import load_robot
from crowdnav_mz.agents.shipped import available, manifest, path
from crowdnav_mz.cli import USER_ERRORS, CommandParser, fail
from crowdnav_mz.datafiles import FORMAT, load_data, save_torch_atomic
from crowdnav_mz.robot_training import LEGACY_OPTIONS, command_line, saved_options

__all__ = ["available", "export", "load", "main", "manifest", "path"]

RECIPE = ("target_update_episodes", "batches_per_episode", "batch_size", "buffer_size", "lr",
          "validate_every", "val_episodes", "centre_intrinsic", "intrinsic_cap", "intrinsic_fade",
          "timeouts", "init", "step_penalty", "epsilon_floor", "discomfort",
          "discomfort_dist")
"""The options a manifest's ``recipe`` records (``init``: the robot a fine-tuned run started
from; its own training time is not in ``wall_clock_s``)."""


def load(name: str):
    """Shipped robot ``name`` as a :class:`~crowdnav_mz.agents.d3qn.D3QNRobot` (named ``name``)."""
    return load_robot(pretrained=name)


def _wall_clock_at(run_dir: Path, episode: int) -> tuple[float, int]:
    """Seconds of training (validation included) until ``episode``, from the run's train.csv,
    and the number of episodes the run has trained so far."""
    wall, last = None, 0
    with open(run_dir / "train.csv", newline="") as f:
        for row in csv.DictReader(f):
            last = int(row["episode"])
            if last == episode:
                wall = float(row["wall_s"])
    if wall is None:
        raise ValueError(f"{run_dir / 'train.csv'} has no row for episode {episode}")
    return wall, last


def export(run_dir: str | Path, name: str, checkpoint: str = "best.pt",
           out_dir: str | Path | None = None) -> Path:
    """Write ``run_dir/checkpoint`` as shipped robot ``name`` (slim, with a manifest)."""
    run_dir = Path(run_dir)
    shipped.check_name(name)
    src = run_dir / checkpoint
    if not src.is_file():
        raise FileNotFoundError(f"{src} does not exist")
    d = load_data(src, FORMAT)
    config_path = run_dir / "config.json"
    try:
        config = json.loads(config_path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{str(config_path)!r} is not a run's configuration (not JSON: {exc})") from None
    opts = {**LEGACY_OPTIONS, **config["options"]}
    episode = int(d["episode"])
    with open(run_dir / "validation.csv", newline="") as f:
        validations = [{k: int(v) if k == "episode" else (v == "True" if k == "best" else float(v))
                        for k, v in r.items()} for r in csv.DictReader(f)]
    wall, run_episodes = _wall_clock_at(run_dir, episode)
    m = {"name": name, "agent": d["model"]["agent"], "embedding_dim": d["model"]["embedding_dim"],
         "curiosity": d["model"]["curiosity"], "curvature": d["model"]["curvature"],
         "scenario": d["scenario"]["name"], "crowd": opts.get("humans") or d["scenario"]["crowd"]["policy"],
         "episodes": episode, "run_episodes": run_episodes, "seed": opts["seed"],
         "recipe": {k: opts[k] for k in RECIPE},
         "wall_clock_s": wall,
         "parameters": int(d["parameters"]["total"]),
         "validation": d["metrics"].get("validation", {}),
         "validation_curve": validations,
         "commits": config.get("commits", [{"commit": "unknown (run predates commit records)",
                                            "from_episode": 0}]),
         "command": command_line(saved_options(config["options"], episodes=run_episodes,
                                               out=str(run_dir)))}
    slim = dict(d)
    slim["networks"] = {**d["networks"], "curiosity": None}
    slim["metrics"] = {**d["metrics"], "manifest": m}
    out = Path(out_dir) if out_dir is not None else shipped.data_dir()
    target = out / f"{name}.pt"
    save_torch_atomic(slim, target)
    return target


def main(argv: list[str] | None = None) -> int:
    p = CommandParser(prog="python -m crowdnav_mz.pretrained",
                      description="List the shipped robots, or export a run as one.")
    sub = p.add_subparsers(dest="cmd", required=True)
    sub.add_parser("list", help="the shipped robots and their manifests")
    ex = sub.add_parser("export", help="write a run's checkpoint as a shipped robot")
    ex.add_argument("run_dir")
    ex.add_argument("name")
    ex.add_argument("--checkpoint", default="best.pt", help="which checkpoint of the run (default best.pt)")
    ex.add_argument("--out-dir", default=None, help="directory to write to (default: the package's)")
    a = p.parse_args(argv)
    if a.cmd == "list":
        try:
            manifests = {n: manifest(n) for n in available()}
        except USER_ERRORS as exc:
            fail(p, exc)
        for n, m in manifests.items():
            head = f"E={m['embedding_dim']}" if m["embedding_dim"] is not None else "dueling-128 head"
            print(f"{n}: {m['agent']} {head} curiosity={m['curiosity']} trained on"
                  f" {m['scenario']} ({m['crowd']}), {m['episodes']} episodes,"
                  f" {m['wall_clock_s'] / 60:.1f} min, {m['parameters']:,} parameters")
        return 0
    try:
        target = export(a.run_dir, a.name, a.checkpoint, a.out_dir)
    except USER_ERRORS as exc:
        fail(p, exc)
    print(f"wrote {target} ({target.stat().st_size / 1024:.0f} kB)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
