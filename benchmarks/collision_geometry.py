"""Where the robot's collisions with humans come from: each failed test episode's last step.

Rerun: ``python benchmarks/collision_geometry.py --robots hyp2nav-e2-complex-d2,...
[--scenario complex_square] [--crowd orca] [--episodes 1000] [--first-seed 0] [--split test]
[--workers 1] [--plan-discomfort W --plan-discomfort-dist M] [--out geometry.json]``

For each robot, :func:`crowdnav_mz.evaluation.run_episodes` plays the episodes; every episode
that ended in a collision with a human is replayed step by step
(:func:`crowdnav_mz.evaluation.episode_trajectory`, which must end the same way) and its last
step described by :func:`crowdnav_mz.metrics.collision_geometry`: where the human stood
relative to the robot's direction of travel (ahead, beside, behind, or the robot standing),
both speeds, and the human's share of the closing speed. Printed as JSON, per robot: each
collision and the counts (``where``; ``human_closed``: collisions in which the human supplied
more than half of the closing speed). Collisions with walls are counted, not described.
``--plan-discomfort`` / ``--plan-discomfort-dist`` give trained robots a planning margin, as in
``evaluate``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter


def describe(robot_name: str, scenario: str, crowd: str | None, episodes: int, first_seed: int,
             split: str, workers: int, margin: tuple[float | None, float | None] = (None, None)
             ) -> dict:
    """The collisions of one robot on ``episodes`` episodes, as described in the module doc;
    ``margin``: the trained robot's planning discomfort (weight, distance), ``None`` for its own."""
    from crowdnav_mz.agents import shipped
    from crowdnav_mz.agents.checkpoint import load_robot
    from crowdnav_mz.evaluation import episode_trajectory, robot_by_name, run_episodes
    from crowdnav_mz.metrics import collision_geometry

    if margin == (None, None):
        robot = robot_by_name(robot_name)
    elif robot_name in shipped.available():
        robot = load_robot(pretrained=robot_name, plan_discomfort=margin[0],
                           plan_discomfort_dist_m=margin[1])
    elif robot_name.endswith(".pt"):
        robot = load_robot(checkpoint=robot_name, plan_discomfort=margin[0],
                           plan_discomfort_dist_m=margin[1])
    else:
        raise ValueError(f"a planning margin applies to a trained robot, not {robot_name!r}")
    records = run_episodes(robot, scenario, crowd, episodes=episodes, first_seed=first_seed,
                           split=split, progress=False, workers=workers)
    rows, walls = [], 0
    for rec in records:
        if rec.event != "collision":
            continue
        if rec.collided_with == "obstacle":
            walls += 1
            continue
        ep = episode_trajectory(robot, scenario, crowd, seed=rec.seed, split=split)
        if ep["event"] != "collision":
            raise RuntimeError(f"{robot_name}: seed {rec.seed} replayed as {ep['event']!r}, not as"
                               " the collision the evaluation recorded")
        g = collision_geometry(ep["positions"], ep["radii"], ep["time_step_s"])
        rows.append({"seed": rec.seed, "time_s": rec.time_s, **g})
    where = Counter(r["where"] for r in rows)
    return {"robot": robot_name, "plan_discomfort": list(margin), "scenario": scenario,
            "crowd": crowd or "scenario's",
            "split": split, "first_seed": first_seed, "episodes": episodes,
            "human_collisions": len(rows), "wall_collisions": walls,
            "where": {k: where.get(k, 0) for k in ("ahead", "beside", "behind", "standing")},
            "human_closed": sum(1 for r in rows if (r["human_share"] or 0) > 0.5),
            "collisions": rows}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--robots", required=True, help="comma-separated robot names or .pt paths")
    p.add_argument("--scenario", default="complex_square")
    p.add_argument("--crowd", default=None, help="crowd model (default: the scenario's)")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--split", default="test", choices=("train", "val", "test"))
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--plan-discomfort", type=float, default=None, metavar="W")
    p.add_argument("--plan-discomfort-dist", type=float, default=None, metavar="M")
    p.add_argument("--out", default=None, help="also write the JSON here")
    a = p.parse_args(argv)
    import torch

    from crowdnav_mz.files import write_json_atomic

    torch.set_num_threads(1)
    out = []
    for name in [x.strip() for x in a.robots.split(",") if x.strip()]:
        out.append(describe(name, a.scenario, a.crowd, a.episodes, a.first_seed, a.split, a.workers,
                            (a.plan_discomfort, a.plan_discomfort_dist)))
        print(json.dumps({k: v for k, v in out[-1].items() if k != "collisions"}), file=sys.stderr,
              flush=True)
        if a.out:
            write_json_atomic(a.out, out)
    json.dump(out, sys.stdout, indent=1)
    print()


if __name__ == "__main__":
    main()
