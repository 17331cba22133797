"""The paper's embedding-size study: ``python -m crowdnav_mz.study embedding RUN_OR_NAME… --out study.png``.

Each argument is a training run directory (its ``best.pt`` is used), a checkpoint file, or the
name of a shipped robot (:mod:`crowdnav_mz.pretrained`). Every robot is evaluated on the same
``--episodes`` test episodes of ``--scenario`` (default ``complex``); the command prints a table
(geometry — hyperbolic for the HyperPlanner head, Euclidean for its mirror or SG-D3QN's own head
—, E, parameters, success rate with its 95 % interval, collision and time-out rates, navigation
time, average return) and draws a bar chart (PNG) with two panels, success rate and navigation
time, one group of bars per embedding size and one colour per geometry; the 95 % interval of the
success rate is drawn on its bar. ``--json PATH`` writes the summaries.
"""

from __future__ import annotations

import contextlib
import math
import sys
from typing import Any, Sequence

import numpy as np

from crowdnav_mz.agents.checkpoint import load_robot_ref as load_robot
from crowdnav_mz.cli import USER_ERRORS, CommandParser, fail
from crowdnav_mz.cluster import add_ray_options, ray_option_error, ray_session

GEOMETRY_COLORS = {"hyperbolic": "tab:blue", "Euclidean": "tab:red"}
"""Bar colours of the geometries (matplotlib's named colours), in the legend's order."""


def describe(robot) -> dict[str, Any]:
    """Geometry, embedding size and parameter count of a trained robot's model."""
    mc = robot.learner.model_config
    geometry = "hyperbolic" if mc.agent == "hyp2nav" else "Euclidean"
    e = mc.embedding_dim if mc.embedding_dim is not None else 128
    return {"geometry": geometry, "embedding_dim": int(e), "agent": mc.agent, "curiosity": mc.curiosity,
            "head": "SG-D3QN dueling" if mc.embedding_dim is None else
            ("HyperPlanner" if mc.agent == "hyp2nav" else "Euclidean mirror"),
            "parameters": robot.learner.parameter_counts()["total"]}


def embedding_study(refs: Sequence[str], scenario: str = "complex", episodes: int = 1000,
                    first_seed: int = 0, workers: int = 1, progress: bool = True,
                    compile: bool = False, ray: str | None = None) -> list[dict[str, Any]]:
    from crowdnav_mz.evaluation import evaluate

    if compile and workers > 1:
        raise ValueError("compile and workers > 1 do not combine (a compiled robot stays in its process)")
    if compile and ray is not None:
        raise ValueError("compile and --ray do not combine (a compiled robot stays in its process)")
    out = []
    for ref in refs:
        robot = load_robot(ref)
        if compile:
            robot.learner.compile()
        s = evaluate(robot, scenario, None, episodes, first_seed, progress=progress,
                     workers=workers, ray=ray)["summary"]
        out.append({"ref": ref, "name": robot.name, **describe(robot), "summary": s})
    return out


def format_table(rows: list[dict[str, Any]]) -> str:
    cols = ["robot", "geometry", "E", "params", "success % [95% CI]", "collision %", "timeout %",
            "nav time s", "avg return"]
    body = []
    for r in sorted(rows, key=lambda r: (r["embedding_dim"], r["geometry"])):
        s = r["summary"]
        lo, hi = s["success_ci95"]
        nav = s["navigation_time_s"]
        body.append([r["name"], r["geometry"], str(r["embedding_dim"]), f"{r['parameters']:,}",
                     f"{100 * s['success_rate']:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]",
                     f"{100 * s['collision_rate']:.1f}", f"{100 * s['timeout_rate']:.1f}",
                     "n/a" if math.isnan(nav) else f"{nav:.2f}", f"{s['average_return']:.3f}"])
    widths = [max(len(c), *(len(b[i]) for b in body)) for i, c in enumerate(cols)]
    fmt = "  ".join(f"{{:<{w}}}" if i < 2 else f"{{:>{w}}}" for i, w in enumerate(widths))
    s0 = rows[0]["summary"]
    head = f"embedding-size study | scenario {s0['scenario']} | {s0['episodes']} test episodes each"
    return "\n".join([head, fmt.format(*cols), *(fmt.format(*b) for b in body)])


def figure(rows: list[dict[str, Any]]):
    """The study's bar chart as a :class:`matplotlib.figure.Figure`: two panels, test success
    rate (%) with its 95 % interval as an error bar, and navigation time (s) of the successful
    episodes; one group of bars per embedding size E, one bar per geometry in each group
    (:data:`GEOMETRY_COLORS`, named in the legend below), its value written above it as the
    table writes it (:func:`format_table`; "n/a" where no episode succeeded). Two rows of one
    geometry and size are an error."""
    from matplotlib.figure import Figure

    sizes = sorted({r["embedding_dim"] for r in rows})                      # groups, ascending
    geoms = [g for g in GEOMETRY_COLORS if any(r["geometry"] == g for r in rows)]  # bars of a group
    by: dict[tuple[int, str], dict[str, Any]] = {}
    for r in rows:
        key = (r["embedding_dim"], r["geometry"])
        if key in by:
            raise ValueError(f"{by[key]['name']!r} and {r['name']!r} are both {r['geometry']} with"
                             f" E = {r['embedding_dim']}: one bar each, give one of them")
        by[key] = r
    navs = [r["summary"]["navigation_time_s"] for r in rows]
    nav_hi = max([v for v in navs if math.isfinite(v)], default=1.0)
    fig = Figure(figsize=(10.4, 3.6), dpi=100, layout="constrained")
    success_ax, nav_ax = fig.subplots(1, 2)
    panels = [(success_ax, "test success rate (%), 95 % interval",
               lambda s: 100 * s["success_rate"], 112.0, "{:.1f}"),
              (nav_ax, "navigation time (s)", lambda s: s["navigation_time_s"], nav_hi * 1.15,
               "{:.2f}")]
    width = 0.8 / len(geoms)
    handles = []
    for ax, title, value, y_hi, label in panels:
        ax.set_title(title, loc="left", fontsize=10)
        ax.set_xlabel("embedding size E")
        ax.set_xticks(range(len(sizes)), [str(e) for e in sizes])
        ax.set_ylim(0.0, y_hi)
        ax.grid(True, axis="y", color="0.9")
        ax.set_axisbelow(True)
        for bi, g in enumerate(geoms):
            xs, heights, errors, tops = [], [], [], []
            for gi, e in enumerate(sizes):
                if (e, g) not in by:
                    continue
                s = by[(e, g)]["summary"]
                x, v = gi + (bi - (len(geoms) - 1) / 2) * width, value(s)
                if not math.isfinite(v):
                    ax.annotate("n/a", (x, 0.0), xytext=(0, 2), textcoords="offset points",
                                ha="center", va="bottom", color="0.45", fontsize=8)
                    continue
                lo, hi = s["success_ci95"]
                xs.append(x)
                heights.append(v)
                errors.append((v - 100 * lo, 100 * hi - v))
                tops.append(100 * hi if ax is success_ax else v)
            bars = ax.bar(xs, heights, width * 0.95, color=GEOMETRY_COLORS[g], label=g,
                          yerr=np.transpose(errors) if ax is success_ax and xs else None,
                          capsize=3)
            for x, v, top in zip(xs, heights, tops):
                ax.annotate(label.format(v), (x, top), xytext=(0, 2), textcoords="offset points",
                            ha="center", va="bottom", fontsize=8)
            if ax is success_ax:
                handles.append(bars)
    success_ax.set_yticks(range(0, 101, 20))
    fig.legend(handles=handles, loc="outside lower center", ncols=len(geoms), frameon=False)
    return fig


def main(argv: list[str] | None = None) -> int:
    from crowdnav_mz.files import write_json_atomic, write_png

    p = CommandParser(prog="python -m crowdnav_mz.study", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("embedding", help="success and navigation time by embedding size and geometry")
    e.add_argument("robots", nargs="+", help="run directories, checkpoint files or shipped robot names")
    e.add_argument("--scenario", default="complex", help="test scenario (default complex)")
    e.add_argument("--episodes", type=int, default=1000, help="test episodes per robot")
    e.add_argument("--first-seed", type=int, default=0, help="first test seed")
    e.add_argument("--workers", type=int, default=1, help="evaluation processes")
    add_ray_options(e, what="the episodes (the records of --workers 1)")
    e.add_argument("--compile", action="store_true",
                   help="run each planner through torch.compile (faster decisions after a short compile)")
    e.add_argument("--out", default="embedding_study.png", help="bar chart PNG")
    e.add_argument("--json", default=None, help="write the summaries as JSON here")
    e.add_argument("--no-progress", action="store_true", help="no progress bar")
    a = p.parse_args(argv)
    try:
        if a.episodes < 1:
            raise ValueError(f"--episodes must be a positive integer, got {a.episodes}")
        if a.first_seed < 0:
            raise ValueError(f"--first-seed must be >= 0, got {a.first_seed}")
        import torch

        torch.set_num_threads(1)
        if ray_option_error(a.ray, a.ray_cpus, a.workers):
            raise ValueError(ray_option_error(a.ray, a.ray_cpus, a.workers))
        with contextlib.ExitStack() as stack:
            if a.ray is not None:
                stack.enter_context(ray_session(a.ray, a.ray_cpus))
            rows = embedding_study(a.robots, a.scenario, a.episodes, a.first_seed, a.workers,
                                   progress=not a.no_progress, compile=a.compile, ray=a.ray)
        print(format_table(rows))
        write_png(figure(rows), a.out)
        print(f"wrote {a.out}", file=sys.stderr)
        if a.json:
            write_json_atomic(a.json, {"rows": rows})
            print(f"wrote {a.json}", file=sys.stderr)
    except USER_ERRORS as exc:
        fail(p, exc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
