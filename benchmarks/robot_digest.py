"""Fingerprints of the shipped robots' decisions: one SHA-256 per (scenario, robot) over its Q
values, state-predictor outputs and planned actions on fixed observations.

Rerun: ``python benchmarks/robot_digest.py [--out digest.json]``, here and on another commit
(equal digests: the robots compute the same numbers, bit for bit). The observations come from
test-split seeds 0–2 of each open-floor scenario, the robot driving straight at speed 3/5 among
ORCA humans; one torch thread. Only open-floor robots are fingerprinted (the curiosity module is
left out: shipped robots do not store it).
"""

from __future__ import annotations

import argparse
import hashlib
import json

import numpy as np
import torch

from crowdnav_mz.agents import shipped
from crowdnav_mz.agents.checkpoint import load_robot
from crowdnav_mz.wrappers import RobotEnv

SCENARIOS = ("simple", "complex", "generalization")


def observations(scenario: str) -> list[np.ndarray]:
    env = RobotEnv(scenario, split="test")
    out = []
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        for _ in range(40):
            out.append(obs)
            obs, _, term, trunc, _ = env.step(1 + 5 * 8 + 2)
            if term or trunc:
                break
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default=None)
    a = p.parse_args()
    torch.set_num_threads(1)
    robots = {n: load_robot(pretrained=n) for n in shipped.available()}
    robots = {n: r for n, r in robots.items() if r.learner.model_config.wall_nodes == 0}
    digests = {}
    for scenario in SCENARIOS:
        obs = observations(scenario)
        x = torch.as_tensor(np.array(obs))
        for name, robot in robots.items():
            with torch.no_grad():
                q = robot.learner.q(x).numpy()
                pred = robot.learner.predictor(x).numpy()
            acts = np.array([robot.act(o) for o in obs])
            digests[f"{scenario}/{name}"] = hashlib.sha256(
                q.tobytes() + pred.tobytes() + acts.tobytes()).hexdigest()
    text = json.dumps(digests, indent=1)
    print(text)
    if a.out:
        with open(a.out, "w") as f:
            f.write(text)


if __name__ == "__main__":
    main()
