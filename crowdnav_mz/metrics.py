"""Evaluation metrics of SPEC section 6, computed from per-episode records.

* success, collision and timeout rates (they sum to 1), each with a 95 % Wilson interval;
* navigation time: mean time of the successful episodes;
* average return: for each episode the mean over its steps ``t`` of
  ``G_t = Σ_k γ̄^k r_{t+k}`` with ``γ̄ = γ^(dt·v_pref)`` (γ = 0.9 per second), then the mean over
  episodes. As the reference evaluation does, a timed-out episode's last reward is lowered by
  ``TIMEOUT_PENALTY`` before the returns are computed (the environment's own reward has no
  timeout term);
* discomfort: the fraction of steps on which the closest surface distance to a human during the
  step was below ``discomfort_dist_m`` (0.2 m), and the mean of that distance over those steps.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, Sequence

import numpy as np

GAMMA_PER_SECOND = 0.9
TIMEOUT_PENALTY = -0.25
EVENTS = ("success", "collision", "timeout")


@dataclass
class EpisodeRecord:
    """What one evaluation episode contributes to the metrics."""

    seed: int
    event: str
    time_s: float
    rewards: list[float] = field(default_factory=list)
    min_distances_m: list[float] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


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


def wilson_interval(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """95 % Wilson score interval of a binomial proportion ``k / n``."""
    if n <= 0:
        return (math.nan, math.nan)
    p = k / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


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
    times = [r.time_s for r in records if r.event == "success"]
    out["navigation_time_s"] = float(np.mean(times)) if times else math.nan
    out["average_return"] = float(np.mean([average_return(r.rewards, r.event, gamma_step)
                                            for r in records]))
    dists = np.concatenate([np.asarray(r.min_distances_m, dtype=float) for r in records])
    close = dists < discomfort_dist_m
    out["total_steps"] = int(dists.size)
    out["discomfort_frequency"] = float(close.mean()) if dists.size else math.nan
    out["discomfort_mean_min_distance_m"] = float(dists[close].mean()) if close.any() else math.nan
    return out
