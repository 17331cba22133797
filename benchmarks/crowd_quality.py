"""How well each crowd model walks: goal reaching and collisions among the humans and with a
visible robot, same seeds.

Rerun: ``python benchmarks/crowd_quality.py [--crowds orca,social_force,social_force_body,learned,linear]
[--scenarios complex,generalization,corridor,doorway] [--robot orca] [--episodes 200]
[--out results.json]``

For each scenario and crowd model, :func:`crowdnav_mz.human_env.evaluate_crowd` runs the same
test-split episodes of the crowd's env (each human walks to one goal and leaves there; goals are
not renewed) and reports per human: ``goal_rate`` (reached its goal within the time limit),
``human_collision_rate`` (overlapped another human at the end of at least one step),
``wall_hit_rate`` (ended at least one step overlapping an obstacle), ``success_rate`` (reached it
without any overlap), ``time_to_goal_s`` and ``overlap_steps_per_human``, plus ``act_us`` (mean
time of the model's ``act`` per crowd step). Without ``--robot`` the robot is parked out of sight.
``--robot NAME`` (any robot :func:`crowdnav_mz.evaluation.robot_by_name` loads; several,
comma-separated, are a mix drawn per episode) drives the robot through the scene, visible to
every crowd model, and adds ``robot_collision_rate`` (humans that overlapped the robot during a
step) and ``robot_near_miss_rate`` (humans that came within 0.2 m of it); ``collision_rate``
counts either kind of overlap. A crowd is any name or ``package.module:Class`` that
:func:`crowdnav_mz.policies.make` takes; one given as a ``.pt`` path is that learned-crowd
checkpoint (a ``train_humans`` ``best.pt``). Prints a JSON list of records.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

from crowdnav_mz import policies
from crowdnav_mz.evaluation import robot_mix
from crowdnav_mz.human_env import evaluate_crowd


class _Timed:
    """Wraps a crowd model and times its ``act`` calls."""

    def __init__(self, inner):
        self.inner, self.seconds, self.calls = inner, 0.0, 0
        self.name = getattr(inner, "name", type(inner).__name__)

    def bind(self, spec):
        if hasattr(self.inner, "bind"):
            self.inner.bind(spec)

    def reset(self, seed=None):
        self.inner.reset(seed)

    def act(self, obs):
        t = time.perf_counter()
        out = self.inner.act(obs)
        self.seconds += time.perf_counter() - t
        self.calls += 1
        return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--crowds", default="orca,social_force,social_force_body,learned,linear")
    p.add_argument("--scenarios", default="complex,generalization,corridor,doorway")
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--robot", default=None,
                   help="robot (or comma-separated mix) crossing the scene, visible to the crowd")
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--out", default=None, help="also write the JSON here")
    a = p.parse_args(argv)
    records = []
    for scenario in a.scenarios.split(","):
        for name in a.crowds.split(","):
            crowd = _Timed(policies.make("learned", checkpoint=name) if name.endswith(".pt")
                           else policies.make(name))
            t = time.perf_counter()
            robots = robot_mix(a.robot) if a.robot else None
            s = evaluate_crowd(crowd, scenario, episodes=a.episodes, first_seed=a.first_seed,
                               robots=robots)
            s.update(crowd=name, act_us=1e6 * crowd.seconds / max(crowd.calls, 1),
                     wall_s=time.perf_counter() - t, machine=platform.processor() or platform.machine())
            records.append(s)
    text = json.dumps(records, indent=1)
    print(text)
    if a.out:
        with open(a.out, "w") as f:
            f.write(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
