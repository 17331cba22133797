"""Fingerprints of whole episodes: one SHA-256 per (scenario, crowd, kinematics) over every step's
observations (their float32 bytes), rewards, terminations, truncations and infos.

Rerun: ``python benchmarks/episode_digest.py [--out digest.json]``, here and on another commit
(or machine); equal digests mean the env ran the same episodes step for step, bit for bit. The
robot acts at random from a fixed generator (a discrete action, or a velocity in
``[-0.5, 0.5]²`` for the velocity kinematics), the crowd model acts on the stacked human
observations, test-split seeds ``0 … episodes-1``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

import numpy as np

import crowdnav_mz
from crowdnav_mz import policies

CASES = [("simple", "orca", 10, {}), ("complex", "orca", 10, {}), ("complex", "social_force", 8, {}),
         ("complex", "learned", 8, {}), ("generalization", "linear", 5, {}),
         ("corridor", "orca", 5, {}), ("doorway", "orca", 5, {}), ("complex_square", "orca", 5, {}),
         ("complex", "orca", 5, {"robot__kinematics": "holonomic"}),
         ("complex", "orca", 5, {"robot__kinematics": "velocity", "robot__visible": True})]


def digest(scenario: str, crowd: str, episodes: int, **overrides) -> dict:
    env = crowdnav_mz.parallel_env(scenario, split="test", **overrides)
    model = policies.make(crowd)
    model.bind(env.crowd_spec())
    h, steps = hashlib.sha256(), 0
    rng = np.random.default_rng(7)
    discrete = hasattr(env.action_space("robot_0"), "n")
    for seed in range(episodes):
        obs, _ = env.reset(seed=seed)
        model.reset(seed)
        while env.agents:
            v = model.act(np.stack([obs[a] for a in env.human_agents]))
            actions = dict(zip(env.human_agents, v))
            actions["robot_0"] = (int(rng.integers(env.action_space("robot_0").n)) if discrete
                                  else rng.uniform(-0.5, 0.5, 2).astype(np.float32))
            obs, rew, term, trunc, infos = env.step(actions)
            for a in sorted(obs):
                h.update(np.ascontiguousarray(obs[a]).tobytes())
            h.update(json.dumps({a: [rew[a], term[a], trunc[a]] for a in sorted(rew)}).encode())
            h.update(json.dumps(infos, sort_keys=True, default=str).encode())
            steps += 1
    return {"scenario": scenario, "crowd": crowd, "overrides": overrides, "episodes": episodes,
            "steps": steps, "sha256": h.hexdigest()}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default=None, help="also write the JSON here")
    a = p.parse_args()
    text = json.dumps([digest(s, c, n, **o) for s, c, n, o in CASES], indent=1)
    print(text)
    if a.out:
        Path(a.out).write_text(text)


if __name__ == "__main__":
    main()
