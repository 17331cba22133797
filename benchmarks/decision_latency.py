"""Decision latency of the planning robot: one observation in, one action out (batch of one).

Rerun: ``python benchmarks/decision_latency.py [--checkpoint runs/x/best.pt] [--repeats 2000]``,
``python benchmarks/decision_latency.py --walls`` for the cost of wall nodes,
``python benchmarks/decision_latency.py --recovery [--robot hyp2nav-e128-corridor]`` for the
cost of the planner's foresight and of a route-recovery step.

Prints a JSON list, one record per (model, number of humans): the median and 90th-percentile
wall time of ``D3QNRobot.act(obs)`` — the state predictor, the look-ahead of all 81 actions, the
reward estimator and one Q-network call on the current and look-ahead states, i.e. depth-1,
width-10 planning — on real observations of the scenario, torch limited to ``--threads``:
``median_ms`` with the planner compiled (``D3QNLearner.compile()``, what training uses and
``evaluate --compile`` gives; ``compile_s`` is its one-off compile time), ``eager_median_ms``
without.

Side by side in the same run, ``"implementation": "reference-style"`` times the same model the
way the reference code computes it: attention scores from the materialised pair tensor in plain
torch, and two Q-network calls per decision (current state, then the 10 look-ahead states).
``ratio`` is reference-style over ours (compiled). For scale (from the issue, this kind of machine): the
public Hyp2Nav code needs 12.4 ms per decision at 10 humans (10.1 at 5, 16.4 at 20); the paper
reports 30.6 ms (Hyp²Nav) and 13.4 ms (SafeCrowdNav) on its hardware.

``--walls``: at 10 humans, each model on the open floor (``complex``) and its obstacle-aware
twin (the same model with ``wall_nodes``, default 6) on ``complex`` with the pillars of
:data:`PILLARS` (every observation then holds real wall nodes), timed alternately in one run;
``walls_over_open`` is the ratio of the medians, compiled (``eager_walls_over_open``: eager).

``--recovery``: a shipped obstacle-aware robot (``--robot``) on 200 ``corridor`` observations,
timed alternately in one run: its own decision (eager, batch of one), the decision with
foresight (``evaluate --plan-foresight 0.5:2``), that decision shielded at 0.25 s
(:meth:`crowdnav_mz.agents.route.RouteRecovery.shielded`), and one step of the route it follows when
stalled (:meth:`crowdnav_mz.agents.route.RouteRecovery.route_action`, which plans the route
afresh each step; ``evaluate --route-recovery``); the ratios are over the robot's own decision.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time

import numpy as np
import torch

from crowdnav_mz.agents import networks
from crowdnav_mz.agents.checkpoint import load_robot
from crowdnav_mz.agents.d3qn import D3QNLearner, D3QNRobot
from crowdnav_mz.agents.networks import ModelConfig
from crowdnav_mz.wrappers import RobotEnv

CROWDS = [(5, "simple"), (10, "complex"), (20, "generalization")]
PILLARS = [[[x - 0.4, y - 0.4], [x + 0.4, y - 0.4], [x + 0.4, y + 0.4], [x - 0.4, y + 0.4]]
           for x, y in ((-1.5, -1.5), (1.5, -1.5), (0.0, 0.0), (-1.5, 1.5), (1.5, 1.5), (0.0, 3.0))]
"""Square pillars (0.8 m) on ``complex`` for the ``--walls`` timing."""
MODELS = {"hyp2nav-E2": ModelConfig("hyp2nav", 2, "hyper"),
          "hyp2nav-E128": ModelConfig("hyp2nav", 128, "hyper"),
          "sgd3qn-icm": ModelConfig("sgd3qn", None, "icm")}


def observations(scenario: str, count: int, seed: int = 0, **overrides) -> list[np.ndarray]:
    """Observations from ORCA-crowd episodes with a robot driving straight at its goal."""
    env = RobotEnv(scenario, split="test", **overrides)
    out: list[np.ndarray] = []
    obs, _ = env.reset(seed=seed)
    while len(out) < count:
        out.append(obs)
        obs, _, term, trunc, _ = env.step(1 + 5 * 8 + 4)
        if term or trunc:
            obs, _ = env.reset()
    return out


@torch.inference_mode()
def reference_style_plan(learner: D3QNLearner, obs: torch.Tensor) -> torch.Tensor:
    """Two Q calls per decision, as the reference planner does (same result as ``plan``)."""
    q = learner.q(obs)
    top = q.topk(learner.train_config.planning_width, dim=-1).indices[0]
    hn = learner.predictor(obs).expand(len(top), -1, -1)
    xs = obs.expand(len(top), -1)
    nxt = learner.lookahead.next_observation(xs, top, hn)
    r, done = learner.lookahead.estimate_reward(xs, top, hn)
    score = (r + learner.gamma_bar * (~done) * learner.q(nxt).max(-1).values + q[0, top]) / 2
    return top[score.argmax()]


def timeit(fn, inputs, repeats: int) -> list[float]:
    for x in inputs[:20]:
        fn(x)
    times = []
    for k in range(repeats):
        x = inputs[k % len(inputs)]
        t = time.perf_counter()
        fn(x)
        times.append(time.perf_counter() - t)
    return times


def walls_main(a: argparse.Namespace) -> list[dict]:
    """The ``--walls`` records: open floor against wall nodes at 10 humans, per model."""
    overrides = {"obstacles": [{"vertices": v} for v in PILLARS], "robot__wall_nodes": a.wall_nodes}
    scenes = {"open": observations("complex", 200),
              "walls": observations("complex", 200, **overrides)}
    walls_seen = float(np.mean([o[-7 * a.wall_nodes:][6::7].sum() for o in scenes["walls"]]))
    records = []
    for name, c in MODELS.items():
        learners = {}
        for scene, w in (("open", 0), ("walls", a.wall_nodes)):
            cfg = ModelConfig(**{**c.to_dict(), "wall_nodes": w})
            torch.manual_seed(0)
            eager = D3QNLearner(cfg)
            torch.manual_seed(0)
            compiled = D3QNLearner(cfg)
            compiled.compile()
            learners[scene] = (D3QNRobot(eager, name), D3QNRobot(compiled, name))
        for _, fast in learners.values():
            fast.act(scenes["open" if fast.learner.model_config.wall_nodes == 0 else "walls"][0])
        times = {(scene, kind): [] for scene in learners for kind in ("eager", "compiled")}
        for _ in range(4):                          # alternate, so both see the same machine load
            for scene, (eager, fast) in learners.items():
                times[scene, "eager"] += timeit(eager.act, scenes[scene], a.repeats // 8)
                times[scene, "compiled"] += timeit(fast.act, scenes[scene], a.repeats // 4)
        med = {k: statistics.median(v) for k, v in times.items()}
        rec = {"benchmark": "decision_latency_walls", "model": name, "humans": 10,
               "wall_nodes": a.wall_nodes, "mean_wall_nodes_seen": walls_seen,
               "open_median_ms": 1e3 * med["open", "compiled"],
               "walls_median_ms": 1e3 * med["walls", "compiled"],
               "walls_over_open": med["walls", "compiled"] / med["open", "compiled"],
               "eager_open_median_ms": 1e3 * med["open", "eager"],
               "eager_walls_median_ms": 1e3 * med["walls", "eager"],
               "eager_walls_over_open": med["walls", "eager"] / med["open", "eager"],
               "threads": a.threads, "machine": platform.processor() or platform.machine()}
        records.append(rec)
        print(json.dumps(rec), flush=True)
    return records


def recovery_main(a: argparse.Namespace) -> dict:
    """The ``--recovery`` record (module docstring)."""
    from crowdnav_mz.agents.route import RouteConfig, RouteRecovery

    obs = observations("corridor", 200)
    plain = load_robot(pretrained=a.robot)
    foresight = load_robot(pretrained=a.robot, plan_foresight=(0.5, 2.0))
    route = RouteRecovery(load_robot(pretrained=a.robot, plan_foresight=(0.5, 2.0)),
                          RouteConfig(shield_s=0.25))
    fns = {"plain": plain.act, "foresight": foresight.act,
           "shielded": lambda o: route.shielded(o, foresight.act(o)),
           "route_step": route.route_action}
    times = {k: [] for k in fns}
    for _ in range(4):                              # alternate, so all see the same machine load
        for k, fn in fns.items():
            times[k] += timeit(fn, obs, max(1, a.repeats // (40 if k == "route_step" else 8)))
    med = {k: statistics.median(v) for k, v in times.items()}
    rec = {"benchmark": "decision_latency_recovery", "robot": a.robot, "scenario": "corridor",
           **{f"{k}_median_ms": 1e3 * v for k, v in med.items()},
           "foresight_over_plain": med["foresight"] / med["plain"],
           "shielded_over_plain": med["shielded"] / med["plain"],
           "route_step_over_plain": med["route_step"] / med["plain"],
           "threads": a.threads, "machine": platform.processor() or platform.machine()}
    print(json.dumps(rec), flush=True)
    return rec


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--checkpoint", default=None, help="time this trained robot (default: fresh models)")
    p.add_argument("--repeats", type=int, default=2000)
    p.add_argument("--threads", type=int, default=1, help="torch threads (evaluate's default)")
    p.add_argument("--walls", action="store_true", help="open floor against wall nodes at 10 humans")
    p.add_argument("--wall-nodes", type=int, default=6, help="wall nodes of --walls")
    p.add_argument("--recovery", action="store_true",
                   help="a shipped robot's decision against foresight and a route step")
    p.add_argument("--robot", default="hyp2nav-e128-corridor", help="the robot of --recovery")
    p.add_argument("--out", default=None)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    if a.recovery or a.walls:
        records = recovery_main(a) if a.recovery else walls_main(a)
        if a.out:
            with open(a.out, "w") as f:
                json.dump(records, f, indent=1)
        return
    # (eager, compiled) pairs of the same weights
    if a.checkpoint:
        robot = load_robot(a.checkpoint)
        models = {robot.name: (robot.learner, load_robot(a.checkpoint).learner)}
    else:
        models = {}
        for k, c in MODELS.items():
            torch.manual_seed(0)
            eager = D3QNLearner(c)
            torch.manual_seed(0)
            models[k] = (eager, D3QNLearner(c))
    for _, compiled in models.values():
        compiled.compile()
    records = []
    for n, scenario in CROWDS:
        obs = observations(scenario, 200)
        tensors = [torch.as_tensor(o[None]) for o in obs]
        for name, (learner, compiled) in models.items():
            robot = D3QNRobot(learner, name)
            eager = timeit(robot.act, obs, a.repeats)
            networks.FUSED_ATTENTION = False
            try:
                ref = timeit(lambda x: reference_style_plan(learner, x), tensors, a.repeats // 4)
            finally:
                networks.FUSED_ATTENTION = True
            fast = D3QNRobot(compiled, name)
            t = time.perf_counter()
            fast.act(obs[0])
            compile_s = time.perf_counter() - t
            ours = timeit(fast.act, obs, a.repeats)
            # The three planners choose the same action.
            agree = sum(int(robot.act(o)) == int(reference_style_plan(learner, t)) == int(fast.act(o))
                        for o, t in zip(obs[:50], tensors[:50]))
            rec = {"benchmark": "decision_latency", "model": name, "humans": n,
                   "parameters": learner.parameter_counts()["total"],
                   "median_ms": 1e3 * statistics.median(ours),
                   "p90_ms": 1e3 * float(np.percentile(ours, 90)),
                   "compile_s": compile_s,
                   "eager_median_ms": 1e3 * statistics.median(eager),
                   "reference_style_median_ms": 1e3 * statistics.median(ref),
                   "ratio": statistics.median(ref) / statistics.median(ours),
                   "same_action_of_50": agree, "threads": a.threads,
                   "machine": platform.processor() or platform.machine()}
            records.append(rec)
            print(json.dumps(rec), flush=True)
    if a.out:
        with open(a.out, "w") as f:
            json.dump(records, f, indent=1)


if __name__ == "__main__":
    main()
