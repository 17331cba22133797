"""Robots × crowd models × robot visible / invisible: success with 95 % intervals and the
robot's cost to the crowd, on the same test seeds.

Rerun: ``python benchmarks/robot_crowd_table.py [--scenario complex]
[--robots orca,hyp2nav-e2-complex,hyp2nav-e128-complex,sgd3qn-icm-complex,cotrained=runs/cotrain/robot.pt]
[--crowds orca,social_force,learned,learned_reactive,cotrained=runs/cotrain/crowd.pt]
[--episodes 200] [--workers 2] [--threads 1] [--out results.json] [--markdown table.md]``

Every cell is :func:`crowdnav_mz.evaluation.evaluate` with ``crowd_cost=True``: ``--episodes``
test episodes of the robot among the crowd (the robot hidden from the crowd, or visible to it:
the override ``robot__visible``), each run again without the robot for the crowd's extra time
to goal (:func:`crowdnav_mz.evaluation.crowd_cost`). A robot is anything
:func:`crowdnav_mz.evaluation.robot_by_name` loads, a crowd anything
:func:`crowdnav_mz.policies.make` builds, or ``label=path.pt`` for a learned-crowd checkpoint; a
robot or crowd given as ``label=path`` is named by its label. ``--out`` is read first and its
cells are kept, so an interrupted run goes on where it stopped (the file is rewritten
atomically after every cell). Prints the JSON records; ``--markdown`` also writes the table.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path


def _named(items: str) -> list[tuple[str, str]]:
    out = []
    for item in items.split(","):
        label, sep, target = item.strip().partition("=")
        out.append((label, target) if sep else (label, label))
    return out


def _crowd(target: str):
    from crowdnav_mz import policies

    if target.endswith(".pt"):
        return policies.make("learned", checkpoint=target)
    return target


def _pct(x: float) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f}"


def markdown(records: list[dict], robots: list[str], crowds: list[str]) -> str:
    """The table: one row per robot and crowd, success [95 % CI] and the crowd's extra time to
    goal (s) [95 % CI], invisible and visible side by side."""
    by = {(r["robot"], r["crowd"], r["robot_visible"]): r for r in records}
    lines = ["| robot | crowd | success, invisible | success, visible | crowd extra time (s),"
             " invisible | crowd extra time (s), visible |", "|---|---|---|---|---|---|"]
    for robot in robots:
        for crowd in crowds:
            cells = []
            for key in ("success", "extra"):
                for visible in (False, True):
                    r = by.get((robot, crowd, visible))
                    if r is None:
                        cells.append("")
                    elif key == "success":
                        lo, hi = r["success_ci95"]
                        cells.append(f"{_pct(r['success_rate'])} [{_pct(lo)}, {_pct(hi)}]")
                    else:
                        lo, hi = r["extra_time_to_goal_ci95"]
                        cells.append(f"{r['extra_time_to_goal_s']:.3f} [{lo:.3f}, {hi:.3f}]")
            lines.append(f"| {robot} | {crowd} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    from crowdnav_mz.evaluation import evaluate, robot_by_name
    from crowdnav_mz.files import write_atomically

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scenario", default="complex")
    p.add_argument("--robots", default="orca,hyp2nav-e2-complex,hyp2nav-e128-complex,"
                                        "sgd3qn-icm-complex")
    p.add_argument("--crowds", default="orca,social_force,learned,learned_reactive")
    p.add_argument("--visibility", default="invisible,visible")
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    p.add_argument("--out", default=None, help="JSON records (read first: its cells are kept)")
    p.add_argument("--markdown", default=None)
    a = p.parse_args(argv)
    import torch

    torch.set_num_threads(a.threads)
    robots, crowds = _named(a.robots), _named(a.crowds)
    visibility = [{"invisible": False, "visible": True}[v] for v in a.visibility.split(",")]
    records = []
    if a.out and Path(a.out).is_file():
        records = json.loads(Path(a.out).read_text())
    done = {(r["robot"], r["crowd"], r["robot_visible"], r["episodes"]) for r in records}
    for robot_label, robot_target in robots:
        for crowd_label, crowd_target in crowds:
            for visible in visibility:
                if (robot_label, crowd_label, visible, a.episodes) in done:
                    continue
                print(f"{robot_label} among {crowd_label}, robot "
                      f"{'visible' if visible else 'invisible'}", file=sys.stderr)
                robot = robot_by_name(robot_target)
                s = evaluate(robot, a.scenario, _crowd(crowd_target), episodes=a.episodes,
                             workers=a.workers, crowd_cost=True, robot__visible=visible)["summary"]
                cc = s["crowd_cost"]
                records.append({
                    "robot": robot_label, "crowd": crowd_label, "robot_visible": visible,
                    "scenario": s["scenario"], "episodes": a.episodes,
                    "success_rate": s["success_rate"], "success_ci95": s["success_ci95"],
                    "collision_rate": s["collision_rate"], "timeout_rate": s["timeout_rate"],
                    "navigation_time_s": s["navigation_time_s"],
                    "extra_time_to_goal_s": cc["extra_time_to_goal_s"],
                    "extra_time_to_goal_ci95": cc["extra_time_to_goal_ci95"],
                    "extra_path_m": cc["extra_path_m"], "delayed_frac": cc["delayed_frac"],
                    "censored": cc["censored"],
                    "intrusion_steps_per_human": cc["intrusion_steps_per_human"],
                    "wall_clock_s": s["wall_clock_s"]})
                if a.out:
                    text = json.dumps(records, indent=1)
                    write_atomically(a.out, lambda f: f.write(text.encode("utf-8")))
    print(json.dumps(records, indent=1))
    if a.markdown:
        table = markdown(records, [r for r, _ in robots], [c for c, _ in crowds])
        write_atomically(a.markdown, lambda f: f.write(table.encode("utf-8")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
