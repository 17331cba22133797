"""Does the hyperbolic radius track how hard the situation is? Every reading of the question at once.

The paper (its section on the hyperbolic radius) plots "the hyperbolic radius of the current
state" against "the attention the system is paying to obstacles other than self" and reports a
correlation of about −0.55: more attention to the crowd, an embedding nearer the origin. It does
not say which embedding, which attention layer, over which states or after how much training.
This module measures every candidate:

* radius of (:data:`~crowdnav_mz.agents.networks.RADIUS_DEFINITIONS`) the head's output point
  (``head``), the state embedding (``state``), the HyperPlanner's clamped input point
  (``input``), its hidden point (``hidden``) and HyperCuriosity's feature point (``curiosity``,
  for checkpoints that keep the module: training runs' ``best.pt`` and kept checkpoints, not the
  shipped robots);
* against (:data:`~crowdnav_mz.agents.networks.ATTENTION_DEFINITIONS`) attention to others in
  the first or second layer, to the nearest human, the largest weight on one human — and the
  paper's other reading, the situation itself: the surface gap to the nearest human and the
  number of humans within 2 m (centre to centre);
* over all steps or only the steps with a human within 2 m (``near``);
* for any trained robots, and along training for runs trained with ``--keep-checkpoints``.

Each cell is Pearson's r and Spearman's ρ over every step of the test episodes, with 95 %
intervals from a bootstrap over whole episodes (:func:`crowdnav_mz.analyze.correlations`).

``python -m crowdnav_mz.analyze radius-study hyp2nav-e2-complex runs/x --along runs/x
--episodes 100 --markdown docs/radius_study.md --figure docs/figures/radius_along_training.png``
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

RADII = ("head", "state", "input", "hidden", "curiosity")
"""The radius readings, in the table's order (keys of ``RADIUS_DEFINITIONS``)."""

AGAINST = ("attention:others", "attention:others-layer2", "attention:nearest", "attention:max",
           "nearest_gap_m", "humans_near")
"""What each radius is correlated with, in the table's order."""

STATES: dict[str, Callable[[dict[str, np.ndarray]], np.ndarray]] = {
    "all": lambda d: np.ones(len(d["seed"]), bool),
    "near": lambda d: d["humans_near"] >= 1,
}
"""Which steps enter a correlation: every step, or the steps with a human within
:data:`~crowdnav_mz.agents.networks.NEAR_M` of the robot."""

DEFAULT_RADIUS = "state"
"""The radius ``analyze radius`` and the render's trace read unless told otherwise: the state
embedding's, the one under which the paper's correlation shows on the shipped robots
(``docs/radius_study.md``)."""

DEFAULT_AGAINST = "attention:others"
"""What ``analyze radius`` correlates it with unless told otherwise."""

PAPER_R = -0.55
"""The paper's correlation of the radius with the attention to others."""


def samples(robot, scenario: Any = "complex", humans: Any = None, episodes: int = 100,
            first_seed: int = 0, split: str = "test") -> dict[str, np.ndarray]:
    """Play ``episodes`` episodes (seeds ``first_seed …``) and read, at every step before the
    robot acts, :func:`~crowdnav_mz.agents.networks.embedding_readings` of its observation;
    also ``seed``, ``time_s`` and ``step`` (each ``(steps,)``) and the observations ``obs``
    ``(steps, D)``."""
    from crowdnav_mz.agents.networks import embedding_readings
    from crowdnav_mz.wrappers import RobotEnv

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if first_seed < 0:
        raise ValueError(f"first_seed must be >= 0, got {first_seed}")
    q = robot.learner.q
    curiosity = robot.learner.curiosity if robot.learner.curiosity_loaded else None
    env = RobotEnv(scenario, humans=humans, split=split, robot__kinematics="unicycle")
    robot.bind(env.env)
    parts: list[dict[str, np.ndarray]] = []
    try:
        for k in range(episodes):
            seed = first_seed + k
            obs, _ = env.reset(seed=seed)
            robot.reset(seed)
            seen, times = [obs], [0.0]
            while True:
                obs, _, term, trunc, info = env.step(robot.act(obs))
                if term or trunc:
                    break
                seen.append(obs)
                times.append(info["time_s"])
            read = embedding_readings(q, np.stack(seen), curiosity)
            read.update(seed=np.full(len(seen), seed, np.float64), time_s=np.asarray(times),
                        step=np.arange(len(seen), dtype=np.float64), obs=np.stack(seen))
            parts.append(read)
    finally:
        env.close()
    return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}


def untrained_control(robot, data: dict[str, np.ndarray], seed: int = 0) -> dict[str, np.ndarray]:
    """The readings of a freshly initialised network of ``robot``'s model (torch seed ``seed``)
    on the same states (``data`` from :func:`samples`): what the architecture alone gives,
    before any training. Its attention readings are its own."""
    import torch

    from crowdnav_mz.agents.d3qn import D3QNLearner
    from crowdnav_mz.agents.networks import embedding_readings

    torch.manual_seed(seed)
    fresh = D3QNLearner(robot.learner.model_config)
    read = embedding_readings(fresh.q, data["obs"], fresh.curiosity)
    return {**{k: v for k, v in data.items() if k not in read}, **read}


def cell(data: dict[str, np.ndarray], radius: str, against: str, states: str = "all",
         n_boot: int = 1000, seed: int = 0) -> dict[str, Any] | None:
    """The correlations of ``radius:<radius>`` with ``against`` over the ``states`` steps of
    ``data`` (:func:`samples`), or None where the robot has no such reading (no curiosity
    module, no humans) or fewer than 3 steps qualify."""
    from crowdnav_mz.stats import correlations

    if states not in STATES:
        raise ValueError(f"states must be one of {', '.join(STATES)}, got {states!r}")
    y, x = data[f"radius:{radius}"], data[against]
    keep = STATES[states](data) & np.isfinite(x) & np.isfinite(y)
    if keep.sum() < 3:
        return None
    out = correlations(x[keep], y[keep], data["seed"][keep], n_boot=n_boot, seed=seed)
    out.update(radius=radius, against=against, states=states,
               episodes=int(len(np.unique(data["seed"][keep]))))
    return out


def table(data: dict[str, np.ndarray], radii: Sequence[str] = RADII,
          against: Sequence[str] = AGAINST, states: Sequence[str] = tuple(STATES),
          n_boot: int = 1000, seed: int = 0) -> list[dict[str, Any]]:
    """Every :func:`cell` of the grid that the robot has, in the grid's order (radius, against,
    states); the cells of one ``states`` share one bootstrap
    (:func:`crowdnav_mz.stats.correlation_grid`). A reading the robot lacks at every step (no
    curiosity module, no humans) is left out; steps where another reading is missing are left
    out of that ``states``' cells."""
    from crowdnav_mz.stats import correlation_grid

    cells: dict[tuple[str, str, str], dict[str, Any]] = {}
    for st in states:
        if st not in STATES:
            raise ValueError(f"states must be one of {', '.join(STATES)}, got {st!r}")
        keep = STATES[st](data)
        ys = [r for r in radii if np.isfinite(data[f"radius:{r}"][keep]).any()]
        xs = [a for a in against if np.isfinite(data[a][keep]).any()]
        for k in (*(f"radius:{r}" for r in ys), *xs):
            keep = keep & np.isfinite(data[k])
        if keep.sum() < 3 or not ys or not xs:
            continue
        grid = correlation_grid({a: data[a][keep] for a in xs},
                                {r: data[f"radius:{r}"][keep] for r in ys},
                                data["seed"][keep], n_boot=n_boot, seed=seed)
        episodes = int(len(np.unique(data["seed"][keep])))
        for (a, r), c in grid.items():
            cells[(r, a, st)] = {**c, "radius": r, "against": a, "states": st, "episodes": episodes}
    return [cells[(r, a, st)] for r in radii for a in against for st in states
            if (r, a, st) in cells]


def kept_checkpoints(run_dir: str | Path) -> list[tuple[int, Path]]:
    """The kept checkpoints of a run (``--keep-checkpoints``) by episode, in order."""
    folder = Path(run_dir) / "checkpoints"
    found = sorted((int(m.group(1)), p) for p in folder.glob("episode-*.pt")
                   if (m := re.fullmatch(r"episode-(\d+)\.pt", p.name)))
    if not found:
        raise ValueError(f"{str(run_dir)!r} has no kept checkpoints (checkpoints/episode-NNNNN.pt):"
                         " train it with --keep-checkpoints")
    return found


def along_training(run_dir: str | Path, pairs: Iterable[tuple[str, str, str]], *,
                   scenario: Any = "complex", episodes: int = 50, n_boot: int = 1000,
                   every: int = 1, progress: Callable[[str], None] | None = None,
                   device: Any = "cpu") -> list[dict[str, Any]]:
    """The correlations ``pairs`` (radius, against, states) of every ``every``-th kept
    checkpoint of ``run_dir`` (and its last), each robot played on the same ``episodes`` test
    episodes; rows carry ``episode``."""
    from crowdnav_mz.agents.checkpoint import load_robot

    pairs = set(pairs)
    found = kept_checkpoints(run_dir)
    chosen = found[::every] + ([found[-1]] if (len(found) - 1) % every else [])
    rows = []
    for episode, path in chosen:
        if progress:
            progress(f"{path}")
        data = samples(load_robot(path, threads=1, device=device), scenario, episodes=episodes)
        cells = table(data, radii=sorted({r for r, _, _ in pairs}),
                      against=sorted({a for _, a, _ in pairs}),
                      states=sorted({st for _, _, st in pairs}), n_boot=n_boot)
        rows += [{**c, "episode": episode, "run": str(run_dir)} for c in cells
                 if (c["radius"], c["against"], c["states"]) in pairs]
    return rows


def _ci(lo_hi: Sequence[float]) -> str:
    lo, hi = lo_hi
    return "–" if not (math.isfinite(lo) and math.isfinite(hi)) else f"[{lo:+.2f}, {hi:+.2f}]"


def markdown(robot_rows: dict[str, list[dict[str, Any]]]) -> str:
    """One Markdown table per robot: radius × what it is correlated with × states → Pearson and
    Spearman with their episode-bootstrap intervals."""
    lines = []
    for name, rows in robot_rows.items():
        steps = max((r["n"] for r in rows if r["states"] == "all"), default=0)
        lines += [f"### {name}", "", f"{steps} steps of {rows[0]['episodes'] if rows else 0}"
                  " test episodes.", "",
                  "| radius of | against | states | steps | Pearson r [95 % CI] | Spearman ρ [95 % CI] |",
                  "|---|---|---|---|---|---|"]
        for r in rows:
            lines.append(f"| {r['radius']} | {r['against']} | {r['states']} | {r['n']} |"
                         f" {r['pearson']:+.2f} {_ci(r['pearson_bootstrap_ci95'])} |"
                         f" {r['spearman']:+.2f} {_ci(r['spearman_bootstrap_ci95'])} |")
        lines.append("")
    return "\n".join(lines)


def along_markdown(rows: list[dict[str, Any]]) -> str:
    """The correlations along training as one Markdown table: run, episode, the correlation and
    Pearson and Spearman with their episode-bootstrap intervals."""
    lines = ["| run | episode | radius of | against | states | steps | Pearson r [95 % CI] |"
             " Spearman ρ [95 % CI] |", "|---|---|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: (r["run"], r["radius"], r["against"], r["states"],
                                         r["episode"])):
        lines.append(f"| {Path(r['run']).name} | {r['episode']} | {r['radius']} | {r['against']} |"
                     f" {r['states']} | {r['n']} | {r['pearson']:+.2f}"
                     f" {_ci(r['pearson_bootstrap_ci95'])} | {r['spearman']:+.2f}"
                     f" {_ci(r['spearman_bootstrap_ci95'])} |")
    return "\n".join(lines) + "\n"


def along_figure(rows: list[dict[str, Any]], title: str = ""):
    """A :class:`matplotlib.figure.Figure` of each (run, radius, against, states) correlation
    (Pearson) along training, its episode-bootstrap interval shaded, the paper's −0.55 dashed."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.0, 4.8), dpi=100, layout="constrained")
    ax = fig.subplots()
    keys = sorted({(r["run"], r["radius"], r["against"], r["states"]) for r in rows},
                  key=lambda k: (k[0], k[1], k[2], k[3]))
    runs = sorted({k[0] for k in keys})
    for key in keys:
        sel = sorted((r for r in rows if (r["run"], r["radius"], r["against"], r["states"]) == key),
                     key=lambda r: r["episode"])
        ep = [r["episode"] for r in sel]
        label = f"{key[1]} vs {key[2]} ({key[3]})" + (f", {Path(key[0]).name}" if len(runs) > 1 else "")
        (line,) = ax.plot(ep, [r["pearson"] for r in sel], marker="o", ms=3, label=label)
        ax.fill_between(ep, [r["pearson_bootstrap_ci95"][0] for r in sel],
                        [r["pearson_bootstrap_ci95"][1] for r in sel], color=line.get_color(),
                        alpha=0.15, linewidth=0)
    ax.axhline(PAPER_R, color="0.3", ls="--", lw=1, label="paper: -0.55")
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.set_xlabel("training episode")
    ax.set_ylabel("Pearson r of the radius")
    ax.set_ylim(-1, 1)
    ax.set_title(title or "the radius's correlation along training", fontsize=10)
    ax.legend(fontsize=7, loc="best")
    ax.grid(True, color="0.9")
    return fig
