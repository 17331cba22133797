"""The crowd's learner: clipped PPO with one policy shared by every human (SPEC's learned crowd;
``python -m crowdnav_mz.train_humans`` runs it).

:func:`collect` plays one rollout of a vectorised humans env
(:func:`crowdnav_mz.human_env.make_vec_env`) with a
:class:`~crowdnav_mz.policies.learned.CrowdPolicyNet`, masking the rows of humans that have left
their episode and bootstrapping where the time limit or the rollout's end cut one; :func:`gae`
and :func:`flatten_batches` turn rollouts into advantages and returns; :func:`ppo_update` takes
the PPO steps; :func:`checkpoint_dict` is a learned-crowd checkpoint
(:mod:`crowdnav_mz.policies.learned`).

``o`` is the crowd trainer's options (:class:`crowdnav_mz.crowd_training.Options`); the functions
read ``rollout`` and ``seed`` (:func:`collect`), ``gamma`` and ``gae_lambda``
(:func:`flatten_batches`), and ``epochs``, ``minibatches``, ``clip``, ``value_coef``,
``entropy_coef`` and ``max_grad_norm`` (:func:`ppo_update`). Imports torch when it runs.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from crowdnav_mz.datafiles import CROWD_FORMAT, CROWD_VERSION
from crowdnav_mz.spaces import human_obs_n_slots


def update_seed(seed: int, update: int, scenario_index: int = 0) -> int:
    """Base seed of update ``update``'s episodes in the run's ``scenario_index``-th scenario (copy
    ``j`` gets this plus ``j``)."""
    key = [seed, update, 0x48] + ([scenario_index] if scenario_index else [])
    return int(np.random.SeedSequence(key).generate_state(2, np.uint64)[0] >> 2)


def _torch_batch(own, nb, mask):
    """The network's inputs as tensors (sharing memory)."""
    import torch

    return torch.from_numpy(own), torch.from_numpy(nb), torch.from_numpy(mask)


def collect(vec, net, o: Any, update: int, gen, walls=None, scenario_index: int = 0) -> dict[str, Any]:
    """One rollout of ``o.rollout`` steps from freshly seeded episodes of one scenario (its
    ``walls`` go into the features); arrays ``(T, B, …)``."""
    import torch

    from crowdnav_mz.human_env import reset_vec_env
    from crowdnav_mz.policies.learned import (F_V_PREF, NEIGHBOR_FEATURES, SELF_FEATURES, features,
                                              velocity_from_action)

    obs, _ = reset_vec_env(vec, update_seed(o.seed, update, scenario_index))
    arrays = hasattr(vec, "step_arrays")        # the batched crowd env: infos as arrays
    T, B = o.rollout, obs.shape[0]
    K = human_obs_n_slots(obs.shape[1]) + (0 if walls is None else len(walls))
    own_b = np.zeros((T, B, SELF_FEATURES), np.float32)
    nb_b = np.zeros((T, B, K, NEIGHBOR_FEATURES), np.float32)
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
            velocity = velocity_from_action(action, frame, own[:, F_V_PREF].astype(np.float64))
            if arrays:
                obs2, rew, term, trunc, info = vec.step_arrays(velocity.astype(np.float32))
                active, goal, hit, walled = (info["active"], info["goal_reached"],
                                             info["collided"], info["hit_wall"])
            else:
                obs2, rew, term, trunc, infos = vec.step(velocity.astype(np.float32))
                active = np.array([inf.get("active", False) for inf in infos])
                goal = np.array([inf.get("goal_reached", False) for inf in infos])
                hit = np.array([inf.get("collided", False) for inf in infos])
                walled = np.array([inf.get("hit_wall", False) for inf in infos])
            own_b[t], nb_b[t], mask_b[t] = own, nb, mask
            act_b[t], logp_b[t], val_b[t] = action, logp, value.numpy()
            rew_b[t], term_b[t], trunc_b[t], active_b[t] = rew, term.astype(bool), trunc.astype(bool), active
            # Where the time limit ended a row's episode, its next state's value comes from its
            # true last observation (in the info: SuperSuit has already reset the copy). The
            # other next values are the next step's values (filled in below); terminal rows: 0.
            cut = np.flatnonzero(trunc.astype(bool) & active)
            if cut.size:
                last = (info["terminal_observation"][cut] if arrays
                        else np.stack([infos[b]["terminal_observation"] for b in cut]))
                _, v_cut = net(*_torch_batch(*features(last, walls)[:3]))
                next_val_b[t, cut] = v_cut.numpy()
            row_return += np.where(active, rew, 0.0)
            row_collided |= active & hit
            row_walled |= active & walled
            ended = active & (term.astype(bool) | trunc.astype(bool))
            for b in np.flatnonzero(ended):
                left += 1
                arrived += bool(goal[b])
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
    """Log density of ``x`` under an isotropic Gaussian (summed over the last axis)."""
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


def flatten_batches(batches: list[dict[str, Any]], o: Any) -> dict[str, np.ndarray]:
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


def learning_copy(net, device):
    """The network the PPO epochs train on ``device``: ``net`` itself on the CPU, else a copy
    there (the CPU ``net`` keeps acting in the rollouts and gets the learned weights back,
    :func:`crowdnav_mz.crowd_training.crowd_update`)."""
    import copy

    return net if device.type == "cpu" else copy.deepcopy(net).to(device)


def ppo_update(net, optimizer, batches: list[dict[str, Any]], o: Any, gen,
               train_actor: bool = True) -> dict[str, float]:
    """``o.epochs`` passes of clipped PPO over the active rows of ``batches`` in
    ``o.minibatches`` minibatches (order drawn from ``gen``), advantages normalised, gradient
    norm clipped; returns the mean losses, entropy, approximate KL and clip fraction (NaN when
    no row was active). ``train_actor=False`` fits the critic alone (the loss is the value
    term; the actor and its standard deviation get no gradient): a critic's warm-up under a
    trained actor. The PPO steps run on the device of ``net``'s parameters."""
    import torch

    data = flatten_batches(batches, o)
    if data["adv"].size == 0:
        return {k: math.nan for k in ("policy_loss", "value_loss", "entropy", "approx_kl",
                                      "clip_fraction")}
    dev = next(net.parameters()).device         # the batch goes where the network learns
    flat = {k: torch.from_numpy(data[k]).to(dev) for k in ("own", "nb", "mask", "action", "logp",
                                                            "ret")}
    a = data["adv"]
    a = (a - a.mean()) / (a.std() + 1e-8)
    flat["adv"] = torch.from_numpy(a.astype(np.float32)).to(dev)
    flat["ret"] = flat["ret"].float()
    n = a.size
    mb = max(1, n // o.minibatches)
    acc = {"policy_loss": 0.0, "value_loss": 0.0, "entropy": 0.0, "approx_kl": 0.0,
           "clip_fraction": 0.0}
    steps = 0
    for _ in range(o.epochs):
        perm = torch.from_numpy(gen.permutation(n)).to(dev)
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
            loss = (pl + o.value_coef * vl - o.entropy_coef * entropy if train_actor
                    else o.value_coef * vl)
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


def checkpoint_dict(net, scenario: str, update: int, agent_steps: int, metrics: dict[str, Any],
                    config: dict[str, Any], critic: bool = False) -> dict[str, Any]:
    """The learned-crowd checkpoint of ``net`` (its actor and log standard deviation; with
    ``critic`` its critic too, for a learner that goes on from it) after ``update`` updates and
    ``agent_steps`` steps on ``scenario``, with the run's ``config`` and ``metrics``."""
    out = {"format": CROWD_FORMAT, "version": CROWD_VERSION, "scenario": scenario, "update": update,
           "agent_steps": agent_steps, "metrics": metrics, "config": config,
           "actor": {k: v.detach().clone() for k, v in net.actor.state_dict().items()},
           "log_std": float(net.log_std.detach())}
    if critic:
        out["critic"] = {k: v.detach().clone() for k, v in net.critic.state_dict().items()}
    return out
