"""Throughput of the batched world with ORCA humans, beside navground's C++ ORCA core.

Rerun: ``python benchmarks/batched_throughput.py [--worlds 1,64,1024] [--threads 1,2]
[--seconds 2] [--navground-python /tmp/ng/bin/python] [--out results.json]``. navground runs in
an environment of its own (``python -m venv /tmp/ng && /tmp/ng/bin/pip install navground``);
without ``--navground-python`` its rows are left out.

Prints a JSON object: ``batched`` records, one per (humans, worlds K, threads), and
``navground`` records (``benchmarks/navground_crowd.py``, one thread, the same crowd sizes), and
``ratios``. A batched step is what a vectorised learner runs: the ORCA crowd model acts on all
``K·n`` human observations in one call (``ORCA.act``, split across the threads), then
:meth:`crowdnav_mz.batched.BatchedCrowdEnv.step` advances the ``K`` worlds (robot standing,
action 0, as in ``benchmarks/env_throughput.py``), episodes resetting on their own; observations
returned as copies (the default). Scenarios: ``simple`` (5 humans), ``complex`` (10),
``generalization`` (20). ``agent_steps_per_s`` counts the robot and the humans
(``K·(n + 1)`` per step); ``human_steps_per_s`` the humans only, the crowd navground simulates
(its ``n`` agents). ``ratios``: human-steps per second per thread over navground's one-thread
agent-steps per second at the same ``n``, for the largest ``K``.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from crowdnav_mz import policies
from crowdnav_mz.batched import BatchedCrowdEnv, using_threads

CROWDS = [(5, "simple"), (10, "complex"), (20, "generalization")]


def measure(scenario: str, worlds: int, threads: int, seconds: float) -> dict:
    env = BatchedCrowdEnv(scenario, worlds, threads=threads)
    crowd = policies.make("orca")
    crowd.bind(env.crowd_spec())
    n = env.n_humans
    env.reset(seed=0)
    stand = np.zeros(worlds, dtype=np.int64)

    def step() -> None:
        with using_threads(threads):
            v = crowd.act(env.human_obs.reshape(worlds * n, -1))
        env.step(stand, v.reshape(worlds, n, 2))

    for _ in range(3):                                    # compile and warm up
        step()
    steps = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds or steps < 5:
        step()
        steps += 1
    total = time.perf_counter() - t0
    world_steps = steps * worlds / total
    return {"engine": "crowdnav_mz.batched", "scenario": scenario, "humans": n, "worlds": worlds,
            "threads": threads, "steps": steps, "world_steps_per_s": world_steps,
            "agent_steps_per_s": world_steps * (n + 1), "human_steps_per_s": world_steps * n}


def navground(python: str, agents: list[int]) -> list[dict]:
    script = Path(__file__).with_name("navground_crowd.py")
    out = subprocess.run([python, str(script), "--agents", ",".join(map(str, agents))],
                         check=True, capture_output=True, text=True).stdout
    return json.loads(out)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--worlds", default="1,64,1024")
    p.add_argument("--threads", default="1,2")
    p.add_argument("--seconds", type=float, default=2.0, help="time per record")
    p.add_argument("--navground-python", default=None,
                   help="a Python with navground installed, for the reference rows")
    p.add_argument("--out", default=None)
    a = p.parse_args()
    worlds = [int(x) for x in a.worlds.split(",")]
    threads = [int(x) for x in a.threads.split(",")]
    batched = []
    for n, scenario in CROWDS:
        for th in threads:
            for k in worlds:
                rec = measure(scenario, k, th, a.seconds)
                batched.append(rec)
                print(json.dumps(rec), file=sys.stderr)
    ref = navground(a.navground_python, [n for n, _ in CROWDS]) if a.navground_python else []
    ratios = []
    for r in ref:
        for th in threads:
            mine = [b for b in batched if b["humans"] == r["agents"] and b["threads"] == th
                    and b["worlds"] == max(worlds)]
            if mine:
                ratios.append({"humans": r["agents"], "threads": th, "worlds": max(worlds),
                               "per_thread_vs_navground":
                                   mine[0]["human_steps_per_s"] / th / r["agent_steps_per_s"]})
    result = {"machine": platform.processor() or platform.machine(), "batched": batched,
              "navground": ref, "ratios": ratios}
    text = json.dumps(result, indent=1)
    print(text)
    if a.out:
        Path(a.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
