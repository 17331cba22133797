"""How many test episodes can a robot win at all? A space-time reachability bound for scenarios
whose crowd does not see the robot.

Rerun: ``python benchmarks/feasibility.py [--scenarios corridor,doorway,cluttered,corridor_room]
[--crowd orca] [--episodes 200] [--cell 0.05] [--margin 0] [--robot NAME] [--out feasibility.json]``

With ``robot.visible = false`` the humans' paths do not depend on the robot until it collides
(which ends the episode), so each test seed has one fixed crowd future
(:func:`crowdnav_mz.evaluation._without_robot`). This script floods the set of places a disc of
the robot's radius could be at each step: from the start, every step it may move up to
``v_pref · dt`` in any direction (holonomic, no turning limit, an oracle that knows where every
human will be), onto grid cells (``--cell`` metres) clear of the obstacles by its radius and of
every human by the sum of radii at both ends of the step. The episode counts as winnable when
the set reaches the goal (within the robot's radius) before the time limit. It bounds what any
robot of that speed and size can do among that crowd — the unicycle robot has a turning limit on
top — up to the grid's resolution. Prints, per scenario, the winnable fraction with its 95 %
Wilson interval and the oracle's mean time to the goal, as JSON.

``--margin M`` keeps the oracle a further M metres from every human (not from walls): with the
reward's discomfort distance (0.2 m) it counts the episodes that can be won without ever
entering anyone's discomfort zone, that is without paying the reward's discomfort term.

``--robot NAME`` (a shipped robot, a checkpoint or a run directory) also plays that robot on the
same seeds and reports the seeds it fails, by event, and how many of them the oracle cannot win
either at this margin.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
from matplotlib.path import Path as PolygonPath
from scipy import ndimage

from crowdnav_mz.evaluation import _without_robot
from crowdnav_mz.files import write_json_atomic
from crowdnav_mz.metrics import wilson_interval
from crowdnav_mz.wrappers import RobotEnv


def _static_free(scenario, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Grid cells where the robot's disc touches no obstacle edge and is not inside a polygon."""
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    P = np.stack([X, Y], -1)
    r = scenario.robot.radius_m
    free = np.ones(X.shape, bool)
    for ob in scenario.obstacles:
        v = np.asarray(ob.vertices, float)
        edges = [(v[0], v[1])] if len(v) == 2 else [(v[i], v[(i + 1) % len(v)]) for i in range(len(v))]
        for a, b in edges:
            ab = b - a
            t = np.clip(((P - a) @ ab) / (ab @ ab), 0.0, 1.0)
            free &= np.linalg.norm(P - (a + t[..., None] * ab), axis=-1) > r
        if len(v) > 2:
            free &= ~PolygonPath(v).contains_points(P.reshape(-1, 2)).reshape(X.shape)
    return free


def winnable(env: RobotEnv, seed: int, cell: float, margin: float = 0.0) -> float | None:
    """The oracle's time to the goal (s) in episode ``seed``, or ``None`` if it cannot get there
    while keeping ``margin`` metres clear of every human."""
    s = env.env.scenario
    track = _without_robot(env, seed)                       # (steps + 1, n, 2)
    radii = env.env.world.radius[1:]
    pts = np.concatenate([track.reshape(-1, 2), [s.robot.start, s.robot.goal]])
    lo, hi = pts.min(0) - 2.0, pts.max(0) + 2.0
    xs, ys = np.arange(lo[0], hi[0] + cell / 2, cell), np.arange(lo[1], hi[1] + cell / 2, cell)
    static = _static_free(s, xs, ys)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    P = np.stack([X, Y], -1)
    step = s.robot.v_pref_mps * s.time_step_s / cell
    k = int(np.floor(step))
    ii, jj = np.mgrid[-k:k + 1, -k:k + 1]
    disc = ii ** 2 + jj ** 2 <= step ** 2
    r = s.robot.radius_m
    goal = np.linalg.norm(P - np.asarray(s.robot.goal), axis=-1) < r
    reach = np.zeros(X.shape, bool)
    reach[np.unravel_index(np.argmin(np.linalg.norm(P - np.asarray(s.robot.start), axis=-1)),
                           X.shape)] = True
    origin = np.array([xs[0], ys[0]])

    def humans_clear(q: np.ndarray) -> np.ndarray:
        """Cells clear of every human at positions ``q``: each disc is tested on its own
        bounding window of cells only."""
        clear = np.ones(X.shape, bool)
        for j, c in enumerate(q):
            reach_m = r + radii[j] + margin
            i0 = np.maximum(np.floor((c - reach_m - origin) / cell).astype(int), 0)
            i1 = np.minimum(np.ceil((c + reach_m - origin) / cell).astype(int) + 1, X.shape)
            win = (slice(i0[0], i1[0]), slice(i0[1], i1[1]))
            clear[win] &= np.linalg.norm(P[win] - c, axis=-1) > reach_m
        return clear

    before = humans_clear(track[0])
    for t in range(1, len(track)):
        now = humans_clear(track[t])                    # each step's humans tested once
        reach = ndimage.binary_dilation(reach, disc) & static & before & now
        before = now
        if (reach & goal).any():
            return t * s.time_step_s
        if not reach.any():
            return None
    return None


def _robot_failures(robot, ref: str, scenario: str, crowd: str | None, episodes: int,
                    times: list[float | None]) -> dict:
    """The seeds ``robot`` (named ``ref``) fails on, by event, and how many of them the oracle
    cannot win."""
    from crowdnav_mz.evaluation import run_episodes

    records = run_episodes(robot, scenario, humans=crowd, episodes=episodes, progress=False)
    failed: dict[str, list[int]] = {}
    for r in records:
        if r.event != "success":
            failed.setdefault(r.event, []).append(r.seed)
    return {"name": ref, "success_rate": sum(r.event == "success" for r in records) / episodes,
            "failed_seeds": failed,
            "failed_not_winnable": {e: sum(times[s] is None for s in seeds)
                                    for e, seeds in failed.items()}}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenarios", default="corridor,doorway,cluttered,corridor_room")
    p.add_argument("--crowd", default=None, help="crowd policy (default: each scenario's)")
    p.add_argument("--episodes", type=int, default=200, help="test seeds 0 … episodes − 1")
    p.add_argument("--cell", type=float, default=0.05, help="grid cell (m)")
    p.add_argument("--margin", type=float, default=0.0,
                   help="extra clearance from every human (m; 0.2 = the discomfort distance)")
    p.add_argument("--robot", default=None,
                   help="also play this robot (shipped name, checkpoint or run) on the same seeds")
    p.add_argument("--out", default=None, help="also write the JSON here")
    a = p.parse_args(argv)
    if a.episodes < 1 or not a.cell > 0 or not a.margin >= 0:
        p.error("--episodes must be >= 1, --cell > 0 and --margin >= 0")
    robot = None
    if a.robot:                          # before the oracle's minutes, so a bad name fails at once
        from crowdnav_mz.agents.checkpoint import load_robot_ref
        robot = load_robot_ref(a.robot)
    result = {"episodes": a.episodes, "cell_m": a.cell, "margin_m": a.margin, "scenarios": {}}
    for name in [x.strip() for x in a.scenarios.split(",") if x.strip()]:
        env = RobotEnv(name, humans=a.crowd, split="test")
        if env.env.scenario.robot.visible:
            p.error(f"scenario {name!r}: the robot is visible to its crowd, whose paths then depend"
                    " on the robot; this bound holds only for an unseen robot")
        t0 = time.perf_counter()
        times = [winnable(env, seed, a.cell, a.margin) for seed in range(a.episodes)]
        env.close()
        won = [x for x in times if x is not None]
        lo, hi = wilson_interval(len(won), a.episodes)
        result["scenarios"][name] = {
            "crowd": a.crowd or env.env.scenario.crowd.policy,
            "winnable_rate": len(won) / a.episodes, "winnable_ci95": [lo, hi],
            "oracle_time_s": float(np.mean(won)) if won else None,
            "not_winnable_seeds": [s for s, x in enumerate(times) if x is None],
            "wall_s": time.perf_counter() - t0}
        if robot is not None:
            result["scenarios"][name]["robot"] = _robot_failures(robot, a.robot, name, a.crowd,
                                                                 a.episodes, times)
        print(f"{name}: {len(won)}/{a.episodes} winnable", file=sys.stderr, flush=True)
    text = json.dumps(result, indent=2)
    print(text)
    if a.out:
        write_json_atomic(a.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
