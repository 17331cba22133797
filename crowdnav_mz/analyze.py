"""Analyses of trained robots and training runs.

``python -m crowdnav_mz.analyze radius --checkpoint PATH --episodes N`` — does the hyperbolic
radius track how hard the situation is?

For every step of ``N`` test episodes of a trained robot, the radius of one of its embeddings
(``--radius``, default ``state``: the 32-d state embedding ``s`` as a point of the Poincaré ball,
``d(0, exp0(s)) = 2|s|``; ``head`` is the HyperPlanner's E-d output point, ``input`` the clamped
point the head computes, ``hidden`` its hidden point, ``curiosity`` HyperCuriosity's feature
point; :data:`crowdnav_mz.agents.networks.RADIUS_DEFINITIONS`) against one reading of the
situation (``--against``, default the attention the robot pays to others: ``1 −`` the weight of
its own node in its row of the first graph-attention layer; also the second layer, the nearest
human, the largest weight on one human, the gap to the nearest human, the humans within 2 m),
over every step or only those with a human within 2 m (``--states near``). The paper reports a
correlation of about −0.55 (more attention to the crowd, closer to the origin: less certain);
``docs/radius_study.md`` measures every reading on the shipped robots and along training
(``python -m crowdnav_mz.analyze radius-study``, :mod:`crowdnav_mz.radius_study`).

Printed (and written with ``--json``): Pearson's r with a 95 % Fisher-z interval (both as
``scipy.stats.pearsonr`` computes them), Spearman's ρ (``scipy.stats.spearmanr``: Pearson on
average ranks) with a Fisher-z interval using the Bonett–Wright standard error
``√((1 + ρ²/2)/(n − 3))``, and for both a 95 % bootstrap interval that resamples whole episodes
(``scipy.stats.bootstrap``; steps of one episode are not independent, so the Fisher intervals
are optimistic; :mod:`crowdnav_mz.stats`). ``--out`` writes a scatter plot (PNG) with the states
of smallest, median and largest radius marked and labelled (episode seed, time).
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any, Sequence

import numpy as np

from crowdnav_mz.agents.device import DEVICE_HELP, resolve_device
from crowdnav_mz.cli import USER_ERRORS, CommandParser, fail
from crowdnav_mz.radius_study import DEFAULT_AGAINST, DEFAULT_RADIUS
from crowdnav_mz.stats import correlations, fisher_interval, pearson, rankdata, spearman

__all__ = ["correlations", "fisher_interval", "intrinsic_by_goal_distance", "main", "pearson",
           "rankdata", "scatter_figure", "spearman"]


def scatter_figure(x: np.ndarray, y: np.ndarray, labels: Sequence[tuple[int, str]], title: str,
                   xlabel: str = "attention to others", ylabel: str = "hyperbolic radius"):
    """A :class:`matplotlib.figure.Figure` of ``y`` (the embedding's radius) against ``x`` (by
    default the attention to others), one dot per step, the points ``labels`` names
    ``(index, text)`` ringed and labelled; ``title`` is the second line of the figure's title.
    640 × 480 pixels."""
    from matplotlib.figure import Figure

    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    fig = Figure(figsize=(6.4, 4.8), dpi=100, layout="constrained")
    ax = fig.subplots()
    ax.scatter(x, y, s=5, color="tab:blue", alpha=0.5, linewidths=0)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(f"{ylabel} against {xlabel}\n{title}", fontsize=10)
    ax.grid(True, color="0.9")
    ax.set_axisbelow(True)
    x_mid, y_mid = np.mean(ax.get_xlim()), np.mean(ax.get_ylim())
    for i, text in labels:
        ax.scatter(x[i], y[i], s=80, facecolors="none", edgecolors="tab:red", linewidths=1.5)
        right, top = x[i] > x_mid, y[i] > y_mid       # the label goes toward the middle
        ax.annotate(text, (x[i], y[i]), xytext=(-8 if right else 8, -8 if top else 8),
                    textcoords="offset points", ha="right" if right else "left",
                    va="top" if top else "bottom", color="tab:red", fontsize=8,
                    bbox={"boxstyle": "round,pad=0.2", "facecolor": "white", "edgecolor": "none",
                          "alpha": 0.8})
    return fig


GOAL_BANDS_M = (0.6, 1.5, 4.0)


def intrinsic_by_goal_distance(resume_path: str, batches: int = 20, seed: int = 0,
                               edges: Sequence[float] = GOAL_BANDS_M) -> dict[str, Any]:
    """Where a training run's intrinsic reward goes: ``batches`` batches drawn from the replay
    buffer of its ``resume.pt``, their raw intrinsic rewards (real and simulated transitions) as
    the run's learner computes them at that checkpoint, grouped by the robot's distance to its
    goal at the start of the transition (bands split at ``edges`` metres), and what each band's
    mean adds to the TD targets once the run's scale (cap, fade) and centring are applied."""
    from crowdnav_mz.agents.checkpoint import RESUME_FORMAT, as_arrays, load_data
    from crowdnav_mz.agents.d3qn import D3QNLearner, ReplayBuffer, TrainConfig
    from crowdnav_mz.agents.networks import ModelConfig
    from crowdnav_mz.scenario import load_scenario
    from crowdnav_mz.spaces import R_GOAL_DIST

    if batches < 1:
        raise ValueError(f"batches must be >= 1, got {batches}")
    st = load_data(resume_path, RESUME_FORMAT)
    rc = st["run_config"]
    train_cfg = {"centre_intrinsic": False, **rc["train"]}     # runs from before centring: raw
    tc = TrainConfig(**train_cfg)
    scenario = load_scenario(rc["options"]["scenario"])
    learner = D3QNLearner(ModelConfig(**rc["model"]), tc, time_step_s=scenario.time_step_s,
                          v_pref=scenario.robot.v_pref_mps, reward_weights=scenario.reward)
    learner.load_training_state(st["learner"])
    learner.intrinsic_weight = tc.intrinsic_weight(int(st["episode"]))
    buffer = ReplayBuffer.from_state_dict(as_arrays(st["buffer"]))
    rng = np.random.default_rng(seed)
    k = tc.simulated_width
    real, sim, dist = [], [], []
    for _ in range(batches):
        batch = buffer.sample(rng, min(tc.batch_size, buffer.size))
        r, s_ = learner.intrinsic_rewards(batch)
        real.append(r.numpy()), sim.append(s_.numpy()), dist.append(batch["obs"][:, R_GOAL_DIST].numpy())
    real_a, sim_a, d = np.concatenate(real), np.concatenate(sim), np.concatenate(dist)
    scale = learner.intrinsic_scale()
    all_mean = float(np.concatenate([real_a, sim_a]).mean())
    shift = scale * all_mean if tc.centre_intrinsic else 0.0
    bounds = [0.0, *map(float, edges), math.inf]
    bands = []
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        m = (d >= lo) & (d < hi)
        ms = np.repeat(m, k) if k else np.zeros(0, bool)
        rm = float(real_a[m].mean()) if m.any() else None
        sm = float(sim_a[ms].mean()) if ms.any() else None
        bands.append({"from_m": lo, "to_m": hi if math.isfinite(hi) else None,
                      "real_n": int(m.sum()), "simulated_n": int(ms.sum()),
                      "real_mean": rm, "simulated_mean": sm,
                      "real_in_targets": None if rm is None else scale * rm - shift,
                      "simulated_in_targets": None if sm is None else scale * sm - shift})
    return {"resume": str(resume_path), "episode": int(st["episode"]), "batches": batches,
            "centre_intrinsic": tc.centre_intrinsic, "scale": scale,
            "real_mean": float(real_a.mean()), "simulated_mean": float(sim_a.mean()) if k else None,
            "all_mean": all_mean, "bands": bands}


AGAINST_LABELS = {"attention:others": "attention to others",
                  "attention:others-layer2": "attention to others, layer 2",
                  "attention:nearest": "attention to the nearest human",
                  "attention:max": "largest attention to one human",
                  "nearest_gap_m": "gap to the nearest human (m)",
                  "humans_near": "humans within 2 m"}
ALONG_PAIRS = (("head", "attention:others", "all"), ("state", "attention:others", "all"),
               ("state", "nearest_gap_m", "all"), ("state", "humans_near", "all"),
               ("curiosity", "attention:others", "all"))
"""The correlations ``radius-study --along`` follows through training."""


def main(argv: list[str] | None = None) -> int:
    p = CommandParser(prog="python -m crowdnav_mz.analyze", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    from crowdnav_mz.radius_study import AGAINST, RADII, STATES

    r = sub.add_parser("radius", help="hyperbolic radius against attention to others")
    r.add_argument("--checkpoint", required=True, help="a trained robot (best.pt / last.pt)")
    r.add_argument("--scenario", default="complex")
    r.add_argument("--humans", default=None, help="crowd model (default: the scenario's)")
    r.add_argument("--episodes", type=int, default=100)
    r.add_argument("--first-seed", type=int, default=0)
    r.add_argument("--radius", default=DEFAULT_RADIUS, choices=RADII,
                   help=f"whose radius (default {DEFAULT_RADIUS}; see crowdnav_mz.radius_study)")
    r.add_argument("--against", default=DEFAULT_AGAINST, choices=AGAINST,
                   help=f"what it is correlated with (default {DEFAULT_AGAINST})")
    r.add_argument("--states", default="all", choices=list(STATES),
                   help="all steps, or only those with a human within 2 m (near)")
    r.add_argument("--device", default="auto", help=DEVICE_HELP)
    r.add_argument("--out", default=None, help="scatter plot PNG")
    r.add_argument("--json", default=None, help="write the correlations (and samples) as JSON")
    st = sub.add_parser("radius-study", help="every radius against every attention reading, for"
                        " trained robots and along training runs")
    st.add_argument("robots", nargs="*", help="shipped robots' names, checkpoint files or run"
                    " directories (their best.pt)")
    st.add_argument("--along", action="append", default=[], metavar="RUN",
                    help="a run trained with --keep-checkpoints: the correlations of its kept"
                         " checkpoints along training (repeat for more runs)")
    st.add_argument("--scenario", default="complex")
    st.add_argument("--episodes", type=int, default=100, help="test episodes per robot")
    st.add_argument("--along-episodes", type=int, default=50,
                    help="test episodes per kept checkpoint")
    st.add_argument("--along-every", type=int, default=1, help="every N-th kept checkpoint")
    st.add_argument("--n-boot", type=int, default=1000, help="bootstrap resamples per cell")
    st.add_argument("--device", default="auto", help=DEVICE_HELP)
    st.add_argument("--controls", action="store_true",
                    help="also each robot's model freshly initialised, read on the same states:"
                         " what the architecture gives before training")
    st.add_argument("--markdown", default=None, help="write the tables as Markdown")
    st.add_argument("--json", default=None, help="write every cell as JSON")
    st.add_argument("--figure", default=None, help="PNG of the correlations along training")
    b = sub.add_parser("bonus", help="a training run's intrinsic reward by distance to the goal")
    b.add_argument("--resume", required=True, help="the run's resume.pt")
    b.add_argument("--batches", type=int, default=20, help="batches drawn from its replay")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--json", default=None, help="write the table as JSON")
    a = p.parse_args(argv)
    try:
        if a.command == "bonus":
            return _bonus_main(a)
        if a.command == "radius-study":
            return _study_main(a)
        return _radius_main(a)
    except USER_ERRORS as exc:
        fail(p, exc)


def _radius_main(a: argparse.Namespace) -> int:
    from crowdnav_mz.agents.checkpoint import load_robot
    from crowdnav_mz.files import write_json_atomic, write_png
    from crowdnav_mz.radius_study import STATES, cell, samples

    if a.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {a.episodes}")
    if a.first_seed < 0:
        raise ValueError(f"--first-seed must be >= 0, got {a.first_seed}")
    robot = load_robot(a.checkpoint, threads=1, device=resolve_device(a.device))
    if a.radius == "curiosity" and not (robot.learner.curiosity is not None
                                        and robot.learner.curiosity_loaded):
        raise ValueError(f"--radius curiosity: {a.checkpoint!r} has no curiosity module (shipped"
                         " robots leave it out; a training run's best.pt keeps it)")
    data = samples(robot, a.scenario, a.humans, a.episodes, a.first_seed)
    stats = cell(data, a.radius, a.against, a.states)
    if stats is None:
        raise ValueError(f"--against {a.against} --states {a.states}: fewer than 3 steps of"
                         f" {a.episodes} episodes have it")
    stats.update(checkpoint=a.checkpoint, scenario=a.scenario, episodes=a.episodes)
    print(f"radius of {a.radius} against {a.against} ({a.states} steps):"
          f" {stats['n']} steps of {a.episodes} episodes: Pearson r = {stats['pearson']:.3f}"
          f" [{stats['pearson_ci95'][0]:.3f}, {stats['pearson_ci95'][1]:.3f}]"
          f" (episode bootstrap [{stats['pearson_bootstrap_ci95'][0]:.3f},"
          f" {stats['pearson_bootstrap_ci95'][1]:.3f}]), Spearman rho = {stats['spearman']:.3f}"
          f" [{stats['spearman_ci95'][0]:.3f}, {stats['spearman_ci95'][1]:.3f}]"
          f" (bootstrap [{stats['spearman_bootstrap_ci95'][0]:.3f},"
          f" {stats['spearman_bootstrap_ci95'][1]:.3f}]); paper: about -0.55")
    keep = STATES[a.states](data) & np.isfinite(data[a.against])
    y, x = data[f"radius:{a.radius}"][keep], data[a.against][keep]
    if a.out:
        order = np.argsort(y)
        picks = [int(order[0]), int(order[len(order) // 2]), int(order[-1])]
        seeds, times = data["seed"][keep], data["time_s"][keep]
        labels = [(i, f"seed {int(seeds[i])}, t={times[i]:.2f} s") for i in picks]
        title = f"r = {stats['pearson']:.2f}, rho = {stats['spearman']:.2f} ({stats['n']} steps)"
        xlabel = AGAINST_LABELS[a.against]
        ylabel = "hyperbolic radius" if a.radius == DEFAULT_RADIUS else f"radius of {a.radius}"
        write_png(scatter_figure(x, y, labels, title, xlabel, ylabel), a.out)
        print(f"wrote {a.out}", file=sys.stderr)
    if a.json:
        write_json_atomic(a.json, {**stats, "samples": {"radius": y.tolist(), "against": x.tolist(),
                                                        **{k: v.tolist() for k, v in data.items()
                                                           if k != "obs"}}})
    return 0


def _study_main(a: argparse.Namespace) -> int:
    from crowdnav_mz import radius_study as rs
    from crowdnav_mz.files import write_atomically, write_json_atomic, write_png
    from crowdnav_mz.agents.checkpoint import load_robot_ref as load_robot

    if not a.robots and not a.along:
        raise ValueError("radius-study: name at least one robot or one --along run")
    for flag, v in (("--episodes", a.episodes), ("--along-episodes", a.along_episodes),
                    ("--along-every", a.along_every), ("--n-boot", a.n_boot)):
        if v < 1:
            raise ValueError(f"{flag} must be >= 1, got {v}")
    device = resolve_device(a.device)
    robots = {}
    for ref in a.robots:
        robot = load_robot(ref, device=device)
        print(f"{robot.name}: {a.episodes} episodes of {a.scenario}", file=sys.stderr)
        data = rs.samples(robot, a.scenario, episodes=a.episodes)
        robots[robot.name] = rs.table(data, n_boot=a.n_boot)
        if a.controls:
            robots[f"{robot.name}, untrained"] = rs.table(rs.untrained_control(robot, data),
                                                          n_boot=a.n_boot)
    along = []
    for run in a.along:
        along += rs.along_training(run, ALONG_PAIRS, scenario=a.scenario, episodes=a.along_episodes,
                                   n_boot=a.n_boot, every=a.along_every, device=device,
                                   progress=lambda m: print(m, file=sys.stderr))
    text = rs.markdown(robots)
    if along:
        text += "\n" + rs.along_markdown(along)
    print(text)
    if a.markdown:
        write_atomically(a.markdown, lambda file: file.write(text.encode("utf-8")))
    if a.json:
        write_json_atomic(a.json, {"scenario": a.scenario, "robots": robots, "along": along})
    if a.figure:
        if not along:
            raise ValueError("--figure draws the correlations along training: give --along RUN")
        write_png(rs.along_figure(along), a.figure)
        print(f"wrote {a.figure}", file=sys.stderr)
    return 0


def _bonus_main(a: argparse.Namespace) -> int:
    import torch

    torch.set_num_threads(1)
    t = intrinsic_by_goal_distance(a.resume, a.batches, a.seed)

    def f(v, width, sign=""):
        return f"{'—':>{width}}" if v is None else f"{v:>{sign}{width}.4f}"

    print(f"episode {t['episode']}: raw intrinsic reward per step, real {t['real_mean']:.4f},"
          f" simulated {f(t['simulated_mean'], 0).strip()}, batch mean {t['all_mean']:.4f};"
          f" scale {t['scale']:.3f}, {'centred' if t['centre_intrinsic'] else 'raw'} in the targets")
    print(f"{'goal distance (m)':>18} {'real n':>7} {'real':>7} {'sim':>7} {'real in targets':>16}"
          f" {'sim in targets':>15}")
    for r in t["bands"]:
        hi = "inf" if r["to_m"] is None else f"{r['to_m']:.1f}"
        print(f"{r['from_m']:>8.1f} – {hi:<7} {r['real_n']:>7d} {f(r['real_mean'], 7)}"
              f" {f(r['simulated_mean'], 7)} {f(r['real_in_targets'], 16, '+')} {f(r['simulated_in_targets'], 15, '+')}")
    if a.json:
        from crowdnav_mz.files import write_json_atomic

        write_json_atomic(a.json, t)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
