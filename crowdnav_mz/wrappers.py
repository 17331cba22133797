"""A single-robot ``gymnasium.Env`` view of the ParallelEnv, with a crowd model bound to the humans.

The observation, action space, reward, termination and truncation are the robot's (see
:class:`crowdnav_mz.env.CrowdNavParallelEnv`); the humans' actions come from
``crowd.act(stacked human observations)`` every step. The crowd model is reset with a seed drawn
from the episode's own generator, so ``reset(seed=k)`` fixes the whole episode, crowd included.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from crowdnav_mz import policies
from crowdnav_mz.env import ROBOT, CrowdNavParallelEnv


class RobotEnv(gym.Env):
    """The robot's view: ``RobotEnv("complex", humans="orca")`` is an ordinary ``gymnasium.Env``."""

    metadata = CrowdNavParallelEnv.metadata

    def __init__(self, scenario: Any = "complex", humans: Any = None, *,
                 humans_params: dict | None = None, render_mode: str | None = None,
                 split: str = "train", **overrides: Any) -> None:
        self.env = CrowdNavParallelEnv(scenario, render_mode=render_mode, split=split, **overrides)
        spec = humans if humans is not None else self.env.scenario.crowd.policy
        self.crowd = policies.make(spec, **(humans_params or {}))
        if hasattr(self.crowd, "bind"):
            self.crowd.bind(self.env.crowd_spec())
        self.observation_space = self.env.observation_space(ROBOT)
        self.action_space = self.env.action_space(ROBOT)
        self.render_mode = render_mode
        self._humans = self.env.human_agents

    @property
    def scenario(self):
        return self.env.scenario

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs, infos = self.env.reset(seed=seed, options=options)
        self.crowd.reset(seed=self.env.draw_seed())
        return obs[ROBOT], infos[ROBOT]

    def human_actions(self) -> np.ndarray:
        """The crowd's velocities ``(n, 2)`` for the current state."""
        if not self._humans:
            return np.zeros((0, 2))
        return np.asarray(self.crowd.act(self.env.human_obs_array), dtype=np.float64)

    def step(self, action: Any):
        actions = {ROBOT: action}
        actions.update(zip(self._humans, self.human_actions()))
        obs, rewards, terms, truncs, infos = self.env.step(actions)
        return obs[ROBOT], rewards[ROBOT], terms[ROBOT], truncs[ROBOT], infos[ROBOT]

    def render(self):
        return self.env.render()

    def close(self):
        self.env.close()
