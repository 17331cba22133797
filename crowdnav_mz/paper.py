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


def paper_tables(episodes: int = 1000, first_seed: int = 0, workers: int = 1, compile: bool = False,
                 progress: bool = True, scenarios: list[str] | None = None,
                 ray: str | None = None, batch: int | None = None) -> list[dict[str, Any]]:
    """Evaluate every row of :data:`PAPER` whose robot is available; one dict per row with the
    paper's figures (``paper``) and ours (``ours``: the evaluation summary, or ``None`` with a
    ``note``). ``ray``: run the episodes as Ray tasks; ``batch``: episodes a trained robot plays
    at once (both :func:`crowdnav_mz.evaluation.run_episodes`)."""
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
            key = (row.robot, row.scenario)
            if key not in cache:
                robot = (make_robot("orca") if row.robot == "orca"
                         else load_robot(pretrained=row.robot, compile=compile))
                cache[key] = evaluate(robot, row.scenario, None, episodes, first_seed,
                                      progress=progress, workers=workers, ray=ray,
                                      batch=None if row.robot == "orca" else batch)["summary"]
                if row.robot != "orca":
                    m = shipped.manifest(row.robot)
                    cache[key].update(parameters=m["parameters"], trained_on=m["scenario"],
                                      training_wall_clock_s=m["wall_clock_s"],
                                      training_episodes=m["episodes"])
            entry["ours"] = cache[key]
        out.append(entry)
    return out


def format_tables(rows: list[dict[str, Any]], markdown: bool = False) -> str:
    """The rows grouped by scenario, paper's figures beside ours."""
    cols = ["method", "params (paper / ours)", "nav time s (paper / ours)",
            "avg return (paper / ours)", "success % (paper)", "success % [95% CI] (ours)"]
    blocks = []
    for scenario, title in SCENARIO_TITLES.items():
        group = [r for r in rows if r["scenario"] == scenario]
        if not group:
            continue
        body = []
        for r in group:
            p, o = r["paper"], r["ours"]
            if o is None:
                ours = ["–", "–", "–", r["note"]]
            else:
                lo, hi = o["success_ci95"]
                nav = o["navigation_time_s"]
                ours = [f"{o['parameters']:,}" if "parameters" in o else "–",
                        "n/a" if math.isnan(nav) else f"{nav:.2f}", f"{o['average_return']:.3f}",
                        f"{100 * o['success_rate']:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"]
            body.append([r["method"], f"{p['params']} / {ours[0]}", f"{p['navigation_time_s']:.2f} / {ours[1]}",
                         f"{p['average_return']:.3f} / {ours[2]}", f"{p['success_pct']:.1f}", ours[3]])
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
    return "\n\n".join(blocks)
