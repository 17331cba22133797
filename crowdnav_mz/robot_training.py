"""Training a robot with D3QN: the options of ``python -m crowdnav_mz.train``, declared once
(:class:`Options`, :mod:`crowdnav_mz.cli`), and the training run (:func:`train`; the command's
docstring describes the recipe and the files).
"""

from __future__ import annotations

import json
import math
import subprocess
import time
from collections import deque
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from crowdnav_mz import cli
from crowdnav_mz.cli import option
from crowdnav_mz.agents.device import DEVICE_HELP, resolve_device
from crowdnav_mz.runs import KEPT_DIR, RESUME_FILE, Run, check_resume_options
from crowdnav_mz.spaces import N_ACTIONS

PROG = "python -m crowdnav_mz.train"

TRAIN_FIELDS = ["episode", "seed", "event", "steps", "time_s", "return", "epsilon", "success_rate_100",
                "intrinsic_reward", "td", "td_simulated", "predictor", "curiosity", "buffer",
                "updates", "act_s", "learn_s", "wall_s"]
VAL_FIELDS = ["episode", "success_rate", "collision_rate", "timeout_rate", "navigation_time_s",
              "average_return", "best", "wall_s"]

_FADE = (3000, 6000)


@dataclass
class Options:
    """Command-line options of the trainer (also usable from Python: ``train(Options(...))``)."""

    scenario: str = option(
        "complex", "scenario name or .toml path (default complex); several, comma-separated"
                   " (doorway,cluttered), train one robot on all of them: episodes take the"
                   " scenarios in turn, each has its own replay of --buffer-size / k transitions,"
                   " the gradient steps draw their batches from each in turn, and validation runs"
                   " --val-episodes on each")
    agent: str = option("hyp2nav", "hyp2nav: HyperPlanner head; sgd3qn: Euclidean head",
                        choices=["hyp2nav", "sgd3qn"])
    embedding_dim: int | None = option(
        None, "embedding size E of the head (default: 2 for hyp2nav; for sgd3qn SG-D3QN's own"
              " 128-wide dueling head unless given)", type=int)
    curiosity: str = option("hyper", "exploration: HyperCuriosity, ICM, RE3 or none (epsilon-greedy)",
                            choices=["hyper", "icm", "re3", "none"])
    curvature: float = option(1.0, "curvature c of the ball")
    discomfort: float | None = option(
        None, "train with this weight of the reward's discomfort term instead of the scenario's"
              " (reward.discomfort, 1 in every shipped scenario): the training rewards, the"
              " planner's reward estimate and validation use it; the robot is tested on the"
              " scenario as it is", type=float, metavar="W")
    discomfort_dist: float | None = option(
        None, "train with the discomfort term charged within this distance (m) of a human"
              " instead of the scenario's (reward.discomfort_dist_m, 0.2 in every shipped"
              " scenario); like --discomfort, the training rewards, the planner's reward estimate"
              " and validation use it, and the robot is tested on the scenario as it is",
        type=float, metavar="M")
    humans: str | None = option(
        None, "crowd policy (a registered name or package.module:Class; default: the scenario's)")
    episodes: int = option(10_000, "training episodes in total")
    seed: int = option(0, "seed of the whole run")
    out: str = option("runs/hyp2nav", "output directory (default runs/<scenario>-<agent>-<seed>)",
                      cli_default=None)
    resume: bool = option(False, "continue the run in --out from its last checkpoint")
    init: str | None = option(
        None, "start from the networks (Q, state predictor and, where saved, curiosity) of this"
              " trained robot: a robot checkpoint (.pt) or a shipped robot's name; its model must"
              " be the run's (agent, E, curiosity, curvature, wall nodes). The target network"
              " starts as its Q; replay, optimisers and the episode count start fresh")
    validate_every: int = option(500, "episodes between validations")
    val_episodes: int = option(100, "validation episodes")
    checkpoint_every: int = option(100, "episodes between last.pt/resume.pt checkpoints")
    keep_checkpoints: bool = option(
        False, "also keep each validation's robot checkpoint as checkpoints/episode-NNNNN.pt"
               " (for studies along training; it does not change the run)")
    batches_per_episode: int = option(50, "gradient steps per episode")
    batch_size: int = option(100, "transitions per batch")
    buffer_size: int = option(100_000, "replay capacity")
    target_update_episodes: int = option(500, "episodes between hard target-network updates",
                                         flag="--target-update")
    lr: float = option(1e-3, "Adam learning rate of Q and the predictor")
    centre_intrinsic: bool = option(
        True, "subtract the batch's mean intrinsic reward before it enters the TD targets (default"
              " on; --no-centre-intrinsic is the reference's raw bonus, which makes hovering short"
              " of the goal pay once it grows)")
    intrinsic_cap: float | None = option(
        None, "scale the intrinsic rewards so that their running mean is at most C per step"
              " (default: no cap, the reference's scale)", type=float, metavar="C")
    intrinsic_fade: tuple[int, int] | None = option(
        _FADE, "weight the intrinsic rewards 1 up to episode START, falling linearly to 0 at"
               f" episode END (default {_FADE[0]} {_FADE[1]}: runs of at most {_FADE[0]} episodes"
               " never fade)", type=int, nargs=2, metavar=("START", "END"),
        off=("--no-intrinsic-fade", "keep the intrinsic rewards' weight at 1 throughout (the"
                                    " reference's recipe, and this trainer's before the fade"
                                    " became the default)"))
    timeouts: str = option(
        "truncate", "how a timed-out episode's last transition enters the replay: 'truncate'"
                    " bootstraps it (default), 'terminal' stores it as terminal (its step reward,"
                    " no bootstrap, no time-out penalty) as the reference's trainer does, so"
                    " hovering short of the goal until the time-out is worth nothing",
        choices=["truncate", "terminal"])
    step_penalty: float = option(
        0.0, "subtract P from every step's reward in the TD targets (default 0, the reference's"
             " targets): waiting then costs P a step rather than only a discount; the"
             " environment's reward and evaluation are unchanged", type=float, metavar="P")
    epsilon_floor: float = option(
        0.0, "with curiosity, act epsilon-greedily with epsilon = F times the part of the"
             " intrinsic bonus faded so far (default 0: no random actions, the reference's"
             " recipe)", type=float, metavar="F")
    threads: int = option(
        2, "CPU threads: 2 or more run the curiosity and predictor parts of each gradient step"
           " beside the Q part, each with threads // 2 torch threads (the same results as 1)")
    device: str = option("auto", DEVICE_HELP + "; not part of the run: --resume may change it")
    compile: bool = option(
        True, "run the training step and the planner through torch.compile (default on; the"
              " first episodes wait about a minute for it)")
    progress: bool = option(True, "no progress bar", flag="--no-progress")


NOT_RUN_OPTIONS = ("resume", "episodes", "progress", "out", "compile", "keep_checkpoints", "device")
"""Options that do not change what a run computes: left out of its saved configuration, so a
resume may change them."""

LEGACY_OPTIONS = {"centre_intrinsic": False, "intrinsic_cap": None, "intrinsic_fade": None,
                  "timeouts": "truncate", "init": None, "step_penalty": 0.0, "epsilon_floor": 0.0,
                  "discomfort": None, "discomfort_dist": None}
"""What runs started before an option existed trained with: the option's value for them."""


def default_out(o: Options) -> str:
    """The run directory of ``o`` when ``--out`` is not given."""
    stem = "+".join(Path(name).stem for name in scenario_names(o.scenario))
    return f"runs/{stem}-{o.agent}-{o.curiosity}-seed{o.seed}"


def scenario_names(spec: str) -> list[str]:
    """The scenarios of ``--scenario``: one name or path, or several separated by commas."""
    names = [n.strip() for n in str(spec).split(",")]
    if any(not n for n in names):
        raise ValueError(f"--scenario {spec!r}: an empty name between commas")
    if len(set(names)) != len(names):
        raise ValueError(f"--scenario {spec!r} names a scenario twice")
    return names


MIX_FIELDS = (("time_step_s", lambda s: s.time_step_s), ("robot.v_pref_mps", lambda s: s.robot.v_pref_mps),
              ("robot.radius_m", lambda s: s.robot.radius_m),
              ("robot.wall_nodes", lambda s: s.robot.wall_nodes), ("reward", lambda s: s.reward))
"""What every scenario of one run must share: they fix the learner's discount, its look-ahead
and reward estimate, and its observation's wall nodes."""


def load_scenarios(spec: str, discomfort: float | None = None,
                   discomfort_dist: float | None = None) -> list[Any]:
    """The scenarios of ``--scenario`` loaded (with ``reward.discomfort`` replaced by
    ``discomfort`` and ``reward.discomfort_dist_m`` by ``discomfort_dist``, each unless None);
    several must agree on :data:`MIX_FIELDS` and use unicycle kinematics, else ``ValueError``
    naming the scenario and what differs."""
    from crowdnav_mz.scenario import load_scenario

    overrides = {} if discomfort is None else {"reward.discomfort": discomfort}
    if discomfort_dist is not None:
        overrides["reward.discomfort_dist_m"] = discomfort_dist
    scenarios = [load_scenario(n, **overrides) for n in scenario_names(spec)]
    for sc in scenarios:
        if sc.robot.kinematics != "unicycle":
            raise ValueError(f"the D3QN learner needs unicycle kinematics; scenario {sc.name!r}"
                             f" has {sc.robot.kinematics!r} (override with robot__kinematics)")
    first = scenarios[0]
    for sc in scenarios[1:]:
        for field, get in MIX_FIELDS:
            if get(sc) != get(first):
                raise ValueError(f"scenarios {first.name!r} and {sc.name!r} differ in {field}"
                                 f" ({get(first)!r} against {get(sc)!r}); one robot trains only on"
                                 " scenarios that share time step, robot speed and radius, wall"
                                 " nodes and reward")
    if len({sc.name for sc in scenarios}) != len(scenarios):
        raise ValueError(f"--scenario {spec!r} names a scenario twice")
    return scenarios


def saved_options(options: Mapping[str, Any], **values: Any) -> Options:
    """The :class:`Options` of a run from the options its ``config.json`` (or ``resume.pt``)
    saved, with :data:`LEGACY_OPTIONS` where it has none and ``values`` (``episodes``, ``out``,
    which a run does not save) added."""
    known = {f.name for f in fields(Options)}
    saved = {k: v for k, v in {**LEGACY_OPTIONS, **options}.items() if k in known}
    if saved.get("intrinsic_fade") is not None:
        saved["intrinsic_fade"] = tuple(saved["intrinsic_fade"])
    return Options(**{**saved, **values})


def command_line(o: Options) -> str:
    """The shortest command that trains the run of ``o`` (``--resume`` left out)."""
    return cli.command_line(PROG, o, skip=("resume",))


def _git_commit() -> str:
    """The commit of the code that trains (``+uncommitted changes`` if tracked files differ), or
    ``"unknown"`` outside a git checkout."""
    repo = Path(__file__).resolve().parent.parent
    try:
        head = subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(repo), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+uncommitted changes" if dirty else "")


def _commits(run: Run) -> list[dict[str, Any]]:
    """The commits that trained the run, each with the episode it took over from: those of its
    ``config.json`` and, if another, this one from the run's first episode now."""
    commits = []
    if run.start > 0 and (run.out / "config.json").exists():
        commits = json.loads((run.out / "config.json").read_text()).get("commits", [])
    commit = _git_commit()
    if not commits or commits[-1]["commit"] != commit:
        commits.append({"commit": commit, "from_episode": run.start})
    return commits


def _episode_seed(seed: int, episode: int) -> int:
    return int(np.random.SeedSequence([seed, episode]).generate_state(1)[0])


def _model_config(o: Options, scenario: Any):
    """The model of the run: the options' agent, head and curiosity, reading the scenario's
    wall nodes (``robot.wall_nodes``)."""
    from crowdnav_mz.agents.networks import ModelConfig

    e = o.embedding_dim
    if e is None and o.agent == "hyp2nav":
        e = 2
    return ModelConfig(agent=o.agent, embedding_dim=e, curiosity=o.curiosity, curvature=o.curvature,
                       wall_nodes=scenario.robot.wall_nodes)


def _init_source(o: Options, mc: Any) -> Any:
    """The learner of robot ``o.init`` (checked before the run starts): ``ValueError`` for a name
    that is neither a checkpoint nor a shipped robot, and naming both models when its model is
    not ``mc``."""
    from crowdnav_mz.agents import shipped
    from crowdnav_mz.agents.checkpoint import load_robot

    if o.init in shipped.available():
        source = load_robot(pretrained=o.init).learner
    elif str(o.init).endswith(".pt"):
        source = load_robot(checkpoint=o.init).learner
    else:
        raise ValueError(f"--init {o.init!r}: give a robot checkpoint (.pt) or a shipped robot"
                         f" ({', '.join(shipped.available())})")
    if source.model_config != mc:
        raise ValueError(f"--init {o.init!r} is a {source.model_config.to_dict()} robot; this run"
                         f" trains {mc.to_dict()}: give the run the same agent, --embedding-dim,"
                         " --curiosity, --curvature and scenario wall nodes")
    return source


def check_options(o: Options) -> None:
    """``ValueError`` naming the option for values the trainer refuses (before anything runs)."""
    for name in ("episodes", "validate_every", "val_episodes", "checkpoint_every", "threads"):
        v = getattr(o, name)
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be a positive integer, got {v!r}")
    if o.seed < 0:
        raise ValueError(f"--seed must be a non-negative integer, got {o.seed}")
    for name, hi in (("step_penalty", math.inf), ("epsilon_floor", 1.0)):
        v = getattr(o, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and 0 <= v <= hi):
            span = "in [0, 1]" if hi == 1.0 else "a finite number >= 0"
            raise ValueError(f"--{name.replace('_', '-')} must be {span}, got {v!r}")
    for name in ("discomfort", "discomfort_dist"):
        v = getattr(o, name)
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))
                              or not (math.isfinite(v) and v >= 0)):
            raise ValueError(f"--{name.replace('_', '-')} must be a finite number >= 0, got {v!r}")
    if o.timeouts not in ("truncate", "terminal"):
        raise ValueError(f"--timeouts must be 'truncate' or 'terminal', got {o.timeouts!r}")


def _label(mc) -> str:
    head = f"E={mc.embedding_dim}" if mc.embedding_dim else "dueling-128"
    return f"{mc.agent}({head}, curiosity={mc.curiosity})"


def _upgrade(saved: dict[str, Any], o: Options, train_keys: set[str]) -> None:
    """Bring a resumed run's saved configuration to today's keys (:data:`LEGACY_OPTIONS`), and
    let it switch between 1, 2 and 3 threads (one torch thread per half: the same arithmetic)."""
    for k, v in LEGACY_OPTIONS.items():
        saved["options"].setdefault(k, v)
        if k in train_keys:
            saved["train"].setdefault(k, v)
    saved["model"].setdefault("wall_nodes", 0)        # runs from before wall nodes
    if saved["options"].get("threads") in (1, 2, 3) and o.threads in (1, 2, 3):
        saved["options"]["threads"] = o.threads


def play_and_learn(env: Any, robot: Any, learner: Any, buffer: Any, rng: np.random.Generator, *,
                   seed: int, eps: float, gamma: float, terminal_timeouts: bool,
                   episodes_played: int, out: Any, replay: Any = None) -> dict[str, Any]:
    """One training episode of the D3QN robot: play episode ``seed`` of ``env`` (a
    :class:`crowdnav_mz.wrappers.RobotEnv`) with ``robot`` (ε-greedy with ``eps``, the random
    actions drawn from ``rng``) into ``buffer``, then, once it holds a batch, take the learner's
    gradient steps for the ``episodes_played``-th episode (batches sampled from ``rng``).
    ``replay``, a list of buffers (one per scenario of a mixed run, ``buffer`` among them),
    gives the batches instead: the gradient steps take them from each buffer that holds a batch
    in turn.

    Returns the episode's last ``info``, its discounted ``return`` (``gamma`` per step), its
    ``steps``, the mean ``losses`` (NaN before learning starts) and ``learn_start`` (when the
    gradient steps began, ``time.perf_counter``). ``FloatingPointError`` naming the run
    directory ``out`` on a non-finite loss."""
    tc = learner.train_config
    obs, _ = env.reset(seed=seed)
    ret, steps, disc = 0.0, 0, 1.0
    while True:
        if eps > 0 and rng.random() < eps:
            action = int(rng.integers(N_ACTIONS))
        else:
            action = robot.act_while_training(obs)
        next_obs, reward, terminated, truncated, info = env.step(action)
        buffer.add(obs, action, reward, terminated or (terminal_timeouts and truncated), next_obs)
        ret += disc * reward
        disc *= gamma
        steps += 1
        obs = next_obs
        if terminated or truncated:
            break
    t_learn = time.perf_counter()
    losses = {"td": math.nan, "td_simulated": math.nan, "predictor": math.nan,
              "curiosity": math.nan, "intrinsic_reward": math.nan}
    learner.intrinsic_weight = tc.intrinsic_weight(episodes_played)
    ready = [b for b in (replay if replay is not None else [buffer]) if b.size >= tc.batch_size]
    if ready:
        acc = {k: 0.0 for k in losses}
        for j in range(tc.batches_per_episode):
            for k, v in learner.update(ready[j % len(ready)].sample(rng, tc.batch_size)).items():
                acc[k] += v
        losses = {k: v / tc.batches_per_episode for k, v in acc.items()}
        bad = [k for k, v in losses.items() if not math.isfinite(v)]
        if bad:
            raise FloatingPointError(
                f"episode {episodes_played}: non-finite {', '.join(bad)} during training; the"
                f" last checkpoint in {str(out)!r} is from before it")
    return {"info": info, "return": ret, "steps": steps, "losses": losses, "learn_start": t_learn}


def train(o: Options) -> dict[str, Any]:
    """Run (or resume) a training run; returns the final summary."""
    import torch

    from crowdnav_mz.agents.checkpoint import (RESUME_FORMAT, as_arrays, as_tensors,
                                               checkpoint_dict)
    from crowdnav_mz.agents.d3qn import D3QNLearner, D3QNRobot, ReplayBuffer, TrainConfig
    from crowdnav_mz.evaluation import run_episodes
    from crowdnav_mz.metrics import step_discount, summarize
    from crowdnav_mz.scenario import scenario_to_dict
    from crowdnav_mz.wrappers import RobotEnv

    check_options(o)
    device = resolve_device(o.device)
    torch.set_num_threads(max(1, o.threads // 2))
    scenarios = load_scenarios(o.scenario, o.discomfort, o.discomfort_dist)
    scenario, k = scenarios[0], len(scenarios)
    if o.buffer_size // k < o.batch_size:
        raise ValueError(f"--buffer-size {o.buffer_size} over {k} scenarios leaves"
                         f" {o.buffer_size // k} transitions each, fewer than --batch-size"
                         f" {o.batch_size}")
    mc = _model_config(o, scenario)
    tc = TrainConfig(batch_size=o.batch_size, batches_per_episode=o.batches_per_episode,
                     buffer_size=o.buffer_size, target_update_episodes=o.target_update_episodes,
                     lr=o.lr, predictor_lr=o.lr, centre_intrinsic=o.centre_intrinsic,
                     intrinsic_cap=o.intrinsic_cap, intrinsic_fade=o.intrinsic_fade,
                     step_penalty=o.step_penalty, epsilon_floor=o.epsilon_floor)
    resuming = o.resume and (Path(o.out) / RESUME_FILE).is_file()
    init = _init_source(o, mc) if o.init is not None and not resuming else None
    run_config = {"options": {k: v for k, v in asdict(o).items() if k not in NOT_RUN_OPTIONS},
                  "model": mc.to_dict(), "train": asdict(tc)}
    with Run(o.out, o.resume, unit="episode", total=o.episodes, made="trained",
             resume_format=RESUME_FORMAT, run_config=run_config, best_key="best_return",
             validate_every=o.validate_every, checkpoint_every=o.checkpoint_every,
             progress=o.progress) as run:
        torch.manual_seed(o.seed)
        learner = D3QNLearner(mc, tc, time_step_s=scenario.time_step_s,
                              v_pref=scenario.robot.v_pref_mps, reward_weights=scenario.reward,
                              device=device)
        # the second thread splits a CPU step; a GPU runs each half's kernels in turn anyway
        learner.parallel = o.threads >= 2 and device.type == "cpu"
        if o.compile:
            learner.compile()
        envs = [RobotEnv(sc, humans=o.humans, split="train") for sc in scenarios]
        for env in envs:
            run.close_at_end(env)
        buffers = [ReplayBuffer(tc.buffer_size // k, env.observation_space.shape[0]) for env in envs]
        rng = np.random.default_rng(np.random.SeedSequence([o.seed, 0xD3]))
        recent: deque[int] = deque(maxlen=100)
        st = run.load()
        if st is None and init is not None:
            learner.load_networks(init.networks_state())
            learner.update_target()
        if st is not None:
            _upgrade(st["run_config"], o, {f.name for f in fields(TrainConfig)})
            try:
                check_resume_options(st["run_config"], run_config, run.out, "options",
                                     "model/train config")
            except ValueError as exc:
                if st["run_config"]["options"]["intrinsic_fade"] is None and o.intrinsic_fade is not None:
                    raise ValueError(f"{exc} (this run has no intrinsic fade: resume it with"
                                     " --no-intrinsic-fade)") from None
                raise
            learner.load_training_state(st["learner"])
            buffers = [ReplayBuffer.from_state_dict(as_arrays(b))
                       for b in (st["buffers"] if "buffers" in st else [st["buffer"]])]
            rng.bit_generator.state = st["rng"]
            torch.set_rng_state(st["torch_rng"])
            recent.extend(st["recent"])
        label = _label(mc)
        names = "+".join(sc.name for sc in scenarios)
        run.begin(st, TRAIN_FIELDS, VAL_FIELDS, f"train {label} on {names}")
        run.write_config({**run_config, "label": label, "device": str(device),
                          "parameters": learner.parameter_counts(),
                          "commits": _commits(run)})
        scenario_dict = scenario_to_dict(scenario) if k == 1 else {
            "name": names, "crowd": {"policy": "+".join(dict.fromkeys(sc.crowd.policy for sc in scenarios))},
            "mix": [scenario_to_dict(sc) for sc in scenarios]}
        gamma = step_discount(scenario.time_step_s, scenario.robot.v_pref_mps)
        terminal_timeouts = o.timeouts == "terminal"
        robot = D3QNRobot(learner, label)
        for episode in range(run.start, o.episodes):
            seed = _episode_seed(o.seed, episode)
            eps = tc.epsilon(episode, mc.curiosity)
            t_act = time.perf_counter()
            env, buffer = envs[episode % k], buffers[episode % k]
            ep = play_and_learn(env, robot, learner, buffer, rng, seed=seed, eps=eps, gamma=gamma,
                                terminal_timeouts=terminal_timeouts, episodes_played=episode + 1,
                                out=run.out, replay=buffers if k > 1 else None)
            info, ret, steps, losses, t_learn = (ep["info"], ep["return"], ep["steps"],
                                                 ep["losses"], ep["learn_start"])
            recent.append(info["event"] == "success")
            t_end = time.perf_counter()
            done = episode + 1
            if done % tc.target_update_episodes == 0:
                learner.update_target()
            row = {"episode": done, "seed": seed, "event": info["event"], "steps": steps,
                   "time_s": info["time_s"], "return": ret, "epsilon": eps,
                   "success_rate_100": sum(recent) / len(recent),
                   "buffer": sum(b.size for b in buffers),
                   "updates": learner.updates, "act_s": t_learn - t_act,
                   "learn_s": t_end - t_learn, "wall_s": run.elapsed(), **losses}
            run.log(row, {"charts/return": ret, "charts/success_rate_100": row["success_rate_100"],
                          "charts/epsilon": eps, "charts/episode_time_s": info["time_s"],
                          "charts/intrinsic_reward": losses["intrinsic_reward"],
                          "losses/td": losses["td"], "losses/td_simulated": losses["td_simulated"],
                          "losses/predictor": losses["predictor"],
                          "losses/curiosity": losses["curiosity"]},
                    {"success": f"{row['success_rate_100']:.2f}", "ret": f"{ret:.3f}",
                     "r_int": f"{losses['intrinsic_reward']:.3g}"})
            if run.validation_due(done):
                records = [r for sc in scenarios
                           for r in run_episodes(robot, sc, o.humans, o.val_episodes, 0, split="val",
                                                 progress=False)]
                s = summarize(records, gamma, scenario.reward.discomfort_dist_m)
                metrics = {k: s[k] for k in ("success_rate", "collision_rate", "timeout_rate",
                                             "navigation_time_s", "average_return")}
                validated = checkpoint_dict(learner, label=label, scenario=scenario_dict,
                                            episode=done, metrics={"validation": metrics})
                if run.validated(done, s["average_return"], metrics):
                    run.save("best.pt", validated)
                if o.keep_checkpoints:
                    run.save(f"{KEPT_DIR}/episode-{done:05d}.pt", validated)
            if run.checkpoint_due(done):
                run.save("last.pt", checkpoint_dict(learner, label=label, scenario=scenario_dict,
                                                    episode=done,
                                                    metrics={"validation": run.last_validation}))
                run.checkpoint(done, {"learner": learner.training_state(),
                                      **({"buffer": as_tensors(buffers[0].state_dict())} if k == 1
                                         else {"buffers": [as_tensors(b.state_dict()) for b in buffers]}),
                                      "rng": rng.bit_generator.state,
                                      "torch_rng": torch.get_rng_state(), "recent": list(recent)})
    return {"episodes": o.episodes, "best_validation_return": run.best,
            "validation": run.last_validation, "wall_s": run.elapsed(),
            "parameters": learner.parameter_counts(), "out": str(run.out)}
