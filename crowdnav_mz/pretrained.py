"""Trained robots that ship with the suite: ``python -m crowdnav_mz.evaluate --pretrained NAME``.

Each shipped robot is a small checkpoint in ``crowdnav_mz/agents/pretrained/`` (the format of
:mod:`crowdnav_mz.agents.checkpoint`, without the curiosity module's weights: a robot acts with
its Q network and state predictor only) with a **manifest** inside: agent, embedding size,
curiosity, training scenario, crowd, episodes, seed, the training recipe's options, the
wall-clock of training up to the shipped checkpoint, the parameter count of the whole model as
trained (curiosity included — the paper's count), validation metrics and the commits that
trained it (one per resumed stretch of the run). ``manifest(name)`` reads it; ``available()`` lists the names.

Export a training run's best checkpoint as a shipped robot (run from a checkout)::

    python -m crowdnav_mz.pretrained export runs/complex-e2 hyp2nav-e2-complex

``python -m crowdnav_mz.pretrained list`` prints the shipped robots and their manifests.
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path
from typing import Any

from crowdnav_mz.runlog import CommandParser, USER_ERRORS, fail


def _data_dir() -> Path:
    from crowdnav_mz import agents

    return Path(agents.__file__).resolve().parent / "pretrained"


def available() -> list[str]:
    """Names of the shipped robots."""
    d = _data_dir()
    return sorted(p.stem for p in d.glob("*.pt")) if d.is_dir() else []


def path(name: str) -> Path:
    """The file of shipped robot ``name``; ``ValueError`` listing the names if there is none."""
    if not isinstance(name, str) or not name or "/" in name or name.startswith("."):
        raise ValueError(f"pretrained robot name must be a plain name, got {name!r}")
    p = _data_dir() / f"{name}.pt"
    if not p.is_file():
        names = ", ".join(available()) or "none"
        raise ValueError(f"no pretrained robot {name!r}; shipped: {names}")
    return p


def manifest(name: str) -> dict[str, Any]:
    """The manifest stored in shipped robot ``name``."""
    from crowdnav_mz.agents.checkpoint import FORMAT, load_data

    p = path(name)
    d = load_data(p, FORMAT)
    try:
        return dict(d["metrics"]["manifest"])
    except (KeyError, TypeError):
        raise ValueError(f"{str(p)!r}: a robot checkpoint without a manifest, not a shipped"
                         " robot") from None


def load(name: str):
    """Shipped robot ``name`` as a :class:`~crowdnav_mz.agents.d3qn.D3QNRobot`."""
    from crowdnav_mz.agents.d3qn import D3QNRobot

    robot = D3QNRobot.from_checkpoint(path(name))
    robot.name = name
    return robot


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
    from crowdnav_mz.agents.checkpoint import FORMAT, load_data, save_torch_atomic

    run_dir = Path(run_dir)
    if not name or "/" in name or name.startswith("."):
        raise ValueError(f"pretrained robot name must be a plain name, got {name!r}")
    src = run_dir / checkpoint
    if not src.is_file():
        raise FileNotFoundError(f"{src} does not exist")
    d = load_data(src, FORMAT)
    config_path = run_dir / "config.json"
    try:
        config = json.loads(config_path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{str(config_path)!r} is not a run's configuration (not JSON: {exc})") from None
    opts = config["options"]
    episode = int(d["episode"])
    with open(run_dir / "validation.csv", newline="") as f:
        validations = [{k: int(v) if k == "episode" else (v == "True" if k == "best" else float(v))
                        for k, v in r.items()} for r in csv.DictReader(f)]
    wall, run_episodes = _wall_clock_at(run_dir, episode)
    m = {"name": name, "agent": d["model"]["agent"], "embedding_dim": d["model"]["embedding_dim"],
         "curiosity": d["model"]["curiosity"], "curvature": d["model"]["curvature"],
         "scenario": d["scenario"]["name"], "crowd": opts.get("humans") or d["scenario"]["crowd"]["policy"],
         "episodes": episode, "run_episodes": run_episodes, "seed": opts["seed"],
         "recipe": {k: opts[k] for k in ("target_update_episodes", "batches_per_episode", "batch_size",
                                         "buffer_size", "lr", "validate_every", "val_episodes",
                                         ) if k in opts}
                   | {"centre_intrinsic": bool(opts.get("centre_intrinsic", False)),
                      "intrinsic_cap": opts.get("intrinsic_cap"),
                      "intrinsic_fade": opts.get("intrinsic_fade"),
                      "timeouts": opts.get("timeouts", "truncate")},
         "wall_clock_s": wall,
         "parameters": int(d["parameters"]["total"]),
         "validation": d["metrics"].get("validation", {}),
         "validation_curve": validations,
         "commits": config.get("commits", [{"commit": "unknown (run predates commit records)",
                                            "from_episode": 0}]),
         "command": _command(opts, run_dir, run_episodes)}
    slim = dict(d)
    slim["networks"] = {**d["networks"], "curiosity": None}
    slim["metrics"] = {**d["metrics"], "manifest": m}
    out = Path(out_dir) if out_dir is not None else _data_dir()
    target = out / f"{name}.pt"
    save_torch_atomic(slim, target)
    return target


def _command(opts: dict[str, Any], run_dir: Path, episodes: int) -> str:
    parts = ["python -m crowdnav_mz.train", f"--scenario {opts['scenario']}", f"--agent {opts['agent']}"]
    if opts.get("embedding_dim") is not None:
        parts.append(f"--embedding-dim {opts['embedding_dim']}")
    parts.append(f"--curiosity {opts['curiosity']}")
    if opts.get("humans"):
        parts.append(f"--humans {opts['humans']}")
    parts += [f"--episodes {episodes}", f"--seed {opts['seed']}", f"--target-update {opts['target_update_episodes']}",
              f"--validate-every {opts['validate_every']}"]
    if not opts.get("centre_intrinsic", False):     # runs from before the option trained raw
        parts.append("--no-centre-intrinsic")
    if opts.get("timeouts", "truncate") != "truncate":
        parts.append(f"--timeouts {opts['timeouts']}")
    if opts.get("intrinsic_cap") is not None:
        parts.append(f"--intrinsic-cap {opts['intrinsic_cap']}")
    from crowdnav_mz.train import Options

    fade = opts.get("intrinsic_fade")
    if fade is None:                                # the fade is the default since it was measured
        parts.append("--no-intrinsic-fade")
    elif tuple(fade) != Options.intrinsic_fade:
        parts.append(f"--intrinsic-fade {fade[0]} {fade[1]}")
    parts.append(f"--out {run_dir}")
    return " ".join(parts)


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
