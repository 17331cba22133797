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

``--workers N`` runs blocks of episodes in N spawned processes with identical results, for users
without Ray. ``--ray`` runs each block of (robot, crowd, scenario, seed range) as a Ray task
instead (:mod:`crowdnav_mz.cluster`, the optional extra ``pip install -e ".[ray]"``): alone, on a
local Ray instance of ``--ray-cpus`` CPUs (default: all of this machine's); with an address
(``--ray auto``, ``--ray ray://host:port``), on that cluster. The per-episode records are those
of ``--workers 1``, in the same order; a failed task is reported and run again.

A trained robot plays ``--batch`` episodes at once (default 64) in a batched world
(:mod:`crowdnav_mz.batched`): one planner call per step for all of them, each decision the one it
would be alone (:meth:`crowdnav_mz.agents.d3qn.D3QNLearner.plan_blocks`), so the per-episode
records are those of ``--batch 1`` for any batch; with ``--workers`` or ``--ray`` every block
is played that way. Robots that act on one observation at a time (the ORCA robot, plug-ins)
and ``--crowd-cost`` play one episode at a time, and so does a robot loaded with ``--compile``
(the one-pass planner through torch.compile, the way these commands ran before batching).

``--plan-discomfort W`` and ``--plan-discomfort-dist M`` give a trained robot a planning margin:
its look-ahead's reward estimate charges discomfort with weight W within M m of a human instead of
the trained reward's (1 within 0.2 m in every shipped scenario), so it ranks close passes lower
(:meth:`crowdnav_mz.agents.d3qn.D3QNLearner.set_planning_discomfort`). The networks and the
environment's reward — and so the reported return — are unchanged; the summary records the
margin (``planning_discomfort``). With ``--paper-tables`` it applies to every trained robot.

``--plan-foresight H:W`` makes a trained robot's look-ahead also charge the risk of a contact up
to H s after each step, at most W times the collision reward
(:meth:`crowdnav_mz.agents.d3qn.D3QNLearner.set_planning_foresight`; ``planning_foresight`` in
the summary). ``--route-recovery [S:M[:T]]`` (default ``5:0.1:0.25``) wraps a trained robot in
:class:`crowdnav_mz.agents.route.RouteRecovery`: stalled for S s, it follows a shortest route
round the walls and the humans, M m clear of standing ones; and an action of its planner that
would leave under T s to a contact with a human is swapped for the safe one of highest Q
(``route_recovery`` in the summary). Such a robot plays one episode at a time.

``--humans learned`` is the crowd model trained by ``python -m crowdnav_mz.train_humans`` that
ships with the suite; ``--humans-checkpoint PATH`` swaps in another ``train_humans`` checkpoint.
``--humans orca,social_force,…`` (comma-separated) evaluates the same robot against each crowd
model on the same test seeds and prints one table row per model — how a robot trained with one
crowd fares against the others; ``--json`` then holds one summary per model.

``--robot-visible`` makes the robot visible to the crowd, whichever model it is (the scenario
override ``robot__visible=True``): the robot then fills a neighbour slot of every human's
observation (``N_IS_ROBOT = 1``, :mod:`crowdnav_mz.spaces`) and each crowd model treats it as it
treats a neighbour — ORCA as a reciprocal ORCA agent, social force as a repulsive agent, the
learned crowd as a neighbour slot flagged robot, a plug-in as its own code says; the linear crowd
ignores every neighbour. Without it the scenario decides (the paper's scenarios hide the robot).

``--crowd-cost`` also runs every seed without the robot (the same spawns, goals and crowd seed;
the robot parked outside the scene and unseen) and reports the robot's cost to the crowd: per
human, the extra time to its goal and the extra path walked, with 95 % intervals over episodes,
its closest approach to the robot and the steps the robot spent in its personal space
(:func:`crowdnav_mz.evaluation.crowd_cost`). A robot the crowd does not see costs it nothing.
"""

from __future__ import annotations

import argparse
import math

from crowdnav_mz.agents.checkpoint import load_robot
from crowdnav_mz.agents.device import DEVICE_HELP, playing_device
from crowdnav_mz.cli import USER_ERRORS, CommandParser, fail
from crowdnav_mz.cluster import add_ray_options, ray_option_error, ray_session
from crowdnav_mz.evaluation import (DEFAULT_BATCH, episode_trajectory, evaluate, format_summary,
                                    format_table, make_robot, run_episodes)
from crowdnav_mz.files import write_atomically, write_json_atomic

__all__ = ["episode_trajectory", "evaluate", "main", "make_robot", "run_episodes"]


def main(argv: list[str] | None = None) -> int:
    p = CommandParser(prog="python -m crowdnav_mz.evaluate", description=__doc__.split("\n")[0])
    p.add_argument("--robot", default=None,
                   help="robot agent: orca (the default), still (stands where it starts), linear"
                        " (straight to its goal, blind to the crowd), or package.module:Class")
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
    p.add_argument("--seeds", action="store_true",
                   help="with --paper-tables: evaluate every training seed each row's robot ships"
                        " with (NAME-seedK) and show the mean over seeds, its 95%% interval across"
                        " seeds and each seed's success rate")
    p.add_argument("--scenario", default=None,
                   help="scenario name or path to a .toml file (default complex; with"
                        " --paper-tables: which of the paper's scenarios, comma-separated, default all)")
    p.add_argument("--humans", default=None,
                   help="crowd model: orca, social_force, social_force_body, learned,"
                        " learned_reactive, linear, jupedsim_cfsm, jupedsim_cfsm_weidmann,"
                        " jupedsim_sfm, jupedsim_avm (with JuPedSim installed), or"
                        " package.module:Class"
                        " (default: the scenario's); several, comma-separated, give one table row each")
    p.add_argument("--humans-checkpoint", default=None,
                   help="for --humans learned: a crowd checkpoint of train_humans (best.pt/last.pt)"
                        " instead of the shipped model")
    p.add_argument("--robot-visible", action="store_true",
                   help="make the robot visible to the crowd (a neighbour slot of every human)"
                        " whatever the scenario says; default: the scenario's setting")
    p.add_argument("--crowd-cost", action="store_true",
                   help="also run each seed without the robot and report the robot's cost to the"
                        " crowd (extra time to goal and path per human, intrusions)")
    p.add_argument("--episodes", type=int, default=1000, help="number of test episodes")
    p.add_argument("--first-seed", type=int, default=0, help="first test seed")
    p.add_argument("--json", default=None, help="write the metrics as JSON to this path")
    p.add_argument("--per-episode", action="store_true", help="include per-episode records in --json")
    p.add_argument("--compile", action="store_true",
                   help="with --checkpoint: play one episode at a time with the planner run"
                        " through torch.compile (about 3x faster decisions than one by one"
                        " without it, after a one-off compile of ten seconds or so; batched"
                        " play, the default, is faster still)")
    p.add_argument("--threads", type=int, default=1,
                   help="torch CPU threads of a trained robot (default 1: a decision is a batch of"
                        " one, and more threads only wait on each other)")
    p.add_argument("--workers", type=int, default=1,
                   help="processes that run blocks of episodes (same results for any number)")
    p.add_argument("--device", default="auto",
                   help=DEVICE_HELP + "; a trained robot's planner runs there (--workers and"
                        " --ray play on the CPU)")
    p.add_argument("--batch", type=int, default=None,
                   help="episodes a trained robot plays at once in a batched world, one planner"
                        f" call per step for all (default {DEFAULT_BATCH}; 1: one by one; same"
                        " results for any number)")
    add_ray_options(p, what="the blocks of episodes (the records of --workers 1)")
    p.add_argument("--plan-discomfort", type=float, default=None, metavar="W",
                   help="a trained robot plans with this weight of the discomfort term in its"
                        " look-ahead's reward estimate instead of the one it was trained with: a"
                        " safety margin chosen at deployment; the environment's reward, and so"
                        " the reported return, is unchanged")
    p.add_argument("--plan-discomfort-dist", type=float, default=None, metavar="M",
                   help="with a trained robot: the distance (m) within which its planner charges"
                        " discomfort, instead of the trained one (0.2 in every shipped scenario)")
    p.add_argument("--plan-foresight", default=None, metavar="H:W",
                   help="a trained robot's planner also charges the risk of a contact up to H s"
                        " after each step, at most W times the collision reward (the robot and"
                        " the humans moving on at their velocities); off by default")
    p.add_argument("--route-recovery", nargs="?", const="5:0.1:0.25", default=None,
                   metavar="S:M[:T]",
                   help="a trained robot that has gained less than 0.3 m on its goal in S s (default"
                        " 5) follows a shortest route round the walls and the humans, M m"
                        " (default 0.1) clear of standing ones, until it is 1 m closer; and where"
                        " its planner's action would leave under T s (default 0.25; 0: off) to a"
                        " contact with a human after the step, it takes the safe action of highest"
                        " Q instead; it then plays one episode at a time")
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
    if args.batch is not None and args.batch < 1:
        p.error(f"--batch must be a positive integer, got {args.batch}")
    if args.compile and args.batch is not None and args.batch > 1:
        p.error("--compile plays one episode at a time (the compiled planner takes one"
                " observation); leave out --batch")
    if args.threads < 1:
        p.error(f"--threads must be a positive integer, got {args.threads}")
    if ray_option_error(args.ray, args.ray_cpus, args.workers):
        p.error(ray_option_error(args.ray, args.ray_cpus, args.workers))
    if args.ray is not None and args.compile:
        p.error("--compile and --ray do not combine (a compiled robot stays in its process)")
    if sum(x is not None and x is not False for x in (args.robot, args.checkpoint, args.pretrained,
                                                      args.paper_tables or None)) > 1:
        p.error("give one of --robot, --checkpoint, --pretrained and --paper-tables")
    if args.compile and not (args.checkpoint or args.pretrained or args.paper_tables):
        p.error("--compile applies to a trained robot (--checkpoint PATH or --pretrained NAME)")
    if args.robot_visible and args.paper_tables:
        p.error("--paper-tables follows the paper's protocol (the robot invisible to the crowd);"
                " use --pretrained NAME --robot-visible")
    if args.crowd_cost and args.paper_tables:
        p.error("--crowd-cost applies to one robot (--robot, --checkpoint or --pretrained)")
    if args.markdown and not args.paper_tables:
        p.error("--markdown applies to --paper-tables")
    if args.seeds and not args.paper_tables:
        p.error("--seeds applies to --paper-tables")
    for flag, value in (("--plan-discomfort", args.plan_discomfort),
                        ("--plan-discomfort-dist", args.plan_discomfort_dist)):
        if value is None:
            continue
        if not (args.checkpoint or args.pretrained or args.paper_tables):
            p.error(f"{flag} applies to a trained robot (--checkpoint PATH, --pretrained NAME or"
                    f" --paper-tables)")
        if not (math.isfinite(value) and value >= 0):
            p.error(f"{flag} must be a finite number >= 0, got {value}")
    args.plan_foresight = _pair(p, "--plan-foresight", args.plan_foresight)
    args.route_recovery = _pair(p, "--route-recovery", args.route_recovery, (2, 3))
    for flag, value in (("--plan-foresight", args.plan_foresight),
                        ("--route-recovery", args.route_recovery)):
        if value is not None and not (args.checkpoint or args.pretrained):
            p.error(f"{flag} applies to a trained robot (--checkpoint PATH or --pretrained NAME)")
    if args.route_recovery is not None and args.compile:
        p.error("--route-recovery plays one observation at a time with the batched planner;"
                " leave out --compile")
    if args.route_recovery is not None:
        from crowdnav_mz.agents.route import RouteConfig

        try:
            args.route_recovery = RouteConfig(**dict(zip(("stall_s", "margin_m", "shield_s"),
                                                         args.route_recovery)))
        except ValueError as exc:
            p.error(f"--route-recovery: {exc}")
    if args.ray is None:
        return _main(p, args)
    try:
        with ray_session(args.ray, args.ray_cpus):
            return _main(p, args)
    except USER_ERRORS as exc:
        fail(p, exc)
    return 0


def _pair(p: argparse.ArgumentParser, flag: str, text: str | None,
          counts: tuple[int, ...] = (2,)) -> tuple[float, ...] | None:
    """``A:B`` (or as many numbers as ``counts`` allows) as finite numbers (``None`` stays
    ``None``); a parser error names the flag."""
    if text is None:
        return None
    try:
        values = tuple(float(x) for x in text.split(":"))
    except ValueError:
        values = ()
    if len(values) not in counts or not all(math.isfinite(x) for x in values):
        form = "A:B" if counts == (2,) else "A:B or A:B:C"
        p.error(f"{flag} takes {' or '.join(map(str, counts))} numbers as {form}, got {text!r}")
    return values


def _main(p: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    if args.paper_tables:
        return _paper_tables_main(p, args)
    args.scenario = args.scenario or "complex"
    try:
        if args.pretrained or args.checkpoint:
            device = playing_device(args.device, args.workers > 1 or args.ray is not None)
            robot = load_robot(args.checkpoint, args.pretrained, compile=args.compile,
                               threads=args.threads, device=device,
                               plan_discomfort=args.plan_discomfort,
                               plan_discomfort_dist_m=args.plan_discomfort_dist,
                               plan_foresight=args.plan_foresight, route=args.route_recovery)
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
        overrides = {"robot__visible": True} if args.robot_visible else {}
        results = [evaluate(robot, args.scenario, c, args.episodes, args.first_seed,
                            progress=not args.no_progress, workers=args.workers,
                            crowd_cost=args.crowd_cost, ray=args.ray, batch=args.batch,
                            **overrides)
                   for c in crowds]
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
        device = playing_device(args.device, args.workers > 1 or args.ray is not None)
        rows = paper_tables(args.episodes, args.first_seed, args.workers, args.compile,
                            progress=not args.no_progress, scenarios=scenarios, ray=args.ray,
                            batch=args.batch, seeds=args.seeds, device=device,
                            plan_discomfort=args.plan_discomfort,
                            plan_discomfort_dist_m=args.plan_discomfort_dist)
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
