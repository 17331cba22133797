"""Robots among walls: scenarios with obstacles × crowd models × robots, on the same test seeds,
with collisions split into collisions with a human and with an obstacle.

Rerun: ``python benchmarks/obstacle_robots.py [--scenarios corridor,doorway,cluttered,corridor_room]
[--crowds orca,learned] [--robots orca,corridor=runs/walls-corridor/best.pt,...]
[--episodes 1000] [--workers 2] [--out obstacles.json] [--markdown obstacles.md]``

Every cell is :func:`crowdnav_mz.evaluation.evaluate` on ``--episodes`` test episodes (seeds
``0 …``): success, collision (with a human / with an obstacle) and timeout rates with 95 %
Wilson intervals, navigation time. A robot is anything
:func:`crowdnav_mz.evaluation.robot_by_name` loads (``orca``, a shipped name, a ``.pt`` path),
``label=target`` to name it; a robot whose wall nodes do not match a scenario's is skipped there
(recorded with its reason). ``--out`` is read first and its cells are kept, so an interrupted run
goes on where it stopped (rewritten atomically after every cell). The markdown table gives, per
scenario and crowd, each robot's row and its success minus the ORCA robot's (points).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from robot_crowd_table import _named  # the same label=target lists (benchmarks/ is on the path)


def _pct(x) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f}"


def markdown(records: list[dict]) -> str:
    """One row per scenario, crowd and robot."""
    lines = ["| scenario | crowd | robot | success % [95 % CI] | vs ORCA robot (points) |"
             " collision with a human % | with an obstacle % | timeout % | nav time s |",
             "|---|---|---|---|---|---|---|---|---|"]
    orca = {(r["scenario"], r["crowd"]): r["success_rate"] for r in records
            if r["robot"] == "orca" and "success_rate" in r}
    for r in records:
        if "success_rate" not in r:
            lines.append(f"| {r['scenario']} | {r['crowd']} | {r['robot']} | {r['skipped']} |"
                         " | | | | |")
            continue
        lo, hi = r["success_ci95"]
        base = orca.get((r["scenario"], r["crowd"]))
        delta = "" if base is None or r["robot"] == "orca" else f"{100 * (r['success_rate'] - base):+.1f}"
        nav = r["navigation_time_s"]
        lines.append(f"| {r['scenario']} | {r['crowd']} | {r['robot']} |"
                     f" {_pct(r['success_rate'])} [{_pct(lo)}, {_pct(hi)}] | {delta} |"
                     f" {_pct(r.get('collision_human_rate'))} | {_pct(r.get('collision_obstacle_rate'))} |"
                     f" {_pct(r['timeout_rate'])} | {'–' if math.isnan(nav) else f'{nav:.2f}'} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scenarios", default="corridor,doorway,cluttered,corridor_room")
    p.add_argument("--crowds", default="orca,learned")
    p.add_argument("--robots", default="orca")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    p.add_argument("--out", default=None, help="JSON records (read first: its cells are kept)")
    p.add_argument("--markdown", default=None)
    a = p.parse_args()
    import torch

    from crowdnav_mz.evaluation import evaluate, robot_by_name
    from crowdnav_mz.files import write_json_atomic

    torch.set_num_threads(a.threads)
    records: list[dict] = []
    if a.out and Path(a.out).exists():
        records = json.loads(Path(a.out).read_text())
    done = {(r["scenario"], r["crowd"], r["robot"]) for r in records}
    robots = _named(a.robots)
    for scenario in a.scenarios.split(","):
        for crowd in a.crowds.split(","):
            for label, target in robots:
                if (scenario, crowd, label) in done:
                    continue
                robot = robot_by_name(target)
                try:
                    out = evaluate(robot, scenario, crowd, episodes=a.episodes, progress=False,
                                   workers=a.workers)["summary"]
                    rec = {"scenario": scenario, "crowd": crowd, "robot": label,
                           **{k: v for k, v in out.items() if k not in ("scenario", "humans", "robot")}}
                except ValueError as exc:
                    if "wall nodes" not in str(exc):
                        raise
                    rec = {"scenario": scenario, "crowd": crowd, "robot": label,
                           "skipped": str(exc).split(":")[0]}
                records.append(rec)
                print(json.dumps(rec), flush=True)
                if a.out:
                    write_json_atomic(a.out, records)
    if a.markdown:
        Path(a.markdown).write_text(markdown(records))
    if not a.out:
        json.dump(records, sys.stdout, indent=1)


if __name__ == "__main__":
    main()
