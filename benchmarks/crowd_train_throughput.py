"""Crowd training speed with and without a robot in the scene, side by side in one run.

Rerun: ``python benchmarks/crowd_train_throughput.py [--scenario complex] [--num-envs 8]
[--rollout 128] [--rounds 4]
[--mixes none,none-supersuit,orca+still+linear,orca+still+linear+hyp2nav-e2-complex]``

For each robot mix (``none``: the robot parked out of sight, as the robot-blind crowd trains,
on the batched crowd env; ``none-supersuit``: the same on the SuperSuit pipeline that
``train_humans`` used before, which gives the same rows; otherwise robots joined by ``+``, one
drawn per episode, visible to the humans, on SuperSuit) the script builds the vectorised crowd
env :func:`crowdnav_mz.human_env.make_vec_env` and times full PPO
updates as ``python -m crowdnav_mz.train_humans`` takes them — one rollout of ``--rollout``
steps of ``--num-envs`` copies (:func:`crowdnav_mz.agents.ppo.collect`) and the PPO epochs
(:func:`~crowdnav_mz.agents.ppo.ppo_update`), one torch thread. The mixes take turns, one update
each per round, so that a slow spell of the shared machine hits all of them; the first round is
a warm-up (numba compilation) and is not counted. Reports human-steps per second (active humans
stepped, summed over the counted rounds, over their time) for the rollout alone and for the
whole update, and each mix's ratio to ``none``. Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from types import SimpleNamespace

import numpy as np


def main(argv: list[str] | None = None) -> int:
    import torch

    from crowdnav_mz.agents.ppo import collect, ppo_update
    from crowdnav_mz.evaluation import robot_mix
    from crowdnav_mz.human_env import make_vec_env
    from crowdnav_mz.policies.learned import CrowdPolicyNet

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scenario", default="complex")
    p.add_argument("--num-envs", type=int, default=8)
    p.add_argument("--rollout", type=int, default=128)
    p.add_argument("--rounds", type=int, default=4, help="timed rounds after the warm-up")
    p.add_argument("--mixes", default="none,none-supersuit,orca+still+linear,"
                                      "orca+still+linear+hyp2nav-e2-complex")
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    mixes = a.mixes.split(",")
    o = SimpleNamespace(rollout=a.rollout, seed=0, gamma=0.99, gae_lambda=0.95, epochs=4,
                        minibatches=4, clip=0.2, value_coef=0.5, entropy_coef=0.0,
                        max_grad_norm=0.5)
    runs = {}
    for mix in mixes:
        robots = None if mix in ("none", "none-supersuit") else robot_mix(mix.split("+"))
        torch.manual_seed(0)
        net = CrowdPolicyNet()
        vec = make_vec_env(a.scenario, a.num_envs, 0, robots=robots,
                           batched=mix == "none")
        runs[mix] = {"vec": vec, "net": net,
                     "opt": torch.optim.Adam(net.parameters(), lr=3e-4, eps=1e-5),
                     "steps": 0, "rollout_s": 0.0, "update_s": 0.0}
    try:
        for r in range(a.rounds + 1):
            for mix in mixes:
                x = runs[mix]
                gen = np.random.default_rng([0, r])
                t0 = time.perf_counter()
                batch = collect(x["vec"], x["net"], o, r, gen)
                t1 = time.perf_counter()
                ppo_update(x["net"], x["opt"], [batch], o, gen)
                t2 = time.perf_counter()
                if r:                                   # round 0 warms up
                    x["steps"] += batch["stats"]["agent_steps"]
                    x["rollout_s"] += t1 - t0
                    x["update_s"] += t2 - t0
    finally:
        for x in runs.values():
            x["vec"].close()
    base = runs[mixes[0]]
    out = {"benchmark": "crowd_train_throughput", "scenario": a.scenario, "num_envs": a.num_envs,
           "rollout": a.rollout, "rounds": a.rounds, "torch_threads": 1,
           "machine": platform.processor() or platform.machine(), "mixes": {}}
    for mix, x in runs.items():
        roll = x["steps"] / x["rollout_s"]
        upd = x["steps"] / x["update_s"]
        out["mixes"][mix] = {
            "human_steps": x["steps"], "rollout_human_steps_per_s": roll,
            "update_human_steps_per_s": upd,
            f"rollout_ratio_to_{mixes[0]}": roll / (base["steps"] / base["rollout_s"]),
            f"update_ratio_to_{mixes[0]}": upd / (base["steps"] / base["update_s"])}
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
