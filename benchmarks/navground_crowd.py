"""navground's C++ ORCA crowd on one thread, the reference of ``benchmarks/batched_throughput.py``.

Runs in an environment of its own with PyPI's ``navground`` (not a dependency of the suite):
``python -m venv /tmp/ng && /tmp/ng/bin/pip install navground``, then
``/tmp/ng/bin/python benchmarks/navground_crowd.py --agents 5,10,20``. Prints a JSON list of
``{"engine": "navground", "agents": n, "world_steps_per_s", "agent_steps_per_s"}``.

The crowd is the suite's ORCA crowd as navground states it: ``n`` holonomic agents of radius
0.3 m and top speed 1 m/s crossing a square (navground's ``Cross`` scenario), time step 0.25 s,
ORCA with a 5 s horizon, every agent within 10 m sensed, nothing recorded.
"""
import argparse
import json
import time

from navground import sim

EXPERIMENT = """
steps: {steps}
time_step: 0.25
runs: {runs}
scenario:
  type: Cross
  side: {side}
  radius: {side}
  agent_margin: 0.1
  groups:
    - number: {n}
      control_period: 0.25
      radius: 0.3
      kinematics: {{type: Omni, max_speed: 1.0}}
      behavior: {{type: ORCA, time_horizon: 5.0, safety_margin: 0.01}}
      state_estimation: {{type: Bounded, range: 10.0}}
"""


def measure(n: int, steps: int, runs: int) -> dict:
    side = max(8, int((1.5 * n) ** 0.5 * 2))       # about the same density at every n
    experiment = sim.load_experiment(EXPERIMENT.format(steps=steps, runs=runs, n=n, side=side))
    t0 = time.perf_counter()
    experiment.run()
    rate = runs * steps / (time.perf_counter() - t0)
    return {"engine": "navground", "agents": n, "world_steps_per_s": rate,
            "agent_steps_per_s": rate * n}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--agents", default="5,10,20")
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--runs", type=int, default=4)
    a = p.parse_args()
    print(json.dumps([measure(int(n), a.steps, a.runs) for n in a.agents.split(",")]))


if __name__ == "__main__":
    main()
