"""Co-training a robot and a crowd in the one parallel environment: the options of
``python -m crowdnav_mz.cotrain``, declared once, and the run (:func:`train`; the command's
docstring describes the protocol and the files).

Each round has two phases, each learner training against the other one frozen as it stands:

1. **robot phase** — the D3QN robot plays ``robot_episodes`` training episodes of the scenario's
   :class:`~crowdnav_mz.env.CrowdNavParallelEnv` among the current learned crowd, the robot
   visible to it, and learns after each (:func:`crowdnav_mz.robot_training.play_and_learn`);
2. **crowd phase** — the PPO crowd takes ``crowd_updates`` updates in the crowd's view of the
   same env (:class:`~crowdnav_mz.human_env.HumanCrowdEnv`) with ``robot_0`` driven by a frozen
   copy of the robot as it is after phase 1 (and, with ``robots``, other robots of a mix)
   (:func:`crowdnav_mz.crowd_training.crowd_update`).

The round ends with a validation of both on the validation split: the robot among the current
crowd (success, collision, timeout, time), and the crowd with the current robot in the scene
(goal rate, overlaps between humans and with the robot, near misses).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from crowdnav_mz.agents.device import DEVICE_HELP, cpu_copy, resolve_device
from crowdnav_mz.cli import option
from crowdnav_mz.human_env import ROBOT_NEAR_MISS
from crowdnav_mz.runs import Run, check_resume_options
from crowdnav_mz.spaces import robot_obs_dim

PROG = "python -m crowdnav_mz.cotrain"

TRAIN_FIELDS = ["round", "robot_episodes", "robot_success_rate", "robot_collision_rate",
                "robot_return", "crowd_updates", "crowd_goal_rate", "crowd_collision_rate",
                "crowd_return", "policy_loss", "value_loss", "td", "robot_s", "crowd_s", "wall_s"]
VAL_FIELDS = ["round", "robot_success_rate", "robot_collision_rate", "robot_timeout_rate",
              "robot_navigation_time_s", "crowd_goal_rate", "crowd_human_collision_rate",
              "crowd_robot_collision_rate", "crowd_robot_near_miss_rate", "crowd_time_to_goal_s",
              "score", "best", "wall_s"]


@dataclass
class Options:
    """Command-line options of the co-trainer (also usable from Python: ``train(Options(...))``)."""

    scenario: str = option("complex", "scenario name or .toml path (default complex)")
    rounds: int = option(6, "rounds in total (each: a robot phase, then a crowd phase)")
    robot_episodes: int = option(60, "robot training episodes per round")
    crowd_updates: int = option(15, "crowd PPO updates per round")
    robot_init: str = option("hyp2nav-e2-complex", "the robot to start from: a shipped robot or a"
                                                   " robot checkpoint (.pt) of train")
    crowd_init: str = option("reactive", "the crowd to start from: a shipped learned crowd"
                                         " (default, reactive) or a train_humans checkpoint")
    robot_batches: int | None = option(10, "the robot's gradient steps per episode (default 10;"
                                           " the shipped robots trained with 50)", type=int)
    robots: str = option("", "other robots in the crowd's mix beside the co-trained one"
                             " (comma-separated, as train_humans --robots; default none)")
    critic_warmup: int = option(5, "updates that fit the crowd's critic alone before the first"
                                   " crowd phase, when the starting crowd has no critic")
    num_envs: int = option(8, "crowd environment copies (rows = copies × humans)")
    rollout: int = option(128, "crowd steps per rollout")
    epochs: int = option(4, "PPO epochs per update")
    minibatches: int = option(4, "minibatches per epoch")
    lr: float = option(3e-4, "the crowd's Adam learning rate")
    gamma: float = option(0.99, "the crowd's discount per step")
    gae_lambda: float = option(0.95, "GAE lambda")
    clip: float = option(0.2, "PPO ratio clip")
    value_coef: float = 0.5
    entropy_coef: float = 0.0
    max_grad_norm: float = 0.5
    collision_reward: float = option(-1.0, "the humans' reward on each step they overlap someone")
    robot_near_miss: float = option(ROBOT_NEAR_MISS, "the humans' robot near-miss weight per metre")
    human_near_miss: float = option(0.0, "the humans' near-miss weight between humans per metre")
    near_miss_m: float | None = option(None, "near-miss distance (m; default the scenario's"
                                             " discomfort distance)", type=float)
    val_episodes: int = option(30, "validation episodes of each side after every round")
    seed: int = option(0, "seed of the whole run")
    out: str = option("runs/cotrain", "output directory (default runs/cotrain-<scenario>-seed<seed>)",
                      cli_default=None)
    resume: bool = option(False, "continue the run in --out from its last finished round")
    threads: int = option(1, "torch CPU threads")
    device: str = option("auto", DEVICE_HELP + "; not part of the run: --resume may change it")
    progress: bool = option(True, "no progress bar", flag="--no-progress")


NOT_RUN_OPTIONS = ("resume", "rounds", "progress", "out", "device")
"""Options that do not change what a run computes: a resume may change them."""


def default_out(o: Options) -> str:
    """The run directory of ``o`` when ``--out`` is not given."""
    return f"runs/cotrain-{Path(o.scenario).stem}-seed{o.seed}"


def _check(o: Options) -> None:
    ints = {"rounds": 1, "robot_episodes": 1, "crowd_updates": 1, "critic_warmup": 0,
            "num_envs": 1, "rollout": 1, "epochs": 1, "minibatches": 1, "val_episodes": 1,
            "seed": 0, "threads": 1}
    if o.robot_batches is not None:
        ints["robot_batches"] = 1
    for name, low in ints.items():
        v = getattr(o, name)
        if isinstance(v, bool) or not isinstance(v, int) or v < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {v!r}")
    for name in ("lr", "gamma", "gae_lambda", "clip", "value_coef", "entropy_coef",
                 "max_grad_norm", "robot_near_miss", "human_near_miss"):
        v = getattr(o, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
    if not 0 < o.gamma <= 1 or not 0 <= o.gae_lambda <= 1 or o.lr <= 0:
        raise ValueError("gamma must be in (0, 1], gae_lambda in [0, 1] and lr > 0; got"
                         f" {o.gamma}, {o.gae_lambda}, {o.lr}")
    m = o.near_miss_m
    if m is not None and (isinstance(m, bool) or not isinstance(m, (int, float))
                          or not math.isfinite(m) or m < 0):
        raise ValueError(f"near_miss_m must be a finite number >= 0 (or None), got {m!r}")
    c = o.collision_reward
    if isinstance(c, bool) or not isinstance(c, (int, float)) or not math.isfinite(c) or c > 0:
        raise ValueError(f"collision_reward must be a finite number <= 0, got {c!r}")


def _seed(*key: int) -> int:
    return int(np.random.SeedSequence(list(key)).generate_state(1)[0])


def _start_robot(name: str, device: Any = "cpu"):
    """The learner of the starting robot (a shipped name or a robot checkpoint) on ``device``,
    the episodes it had trained and its label."""
    from crowdnav_mz.agents import shipped
    from crowdnav_mz.agents.checkpoint import load_checkpoint

    path = shipped.path(name) if name in shipped.available() else Path(name)
    if not path.is_file():
        raise ValueError(f"robot_init {name!r} is neither a shipped robot"
                         f" ({', '.join(shipped.available())}) nor a robot checkpoint file")
    ckpt = load_checkpoint(path, device=device)
    return ckpt.learner, ckpt.episode, ckpt.label


def _snapshot(learner: Any, name: str):
    """A frozen copy of the robot as it is (a :class:`~crowdnav_mz.agents.d3qn.D3QNRobot`)."""
    from crowdnav_mz.agents.checkpoint import checkpoint_dict, learner_from_dict
    from crowdnav_mz.agents.d3qn import D3QNRobot

    return D3QNRobot(learner_from_dict(checkpoint_dict(learner, label=name, scenario={},
                                                       episode=0)), name=name)


def train(o: Options) -> dict[str, Any]:
    """Run (or resume) a co-training run; returns the final summary."""
    import torch

    from crowdnav_mz.agents.checkpoint import as_arrays, as_tensors
    from crowdnav_mz.agents.checkpoint import checkpoint_dict as robot_checkpoint
    from crowdnav_mz.agents.d3qn import D3QNRobot, ReplayBuffer
    from crowdnav_mz.agents.ppo import checkpoint_dict as crowd_checkpoint
    from crowdnav_mz.agents.ppo import learning_copy
    from crowdnav_mz.crowd_training import crowd_net_from, crowd_update, pool_stats
    from crowdnav_mz.datafiles import COTRAIN_RESUME_FORMAT
    from crowdnav_mz.evaluation import progress_bar, robot_mix, run_episodes
    from crowdnav_mz.human_env import evaluate_crowd, make_vec_env
    from crowdnav_mz.metrics import step_discount, summarize
    from crowdnav_mz.policies.learned import Learned
    from crowdnav_mz.robot_training import play_and_learn
    from crowdnav_mz.scenario import load_scenario, scenario_to_dict
    from crowdnav_mz.wrappers import RobotEnv

    _check(o)
    device = resolve_device(o.device)
    torch.set_num_threads(o.threads)
    scenario = load_scenario(o.scenario, reward__collision=float(o.collision_reward))
    robot_scenario = load_scenario(o.scenario, robot__visible=True)
    if robot_scenario.robot.kinematics != "unicycle":
        raise ValueError(f"the D3QN robot needs unicycle kinematics; scenario {scenario.name!r} has"
                         f" {robot_scenario.robot.kinematics!r}")
    extra_robots = robot_mix(o.robots) if o.robots else []
    run_config = {k: v for k, v in asdict(o).items() if k not in NOT_RUN_OPTIONS}
    label = f"cotrained-{scenario.name}"
    with Run(o.out, o.resume, unit="round", total=o.rounds, made="made",
             resume_format=COTRAIN_RESUME_FORMAT, run_config=run_config, best_key="best_score",
             validate_every=1, checkpoint_every=1, progress=o.progress) as run:
        torch.manual_seed(o.seed)
        learner, init_episodes, init_label = _start_robot(o.robot_init, device)
        if o.robot_batches is not None:
            learner.train_config = replace(learner.train_config,
                                           batches_per_episode=o.robot_batches)
        tc = learner.train_config
        net, has_critic, crowd_data = crowd_net_from(o.crowd_init)
        hidden = net.hidden
        fresh_critic = not has_critic
        # rollouts act with the CPU net; the PPO epochs run on the device, on a copy
        train_net = learning_copy(net, device)
        optimizer = torch.optim.Adam(train_net.parameters(), lr=o.lr, eps=1e-5)
        buffer = ReplayBuffer(tc.buffer_size, robot_obs_dim(robot_scenario.n_humans, robot_scenario.robot.wall_nodes))
        rng = np.random.default_rng(np.random.SeedSequence([o.seed, 0xC07]))
        robot_episodes = crowd_updates = agent_steps = 0
        st = run.load()
        if st is not None:
            check_resume_options(st["run_config"], run_config, run.out)
            learner.load_training_state(st["learner"])
            buffer = ReplayBuffer.from_state_dict(as_arrays(st["buffer"]))
            rng.bit_generator.state = st["rng"]
            torch.set_rng_state(st["torch_rng"])
            net.load_state_dict(st["net"])
            train_net.load_state_dict(st["net"])
            optimizer.load_state_dict(st["optimizer"])
            robot_episodes, crowd_updates = st["robot_episodes"], st["crowd_updates"]
            agent_steps, fresh_critic = st["agent_steps"], st["fresh_critic"]
        run.begin(st, TRAIN_FIELDS, VAL_FIELDS, f"co-train a robot and a crowd on {scenario.name}")
        run.write_config({"options": run_config, "robot_init": init_label,
                          "robot_init_episodes": init_episodes,
                          "crowd_init": {k: crowd_data.get(k) for k in ("scenario", "update",
                                                                        "config")}})
        gamma = step_discount(robot_scenario.time_step_s, robot_scenario.robot.v_pref_mps)
        walls = [scenario.wall_segments().astype(np.float32)]
        scenario_dict = scenario_to_dict(robot_scenario)
        (run.out / "rounds").mkdir(exist_ok=True)
        for rnd in range(run.start, o.rounds):
            done = rnd + 1
            # --- robot phase: the robot learns among the crowd as it stands.
            t0 = time.perf_counter()
            crowd = Learned.from_weights(net.actor.state_dict())
            env = RobotEnv(robot_scenario, humans=crowd, split="train")
            robot = D3QNRobot(learner, label)
            events, returns, tds = [], [], []
            bar = progress_bar(o.robot_episodes, o.progress, f"round {done}: robot")
            try:
                for k in range(o.robot_episodes):
                    ep = play_and_learn(env, robot, learner, buffer, rng,
                                        seed=_seed(o.seed, 0x0B, rnd, k), eps=0.0, gamma=gamma,
                                        terminal_timeouts=False,
                                        episodes_played=init_episodes + robot_episodes + 1,
                                        out=run.out)
                    robot_episodes += 1
                    if robot_episodes % tc.target_update_episodes == 0:
                        learner.update_target()
                    events.append(ep["info"]["event"])
                    returns.append(ep["return"])
                    tds.append(ep["losses"]["td"])
                    if bar is not None:
                        bar.update(1)
            finally:
                env.close()
                if bar is not None:
                    bar.close()
            # --- crowd phase: the crowd learns with a frozen copy of that robot in the scene.
            t1 = time.perf_counter()
            frozen = _snapshot(learner, label)
            vec = make_vec_env(scenario, o.num_envs, 0, split="train",
                               robots=[frozen, *extra_robots], robot_near_miss=o.robot_near_miss,
                               human_near_miss=o.human_near_miss, near_miss_m=o.near_miss_m)
            stats_all, losses_all = [], []
            warm = o.critic_warmup if fresh_critic else 0
            bar = progress_bar(warm + o.crowd_updates, o.progress, f"round {done}: crowd")
            try:
                for u in range(warm + o.crowd_updates):
                    update = crowd_updates + u
                    losses, stats, _, _ = crowd_update(net, optimizer, [vec], walls, o, update,
                                                       run.out, train_actor=u >= warm,
                                                       train_net=train_net)
                    if u >= warm:
                        stats_all.append(stats)
                        losses_all.append(losses)
                    agent_steps += stats["agent_steps"]
                    if bar is not None:
                        bar.update(1)
            finally:
                vec.close()
                if bar is not None:
                    bar.close()
            crowd_updates += warm + o.crowd_updates
            fresh_critic = False
            t2 = time.perf_counter()

            pooled = pool_stats(stats_all)
            row = {"round": done, "robot_episodes": robot_episodes,
                   "robot_success_rate": events.count("success") / len(events),
                   "robot_collision_rate": events.count("collision") / len(events),
                   "robot_return": float(np.mean(returns)), "crowd_updates": crowd_updates,
                   "crowd_goal_rate": pooled["goal_rate"],
                   "crowd_collision_rate": pooled["collision_rate"],
                   "crowd_return": pooled["return"],
                   "policy_loss": float(np.mean([x["policy_loss"] for x in losses_all])),
                   "value_loss": float(np.mean([x["value_loss"] for x in losses_all])),
                   "td": float(np.nanmean(tds)) if not all(map(math.isnan, tds)) else math.nan,
                   "robot_s": t1 - t0, "crowd_s": t2 - t1, "wall_s": run.elapsed()}
            run.log(row, {f"train/{k}": row[k] for k in TRAIN_FIELDS[2:-3]},
                    {"robot": f"{row['robot_success_rate']:.2f}",
                     "crowd": f"{row['crowd_goal_rate']:.2f}"})
            # --- validation of both, each against the other as it now stands.
            crowd = Learned.from_weights(net.actor.state_dict())
            records = run_episodes(robot, robot_scenario, crowd, o.val_episodes, 0, split="val",
                                   progress=False)
            rs = summarize(records, gamma, robot_scenario.reward.discomfort_dist_m)
            cs = evaluate_crowd(crowd, scenario, episodes=o.val_episodes, split="val",
                                robots=[frozen],
                                robot_near_miss=o.robot_near_miss, near_miss_m=o.near_miss_m)
            metrics = {"robot_success_rate": rs["success_rate"],
                       "robot_collision_rate": rs["collision_rate"],
                       "robot_timeout_rate": rs["timeout_rate"],
                       "robot_navigation_time_s": rs["navigation_time_s"],
                       "crowd_goal_rate": cs["goal_rate"],
                       "crowd_human_collision_rate": cs["human_collision_rate"],
                       "crowd_robot_collision_rate": cs["robot_collision_rate"],
                       "crowd_robot_near_miss_rate": cs["robot_near_miss_rate"],
                       "crowd_time_to_goal_s": cs["time_to_goal_s"]}
            score = metrics["robot_success_rate"] + metrics["crowd_goal_rate"] \
                - metrics["crowd_robot_collision_rate"] - metrics["crowd_human_collision_rate"]
            run.validated(done, score, metrics, score=score)
            robot_file = robot_checkpoint(learner, label=label, scenario=scenario_dict,
                                          episode=init_episodes + robot_episodes,
                                          metrics={"validation": metrics, "round": done,
                                                   "robot_init": init_label})
            crowd_file = crowd_checkpoint(net, scenario.name, crowd_updates, agent_steps,
                                          {"validation": metrics, "round": done},
                                          {"hidden": hidden, "seed": o.seed,
                                           "cotrain": run_config}, critic=True)
            run.save(f"rounds/robot-{done}.pt", robot_file)
            run.save(f"rounds/crowd-{done}.pt", crowd_file)
            run.save("robot.pt", robot_file)
            run.save("crowd.pt", crowd_file)
            run.checkpoint(done, {"learner": learner.training_state(),
                                  "buffer": as_tensors(buffer.state_dict()),
                                  "rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state(),
                                  "net": net.state_dict(), "optimizer": cpu_copy(optimizer.state_dict()),
                                  "robot_episodes": robot_episodes, "crowd_updates": crowd_updates,
                                  "agent_steps": agent_steps, "fresh_critic": fresh_critic})
    return {"rounds": o.rounds, "robot_episodes": robot_episodes, "crowd_updates": crowd_updates,
            "validation": run.last_validation, "wall_s": run.elapsed(), "out": str(run.out)}
