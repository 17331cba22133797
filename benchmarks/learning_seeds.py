"""The empty-floor learning test's run over many training seeds: what its assertion rests on.

Rerun: ``python benchmarks/learning_seeds.py [--seeds 0-19] [--jobs 2] [--timeouts terminal]
[--episodes 60] [--batches-per-episode 20] [--out results.json]`` (about 20 s per seed and core
at the test's recipe).

``tests/test_train.py::test_learning_on_an_empty_floor_brings_the_greedy_robot_to_its_goal``
trains one seed of ``EMPTY_FLOOR_RECIPE`` (60 ε-greedy episodes, no humans) and asks that the
greedy robot come within 0.5 m of its goal within 10 s. A learning test must hold on any machine,
where the same seed is another training run, so the property has to hold for every seed, not for
one: this trains the same recipe (with one torch thread per run) for each seed and prints a JSON
list, per seed the greedy robot's closest distance to its goal, when it first came within 0.5 m
and how its validation episode ended, then a summary line. ``--timeouts truncate`` runs the
recipe with the trainer's default time-outs instead, and ``--episodes`` /
``--batches-per-episode`` a longer run of it, for comparison.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

TESTS = Path(__file__).resolve().parent.parent / "tests"


def _seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out += list(range(int(lo), int(hi or lo) + 1))
    return out


def _one(seed: int, changes: dict, tmp: str) -> dict:
    sys.path.insert(0, str(TESTS))
    import test_train as t
    import torch

    torch.set_num_threads(1)
    t.EMPTY_FLOOR_RECIPE.update(changes)
    if "episodes" in changes:                    # validate and checkpoint at the end, as the test
        t.EMPTY_FLOOR_RECIPE.update(validate_every=changes["episodes"],
                                    checkpoint_every=changes["episodes"])
    scenario = Path(tmp) / "open_floor.toml"
    scenario.write_text(t.NO_HUMANS)
    closest, arrival_s, event = t.empty_floor_run(scenario, Path(tmp) / f"seed{seed}", seed)
    return {"seed": seed, "closest_m": closest, "within_0.5_m_at_s": arrival_s, "event": event}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seeds", default="0-19", help="training seeds, e.g. 0-19 or 0,3,5-7")
    p.add_argument("--jobs", type=int, default=2, help="runs side by side (one core each)")
    p.add_argument("--timeouts", default="terminal", choices=["terminal", "truncate"])
    p.add_argument("--episodes", type=int, default=None, help="training episodes (the test: 60)")
    p.add_argument("--batches-per-episode", type=int, default=None,
                   help="gradient steps after each episode (the test: 20)")
    p.add_argument("--out", default=None, help="also write the JSON here")
    a = p.parse_args(argv)
    changes = {"timeouts": a.timeouts}
    if a.episodes is not None:
        changes["episodes"] = a.episodes
    if a.batches_per_episode is not None:
        changes["batches_per_episode"] = a.batches_per_episode
    seeds = _seeds(a.seeds)
    with tempfile.TemporaryDirectory() as tmp, ProcessPoolExecutor(a.jobs) as pool:
        rows = list(pool.map(_one, seeds, [changes] * len(seeds), [tmp] * len(seeds)))
    text = json.dumps(rows, indent=1)
    print(text)
    if a.out:
        Path(a.out).write_text(text + "\n")
    held = sum(r["within_0.5_m_at_s"] is not None and r["within_0.5_m_at_s"] <= 10.0 for r in rows)
    print(f"the test's property held on {held} of {len(rows)} seeds; success on"
          f" {sum(r['event'] == 'success' for r in rows)}; closest distance at most"
          f" {max(r['closest_m'] for r in rows):.3f} m", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
