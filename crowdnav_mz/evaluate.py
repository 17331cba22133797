"""Evaluate a robot on test episodes: ``python -m crowdnav_mz.evaluate --robot orca --scenario complex``.

Runs ``--episodes`` episodes of the robot ``--robot`` (or a trained one, ``--checkpoint PATH``)
on the *test* split (seeds ``--first-seed …``; the train and validation splits draw from other
streams, see :mod:`crowdnav_mz.env`), with the crowd model ``--humans`` (default: the
scenario's), and prints the metrics of SPEC section 6 (:mod:`crowdnav_mz.metrics`): success / collision / timeout rates with 95 % intervals,
navigation time, average return and discomfort — and the social-navigation metrics of Francis
et al. (2023): path length, minimum distance to a human, time in personal space, mean absolute
jerk and minimum time to collision (:func:`crowdnav_mz.metrics.social_metrics`). ``--json PATH``
also writes them, with the per-episode records (each with its social metrics) when
``--per-episode`` is given.

``--pretrained NAME`` evaluates a robot that ships with the suite (:mod:`crowdnav_mz.pretrained`);
``--paper-tables`` re-evaluates all of them and the ORCA robot on the paper's test scenarios and
prints its tables beside ours (:mod:`crowdnav_mz.paper`; ``--markdown PATH`` for the README).

``--workers N`` runs blocks of episodes in N spawned processes with identical results.

``--humans learned`` is the crowd model trained by ``python -m crowdnav_mz.train_humans`` that
ships with the suite; ``--humans-checkpoint PATH`` swaps in another ``train_humans`` checkpoint.
``--humans orca,social_force,…`` (comma-separated) evaluates the same robot against each crowd
model on the same test seeds and prints one table row per model — how a robot trained with one
crowd fares against the others; ``--json`` then holds one summary per model.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from crowdnav_mz import metrics
from crowdnav_mz.files import write_atomically
from crowdnav_mz.runlog import CommandParser, USER_ERRORS, fail
from crowdnav_mz.scenario import load_scenario
from crowdnav_mz.wrappers import RobotEnv

ROBOTS = {"orca": "crowdnav_mz.agents.orca_robot:ORCARobot"}


ROBOT_METHODS = ("reset(seed)", "act(obs)")
"""What a robot agent must have (``bind(env)`` is optional)."""


def make_robot(name: str, **params: Any):
    """A robot agent by name (``orca``) or ``"module:Class"``: a class with ``reset(seed)`` and
    ``act(obs)``, else ``ValueError`` saying what is missing."""
    from crowdnav_mz.policies import load_object, missing_methods

    target = ROBOTS.get(name, name)
    if ":" not in target:
        raise ValueError(f"unknown robot {name!r}; available: {', '.join(sorted(ROBOTS))}"
                         " (or 'package.module:Class')")
    cls = load_object(target, "robot")
    if not isinstance(cls, type):
        raise ValueError(f"robot {name!r} is a {type(cls).__name__}, not a class")
    missing = missing_methods(cls, ROBOT_METHODS)
    if missing:
        raise ValueError(f"robot {name!r}: {cls.__module__}.{cls.__qualname__} is not a robot agent:"
                         f" it has no {' and no '.join(missing)} method")
    return cls(**params)


def run_episodes(robot: Any, scenario: Any = "complex", humans: Any = None, episodes: int = 100,
                 first_seed: int = 0, split: str = "test", progress: bool = True,
                 workers: int = 1, **overrides: Any) -> list[metrics.EpisodeRecord]:
    """Run ``episodes`` episodes of ``robot`` (seeds ``first_seed …``) and return their records.

    ``workers > 1`` runs blocks of episodes in that many processes (spawned; the robot and the
    crowd model are pickled to them, one torch thread each). Every episode depends only on its
    seed, so the records are the same, in the same order, whatever the number of workers (tested).
    """
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be an integer >= 1, got {episodes!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if isinstance(first_seed, bool) or not isinstance(first_seed, int) or first_seed < 0:
        raise ValueError(f"first_seed must be a non-negative integer, got {first_seed!r}")
    seeds = list(range(first_seed, first_seed + episodes))
    name = load_scenario(scenario, **overrides).name
    bar = progress_bar(episodes, progress, f"eval {name}")
    counts = {e: 0 for e in metrics.EVENTS}
    records: list[metrics.EpisodeRecord] = []

    def done(recs: list[metrics.EpisodeRecord]) -> None:
        records.extend(recs)
        for r in recs:
            counts[r.event] += 1
        if bar is not None:
            bar.update(len(recs))
            bar.set_postfix(success=f"{counts['success'] / len(records):.3f}",
                            collision=f"{counts['collision'] / len(records):.3f}")

    try:
        if workers == 1:
            env = _episode_env(robot, scenario, humans, split, overrides)
            try:
                for seed in seeds:
                    done([_run_episode(env, robot, seed)])
            finally:
                env.close()
        else:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            if getattr(robot, "compiled", False) or getattr(getattr(robot, "learner", None),
                                                            "compiled", False):
                raise ValueError("a compiled robot cannot be sent to worker processes; evaluate"
                                 " it without --compile, or with --workers 1")
            size = max(1, min(25, -(-episodes // (4 * workers))))
            blocks = [seeds[k:k + size] for k in range(0, episodes, size)]
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(workers, mp_context=ctx) as pool:
                futures = [pool.submit(_run_block, robot, scenario, humans, split, overrides, b)
                           for b in blocks]
                for f in futures:                      # in seed order
                    done(f.result())
    finally:
        if bar is not None:
            bar.close()
    return records


def _episode_env(robot: Any, scenario: Any, humans: Any, split: str, overrides: dict) -> RobotEnv:
    overrides = dict(overrides)
    kinematics = getattr(robot, "kinematics", None)
    if kinematics is not None:
        overrides.setdefault("robot__kinematics", kinematics)
    env = RobotEnv(scenario, humans=humans, split=split, **overrides)
    if hasattr(robot, "bind"):
        robot.bind(env.env)
    return env


def _run_episode(env: RobotEnv, robot: Any, seed: int) -> metrics.EpisodeRecord:
    obs, info = env.reset(seed=seed)
    robot.reset(seed)
    rewards, dmins = [], []
    world = env.env.world
    pos, vel = [world.position.copy()], [world.velocity.copy()]
    while True:
        obs, reward, terminated, truncated, info = env.step(robot.act(obs))
        rewards.append(float(reward))
        dmins.append(float(info["min_distance_m"]))
        pos.append(world.position.copy())
        vel.append(world.velocity.copy())
        if terminated or truncated:
            break
    P, V = np.array(pos), np.array(vel)
    social = metrics.social_metrics(P[:, 0], V[:, 0], P[:, 1:], V[:, 1:],
                                    world.radius[0] + world.radius[1:], dmins,
                                    env.env.dt, info["event"], info["time_s"])
    return metrics.EpisodeRecord(seed=seed, event=info["event"], time_s=info["time_s"],
                                 rewards=rewards, min_distances_m=dmins, social=social)


def episode_trajectory(robot: Any, scenario: Any = "complex", humans: Any = None, seed: int = 0,
                       split: str = "test", **overrides: Any) -> dict[str, Any]:
    """One episode as :func:`run_episodes` plays it, step by step: ``positions``
    ``(steps + 1, 1 + n, 2)`` of every agent (robot first) from the reset on, the robot's
    ``actions`` (one per step, as the robot returned them) and the ``event`` that ended it."""
    env = _episode_env(robot, scenario, humans, split, overrides)
    try:
        obs, _ = env.reset(seed=seed)
        robot.reset(seed)
        world = env.env.world
        positions, actions = [world.position.copy()], []
        while True:
            action = robot.act(obs)
            actions.append(action)
            obs, _, terminated, truncated, info = env.step(action)
            positions.append(world.position.copy())
            if terminated or truncated:
                return {"positions": np.array(positions), "actions": actions, "event": info["event"]}
    finally:
        env.close()


def _run_block(robot: Any, scenario: Any, humans: Any, split: str, overrides: dict,
               seeds: list[int]) -> list[metrics.EpisodeRecord]:
    """Worker side of :func:`run_episodes`: one block of seeds, one torch thread."""
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)
    env = _episode_env(robot, scenario, humans, split, overrides)
    try:
        return [_run_episode(env, robot, seed) for seed in seeds]
    finally:
        env.close()


def evaluate(robot: Any, scenario: Any = "complex", humans: Any = None, episodes: int = 100,
             first_seed: int = 0, progress: bool = True, workers: int = 1,
             **overrides: Any) -> dict[str, Any]:
    """Run the episodes and summarise them (SPEC section 6)."""
    t0 = time.perf_counter()
    records = run_episodes(robot, scenario, humans, episodes, first_seed, progress=progress,
                           workers=workers, **overrides)
    s = load_scenario(scenario, **overrides)
    summary = metrics.summarize(records, metrics.step_discount(s.time_step_s, s.robot.v_pref_mps),
                                s.reward.discomfort_dist_m)
    summary.update({"scenario": s.name, "humans": _name(humans or s.crowd.policy),
                    "robot": _name(robot), "first_seed": first_seed, "split": "test",
                    "wall_clock_s": time.perf_counter() - t0})
    return {"summary": summary, "episodes": [r.to_dict() for r in records]}


def format_summary(s: dict[str, Any]) -> str:
    def rate(key: str) -> str:
        lo, hi = s[f"{key}_ci95"]
        return f"{100 * s[f'{key}_rate']:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]"

    nav = s["navigation_time_s"]
    disc = s["discomfort_mean_min_distance_m"]
    lines = [
        f"robot {s['robot']} | scenario {s['scenario']} | crowd {s['humans']} | "
        f"{s['episodes']} test episodes (seeds {s['first_seed']}..{s['first_seed'] + s['episodes'] - 1})",
        f"  success        {rate('success')}",
        f"  collision      {rate('collision')}",
        f"  timeout        {rate('timeout')}",
        f"  navigation time {'n/a' if math.isnan(nav) else f'{nav:.2f} s'} (successful episodes)",
        f"  average return {s['average_return']:.3f}",
        f"  discomfort     {100 * s['discomfort_frequency']:.2f} % of steps"
        f" (mean min distance {'n/a' if math.isnan(disc) else f'{disc:.3f} m'} on those steps)",
    ]
    so = s.get("social")
    if so:
        lines += [
            f"  path length    {_num(so['path_length_m'], '.2f')} m (successful episodes)",
            f"  min distance to a human {so['min_distance_to_human_m']:.3f} m (mean over episodes)",
            f"  personal space {100 * so['personal_space_frac']:.2f} % of steps closer than"
            f" {metrics.PERSONAL_SPACE_M} m",
            f"  mean |jerk|    {so['mean_abs_jerk']:.2f} m/s^3",
            f"  min time to collision: median {_num(so['median_min_ttc_s'], '.2f')} s,"
            f" {100 * so['ttc_below_1s_frac']:.1f} % of episodes below {metrics.TTC_ALERT_S:g} s",
        ]
    return "\n".join(lines)


def _num(x: float, fmt: str) -> str:
    return "n/a" if math.isnan(x) else ("inf" if math.isinf(x) else format(x, fmt))


def format_table(summaries: list[dict[str, Any]]) -> str:
    """One row per summary (crowd model): the robot against several crowds on the same seeds."""
    s0 = summaries[0]
    head = (f"robot {s0['robot']} | scenario {s0['scenario']} | {s0['episodes']} test episodes"
            f" per crowd (seeds {s0['first_seed']}..{s0['first_seed'] + s0['episodes'] - 1})")
    cols = ["crowd", "success % [95% CI]", "collision %", "timeout %", "nav time s", "avg return",
            "discomfort %", "path m", "min dist m", "pers. space %", "|jerk|", "TTC<1s %"]
    rows = []
    for s in summaries:
        lo, hi = s["success_ci95"]
        nav = s["navigation_time_s"]
        rows.append([s["humans"], f"{100 * s['success_rate']:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]",
                     f"{100 * s['collision_rate']:.1f}", f"{100 * s['timeout_rate']:.1f}",
                     "n/a" if math.isnan(nav) else f"{nav:.2f}", f"{s['average_return']:.3f}",
                     f"{100 * s['discomfort_frequency']:.2f}", *_social_cells(s.get("social"))])
    widths = [max(len(c), *(len(r[i]) for r in rows)) for i, c in enumerate(cols)]
    fmt = "  ".join(f"{{:<{w}}}" if i == 0 else f"{{:>{w}}}" for i, w in enumerate(widths))
    return "\n".join([head, fmt.format(*cols), *(fmt.format(*r) for r in rows)])


def _social_cells(so: dict[str, Any] | None) -> list[str]:
    if not so:
        return ["–"] * 5
    return [_num(so["path_length_m"], ".2f"), f"{so['min_distance_to_human_m']:.3f}",
            f"{100 * so['personal_space_frac']:.2f}", f"{so['mean_abs_jerk']:.2f}",
            f"{100 * so['ttc_below_1s_frac']:.1f}"]


def write_json_atomic(path: str | os.PathLike, data: Any) -> None:
    """``data`` as indented JSON, written atomically (:func:`crowdnav_mz.files.write_atomically`)."""
    text = json.dumps(data, indent=1, default=_json_default)
    write_atomically(path, lambda file: file.write(text.encode("utf-8")))


def _json_default(x: Any) -> Any:
    """Numpy scalars and anything else json cannot encode become plain values or text."""
    if hasattr(x, "item"):
        return x.item()
    return str(x)


def _name(x: Any) -> str:
    if isinstance(x, str):
        return x
    return getattr(x, "name", type(x).__name__)


def progress_bar(total: int, enabled: bool, desc: str):
    """A tqdm bar on stderr counting ``total`` items, or ``None`` when not ``enabled``."""
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="ep", file=sys.stderr, dynamic_ncols=True)


def main(argv: list[str] | None = None) -> int:
    p = CommandParser(prog="python -m crowdnav_mz.evaluate", description=__doc__.split("\n")[0])
    p.add_argument("--robot", default=None,
                   help="robot agent: orca (the default), or package.module:Class")
    p.add_argument("--checkpoint", default=None,
                   help="evaluate a trained robot from this checkpoint (best.pt / last.pt of a"
                        " training run) instead of --robot")
    p.add_argument("--pretrained", default=None,
                   help="evaluate a robot that ships with the suite, by name (python -m"
                        " crowdnav_mz.pretrained list)")
    p.add_argument("--paper-tables", action="store_true",
                   help="re-evaluate the shipped robots and the ORCA robot on the paper's test"
                        " scenarios and print the paper's tables beside ours (--episodes each)")
    p.add_argument("--markdown", default=None, help="with --paper-tables: also write the tables as Markdown here")
    p.add_argument("--scenario", default=None,
                   help="scenario name or path to a .toml file (default complex; with"
                        " --paper-tables: which of the paper's scenarios, comma-separated, default all)")
    p.add_argument("--humans", default=None,
                   help="crowd model: orca, social_force, learned, linear, or package.module:Class"
                        " (default: the scenario's); several, comma-separated, give one table row each")
    p.add_argument("--humans-checkpoint", default=None,
                   help="for --humans learned: a crowd checkpoint of train_humans (best.pt/last.pt)"
                        " instead of the shipped model")
    p.add_argument("--episodes", type=int, default=1000, help="number of test episodes")
    p.add_argument("--first-seed", type=int, default=0, help="first test seed")
    p.add_argument("--json", default=None, help="write the metrics as JSON to this path")
    p.add_argument("--per-episode", action="store_true", help="include per-episode records in --json")
    p.add_argument("--compile", action="store_true",
                   help="with --checkpoint: run the planner through torch.compile (about 3x faster"
                        " decisions after a one-off compile of ten seconds or so)")
    p.add_argument("--threads", type=int, default=1,
                   help="torch CPU threads of a trained robot (default 1: a decision is a batch of"
                        " one, and more threads only wait on each other)")
    p.add_argument("--workers", type=int, default=1,
                   help="processes that run blocks of episodes (same results for any number)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = p.parse_args(argv)
    if args.first_seed < 0:
        p.error(f"--first-seed must be >= 0 (test seeds are 0, 1, …), got {args.first_seed}")
    if args.episodes < 1:
        p.error(f"--episodes must be a positive integer, got {args.episodes}")
    if args.workers < 1:
        p.error(f"--workers must be a positive integer, got {args.workers}")
    if args.compile and args.workers > 1:
        p.error("--compile and --workers > 1 do not combine (a compiled robot stays in its process)")
    if args.threads < 1:
        p.error(f"--threads must be a positive integer, got {args.threads}")
    if sum(x is not None and x is not False for x in (args.robot, args.checkpoint, args.pretrained,
                                                      args.paper_tables or None)) > 1:
        p.error("give one of --robot, --checkpoint, --pretrained and --paper-tables")
    if args.compile and not (args.checkpoint or args.pretrained or args.paper_tables):
        p.error("--compile applies to a trained robot (--checkpoint PATH or --pretrained NAME)")
    if args.markdown and not args.paper_tables:
        p.error("--markdown applies to --paper-tables")
    if args.paper_tables:
        return _paper_tables_main(p, args)
    args.scenario = args.scenario or "complex"
    try:
        if args.pretrained:
            import torch

            from crowdnav_mz import pretrained

            torch.set_num_threads(args.threads)
            robot = pretrained.load(args.pretrained)
            if args.compile:
                robot.learner.compile()
        elif args.checkpoint:
            import torch

            from crowdnav_mz.agents.d3qn import D3QNRobot

            torch.set_num_threads(args.threads)
            robot = D3QNRobot.from_checkpoint(args.checkpoint)
            if args.compile:
                robot.learner.compile()
        else:
            robot = make_robot(args.robot or "orca")
        crowds = [None] if args.humans is None else [c.strip() for c in args.humans.split(",")]
        if any(not c for c in crowds if c is not None):
            raise ValueError(f"--humans {args.humans!r} has an empty crowd name")
        if args.humans_checkpoint:
            if "learned" not in crowds:
                raise ValueError("--humans-checkpoint applies to --humans learned")
            from crowdnav_mz.policies.learned import Learned

            crowds = [Learned(checkpoint=args.humans_checkpoint) if c == "learned" else c
                      for c in crowds]
        results = [evaluate(robot, args.scenario, c, args.episodes, args.first_seed,
                            progress=not args.no_progress, workers=args.workers) for c in crowds]
        if len(results) == 1:
            print(format_summary(results[0]["summary"]))
            out = results[0] if args.per_episode else {"summary": results[0]["summary"]}
        else:
            print(format_table([r["summary"] for r in results]))
            out = {"summaries": [r["summary"] for r in results]}
            if args.per_episode:
                out["episodes"] = {r["summary"]["humans"]: r["episodes"] for r in results}
        if args.json:
            write_json_atomic(args.json, out)
            print(f"wrote {args.json}")
    except USER_ERRORS as exc:
        fail(p, exc)
    return 0


def _paper_tables_main(p: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    import torch

    from crowdnav_mz.paper import format_tables, paper_tables

    torch.set_num_threads(args.threads)
    scenarios = None if args.scenario is None else [c.strip() for c in args.scenario.split(",")]
    if args.humans is not None or args.humans_checkpoint:
        p.error("--paper-tables evaluates against each scenario's own crowd (ORCA); use"
                " --pretrained NAME --humans … for other crowds")
    try:
        rows = paper_tables(args.episodes, args.first_seed, args.workers, args.compile,
                            progress=not args.no_progress, scenarios=scenarios)
        print(format_tables(rows))
        if args.markdown:
            text = format_tables(rows, markdown=True) + "\n"
            write_atomically(args.markdown, lambda file: file.write(text.encode("utf-8")))
            print(f"wrote {args.markdown}")
        if args.json:
            write_json_atomic(args.json, {"rows": rows})
            print(f"wrote {args.json}")
    except USER_ERRORS as exc:
        fail(p, exc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
