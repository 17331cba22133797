"""Batched evaluation of a shipped robot beside the one-by-one evaluation, on the same test seeds.

Rerun: ``python benchmarks/batched_eval.py [--robot hyp2nav-e2-complex] [--scenario complex]
[--episodes 1000] [--batches 1,64] [--out results.json]``.

Prints a JSON object with one record per way of playing the episodes, all in one process with
one torch thread, one after the other:

* ``before batching``: the evaluation as it was before the batched world, one episode at a time
  with the planner's one-pass ``D3QNLearner.plan`` (the robot's ``act`` of that time);
* ``batch B``: ``run_episodes(..., batch=B)`` (``B = 1``: one by one with ``plan_blocks``, the
  robot's ``act`` now; ``B > 1``: ``B`` episodes at once in the batched world).

Each record has the wall time, episodes per second, the speed-up over ``before batching``, and
whether its per-episode records (as JSON) equal those of ``batch 1`` and of ``before batching``
(``episodes_differing``: how many do not).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np
import torch

from crowdnav_mz.evaluation import robot_by_name, run_episodes


class OnePassRobot:
    """The trained robot as it acted before the batched world: ``learner.plan`` on one
    observation (no ``acts_on_batches``, so it plays one episode at a time)."""

    def __init__(self, robot) -> None:
        self.robot, self.learner = robot, robot.learner
        self.kinematics = robot.kinematics

    def bind(self, env) -> None:
        self.robot.bind(env)

    def reset(self, seed=None) -> None:
        self.robot.reset(seed)

    def act(self, obs: np.ndarray) -> int:
        return int(self.learner.plan(torch.as_tensor(obs[None], dtype=torch.float32))[0])


def _records(records) -> list[str]:
    return [json.dumps(r.to_dict()) for r in records]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--robot", default="hyp2nav-e2-complex")
    p.add_argument("--scenario", default="complex")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--batches", default="1,64")
    p.add_argument("--out", default=None)
    a = p.parse_args()
    torch.set_num_threads(1)
    robot = robot_by_name(a.robot)
    run_episodes(robot, a.scenario, None, 2, progress=False, batch=2)      # warm-up
    ways = [("before batching", OnePassRobot(robot), 1)]
    ways += [(f"batch {b}", robot, int(b)) for b in a.batches.split(",")]
    results, recs = [], {}
    for name, agent, batch in ways:
        t0 = time.perf_counter()
        out = run_episodes(agent, a.scenario, None, a.episodes, progress=False, batch=batch)
        wall = time.perf_counter() - t0
        recs[name] = _records(out)
        results.append({"way": name, "wall_s": wall, "episodes_per_s": a.episodes / wall,
                        "success_rate": float(np.mean([r.event == "success" for r in out]))})
    base = results[0]["wall_s"]
    for r in results:
        r["speedup_vs_before"] = base / r["wall_s"]
        for ref in ("batch 1", "before batching"):
            if ref in recs:
                diff = sum(x != y for x, y in zip(recs[r["way"]], recs[ref]))
                r[f"episodes_differing_from_{ref.replace(' ', '_')}"] = diff
    text = json.dumps({"robot": a.robot, "scenario": a.scenario, "episodes": a.episodes,
                       "machine": platform.processor() or platform.machine(),
                       "torch_threads": 1, "results": results}, indent=1)
    print(text)
    if a.out:
        Path(a.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
