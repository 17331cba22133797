"""Learning curves from training logs: ``python -m crowdnav_mz.plot RUN_DIR… --out curves.png``.

Reads each run directory's CSV logs and draws (matplotlib) one panel per curve, one coloured line
per run, the runs named by their directory in a legend below the panels:

* robot runs (``python -m crowdnav_mz.train``): validation success rate, validation navigation
  time (s) and validation average return against episodes (``validation.csv``), and the running
  training success rate over the last 100 episodes (``train.csv``);
* crowd runs (``python -m crowdnav_mz.train_humans``): validation goal rate, collision rate and
  time to goal against updates (``validation.csv``), and the training goal rate per update.

``--x wall`` puts wall-clock minutes on the x axis instead (the ``wall_s`` column). Runs of both
kinds cannot share a figure. Missing or empty logs raise ``ValueError`` naming the file.

The figures of this package (this one, :mod:`crowdnav_mz.study`'s bar chart,
:mod:`crowdnav_mz.analyze`'s scatter plot) are :class:`matplotlib.figure.Figure` objects drawn
without pyplot, so no global backend is chosen; :func:`crowdnav_mz.files.write_png` renders one (Agg) and writes
it atomically.
"""

from __future__ import annotations

import csv
import math
import os
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from crowdnav_mz.cli import USER_ERRORS, CommandParser, fail
from crowdnav_mz.files import write_png

ROBOT_PANELS = [("validation.csv", "success_rate", "validation success rate"),
                ("validation.csv", "navigation_time_s", "validation navigation time (s)"),
                ("validation.csv", "average_return", "validation average return"),
                ("train.csv", "success_rate_100", "training success rate (last 100)")]
CROWD_PANELS = [("validation.csv", "goal_rate", "validation goal rate"),
                ("validation.csv", "collision_rate", "validation collision rate"),
                ("validation.csv", "time_to_goal_s", "validation time to goal (s)"),
                ("train.csv", "goal_rate", "training goal rate")]
COLORS = ["tab:blue", "tab:red", "tab:green", "tab:purple", "tab:orange", "tab:cyan",
          "tab:brown", "tab:pink"]
"""The runs' line colours, in order (matplotlib's named colours)."""
DPI = 100
PANEL_SIZE_IN = (5.2, 3.0)
"""Width and height of one panel (inches; ``DPI`` pixels each)."""
LEGEND_ROW_IN = 0.25
MARKERS_UP_TO = 60
"""A curve of at most this many points marks each point."""


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise ValueError(f"{str(path)!r}: no such log (is this a training run directory?)")
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{str(path)!r} has no rows yet")

    def num(v: str) -> float:
        try:
            return float(v)
        except (TypeError, ValueError):
            return math.nan

    return {k: np.array([num(r.get(k)) for r in rows]) for k in rows[0]}


def run_kind(run: Path) -> str:
    """``"robot"`` or ``"crowd"``, from the run's validation log header."""
    header = _read_csv(run / "validation.csv")
    if "episode" in header:
        return "robot"
    if "update" in header:
        return "crowd"
    raise ValueError(f"{str(run / 'validation.csv')!r}: neither an 'episode' nor an 'update' column")


def load_curves(runs: Sequence[str | os.PathLike], x: str = "step") -> tuple[str, list[dict[str, Any]]]:
    """The curves of each run: ``(kind, [{"name", "panels": [(title, xs, ys), …]}, …])``."""
    if x not in ("step", "wall"):
        raise ValueError(f"x must be 'step' or 'wall', got {x!r}")
    if not runs:
        raise ValueError("give at least one run directory")
    paths = [Path(r) for r in runs]
    kinds = {run_kind(p) for p in paths}
    if len(kinds) > 1:
        raise ValueError("robot runs (train) and crowd runs (train_humans) cannot share a figure")
    kind = kinds.pop()
    panels = ROBOT_PANELS if kind == "robot" else CROWD_PANELS
    step_col = "episode" if kind == "robot" else "update"
    out = []
    for p in paths:
        logs = {name: _read_csv(p / name) for name in {f for f, _, _ in panels}}
        curves = []
        for fname, col, title in panels:
            data = logs[fname]
            if col not in data:
                raise ValueError(f"{str(p / fname)!r} has no {col!r} column")
            xs = data[step_col] if x == "step" else data["wall_s"] / 60.0
            curves.append((title, xs, data[col]))
        out.append({"name": p.name or str(p), "panels": curves})
    return kind, out


def figure(kind: str, runs: list[dict[str, Any]], x: str = "step"):
    """The learning curves of :func:`load_curves`' runs as a :class:`matplotlib.figure.Figure`.

    Two columns of panels, one per curve (its title above it), each run a line of its colour
    (:data:`COLORS`; the points marked when there are at most ``MARKERS_UP_TO``) through its
    finite values against episodes, updates or wall-clock minutes; rates on a 0–1 axis. The
    legend below the panels names every run. ``DPI`` pixels per inch,
    ``PANEL_SIZE_IN`` a panel."""
    from matplotlib.figure import Figure

    n_panels = len(runs[0]["panels"])
    rows = (n_panels + 1) // 2
    legend_cols = min(len(runs), 3)
    legend_rows = -(-len(runs) // legend_cols)
    width, height = PANEL_SIZE_IN
    fig = Figure(figsize=(2 * width, rows * height + legend_rows * LEGEND_ROW_IN + 0.2), dpi=DPI,
                 layout="constrained")
    axes = fig.subplots(rows, 2, squeeze=False).ravel()
    xlabel = ("episode" if kind == "robot" else "update") if x == "step" else "wall-clock (min)"
    lines = []
    for k, ax in enumerate(axes):
        if k >= n_panels:
            ax.set_axis_off()
            continue
        title = runs[0]["panels"][k][0]
        ax.set_title(title, loc="left", fontsize=10)
        ax.set_xlabel(xlabel)
        ax.grid(True, color="0.9")
        if "rate" in title:
            ax.set_ylim(-0.03, 1.03)
        drawn = False
        for i, r in enumerate(runs):
            _, xs, ys = r["panels"][k]
            good = np.isfinite(xs) & np.isfinite(ys)
            (line,) = ax.plot(xs[good], ys[good], color=COLORS[i % len(COLORS)], linewidth=1.3,
                              marker="o" if good.sum() <= MARKERS_UP_TO else None, markersize=3,
                              label=r["name"])
            drawn |= bool(good.any())
            if k == 0:
                lines.append(line)
        if not drawn:
            ax.text(0.5, 0.5, "no finite values", transform=ax.transAxes, ha="center",
                    va="center", color="0.45")
    fig.legend(handles=lines, loc="outside lower center", ncols=legend_cols, frameon=False)
    return fig


def draw(kind: str, runs: list[dict[str, Any]], x: str = "step") -> np.ndarray:
    """:func:`figure`, rendered by Agg: an RGB array ``(H, W, 3)``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(figure(kind, runs, x))
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def main(argv: list[str] | None = None) -> int:
    p = CommandParser(prog="python -m crowdnav_mz.plot", description=__doc__.split("\n")[0])
    p.add_argument("runs", nargs="+", help="training run directories (--out of train or train_humans)")
    p.add_argument("--out", default="curves.png", help="PNG file to write (default curves.png)")
    p.add_argument("--x", default="step", choices=["step", "wall"],
                   help="x axis: episodes/updates (step) or wall-clock minutes (wall)")
    a = p.parse_args(argv)
    try:
        kind, runs = load_curves(a.runs, a.x)
        write_png(figure(kind, runs, a.x), a.out)
    except USER_ERRORS as exc:
        fail(p, exc)
    print(f"wrote {a.out} ({kind} runs: {', '.join(r['name'] for r in runs)})", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
