"""Environment throughput per crowd model, and each crowd model's time per crowd step.

Rerun: ``python benchmarks/env_throughput.py [--steps 20000] [--crowds orca,social_force,learned]
[--out results.json]``

Prints a JSON list of records. ``crowd_step`` records: one environment step of the ParallelEnv
driven the way a multi-agent user drives it — the crowd model acts on the stacked human
observations, the actions go in as a dict with a standing robot (action 0), episodes reset when
they end (resets included in the time) — in one process. ``crowd_kernel`` records: the time of
the crowd model's ``act`` alone on recorded observations (the rest of the step is the
environment's).
Reference points for this kind of machine (from the issue): the original CrowdNav environment
(Python-RVO2, one simulator per human) ~1,700 steps/s at 10 humans and 270 at 20; the Hyp2Nav
code's environment ~4,100 and 2,100; RVO2 alone ~25 µs per 10-agent crowd step.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np

import crowdnav_mz
from crowdnav_mz import policies
from crowdnav_mz.env import ROBOT
from crowdnav_mz.scenario import load_scenario

CROWDS = [(5, "simple"), (10, "complex"), (20, "generalization")]


def env_steps_per_s(scenario: str, steps: int, crowd_name: str = "orca", seed: int = 0) -> dict:
    env = crowdnav_mz.parallel_env(scenario)
    crowd = policies.make(crowd_name)
    crowd.bind(env.crowd_spec())
    humans = env.human_agents
    env.reset(seed=seed)
    # warm-up (numba dispatch, caches)
    for _ in range(200):
        a = {ROBOT: 0}
        a.update(zip(humans, crowd.act(env.human_obs_array)))
        env.step(a)
        if not env.agents:
            env.reset()
    episodes = 0
    act_time = 0.0
    t0 = time.perf_counter()
    for _ in range(steps):
        if not env.agents:
            env.reset()
            episodes += 1
        ta = time.perf_counter()
        v = crowd.act(env.human_obs_array)
        act_time += time.perf_counter() - ta
        a = {ROBOT: 0}
        a.update(zip(humans, v))
        env.step(a)
    total = time.perf_counter() - t0
    return {"kind": "crowd_step", "scenario": scenario, "humans": env.n_humans, "crowd": crowd_name,
            "steps": steps, "resets": episodes, "steps_per_s": steps / total,
            "us_per_step": 1e6 * total / steps, "crowd_act_us_per_step": 1e6 * act_time / steps,
            "env_us_per_step": 1e6 * (total - act_time) / steps}


def crowd_kernel_us(scenario: str, calls: int, crowd_name: str = "orca", seed: int = 0) -> dict:
    """Time the crowd model's act on recorded observations of one rollout."""
    env = crowdnav_mz.parallel_env(scenario)
    crowd = policies.make(crowd_name)
    crowd.bind(env.crowd_spec())
    env.reset(seed=seed)
    recorded = []
    while len(recorded) < 200:
        recorded.append(env.human_obs_array)
        a = {ROBOT: 0}
        a.update(zip(env.human_agents, crowd.act(env.human_obs_array)))
        env.step(a)
        if not env.agents:
            env.reset()
    for o in recorded:
        crowd.act(o)
    t0 = time.perf_counter()
    for k in range(calls):
        crowd.act(recorded[k % len(recorded)])
    us = 1e6 * (time.perf_counter() - t0) / calls
    return {"kind": "crowd_kernel", "scenario": scenario, "humans": env.n_humans, "crowd": crowd_name,
            "us_per_crowd_step": us, "steps_per_s": 1e6 / us}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=20000, help="environment steps per crowd size")
    p.add_argument("--crowds", default="orca,social_force,learned",
                   help="comma-separated crowd models (registered names or module:Class)")
    p.add_argument("--out", default=None, help="also write the JSON here")
    args = p.parse_args()
    records = []
    for n, scenario in CROWDS:
        assert load_scenario(scenario).n_humans == n
        for crowd in args.crowds.split(","):
            records.append(env_steps_per_s(scenario, args.steps, crowd))
            records.append(crowd_kernel_us(scenario, args.steps, crowd))
    meta = {"kind": "meta", "python": platform.python_version(), "machine": platform.machine(),
            "numpy": np.__version__,
            "targets_steps_per_s": {"10": 10000, "20": 5000},
            "reference_steps_per_s": {"crowdnav_original": {"10": 1700, "20": 270},
                                      "hyp2nav_code": {"10": 4100, "20": 2100}}}
    out = [meta] + records
    text = json.dumps(out, indent=1)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text)


if __name__ == "__main__":
    main()
