"""Multi-seed training sweeps on Ray Tune: ``python -m crowdnav_mz.sweep --scenario complex --seeds 0-4 --grid embedding_dim=2,8,128 --agent hyp2nav,sgd3qn``.

A sweep is a grid of ``python -m crowdnav_mz.train`` runs, one Ray Tune trial each: every
combination of the ``--grid KEY=V1,V2,…`` axes (``KEY`` a trainer option, ``embedding_dim`` or
``embedding-dim``; a switch takes ``true`` / ``false``; an option of two values takes them space
separated, ``--grid "intrinsic_fade=500 1000,3000 6000"``) times every seed of ``--seeds`` (``0-4``,
``0,3,7``, ``0-2,9``). ``--agent a,b`` is the axis ``--grid agent=a,b``. Every other argument is a
trainer option given to every trial as it is (``--episodes 2000 --timeouts terminal``; see
``python -m crowdnav_mz.train --help``), except ``--seed``, ``--out`` and ``--resume``, which the
sweep sets.

Each trial is the trainer itself, with its checkpoints, logs and resume, in
``OUT/trials/<name>/`` (``<name>``: the grid's values and the seed, ``agent=sgd3qn,seed=3``), and
then, unless ``--test-episodes 0``, an evaluation of its ``best.pt`` on ``--test-episodes`` test
episodes of each of its scenarios (:func:`crowdnav_mz.evaluation.evaluate`), written to the
trial's ``result.json``. A trial takes ``--cpus-per-trial`` of Ray's CPUs (default 1; give the
trainer ``--threads`` to match).

Killed and started again with the same command, a sweep goes on: Tune restores its experiment
from ``OUT/tune``, finished trials are not run again, and the others resume from their trainer
checkpoints (``--resume``), so each trial's ``train.csv`` is the one an uninterrupted sweep writes
(timing columns aside). A sweep directory started with other trials is refused. A trial that
fails is run again (resuming) up to ``--retries`` times; one that still fails is named at the end
and the command exits with status 1.

It ends with a table of test success over training seeds for each setting of the grid (mean, 95 %
Student-t interval across seeds, and each seed's figure), printed and written to
``OUT/sweep.json`` and ``OUT/sweep.md``. Without test episodes the figure is the best validation
success of the run.

``--ray`` alone starts a local Ray instance (``--ray-cpus`` CPUs, default all of this machine's);
``--ray auto`` or ``--ray ray://host:port`` joins a cluster, whose nodes must all see ``--out`` (a
shared file system) and have the suite installed. Ray is the optional extra ``pip install -e
".[ray]"``. ``docs/cluster.md`` prices the paper's grid on a cluster.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import sys
from pathlib import Path
from typing import Any

from crowdnav_mz.cli import USER_ERRORS, CommandParser, fail
from crowdnav_mz.cluster import LOCAL, add_ray_options, ray_option_error, ray_session
from crowdnav_mz.files import write_atomically, write_json_atomic

PROG = "python -m crowdnav_mz.sweep"
SET_BY_SWEEP = ("seed", "out", "resume")
SPEC_FILE = "sweep-spec.json"
RESULT_FILE = "result.json"
TIMING = ("act_s", "learn_s", "wall_s")
"""Columns of ``train.csv`` that measure time, the only ones that differ between two runs."""


def parse_seeds(text: str) -> list[int]:
    """``0-4`` → 0…4, ``0,3,7``, ``0-2,9``: distinct non-negative seeds, in the order given."""
    seeds: list[int] = []
    for part in str(text).split(","):
        part = part.strip()
        try:
            if "-" in part:
                a, b = (int(x) for x in part.split("-", 1))
                if b < a:
                    raise ValueError
                seeds.extend(range(a, b + 1))
            else:
                seeds.append(int(part))
        except ValueError:
            raise ValueError(f"--seeds {text!r}: {part!r} is not a seed or a range a-b (a <= b)") from None
    if any(s < 0 for s in seeds):
        raise ValueError(f"--seeds {text!r}: seeds are non-negative")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"--seeds {text!r} names a seed twice")
    return seeds


def _trainer_fields() -> set[str]:
    from crowdnav_mz.robot_training import Options

    return {f.name for f in dataclasses.fields(Options) if "option" in f.metadata}


def parse_grid(items: list[str]) -> list[tuple[str, list[tuple[str, list[str]]]]]:
    """``KEY=V1,V2`` items as ``(field, [(value, its trainer argv tokens), …])``, in the order given."""
    from crowdnav_mz.cli import option_tokens
    from crowdnav_mz.robot_training import Options

    fields = _trainer_fields()
    axes: list[tuple[str, list[list[str]]]] = []
    for item in items:
        key, sep, values = item.partition("=")
        name = key.strip().replace("-", "_")
        if not sep or not values.strip():
            raise ValueError(f"--grid {item!r}: give KEY=V1,V2,… (a trainer option and its values)")
        if name in SET_BY_SWEEP:
            raise ValueError(f"--grid {item!r}: the sweep sets --{name} itself"
                             + (" (use --seeds)" if name == "seed" else ""))
        if name not in fields:
            raise ValueError(f"--grid {item!r}: {key.strip()!r} is not an option of"
                             " python -m crowdnav_mz.train")
        if name in (a for a, _ in axes):
            raise ValueError(f"--grid names {name} twice")
        tokens = []
        for v in values.split(","):
            v = v.strip()
            if not v:
                raise ValueError(f"--grid {item!r} has an empty value")
            try:
                tokens.append((v, option_tokens(Options, name, v)))
            except ValueError as exc:
                raise ValueError(f"--grid {item!r}: {exc}") from None
        if len({tuple(t) for _, t in tokens}) != len(tokens):
            raise ValueError(f"--grid {item!r} names a value twice")
        axes.append((name, tokens))
    return axes


def trial_name(setting: dict[str, str], seed: int) -> str:
    parts = [f"{k}={v}" for k, v in setting.items()] + [f"seed={seed}"]
    name = ",".join(parts)
    return "".join(c if c.isalnum() or c in "=,.-_+" else "_" for c in name)


@dataclasses.dataclass
class Sweep:
    """The trials of a sweep: each a name, its grid setting, its seed and its trainer argv."""
    out: Path
    trials: list[dict[str, Any]]
    test_episodes: int

    def spec(self) -> dict[str, Any]:
        return {"format": "crowdnav-mz/sweep", "test_episodes": self.test_episodes,
                "trials": [{k: t[k] for k in ("name", "setting", "seed", "argv")} for t in self.trials]}


def build(out: str | Path, seeds: list[int], axes: list[tuple[str, list[tuple[str, list[str]]]]],
          fixed: list[str], test_episodes: int) -> Sweep:
    """The sweep's trials, each trainer argv checked by the trainer's own parser and checks."""
    from crowdnav_mz.robot_training import check_options

    for token in fixed:
        name = token[2:].split("=", 1)[0].replace("-", "_") if token.startswith("--") else None
        if name in SET_BY_SWEEP:
            raise ValueError(f"{token}: the sweep sets --{name} itself"
                             + (" (use --seeds)" if name == "seed" else " (see --out of the sweep)"
                                if name == "out" else " (start the same sweep again to go on)"))
    if isinstance(test_episodes, bool) or not isinstance(test_episodes, int) or test_episodes < 0:
        raise ValueError(f"--test-episodes must be a non-negative integer, got {test_episodes!r}")
    out = Path(out).resolve()
    trials = []
    for values in itertools.product(*(tokens for _, tokens in axes)):
        setting = {name: value for (name, _), (value, _) in zip(axes, values)}
        for seed in seeds:
            name = trial_name(setting, seed)
            argv = [*fixed, *itertools.chain.from_iterable(t for _, t in values), "--seed", str(seed),
                    "--out", str(out / "trials" / name), "--resume", "--no-progress"]
            check_options(trainer_options(argv))
            trials.append({"name": name, "setting": setting, "seed": seed, "argv": argv})
    return Sweep(out, trials, test_episodes)


class _TrainerParser(CommandParser):
    """The trainer's parser, whose errors are exceptions (a trial's argv checked up front)."""

    def error(self, message: str):
        raise ValueError(" ".join(str(message).split()))


def trainer_options(argv: list[str]):
    """The trainer's :class:`~crowdnav_mz.robot_training.Options` of a trial's ``argv``."""
    from crowdnav_mz.cli import add_options, options_from_args
    from crowdnav_mz.robot_training import Options

    parser = _TrainerParser(prog="python -m crowdnav_mz.train", add_help=False)
    add_options(parser, Options)
    return options_from_args(Options, parser.parse_args(argv))


def run_trial(config: dict[str, Any]) -> dict[str, Any]:
    """One trial (Tune's trainable calls it): train, or resume, then test ``best.pt``; the result
    is written to the trial's ``result.json`` and reported to Tune when Tune runs it. A trial
    whose ``result.json`` is there already (Tune's state saved before it ended) returns that."""
    from crowdnav_mz.agents.checkpoint import load_robot
    from crowdnav_mz.evaluation import evaluate
    from crowdnav_mz.robot_training import scenario_names, train

    o = trainer_options(config["argv"])
    done = Path(o.out) / RESULT_FILE
    if done.is_file():            # finished before the sweep was stopped: not run again
        result = json.loads(done.read_text())
        if result.get("argv") == config["argv"] and result.get("test_episodes") == config["test_episodes"]:
            return result
    summary = train(o)
    result: dict[str, Any] = {"name": config["name"], "setting": config["setting"],
                              "seed": config["seed"], "argv": config["argv"],
                              "test_episodes": config["test_episodes"], "train": summary, "test": {}}
    best = Path(o.out) / "best.pt"
    if config["test_episodes"] and best.is_file():
        robot = load_robot(best, threads=1)
        for name in scenario_names(o.scenario):
            s = evaluate(robot, name, o.humans, config["test_episodes"], progress=False)["summary"]
            result["test"][name] = {k: s[k] for k in ("episodes", "success_rate", "collision_rate",
                                                      "timeout_rate", "navigation_time_s",
                                                      "average_return")}
    result["success_rate"] = (sum(t["success_rate"] for t in result["test"].values()) / len(result["test"])
                              if result["test"] else _best_validation_success(Path(o.out)))
    write_json_atomic(Path(o.out) / RESULT_FILE, result)
    return result


def _best_validation_success(out: Path) -> float | None:
    import csv

    path = out / "validation.csv"
    if not path.is_file():
        return None
    rows = [r for r in csv.DictReader(path.open()) if r.get("best") == "True"]
    return float(rows[-1]["success_rate"]) if rows else None


def _tune_trainable(config: dict[str, Any]) -> None:
    from ray import tune

    result = run_trial(config["trial"])
    tune.report({"success_rate": result["success_rate"], "name": result["name"]})


def run(sweep: Sweep, cpus_per_trial: int = 1, retries: int = 2,
        verbose: int = 1) -> tuple[list[dict[str, Any]], list[str]]:
    """Run (or go on with) the sweep on the Ray session this process holds: the results of the
    trials that finished, and the names of those that did not."""
    from ray import tune

    sweep.out.mkdir(parents=True, exist_ok=True)
    spec_path = sweep.out / SPEC_FILE
    spec = sweep.spec()
    if spec_path.is_file():
        if json.loads(spec_path.read_text()) != spec:
            raise ValueError(f"{str(sweep.out)!r} holds a sweep of other trials (its {SPEC_FILE});"
                             " give another --out, or the command that started it")
    else:
        write_json_atomic(spec_path, spec)
    trainable = tune.with_resources(_tune_trainable, {"cpu": cpus_per_trial})
    param_space = {"trial": tune.grid_search([{**t, "test_episodes": sweep.test_episodes}
                                              for t in sweep.trials])}
    path = sweep.out / "tune"
    if tune.Tuner.can_restore(str(path)):
        tuner = tune.Tuner.restore(str(path), trainable, resume_unfinished=True,
                                   resume_errored=True, param_space=param_space)
    else:
        tuner = tune.Tuner(trainable, param_space=param_space,
                           run_config=tune.RunConfig(
                               name="tune", storage_path=str(sweep.out), verbose=verbose,
                               failure_config=tune.FailureConfig(max_failures=retries)))
    tuner.fit()
    results, missing = [], []
    for t in sweep.trials:
        f = sweep.out / "trials" / t["name"] / RESULT_FILE
        if f.is_file():
            results.append(json.loads(f.read_text()))
        else:
            missing.append(t["name"])
    return results, missing


def table(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Success over training seeds for each setting: mean, 95 % t-interval across seeds, each seed's."""
    from scipy import stats

    groups: dict[str, list[dict[str, Any]]] = {}
    for r in results:
        groups.setdefault(json.dumps(r["setting"]), []).append(r)
    rows = []
    for key, rs in groups.items():
        rs = sorted(rs, key=lambda r: r["seed"])
        xs = [r["success_rate"] for r in rs if r["success_rate"] is not None]
        mean = sum(xs) / len(xs) if xs else math.nan
        if len(xs) >= 2:
            sd = stats.tstd(xs)
            lo, hi = ((mean, mean) if sd == 0 else
                      stats.t.interval(0.95, len(xs) - 1, loc=mean, scale=sd / math.sqrt(len(xs))))
            ci = [max(0.0, float(lo)), min(1.0, float(hi))]
        else:
            ci = None
        rows.append({"setting": json.loads(key), "seeds": [r["seed"] for r in rs],
                     "success_rate": [r["success_rate"] for r in rs], "mean": mean, "ci95": ci})
    return rows


def format_table(rows: list[dict[str, Any]], tested: bool) -> str:
    what = "test success" if tested else "best validation success"
    head = ["setting", "seeds", f"{what} % mean [95 % CI over seeds]", "each seed %"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        setting = ", ".join(f"{k}={v}" for k, v in r["setting"].items()) or "(one setting)"
        ci = "" if r["ci95"] is None else f" [{100 * r['ci95'][0]:.1f}, {100 * r['ci95'][1]:.1f}]"
        each = " / ".join("–" if x is None else f"{100 * x:.1f}" for x in r["success_rate"])
        lines.append(f"| {setting} | {len(r['seeds'])} | {100 * r['mean']:.1f}{ci} | {each} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = CommandParser(prog=PROG, description=__doc__.split("\n")[0],
                      epilog="Every other argument is a trainer option given to every trial"
                             " (python -m crowdnav_mz.train --help).")
    p.add_argument("--seeds", default="0", help="training seeds: 0-4, 0,3,7 or 0-2,9 (default 0)")
    p.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2",
                   help="an axis of the grid: a trainer option and its values; repeat for more")
    p.add_argument("--agent", default=None,
                   help="the trainer's --agent; several, comma-separated, are an axis of the grid")
    p.add_argument("--out", default=None, help="sweep directory (default runs/sweep-<scenario>)")
    p.add_argument("--test-episodes", type=int, default=1000,
                   help="test episodes of each trial's best.pt on each of its scenarios (default"
                        " 1000; 0: report the best validation success instead)")
    p.add_argument("--cpus-per-trial", type=int, default=1, help="Ray CPUs each trial takes")
    p.add_argument("--retries", type=int, default=2, help="times a failed trial is run again")
    add_ray_options(p, default=LOCAL, what="the trials")
    args, fixed = p.parse_known_args(argv)
    try:
        if args.cpus_per_trial < 1:
            raise ValueError(f"--cpus-per-trial must be a positive integer, got {args.cpus_per_trial}")
        if args.retries < 0:
            raise ValueError(f"--retries must be >= 0, got {args.retries}")
        if ray_option_error(args.ray, args.ray_cpus):
            raise ValueError(ray_option_error(args.ray, args.ray_cpus))
        grid = list(args.grid)
        if args.agent is not None:
            if "," in args.agent:
                grid.insert(0, f"agent={args.agent}")
            else:
                fixed = ["--agent", args.agent, *fixed]
        axes = parse_grid(grid)
        scenario = _fixed_value(fixed, "--scenario") or "complex"
        out = args.out or f"runs/sweep-{scenario.replace(',', '+')}"
        sweep = build(out, parse_seeds(args.seeds), axes, fixed, args.test_episodes)
        print(f"sweep: {len(sweep.trials)} trials in {sweep.out}", file=sys.stderr)
        with ray_session(args.ray, args.ray_cpus):
            results, missing = run(sweep, args.cpus_per_trial, args.retries)
        rows = table(results)
        text = format_table(rows, tested=args.test_episodes > 0)
        print(text)
        write_json_atomic(sweep.out / "sweep.json", {"rows": rows, "missing": missing,
                                                     "test_episodes": args.test_episodes})
        write_atomically(sweep.out / "sweep.md", lambda f: f.write((text + "\n").encode("utf-8")))
        if missing:
            print(f"{PROG}: {len(missing)} trial(s) failed: {', '.join(missing)} (see"
                  f" {sweep.out / 'tune'}); run the same command again to retry them", file=sys.stderr)
            return 1
    except USER_ERRORS as exc:
        fail(p, exc)
    return 0


def _fixed_value(fixed: list[str], flag: str) -> str | None:
    for i, token in enumerate(fixed):
        if token == flag and i + 1 < len(fixed):
            return fixed[i + 1]
        if token.startswith(flag + "="):
            return token.split("=", 1)[1]
    return None


if __name__ == "__main__":
    raise SystemExit(main())
