"""Train a robot with D3QN: ``python -m crowdnav_mz.train --scenario complex``.

Defaults reproduce the paper's Hyp²Nav (HyperPlanner head with E = 2, HyperCuriosity) with the
reference values of SPEC section 5: 10,000 episodes, replay 100,000, 50 batches of 100 after every
episode, hard target update every 500 episodes, validation on 100 episodes of the validation
split every 500, Adam lr 1e-3 (curiosity 1e-4). ``--agent sgd3qn`` trains the Euclidean SG-D3QN
(its own dueling head, or the Euclidean mirror of the HyperPlanner head with ``--embedding-dim``);
``--curiosity hyper|icm|re3|none`` picks the exploration.

Two departures from the reference recipe are on by default, both against the robot learning to
hover short of its goal for the curiosity bonus (``docs/design.md``): the batch's mean intrinsic
reward is subtracted before it enters the TD targets (``--no-centre-intrinsic`` turns it off), and
the intrinsic rewards' weight falls linearly from 1 at episode 3,000 to 0 at episode 6,000
(``--intrinsic-fade START END`` moves it; ``--no-intrinsic-fade`` keeps the weight at 1, as the
reference does). Runs of at most 3,000 episodes never fade.

Training episodes use the *train* split with seeds derived from ``--seed`` and the episode number;
validation always uses the same 100 validation-split seeds; test seeds are never touched.

Output directory ``--out``:

* ``best.pt`` — checkpoint with the best validation average return; ``last.pt`` — the latest.
  Both are small (:mod:`crowdnav_mz.agents.checkpoint`) and load with
  ``python -m crowdnav_mz.evaluate --checkpoint PATH``.
* ``resume.pt`` — everything ``--resume`` needs to continue exactly where the last checkpoint left
  off (replay buffer, optimisers, target network, random generators, counters), format
  ``"crowdnav-mz/resume"``: tensors and plain Python values only (the replay buffer's arrays as
  tensors, the generator's state as a dict of ints), so it loads as data
  (:func:`crowdnav_mz.agents.checkpoint.load_data`); files from before, with numpy arrays and no
  format, still resume.
* ``train.csv`` (one row per episode: outcome, return, losses, intrinsic reward, and the seconds
  spent acting — environment and planning — and learning), ``validation.csv`` and TensorBoard event files in ``tb/``
  (``charts/``, ``losses/``, ``val/`` namespaces).

All files are written atomically. The same ``--seed`` (and ``--threads``) gives the same run, and
a run killed and resumed ends with the same weights as one left alone. ``--resume`` first
removes the temporary files a killed write left, drops the CSV rows and TensorBoard events
logged after the checkpoint (each step is logged once), and refuses an ``--episodes`` below the
episodes already trained; at exactly that many it says there is nothing to do. A full disk, an
``--out`` that is a file or a ``resume.pt`` that is not this trainer's is one line of error.

``--threads N`` (default 2): with N ≥ 2 the curiosity module's and the state predictor's parts of
each gradient step run on a second thread beside the Q network's part
(:meth:`~crowdnav_mz.agents.d3qn.D3QNLearner.update`), and each of the two threads uses N // 2
torch threads; with N = 1 everything runs on one. The arithmetic is the same, so ``--threads 1``,
2 and 3 give the same run, and ``--resume`` may switch between them.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import deque
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from crowdnav_mz.files import write_atomically
from crowdnav_mz.runlog import CommandParser, USER_ERRORS, fail

TRAIN_FIELDS = ["episode", "seed", "event", "steps", "time_s", "return", "epsilon", "success_rate_100",
                "intrinsic_reward", "td", "td_simulated", "predictor", "curiosity", "buffer",
                "updates", "act_s", "learn_s", "wall_s"]
VAL_FIELDS = ["episode", "success_rate", "collision_rate", "timeout_rate", "navigation_time_s",
              "average_return", "best", "wall_s"]


@dataclass
class Options:
    """Command-line options of the trainer (also usable from Python: ``train(Options(...))``)."""

    scenario: str = "complex"
    agent: str = "hyp2nav"
    embedding_dim: int | None = None
    curiosity: str = "hyper"
    curvature: float = 1.0
    humans: str | None = None
    episodes: int = 10_000
    seed: int = 0
    out: str = "runs/hyp2nav"
    resume: bool = False
    validate_every: int = 500
    val_episodes: int = 100
    checkpoint_every: int = 100
    batches_per_episode: int = 50
    batch_size: int = 100
    buffer_size: int = 100_000
    target_update_episodes: int = 500
    lr: float = 1e-3
    centre_intrinsic: bool = True
    intrinsic_cap: float | None = None
    intrinsic_fade: tuple[int, int] | None = (3000, 6000)
    timeouts: str = "truncate"
    threads: int = 2
    compile: bool = True
    progress: bool = True


def _git_commit() -> str:
    """The commit of the code that trains (``+uncommitted changes`` if tracked files differ), or
    ``"unknown"`` outside a git checkout."""
    import subprocess

    repo = Path(__file__).resolve().parent.parent
    try:
        head = subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(repo), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+uncommitted changes" if dirty else "")


def _episode_seed(seed: int, episode: int) -> int:
    return int(np.random.SeedSequence([seed, episode]).generate_state(1)[0])


def _model_config(o: Options):
    from crowdnav_mz.agents.networks import ModelConfig

    e = o.embedding_dim
    if e is None and o.agent == "hyp2nav":
        e = 2
    return ModelConfig(agent=o.agent, embedding_dim=e, curiosity=o.curiosity, curvature=o.curvature)


def _check_options(o: Options) -> None:
    for name in ("episodes", "validate_every", "val_episodes", "checkpoint_every", "threads"):
        v = getattr(o, name)
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be a positive integer, got {v!r}")
    if o.seed < 0:
        raise ValueError(f"--seed must be a non-negative integer, got {o.seed}")
    if o.timeouts not in ("truncate", "terminal"):
        raise ValueError(f"--timeouts must be 'truncate' or 'terminal', got {o.timeouts!r}")


def _label(o: Options, mc) -> str:
    head = f"E={mc.embedding_dim}" if mc.embedding_dim else "dueling-128"
    return f"{mc.agent}({head}, curiosity={mc.curiosity})"


def train(o: Options) -> dict[str, Any]:
    """Run (or resume) a training run; returns the final summary."""
    import torch

    from crowdnav_mz.agents.checkpoint import (RESUME_FORMAT, RESUME_VERSION, as_arrays,
                                               as_tensors, load_data, save_checkpoint,
                                               save_torch_atomic)
    from crowdnav_mz.agents.d3qn import D3QNLearner, D3QNRobot, ReplayBuffer, TrainConfig
    from crowdnav_mz.evaluate import progress_bar, run_episodes
    from crowdnav_mz.metrics import summarize, step_discount
    from crowdnav_mz.runlog import (CSVLogger, TensorBoardWriter, check_resume_options,
                                    prepare_run_dir, truncate_csv_after, truncate_events_after)
    from crowdnav_mz.scenario import scenario_to_dict, load_scenario
    from crowdnav_mz.wrappers import RobotEnv

    _check_options(o)
    torch.set_num_threads(max(1, o.threads // 2))
    scenario = load_scenario(o.scenario)
    if scenario.robot.kinematics != "unicycle":
        raise ValueError(f"the D3QN learner needs unicycle kinematics; scenario {scenario.name!r}"
                         f" has {scenario.robot.kinematics!r} (override with robot__kinematics)")
    mc = _model_config(o)
    tc = TrainConfig(batch_size=o.batch_size, batches_per_episode=o.batches_per_episode,
                     buffer_size=o.buffer_size, target_update_episodes=o.target_update_episodes,
                     lr=o.lr, predictor_lr=o.lr, centre_intrinsic=o.centre_intrinsic,
                     intrinsic_cap=o.intrinsic_cap, intrinsic_fade=o.intrinsic_fade)
    out = Path(o.out)
    resume_path = out / "resume.pt"
    run_config = {"options": {k: v for k, v in asdict(o).items()
                              if k not in ("resume", "episodes", "progress", "out", "compile")},
                  "model": mc.to_dict(), "train": asdict(tc)}
    prepare_run_dir(out, o.resume)

    torch.manual_seed(o.seed)
    learner = D3QNLearner(mc, tc, time_step_s=scenario.time_step_s, v_pref=scenario.robot.v_pref_mps,
                          reward_weights=scenario.reward)
    learner.parallel = o.threads >= 2
    if o.compile:
        learner.compile()
    env = RobotEnv(scenario, humans=o.humans, split="train")
    buffer = ReplayBuffer(tc.buffer_size, env.observation_space.shape[0])
    rng = np.random.default_rng(np.random.SeedSequence([o.seed, 0xD3]))
    start, best_return = 0, -math.inf
    recent: deque[int] = deque(maxlen=100)
    wall_before = 0.0
    if o.resume and resume_path.exists():
        st = load_data(resume_path, RESUME_FORMAT)
        if st["episode"] > o.episodes:
            raise ValueError(f"--episodes {o.episodes} is fewer than the {st['episode']} episodes the"
                             f" run in {str(out)!r} has already trained; give --episodes"
                             f" {st['episode']} or more to resume it")
        # runs started before intrinsic centring existed trained without it
        st["run_config"]["options"].setdefault("centre_intrinsic", False)
        st["run_config"]["train"].setdefault("centre_intrinsic", False)
        st["run_config"]["options"].setdefault("intrinsic_cap", None)   # and before the cap
        st["run_config"]["train"].setdefault("intrinsic_cap", None)
        st["run_config"]["options"].setdefault("intrinsic_fade", None)  # and before the fade
        st["run_config"]["train"].setdefault("intrinsic_fade", None)
        st["run_config"]["options"].setdefault("timeouts", "truncate")
        saved_threads = st["run_config"]["options"].get("threads")
        if saved_threads in (1, 2, 3) and o.threads in (1, 2, 3):   # one torch thread per half:
            st["run_config"]["options"]["threads"] = o.threads      # the same arithmetic
        try:
            check_resume_options(st["run_config"], run_config, out, "options", "model/train config")
        except ValueError as exc:
            if st["run_config"]["options"]["intrinsic_fade"] is None and o.intrinsic_fade is not None:
                raise ValueError(f"{exc} (this run has no intrinsic fade: resume it with"
                                 " --no-intrinsic-fade)") from None
            raise
        learner.load_training_state(st["learner"])
        buffer = ReplayBuffer.from_state_dict(as_arrays(st["buffer"]))
        rng.bit_generator.state = st["rng"]
        torch.set_rng_state(st["torch_rng"])
        start, best_return = st["episode"], st["best_return"]
        recent.extend(st["recent"])
        wall_before = st["wall_s"]
        truncate_csv_after(out / "train.csv", "episode", start)
        truncate_csv_after(out / "validation.csv", "episode", start)
        if start == o.episodes:
            print(f"--resume: the run in {str(out)!r} has already trained its {start} episodes;"
                  " nothing to do (a larger --episodes trains on)", file=sys.stderr)
    elif o.resume:
        print(f"--resume: no {resume_path} yet; starting a new run", file=sys.stderr)
    if o.resume:
        truncate_events_after(out / "tb", start)      # the steps after the checkpoint come again
    commits = []
    if start > 0 and (out / "config.json").exists():
        commits = json.loads((out / "config.json").read_text()).get("commits", [])
    commit = _git_commit()
    if not commits or commits[-1]["commit"] != commit:
        commits.append({"commit": commit, "from_episode": start})
    config = json.dumps({**run_config, "label": _label(o, mc),
                         "parameters": learner.parameter_counts(), "commits": commits}, indent=1)
    write_atomically(out / "config.json", lambda file: file.write(config.encode("utf-8")))
    scenario_dict = scenario_to_dict(scenario)
    label = _label(o, mc)
    gamma = step_discount(scenario.time_step_s, scenario.robot.v_pref_mps)
    terminal_timeouts = o.timeouts == "terminal"

    train_log = CSVLogger(out / "train.csv", TRAIN_FIELDS, append=start > 0)
    val_log = CSVLogger(out / "validation.csv", VAL_FIELDS, append=start > 0)
    tb = TensorBoardWriter(out / "tb", filename_suffix=f".from{start}")
    bar = progress_bar(o.episodes, o.progress, f"train {label} on {scenario.name}")
    if bar is not None:
        bar.update(start)
    t0 = time.perf_counter() - wall_before
    robot = D3QNRobot(learner, label)
    last_val: dict[str, Any] = {}
    try:
        for episode in range(start, o.episodes):
            seed = _episode_seed(o.seed, episode)
            eps = tc.epsilon(episode, mc.curiosity)
            t_act = time.perf_counter()
            obs, _ = env.reset(seed=seed)
            ret, steps, disc = 0.0, 0, 1.0
            while True:
                if eps > 0 and rng.random() < eps:
                    action = int(rng.integers(81))
                else:
                    action = robot.act(obs)
                next_obs, reward, terminated, truncated, info = env.step(action)
                buffer.add(obs, action, reward, terminated or (terminal_timeouts and truncated), next_obs)
                ret += disc * reward
                disc *= gamma
                steps += 1
                obs = next_obs
                if terminated or truncated:
                    break
            t_learn = time.perf_counter()
            recent.append(info["event"] == "success")
            losses = {"td": math.nan, "td_simulated": math.nan, "predictor": math.nan,
                      "curiosity": math.nan, "intrinsic_reward": math.nan}
            learner.intrinsic_weight = tc.intrinsic_weight(episode + 1)
            if buffer.size >= tc.batch_size:
                acc = {k: 0.0 for k in losses}
                for _ in range(tc.batches_per_episode):
                    for k, v in learner.update(buffer.sample(rng, tc.batch_size)).items():
                        acc[k] += v
                losses = {k: v / tc.batches_per_episode for k, v in acc.items()}
                bad = [k for k, v in losses.items() if not math.isfinite(v)]
                if bad:
                    raise FloatingPointError(
                        f"episode {episode + 1}: non-finite {', '.join(bad)} during training; the"
                        f" last checkpoint in {str(out)!r} is from before it")
            t_end = time.perf_counter()
            done_eps = episode + 1
            if done_eps % tc.target_update_episodes == 0:
                learner.update_target()
            wall = time.perf_counter() - t0
            row = {"episode": done_eps, "seed": seed, "event": info["event"], "steps": steps,
                   "time_s": info["time_s"], "return": ret, "epsilon": eps,
                   "success_rate_100": sum(recent) / len(recent), "buffer": buffer.size,
                   "updates": learner.updates, "act_s": t_learn - t_act,
                   "learn_s": t_end - t_learn, "wall_s": wall, **losses}
            train_log.log(row)
            tb.add_scalars({"charts/return": ret, "charts/success_rate_100": row["success_rate_100"],
                            "charts/epsilon": eps, "charts/episode_time_s": info["time_s"],
                            "charts/intrinsic_reward": losses["intrinsic_reward"],
                            "losses/td": losses["td"], "losses/td_simulated": losses["td_simulated"],
                            "losses/predictor": losses["predictor"],
                            "losses/curiosity": losses["curiosity"]}, done_eps)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(success=f"{row['success_rate_100']:.2f}", ret=f"{ret:.3f}",
                                r_int=f"{losses['intrinsic_reward']:.3g}")

            is_last = done_eps == o.episodes
            if done_eps % o.validate_every == 0 or is_last:
                records = run_episodes(robot, scenario, o.humans, o.val_episodes, 0, split="val",
                                       progress=False)
                s = summarize(records, gamma, scenario.reward.discomfort_dist_m)
                improved = s["average_return"] > best_return
                if improved:
                    best_return = s["average_return"]
                last_val = {k: s[k] for k in ("success_rate", "collision_rate", "timeout_rate",
                                              "navigation_time_s", "average_return")}
                val_log.log({"episode": done_eps, **last_val, "best": improved,
                             "wall_s": time.perf_counter() - t0})
                tb.add_scalars({f"val/{k}": v for k, v in last_val.items()}, done_eps)
                if improved:
                    save_checkpoint(out / "best.pt", learner, label=label, scenario=scenario_dict,
                                    episode=done_eps, metrics={"validation": last_val})
            if done_eps % o.checkpoint_every == 0 or is_last or done_eps % o.validate_every == 0:
                save_checkpoint(out / "last.pt", learner, label=label, scenario=scenario_dict,
                                episode=done_eps, metrics={"validation": last_val})
                save_torch_atomic({"format": RESUME_FORMAT, "version": RESUME_VERSION,
                                   "run_config": run_config, "episode": done_eps,
                                   "learner": learner.training_state(),
                                   "buffer": as_tensors(buffer.state_dict()),
                                   "rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state(),
                                   "best_return": best_return, "recent": list(recent),
                                   "wall_s": time.perf_counter() - t0}, resume_path)
                tb.flush()
    finally:
        if bar is not None:
            bar.close()
        train_log.close()
        val_log.close()
        tb.close()
        env.close()
    return {"episodes": o.episodes, "best_validation_return": best_return, "validation": last_val,
            "wall_s": time.perf_counter() - t0, "parameters": learner.parameter_counts(),
            "out": str(out)}


def main(argv: list[str] | None = None) -> int:
    d = Options()
    p = CommandParser(prog="python -m crowdnav_mz.train", description=__doc__.split("\n")[0])
    p.add_argument("--scenario", default=d.scenario, help="scenario name or .toml path (default complex)")
    p.add_argument("--agent", default=d.agent, choices=["hyp2nav", "sgd3qn"],
                   help="hyp2nav: HyperPlanner head; sgd3qn: Euclidean head")
    p.add_argument("--embedding-dim", type=int, default=None,
                   help="embedding size E of the head (default: 2 for hyp2nav; for sgd3qn SG-D3QN's"
                        " own 128-wide dueling head unless given)")
    p.add_argument("--curiosity", default=d.curiosity, choices=["hyper", "icm", "re3", "none"],
                   help="exploration: HyperCuriosity, ICM, RE3 or none (epsilon-greedy)")
    p.add_argument("--curvature", type=float, default=d.curvature, help="curvature c of the ball")
    p.add_argument("--humans", default=None,
                   help="crowd policy (a registered name or package.module:Class; default: the scenario's)")
    p.add_argument("--episodes", type=int, default=d.episodes, help="training episodes in total")
    p.add_argument("--seed", type=int, default=d.seed, help="seed of the whole run")
    p.add_argument("--out", default=None, help="output directory (default runs/<scenario>-<agent>-<seed>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument("--validate-every", type=int, default=d.validate_every, help="episodes between validations")
    p.add_argument("--val-episodes", type=int, default=d.val_episodes, help="validation episodes")
    p.add_argument("--checkpoint-every", type=int, default=d.checkpoint_every,
                   help="episodes between last.pt/resume.pt checkpoints")
    p.add_argument("--batches-per-episode", type=int, default=d.batches_per_episode, help="gradient steps per episode")
    p.add_argument("--batch-size", type=int, default=d.batch_size, help="transitions per batch")
    p.add_argument("--buffer-size", type=int, default=d.buffer_size, help="replay capacity")
    p.add_argument("--target-update", type=int, default=d.target_update_episodes,
                   help="episodes between hard target-network updates")
    p.add_argument("--lr", type=float, default=d.lr, help="Adam learning rate of Q and the predictor")
    p.add_argument("--centre-intrinsic", action=argparse.BooleanOptionalAction, default=d.centre_intrinsic,
                   help="subtract the batch's mean intrinsic reward before it enters the TD targets"
                        " (default on; --no-centre-intrinsic is the reference's raw bonus, which"
                        " makes hovering short of the goal pay once it grows)")
    p.add_argument("--intrinsic-cap", type=float, default=d.intrinsic_cap, metavar="C",
                   help="scale the intrinsic rewards so that their running mean is at most C per step"
                        " (default: no cap, the reference's scale)")
    fade = p.add_mutually_exclusive_group()
    fade.add_argument("--intrinsic-fade", type=int, nargs=2, default=d.intrinsic_fade,
                      metavar=("START", "END"),
                      help="weight the intrinsic rewards 1 up to episode START, falling linearly to 0"
                           f" at episode END (default {d.intrinsic_fade[0]} {d.intrinsic_fade[1]}: runs"
                           f" of at most {d.intrinsic_fade[0]} episodes never fade)")
    fade.add_argument("--no-intrinsic-fade", dest="intrinsic_fade", action="store_const", const=None,
                      help="keep the intrinsic rewards' weight at 1 throughout (the reference's recipe,"
                           " and this trainer's before the fade became the default)")
    p.add_argument("--timeouts", default=d.timeouts, choices=["truncate", "terminal"],
                   help="how a timed-out episode's last transition enters the replay: 'truncate'"
                        " bootstraps it (default), 'terminal' stores it as terminal (its step"
                        " reward, no bootstrap, no time-out penalty) as the reference's trainer"
                        " does, so hovering short of the goal until the time-out is worth nothing")
    p.add_argument("--threads", type=int, default=d.threads,
                   help="CPU threads: 2 or more run the curiosity and predictor parts of each"
                        " gradient step beside the Q part, each with threads // 2 torch threads"
                        " (the same results as 1)")
    p.add_argument("--compile", action=argparse.BooleanOptionalAction, default=d.compile,
                   help="run the training step and the planner through torch.compile (default on;"
                        " the first episodes wait about a minute for it)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    a = p.parse_args(argv)
    out = a.out or f"runs/{Path(a.scenario).stem}-{a.agent}-{a.curiosity}-seed{a.seed}"
    o = Options(scenario=a.scenario, agent=a.agent, embedding_dim=a.embedding_dim,
                curiosity=a.curiosity, curvature=a.curvature, humans=a.humans, episodes=a.episodes,
                seed=a.seed, out=out, resume=a.resume, validate_every=a.validate_every,
                val_episodes=a.val_episodes, checkpoint_every=a.checkpoint_every,
                batches_per_episode=a.batches_per_episode, batch_size=a.batch_size,
                buffer_size=a.buffer_size, target_update_episodes=a.target_update, lr=a.lr,
                centre_intrinsic=a.centre_intrinsic, intrinsic_cap=a.intrinsic_cap,
                intrinsic_fade=None if a.intrinsic_fade is None else tuple(a.intrinsic_fade),
                timeouts=a.timeouts, threads=a.threads, compile=a.compile, progress=not a.no_progress)
    try:
        summary = train(o)
    except USER_ERRORS as exc:
        fail(p, exc)
    print(json.dumps(summary, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
