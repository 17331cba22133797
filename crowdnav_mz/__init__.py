"""crowdnav-mz: a PettingZoo crowd-navigation suite (robot and humans as parallel agents).

Entry points, in PettingZoo's convention::

    import crowdnav_mz
    env = crowdnav_mz.parallel_env(scenario="complex")      # ParallelEnv
    aec = crowdnav_mz.env(scenario="complex")               # AEC view (parallel_to_aec)
    crowd = crowdnav_mz.policies.make("orca")               # a crowd model
    robot_env = crowdnav_mz.make_robot_env("complex", humans="orca")   # gymnasium.Env
    humans = crowdnav_mz.crowd_env("complex", robots="orca,still")     # the humans' ParallelEnv
    robot_env = gymnasium.make("crowdnav_mz/CrowdNav-v0", scenario="complex")   # the same
    worlds = crowdnav_mz.batched_env("complex", num_worlds=1024)       # K worlds, arrays
    vec = crowdnav_mz.make_robot_vector_env("complex", num_envs=64, humans="orca")  # VectorEnv
    vec = gymnasium.make_vec("crowdnav_mz/CrowdNav-v0", num_envs=64,
                             vectorization_mode="vector_entry_point", scenario="complex")

PettingZoo keeps no environment registry, so the entry points above are the registration.

Importing the package (and building environments) does not import torch.
"""

from __future__ import annotations

from typing import Any

import gymnasium

from crowdnav_mz import policies
from crowdnav_mz.env import CrowdNavParallelEnv
from crowdnav_mz.scenario import Scenario, ScenarioError, available_scenarios, load_scenario

__version__ = "0.1.0"

raw_env = CrowdNavParallelEnv


def parallel_env(scenario: str | Scenario = "complex", **options: Any) -> CrowdNavParallelEnv:
    """The crowd-navigation ``ParallelEnv`` (see :class:`CrowdNavParallelEnv` for the contract)."""
    return CrowdNavParallelEnv(scenario, **options)


def env(scenario: str | Scenario = "complex", **options: Any):
    """The AEC view of :func:`parallel_env`, through PettingZoo's ``parallel_to_aec``."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(parallel_env(scenario, **options))


def make_robot_env(scenario: str | Scenario = "complex", humans: Any = None, **options: Any):
    """A single-robot ``gymnasium.Env`` whose humans are driven by a crowd model
    (``humans``: a name, ``"module:Class"`` or a policy object; default the scenario's)."""
    from crowdnav_mz.wrappers import RobotEnv

    return RobotEnv(scenario, humans=humans, **options)


def crowd_env(scenario: str | Scenario = "complex", robots: Any = None, **options: Any):
    """The humans' view of :func:`parallel_env` (:class:`crowdnav_mz.human_env.HumanCrowdEnv`):
    a ``ParallelEnv`` of the human agents, each leaving at its goal, with the robot parked out of
    sight (``robots=None``) or driven by a robot drawn per episode from ``robots`` — robot
    agents, or names as ``train_humans --robots`` takes them (``"orca,still,linear"``:
    :func:`crowdnav_mz.evaluation.robot_mix`) — and visible to the humans."""
    from crowdnav_mz.human_env import HumanCrowdEnv

    if isinstance(robots, str):
        from crowdnav_mz.evaluation import robot_mix

        robots = robot_mix(robots)
    return HumanCrowdEnv(scenario, robots=robots, **options)


def batched_env(scenario: str | Scenario = "complex", num_worlds: int = 64, **options: Any):
    """``num_worlds`` worlds of one scenario stepped together, arrays in and out
    (:class:`crowdnav_mz.batched.BatchedCrowdEnv`: each world's episodes are the
    ParallelEnv's)."""
    from crowdnav_mz.batched import BatchedCrowdEnv

    return BatchedCrowdEnv(scenario, num_worlds, **options)


def make_robot_vector_env(scenario: str | Scenario = "complex", num_envs: int = 64,
                          humans: Any = None, **options: Any):
    """``num_envs`` copies of :func:`make_robot_env` as one ``gymnasium.vector.VectorEnv`` on the
    batched world (:class:`crowdnav_mz.vector.RobotVectorEnv`: what ``SyncVectorEnv`` of them
    gives, to the bit)."""
    from crowdnav_mz.vector import RobotVectorEnv

    return RobotVectorEnv(scenario, num_envs, humans, **options)


ROBOT_ENV_ID = "crowdnav_mz/CrowdNav-v0"
"""Gymnasium id of the single-robot view: ``gymnasium.make(ROBOT_ENV_ID, scenario="simple")``."""

if ROBOT_ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ROBOT_ENV_ID, entry_point="crowdnav_mz.wrappers:RobotEnv",
                       vector_entry_point="crowdnav_mz.vector:RobotVectorEnv")

__all__ = ["ROBOT_ENV_ID", "CrowdNavParallelEnv", "Scenario", "ScenarioError", "available_scenarios",
           "batched_env", "crowd_env", "env", "load_scenario", "make_robot_env",
           "make_robot_vector_env", "parallel_env", "policies", "raw_env"]
