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

import math
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from crowdnav_mz.runlog import CommandParser, USER_ERRORS, fail

GEOMETRY_COLORS = {"hyperbolic": (31, 119, 180), "Euclidean": (214, 39, 40)}


def load_robot(ref: str):
    """A robot from a run directory, a checkpoint file or a shipped robot's name."""
    from crowdnav_mz import pretrained
    from crowdnav_mz.agents.d3qn import D3QNRobot

    p = Path(ref)
    if p.is_dir():
        if not (p / "best.pt").is_file():
            raise ValueError(f"{ref!r}: a run directory without best.pt")
        robot = D3QNRobot.from_checkpoint(p / "best.pt")
        robot.name = p.name
        return robot
    if p.is_file():
        robot = D3QNRobot.from_checkpoint(p)
        robot.name = p.stem if p.stem not in ("best", "last") else f"{p.parent.name}/{p.stem}"
        return robot
    if ref in pretrained.available():
        return pretrained.load(ref)
    raise ValueError(f"{ref!r} is neither a run directory, a checkpoint file nor a shipped robot"
                     f" ({', '.join(pretrained.available()) or 'none shipped'})")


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
                    compile: bool = False) -> list[dict[str, Any]]:
    from crowdnav_mz.evaluate import evaluate

    if compile and workers > 1:
        raise ValueError("compile and workers > 1 do not combine (a compiled robot stays in its process)")
    out = []
    for ref in refs:
        robot = load_robot(ref)
        if compile:
            robot.learner.compile()
        s = evaluate(robot, scenario, None, episodes, first_seed, progress=progress,
                     workers=workers)["summary"]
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


def bar_geometry(rows: list[dict[str, Any]]) -> tuple[list[int], list[str]]:
    """The embedding sizes (groups, ascending) and geometries (bars within a group) drawn."""
    sizes = sorted({r["embedding_dim"] for r in rows})
    geoms = [g for g in GEOMETRY_COLORS if any(r["geometry"] == g for r in rows)]
    return sizes, geoms


def draw(rows: list[dict[str, Any]]) -> np.ndarray:
    """Two panels (success %, navigation time) of grouped bars, legend below; RGB ``(H, W, 3)``."""
    from PIL import Image, ImageDraw

    from crowdnav_mz.plot import MARGIN_L, PANEL_H, PANEL_W, _label, _ticks, panel_box
    from crowdnav_mz.rendering import _font

    sizes, geoms = bar_geometry(rows)
    by: dict[tuple[int, str], dict[str, Any]] = {}
    for r in rows:
        key = (r["embedding_dim"], r["geometry"])
        if key in by:
            raise ValueError(f"{by[key]['name']!r} and {r['name']!r} are both {r['geometry']} with"
                             f" E = {r['embedding_dim']}: one bar each, give one of them")
        by[key] = r
    img = Image.new("RGB", (2 * PANEL_W, PANEL_H + 40), (255, 255, 255))
    d = ImageDraw.Draw(img)
    font = _font(12)
    navs = [r["summary"]["navigation_time_s"] for r in rows]
    nav_hi = max([v for v in navs if math.isfinite(v)], default=1.0)
    panels = [("test success rate (%)", lambda s: 100 * s["success_rate"], 108.0),
              ("navigation time (s)", lambda s: s["navigation_time_s"], nav_hi * 1.15)]
    for k, (title, value, y_hi) in enumerate(panels):
        left, top, right, bottom = panel_box(k)
        d.text((left, top - 20), title, fill=(0, 0, 0), font=font)
        d.rectangle([left, top, right, bottom], outline=(0, 0, 0))
        d.text(((left + right) // 2 - 40, bottom + 22), "embedding size E", fill=(60, 60, 60), font=font)

        def py(v):
            return bottom - v / y_hi * (bottom - top)

        for t in _ticks(0.0, y_hi):
            Y = py(t)
            d.line([left - 4, Y, left, Y], fill=(0, 0, 0))
            d.line([left + 1, Y, right - 1, Y], fill=(232, 232, 232))
            d.text((left - 58, Y - 7), _label(t).rjust(7), fill=(0, 0, 0), font=font)
        group_w = (right - left) / len(sizes)
        bar_w = group_w * 0.7 / len(geoms)
        for gi, e in enumerate(sizes):
            gx = left + gi * group_w + group_w * 0.15
            d.text((left + gi * group_w + group_w / 2 - 8, bottom + 6), str(e), fill=(0, 0, 0), font=font)
            for bi, g in enumerate(geoms):
                r = by.get((e, g))
                if r is None:
                    continue
                v = value(r["summary"])
                x0, x1 = gx + bi * bar_w, gx + (bi + 1) * bar_w - 2
                if not math.isfinite(v):
                    d.text((x0, bottom - 16), "n/a", fill=(120, 120, 120), font=font)
                    continue
                d.rectangle([x0, py(v), x1, bottom], fill=GEOMETRY_COLORS[g])
                if k == 0:
                    lo, hi = r["summary"]["success_ci95"]
                    xm = (x0 + x1) / 2
                    d.line([xm, py(100 * lo), xm, py(100 * hi)], fill=(0, 0, 0), width=2)
                d.text((x0, py(v) - 14), f"{v:.1f}", fill=(0, 0, 0), font=font)
    y0 = PANEL_H + 10
    for i, g in enumerate(geoms):
        x = MARGIN_L + 160 * i
        d.rectangle([x, y0 + 2, x + 20, y0 + 14], fill=GEOMETRY_COLORS[g])
        d.text((x + 28, y0), g, fill=(0, 0, 0), font=font)
    return np.asarray(img)


def main(argv: list[str] | None = None) -> int:
    from crowdnav_mz.evaluate import write_json_atomic
    from crowdnav_mz.plot import write_png

    p = CommandParser(prog="python -m crowdnav_mz.study", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("embedding", help="success and navigation time by embedding size and geometry")
    e.add_argument("robots", nargs="+", help="run directories, checkpoint files or shipped robot names")
    e.add_argument("--scenario", default="complex", help="test scenario (default complex)")
    e.add_argument("--episodes", type=int, default=1000, help="test episodes per robot")
    e.add_argument("--first-seed", type=int, default=0, help="first test seed")
    e.add_argument("--workers", type=int, default=1, help="evaluation processes")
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
        rows = embedding_study(a.robots, a.scenario, a.episodes, a.first_seed, a.workers,
                               progress=not a.no_progress, compile=a.compile)
        print(format_table(rows))
        write_png(draw(rows), a.out)
        print(f"wrote {a.out}", file=sys.stderr)
        if a.json:
            write_json_atomic(a.json, {"rows": rows})
            print(f"wrote {a.json}", file=sys.stderr)
    except USER_ERRORS as exc:
        fail(p, exc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
