"""Training a crowd model with PPO: the options of ``python -m crowdnav_mz.train_humans``,
declared once, and the training run (:func:`train`; the command's docstring describes the recipe
and the files). The learner itself is :mod:`crowdnav_mz.agents.ppo`.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from crowdnav_mz.agents.device import DEVICE_HELP, cpu_copy, resolve_device
from crowdnav_mz.cli import option
from crowdnav_mz.human_env import ROBOT_NEAR_MISS
from crowdnav_mz.runs import Run, check_resume_options

PROG = "python -m crowdnav_mz.train_humans"

TRAIN_FIELDS = ["update", "agent_steps", "episodes", "goal_rate", "collision_rate",
                "wall_hit_rate", "return", "policy_loss", "value_loss", "entropy", "approx_kl",
                "clip_fraction", "std", "rollout_s", "learn_s", "wall_s"]
VAL_FIELDS = ["update", "agent_steps", "goal_rate", "collision_rate", "wall_hit_rate",
              "success_rate", "time_to_goal_s", "score", "best", "wall_s"]


def _override(text: str) -> tuple[str, Any]:
    """``--set TABLE__KEY=VALUE``: the key and the value (JSON, else the text)."""
    key, sep, value = text.partition("=")
    if not sep or "__" not in key:
        raise argparse.ArgumentTypeError(f"an override is table__key=value, got {text!r}")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


@dataclass
class Options:
    """Command-line options of the crowd trainer (also usable from Python: ``train(Options(...))``)."""

    scenario: str = option("complex", "scenario name or .toml path, or several comma-separated (one"
                                      " policy for all, each update collects a rollout in each;"
                                      " default complex)")
    updates: int = option(300, "PPO updates in total")
    num_envs: int = option(16, "environment copies (rows = copies × humans)")
    num_cpus: int = option(0, "CPUs for the copies: numba threads of the batched env of a"
                              " robot-blind crowd, processes with --robots (0 or 1: one)")
    rollout: int = option(128, "steps per rollout")
    epochs: int = option(4, "PPO epochs per update")
    minibatches: int = option(4, "minibatches per epoch")
    lr: float = option(3e-4, "Adam learning rate")
    gamma: float = option(0.99, "discount per step")
    gae_lambda: float = option(0.95, "GAE lambda")
    clip: float = option(0.2, "PPO ratio clip")
    value_coef: float = 0.5
    entropy_coef: float = option(0.0, "entropy bonus weight")
    max_grad_norm: float = 0.5
    hidden: int = option(64, "hidden width of the networks")
    collision_reward: float | None = option(
        -1.0, "the humans' reward on each step they overlap someone while training (default -1.0;"
              " the scenario's weight, the robot's, is -0.25; a --set reward__collision=... wins)")
    robots: str = option("", "robot mix: comma-separated robots, one drawn per episode to drive"
                             " the robot, visible to the humans (orca, still, linear, a shipped"
                             " robot such as hyp2nav-e2-complex, a .pt checkpoint or"
                             " package.module:Class); default: no robot (a robot-blind crowd)")
    robot_near_miss: float = option(
        ROBOT_NEAR_MISS, f"weight per metre of a human's robot near miss (closest approach to the"
                         f" robot below --near-miss-m; default {ROBOT_NEAR_MISS})")
    human_near_miss: float = option(0.0, "weight per metre of a near miss between humans (default 0)")
    near_miss_m: float | None = option(None, "near-miss distance in metres (default: the"
                                             " scenario's discomfort distance, 0.2)", type=float)
    init: str | None = option(None, "start from this crowd instead of fresh networks: a shipped"
                                    " learned crowd (default, reactive) or a train_humans"
                                    " checkpoint (its actor and standard deviation, and its"
                                    " critic if the file has one)")
    seed: int = option(0, "seed of the whole run")
    validate_every: int = option(25, "updates between validations")
    val_episodes: int = option(30, "validation episodes")
    checkpoint_every: int = option(5, "updates between last.pt/resume.pt checkpoints")
    overrides: dict[str, Any] = option(
        {}, "scenario override, e.g. reward__collision=-0.5 (repeatable)", flag="--set",
        cli_default=[], action="append", type=_override, metavar="TABLE__KEY=VALUE")
    out: str = option("runs/humans", "output directory (default runs/humans-<scenario>-seed<seed>)",
                      cli_default=None)
    resume: bool = option(False, "continue the run in --out from its last checkpoint")
    threads: int = option(1, "torch CPU threads")
    device: str = option("auto", DEVICE_HELP + "; not part of the run: --resume may change it")
    progress: bool = option(True, "no progress bar", flag="--no-progress")


NOT_RUN_OPTIONS = ("resume", "updates", "progress", "out", "num_cpus", "device")
"""Options that do not change what a run computes: left out of its saved configuration, so a
resume may change them."""
LATER_OPTIONS = {"robots": "", "robot_near_miss": ROBOT_NEAR_MISS, "human_near_miss": 0.0,
                 "near_miss_m": None, "init": None}
"""Options added after the first runs were saved, with the value those runs had."""


def default_out(o: Options) -> str:
    """The run directory of ``o`` when ``--out`` is not given."""
    return f"runs/humans-{'-'.join(Path(x).stem for x in o.scenario.split(','))}-seed{o.seed}"


def _check(o: Options) -> None:
    """``ValueError`` naming the first option out of its range."""
    ints = {"updates": 1, "num_envs": 1, "num_cpus": 0, "rollout": 1, "epochs": 1,
            "minibatches": 1, "hidden": 1, "seed": 0, "validate_every": 1, "val_episodes": 1,
            "checkpoint_every": 1, "threads": 1}
    for name, low in ints.items():
        v = getattr(o, name)
        if isinstance(v, bool) or not isinstance(v, int) or v < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {v!r}")
    for name in ("lr", "gamma", "gae_lambda", "clip", "value_coef", "entropy_coef", "max_grad_norm"):
        v = getattr(o, name)
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v < 0:
            raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
    if not 0 < o.gamma <= 1 or not 0 <= o.gae_lambda <= 1:
        raise ValueError(f"gamma must be in (0, 1] and gae_lambda in [0, 1]; got {o.gamma}, {o.gae_lambda}")
    if o.lr <= 0:
        raise ValueError(f"lr must be > 0, got {o.lr}")
    for name in ("robot_near_miss", "human_near_miss"):
        v = getattr(o, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
    m = o.near_miss_m
    if m is not None and (isinstance(m, bool) or not isinstance(m, (int, float))
                          or not math.isfinite(m) or m < 0):
        raise ValueError(f"near_miss_m must be a finite number >= 0 (or None), got {m!r}")
    if not isinstance(o.robots, str):
        raise ValueError(f"robots must be a comma-separated string of robot names, got {o.robots!r}")
    c = o.collision_reward
    if c is not None and (isinstance(c, bool) or not isinstance(c, (int, float))
                          or not math.isfinite(c) or c > 0):
        raise ValueError(f"collision_reward must be a finite number <= 0 (or None), got {c!r}")


def scenario_overrides(o: Options) -> dict[str, Any]:
    """The scenario overrides of the training env: the collision weight, then ``o.overrides``
    (a ``reward__collision`` among them wins)."""
    extra = {} if o.collision_reward is None else {"reward__collision": float(o.collision_reward)}
    return {**extra, **o.overrides}


def scenario_names(o: Options) -> list[str]:
    """The run's scenarios (``--scenario a,b,c``)."""
    names = [x.strip() for x in str(o.scenario).split(",")]
    if not all(names) or len(set(names)) != len(names):
        raise ValueError(f"--scenario {o.scenario!r}: give distinct, non-empty names separated by commas")
    return names


def crowd_net_from(checkpoint: str, hidden: int | None = None):
    """A :class:`~crowdnav_mz.policies.learned.CrowdPolicyNet` holding the crowd of
    ``checkpoint`` (a shipped name or a file): its actor and log standard deviation, and its
    critic when the file has one (else the critic is freshly initialised). Returns the network,
    whether its critic came from the file, and the file's data. ``ValueError`` when ``hidden``
    is given and differs from the file's width."""
    import torch

    from crowdnav_mz.policies.learned import CrowdPolicyNet, load_checkpoint

    data = load_checkpoint(checkpoint)
    width = int(data.get("config", {}).get("hidden", 64))
    if hidden is not None and hidden != width:
        raise ValueError(f"--hidden {hidden} differs from the {width} of the crowd {checkpoint!r}"
                         " to start from")
    net = CrowdPolicyNet(hidden=width)
    net.actor.load_state_dict(data["actor"])
    with torch.no_grad():
        net.log_std.fill_(float(data["log_std"]))
    if "critic" in data:
        net.critic.load_state_dict(data["critic"])
    return net, "critic" in data, data


def env_options(o: Options) -> dict[str, Any]:
    """The :class:`crowdnav_mz.human_env.HumanCrowdEnv` arguments of ``o`` besides the scenario:
    its robot mix (built here, ``None`` without ``--robots``) and near-miss weights."""
    from crowdnav_mz.evaluation import robot_mix

    return {"robots": robot_mix(o.robots) if o.robots else None,
            "robot_near_miss": o.robot_near_miss, "human_near_miss": o.human_near_miss,
            "near_miss_m": o.near_miss_m}


def train(o: Options) -> dict[str, Any]:
    """Run (or resume) a crowd-training run; returns the final summary."""
    import torch

    from crowdnav_mz.agents.ppo import checkpoint_dict, learning_copy
    from crowdnav_mz.datafiles import CROWD_RESUME_FORMAT
    from crowdnav_mz.human_env import evaluate_crowd, make_vec_env
    from crowdnav_mz.policies.learned import CrowdPolicyNet, Learned
    from crowdnav_mz.scenario import load_scenario

    _check(o)
    device = resolve_device(o.device)
    torch.set_num_threads(o.threads)
    scenarios = [load_scenario(n, **scenario_overrides(o)) for n in scenario_names(o)]
    label = ",".join(sc.name for sc in scenarios)
    run_config = {k: v for k, v in asdict(o).items() if k not in NOT_RUN_OPTIONS}
    with Run(o.out, o.resume, unit="update", total=o.updates, made="made",
             resume_format=CROWD_RESUME_FORMAT, run_config=run_config, best_key="best_score",
             validate_every=o.validate_every, checkpoint_every=o.checkpoint_every,
             progress=o.progress) as run:
        torch.manual_seed(o.seed)
        net = (CrowdPolicyNet(hidden=o.hidden) if o.init is None
               else crowd_net_from(o.init, o.hidden)[0])
        # rollouts act with the CPU net; the PPO epochs run on the device, on a copy
        train_net = learning_copy(net, device)
        optimizer = torch.optim.Adam(train_net.parameters(), lr=o.lr, eps=1e-5)
        agent_steps = 0
        st = run.load()
        if st is not None:
            check_resume_options({**LATER_OPTIONS, **st["run_config"]}, run_config, run.out)
            net.load_state_dict(st["net"])
            train_net.load_state_dict(st["net"])
            optimizer.load_state_dict(st["optimizer"])
            agent_steps = st["agent_steps"]
        run.begin(st, TRAIN_FIELDS, VAL_FIELDS, f"train crowd on {label}")
        run.write_config({"options": run_config,
                          "parameters": sum(p.numel() for p in net.parameters())})
        env_kw = env_options(o)
        vecs = [make_vec_env(sc, o.num_envs, o.num_cpus, split="train", **env_kw)
                for sc in scenarios]
        run.close_at_end(*vecs)
        walls = [sc.wall_segments().astype(np.float32) for sc in scenarios]
        config = {"hidden": o.hidden, "seed": o.seed, "num_envs": o.num_envs, "rollout": o.rollout,
                  "overrides": scenario_overrides(o)}
        if o.init is not None:
            config["init"] = o.init
        if o.robots:
            config.update(robots=o.robots, robot_near_miss=o.robot_near_miss,
                          human_near_miss=o.human_near_miss, near_miss_m=o.near_miss_m)
        for update in range(run.start, o.updates):
            losses, stats, t_roll, t_learn = crowd_update(net, optimizer, vecs, walls, o, update,
                                                          run.out, train_net=train_net)
            done = update + 1
            agent_steps += stats["agent_steps"]
            row = {"update": done, "agent_steps": agent_steps, "episodes": stats["humans_done"],
                   "goal_rate": stats["goal_rate"], "collision_rate": stats["collision_rate"],
                   "wall_hit_rate": stats["wall_hit_rate"], "return": stats["return"], **losses,
                   "std": float(net.log_std.detach().exp()), "rollout_s": t_learn - t_roll,
                   "learn_s": time.perf_counter() - t_learn, "wall_s": run.elapsed()}
            run.log(row, {"charts/goal_rate": row["goal_rate"],
                          "charts/collision_rate": row["collision_rate"],
                          "charts/return": row["return"], "charts/std": row["std"],
                          **{f"losses/{k}": v for k, v in losses.items()}},
                    {"goal": f"{row['goal_rate']:.2f}", "coll": f"{row['collision_rate']:.2f}",
                     "ret": f"{row['return']:.2f}"})
            if run.validation_due(done):
                crowd = Learned.from_weights(net.actor.state_dict())
                per = [evaluate_crowd(crowd, sc, episodes=o.val_episodes, split="val", **env_kw)
                       for sc in scenarios]
                metrics = {k: float(np.mean([x[k] for x in per]))
                           for k in ("goal_rate", "collision_rate", "wall_hit_rate",
                                     "success_rate", "time_to_goal_s")}
                score = metrics["goal_rate"] - metrics["collision_rate"] - metrics["wall_hit_rate"]
                if run.validated(done, score, metrics, agent_steps=agent_steps, score=score):
                    run.save("best.pt", checkpoint_dict(net, label, done, agent_steps,
                                                        {"validation": metrics}, config, critic=True))
            if run.checkpoint_due(done):
                run.save("last.pt", checkpoint_dict(net, label, done, agent_steps,
                                                    {"validation": run.last_validation}, config,
                                                    critic=True))
                run.checkpoint(done, {"agent_steps": agent_steps, "net": net.state_dict(),
                                      "optimizer": cpu_copy(optimizer.state_dict())})
    return {"updates": o.updates, "agent_steps": agent_steps, "best_validation_score": run.best,
            "validation": run.last_validation, "wall_s": run.elapsed(), "out": str(run.out)}


def crowd_update(net: Any, optimizer: Any, vecs: list[Any], walls: list[Any], o: Any,
                 update: int, out: Any, train_actor: bool = True, train_net: Any = None
                 ) -> tuple[dict[str, float], dict[str, Any], float, float]:
    """PPO update ``update`` of the crowd: one rollout in each of ``vecs`` (vector envs of
    :func:`crowdnav_mz.human_env.make_vec_env`, with their scenarios' ``walls``), then the PPO
    epochs, every random draw from a generator of ``(o.seed, update)``, so a resumed run redraws
    exactly what an unbroken one would. Returns the losses, the pooled rollout statistics and
    the times the rollout and the learning began (``time.perf_counter``);
    ``FloatingPointError`` naming the run directory ``out`` on a non-finite loss.
    ``train_actor=False`` fits the critic alone (:func:`crowdnav_mz.agents.ppo.ppo_update`).
    ``train_net``: the copy of ``net`` that learns on another device (``optimizer`` is its);
    the CPU ``net`` collects the rollouts and gets the learned weights back after the epochs."""
    import torch

    from crowdnav_mz.agents.ppo import collect, ppo_update

    gen = np.random.default_rng(np.random.SeedSequence([o.seed, update, 0x50]))
    torch.manual_seed(int(gen.integers(2**62)))
    t_roll = time.perf_counter()
    batches = [collect(v, net, o, update, gen, w, i) for i, (v, w) in enumerate(zip(vecs, walls))]
    t_learn = time.perf_counter()
    learner = net if train_net is None else train_net
    losses = ppo_update(learner, optimizer, batches, o, gen, train_actor)
    if learner is not net:
        net.load_state_dict(learner.state_dict())
    bad = [k for k, v in losses.items() if not math.isfinite(v)]
    if bad:
        raise FloatingPointError(f"update {update + 1}: non-finite {', '.join(bad)}; the"
                                 f" last checkpoint in {str(out)!r} is from before it")
    return losses, pool_stats([b["stats"] for b in batches]), t_roll, t_learn


def pool_stats(stats: list[dict[str, Any]]) -> dict[str, Any]:
    """Rollout statistics (:func:`crowdnav_mz.agents.ppo.collect`) of several rollouts pooled
    over their humans."""
    done = sum(s["humans_done"] for s in stats)

    def pooled(key: str) -> float:
        if not done:
            return math.nan
        return sum(s[key] * s["humans_done"] for s in stats if s["humans_done"]) / done

    return {"humans_done": done, "agent_steps": sum(s["agent_steps"] for s in stats),
            **{k: pooled(k) for k in ("goal_rate", "collision_rate", "wall_hit_rate", "return")}}
