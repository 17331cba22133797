"""Train a crowd model with PPO and parameter sharing: ``python -m crowdnav_mz.train_humans --scenario complex``.

Every human of :class:`crowdnav_mz.human_env.HumanCrowdEnv` (the scenario's crowd without a robot;
each human leaves the episode at its goal) is driven by one shared
:class:`~crowdnav_mz.policies.learned.CrowdPolicyNet`. The ParallelEnv is vectorised with SuperSuit
(:func:`crowdnav_mz.human_env.make_vec_env`: ``pettingzoo_env_to_vec_env_v1`` and
``concat_vec_envs_v1``; rows are humans), and each update is clipped PPO on one rollout:

* every update starts ``--num-envs`` fresh episodes (copy ``j`` seeded by the run's seed, the
  update number and ``j``) and runs ``--rollout`` steps; copies that finish start their next
  episode, which the rollout's end cuts (bootstrapped with the critic, like the time limit);
* rows of humans that have left their episode are masked out of every loss (``info["active"]``);
  a human's last step is terminal when it reached its goal and bootstrapped from its true last
  observation when the time limit cut it;
* GAE (γ, λ), advantages normalised per update, ``--epochs`` passes of ``--minibatches``
  minibatches, Adam, gradient norm clipped at 0.5;
* the humans' reward is the environment's (progress, goal, collision), with the collision weight
  ``--collision-reward`` (default −1.0 per overlapping step instead of the scenario's −0.25, the
  robot's weight: with −0.25, 37 % of validation humans still overlapped someone after 50
  updates, with −1.0 none did — one run each, seed 0).

``--scenario a,b,c`` trains one policy on several scenarios: each update collects one rollout
in each (``--num-envs`` copies of each) and takes its PPO steps on all of them together
(neighbour and wall slots padded to the widest scenario). The policy sees a scenario's walls as
neighbour slots (:mod:`crowdnav_mz.policies.learned`); in the humans env, ending a step overlapping
an obstacle costs the collision weight too.

Validation every ``--validate-every`` updates: ``--val-episodes`` episodes of the validation split
of each scenario with the deterministic policy; goal rate, collision rate, wall-hit rate and time
to goal averaged over the scenarios (:func:`crowdnav_mz.human_env.evaluate_crowd`); the score is
goal rate minus collision rate minus wall-hit rate.

Output directory ``--out``: ``best.pt`` (best validation score) and
``last.pt``, small checkpoints that load with ``--humans learned`` semantics
(``Learned(checkpoint=PATH)``, or ``--humans learned`` plus ``--humans-checkpoint`` where a command
has it); ``resume.pt`` (networks, optimiser, counters; format ``"crowdnav-mz/crowd-resume"``,
tensors and plain values, read as data only) for ``--resume``; ``train.csv`` (one row per
update), ``validation.csv`` and TensorBoard files in ``tb/``. All written atomically. Since each
update reseeds its episodes, a run killed and resumed ends with the same weights as one left alone,
and the same ``--seed`` gives the same run (one torch thread). ``--resume`` removes a killed
write's temporary files, drops what was logged after the checkpoint (each update is logged
once) and refuses an ``--updates`` below the updates already made.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from crowdnav_mz.files import write_atomically
from crowdnav_mz.runlog import CommandParser, USER_ERRORS, fail

TRAIN_FIELDS = ["update", "agent_steps", "episodes", "goal_rate", "collision_rate",
                "wall_hit_rate", "return",
                "policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction", "std",
                "rollout_s", "learn_s", "wall_s"]
VAL_FIELDS = ["update", "agent_steps", "goal_rate", "collision_rate", "wall_hit_rate",
              "success_rate", "time_to_goal_s", "score", "best", "wall_s"]


@dataclass
class Options:
    scenario: str = "complex"
    updates: int = 300
    num_envs: int = 16
    num_cpus: int = 0
    rollout: int = 128
    epochs: int = 4
    minibatches: int = 4
    lr: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip: float = 0.2
    value_coef: float = 0.5
    entropy_coef: float = 0.0
    max_grad_norm: float = 0.5
    hidden: int = 64
    collision_reward: float | None = -1.0
    seed: int = 0
    validate_every: int = 25
    val_episodes: int = 30
    checkpoint_every: int = 5
    overrides: dict[str, Any] = field(default_factory=dict)
    out: str = "runs/humans"
    resume: bool = False
    threads: int = 1
    progress: bool = True


def _check(o: Options) -> None:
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
    c = o.collision_reward
    if c is not None and (isinstance(c, bool) or not isinstance(c, (int, float))
                          or not math.isfinite(c) or c > 0):
        raise ValueError(f"collision_reward must be a finite number <= 0 (or None), got {c!r}")


def scenario_overrides(o: Options) -> dict[str, Any]:
    """The scenario overrides of the training env: the collision weight, then ``o.overrides``
    (a ``reward__collision`` among them wins)."""
    extra = {} if o.collision_reward is None else {"reward__collision": float(o.collision_reward)}
    return {**extra, **o.overrides}


def update_seed(seed: int, update: int, scenario_index: int = 0) -> int:
    """Base seed of update ``update``'s episodes in the run's ``scenario_index``-th scenario (copy
    ``j`` gets this plus ``j``)."""
    key = [seed, update, 0x48] + ([scenario_index] if scenario_index else [])
    return int(np.random.SeedSequence(key).generate_state(2, np.uint64)[0] >> 2)


def scenario_names(o: Options) -> list[str]:
    """The run's scenarios (``--scenario a,b,c``)."""
    names = [x.strip() for x in str(o.scenario).split(",")]
    if not all(names) or len(set(names)) != len(names):
        raise ValueError(f"--scenario {o.scenario!r}: give distinct, non-empty names separated by commas")
    return names


def _torch_batch(own, nb, mask):
    import torch

    return torch.from_numpy(own), torch.from_numpy(nb), torch.from_numpy(mask)


def collect(vec, net, o: Options, update: int, gen, walls=None, scenario_index: int = 0) -> dict[str, Any]:
    """One rollout of ``o.rollout`` steps from freshly seeded episodes of one scenario (its
    ``walls`` go into the features); arrays ``(T, B, …)``."""
    import torch

    from crowdnav_mz.human_env import reset_vec_env
    from crowdnav_mz.policies.learned import features, velocity_from_action

    obs, _ = reset_vec_env(vec, update_seed(o.seed, update, scenario_index))
    T, B = o.rollout, obs.shape[0]
    K = (obs.shape[1] - 8) // 7 + (0 if walls is None else len(walls))
    own_b = np.zeros((T, B, 5), np.float32)
    nb_b = np.zeros((T, B, K, 8), np.float32)
    mask_b = np.zeros((T, B, K), np.float32)
    act_b = np.zeros((T, B, 2), np.float32)
    logp_b = np.zeros((T, B), np.float32)
    val_b = np.zeros((T, B), np.float32)
    rew_b = np.zeros((T, B), np.float32)
    term_b = np.zeros((T, B), bool)
    trunc_b = np.zeros((T, B), bool)
    active_b = np.zeros((T, B), bool)
    next_val_b = np.zeros((T, B), np.float32)    # V of the true next state (0 when terminal)
    arrived = collided_any = walled_any = left = 0
    ep_returns = []
    row_return = np.zeros(B)
    row_collided = np.zeros(B, bool)
    row_walled = np.zeros(B, bool)
    std = float(net.log_std.detach().exp())
    with torch.no_grad():
        for t in range(T):
            own, nb, mask, frame = features(obs, walls)
            mean, value = net(*_torch_batch(own, nb, mask))
            mean = mean.numpy()
            action = (mean + std * gen.standard_normal(mean.shape)).astype(np.float32)
            logp = _gauss_logp(action, mean, std)
            velocity = velocity_from_action(action, frame, own[:, 4].astype(np.float64))
            obs2, rew, term, trunc, infos = vec.step(velocity.astype(np.float32))
            active = np.array([inf.get("active", False) for inf in infos])
            own_b[t], nb_b[t], mask_b[t] = own, nb, mask
            act_b[t], logp_b[t], val_b[t] = action, logp, value.numpy()
            rew_b[t], term_b[t], trunc_b[t], active_b[t] = rew, term.astype(bool), trunc.astype(bool), active
            # Where the time limit ended a row's episode, its next state's value comes from its
            # true last observation (in the info: SuperSuit has already reset the copy). The
            # other next values are the next step's values (filled in below); terminal rows: 0.
            cut = np.flatnonzero(trunc.astype(bool) & active)
            if cut.size:
                last = np.stack([infos[b]["terminal_observation"] for b in cut])
                _, v_cut = net(*_torch_batch(*features(last, walls)[:3]))
                next_val_b[t, cut] = v_cut.numpy()
            row_return += np.where(active, rew, 0.0)
            row_collided |= active & np.array([inf.get("collided", False) for inf in infos])
            row_walled |= active & np.array([inf.get("hit_wall", False) for inf in infos])
            ended = active & (term.astype(bool) | trunc.astype(bool))
            for b in np.flatnonzero(ended):
                left += 1
                arrived += bool(infos[b].get("goal_reached", False))
                collided_any += bool(row_collided[b])
                walled_any += bool(row_walled[b])
                ep_returns.append(row_return[b])
                row_return[b] = 0.0
                row_collided[b] = False
                row_walled[b] = False
            obs = obs2
        _, v_last = net(*_torch_batch(*features(obs, walls)[:3]))
    follow = np.concatenate([val_b[1:], v_last.numpy()[None]], axis=0)
    next_val_b = np.where(trunc_b, next_val_b, follow)
    next_val_b[term_b] = 0.0
    return {"own": own_b, "nb": nb_b, "mask": mask_b, "action": act_b, "logp": logp_b,
            "value": val_b, "reward": rew_b, "terminated": term_b, "truncated": trunc_b,
            "active": active_b, "next_value": next_val_b,
            "stats": {"humans_done": left, "goal_rate": arrived / left if left else math.nan,
                      "collision_rate": collided_any / left if left else math.nan,
                      "wall_hit_rate": walled_any / left if left else math.nan,
                      "return": float(np.mean(ep_returns)) if ep_returns else math.nan,
                      "agent_steps": int(active_b.sum())}}


def _gauss_logp(x, mean, std):
    return (-0.5 * ((x - mean) / std) ** 2 - math.log(std) - 0.5 * math.log(2 * math.pi)).sum(-1)


def gae(reward, value, next_value, done, gamma: float, lam: float) -> np.ndarray:
    """Generalised advantage estimates ``(T, B)``; ``done[t]`` stops the recursion after step t
    (``next_value`` already holds the bootstrap value of step t's true next state, 0 if terminal);
    the last step bootstraps from ``next_value[T-1]``."""
    T = reward.shape[0]
    adv = np.zeros_like(reward, dtype=np.float64)
    last = np.zeros(reward.shape[1])
    for t in range(T - 1, -1, -1):
        delta = reward[t] + gamma * next_value[t] - value[t]
        last = delta + gamma * lam * np.where(done[t], 0.0, last)
        adv[t] = last
    return adv.astype(np.float32)


def flatten_batches(batches: list[dict[str, Any]], o: Options) -> dict[str, np.ndarray]:
    """The active rows of one or more rollouts (one per scenario) as flat arrays, with their GAE
    advantages and returns; neighbour slots padded (masked) to the widest scenario."""
    width = max(b["nb"].shape[2] for b in batches)
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("own", "nb", "mask", "action", "logp",
                                                          "adv", "ret")}
    for b in batches:
        done = b["terminated"] | b["truncated"]
        adv = gae(b["reward"], b["value"], b["next_value"], done, o.gamma, o.gae_lambda)
        keep = np.flatnonzero(b["active"].reshape(-1))
        pad = width - b["nb"].shape[2]
        rows = {k: b[k].reshape(-1, *b[k].shape[2:])[keep] for k in ("own", "nb", "mask", "action",
                                                                     "logp")}
        rows["nb"] = np.pad(rows["nb"], ((0, 0), (0, pad), (0, 0)))
        rows["mask"] = np.pad(rows["mask"], ((0, 0), (0, pad)))
        rows["adv"] = adv.reshape(-1)[keep]
        rows["ret"] = (adv + b["value"]).reshape(-1)[keep]
        for k, v in rows.items():
            parts[k].append(v)
    return {k: np.ascontiguousarray(np.concatenate(v, axis=0)) for k, v in parts.items()}


def ppo_update(net, optimizer, batches: list[dict[str, Any]], o: Options, gen) -> dict[str, float]:
    import torch

    data = flatten_batches(batches, o)
    if data["adv"].size == 0:
        return {k: math.nan for k in ("policy_loss", "value_loss", "entropy", "approx_kl",
                                      "clip_fraction")}
    flat = {k: torch.from_numpy(data[k]) for k in ("own", "nb", "mask", "action", "logp", "ret")}
    a = data["adv"]
    a = (a - a.mean()) / (a.std() + 1e-8)
    flat["adv"] = torch.from_numpy(a.astype(np.float32))
    flat["ret"] = flat["ret"].float()
    n = a.size
    mb = max(1, n // o.minibatches)
    acc = {"policy_loss": 0.0, "value_loss": 0.0, "entropy": 0.0, "approx_kl": 0.0,
           "clip_fraction": 0.0}
    steps = 0
    for _ in range(o.epochs):
        perm = torch.from_numpy(gen.permutation(n))
        for s in range(0, n - mb + 1, mb):
            j = perm[s:s + mb]
            mean, value = net(flat["own"][j], flat["nb"][j], flat["mask"][j])
            log_std = net.log_std
            logp = (-0.5 * ((flat["action"][j] - mean) / log_std.exp()) ** 2 - log_std
                    - 0.5 * math.log(2 * math.pi)).sum(-1)
            ratio = (logp - flat["logp"][j]).exp()
            adv_j = flat["adv"][j]
            pl = -torch.min(ratio * adv_j, ratio.clamp(1 - o.clip, 1 + o.clip) * adv_j).mean()
            vl = 0.5 * ((value - flat["ret"][j]) ** 2).mean()
            entropy = 2 * (0.5 + 0.5 * math.log(2 * math.pi) + log_std)
            loss = pl + o.value_coef * vl - o.entropy_coef * entropy
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), o.max_grad_norm)
            optimizer.step()
            with torch.no_grad():
                lr_ = logp - flat["logp"][j]
                acc["approx_kl"] += float(((lr_.exp() - 1) - lr_).mean())
                acc["clip_fraction"] += float(((ratio - 1).abs() > o.clip).float().mean())
            acc["policy_loss"] += pl.item()
            acc["value_loss"] += vl.item()
            acc["entropy"] += entropy.item()
            steps += 1
    return {k: v / max(steps, 1) for k, v in acc.items()}


def checkpoint_dict(net, o: Options, scenario: str, update: int, agent_steps: int,
                    metrics: dict[str, Any]) -> dict[str, Any]:
    from crowdnav_mz.policies.learned import FORMAT, VERSION

    return {"format": FORMAT, "version": VERSION, "scenario": scenario, "update": update,
            "agent_steps": agent_steps, "metrics": metrics,
            "config": {"hidden": o.hidden, "seed": o.seed, "num_envs": o.num_envs,
                       "rollout": o.rollout, "overrides": scenario_overrides(o)},
            "actor": {k: v.detach().clone() for k, v in net.actor.state_dict().items()},
            "log_std": float(net.log_std.detach())}


def train(o: Options) -> dict[str, Any]:
    """Run (or resume) a crowd-training run; returns the final summary."""
    import torch

    from crowdnav_mz.agents.checkpoint import (CROWD_RESUME_FORMAT, RESUME_VERSION, load_data,
                                               save_torch_atomic)
    from crowdnav_mz.evaluate import progress_bar
    from crowdnav_mz.human_env import evaluate_crowd, make_vec_env
    from crowdnav_mz.policies.learned import CrowdPolicyNet, Learned
    from crowdnav_mz.runlog import (CSVLogger, TensorBoardWriter, check_resume_options,
                                    prepare_run_dir, truncate_csv_after, truncate_events_after)
    from crowdnav_mz.scenario import load_scenario

    _check(o)
    torch.set_num_threads(o.threads)
    scenarios = [load_scenario(n, **scenario_overrides(o)) for n in scenario_names(o)]
    label = ",".join(sc.name for sc in scenarios)
    out = Path(o.out)
    resume_path = out / "resume.pt"
    run_config = {k: v for k, v in asdict(o).items()
                  if k not in ("resume", "updates", "progress", "out", "num_cpus")}
    prepare_run_dir(out, o.resume)
    torch.manual_seed(o.seed)
    net = CrowdPolicyNet(hidden=o.hidden)
    optimizer = torch.optim.Adam(net.parameters(), lr=o.lr, eps=1e-5)
    start, agent_steps, best_score, wall_before = 0, 0, -math.inf, 0.0
    if o.resume and resume_path.exists():
        st = load_data(resume_path, CROWD_RESUME_FORMAT)
        if st["update"] > o.updates:
            raise ValueError(f"--updates {o.updates} is fewer than the {st['update']} updates the"
                             f" run in {str(out)!r} has already made; give --updates"
                             f" {st['update']} or more to resume it")
        check_resume_options(st["run_config"], run_config, out)
        net.load_state_dict(st["net"])
        optimizer.load_state_dict(st["optimizer"])
        start, agent_steps, best_score = st["update"], st["agent_steps"], st["best_score"]
        wall_before = st["wall_s"]
        truncate_csv_after(out / "train.csv", "update", start)
        truncate_csv_after(out / "validation.csv", "update", start)
        if start == o.updates:
            print(f"--resume: the run in {str(out)!r} has already made its {start} updates;"
                  " nothing to do (a larger --updates trains on)", file=sys.stderr)
    elif o.resume:
        print(f"--resume: no {resume_path} yet; starting a new run", file=sys.stderr)
    if o.resume:
        truncate_events_after(out / "tb", start)      # the updates after the checkpoint come again
    config = json.dumps({"options": run_config,
                         "parameters": sum(p.numel() for p in net.parameters())}, indent=1)
    write_atomically(out / "config.json", lambda file: file.write(config.encode("utf-8")))
    vecs = [make_vec_env(sc, o.num_envs, o.num_cpus, split="train") for sc in scenarios]
    walls = [sc.wall_segments().astype(np.float32) for sc in scenarios]
    train_log = CSVLogger(out / "train.csv", TRAIN_FIELDS, append=start > 0)
    val_log = CSVLogger(out / "validation.csv", VAL_FIELDS, append=start > 0)
    tb = TensorBoardWriter(out / "tb", filename_suffix=f".from{start}")
    bar = progress_bar(o.updates, o.progress, f"train crowd on {label}")
    if bar is not None:
        bar.update(start)
    t0 = time.perf_counter() - wall_before
    last_val: dict[str, Any] = {}
    try:
        for update in range(start, o.updates):
            # Every random draw of an update comes from a generator of (seed, update): a resumed
            # run redraws exactly what an unbroken one would.
            gen = np.random.default_rng(np.random.SeedSequence([o.seed, update, 0x50]))
            torch.manual_seed(int(gen.integers(2**62)))
            t_roll = time.perf_counter()
            batches = [collect(v, net, o, update, gen, w, i)
                       for i, (v, w) in enumerate(zip(vecs, walls))]
            t_learn = time.perf_counter()
            losses = ppo_update(net, optimizer, batches, o, gen)
            bad = [k for k, v in losses.items() if not math.isfinite(v)]
            if bad:
                raise FloatingPointError(f"update {update + 1}: non-finite {', '.join(bad)}; the"
                                         f" last checkpoint in {str(out)!r} is from before it")
            done = update + 1
            stats = _pool_stats([b["stats"] for b in batches])
            agent_steps += stats["agent_steps"]
            row = {"update": done, "agent_steps": agent_steps, "episodes": stats["humans_done"],
                   "goal_rate": stats["goal_rate"], "collision_rate": stats["collision_rate"],
                   "wall_hit_rate": stats["wall_hit_rate"], "return": stats["return"], **losses, "std": float(net.log_std.exp()),
                   "rollout_s": t_learn - t_roll, "learn_s": time.perf_counter() - t_learn,
                   "wall_s": time.perf_counter() - t0}
            train_log.log(row)
            tb.add_scalars({"charts/goal_rate": row["goal_rate"],
                            "charts/collision_rate": row["collision_rate"],
                            "charts/return": row["return"], "charts/std": row["std"],
                            **{f"losses/{k}": v for k, v in losses.items()}}, done)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(goal=f"{row['goal_rate']:.2f}", coll=f"{row['collision_rate']:.2f}",
                                ret=f"{row['return']:.2f}")
            is_last = done == o.updates
            if done % o.validate_every == 0 or is_last:
                crowd = Learned.from_weights(net.actor.state_dict())
                per = [evaluate_crowd(crowd, sc, episodes=o.val_episodes, split="val")
                       for sc in scenarios]
                last_val = {k: float(np.mean([x[k] for x in per]))
                            for k in ("goal_rate", "collision_rate", "wall_hit_rate",
                                      "success_rate", "time_to_goal_s")}
                score = last_val["goal_rate"] - last_val["collision_rate"] - last_val["wall_hit_rate"]
                improved = score > best_score
                best_score = max(best_score, score)
                val_log.log({"update": done, "agent_steps": agent_steps, **last_val, "score": score,
                             "best": improved, "wall_s": time.perf_counter() - t0})
                tb.add_scalars({f"val/{k}": v for k, v in last_val.items()}, done)
                if improved:
                    save_torch_atomic(checkpoint_dict(net, o, label, done, agent_steps,
                                                      {"validation": last_val}), out / "best.pt")
            if done % o.checkpoint_every == 0 or is_last or done % o.validate_every == 0:
                save_torch_atomic(checkpoint_dict(net, o, label, done, agent_steps,
                                                  {"validation": last_val}), out / "last.pt")
                save_torch_atomic({"format": CROWD_RESUME_FORMAT, "version": RESUME_VERSION,
                                   "run_config": run_config, "update": done,
                                   "agent_steps": agent_steps, "net": net.state_dict(),
                                   "optimizer": optimizer.state_dict(), "best_score": best_score,
                                   "wall_s": time.perf_counter() - t0}, resume_path)
                tb.flush()
    finally:
        if bar is not None:
            bar.close()
        train_log.close()
        val_log.close()
        tb.close()
        for v in vecs:
            v.close()
    return {"updates": o.updates, "agent_steps": agent_steps, "best_validation_score": best_score,
            "validation": last_val, "wall_s": time.perf_counter() - t0, "out": str(out)}


def _pool_stats(stats: list[dict[str, Any]]) -> dict[str, Any]:
    """Rollout statistics of several scenarios pooled over their humans."""
    done = sum(s["humans_done"] for s in stats)

    def pooled(key: str) -> float:
        if not done:
            return math.nan
        return sum(s[key] * s["humans_done"] for s in stats if s["humans_done"]) / done

    return {"humans_done": done, "agent_steps": sum(s["agent_steps"] for s in stats),
            **{k: pooled(k) for k in ("goal_rate", "collision_rate", "wall_hit_rate", "return")}}


def _override(text: str) -> tuple[str, Any]:
    key, sep, value = text.partition("=")
    if not sep or "__" not in key:
        raise argparse.ArgumentTypeError(f"an override is table__key=value, got {text!r}")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def main(argv: list[str] | None = None) -> int:
    d = Options()
    p = CommandParser(prog="python -m crowdnav_mz.train_humans",
                      description=__doc__.split("\n")[0])
    p.add_argument("--scenario", default=d.scenario,
                   help="scenario name or .toml path, or several comma-separated (one policy for"
                        " all, each update collects a rollout in each; default complex)")
    p.add_argument("--updates", type=int, default=d.updates, help="PPO updates in total")
    p.add_argument("--num-envs", type=int, default=d.num_envs, help="environment copies (rows = copies × humans)")
    p.add_argument("--num-cpus", type=int, default=d.num_cpus,
                   help="processes for the copies (0 or 1: in this process)")
    p.add_argument("--rollout", type=int, default=d.rollout, help="steps per rollout")
    p.add_argument("--epochs", type=int, default=d.epochs, help="PPO epochs per update")
    p.add_argument("--minibatches", type=int, default=d.minibatches, help="minibatches per epoch")
    p.add_argument("--lr", type=float, default=d.lr, help="Adam learning rate")
    p.add_argument("--gamma", type=float, default=d.gamma, help="discount per step")
    p.add_argument("--gae-lambda", type=float, default=d.gae_lambda, help="GAE lambda")
    p.add_argument("--clip", type=float, default=d.clip, help="PPO ratio clip")
    p.add_argument("--entropy-coef", type=float, default=d.entropy_coef, help="entropy bonus weight")
    p.add_argument("--hidden", type=int, default=d.hidden, help="hidden width of the networks")
    p.add_argument("--collision-reward", type=float, default=d.collision_reward,
                   help="the humans' reward on each step they overlap someone while training"
                        " (default -1.0; the scenario's weight, the robot's, is -0.25; a --set"
                        " reward__collision=... wins)")
    p.add_argument("--seed", type=int, default=d.seed, help="seed of the whole run")
    p.add_argument("--validate-every", type=int, default=d.validate_every, help="updates between validations")
    p.add_argument("--val-episodes", type=int, default=d.val_episodes, help="validation episodes")
    p.add_argument("--checkpoint-every", type=int, default=d.checkpoint_every,
                   help="updates between last.pt/resume.pt checkpoints")
    p.add_argument("--set", dest="overrides", action="append", type=_override, default=[],
                   metavar="TABLE__KEY=VALUE",
                   help="scenario override, e.g. reward__collision=-0.5 (repeatable)")
    p.add_argument("--out", default=None, help="output directory (default runs/humans-<scenario>-seed<seed>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument("--threads", type=int, default=d.threads, help="torch CPU threads")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    a = p.parse_args(argv)
    out = a.out or f"runs/humans-{'-'.join(Path(x).stem for x in a.scenario.split(','))}-seed{a.seed}"
    o = Options(scenario=a.scenario, updates=a.updates, num_envs=a.num_envs, num_cpus=a.num_cpus,
                rollout=a.rollout, epochs=a.epochs, minibatches=a.minibatches, lr=a.lr,
                gamma=a.gamma, gae_lambda=a.gae_lambda, clip=a.clip, entropy_coef=a.entropy_coef,
                hidden=a.hidden, collision_reward=a.collision_reward, seed=a.seed, validate_every=a.validate_every,
                val_episodes=a.val_episodes, checkpoint_every=a.checkpoint_every,
                overrides=dict(a.overrides), out=out, resume=a.resume, threads=a.threads,
                progress=not a.no_progress)
    try:
        summary = train(o)
    except USER_ERRORS as exc:
        fail(p, exc)
    print(json.dumps(summary, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
