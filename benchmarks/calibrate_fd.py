"""Calibrate a crowd model's parameters against Weidmann's fundamental diagram (one-way flow).

Rerun (the calibration behind ``jupedsim_cfsm_weidmann``: about 20–40 s per grid point on one
core, and 1–3 minutes per checked combination)::

    python benchmarks/calibrate_fd.py --crowd jupedsim_cfsm \\
        --grid time_gap=0.5,0.6,0.7 range_neighbor_repulsion=0.3,0.45,0.6 \\
               strength_neighbor_repulsion=4,8,12,16 \\
        --seeds 0 --check-seeds 1,2 --check-best 12 --out calibration.jsonl
    python benchmarks/calibrate_fd.py --crowd jupedsim_cfsm \\
        --grid time_gap=0.5,0.6,0.7 range_neighbor_repulsion=0.15,0.2,0.25 \\
               strength_neighbor_repulsion=8,16 \\
        --seeds 0 --check-seeds 1,2 --check-best 6 --out calibration.jsonl

(the first grid's best combinations jam ``complex``, the second's choice is the model's).

Every combination of the ``--grid`` values (``name=v1,v2,…``, each a keyword of the model's
constructor, :func:`crowdnav_mz.policies.make`) walks the one-way corridor of
:mod:`crowdnav_mz.fundamental` at ``--densities`` with ``--seeds`` (the calibration draws); its
score is the largest |mean speed − Weidmann| over the 0.5 /m² bins from 0.5 to 3 /m²
(:func:`benchmarks.crowd_realism.judged_error`; NaN, ranked last, when a bin is empty). The
``--check-best`` best combinations are then measured again on ``--check-seeds``, draws the
calibration never saw, one-way and two-way, and walk ``--goal-episodes`` test episodes of
``--goal-scenario`` (from seed ``--goal-first-seed``, no robot;
:func:`crowdnav_mz.human_env.evaluate_crowd`) for the share of humans that reach their goals.
The choice (``chosen``) is, among those whose held-out one-way error is at most
``--tolerance`` (0.15 m/s) and whose humans reach their goals at least as often as
``--min-goal-rate`` (a calibration that jams the crowds the robots are tested in is no use),
the one with the smallest held-out two-way error (measured only for those that qualify); none,
when no checked combination qualifies.

Each measured point is a JSON line in ``--out``; a rerun with the same ``--out`` skips what is
there (resumable). Prints the ranking and the held-out check as JSON.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from crowd_realism import judged_error  # noqa: E402

from crowdnav_mz import fundamental  # noqa: E402
from crowdnav_mz.human_env import evaluate_crowd  # noqa: E402
from crowdnav_mz.policies import make  # noqa: E402


def parse_grid(items: list[str]) -> list[dict[str, float]]:
    """``["a=1,2", "b=3"]`` → every combination as keyword dicts; ``ValueError`` naming a bad
    item."""
    axes = []
    for item in items:
        name, eq, values = item.partition("=")
        if not eq or not name or not values:
            raise ValueError(f"--grid item {item!r}: give name=v1,v2,…")
        try:
            axes.append([(name, float(v)) for v in values.split(",")])
        except ValueError:
            raise ValueError(f"--grid item {item!r}: values must be numbers") from None
    return [dict(c) for c in itertools.product(*axes)]


def score_value(e: float) -> float:
    """An error to rank by: NaN (an empty bin) ranks last."""
    return math.inf if math.isnan(e) else e


def score(bins: list[dict]) -> float:
    return score_value(judged_error(bins))


def record_key(r: dict) -> str:
    """What identifies a measured point in ``--out``: a diagram run or a goal-rate run."""
    if r["flow"] == "goals":
        what = [r["scenario"], r["episodes"], r["first_seed"]]
    else:
        what = [list(r["seeds"]), list(r["densities"])]
    return json.dumps([r["crowd"], r["params"], r["flow"], *what], sort_keys=True)


def measure(crowd: str, params: dict, densities: tuple[float, ...], seeds: tuple[int, ...],
            flow: str) -> dict:
    t = time.perf_counter()
    d = fundamental.measure(make(crowd, **params), densities, flow, seeds)
    return {"crowd": crowd, "params": params, "flow": flow, "seeds": list(seeds),
            "densities": list(densities), "max_error_0.5_3": judged_error(d["bins"]),
            "bins": [{k: b[k] for k in ("bin_lo", "bin_hi", "samples", "density", "speed_mps",
                                        "weidmann_mps", "error_mps")} for b in d["bins"]],
            "wall_s": time.perf_counter() - t}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--crowd", required=True, help="a crowd-model name")
    p.add_argument("--grid", nargs="+", required=True, metavar="NAME=V1,V2")
    p.add_argument("--densities", default="0.5,1,1.5,2,2.5,3,3.5")
    p.add_argument("--seeds", default="0", help="the calibration draws")
    p.add_argument("--check-seeds", default="1,2", help="held-out draws for the best ones")
    p.add_argument("--check-best", type=int, default=3)
    p.add_argument("--tolerance", type=float, default=0.15,
                   help="held-out one-way error (m/s) a chosen combination must meet")
    p.add_argument("--goal-scenario", default="complex")
    p.add_argument("--goal-episodes", type=int, default=200)
    p.add_argument("--goal-first-seed", type=int, default=20000)
    p.add_argument("--min-goal-rate", type=float, default=0.98)
    p.add_argument("--out", required=True, help="JSON lines, one per measured point (resumable)")
    a = p.parse_args(argv)
    try:
        grid = parse_grid(a.grid)
    except ValueError as exc:
        p.error(str(exc))
    densities = tuple(float(x) for x in a.densities.split(","))
    seeds = tuple(int(x) for x in a.seeds.split(","))
    check = tuple(int(x) for x in a.check_seeds.split(","))
    done: dict[str, dict] = {}
    if os.path.exists(a.out):
        with open(a.out) as f:
            for line in f:
                r = json.loads(line)
                done[record_key(r)] = r

    def point(params: dict, s: tuple[int, ...], flow: str) -> dict:
        key = record_key({"crowd": a.crowd, "params": params, "flow": flow, "seeds": list(s),
                          "densities": list(densities)})
        if key not in done:
            done[key] = measure(a.crowd, params, densities, s, flow)
            with open(a.out, "a") as f:
                f.write(json.dumps(done[key]) + "\n")
        return done[key]

    def goals(params: dict) -> dict:
        key = record_key({"crowd": a.crowd, "params": params, "flow": "goals",
                          "scenario": a.goal_scenario, "episodes": a.goal_episodes,
                          "first_seed": a.goal_first_seed})
        if key not in done:
            t = time.perf_counter()
            e = evaluate_crowd(make(a.crowd, **params), a.goal_scenario, episodes=a.goal_episodes,
                               first_seed=a.goal_first_seed)
            done[key] = {"crowd": a.crowd, "params": params, "flow": "goals",
                         "scenario": a.goal_scenario, "episodes": a.goal_episodes,
                         "first_seed": a.goal_first_seed, "goal_rate": e["goal_rate"],
                         "human_collision_rate": e["human_collision_rate"],
                         "wall_hit_rate": e["wall_hit_rate"], "wall_s": time.perf_counter() - t}
            with open(a.out, "a") as f:
                f.write(json.dumps(done[key]) + "\n")
        return done[key]

    ranked = sorted(((score(point(g, seeds, "one-way")["bins"]), i, g)
                     for i, g in enumerate(grid)), key=lambda t: (t[0], t[1]))
    checked = []
    for err, _, g in ranked[: a.check_best]:
        one = point(g, check, "one-way")
        reach = goals(g)
        qualifies = (one["max_error_0.5_3"] <= a.tolerance
                     and reach["goal_rate"] >= a.min_goal_rate)
        two = point(g, check, "two-way") if qualifies else None   # only where it decides
        checked.append({"params": g, "calibration_max_error": err,
                        "held_out_one_way_max_error": one["max_error_0.5_3"],
                        "held_out_one_way_errors": [round(b["error_mps"], 3) for b in one["bins"]],
                        f"{a.goal_scenario}_goal_rate": reach["goal_rate"],
                        f"{a.goal_scenario}_overlap_rate": reach["human_collision_rate"],
                        "qualifies": qualifies,
                        "held_out_two_way_max_error": two and two["max_error_0.5_3"]})
    meeting = [c for c in checked if c["qualifies"]]
    chosen = min(meeting, key=lambda c: score_value(c["held_out_two_way_max_error"]),
                 default=None)
    print(json.dumps({"crowd": a.crowd, "grid_points": len(grid),
                      "ranking": [{"params": g, "max_error": e} for e, _, g in ranked],
                      "held_out": checked, "chosen": chosen}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
