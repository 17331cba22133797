"""The paper's tables, side by side with the shipped robots: ``python -m crowdnav_mz.evaluate --paper-tables``.

:data:`PAPER` holds the published rows (Hyp²Nav, IROS 2024, Tables I–III; SPEC section 1): for
each test scenario the method, its parameter count, navigation time, average return and success
rate on 1000 test episodes. :func:`paper_tables` re-evaluates the robots this suite ships
(:mod:`crowdnav_mz.agents.shipped`) and the ORCA robot on the same number of test episodes of each
scenario (`simple`, `complex`, `complex_square`, and `generalization` — 20 humans — with the
complex-trained robots) and returns our row beside the paper's. A row whose robot is not shipped
says so instead of a number; SafeCrowdNav is not part of the suite.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from crowdnav_mz.agents import shipped
from crowdnav_mz.agents.checkpoint import load_robot
from crowdnav_mz.evaluation import evaluate, make_robot

SCENARIO_TITLES = {"complex": "complex, circle crossing (10 humans)",
                   "complex_square": "complex, square crossing (10 humans)",
                   "simple": "simple (5 humans)",
                   "generalization": "20 humans (robots trained on complex)"}


@dataclass(frozen=True)
class PaperRow:
    scenario: str
    method: str
    robot: str | None        # "orca", a shipped robot's name, or None (not in the suite)
    params: str
    nav_time_s: float
    average_return: float
    success_pct: float


PAPER: tuple[PaperRow, ...] = (
    PaperRow("complex", "ORCA robot", "orca", "–", 11.01, 0.331, 76.9),
    PaperRow("complex", "SG-D3QN-ICM", "sgd3qn-icm-complex", "361K", 11.37, 0.668, 96.8),
    PaperRow("complex", "SafeCrowdNav", None, "361K", 11.18, 0.673, 97.7),
    PaperRow("complex", "Hyp²Nav-128", "hyp2nav-e128-complex", "144K", 10.94, 0.678, 97.9),
    PaperRow("complex", "Hyp²Nav (E=2)", "hyp2nav-e2-complex", "55K", 12.04, 0.698, 99.3),
    PaperRow("complex_square", "ORCA robot", "orca", "–", 12.86, 0.442, 84.0),
    PaperRow("complex_square", "Hyp²Nav (E=2)", "hyp2nav-e2-complex", "55K", 11.08, 0.715, 99.8),
    PaperRow("simple", "ORCA robot", "orca", "–", 13.87, 0.323, 73.6),
    PaperRow("simple", "Hyp²Nav-128", "hyp2nav-e128-simple", "144K", 10.56, 0.747, 100.0),
    PaperRow("simple", "Hyp²Nav (E=2)", "hyp2nav-e2-simple", "55K", 10.66, 0.707, 99.5),
    PaperRow("generalization", "Hyp²Nav (E=2)", "hyp2nav-e2-complex", "55K", 14.55, 0.571, 94.6),
    PaperRow("generalization", "SG-D3QN-ICM", "sgd3qn-icm-complex", "–", 13.81, 0.559, 93.2),
)


SEED_SUFFIX = "-seed"
"""A shipped robot ``NAME`` trained again with another training seed ``K`` ships as
``NAME-seedK`` (its manifest says the seed and the recipe)."""


def seed_variants(name: str) -> list[str]:
    """Shipped robot ``name`` and its other training seeds (``NAME-seedK``), by ``K``."""
    names = set(shipped.available())
    if name not in names:
        return []
    prefix = f"{name}{SEED_SUFFIX}"
    others = sorted((int(n[len(prefix):]), n) for n in names
                    if n.startswith(prefix) and n[len(prefix):].isdigit())
    return [name] + [n for _, n in others]


def across_seeds(values: list[float]) -> dict[str, Any]:
    """Mean of one figure over training seeds with the 95 % interval of that mean (Student's t
    over the seeds, ``scipy.stats.t``; NaN for a single seed)."""
    from scipy.stats import t

    v = np.asarray(values, np.float64)
    k = len(v)
    mean = float(v.mean())
    if k < 2:
        return {"mean": mean, "ci95": [math.nan, math.nan], "seeds": k}
    half = float(t.ppf(0.975, k - 1) * v.std(ddof=1) / math.sqrt(k))
    return {"mean": mean, "ci95": [mean - half, mean + half], "seeds": k}


def paper_tables(episodes: int = 1000, first_seed: int = 0, workers: int = 1, compile: bool = False,
                 progress: bool = True, scenarios: list[str] | None = None,
                 ray: str | None = None, batch: int | None = None,
                 seeds: bool = False, device: Any = "cpu",
                 plan_discomfort: float | None = None,
                 plan_discomfort_dist_m: float | None = None) -> list[dict[str, Any]]:
    """Evaluate every row of :data:`PAPER` whose robot is available; one dict per row with the
    paper's figures (``paper``) and ours (``ours``: the evaluation summary, or ``None`` with a
    ``note``). ``ray``: run the episodes as Ray tasks; ``batch``: episodes a trained robot plays
    at once (both :func:`crowdnav_mz.evaluation.run_episodes`); ``device``: where the trained
    robots plan (:func:`crowdnav_mz.agents.device.resolve_device`); ``plan_discomfort`` /
    ``plan_discomfort_dist_m``: the trained robots' planning margin
    (:meth:`crowdnav_mz.agents.d3qn.D3QNLearner.set_planning_discomfort`; the ORCA robot has no
    planner of that kind and plays as always).

    With ``seeds``, a row of a trained robot is evaluated for every training seed it ships with
    (:func:`seed_variants`): ``seeds`` lists each one's robot, training seed and summary, and
    ``ours`` holds the seed-0 robot's summary plus ``over_seeds``: the success rate, navigation
    time and average return as :func:`across_seeds` means."""
    if scenarios is not None:
        unknown = sorted(set(scenarios) - set(SCENARIO_TITLES))
        if unknown:
            raise ValueError(f"--paper-tables has no scenario {', '.join(unknown)}; its tables are"
                             f" {', '.join(SCENARIO_TITLES)}")
    shipped_names = set(shipped.available())
    cache: dict[tuple[str, str], dict[str, Any]] = {}
    out = []
    for row in PAPER:
        if scenarios is not None and row.scenario not in scenarios:
            continue
        entry: dict[str, Any] = {"scenario": row.scenario, "method": row.method, "robot": row.robot,
                                 "paper": {"params": row.params, "navigation_time_s": row.nav_time_s,
                                           "average_return": row.average_return,
                                           "success_pct": row.success_pct},
                                 "ours": None, "note": ""}
        if row.robot is None:
            entry["note"] = "not part of this suite"
        elif row.robot != "orca" and row.robot not in shipped_names:
            entry["note"] = f"robot {row.robot!r} not shipped"
        else:
            names = seed_variants(row.robot) if seeds and row.robot != "orca" else [row.robot]
            for name in names:
                key = (name, row.scenario)
                if key not in cache:
                    robot = (make_robot("orca") if name == "orca"
                             else load_robot(pretrained=name, compile=compile, device=device,
                                             plan_discomfort=plan_discomfort,
                                             plan_discomfort_dist_m=plan_discomfort_dist_m))
                    cache[key] = evaluate(robot, row.scenario, None, episodes, first_seed,
                                          progress=progress, workers=workers, ray=ray,
                                          batch=None if name == "orca" else batch)["summary"]
                    if name != "orca":
                        m = shipped.manifest(name)
                        cache[key].update(parameters=m["parameters"], trained_on=m["scenario"],
                                          training_wall_clock_s=m["wall_clock_s"],
                                          training_episodes=m["episodes"], training_seed=m["seed"])
            entry["ours"] = dict(cache[(row.robot, row.scenario)])
            if len(names) > 1 or (seeds and row.robot != "orca"):
                each = [cache[(n, row.scenario)] for n in names]
                entry["seeds"] = [{"robot": n, "seed": e["training_seed"], "summary": e}
                                  for n, e in zip(names, each)]
                entry["ours"]["over_seeds"] = {
                    k: across_seeds([e[k] for e in each])
                    for k in ("success_rate", "navigation_time_s", "average_return")}
        out.append(entry)
    return out


def format_tables(rows: list[dict[str, Any]], markdown: bool = False) -> str:
    """The rows grouped by scenario, paper's figures beside ours. Rows evaluated over training
    seeds (``paper_tables(seeds=True)``) show the means over seeds, the success rate with the
    95 % interval across seeds, and each seed's success rate."""
    by_seeds = any("seeds" in r for r in rows)
    cols = ["method", "params (paper / ours)", "nav time s (paper / ours)",
            "avg return (paper / ours)", "success % (paper)",
            "success % [95% CI] (ours; trained robots: mean over seeds, CI across seeds)"
            if by_seeds else "success % [95% CI] (ours)"] + (["success % per training seed"] if by_seeds else [])
    blocks = []
    for scenario, title in SCENARIO_TITLES.items():
        group = [r for r in rows if r["scenario"] == scenario]
        if not group:
            continue
        body = []
        for r in group:
            p, o = r["paper"], r["ours"]
            per_seed = "–"
            if o is None:
                ours = ["–", "–", "–", r["note"]]
            elif "over_seeds" in o:
                sv = o["over_seeds"]
                nav, ret, succ = (sv[k]["mean"] for k in ("navigation_time_s", "average_return",
                                                          "success_rate"))
                lo, hi = sv["success_rate"]["ci95"]
                ci = "" if math.isnan(lo) else f" [{100 * lo:.1f}, {100 * hi:.1f}]"
                ours = [f"{o['parameters']:,}" if "parameters" in o else "–",
                        "n/a" if math.isnan(nav) else f"{nav:.2f}", f"{ret:.3f}",
                        f"{100 * succ:.1f}{ci} ({sv['success_rate']['seeds']} seeds)"]
                per_seed = " / ".join(f"{100 * e['summary']['success_rate']:.1f} (seed {e['seed']})"
                                      for e in r["seeds"])
            else:
                lo, hi = o["success_ci95"]
                nav = o["navigation_time_s"]
                ours = [f"{o['parameters']:,}" if "parameters" in o else "–",
                        "n/a" if math.isnan(nav) else f"{nav:.2f}", f"{o['average_return']:.3f}",
                        f"{100 * o['success_rate']:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"]
            body.append([r["method"], f"{p['params']} / {ours[0]}", f"{p['navigation_time_s']:.2f} / {ours[1]}",
                         f"{p['average_return']:.3f} / {ours[2]}", f"{p['success_pct']:.1f}", ours[3]]
                        + ([per_seed] if by_seeds else []))
        episodes = next((r["ours"]["episodes"] for r in group if r["ours"] is not None), None)
        head = f"{title}" + (f" — ours on {episodes} test episodes" if episodes else "")
        if markdown:
            lines = [f"**{head}**", "", "| " + " | ".join(cols) + " |",
                     "|" + "|".join("---" for _ in cols) + "|"]
            lines += ["| " + " | ".join(b) + " |" for b in body]
        else:
            widths = [max(len(c), *(len(b[i]) for b in body)) for i, c in enumerate(cols)]
            fmt = "  ".join(f"{{:<{w}}}" if i == 0 else f"{{:>{w}}}" for i, w in enumerate(widths))
            lines = [head, fmt.format(*cols), *(fmt.format(*b) for b in body)]
        blocks.append("\n".join(lines))
    planning = next((r["ours"]["planning_discomfort"] for r in rows
                     if r["ours"] is not None and r["ours"].get("planning_discomfort")), None)
    if planning is not None:
        blocks.append(f"The trained robots planned with discomfort weight {planning['discomfort']:g}"
                      f" within {planning['discomfort_dist_m']:g} m (trained with"
                      f" {planning['trained_discomfort']:g} within"
                      f" {planning['trained_discomfort_dist_m']:g} m); the paper's planner uses"
                      f" the training reward.")
    return "\n\n".join(blocks)
