"""How realistic each crowd model is: overlaps and time to goal on the paper's scenarios, and the
fundamental diagram against Weidmann's empirical relation.

Rerun: ``python benchmarks/crowd_realism.py [--crowds orca,social_force,social_force_body,learned,linear]
[--scenarios simple,complex,generalization] [--episodes 200] [--first-seed 20000]
[--densities 0.5,1,...,4] [--seeds 0,1] [--out realism.json] [--figure diagram.png]
[--times-figure times.png]``; ``--plot-only A.json B.json …`` redraws the figures from saved
outputs (several runs, e.g. the optional JuPedSim crowds measured apart, merged by crowd).

For every crowd model (any name :func:`crowdnav_mz.policies.make` takes):

* **(a) overlaps** and **(c) time to goal**, with :func:`crowdnav_mz.human_env.evaluate_crowd`
  on ``--episodes`` test episodes per scenario from ``--first-seed`` (by default seeds the suite
  does not report elsewhere; no robot): the share of humans that ever overlap another,
  overlap-steps per human, goals reached, wall hits, and the time to goal's mean, percentiles and
  every time (for the distribution figure);
* **(b) the fundamental diagram** with :mod:`crowdnav_mz.fundamental`: mean walking speed
  against density in a 3 m corridor, one-way and two-way, nominal densities ``--densities`` and
  ``--seeds`` per density, binned by measured density (0.5 /m² bins) against Weidmann's curve
  (free speed 1.34 m/s, jam density 5.4 /m², γ = 1.913), with the error per bin and the largest
  error over the bins from 0.5 to 3 /m².

Prints a JSON summary per crowd (overlaps per scenario, the largest diagram error per flow);
``--out`` writes every record in full (samples, bins, times). Figures through matplotlib.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np

from crowdnav_mz import fundamental
from crowdnav_mz.human_env import evaluate_crowd

JUDGED_BINS = (0.5, 3.0)
"""The density range (/m²) whose bins the largest error is taken over."""


def judged_error(bins: list[dict]) -> float:
    """The largest |error| over the bins inside :data:`JUDGED_BINS`; NaN when one is empty."""
    lo, hi = JUDGED_BINS
    wanted = [b for b in bins if b["bin_lo"] >= lo and b["bin_hi"] <= hi]
    expected = round((hi - lo) / 0.5)
    if len(wanted) < expected:
        return float("nan")
    return max(abs(b["error_mps"]) for b in wanted)


def measure_crowd(name: str, a: argparse.Namespace) -> dict:
    record: dict = {"crowd": name, "scenarios": {}, "diagram": {}}
    t = time.perf_counter()
    for scenario in a.scenarios.split(","):
        s = evaluate_crowd(name, scenario, episodes=a.episodes, first_seed=a.first_seed,
                           keep_times=True)
        record["scenarios"][scenario] = {k: s[k] for k in (
            "goal_rate", "human_collision_rate", "overlap_steps_per_human", "wall_hit_rate",
            "time_to_goal_s", "time_to_goal_quantiles_s", "times_to_goal_s", "episodes",
            "first_seed")}
    densities = tuple(float(x) for x in a.densities.split(","))
    seeds = tuple(int(x) for x in a.seeds.split(","))
    for flow in fundamental.FLOWS:
        d = fundamental.measure(name, densities, flow, seeds)
        d["max_error_0.5_3"] = judged_error(d["bins"])
        record["diagram"][flow] = d
    record["wall_s"] = time.perf_counter() - t
    record["machine"] = platform.processor() or platform.machine()
    return record


def plot(records: list[dict], figure: str | None, times_figure: str | None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if figure:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
        rho = np.linspace(0.3, 5.4, 200)
        for ax, flow in zip(axes, fundamental.FLOWS):
            ax.plot(rho, fundamental.weidmann_speed(rho), "k-", lw=2.2, label="Weidmann (1993)")
            ax.fill_between(rho, fundamental.weidmann_speed(rho) - 0.15,
                            fundamental.weidmann_speed(rho) + 0.15, color="0.85",
                            label="± 0.15 m/s")
            for r in records:
                bins = r["diagram"][flow]["bins"]
                ax.plot([b["density"] for b in bins], [b["speed_mps"] for b in bins], "o-",
                        ms=4, label=r["crowd"])
            ax.set_title(f"{flow} flow, 3 m corridor")
            ax.set_xlabel("density (persons / m²)")
            ax.set_xlim(0, 4.5)
            ax.grid(alpha=0.3)
        axes[0].set_ylabel("mean walking speed (m/s)")
        axes[1].legend(fontsize=8, loc="upper right")
        fig.tight_layout()
        fig.savefig(figure, dpi=120)
        plt.close(fig)
    if times_figure:
        scenarios = list(records[0]["scenarios"])
        fig, axes = plt.subplots(1, len(scenarios), figsize=(4 * len(scenarios), 4), sharey=True,
                                 squeeze=False)
        for ax, sc in zip(axes[0], scenarios):
            data = [r["scenarios"][sc]["times_to_goal_s"] or [np.nan] for r in records]
            ax.boxplot(data, whis=(5, 95), showfliers=False)
            ax.set_xticks(range(1, len(records) + 1), [r["crowd"] for r in records],
                          rotation=35, ha="right", fontsize=8)
            ax.set_title(sc)
            ax.grid(alpha=0.3, axis="y")
        axes[0][0].set_ylabel("time to goal (s), box 25–75 %, whiskers 5–95 %")
        fig.tight_layout()
        fig.savefig(times_figure, dpi=120)
        plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--crowds", default="orca,social_force,social_force_body,learned,linear")
    p.add_argument("--scenarios", default="simple,complex,generalization")
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--first-seed", type=int, default=20000)
    p.add_argument("--densities", default="0.5,1,1.5,2,2.5,3,3.5,4")
    p.add_argument("--seeds", default="0,1")
    p.add_argument("--out", default=None, help="also write the JSON here")
    p.add_argument("--figure", default=None, help="the fundamental diagram (PNG)")
    p.add_argument("--times-figure", default=None, help="time-to-goal distributions (PNG)")
    p.add_argument("--plot-only", nargs="+", default=None, metavar="JSON",
                   help="redraw the figures from saved outputs instead of measuring")
    a = p.parse_args(argv)
    if a.plot_only:
        records: list[dict] = []
        for path in a.plot_only:
            with open(path) as f:
                for r in json.load(f):
                    records = [x for x in records if x["crowd"] != r["crowd"]] + [r]
        plot(records, a.figure, a.times_figure)
        return 0
    records = [measure_crowd(name, a) for name in a.crowds.split(",")]
    text = json.dumps(records)
    if a.out:
        with open(a.out, "w") as f:
            f.write(text + "\n")
    summary = [{"crowd": r["crowd"],
                **{f"{sc}_overlap": round(v["human_collision_rate"], 4)
                   for sc, v in r["scenarios"].items()},
                **{f"{fl}_max_error": round(d["max_error_0.5_3"], 3)
                   for fl, d in r["diagram"].items()},
                "wall_s": round(r["wall_s"], 1)} for r in records]
    print(json.dumps(summary, indent=1))
    plot(records, a.figure, a.times_figure)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
