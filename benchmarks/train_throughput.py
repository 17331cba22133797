"""Training throughput of the D3QN trainer, and the learning-speed curve of a run.

Rerun:
  ``python benchmarks/train_throughput.py [--scenario complex] [--episodes 40]`` — a fresh, timed
  training run with the reference recipe (50 batches of 100 after every episode, simulated
  transitions, HyperCuriosity) and reports episodes and gradient steps per minute once the
  replay holds a batch, the seconds per episode spent acting (environment + planning) and
  learning, and the hours the full 10,000-episode recipe would take at that rate. Side by side,
  ``update_ms`` is one compiled gradient step as the trainer runs it with ``--threads 2`` (the
  default: compiled, the curiosity and predictor parts on a second thread),
  ``sequential_update_ms`` the same compiled step on one thread (``--threads 1``),
  ``eager_update_ms`` the step uncompiled on one thread, and ``reference_style_update_ms``
  uncompiled with the attention computed the way the reference code does (plain torch,
  materialised pair tensor); ``ratio`` is reference-style over ``update_ms``. The two compiled
  steps are timed in alternating rounds, then the two eager ones, so that a slow spell of the
  machine hits both of a pair.
  ``--device cuda`` runs the same on a GPU (the learner's step, the simulated transitions and
  the curiosity module there; the robot acts there too); run it beside ``--device cpu`` on the
  same machine to compare.
  ``python benchmarks/train_throughput.py --run runs/DIR`` — summarise a finished (or running)
  run: validation success rate and average return against wall-clock minutes, and the minutes
  until the validation success rate first reached 95 %.

Prints JSON. Episodes per minute depend on how long the episodes are (a policy that collides
early has short episodes), so compare runs at the same stage of training.
"""

from __future__ import annotations

import argparse
import csv
import json
import platform
import statistics
import tempfile
import time
from pathlib import Path


def _rows(path: Path) -> list[dict]:
    with open(path) as f:
        return list(csv.DictReader(f))


def summarise_run(run: Path) -> dict:
    cfg = json.loads((run / "config.json").read_text())
    train = _rows(run / "train.csv")
    val = _rows(run / "validation.csv") if (run / "validation.csv").exists() else []
    curve = [{"episode": int(r["episode"]), "minutes": float(r["wall_s"]) / 60,
              "success_rate": float(r["success_rate"]), "average_return": float(r["average_return"])}
             for r in val]
    reach = next((c for c in curve if c["success_rate"] >= 0.95), None)
    learned = [r for r in train if r["td"] not in ("", "nan")]
    timed = bool(learned) and "act_s" in learned[0]      # runs from before the timing columns lack them
    return {"benchmark": "learning_curve", "run": str(run), "label": cfg.get("label"),
            "scenario": cfg["options"]["scenario"], "episodes": len(train),
            "wall_minutes": float(train[-1]["wall_s"]) / 60 if train else 0.0,
            "mean_act_s_per_episode": statistics.fmean(float(r["act_s"]) for r in learned) if timed else None,
            "mean_learn_s_per_episode": statistics.fmean(float(r["learn_s"]) for r in learned) if timed else None,
            "validation": curve,
            "minutes_to_95pct_validation_success": reach["minutes"] if reach else None,
            "episode_at_95pct": reach["episode"] if reach else None}


def time_updates(scenario: str, threads: int, n: int = 20, rounds: int = 3,
                 device: str = "cpu") -> tuple[float, ...]:
    """Median ms of one gradient step: compiled as the trainer runs it with ``threads``,
    compiled on one thread, eager with the fused attention kernels, and eager with the
    reference-style torch attention, all on ``device`` (on a GPU the "fused" attention is its
    plain-torch device path, so the last two are the same arithmetic)."""
    import numpy as np
    import torch

    from crowdnav_mz.agents import networks
    from crowdnav_mz.agents.d3qn import D3QNLearner, ReplayBuffer
    from crowdnav_mz.spaces import N_ACTIONS
    from crowdnav_mz.wrappers import RobotEnv

    env = RobotEnv(scenario, split="train")
    buf = ReplayBuffer(5000, env.observation_space.shape[0])
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    while buf.size < 2000:
        a = int(rng.integers(N_ACTIONS))
        nxt, r, term, trunc, _ = env.step(a)
        buf.add(obs, a, r, term, nxt)
        obs = nxt if not (term or trunc) else env.reset()[0]
    torch.set_num_threads(max(1, threads // 2))         # as the trainer sets it
    learners = []
    for compiled, parallel in ((True, threads >= 2), (True, False), (False, False)):
        torch.manual_seed(0)
        learner = D3QNLearner(device=device)
        learner.parallel = parallel and learner.device.type == "cpu"
        if compiled:
            learner.compile()
        learner.update(buf.sample(rng, 100))          # compiles
        learners.append(learner)
    variants = ((learners[0], True), (learners[1], True), (learners[2], True), (learners[2], False))
    times: list[list[float]] = [[] for _ in variants]
    # The compiled pair first, then the eager pair: the eager step's numba kernels leave their
    # worker threads spinning for a while, which slowed whatever was timed next by up to 1.7x.
    for group in ((0, 1), (2, 3)):
        for _ in range(rounds):
            for i in group:
                learner, fused = variants[i]
                networks.FUSED_ATTENTION = fused
                try:
                    for k in range(n + 3):
                        batch = buf.sample(rng, 100)
                        t = time.perf_counter()
                        learner.update(batch)
                        if k >= 3:
                            times[i].append(time.perf_counter() - t)
                finally:
                    networks.FUSED_ATTENTION = True
    return tuple(1e3 * statistics.median(t) for t in times)


def timed_run(scenario: str, episodes: int, threads: int, device: str = "cpu") -> dict:
    from crowdnav_mz.robot_training import Options, train

    with tempfile.TemporaryDirectory() as d:
        o = Options(scenario=scenario, episodes=episodes, out=str(Path(d) / "run"),
                    validate_every=10 ** 9, val_episodes=1, checkpoint_every=10 ** 9,
                    progress=False, threads=threads, device=device)
        train(o)
        rows = _rows(Path(d) / "run" / "train.csv")
    learned = [r for r in rows if r["td"] not in ("", "nan")]
    # the first learning episode (and the first decision) include torch.compile's one-off compile
    compile_s = float(learned[0]["learn_s"]) + float(rows[0]["act_s"])
    learned = learned[1:]
    act = sum(float(r["act_s"]) for r in learned)
    learn = sum(float(r["learn_s"]) for r in learned)
    minutes = (act + learn) / 60
    steps = int(learned[-1]["updates"]) - int(learned[0]["updates"]) + int(o.batches_per_episode)
    per_episode = (act + learn) / len(learned)
    return {"episodes_timed": len(learned), "compile_s": compile_s, "episodes_per_min": len(learned) / minutes,
            "gradient_steps_per_min": steps / minutes,
            "act_s_per_episode": act / len(learned), "learn_s_per_episode": learn / len(learned),
            "mean_episode_steps": statistics.fmean(int(r["steps"]) for r in learned),
            "projected_hours_for_10000_episodes": 10_000 * per_episode / 3600}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scenario", default="complex")
    p.add_argument("--episodes", type=int, default=40)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--device", default="cpu", help="where the learner computes: cpu, cuda, cuda:N"
                   " or auto (run it once per device, on the same machine, to compare them)")
    p.add_argument("--run", default=None, help="summarise this run directory instead of timing")
    a = p.parse_args()
    if a.run:
        print(json.dumps(summarise_run(Path(a.run)), indent=1))
        return
    import os

    import torch

    from crowdnav_mz.agents.device import resolve_device

    device = resolve_device(a.device)
    ours, sequential, eager, ref = time_updates(a.scenario, a.threads, device=str(device))
    rec = {"benchmark": "train_throughput", "scenario": a.scenario, "recipe": "hyp2nav E=2 hyper",
           "update_ms": ours, "sequential_update_ms": sequential, "eager_update_ms": eager,
           "reference_style_update_ms": ref, "ratio": ref / ours,
           **timed_run(a.scenario, a.episodes, a.threads, str(device)), "threads": a.threads,
           "device": str(device),
           "gpu": torch.cuda.get_device_name(device) if device.type == "cuda" else None,
           "cpu_cores": os.cpu_count(), "machine": platform.processor() or platform.machine()}
    print(json.dumps(rec, indent=1))


if __name__ == "__main__":
    main()
