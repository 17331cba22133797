"""Analyses of trained robots and training runs.

``python -m crowdnav_mz.analyze radius --checkpoint PATH --episodes N`` — does the hyperbolic
radius track how hard the situation is?

For every step of ``N`` test episodes of a trained robot, the radius of its hyperbolic
embedding — the geodesic distance ``d(0, z) = 2/√c · artanh(√c |z|)`` of the HyperPlanner head's
point ``z`` from the origin of the Poincaré ball (for a Euclidean head: ``|z|``) — and the
attention it pays to others: ``1 −`` the weight of its own node in the robot's row of the first
graph-attention layer. The paper reports a correlation of about −0.55 between the two (more
attention to the crowd, closer to the origin: less certain).

Printed (and written with ``--json``): Pearson's r with a 95 % Fisher-z interval (both as
``scipy.stats.pearsonr`` computes them), Spearman's ρ (``scipy.stats.spearmanr``: Pearson on
average ranks) with a Fisher-z interval using the Bonett–Wright standard error
``√((1 + ρ²/2)/(n − 3))``, and for both a 95 % bootstrap interval that resamples whole episodes
(``scipy.stats.bootstrap``; steps of one episode are not independent, so the Fisher intervals
are optimistic). ``--out``
writes a scatter plot (PNG) with the states of smallest, median and largest radius marked and
labelled (episode seed, time).
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any, Sequence

import numpy as np

from crowdnav_mz.cli import USER_ERRORS, CommandParser, fail


def rankdata(x: np.ndarray) -> np.ndarray:
    """Ranks ``1 … n`` with ties given their average rank (``scipy.stats.rankdata``)."""
    from scipy.stats import rankdata as ranks

    return ranks(np.asarray(x, dtype=np.float64), method="average")


def _check_pair(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    if len(x) != len(y) or len(x) < 3:
        raise ValueError(f"need two samples of the same length >= 3, got {len(x)} and {len(y)}")
    return x, y


def pearson(x: np.ndarray, y: np.ndarray) -> float:
    """Pearson's r (``scipy.stats.pearsonr``); NaN when a sample is constant."""
    return _correlation("pearsonr", *_check_pair(x, y))


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's ρ, Pearson's r of the average ranks (``scipy.stats.spearmanr``)."""
    return _correlation("spearmanr", *_check_pair(x, y))


def _correlation(name: str, x: np.ndarray, y: np.ndarray) -> float:
    import warnings

    from scipy import stats

    if np.ptp(x) == 0 or np.ptp(y) == 0:
        return math.nan
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", stats.ConstantInputWarning)
        return float(getattr(stats, name)(x, y).statistic)


def fisher_interval(r: float, n: int, se: float | None = None) -> tuple[float, float]:
    """95 % interval of a correlation through Fisher's z (standard error ``1/√(n − 3)`` unless
    given; with it, the interval ``scipy.stats.pearsonr`` gives for Pearson's r)."""
    if n <= 3 or not math.isfinite(r):
        return (math.nan, math.nan)
    from scipy.stats import norm

    r = min(max(r, -0.9999999), 0.9999999)
    z = math.atanh(r)
    se = 1.0 / math.sqrt(n - 3) if se is None else se
    q = float(norm.ppf(0.975))
    return (math.tanh(z - q * se), math.tanh(z + q * se))


def correlations(x: np.ndarray, y: np.ndarray, groups: np.ndarray | None = None,
                 n_boot: int = 1000, seed: int = 0) -> dict[str, Any]:
    """Pearson and Spearman with Fisher-z and (with ``groups``) group-bootstrap intervals: the
    95 % percentile interval (``scipy.stats.bootstrap``) of the correlations of ``n_boot``
    resamples of the groups, each resample's steps pooled. It is NaN for a single group, or when
    ``x`` or ``y`` is constant in a resample (it has no correlation)."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    n = len(x)
    r, rho = pearson(x, y), spearman(x, y)
    out: dict[str, Any] = {
        "n": n, "pearson": r, "pearson_ci95": list(fisher_interval(r, n)),
        "spearman": rho,
        "spearman_ci95": list(fisher_interval(rho, n, math.sqrt((1 + rho * rho / 2) / (n - 3))
                                              if n > 3 and math.isfinite(rho) else None)),
    }
    if groups is not None:
        import warnings

        from scipy.stats import DegenerateDataWarning, bootstrap

        ids, group_of = np.unique(np.asarray(groups), return_inverse=True)
        members = [np.flatnonzero(group_of == k) for k in range(len(ids))]

        def pooled(drawn: np.ndarray) -> np.ndarray:    # the steps of the drawn groups, pooled
            idx = np.concatenate([members[k] for k in drawn])
            return np.array([pearson(x[idx], y[idx]), spearman(x[idx], y[idx])])

        low = high = (math.nan, math.nan)                # one group: nothing to resample
        if len(ids) > 1:
            # Resamples of the groups (with replacement, as many as there are), percentile
            # interval; a NaN interval is in the result (scipy's warning of it speaks of BCa).
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DegenerateDataWarning)
                ci = bootstrap((np.arange(len(ids)),), pooled, n_resamples=n_boot,
                               vectorized=False, method="percentile",
                               rng=np.random.default_rng(seed)).confidence_interval
            low, high = ci.low, ci.high
        out["groups"] = len(ids)
        out["pearson_bootstrap_ci95"] = [float(low[0]), float(high[0])]
        out["spearman_bootstrap_ci95"] = [float(low[1]), float(high[1])]
    return out


def radius_samples(robot, scenario: Any = "complex", humans: Any = None, episodes: int = 100,
                   first_seed: int = 0, split: str = "test") -> dict[str, np.ndarray]:
    """Per step of each episode: ``radius``, ``attention_to_others``, ``seed``, ``time_s``."""
    from crowdnav_mz.agents.networks import radius_and_attention
    from crowdnav_mz.wrappers import RobotEnv

    q = robot.learner.q
    env = RobotEnv(scenario, humans=humans, split=split, robot__kinematics="unicycle")
    robot.bind(env.env)
    rows: dict[str, list[float]] = {"radius": [], "attention_to_others": [], "seed": [],
                                    "time_s": []}
    try:
        for k in range(episodes):
            seed = first_seed + k
            obs, _ = env.reset(seed=seed)
            robot.reset(seed)
            t = 0.0
            while True:
                radius, att = radius_and_attention(q, obs)
                rows["radius"].append(radius)
                rows["attention_to_others"].append(1.0 - float(att[0]))
                rows["seed"].append(seed)
                rows["time_s"].append(t)
                obs, _, term, trunc, info = env.step(robot.act(obs))
                t = info["time_s"]
                if term or trunc:
                    break
    finally:
        env.close()
    return {k: np.asarray(v) for k, v in rows.items()}


def scatter_figure(x: np.ndarray, y: np.ndarray, labels: Sequence[tuple[int, str]], title: str):
    """A :class:`matplotlib.figure.Figure` of ``y`` (the embedding's radius) against ``x`` (the
    attention to others), one dot per step, the points ``labels`` names (``(index, text)``)
    ringed and labelled; ``title`` is the second line of the figure's title. 640 × 480 pixels."""
    from matplotlib.figure import Figure

    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    fig = Figure(figsize=(6.4, 4.8), dpi=100, layout="constrained")
    ax = fig.subplots()
    ax.scatter(x, y, s=5, color="tab:blue", alpha=0.5, linewidths=0)
    ax.set_xlabel("attention to others")
    ax.set_ylabel("hyperbolic radius")
    ax.set_title(f"hyperbolic radius against attention to others\n{title}", fontsize=10)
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


def main(argv: list[str] | None = None) -> int:
    p = CommandParser(prog="python -m crowdnav_mz.analyze", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("radius", help="hyperbolic radius against attention to others")
    r.add_argument("--checkpoint", required=True, help="a trained robot (best.pt / last.pt)")
    r.add_argument("--scenario", default="complex")
    r.add_argument("--humans", default=None, help="crowd model (default: the scenario's)")
    r.add_argument("--episodes", type=int, default=100)
    r.add_argument("--first-seed", type=int, default=0)
    r.add_argument("--out", default=None, help="scatter plot PNG")
    r.add_argument("--json", default=None, help="write the correlations (and samples) as JSON")
    b = sub.add_parser("bonus", help="a training run's intrinsic reward by distance to the goal")
    b.add_argument("--resume", required=True, help="the run's resume.pt")
    b.add_argument("--batches", type=int, default=20, help="batches drawn from its replay")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--json", default=None, help="write the table as JSON")
    a = p.parse_args(argv)
    try:
        if a.command == "bonus":
            return _bonus_main(a)
        return _radius_main(a)
    except USER_ERRORS as exc:
        fail(p, exc)


def _radius_main(a: argparse.Namespace) -> int:
    from crowdnav_mz.agents.checkpoint import load_robot
    from crowdnav_mz.files import write_json_atomic, write_png

    if a.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {a.episodes}")
    if a.first_seed < 0:
        raise ValueError(f"--first-seed must be >= 0, got {a.first_seed}")
    robot = load_robot(a.checkpoint, threads=1)
    data = radius_samples(robot, a.scenario, a.humans, a.episodes, a.first_seed)
    stats = correlations(data["attention_to_others"], data["radius"], data["seed"])
    stats.update(checkpoint=a.checkpoint, scenario=a.scenario, episodes=a.episodes)
    print(f"{stats['n']} steps of {a.episodes} episodes: Pearson r = {stats['pearson']:.3f}"
          f" [{stats['pearson_ci95'][0]:.3f}, {stats['pearson_ci95'][1]:.3f}]"
          f" (episode bootstrap [{stats['pearson_bootstrap_ci95'][0]:.3f},"
          f" {stats['pearson_bootstrap_ci95'][1]:.3f}]), Spearman rho = {stats['spearman']:.3f}"
          f" [{stats['spearman_ci95'][0]:.3f}, {stats['spearman_ci95'][1]:.3f}]"
          f" (bootstrap [{stats['spearman_bootstrap_ci95'][0]:.3f},"
          f" {stats['spearman_bootstrap_ci95'][1]:.3f}]); paper: about -0.55")
    if a.out:
        order = np.argsort(data["radius"])
        picks = [int(order[0]), int(order[len(order) // 2]), int(order[-1])]
        labels = [(i, f"seed {int(data['seed'][i])}, t={data['time_s'][i]:.2f} s") for i in picks]
        title = f"r = {stats['pearson']:.2f}, rho = {stats['spearman']:.2f} ({stats['n']} steps)"
        write_png(scatter_figure(data["attention_to_others"], data["radius"], labels, title), a.out)
        print(f"wrote {a.out}", file=sys.stderr)
    if a.json:
        write_json_atomic(a.json, {**stats, "samples": {k: v.tolist() for k, v in data.items()}})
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
