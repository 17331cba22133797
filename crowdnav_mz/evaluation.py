"""Running a robot's episodes and summarising them: what ``python -m crowdnav_mz.evaluate``, the
trainers' validation, the paper's tables and the studies run.

:func:`run_episodes` plays episodes of a robot agent (:func:`make_robot`, or a trained one from
:func:`crowdnav_mz.agents.checkpoint.load_robot`) on one split, locally or in worker processes
with identical records; :func:`evaluate` summarises them (SPEC section 6,
:mod:`crowdnav_mz.metrics`); :func:`format_summary` and :func:`format_table` print summaries;
:func:`episode_trajectory` keeps one episode step by step; :func:`progress_bar` is the bar of
every long loop.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any

import numpy as np

from crowdnav_mz import metrics
from crowdnav_mz.scenario import load_scenario
from crowdnav_mz.wrappers import RobotEnv

ROBOTS = {"orca": "crowdnav_mz.agents.orca_robot:ORCARobot"}


ROBOT_METHODS = ("reset(seed)", "act(obs)")
"""What a robot agent must have (``bind(env)`` is optional)."""


def make_robot(name: str, **params: Any):
    """A robot agent by name (``orca``) or ``"module:Class"``: a class with ``reset(seed)`` and
    ``act(obs)``, else ``ValueError`` saying what is missing."""
    from crowdnav_mz.policies import load_object, missing_methods

    target = ROBOTS.get(name, name)
    if ":" not in target:
        raise ValueError(f"unknown robot {name!r}; available: {', '.join(sorted(ROBOTS))}"
                         " (or 'package.module:Class')")
    cls = load_object(target, "robot")
    if not isinstance(cls, type):
        raise ValueError(f"robot {name!r} is a {type(cls).__name__}, not a class")
    missing = missing_methods(cls, ROBOT_METHODS)
    if missing:
        raise ValueError(f"robot {name!r}: {cls.__module__}.{cls.__qualname__} is not a robot agent:"
                         f" it has no {' and no '.join(missing)} method")
    return cls(**params)


def run_episodes(robot: Any, scenario: Any = "complex", humans: Any = None, episodes: int = 100,
                 first_seed: int = 0, split: str = "test", progress: bool = True,
                 workers: int = 1, **overrides: Any) -> list[metrics.EpisodeRecord]:
    """Run ``episodes`` episodes of ``robot`` (seeds ``first_seed …``) and return their records.

    ``workers > 1`` runs blocks of episodes in that many processes (spawned; the robot and the
    crowd model are pickled to them, one torch thread each). Every episode depends only on its
    seed, so the records are the same, in the same order, whatever the number of workers (tested).
    """
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be an integer >= 1, got {episodes!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if isinstance(first_seed, bool) or not isinstance(first_seed, int) or first_seed < 0:
        raise ValueError(f"first_seed must be a non-negative integer, got {first_seed!r}")
    seeds = list(range(first_seed, first_seed + episodes))
    name = load_scenario(scenario, **overrides).name
    bar = progress_bar(episodes, progress, f"eval {name}")
    counts = {e: 0 for e in metrics.EVENTS}
    records: list[metrics.EpisodeRecord] = []

    def done(recs: list[metrics.EpisodeRecord]) -> None:
        records.extend(recs)
        for r in recs:
            counts[r.event] += 1
        if bar is not None:
            bar.update(len(recs))
            bar.set_postfix(success=f"{counts['success'] / len(records):.3f}",
                            collision=f"{counts['collision'] / len(records):.3f}")

    try:
        if workers == 1:
            env = _episode_env(robot, scenario, humans, split, overrides)
            try:
                for seed in seeds:
                    done([_run_episode(env, robot, seed)])
            finally:
                env.close()
        else:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            if getattr(robot, "compiled", False) or getattr(getattr(robot, "learner", None),
                                                            "compiled", False):
                raise ValueError("a compiled robot cannot be sent to worker processes; evaluate"
                                 " it without --compile, or with --workers 1")
            size = max(1, min(25, -(-episodes // (4 * workers))))
            blocks = [seeds[k:k + size] for k in range(0, episodes, size)]
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(workers, mp_context=ctx) as pool:
                futures = [pool.submit(_run_block, robot, scenario, humans, split, overrides, b)
                           for b in blocks]
                for f in futures:                      # in seed order
                    done(f.result())
    finally:
        if bar is not None:
            bar.close()
    return records


def _episode_env(robot: Any, scenario: Any, humans: Any, split: str, overrides: dict) -> RobotEnv:
    overrides = dict(overrides)
    kinematics = getattr(robot, "kinematics", None)
    if kinematics is not None:
        overrides.setdefault("robot__kinematics", kinematics)
    env = RobotEnv(scenario, humans=humans, split=split, **overrides)
    if hasattr(robot, "bind"):
        robot.bind(env.env)
    return env


def _run_episode(env: RobotEnv, robot: Any, seed: int) -> metrics.EpisodeRecord:
    obs, info = env.reset(seed=seed)
    robot.reset(seed)
    rewards, dmins = [], []
    world = env.env.world
    pos, vel = [world.position.copy()], [world.velocity.copy()]
    while True:
        obs, reward, terminated, truncated, info = env.step(robot.act(obs))
        rewards.append(float(reward))
        dmins.append(float(info["min_distance_m"]))
        pos.append(world.position.copy())
        vel.append(world.velocity.copy())
        if terminated or truncated:
            break
    P, V = np.array(pos), np.array(vel)
    social = metrics.social_metrics(P[:, 0], V[:, 0], P[:, 1:], V[:, 1:],
                                    world.radius[0] + world.radius[1:], dmins,
                                    env.env.dt, info["event"], info["time_s"])
    return metrics.EpisodeRecord(seed=seed, event=info["event"], time_s=info["time_s"],
                                 rewards=rewards, min_distances_m=dmins, social=social)


def episode_trajectory(robot: Any, scenario: Any = "complex", humans: Any = None, seed: int = 0,
                       split: str = "test", **overrides: Any) -> dict[str, Any]:
    """One episode as :func:`run_episodes` plays it, step by step: ``positions``
    ``(steps + 1, 1 + n, 2)`` of every agent (robot first) from the reset on, the robot's
    ``actions`` (one per step, as the robot returned them) and the ``event`` that ended it."""
    env = _episode_env(robot, scenario, humans, split, overrides)
    try:
        obs, _ = env.reset(seed=seed)
        robot.reset(seed)
        world = env.env.world
        positions, actions = [world.position.copy()], []
        while True:
            action = robot.act(obs)
            actions.append(action)
            obs, _, terminated, truncated, info = env.step(action)
            positions.append(world.position.copy())
            if terminated or truncated:
                return {"positions": np.array(positions), "actions": actions, "event": info["event"]}
    finally:
        env.close()


def _run_block(robot: Any, scenario: Any, humans: Any, split: str, overrides: dict,
               seeds: list[int]) -> list[metrics.EpisodeRecord]:
    """Worker side of :func:`run_episodes`: one block of seeds, one torch thread."""
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)
    env = _episode_env(robot, scenario, humans, split, overrides)
    try:
        return [_run_episode(env, robot, seed) for seed in seeds]
    finally:
        env.close()


def evaluate(robot: Any, scenario: Any = "complex", humans: Any = None, episodes: int = 100,
             first_seed: int = 0, progress: bool = True, workers: int = 1,
             **overrides: Any) -> dict[str, Any]:
    """Run the episodes and summarise them (SPEC section 6)."""
    t0 = time.perf_counter()
    records = run_episodes(robot, scenario, humans, episodes, first_seed, progress=progress,
                           workers=workers, **overrides)
    s = load_scenario(scenario, **overrides)
    summary = metrics.summarize(records, metrics.step_discount(s.time_step_s, s.robot.v_pref_mps),
                                s.reward.discomfort_dist_m)
    summary.update({"scenario": s.name, "humans": _name(humans or s.crowd.policy),
                    "robot": _name(robot), "robot_visible": s.robot.visible,
                    "first_seed": first_seed, "split": "test",
                    "wall_clock_s": time.perf_counter() - t0})
    return {"summary": summary, "episodes": [r.to_dict() for r in records]}


def format_summary(s: dict[str, Any]) -> str:
    """An :func:`evaluate` summary as the lines ``python -m crowdnav_mz.evaluate`` prints."""

    def rate(key: str) -> str:
        lo, hi = s[f"{key}_ci95"]
        return f"{100 * s[f'{key}_rate']:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]"

    nav = s["navigation_time_s"]
    disc = s["discomfort_mean_min_distance_m"]
    lines = [
        f"robot {s['robot']} ({_visibility(s)}) | scenario {s['scenario']} | crowd {s['humans']}"
        f" | {s['episodes']} test episodes (seeds {s['first_seed']}..{s['first_seed'] + s['episodes'] - 1})",
        f"  success        {rate('success')}",
        f"  collision      {rate('collision')}",
        f"  timeout        {rate('timeout')}",
        f"  navigation time {'n/a' if math.isnan(nav) else f'{nav:.2f} s'} (successful episodes)",
        f"  average return {s['average_return']:.3f}",
        f"  discomfort     {100 * s['discomfort_frequency']:.2f} % of steps"
        f" (mean min distance {'n/a' if math.isnan(disc) else f'{disc:.3f} m'} on those steps)",
    ]
    so = s.get("social")
    if so:
        lines += [
            f"  path length    {_num(so['path_length_m'], '.2f')} m (successful episodes)",
            f"  min distance to a human {so['min_distance_to_human_m']:.3f} m (mean over episodes)",
            f"  personal space {100 * so['personal_space_frac']:.2f} % of steps closer than"
            f" {metrics.PERSONAL_SPACE_M} m",
            f"  mean |jerk|    {so['mean_abs_jerk']:.2f} m/s^3",
            f"  min time to collision: median {_num(so['median_min_ttc_s'], '.2f')} s,"
            f" {100 * so['ttc_below_1s_frac']:.1f} % of episodes below {metrics.TTC_ALERT_S:g} s",
        ]
    return "\n".join(lines)


def _visibility(s: dict[str, Any]) -> str:
    return "visible to the crowd" if s.get("robot_visible") else "invisible to the crowd"


def _num(x: float, fmt: str) -> str:
    return "n/a" if math.isnan(x) else ("inf" if math.isinf(x) else format(x, fmt))


def format_table(summaries: list[dict[str, Any]]) -> str:
    """One row per summary (crowd model): the robot against several crowds on the same seeds."""
    s0 = summaries[0]
    head = (f"robot {s0['robot']} ({_visibility(s0)}) | scenario {s0['scenario']}"
            f" | {s0['episodes']} test episodes"
            f" per crowd (seeds {s0['first_seed']}..{s0['first_seed'] + s0['episodes'] - 1})")
    cols = ["crowd", "success % [95% CI]", "collision %", "timeout %", "nav time s", "avg return",
            "discomfort %", "path m", "min dist m", "pers. space %", "|jerk|", "TTC<1s %"]
    rows = []
    for s in summaries:
        lo, hi = s["success_ci95"]
        nav = s["navigation_time_s"]
        rows.append([s["humans"], f"{100 * s['success_rate']:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]",
                     f"{100 * s['collision_rate']:.1f}", f"{100 * s['timeout_rate']:.1f}",
                     "n/a" if math.isnan(nav) else f"{nav:.2f}", f"{s['average_return']:.3f}",
                     f"{100 * s['discomfort_frequency']:.2f}", *_social_cells(s.get("social"))])
    widths = [max(len(c), *(len(r[i]) for r in rows)) for i, c in enumerate(cols)]
    fmt = "  ".join(f"{{:<{w}}}" if i == 0 else f"{{:>{w}}}" for i, w in enumerate(widths))
    return "\n".join([head, fmt.format(*cols), *(fmt.format(*r) for r in rows)])


def _social_cells(so: dict[str, Any] | None) -> list[str]:
    if not so:
        return ["–"] * 5
    return [_num(so["path_length_m"], ".2f"), f"{so['min_distance_to_human_m']:.3f}",
            f"{100 * so['personal_space_frac']:.2f}", f"{so['mean_abs_jerk']:.2f}",
            f"{100 * so['ttc_below_1s_frac']:.1f}"]


def _name(x: Any) -> str:
    if isinstance(x, str):
        return x
    return getattr(x, "name", type(x).__name__)


def progress_bar(total: int, enabled: bool, desc: str):
    """A tqdm bar on stderr counting ``total`` items, or ``None`` when not ``enabled``."""
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="ep", file=sys.stderr, dynamic_ncols=True)
