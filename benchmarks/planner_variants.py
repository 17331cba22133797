"""How much of a trained robot's success is its look-ahead? The same networks under other planners.

Rerun: ``python benchmarks/planner_variants.py --robot NAME [--scenario corridor]
[--episodes 400] [--split val] [--variants width=10 width=3 width=20 width=81 depth=2:10,5
depth=2:10,10 margin=0.5:0.2 margin=1:0.2 margin=0.5:0.3 foresight=0.5:2] [--out variants.json]``

A trained D3QN robot (:class:`crowdnav_mz.agents.d3qn.D3QNRobot`) plans at depth 1, width 10:
the ten actions of highest Q are re-scored with the state predictor's next state, the planner's
reward estimate and Q there (:meth:`crowdnav_mz.agents.d3qn.D3QNLearner.plan_blocks`). This
script plays the robot's unchanged networks on the same seeds under each variant of that planner
and prints, per variant, success, collisions with humans and with walls, time-outs (each with its
95 % Wilson interval), the mean time to the goal, the failed seeds and the time-outs in which
the robot was stuck (it ended within 0.5 m of where it was 10 s before), as JSON:

* ``width=W``: re-score the top W actions instead of 10 (1 acts on Q alone; 81 re-scores all);
* ``depth=D:W1,…,WD``: look D steps ahead, re-scoring the top ``W1`` actions at the first step,
  ``W2`` at the second, …; each look-ahead state is valued as the planner values a candidate,
  ``(Q(s, a) + r̂ + γ·V(s'))/2``, with ``V`` at the last level Q's maximum and above it the best
  such score among the next level's candidates (SG-D3QN's recursive value estimate; the state
  predictor moves the humans from each predicted observation). ``depth=1:10`` is the robot's own
  planner, decision for decision;
* ``margin=W:M``: the planner's discomfort charged with weight W within M m of a human
  (``evaluate --plan-discomfort W --plan-discomfort-dist M``);
* ``foresight=H:W``: the planner's reward estimate also charges ``W`` times the collision reward
  times ``1 − τ/H`` (:func:`foresight_risk`), ``τ`` the time after the step until the robot,
  keeping the action's velocity, first touches a human keeping its predicted velocity (``τ ≥
  H``: nothing). A one-step look-ahead sees a human walking at a standing or wall-bound robot
  only once the contact is inside the step; this sees it up to ``H`` s ahead. Walls are charged
  as before, within the step only.

These are experiments on the planner, not options of ``evaluate``: the width, depth and foresight
variants run one by one in this script only, and the episodes default to the ``val`` split so
that a variant is never chosen on test seeds.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
import types
from collections import Counter

import numpy as np
import torch

from crowdnav_mz.agents.d3qn import N_ACTIONS
from crowdnav_mz.agents.networks import split_walls
from crowdnav_mz.files import write_json_atomic
from crowdnav_mz.metrics import wilson_interval
from crowdnav_mz.spaces import H_POS, H_RADIUS_SUM, H_VEL


def parse_variant(text: str) -> tuple[str, tuple]:
    """``width=W`` / ``depth=D:W1,…,WD`` / ``margin=W:M`` / ``foresight=H:W`` as ``(kind,
    values)``; ``ValueError`` names what is wrong."""
    kind, sep, value = text.partition("=")
    try:
        if not sep:
            raise ValueError("expected KIND=VALUE")
        if kind == "width":
            w = int(value)
            if not 1 <= w <= N_ACTIONS:
                raise ValueError(f"the width must be 1 … {N_ACTIONS}")
            return kind, (w,)
        if kind == "depth":
            d, _, ws = value.partition(":")
            depth, widths = int(d), tuple(int(x) for x in ws.split(","))
            if depth < 1 or len(widths) != depth:
                raise ValueError("depth D needs D widths (depth=2:10,5)")
            if not all(1 <= w <= N_ACTIONS for w in widths):
                raise ValueError(f"every width must be 1 … {N_ACTIONS}")
            return kind, (depth, widths)
        if kind == "margin":
            w, _, m = value.partition(":")
            weight, dist = float(w), float(m)
            if not (np.isfinite(weight) and weight >= 0 and np.isfinite(dist) and dist >= 0):
                raise ValueError("the weight and the distance must be finite and >= 0")
            return kind, (weight, dist)
        if kind == "foresight":
            h, _, w = value.partition(":")
            horizon, weight = float(h), float(w)
            if not (np.isfinite(horizon) and horizon > 0):
                raise ValueError("the horizon must be finite and > 0 (s)")
            if not (np.isfinite(weight) and weight >= 0):
                raise ValueError("the weight must be finite and >= 0")
            return kind, (horizon, weight)
        raise ValueError("the kind must be width, depth, margin or foresight")
    except ValueError as e:
        raise ValueError(f"planner variant {text!r}: {e}") from None


def time_to_contact(rel_pos: torch.Tensor, rel_vel: torch.Tensor, reach: torch.Tensor
                    ) -> torch.Tensor:
    """Time ``(...)`` until discs at relative position ``rel_pos`` ``(..., 2)``, moving at relative
    velocity ``rel_vel`` ``(..., 2)``, come within ``reach`` (their radius sum) of each other: 0
    if they already are, ``inf`` if they never will; the torch form of
    :func:`crowdnav_mz.metrics.time_to_collision`."""
    a = (rel_vel * rel_vel).sum(-1)
    b = 2 * (rel_pos * rel_vel).sum(-1)
    c = (rel_pos * rel_pos).sum(-1) - reach * reach
    disc = b * b - 4 * a * c
    tau = (-b - torch.sqrt(disc.clamp_min(0))) / (2 * a).clamp_min(1e-12)
    hit = (a > 0) & (b < 0) & (disc >= 0)
    return torch.where(c <= 0, torch.zeros_like(tau),
                       torch.where(hit, tau, torch.full_like(tau, float("inf"))))


def foresight_risk(lookahead, obs: torch.Tensor, action: torch.Tensor, humans_next: torch.Tensor,
                   horizon_s: float) -> torch.Tensor:
    """``max over humans of clamp(1 − τ/H, 0, 1)`` ``(B,)``: ``τ`` the time after the step until
    the robot, moving on at the action's velocity, and a human, moving on at its velocity in
    ``humans_next``, first touch (the ``foresight`` variant; module docstring)."""
    vel, _, p = lookahead.displacement(obs, action)
    humans = split_walls(obs, lookahead.wall_nodes)[1]
    if not humans.shape[1]:
        return torch.zeros(obs.shape[0], device=obs.device)
    tau = time_to_contact(humans_next[..., H_POS] - p[:, None, :],
                          humans_next[..., H_VEL] - vel[:, None, :], humans[..., H_RADIUS_SUM])
    return torch.clamp(1 - tau / horizon_s, 0.0, 1.0).amax(-1)


def with_foresight(learner, horizon_s: float, weight: float) -> None:
    """Make ``learner``'s planner charge :func:`foresight_risk` (this learner only; episodes that
    the step itself ends are charged as before)."""
    la = learner.lookahead
    plain = la.estimate_reward

    def estimate_reward(obs, action, humans_next):
        r, done = plain(obs, action, humans_next)
        risk = foresight_risk(la, obs, action, humans_next, horizon_s)
        return r + weight * la.w.collision * risk * (~done), done

    la.estimate_reward = estimate_reward


def _scores(learner, obs: torch.Tensor, widths: tuple[int, ...]):
    """The top ``widths[0]`` actions of each observation and their depth-``len(widths)`` scores."""
    b, w = obs.shape[0], widths[0]
    q = learner.q(obs)
    top = q.topk(w, dim=-1).indices                                   # (B, w)
    humans_next = learner.predictor(obs).repeat_interleave(w, 0)
    a = top.reshape(-1)
    obs_a = obs.repeat_interleave(w, 0)
    nxt = learner.lookahead.next_observation(obs_a, a, humans_next)
    r, done = learner.lookahead.estimate_reward(obs_a, a, humans_next)
    if len(widths) == 1:
        v_next = learner.q(nxt).max(-1).values
    else:
        v_next = _scores(learner, nxt, widths[1:])[1].max(-1).values
    score = (r + learner.gamma_bar * (~done) * v_next + q.gather(1, top).reshape(-1)) / 2
    return top, score.reshape(b, w)


def plan_depth(learner, obs: torch.Tensor, widths: tuple[int, ...]) -> torch.Tensor:
    """Planned actions ``(B,)`` looking ``len(widths)`` steps ahead (module docstring)."""
    with torch.inference_mode():
        top, score = _scores(learner, obs, tuple(widths))
        return top.gather(1, score.argmax(-1)[:, None]).squeeze(1)


def robot_with(ref: str, kind: str, values: tuple):
    """The robot ``ref`` loaded afresh and set to plan with the variant."""
    from crowdnav_mz.agents.checkpoint import load_robot_ref

    robot = load_robot_ref(ref)
    learner = robot.learner
    if kind == "width":
        learner.train_config = dataclasses.replace(learner.train_config, planning_width=values[0])
    elif kind == "foresight":
        with_foresight(learner, *values)
    elif kind == "depth":
        widths = values[1]
        learner.plan_blocks = types.MethodType(lambda self, obs: plan_depth(self, obs, widths),
                                               learner)
    else:
        learner.set_planning_discomfort(*values)
    return robot


def _rate(k: int, n: int) -> dict[str, float | list[float]]:
    lo, hi = wilson_interval(k, n)
    return {"rate": k / n, "ci95": [lo, hi]}


def measure(ref: str, scenario: str, episodes: int, split: str, variant: str) -> dict:
    """One variant's figures on seeds ``0 … episodes − 1`` of ``split``."""
    from crowdnav_mz.evaluation import run_episodes

    kind, values = parse_variant(variant)
    t0 = time.perf_counter()
    robot = robot_with(ref, kind, values)
    records = run_episodes(robot, scenario, episodes=episodes, split=split, progress=False)
    events = Counter("wall_collision" if r.event == "collision" and r.collided_with == "obstacle"
                     else r.event for r in records)
    times = [r.time_s for r in records if r.event == "success"]
    return {"variant": variant,
            "success": _rate(events["success"], episodes),
            "human_collision": _rate(events["collision"], episodes),
            "wall_collision": _rate(events["wall_collision"], episodes),
            "timeout": _rate(events["timeout"], episodes),
            "navigation_time_s": float(np.mean(times)) if times else None,
            "failed_seeds": sorted(r.seed for r in records if r.event != "success"),
            "stuck_timeouts": stuck_timeouts(robot, scenario, split,
                                             [r.seed for r in records if r.event == "timeout"]),
            "wall_s": time.perf_counter() - t0}


STUCK_WINDOW_S = 10.0
STUCK_DISTANCE_M = 0.5


def stuck_timeouts(robot, scenario: str, split: str, seeds: list[int]) -> list[int]:
    """The time-out seeds in which the robot ended within :data:`STUCK_DISTANCE_M` of where it
    was :data:`STUCK_WINDOW_S` before the end, however it moved in between (episodes replayed:
    each depends only on its seed)."""
    from crowdnav_mz.evaluation import episode_trajectory

    stalled = []
    for seed in seeds:
        tr = episode_trajectory(robot, scenario, seed=seed, split=split)
        track = tr["positions"][:, 0]
        back = min(len(track) - 1, int(round(STUCK_WINDOW_S / tr["time_step_s"])))
        if np.linalg.norm(track[-1] - track[-back - 1]) < STUCK_DISTANCE_M:
            stalled.append(seed)
    return stalled


DEFAULT_VARIANTS = ("width=10", "width=1", "width=3", "width=20", "width=81", "depth=2:10,5",
                    "depth=2:10,10", "margin=0.5:0.2", "margin=1:0.2", "margin=0.5:0.3")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--robot", required=True, help="a shipped robot's name, a checkpoint or a run")
    p.add_argument("--scenario", default="corridor")
    p.add_argument("--episodes", type=int, default=400, help="seeds 0 … episodes − 1 of --split")
    p.add_argument("--split", default="val", choices=("train", "val", "test"))
    p.add_argument("--variants", nargs="+", default=list(DEFAULT_VARIANTS),
                   help="width=W, depth=D:W1,…,WD, margin=W:M, foresight=H:W (module docstring)")
    p.add_argument("--out", default=None, help="also write the JSON here")
    a = p.parse_args(argv)
    if a.episodes < 1:
        p.error("--episodes must be >= 1")
    try:
        for v in a.variants:                  # every variant checked before the first episode
            parse_variant(v)
    except ValueError as e:
        p.error(str(e))
    result = {"robot": a.robot, "scenario": a.scenario, "split": a.split, "episodes": a.episodes,
              "variants": []}
    for v in a.variants:
        result["variants"].append(measure(a.robot, a.scenario, a.episodes, a.split, v))
        s = result["variants"][-1]["success"]["rate"]
        print(f"{v}: success {s:.3f}", file=sys.stderr, flush=True)
    print(json.dumps(result, indent=2))
    if a.out:
        write_json_atomic(a.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
