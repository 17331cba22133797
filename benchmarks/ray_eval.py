"""Evaluation on Ray against one worker process, side by side in one run.

Rerun: ``python benchmarks/ray_eval.py [--robot hyp2nav-e2-complex] [--scenario complex]
[--episodes 1000] [--cpus 2] [--out results.json]`` (needs the extra ``pip install -e ".[ray]"``).

Evaluates the shipped robot ``--robot`` on ``--episodes`` test episodes three ways, in one run:
``--workers 1`` (one process), ``--workers N`` (a local process pool of ``--cpus`` processes) and
``--ray`` on a local Ray instance of ``--cpus`` CPUs (:mod:`crowdnav_mz.cluster`). Ray's start-up
(``ray.init`` until the instance has run one trivial task per CPU) is timed on its own and left
out of its episodes per second; the Ray figure is the whole evaluation call once Ray is up, its
workers' imports and each block's set-up included (``ratio_with_startup`` counts the start-up
too). Prints JSON: seconds and episodes per second of each way, the ratios to one worker,
whether the three gave the same per-episode records, and the machine.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--robot", default="hyp2nav-e2-complex", help="a shipped robot's name")
    p.add_argument("--scenario", default="complex")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--cpus", type=int, default=2, help="Ray CPUs and pool processes")
    p.add_argument("--out", default=None, help="also write the JSON here")
    a = p.parse_args()

    import ray
    import torch

    from crowdnav_mz.agents.checkpoint import load_robot
    from crowdnav_mz.cluster import ray_session
    from crowdnav_mz.evaluation import run_episodes

    torch.set_num_threads(1)
    robot = load_robot(pretrained=a.robot, threads=1)

    def timed(**kw):
        t = time.perf_counter()
        recs = run_episodes(robot, a.scenario, None, a.episodes, progress=False, **kw)
        return time.perf_counter() - t, json.dumps([r.to_dict() for r in recs])

    one_s, one = timed()
    pool_s, pool = timed(workers=a.cpus)
    t = time.perf_counter()
    with ray_session(None, num_cpus=a.cpus):
        ray.get([ray.remote(lambda: 0).remote() for _ in range(a.cpus)])   # the instance takes tasks
        start_s = time.perf_counter() - t
        ray_s, on_ray = timed(ray="local")
    out = {"robot": a.robot, "scenario": a.scenario, "episodes": a.episodes, "cpus": a.cpus,
           "one_worker": {"s": one_s, "episodes_per_s": a.episodes / one_s},
           "process_pool": {"s": pool_s, "episodes_per_s": a.episodes / pool_s,
                            "ratio_to_one_worker": one_s / pool_s},
           "ray": {"s": ray_s, "episodes_per_s": a.episodes / ray_s,
                   "ratio_to_one_worker": one_s / ray_s, "startup_s": start_s,
                   "ratio_with_startup": one_s / (ray_s + start_s)},
           "same_records": one == pool == on_ray,
           "machine": {"cpu_count": os.cpu_count(), "processor": platform.processor(),
                       "python": platform.python_version(), "torch": torch.__version__,
                       "ray": ray.__version__}}
    text = json.dumps(out, indent=1)
    print(text)
    if a.out:
        with open(a.out, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
