"""Learning curves from training logs: ``python -m crowdnav_mz.plot RUN_DIR… --out curves.png``.

Reads each run directory's CSV logs and draws one panel per curve, one coloured line per run
(legend: the directory name), as a PNG (Pillow; no plotting library needed):

* robot runs (``python -m crowdnav_mz.train``): validation success rate, validation navigation
  time (s) and validation average return against episodes (``validation.csv``), and the running
  training success rate over the last 100 episodes (``train.csv``);
* crowd runs (``python -m crowdnav_mz.train_humans``): validation goal rate, collision rate and
  time to goal against updates (``validation.csv``), and the training goal rate per update.

``--x wall`` puts wall-clock minutes on the x axis instead (the ``wall_s`` column). Runs of both
kinds cannot share a figure. Missing or empty logs raise ``ValueError`` naming the file.
"""

from __future__ import annotations

import csv
import math
import os
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from crowdnav_mz.runlog import CommandParser, USER_ERRORS, fail

ROBOT_PANELS = [("validation.csv", "success_rate", "validation success rate"),
                ("validation.csv", "navigation_time_s", "validation navigation time (s)"),
                ("validation.csv", "average_return", "validation average return"),
                ("train.csv", "success_rate_100", "training success rate (last 100)")]
CROWD_PANELS = [("validation.csv", "goal_rate", "validation goal rate"),
                ("validation.csv", "collision_rate", "validation collision rate"),
                ("validation.csv", "time_to_goal_s", "validation time to goal (s)"),
                ("train.csv", "goal_rate", "training goal rate")]
COLORS = [(31, 119, 180), (214, 39, 40), (44, 160, 44), (148, 103, 189), (255, 127, 14),
          (23, 190, 207), (140, 86, 75), (227, 119, 194)]
PANEL_W, PANEL_H = 520, 300
MARGIN_L, MARGIN_R, MARGIN_T, MARGIN_B = 64, 16, 28, 40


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


def _ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    if not math.isfinite(lo) or not math.isfinite(hi):
        return []
    if hi <= lo:
        hi = lo + 1.0
    raw = (hi - lo) / n
    mag = 10 ** math.floor(math.log10(raw))
    step = min((m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw), default=10 * mag)
    first = math.ceil(lo / step) * step
    return [first + k * step for k in range(int((hi - first) / step + 1e-9) + 1)]


def _label(v: float) -> str:
    return f"{v:.0f}" if abs(v) >= 100 or float(v).is_integer() else f"{v:.3g}"


def panel_box(index: int, columns: int = 2) -> tuple[int, int, int, int]:
    """Pixel box ``(left, top, right, bottom)`` of panel ``index``'s plotting area."""
    col, row = index % columns, index // columns
    x0, y0 = col * PANEL_W, row * PANEL_H
    return (x0 + MARGIN_L, y0 + MARGIN_T, x0 + PANEL_W - MARGIN_R, y0 + PANEL_H - MARGIN_B)


def draw(kind: str, runs: list[dict[str, Any]], x: str = "step") -> np.ndarray:
    """The figure as an RGB array ``(H, W, 3)``: two columns of panels, a legend below."""
    from PIL import Image, ImageDraw

    from crowdnav_mz.rendering import _font

    n_panels = len(runs[0]["panels"])
    rows = (n_panels + 1) // 2
    legend_h = 18 * len(runs) + 12
    img = Image.new("RGB", (2 * PANEL_W, rows * PANEL_H + legend_h), (255, 255, 255))
    d = ImageDraw.Draw(img)
    font = _font(12)
    xlabel = ("episode" if kind == "robot" else "update") if x == "step" else "wall-clock (min)"
    for k in range(n_panels):
        left, top, right, bottom = panel_box(k)
        title = runs[0]["panels"][k][0]
        xs_all = np.concatenate([r["panels"][k][1] for r in runs])
        ys_all = np.concatenate([r["panels"][k][2] for r in runs])
        ok = np.isfinite(xs_all) & np.isfinite(ys_all)
        d.text((left, top - 20), title, fill=(0, 0, 0), font=font)
        d.rectangle([left, top, right, bottom], outline=(0, 0, 0))
        d.text(((left + right) // 2 - 30, bottom + 22), xlabel, fill=(60, 60, 60), font=font)
        if not ok.any():
            d.text((left + 10, top + 10), "no finite values", fill=(120, 120, 120), font=font)
            continue
        x_lo, x_hi = float(xs_all[ok].min()), float(xs_all[ok].max())
        y_lo, y_hi = float(ys_all[ok].min()), float(ys_all[ok].max())
        if "rate" in title:
            y_lo, y_hi = min(y_lo, 0.0), max(y_hi, 1.0)
        if x_hi <= x_lo:
            x_hi = x_lo + 1.0
        if y_hi <= y_lo:
            y_lo, y_hi = y_lo - 0.5, y_hi + 0.5

        def px(xv, yv):
            return (left + (xv - x_lo) / (x_hi - x_lo) * (right - left),
                    bottom - (yv - y_lo) / (y_hi - y_lo) * (bottom - top))

        for t in _ticks(x_lo, x_hi):
            X, _ = px(t, y_lo)
            d.line([X, bottom, X, bottom + 4], fill=(0, 0, 0))
            d.text((X - 10, bottom + 6), _label(t), fill=(0, 0, 0), font=font)
        for t in _ticks(y_lo, y_hi):
            _, Y = px(x_lo, t)
            d.line([left - 4, Y, left, Y], fill=(0, 0, 0))
            d.line([left + 1, Y, right - 1, Y], fill=(232, 232, 232))
            d.text((left - 58, Y - 7), _label(t).rjust(7), fill=(0, 0, 0), font=font)
        for i, r in enumerate(runs):
            _, xs, ys = r["panels"][k]
            good = np.isfinite(xs) & np.isfinite(ys)
            pts = [px(a, b) for a, b in zip(xs[good], ys[good])]
            color = COLORS[i % len(COLORS)]
            if len(pts) > 1:
                d.line(pts, fill=color, width=2)
            for X, Y in pts if len(pts) <= 60 else []:
                d.ellipse([X - 2, Y - 2, X + 2, Y + 2], fill=color)
    y0 = rows * PANEL_H + 6
    for i, r in enumerate(runs):
        color = COLORS[i % len(COLORS)]
        d.line([MARGIN_L, y0 + 18 * i + 7, MARGIN_L + 24, y0 + 18 * i + 7], fill=color, width=3)
        d.text((MARGIN_L + 32, y0 + 18 * i), r["name"], fill=(0, 0, 0), font=font)
    return np.asarray(img)


def write_png(image: np.ndarray, path: str | os.PathLike) -> None:
    """Write atomically (:func:`crowdnav_mz.files.write_atomically`)."""
    from PIL import Image

    from crowdnav_mz.files import write_atomically

    write_atomically(path, lambda file: Image.fromarray(image).save(file, format="PNG"))


def main(argv: list[str] | None = None) -> int:
    p = CommandParser(prog="python -m crowdnav_mz.plot", description=__doc__.split("\n")[0])
    p.add_argument("runs", nargs="+", help="training run directories (--out of train or train_humans)")
    p.add_argument("--out", default="curves.png", help="PNG file to write (default curves.png)")
    p.add_argument("--x", default="step", choices=["step", "wall"],
                   help="x axis: episodes/updates (step) or wall-clock minutes (wall)")
    a = p.parse_args(argv)
    try:
        kind, runs = load_curves(a.runs, a.x)
        write_png(draw(kind, runs, a.x), a.out)
    except USER_ERRORS as exc:
        fail(p, exc)
    print(f"wrote {a.out} ({kind} runs: {', '.join(r['name'] for r in runs)})", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
