"""Evaluation metrics of SPEC section 6, computed from per-episode records.

* success, collision and timeout rates (they sum to 1), each with a 95 % Wilson interval; the
  collision rate also split into collisions with a human and with an obstacle
  (``collision_human_rate``, ``collision_obstacle_rate``, when every collision's record says
  what was hit);
* navigation time: mean time of the successful episodes;
* average return: for each episode the mean over its steps ``t`` of
  ``G_t = Σ_k γ̄^k r_{t+k}`` with ``γ̄ = γ^(dt·v_pref)`` (γ = 0.9 per second), then the mean over
  episodes. As the reference evaluation does, a timed-out episode's last reward is lowered by
  ``TIMEOUT_PENALTY`` before the returns are computed (the environment's own reward has no
  timeout term);
* discomfort: the fraction of steps on which the closest surface distance to a human during the
  step was below ``discomfort_dist_m`` (0.2 m), and the mean of that distance over those steps.

Social-navigation metrics of Francis et al. (2023), per episode (:func:`social_metrics`, kept in
each :class:`EpisodeRecord`) and aggregated by :func:`summarize`:

* ``path_length_m`` — length of the robot's path (sum of its step displacements); aggregated over
  successful episodes;
* ``time_to_goal_s`` — the episode's time if it succeeded (else NaN); the aggregate is the
  navigation time above;
* ``min_distance_to_human_m`` — the smallest surface distance (centre distance minus both radii)
  to any human during the episode, closest approach within each step included (negative: a
  collision); aggregated as the mean over episodes;
* ``personal_space_frac`` — fraction of the episode's steps on which that distance came below
  ``PERSONAL_SPACE_M`` (0.45 m, the intimate zone), measured during the step;
* ``mean_abs_jerk`` (m/s³) — mean norm of the robot's jerk, third finite difference of its
  positions at the time step (the robot starts at rest: the velocity before the first step is 0);
* ``min_ttc_s`` — the smallest time to collision with any human over the episode's states
  (after each step; both moving on at their velocities of that step; 0 when overlapping, ``inf``
  when never on a collision course); aggregated as the median over episodes (it is often ``inf``)
  and the fraction of episodes with a time to collision below ``TTC_ALERT_S`` (1 s).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, Sequence

import numpy as np

GAMMA_PER_SECOND = 0.9
TIMEOUT_PENALTY = -0.25
EVENTS = ("success", "collision", "timeout")
PERSONAL_SPACE_M = 0.45
TTC_ALERT_S = 1.0
COLLIDED_WITH = ("human", "obstacle")
"""What a robot's collision was with (:attr:`EpisodeRecord.collided_with`); summaries split the
collision rate into ``collision_human_rate`` and ``collision_obstacle_rate`` by it."""
SOCIAL_KEYS = ("path_length_m", "time_to_goal_s", "min_distance_to_human_m",
               "personal_space_frac", "mean_abs_jerk", "min_ttc_s")


@dataclass
class EpisodeRecord:
    """What one evaluation episode contributes to the metrics."""

    seed: int
    event: str
    time_s: float
    rewards: list[float] = field(default_factory=list)
    min_distances_m: list[float] = field(default_factory=list)
    social: dict[str, float] = field(default_factory=dict)
    """:func:`social_metrics` of the episode (empty when not recorded)."""
    crowd_cost: list[dict[str, Any]] | None = None
    """Per human, the robot's cost to it (:func:`crowdnav_mz.evaluation.crowd_cost`), when
    measured."""
    collided_with: str | None = None
    """For a collision, what the robot hit: ``"human"`` or ``"obstacle"`` (``None`` otherwise,
    and in records from before it was kept)."""

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        for key in ("crowd_cost", "collided_with"):
            if d[key] is None:
                del d[key]
        return d


def time_to_collision(rel_pos: np.ndarray, rel_vel: np.ndarray, radius_sum: np.ndarray) -> np.ndarray:
    """Time until two discs at relative position ``rel_pos`` (..., 2) moving at relative velocity
    ``rel_vel`` first touch (surface distance 0): ``0`` if they overlap now, ``inf`` if they never
    will. Solves ``|p + v·τ| = R`` for the smallest ``τ ≥ 0``."""
    p = np.asarray(rel_pos, dtype=np.float64)
    v = np.asarray(rel_vel, dtype=np.float64)
    R = np.asarray(radius_sum, dtype=np.float64)
    a = (v * v).sum(-1)
    b = 2.0 * (p * v).sum(-1)
    c = (p * p).sum(-1) - R * R
    disc = b * b - 4.0 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        tau = (-b - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * a)
    hit = (a > 0) & (b < 0) & (disc >= 0)
    return np.where(c <= 0, 0.0, np.where(hit, tau, np.inf))


def social_metrics(robot_pos: np.ndarray, robot_vel: np.ndarray, human_pos: np.ndarray,
                   human_vel: np.ndarray, radius_sum: np.ndarray, min_distances_m: Sequence[float],
                   dt: float, event: str, time_s: float) -> dict[str, float]:
    """The per-episode metrics of Francis et al. (module docstring) from the states before the
    first step and after each step: ``robot_pos``/``robot_vel`` ``(T+1, 2)``,
    ``human_pos``/``human_vel`` ``(T+1, n, 2)``, ``radius_sum`` ``(n,)`` (robot's + each
    human's), and the closest surface distance to a human during each step (``T`` values)."""
    rp = np.asarray(robot_pos, dtype=np.float64)
    T = rp.shape[0] - 1
    if T < 1:
        raise ValueError("social_metrics needs at least one step")
    d = np.asarray(min_distances_m, dtype=np.float64)
    if d.shape != (T,):
        raise ValueError(f"min_distances_m has {d.size} values for {T} steps")
    path = float(np.hypot(*np.diff(rp, axis=0).T).sum())
    # Velocities of the steps (finite differences), the rest state before the first one.
    vel = np.vstack([np.zeros((1, 2)), np.diff(rp, axis=0) / dt])
    jerk = np.diff(vel, n=2, axis=0) / (dt * dt)
    hp = np.asarray(human_pos, dtype=np.float64)
    if hp.shape[1]:
        ttc = time_to_collision(hp - rp[:, None], np.asarray(human_vel) - np.asarray(robot_vel)[:, None],
                                np.broadcast_to(radius_sum, hp.shape[:2]))
        min_ttc = float(ttc[1:].min())
    else:
        min_ttc = math.inf
    return {"path_length_m": path,
            "time_to_goal_s": float(time_s) if event == "success" else math.nan,
            "min_distance_to_human_m": float(d.min()),
            "personal_space_frac": float((d < PERSONAL_SPACE_M).mean()),
            "mean_abs_jerk": float(np.hypot(*jerk.T).mean()) if len(jerk) else 0.0,
            "min_ttc_s": min_ttc}


STOPPED_SPEED_MPS = 0.05
"""Below this speed over the last step the robot counts as standing (:func:`collision_geometry`)."""


def collision_geometry(positions: np.ndarray, radii: np.ndarray, time_step_s: float) -> dict[str, Any]:
    """How the last step of an episode brought the robot and a human together: the anatomy of a
    robot–human collision, from the positions of every agent (robot first) at the step's start
    and end, ``positions`` ``(≥ 2, 1 + n, 2)`` (only the last two rows are read), ``radii``
    ``(1 + n,)`` and the step's length.

    The human is the one whose closest surface distance to the robot during the step, under
    linear motion at the step's displacements (the environment's collision rule), is smallest.
    With ``u`` the unit vector from the robot to that human at the step's start and ``v_R``,
    ``v_H`` the step's velocities, the returned dict holds:

    * ``human``: the human's index (0 = the first human), ``surface_gap_m``: that closest
      distance (negative: the discs overlapped);
    * ``robot_speed_mps``, ``human_speed_mps``;
    * ``bearing_deg``: the angle between the robot's direction of travel and ``u`` (0 = dead
      ahead, 180 = right behind), ``None`` when the robot moved slower than
      :data:`STOPPED_SPEED_MPS`; ``where``: ``"ahead"`` (below 60°), ``"beside"`` (60–120°),
      ``"behind"`` (above 120°) or ``"standing"``;
    * ``closing_speed_mps``: how fast the centres approached, ``v_R·u − v_H·u``, and
      ``human_share``: the human's part of it, ``−v_H·u`` over the sum of both parts counted
      where positive (1: the human walked into a robot that was not moving towards it; 0: the
      robot drove into a human who was not coming; ``None`` when neither approached).

    ``ValueError`` for arrays of the wrong shape or a scene without humans.
    """
    pos = np.asarray(positions, dtype=np.float64)
    r = np.asarray(radii, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[0] < 2 or pos.shape[2] != 2:
        raise ValueError(f"positions must be (steps + 1 >= 2, agents, 2), got shape {pos.shape}")
    if pos.shape[1] < 2:
        raise ValueError("collision_geometry needs the robot and at least one human")
    if r.shape != (pos.shape[1],):
        raise ValueError(f"radii must be one per agent ({pos.shape[1]}), got shape {r.shape}")
    if not time_step_s > 0:
        raise ValueError(f"time_step_s must be positive, got {time_step_s!r}")
    start, end = pos[-2], pos[-1]
    vel = (end - start) / time_step_s
    dp = start[1:] - start[0]
    dv = vel[1:] - vel[0]
    from crowdnav_mz._kernels import closest_approach   # the environment's formula

    gaps = np.array([closest_approach(*dp[j], *dv[j], time_step_s) for j in range(len(dp))]) \
        - r[0] - r[1:]
    i = int(np.argmin(gaps))
    dist = float(np.hypot(*dp[i]))
    u = dp[i] / dist if dist > 0 else np.zeros(2)
    v_robot, v_human = vel[0], vel[1 + i]
    robot_speed = float(np.hypot(*v_robot))
    robot_part, human_part = float(v_robot @ u), float(-(v_human @ u))
    if robot_speed < STOPPED_SPEED_MPS:
        bearing, where = None, "standing"
    else:
        bearing = math.degrees(math.acos(max(-1.0, min(1.0, robot_part / robot_speed))))
        where = "ahead" if bearing < 60 else "beside" if bearing <= 120 else "behind"
    total = max(robot_part, 0.0) + max(human_part, 0.0)
    return {"human": i, "surface_gap_m": float(gaps[i]), "robot_speed_mps": robot_speed,
            "human_speed_mps": float(np.hypot(*v_human)), "bearing_deg": bearing, "where": where,
            "closing_speed_mps": robot_part + human_part,
            "human_share": max(human_part, 0.0) / total if total > 0 else None}


def discounted_returns(rewards: Sequence[float], gamma: float) -> np.ndarray:
    """``G_t = Σ_k γ^k r_{t+k}`` for every step ``t`` (a backward recursion)."""
    out = np.zeros(len(rewards))
    acc = 0.0
    for t in range(len(rewards) - 1, -1, -1):
        acc = rewards[t] + gamma * acc
        out[t] = acc
    return out


def average_return(rewards: Sequence[float], event: str, gamma: float) -> float:
    """The episode's mean over its steps of ``G_t`` (timeout penalty on the last step)."""
    if not len(rewards):
        return 0.0
    r = list(map(float, rewards))
    if event == "timeout":
        r[-1] += TIMEOUT_PENALTY
    return float(discounted_returns(r, gamma).mean())


def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``k / n`` (``scipy.stats.binomtest``);
    NaNs when ``n`` is 0."""
    if n <= 0:
        return (math.nan, math.nan)
    from scipy.stats import binomtest

    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="wilson")
    return (float(ci.low), float(ci.high))


def step_discount(time_step_s: float, v_pref: float = 1.0, gamma: float = GAMMA_PER_SECOND) -> float:
    """The per-step discount ``γ^(dt·v_pref)`` of the reference (0.9^0.25 for the benchmark)."""
    return gamma ** (time_step_s * v_pref)


def summarize(records: Sequence[EpisodeRecord], gamma_step: float,
              discomfort_dist_m: float = 0.2) -> dict[str, Any]:
    """Aggregate episode records into the metrics of SPEC section 6."""
    n = len(records)
    if n == 0:
        raise ValueError("no episodes to summarize")
    unknown = {r.event for r in records} - set(EVENTS)
    if unknown:
        raise ValueError(f"episodes with unfinished or unknown events: {sorted(unknown)}")
    out: dict[str, Any] = {"episodes": n}
    for ev in EVENTS:
        k = sum(r.event == ev for r in records)
        lo, hi = wilson_interval(k, n)
        out[f"{ev}_rate"] = k / n
        out[f"{ev}_ci95"] = [lo, hi]
    if all(r.collided_with is not None for r in records if r.event == "collision"):
        for what in COLLIDED_WITH:
            k = sum(r.collided_with == what for r in records)
            out[f"collision_{what}_rate"] = k / n
            out[f"collision_{what}_ci95"] = list(wilson_interval(k, n))
    times = [r.time_s for r in records if r.event == "success"]
    out["navigation_time_s"] = float(np.mean(times)) if times else math.nan
    out["average_return"] = float(np.mean([average_return(r.rewards, r.event, gamma_step)
                                            for r in records]))
    dists = np.concatenate([np.asarray(r.min_distances_m, dtype=float) for r in records])
    close = dists < discomfort_dist_m
    out["total_steps"] = int(dists.size)
    out["discomfort_frequency"] = float(close.mean()) if dists.size else math.nan
    out["discomfort_mean_min_distance_m"] = float(dists[close].mean()) if close.any() else math.nan
    social = [r.social for r in records if r.social]
    if social:
        ok = [r.social for r in records if r.social and r.event == "success"]
        ttc = np.array([x["min_ttc_s"] for x in social])
        out["social"] = {
            "episodes": len(social),
            "path_length_m": float(np.mean([x["path_length_m"] for x in ok])) if ok else math.nan,
            "min_distance_to_human_m": float(np.mean([x["min_distance_to_human_m"] for x in social])),
            "personal_space_frac": float(np.mean([x["personal_space_frac"] for x in social])),
            "mean_abs_jerk": float(np.mean([x["mean_abs_jerk"] for x in social])),
            "median_min_ttc_s": float(np.median(ttc)),
            "ttc_below_1s_frac": float((ttc < TTC_ALERT_S).mean()),
        }
    return out
