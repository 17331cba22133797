"""Train the robot and the crowd together with RLlib's PPO: two policies in one PettingZoo env.

What it shows
-------------
:class:`crowdnav_mz.env.CrowdNavParallelEnv` is a PettingZoo ``ParallelEnv`` in which the robot
*and every human* are agents. This example runs it under RLlib's PettingZoo wrapper
(``ray.rllib.env.wrappers.pettingzoo_env.ParallelPettingZooEnv``, registered with
``ray.tune.registry.register_env``) and trains two policies at once with PPO:

* ``robot`` — the policy of ``robot_0``. Observation ``Box(-inf, inf, (9 + 5n,), float32)`` on an
  open floor (the rotated joint state of SG-D3QN; ``9 + 5n + 7w`` with ``w`` wall nodes in a
  scenario with obstacles), action ``Discrete(81)`` (the default unicycle kinematics: stop, or
  one of 16 turns times 5 speeds). It is rewarded for progress to its goal and success, and
  penalised for collisions and for intruding on the humans' comfort distance.
* ``human`` — one policy shared by all humans (``policy_mapping_fn`` maps every ``human_*`` to
  it: parameter sharing). Observation ``Box(-inf, inf, (8 + 7n,), float32)`` (own state and
  ``n`` neighbour slots, world frame), action ``Box(-v_pref, v_pref, (2,), float32)``, a
  world-frame velocity. It is rewarded for progress to its own goal and penalised for overlaps.

The two observation spaces differ in size; RLlib reads each agent's space from the wrapper
(``observation_space[agent_id]``) and infers each policy's spaces from the agents mapped to it.
PPO's Gaussian outputs for the humans are squashed into their boxes by RLlib's default
``normalize_actions=True`` (the env refuses a velocity outside its box).

API stack
---------
The new API stack (RLModule, Learner, ``MultiAgentEnvRunner``), the default of Ray 2.61. It
works with this multi-agent PettingZoo env, with one adaptation, :class:`CrowdNavRLlibEnv`:
when the robot collides or reaches its goal, the episode ends for everyone — the robot is
*terminated* and the humans are *truncated* in the same step (PettingZoo's convention for "the
episode stopped, but not because of you"). ``ParallelPettingZooEnv.step`` sets
``terminateds["__all__"] = all(terminateds)`` and ``truncateds["__all__"] = all(truncateds)``,
so that mixed step reports neither, RLlib keeps the episode running and its next ``step`` hits
a finished env (``RuntimeError: step() called on a finished episode``). The subclass reports
``truncateds["__all__"]`` when every agent is done either way, and keeps each agent's own
flags (the robot's terminal state is not bootstrapped, the humans' truncated ones are).

Reproducibility
---------------
``seed`` fixes the networks' initial weights (the policies are listed, so they are built in a
fixed order), the env's episodes and PPO's sampling. One thing it cannot fix: RLlib's
``MultiAgentEnvRunner`` batches the agents of a module in the order of a ``set`` of agent ids
(``MultiAgentEpisode.get_agents_to_act``), which follows Python's per-process string hashing,
so the humans receive their sampled actions in a different order in each process. A run
repeats exactly in one process, and across processes with a fixed ``PYTHONHASHSEED``
(``PYTHONHASHSEED=0 python examples/rllib_ppo.py ...``).

Run it
------
Ray is the optional extra ``pip install -e ".[ray]"`` (``ray[tune,rllib]``). Then::

    python examples/rllib_ppo.py --iterations 3 --scenario simple

prints one line per iteration with the mean episode return of each policy (RLlib's
``result["env_runners"]["module_episode_returns_mean"]``: for ``human`` the sum over all humans
of an episode, so also divided by ``n`` as ``human_per_agent``), and the list of rows as JSON at
the end. ``--time-limit`` and ``--humans`` shrink the episodes and the crowd (scenario overrides,
:func:`crowdnav_mz.scenario.load_scenario`). The settings are sized for a 2-core machine — one
local env runner, a few hundred env steps per iteration, small minibatches, a 2×32 network — so
three iterations show the loop working, not a trained robot (the suite's D3QN learner,
``python -m crowdnav_mz.train``, is the one that trains to the papers' results).
"""

from __future__ import annotations

import argparse
import json
import math
import os
from typing import Any

from crowdnav_mz.env import ROBOT, CrowdNavParallelEnv

ENV_NAME = "crowdnav_mz_parallel"
ROBOT_POLICY = "robot"
HUMAN_POLICY = "human"

try:  # Ray is optional: the module imports without it, train() needs it
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
except ImportError:  # pragma: no cover - exercised only without the [ray] extra
    ParallelPettingZooEnv = object


class CrowdNavRLlibEnv(ParallelPettingZooEnv):
    """``ParallelPettingZooEnv`` that ends the episode when every agent is terminated *or*
    truncated (the robot terminates, the humans are truncated in the same step)."""

    def step(self, action_dict):
        obs, rewards, terminateds, truncateds, infos = self.par_env.step(action_dict)
        agents = [a for a in terminateds if a != "__all__"]
        all_terminated = all(terminateds[a] for a in agents)
        terminateds["__all__"] = all_terminated
        truncateds["__all__"] = not all_terminated and all(
            terminateds[a] or truncateds[a] for a in agents)
        return obs, rewards, terminateds, truncateds, infos


def make_env(env_config: dict | None = None) -> CrowdNavRLlibEnv:
    """The env factory registered with Tune: ``env_config`` holds ``scenario`` (a name or a
    path) and ``overrides`` (scenario overrides, e.g. ``{"time_limit_s": 10.0}``)."""
    env_config = dict(env_config or {})
    scenario = env_config.get("scenario", "simple")
    overrides = dict(env_config.get("overrides", {}))
    return CrowdNavRLlibEnv(CrowdNavParallelEnv(scenario, **overrides))


def policy_mapping_fn(agent_id: str, episode: Any = None, **kwargs: Any) -> str:
    """``robot_0`` → ``robot``; every ``human_*`` → the shared ``human`` policy."""
    return ROBOT_POLICY if agent_id == ROBOT else HUMAN_POLICY


def scenario_overrides(time_limit_s: float | None = None, n_humans: int | None = None,
                       scenario: str = "simple") -> dict:
    """Overrides that shorten the episodes and/or resize the crowd (every human group keeps its
    spawn rule; with ``n_humans`` only the first group is kept, with that count)."""
    overrides: dict[str, Any] = {}
    if time_limit_s is not None:
        overrides["time_limit_s"] = float(time_limit_s)
    if n_humans is not None:
        from dataclasses import asdict

        from crowdnav_mz.scenario import load_scenario

        group = {k: v for k, v in asdict(load_scenario(scenario).humans[0]).items()
                 if v is not None}
        group["count"] = int(n_humans)
        overrides["humans"] = [group]
    return overrides


def build_config(scenario: str = "simple", seed: int = 0, overrides: dict | None = None, *,
                 train_batch_size: int = 400, minibatch_size: int = 100, num_epochs: int = 3,
                 hidden: tuple[int, ...] = (32, 32), lr: float = 3e-4):
    """The PPO config: two policies, one local env runner, one local learner, CPU only."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    model = DefaultModelConfig(fcnet_hiddens=list(hidden), fcnet_activation="tanh",
                               vf_share_layers=False)
    return (
        PPOConfig()
        .environment(ENV_NAME, env_config={"scenario": scenario, "overrides": overrides or {}})
        .framework("torch")
        # Sample in the driver process (no remote env runners): nothing to spawn on 2 cores.
        .env_runners(num_env_runners=0, num_envs_per_env_runner=1,
                     rollout_fragment_length="auto", num_cpus_per_env_runner=1)
        .learners(num_learners=0, num_gpus_per_learner=0)
        # A list, not a set: the modules are built (and draw their initial weights) in this order.
        .multi_agent(policies=[ROBOT_POLICY, HUMAN_POLICY], policy_mapping_fn=policy_mapping_fn,
                     policies_to_train=[ROBOT_POLICY, HUMAN_POLICY])
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={
            ROBOT_POLICY: RLModuleSpec(model_config=model),
            HUMAN_POLICY: RLModuleSpec(model_config=model),
        }))
        .training(train_batch_size_per_learner=train_batch_size, minibatch_size=minibatch_size,
                  num_epochs=num_epochs, lr=lr, gamma=0.99, lambda_=0.95)
        .debugging(seed=seed, log_level="ERROR")
    )


def _finite_or_nan(value: Any) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        return math.nan
    return value if math.isfinite(value) else math.nan


def result_row(iteration: int, result: dict, n_humans: int) -> dict:
    """One iteration's row from RLlib's result dict: the mean episode return per policy."""
    runners = result.get("env_runners", {})
    per_module = runners.get("module_episode_returns_mean", {}) or {}
    robot = _finite_or_nan(per_module.get(ROBOT_POLICY))
    human = _finite_or_nan(per_module.get(HUMAN_POLICY))
    return {
        "iteration": iteration,
        ROBOT_POLICY: robot,
        HUMAN_POLICY: human,
        "human_per_agent": human / n_humans if n_humans else math.nan,
        "episode_return_mean": _finite_or_nan(runners.get("episode_return_mean")),
        "episode_len_mean": _finite_or_nan(runners.get("episode_len_mean")),
        "episodes": int(runners.get("num_episodes", 0) or 0),
        "env_steps": int(runners.get("num_env_steps_sampled_lifetime", 0) or 0),
    }


def train(scenario: str = "simple", iterations: int = 3, seed: int = 0, *,
          overrides: dict | None = None, num_cpus: int = 2, verbose: bool = True,
          **config_kwargs: Any) -> list[dict]:
    """Train both policies for ``iterations`` PPO iterations and return one row per iteration:
    ``{"iteration", "robot", "human", "human_per_agent", ...}`` (mean episode returns, ``nan``
    when no episode has finished yet). Starts Ray (at most ``num_cpus`` CPUs) unless it is
    already running, and leaves a Ray it did not start running."""
    import ray
    from ray.tune.registry import register_env

    # Ray starts its workers at niceness 15 by default, which starves them beside other jobs.
    os.environ.setdefault("RAY_worker_niceness", "0")
    started = False
    if not ray.is_initialized():
        ray.init(num_cpus=min(num_cpus, 2), include_dashboard=False, log_to_driver=False,
                 configure_logging=False)
        started = True
    register_env(ENV_NAME, make_env)
    n_humans = CrowdNavParallelEnv(scenario, **(overrides or {})).n_humans
    algo = build_config(scenario, seed, overrides, **config_kwargs).build_algo()
    rows = []
    try:
        for i in range(1, iterations + 1):
            row = result_row(i, algo.train(), n_humans)
            rows.append(row)
            if verbose:
                print(f"iter {i}: robot {row[ROBOT_POLICY]:+.4f}  human {row[HUMAN_POLICY]:+.4f}"
                      f" ({row['human_per_agent']:+.4f} per human)  episodes {row['episodes']}"
                      f"  len {row['episode_len_mean']:.1f}  env steps {row['env_steps']}",
                      flush=True)
    finally:
        algo.stop()
        if started:
            ray.shutdown()
    return rows


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="simple", help="scenario name or TOML path")
    parser.add_argument("--iterations", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--time-limit", type=float, default=None,
                        help="episode time limit (s), overriding the scenario's")
    parser.add_argument("--humans", type=int, default=None,
                        help="number of humans (keeps the scenario's first group's spawn rule)")
    parser.add_argument("--train-batch-size", type=int, default=400)
    parser.add_argument("--minibatch-size", type=int, default=100)
    parser.add_argument("--epochs", type=int, default=3)
    parser.add_argument("--num-cpus", type=int, default=2)
    args = parser.parse_args(argv)
    rows = train(args.scenario, args.iterations, args.seed,
                 overrides=scenario_overrides(args.time_limit, args.humans, args.scenario),
                 num_cpus=args.num_cpus, train_batch_size=args.train_batch_size,
                 minibatch_size=args.minibatch_size, num_epochs=args.epochs)
    # Strict JSON: an iteration without a finished episode reports null, not NaN.
    print(json.dumps([{k: None if isinstance(v, float) and math.isnan(v) else v
                       for k, v in row.items()} for row in rows], indent=2))
    return rows


if __name__ == "__main__":
    main()
