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

import dataclasses
import math
import sys
import time
from typing import Any

import numpy as np

from crowdnav_mz import metrics
from crowdnav_mz.human_env import PARKED_ROBOT
from crowdnav_mz.scenario import load_scenario
from crowdnav_mz.wrappers import RobotEnv

ROBOTS = {"orca": "crowdnav_mz.agents.orca_robot:ORCARobot",
          "still": "crowdnav_mz.agents.simple_robots:StillRobot",
          "linear": "crowdnav_mz.agents.simple_robots:LinearRobot"}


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


def robot_by_name(name: str):
    """Any robot the suite can load, by one name: a built-in robot (``orca``, ``still``,
    ``linear``), a shipped trained robot (``hyp2nav-e2-complex``, …;
    :mod:`crowdnav_mz.agents.shipped`), a robot checkpoint file (a path ending in ``.pt``) or
    ``"package.module:Class"``. ``ValueError`` naming the choices for anything else."""
    from crowdnav_mz.agents import shipped
    from crowdnav_mz.agents.checkpoint import load_robot

    if not isinstance(name, str) or not name.strip():
        raise ValueError(f"a robot name must be a non-empty string, got {name!r}")
    name = name.strip()
    if name in ROBOTS or ":" in name:
        return make_robot(name)
    if name in shipped.available():
        return load_robot(pretrained=name)
    if name.endswith(".pt"):
        return load_robot(checkpoint=name)
    raise ValueError(f"unknown robot {name!r}: give one of {', '.join(sorted(ROBOTS))}, a shipped"
                     f" robot ({', '.join(shipped.available()) or 'none'}), a robot checkpoint"
                     " (.pt) or 'package.module:Class'")


def robot_mix(names: str | list[str]) -> list[Any]:
    """The robots of a comma-separated list of names (:func:`robot_by_name`), in order;
    ``ValueError`` for an empty list or a name given twice."""
    items = [x.strip() for x in names.split(",")] if isinstance(names, str) else list(names)
    if not items or not all(items):
        raise ValueError(f"a robot mix is a comma-separated list of robot names, got {names!r}")
    if len(set(items)) != len(items):
        raise ValueError(f"robot mix {names!r} names a robot twice")
    return [robot_by_name(x) for x in items]


def run_episodes(robot: Any, scenario: Any = "complex", humans: Any = None, episodes: int = 100,
                 first_seed: int = 0, split: str = "test", progress: bool = True,
                 workers: int = 1, crowd_cost: bool = False, ray: str | None = None,
                 batch: int | None = None, **overrides: Any) -> list[metrics.EpisodeRecord]:
    """Run ``episodes`` episodes of ``robot`` (seeds ``first_seed …``) and return their records.

    ``batch`` episodes are played at once in a batched world (:func:`batch_size`: by default
    :data:`DEFAULT_BATCH` for a robot that acts on batches, such as a trained D3QN robot, else
    one by one; ``batch=1`` forces one by one). The records are the same for any ``batch``
    (tested); batching only makes them faster.

    ``crowd_cost`` also runs each seed without the robot and records, per human, the robot's
    cost to it (``EpisodeRecord.crowd_cost``, see :func:`crowd_cost`).

    ``workers > 1`` runs blocks of episodes in that many processes (spawned; the robot and the
    crowd model are pickled to them, one torch thread each). Every episode depends only on its
    seed, so the records are the same, in the same order, whatever the number of workers (tested).

    ``ray`` (an address, or ``"local"`` for an instance on this machine) runs the blocks as Ray
    tasks instead (:mod:`crowdnav_mz.cluster`), in a session the caller holds or one opened for
    this call; a failed block is reported and run again. The records are again the same.
    """
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be an integer >= 1, got {episodes!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if isinstance(first_seed, bool) or not isinstance(first_seed, int) or first_seed < 0:
        raise ValueError(f"first_seed must be a non-negative integer, got {first_seed!r}")
    if ray is not None and workers > 1:
        raise ValueError("--ray and --workers > 1 do not combine: Ray places the blocks itself")
    seeds = list(range(first_seed, first_seed + episodes))
    name = load_scenario(scenario, **overrides).name
    b = batch_size(robot, batch, crowd_cost)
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
        if ray is not None:
            _check_picklable(robot)
            from crowdnav_mz import cluster

            with cluster.ray_session(ray):
                calls = [(scenario, humans, split, overrides, blk, crowd_cost, b)
                         for blk in _blocks(seeds, cluster.cluster_cpus(), b)]
                cluster.run_tasks(_run_block_of, calls, _describe_block(name, humans),
                                  done=lambda i, recs: done(recs), shared={"robot": robot})
        elif workers == 1 and b > 1:
            _run_batched(robot, scenario, humans, split, overrides, seeds, b,
                         on_episode=lambda rec: done([rec]))
            records.sort(key=lambda rec: rec.seed)
        elif workers == 1:
            env, without = _episode_envs(robot, scenario, humans, split, overrides, crowd_cost)
            try:
                for seed in seeds:
                    done([_run_episode(env, robot, seed, without)])
            finally:
                env.close()
                if without is not None:
                    without.close()
        else:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            _check_picklable(robot)
            blocks = _blocks(seeds, workers, b)
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(workers, mp_context=ctx) as pool:
                futures = [pool.submit(_run_block, robot, scenario, humans, split, overrides, blk,
                                       crowd_cost, b) for blk in blocks]
                for f in futures:                      # in seed order
                    done(f.result())
    finally:
        if bar is not None:
            bar.close()
    return records


def _blocks(seeds: list[int], parallel: int, batch: int = 1) -> list[list[int]]:
    """The seeds in blocks of at most 25 (or ``batch``, when more), about four per worker (or
    Ray CPU)."""
    size = max(1, min(max(25, batch), -(-len(seeds) // (4 * parallel))))
    return [seeds[k:k + size] for k in range(0, len(seeds), size)]


def _check_picklable(robot: Any) -> None:
    if getattr(robot, "compiled", False) or getattr(getattr(robot, "learner", None),
                                                    "compiled", False):
        raise ValueError("a compiled robot cannot be sent to worker processes; evaluate"
                         " it without --compile, or with --workers 1")


def _describe_block(scenario: str, humans: Any):
    def describe(call: tuple) -> str:
        seeds = call[4]
        return f"{scenario}/{_name(humans) if humans is not None else 'its crowd'} seeds {seeds[0]}-{seeds[-1]}"
    return describe


def _episode_env(robot: Any, scenario: Any, humans: Any, split: str, overrides: dict,
                 **env_options: Any) -> RobotEnv:
    env = RobotEnv(scenario, humans=humans, split=split, **env_options,
                   **_robot_overrides(robot, overrides))
    if hasattr(robot, "bind"):
        robot.bind(env.env)
    return env


def _robot_overrides(robot: Any, overrides: dict) -> dict:
    """``overrides`` with the robot's own kinematics (``robot.kinematics``), unless they name
    one."""
    overrides = dict(overrides)
    kinematics = getattr(robot, "kinematics", None)
    if kinematics is not None:
        overrides.setdefault("robot__kinematics", kinematics)
    return overrides


def _social(pos: list[np.ndarray], vel: list[np.ndarray], radius: np.ndarray,
            dmins: list[float], dt: float, event: str, time_s: float) -> dict[str, float]:
    """:func:`crowdnav_mz.metrics.social_metrics` of an episode's track: the agents' positions
    and velocities ``(n + 1, 2)`` before the first step and after each, robot first."""
    P, V = np.array(pos), np.array(vel)
    return metrics.social_metrics(P[:, 0], V[:, 0], P[:, 1:], V[:, 1:], radius[0] + radius[1:],
                                  dmins, dt, event, time_s)


def _episode_envs(robot: Any, scenario: Any, humans: Any, split: str, overrides: dict,
                  crowd_cost: bool) -> tuple[RobotEnv, RobotEnv | None]:
    """The robot's env and, for ``crowd_cost``, the same scenario without it: the robot
    invisible to the crowd (it is parked outside the scene by :func:`_without_robot`). For
    ``crowd_cost`` the robot's env lets the humans walk on to the time limit after the robot's
    episode (``episode_end="time_limit"``; the robot's own steps are the same)."""
    if not crowd_cost:
        return _episode_env(robot, scenario, humans, split, overrides), None
    env = _episode_env(robot, scenario, humans, split, overrides, episode_end="time_limit")
    return env, RobotEnv(scenario, humans=humans, split=split,
                         **{**overrides, "robot__kinematics": env.env.kinematics,
                            "robot__visible": False})


def _run_episode(env: RobotEnv, robot: Any, seed: int,
                 without: RobotEnv | None = None) -> metrics.EpisodeRecord:
    obs, info = env.reset(seed=seed)
    robot.reset(seed)
    rewards, dmins, gaps = [], [], []
    world = env.env.world
    goals = env.env.human_goals.copy()
    pos, vel = [world.position.copy()], [world.velocity.copy()]
    while True:
        obs, reward, terminated, truncated, info = env.step(robot.act(obs))
        rewards.append(float(reward))
        dmins.append(float(info["min_distance_m"]))
        pos.append(world.position.copy())
        vel.append(world.velocity.copy())
        if without is not None:
            gaps.append(world.closest_approach_to(0, slice(1, None)))
        if terminated or truncated:
            break
    social = _social(pos, vel, world.radius, dmins, env.env.dt, info["event"], info["time_s"])
    cost = None
    if without is not None:
        humans = [np.array(pos)[:, 1:]]
        while env.env.agents:             # the humans walk on; the robot stands where it ended
            env.env.step(dict(zip(env.env.human_agents, env.human_actions())))
            humans.append(world.position[None, 1:].copy())
            gaps.append(world.closest_approach_to(0, slice(1, None)))
        cost = _human_costs(np.concatenate(humans), np.array(gaps), _without_robot(without, seed),
                            goals, world.radius[1:], env.env.dt)
    hit = info.get("collided_with")
    return metrics.EpisodeRecord(seed=seed, event=info["event"], time_s=info["time_s"],
                                 rewards=rewards, min_distances_m=dmins, social=social,
                                 crowd_cost=cost,
                                 collided_with=None if hit is None else
                                 ("obstacle" if hit == "obstacle" else "human"))


DEFAULT_BATCH = 64
"""Episodes a robot that acts on batches (``acts_on_batches``) plays at once by default."""


def batch_size(robot: Any, batch: int | None, crowd_cost: bool = False) -> int:
    """How many episodes :func:`run_episodes` plays at once: ``batch`` if given (1: one by one),
    else :data:`DEFAULT_BATCH` for a robot whose ``act`` takes a batch and decides each row as
    it would alone (``acts_on_batches``), else 1. A robot without ``acts_on_batches`` and
    ``crowd_cost`` (which replays every episode without the robot) play one by one."""
    if batch is not None and (isinstance(batch, bool) or not isinstance(batch, int) or batch < 1):
        raise ValueError(f"batch must be an integer >= 1, got {batch!r}")
    batchable = bool(getattr(robot, "acts_on_batches", False))
    if batch is not None and batch > 1:
        if not batchable:
            raise ValueError(f"robot {_name(robot)} plays one episode at a time (it does not act"
                             " on batches: acts_on_batches); leave out --batch")
        if crowd_cost:
            raise ValueError("--crowd-cost plays episodes one by one; leave out --batch")
        return batch
    if batch is None:
        return DEFAULT_BATCH if batchable and not crowd_cost else 1
    return 1


def _run_batched(robot: Any, scenario: Any, humans: Any, split: str, overrides: dict,
                 seeds: list[int], batch: int, on_episode: Any = None
                 ) -> list[metrics.EpisodeRecord]:
    """The episodes of ``seeds`` played ``batch`` at a time in one batched world
    (:class:`crowdnav_mz.batched.BatchedCrowdEnv`): each step, one ``robot.act`` call on the
    running episodes' observations and one crowd ``act`` on all their humans. Every episode is
    the one :func:`_run_episode` plays for its seed (tested): the world's episodes are the
    ParallelEnv's, the crowd seed is drawn as ``RobotEnv`` draws it, and an ``acts_on_batches``
    robot decides each row as it would alone. Records in seed order; ``on_episode(record)`` is
    called as each episode ends."""
    from crowdnav_mz import policies
    from crowdnav_mz.batched import EVENTS, BatchedCrowdEnv, using_threads

    K = min(batch, len(seeds))
    env = BatchedCrowdEnv(scenario, K, split=split, autoreset=False, draw_crowd_seeds=True,
                          copy=False, **_robot_overrides(robot, overrides))
    crowd = policies.make(humans if humans is not None else env.scenario.crowd.policy)
    if hasattr(crowd, "bind"):
        crowd.bind(env.crowd_spec())
    if hasattr(robot, "bind"):
        robot.bind(env)
    n = env.n_humans
    queue = list(reversed(seeds))
    world_seed = np.full(K, -1, dtype=np.int64)
    tracks: list[dict[str, list]] = [{} for _ in range(K)]

    def start(worlds: list[int]) -> None:
        chosen = [queue.pop() for _ in worlds]
        env.reset_worlds(worlds, chosen)
        for k, seed in zip(worlds, chosen):
            crowd.reset(seed=int(env.crowd_seeds[k]))
            robot.reset(seed)
            world_seed[k] = seed
            tracks[k] = {"rewards": [], "dmins": [], "pos": [env.position[k].copy()],
                         "vel": [env.velocity[k].copy()]}

    start(list(range(K)))
    records: dict[int, metrics.EpisodeRecord] = {}
    while env.active.any():
        live = np.flatnonzero(env.active)
        actions = (np.zeros((K, 2)) if env.kinematics == "velocity"   # idle worlds: ignored
                   else np.zeros(K, dtype=np.int64))
        actions[live] = np.asarray(robot.act(env.robot_obs[live]))
        with using_threads(env.threads):
            hv = (np.asarray(crowd.act(env.human_obs.reshape(K * n, -1)), dtype=np.float64)
                  .reshape(K, n, 2) if n else None)
        res = env.step(actions, hv)
        for k in live.tolist():
            t = tracks[k]
            t["rewards"].append(float(res.robot_reward[k]))
            t["dmins"].append(float(res.min_distance_m[k]))
            t["pos"].append(env.position[k].copy())
            t["vel"].append(env.velocity[k].copy())
        restart: list[int] = []
        for k in res.ended.tolist():
            t = tracks[k]
            event = EVENTS[res.event[k]]
            time_s = float(res.time_s[k])
            social = _social(t["pos"], t["vel"], env.radius[k], t["dmins"], env.dt, event, time_s)
            hit = int(res.hit[k])
            rec = metrics.EpisodeRecord(
                seed=int(world_seed[k]), event=event, time_s=time_s, rewards=t["rewards"],
                min_distances_m=t["dmins"], social=social,
                collided_with=None if hit == -1 else "obstacle" if hit == -2 else "human")
            records[rec.seed] = rec
            if on_episode is not None:
                on_episode(rec)
            restart.append(k)
        if restart and queue:
            start(restart[:len(queue)])
    return [records[s] for s in seeds]


def _without_robot(env: RobotEnv, seed: int) -> np.ndarray:
    """Human positions ``(steps + 1, n, 2)`` of episode ``seed`` with the robot parked outside
    the scene (``PARKED_ROBOT``), at rest and unseen, until the time limit."""
    env.reset(seed=seed)
    env.env.set_state(robot_position=PARKED_ROBOT, robot_velocity=(0.0, 0.0))
    stop = np.zeros(2, np.float32) if env.env.kinematics == "velocity" else 0
    world = env.env.world
    track = [world.position[1:].copy()]
    while True:
        _, _, terminated, truncated, _ = env.step(stop)
        track.append(world.position[1:].copy())
        if terminated or truncated:
            return np.array(track)


def episode_trajectory(robot: Any, scenario: Any = "complex", humans: Any = None, seed: int = 0,
                       split: str = "test", **overrides: Any) -> dict[str, Any]:
    """One episode as :func:`run_episodes` plays it, step by step: ``positions``
    ``(steps + 1, 1 + n, 2)`` of every agent (robot first) from the reset on, the robot's
    ``actions`` (one per step, as the robot returned them), the ``event`` that ended it, the
    agents' ``radii`` ``(1 + n,)`` and the world's ``time_step_s``."""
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
                return {"positions": np.array(positions), "actions": actions, "event": info["event"],
                        "radii": world.radius.copy(), "time_step_s": world.time_step_s}
    finally:
        env.close()


def crowd_cost(robot: Any, scenario: Any = "complex", humans: Any = None, seed: int = 0,
               split: str = "test", **overrides: Any) -> dict[str, Any]:
    """The robot's cost to the crowd in one episode, from the crowd's side.

    The seed is run twice, both times to the time limit: with the robot, as :func:`run_episodes`
    plays it, the humans walking on after the robot's episode ends with the robot standing where
    it stopped (``episode_end="time_limit"``); and without it — the same seed, so the same
    spawns, goals and crowd-model seed, with the robot invisible to the crowd and parked outside
    the scene at rest (``PARKED_ROBOT``). For each human:

    * ``arrived_s`` / ``arrived_without_s``: when it first came within its radius of its first
      goal with / without the robot (None: not within the time limit);
    * ``extra_time_s``, ``extra_path_m``: the extra time to that goal and the extra path walked
      to it, where it arrived in both runs (None otherwise);
    * ``censored``: it arrived without the robot but not with it; ``extra_time_s`` is then at
      least the time limit minus ``arrived_without_s`` (``extra_time_lower_bound_s``);
    * ``min_distance_to_robot_m``: its closest surface distance to the robot (linear motion
      over each step);
    * ``intrusion_steps``: the steps in which the robot was within
      :data:`crowdnav_mz.metrics.PERSONAL_SPACE_M` of it (surface to surface), counted on the
      human's side.

    A robot the crowd does not see costs it nothing: both runs move the humans alike.
    """
    rec = run_episodes(robot, scenario, humans, 1, seed, split, progress=False, crowd_cost=True,
                       **overrides)[0]
    return {"seed": seed, "event": rec.event, "time_s": rec.time_s, "humans": rec.crowd_cost}


def _human_costs(with_robot: np.ndarray, gaps: np.ndarray, alone: np.ndarray, goals: np.ndarray,
                 radius: np.ndarray, dt: float) -> list[dict[str, Any]]:
    """:func:`crowd_cost`'s per-human records from the humans' tracks with the robot
    ``(steps + 1, n, 2)``, their surface gaps to it per step ``(steps, n)`` and their tracks
    without it, both to the time limit."""
    end_s = (len(alone) - 1) * dt
    out = []
    for i in range(with_robot.shape[1]):
        k = _first_arrival(with_robot[:, i], goals[i], radius[i])
        k0 = _first_arrival(alone[:, i], goals[i], radius[i])
        both = k is not None and k0 is not None
        censored = k is None and k0 is not None
        out.append({
            "arrived_s": None if k is None else k * dt,
            "arrived_without_s": None if k0 is None else k0 * dt,
            "extra_time_s": (k - k0) * dt if both else None,
            "extra_path_m": (_path_length(with_robot[:k + 1, i]) - _path_length(alone[:k0 + 1, i])
                             if both else None),
            "censored": censored,
            "extra_time_lower_bound_s": end_s - k0 * dt if censored else None,
            "min_distance_to_robot_m": float(gaps[:, i].min()) if len(gaps) else math.inf,
            "intrusion_steps": int((gaps[:, i] < metrics.PERSONAL_SPACE_M).sum()),
        })
    return out


def _first_arrival(track: np.ndarray, goal: np.ndarray, radius: float) -> int | None:
    """The first step index ``k >= 1`` at which ``track[k]`` is within ``radius`` of ``goal``."""
    inside = np.flatnonzero(np.hypot(*(track[1:] - goal).T) < radius)
    return int(inside[0]) + 1 if len(inside) else None


def _path_length(track: np.ndarray) -> float:
    return float(np.hypot(*np.diff(track, axis=0).T).sum())


def crowd_cost_summary(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """:func:`crowd_cost` records pooled: the extra time to goal and extra path of the humans
    that arrived in both runs, averaged within each episode and then over the episodes, with a
    95 % Student-t interval over the episode means (episodes as clusters); the share of those
    humans delayed at all (> 1e-9 s); the censored humans; and, over every human, the mean
    closest distance to the robot and intrusion steps."""
    from scipy import stats

    humans = [h for e in episodes for h in e["humans"]]
    both = [h for h in humans if h["extra_time_s"] is not None]

    def mean_ci(key: str) -> tuple[float, list[float]]:
        per_episode = [np.mean(v) for e in episodes
                       if (v := [h[key] for h in e["humans"] if h[key] is not None])]
        if not per_episode:
            return math.nan, [math.nan, math.nan]
        m = float(np.mean(per_episode))
        if len(per_episode) < 2 or np.ptp(per_episode) == 0:
            return m, [m, m]
        lo, hi = stats.t.interval(0.95, len(per_episode) - 1, loc=np.mean(per_episode),
                                  scale=stats.sem(per_episode))
        return m, [float(lo), float(hi)]

    extra_t, extra_t_ci = mean_ci("extra_time_s")
    extra_p, extra_p_ci = mean_ci("extra_path_m")
    return {"episodes": len(episodes), "humans": len(humans), "humans_arrived_both": len(both),
            "extra_time_to_goal_s": extra_t, "extra_time_to_goal_ci95": extra_t_ci,
            "extra_path_m": extra_p, "extra_path_ci95": extra_p_ci,
            "delayed_frac": (sum(h["extra_time_s"] > 1e-9 for h in both) / len(both)
                             if both else math.nan),
            "censored": sum(h["censored"] for h in humans),
            "min_distance_to_robot_m": float(np.mean([h["min_distance_to_robot_m"] for h in humans])),
            "intrusion_steps_per_human": float(np.mean([h["intrusion_steps"] for h in humans]))}


def _run_block(robot: Any, scenario: Any, humans: Any, split: str, overrides: dict,
               seeds: list[int], crowd_cost: bool = False, batch: int = 1
               ) -> list[metrics.EpisodeRecord]:
    """Worker side of :func:`run_episodes`: one block of seeds, one torch thread."""
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)
    if batch > 1:
        return _run_batched(robot, scenario, humans, split, overrides, seeds, batch)
    env, without = _episode_envs(robot, scenario, humans, split, overrides, crowd_cost)
    try:
        return [_run_episode(env, robot, seed, without) for seed in seeds]
    finally:
        env.close()
        if without is not None:
            without.close()


def _run_block_of(scenario: Any, humans: Any, split: str, overrides: dict, seeds: list[int],
                  crowd_cost: bool, batch: int, robot: Any) -> list[metrics.EpisodeRecord]:
    """:func:`_run_block` with the robot passed by keyword (a Ray task's shared object)."""
    return _run_block(robot, scenario, humans, split, overrides, seeds, crowd_cost, batch)


def evaluate(robot: Any, scenario: Any = "complex", humans: Any = None, episodes: int = 100,
             first_seed: int = 0, progress: bool = True, workers: int = 1,
             crowd_cost: bool = False, ray: str | None = None, batch: int | None = None,
             **overrides: Any) -> dict[str, Any]:
    """Run the episodes and summarise them (SPEC section 6); with ``crowd_cost`` the summary
    also holds the robot's cost to the crowd (:func:`crowd_cost_summary`). ``batch``: see
    :func:`run_episodes`."""
    t0 = time.perf_counter()
    records = run_episodes(robot, scenario, humans, episodes, first_seed, progress=progress,
                           workers=workers, crowd_cost=crowd_cost, ray=ray, batch=batch,
                           **overrides)
    s = load_scenario(scenario, **overrides)
    summary = metrics.summarize(records, metrics.step_discount(s.time_step_s, s.robot.v_pref_mps),
                                s.reward.discomfort_dist_m)
    summary.update({"scenario": s.name, "humans": _name(humans or s.crowd.policy),
                    "robot": _name(robot), "robot_visible": s.robot.visible,
                    "obstacles": len(s.obstacles), "wall_nodes": s.robot.wall_nodes,
                    "first_seed": first_seed, "split": "test",
                    "wall_clock_s": time.perf_counter() - t0})
    planning = getattr(getattr(robot, "learner", None), "planning_discomfort", None)
    if planning is not None:
        summary["planning_discomfort"] = planning
    foresight = getattr(getattr(robot, "learner", None), "planning_foresight", None)
    if foresight is not None:
        summary["planning_foresight"] = foresight
    route = getattr(robot, "config", None)
    if getattr(robot, "routed_seeds", None) is not None and route is not None:
        summary["route_recovery"] = dataclasses.asdict(route)
    if crowd_cost:
        summary["crowd_cost"] = crowd_cost_summary([{"humans": r.crowd_cost} for r in records])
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
        *([_planning_line(s["planning_discomfort"])] if s.get("planning_discomfort") else []),
        *([f"  planner foresight {s['planning_foresight']['horizon_s']:g} s,"
           f" weight {s['planning_foresight']['weight']:g}"] if s.get("planning_foresight") else []),
        *([f"  route recovery after {s['route_recovery']['stall_s']:g} s without"
           f" {s['route_recovery']['stall_progress_m']:g} m of progress,"
           f" {s['route_recovery']['margin_m']:g} m clear of standing humans"
           + (f", shield {s['route_recovery']['shield_s']:g} s" if s['route_recovery'].get('shield_s')
              else "")]
          if s.get("route_recovery") else []),
        f"  success        {rate('success')}",
        f"  collision      {rate('collision')}",
        *([f"    with a human     {rate('collision_human')}",
           f"    with an obstacle {rate('collision_obstacle')}"]
          if s.get("obstacles") and "collision_obstacle_rate" in s else []),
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
    cc = s.get("crowd_cost")
    if cc:
        lo, hi = cc["extra_time_to_goal_ci95"]
        plo, phi = cc["extra_path_ci95"]
        lines += [
            f"  cost to the crowd (each seed also run without the robot; {cc['humans_arrived_both']}"
            f" of {cc['humans']} humans reached their goal in both, {cc['censored']} only without it):",
            f"    extra time to goal {_num(cc['extra_time_to_goal_s'], '.3f')} s"
            f" [{_num(lo, '.3f')}, {_num(hi, '.3f')}] per human,"
            f" {_num(100 * cc['delayed_frac'], '.1f')} % of them delayed",
            f"    extra path {_num(cc['extra_path_m'], '.3f')} m [{_num(plo, '.3f')}, {_num(phi, '.3f')}]",
            f"    closest to the robot {cc['min_distance_to_robot_m']:.3f} m (mean over humans),"
            f" robot in personal space {cc['intrusion_steps_per_human']:.2f} steps per human",
        ]
    return "\n".join(lines)


def _planning_line(p: dict[str, float]) -> str:
    return (f"  planned with discomfort weight {p['discomfort']:g} within {p['discomfort_dist_m']:g} m"
            f" (trained with {p['trained_discomfort']:g} within {p['trained_discomfort_dist_m']:g} m)")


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
    walls = all(s.get("obstacles") and "collision_obstacle_rate" in s for s in summaries)
    if walls:
        cols.insert(3, "of which obstacle %")
    cost = all("crowd_cost" in s for s in summaries)
    if cost:
        cols.append("crowd extra time s [95% CI]")
    rows = []
    for s in summaries:
        lo, hi = s["success_ci95"]
        nav = s["navigation_time_s"]
        rows.append([s["humans"], f"{100 * s['success_rate']:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]",
                     f"{100 * s['collision_rate']:.1f}", f"{100 * s['timeout_rate']:.1f}",
                     "n/a" if math.isnan(nav) else f"{nav:.2f}", f"{s['average_return']:.3f}",
                     f"{100 * s['discomfort_frequency']:.2f}", *_social_cells(s.get("social"))])
        if walls:
            rows[-1].insert(3, f"{100 * s['collision_obstacle_rate']:.1f}")
        if cost:
            cc = s["crowd_cost"]
            lo, hi = cc["extra_time_to_goal_ci95"]
            rows[-1].append(f"{_num(cc['extra_time_to_goal_s'], '.3f')} [{_num(lo, '.3f')},"
                            f" {_num(hi, '.3f')}]")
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
