"""The same test episodes on every machine: stored trajectories, replayed.

``data/pinned_episodes.json`` holds a few test episodes of the paper's ``complex`` scenario (and
one ``corridor`` episode, for the obstacle code) as this suite plays them: every agent's position
after every step and the robot's actions, for the ORCA robot among ORCA, social-force and learned
crowds and for the shipped ``hyp2nav-e2-complex`` robot among ORCA humans. The test replays them
and compares positions to 1e-9 m and events and actions exactly.

Why a tolerance, and why this one: on one machine the replay is bit-identical. Across x86-64
CPUs it need not be, because glibc picks FMA variants of some of its maths functions on CPUs
that have FMA and numpy dispatches its vector loops by CPU. Emulating other CPUs on the one these
episodes were recorded on (numba compiled for a generic and for a Haswell CPU, numpy without its
AVX-512 and AVX2 loops, OpenBLAS with its Prescott to Haswell kernels, glibc without its FMA and
AVX2 variants, torch's ATen at its default and AVX2 levels with oneDNN and MKL held to SSE4),
these episodes passed, and 30 test episodes of each of the five kinds moved by at most 1.3e-15 m
(corridor; 4.4e-16 m on open floors), with the same events and actions
(``python benchmarks/cross_cpu.py`` measures it). The learned crowd, whose
forward pass is numba code summing in a fixed order
(:func:`crowdnav_mz.policies.learned.actor_mean`), and the shipped robot did not move at all.
1e-9 m is a million times that, and far below anything that changes what happens in an episode.

Regenerate (only after a change that is meant to change the episodes, and say so in the commit):
``python tests/test_pinned_episodes.py``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).parent / "data" / "pinned_episodes.json"
CASES = [("orca", "orca", "complex", 0), ("orca", "orca", "complex", 3),
         ("orca", "social_force", "complex", 0), ("orca", "learned", "complex", 0),
         ("orca", "learned", "complex", 1), ("hyp2nav-e2-complex", "orca", "complex", 0),
         ("orca", "orca", "corridor", 7)]
"""(robot, crowd, scenario, test seed): the ORCA robot or a shipped robot by name."""
TOLERANCE_M = 1e-9


def _key(case) -> str:
    return "{}|{}|{}|{}".format(*case)


def play(robot_name: str, crowd: str, scenario: str, seed: int) -> dict:
    """One test episode (:func:`crowdnav_mz.evaluate.episode_trajectory`) as JSON data."""
    import torch

    from crowdnav_mz import pretrained
    from crowdnav_mz.evaluate import episode_trajectory, make_robot

    torch.set_num_threads(1)
    robot = make_robot("orca") if robot_name == "orca" else pretrained.load(robot_name)
    ep = episode_trajectory(robot, scenario, crowd, seed)
    return {"positions": ep["positions"].tolist(),
            "actions": [np.asarray(a).tolist() for a in ep["actions"]], "event": ep["event"]}


@pytest.fixture(scope="module")
def pinned() -> dict:
    return json.loads(DATA.read_text())


@pytest.mark.parametrize("case", CASES, ids=_key)
def test_a_pinned_episode_replays(pinned, case):
    want, got = pinned[_key(case)], play(*case)
    assert got["event"] == want["event"]
    assert len(got["positions"]) == len(want["positions"])
    gap = np.abs(np.array(got["positions"]) - np.array(want["positions"])).max()
    assert gap <= TOLERANCE_M, f"{_key(case)}: positions {gap:.3g} m from the stored episode"
    if isinstance(want["actions"][0], int):           # discrete actions must match exactly
        assert got["actions"] == want["actions"]
    else:
        assert np.abs(np.array(got["actions"]) - np.array(want["actions"])).max() <= TOLERANCE_M


def test_the_pinned_episodes_cover_what_they_claim(pinned):
    """Every case is stored and the episodes are not trivial (both outcomes, real motion)."""
    assert set(pinned) == {_key(c) for c in CASES}
    events = {pinned[_key(c)]["event"] for c in CASES}
    assert {"success", "collision"} <= events
    assert all(len(pinned[_key(c)]["positions"]) > 10 for c in CASES)


if __name__ == "__main__":
    DATA.write_text(json.dumps({_key(c): play(*c) for c in CASES}, separators=(",", ":")) + "\n")
    print(f"wrote {DATA}", file=sys.stderr)
