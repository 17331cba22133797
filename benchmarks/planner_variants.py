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
  times ``1 − τ/H`` (:meth:`crowdnav_mz.agents.planning.Lookahead.foresight_risk`), ``τ`` the
  time after the step until the robot, keeping the action's velocity, first touches a human
  keeping its predicted velocity (``τ ≥ H``: nothing), and a step that collides ``W`` times the
  collision reward on top (``evaluate --plan-foresight H:W``). A one-step look-ahead sees a
  human walking at a standing or wall-bound robot only once the contact is inside the step;
  this sees it up to ``H`` s ahead. Walls are charged as before, within the step only;
* ``route=S:M[:T]``: the robot wrapped in :class:`crowdnav_mz.agents.route.RouteRecovery`:
  once its distance to the goal has fallen by less than 0.3 m in ``S`` s, it follows a shortest
  route round the walls and the humans, ``M`` m clear of standing ones (a squeeze without the
  margin where nothing wider is free), until it is 1 m closer to the goal (``routed_seeds``:
  the episodes in which the route acted); with ``T``, its planner's action is swapped for the
  safe one of highest Q where it would leave under ``T`` s to a contact with a human (the
  shield). It plays episodes one by one.

Variants combine with ``+`` (``foresight=0.5:2+route=5:0.1``), each kind once.

These are experiments on the planner: the width and depth variants exist in this script only
(foresight and the route are also options of ``evaluate``, ``--plan-foresight H:W`` and
``--route-recovery S:M``), and the episodes default to the ``val`` split so that a variant is
never chosen on test seeds.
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
from crowdnav_mz.agents.route import RouteConfig, RouteRecovery
from crowdnav_mz.files import write_json_atomic
from crowdnav_mz.metrics import wilson_interval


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
        if kind == "route":
            parts = [float(x) for x in value.split(":")]
            if len(parts) not in (2, 3):
                raise ValueError("route=S:M or route=S:M:T")
            route_config(parts)                                # its own checks, named
            return kind, tuple(parts)
        raise ValueError("the kind must be width, depth, margin, foresight or route")
    except ValueError as e:
        raise ValueError(f"planner variant {text!r}: {e}") from None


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


def route_config(values) -> RouteConfig:
    """The route variant's ``S:M[:T]`` as a :class:`crowdnav_mz.agents.route.RouteConfig`."""
    return RouteConfig(**dict(zip(("stall_s", "margin_m", "shield_s"), values)))


def parse_variants(text: str) -> list[tuple[str, tuple]]:
    """A variant or several joined by ``+`` (``foresight=0.5:2+route=5:0.1``), each as
    :func:`parse_variant` reads it; a kind may appear once."""
    parts = [parse_variant(t) for t in text.split("+")]
    kinds = [k for k, _ in parts]
    if len(set(kinds)) != len(kinds):
        raise ValueError(f"planner variant {text!r}: each kind at most once")
    return parts


def robot_for(ref: str, text: str):
    """The robot ``ref`` loaded afresh with every variant of ``text`` (:func:`parse_variants`)."""
    return robot_with(ref, *zip(*parse_variants(text)))


def robot_with(ref: str, kinds, values):
    """The robot ``ref`` loaded afresh and set to plan with the variant ``kinds``/``values``
    (one kind and its values, or tuples of several); with ``route``, wrapped in
    :class:`crowdnav_mz.agents.route.RouteRecovery`."""
    from crowdnav_mz.agents.checkpoint import load_robot_ref

    if isinstance(kinds, str):
        kinds, values = (kinds,), (values,)
    robot = load_robot_ref(ref)
    route = None
    for kind, v in zip(kinds, values):
        if kind == "route":
            route = route_config(v)
        else:
            _apply(robot.learner, kind, v)
    return robot if route is None else RouteRecovery(robot, route)


def _apply(learner, kind: str, values: tuple) -> None:
    """Set ``learner``'s planner to the variant (not ``route``, which wraps the robot)."""
    if kind == "width":
        learner.train_config = dataclasses.replace(learner.train_config, planning_width=values[0])
    elif kind == "foresight":
        learner.set_planning_foresight(*values)
    elif kind == "depth":
        widths = values[1]
        learner.plan_blocks = types.MethodType(lambda self, obs: plan_depth(self, obs, widths),
                                               learner)
    else:
        learner.set_planning_discomfort(*values)


def _rate(k: int, n: int) -> dict[str, float | list[float]]:
    lo, hi = wilson_interval(k, n)
    return {"rate": k / n, "ci95": [lo, hi]}


def measure(ref: str, scenario: str, episodes: int, split: str, variant: str) -> dict:
    """One variant's figures on seeds ``0 … episodes − 1`` of ``split``."""
    from crowdnav_mz.evaluation import run_episodes

    t0 = time.perf_counter()
    robot = robot_for(ref, variant)
    records = run_episodes(robot, scenario, episodes=episodes, split=split, progress=False)
    routed = sorted(getattr(robot, "routed_seeds", []))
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
            "routed_seeds": routed,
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
                   help="width=W, depth=D:W1,…,WD, margin=W:M, foresight=H:W, route=S:M, or"
                        " several joined by + (module docstring)")
    p.add_argument("--out", default=None, help="also write the JSON here")
    a = p.parse_args(argv)
    if a.episodes < 1:
        p.error("--episodes must be >= 1")
    try:
        for v in a.variants:                  # every variant checked before the first episode
            parse_variants(v)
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
