"""The robot's view of the batched world as a ``gymnasium.vector.VectorEnv``, the crowd bound.

:class:`RobotVectorEnv` is ``K`` copies of :class:`crowdnav_mz.wrappers.RobotEnv` stepped together
by :class:`crowdnav_mz.batched.BatchedCrowdEnv`: what gymnasium's
``SyncVectorEnv([lambda: RobotEnv(...)] * K)`` gives, observations, rewards, terminations,
truncations and infos equal to the bit (tested), in one compiled call per step instead of ``K``
Python envs. The crowd model acts once per step on all ``K·n`` human observations (``act`` on the
stacked rows; every shipped model computes each row alone, so a row's velocity does not depend on
the batch). It is reset once, by :meth:`RobotVectorEnv.reset`, with world 0's crowd seed; a
plug-in model that keeps per-episode state needs the single env.

Spaces: ``single_observation_space`` and ``single_action_space`` are ``RobotEnv``'s (the robot's
observation of :mod:`crowdnav_mz.env`, ``Discrete(81)`` or the velocity ``Box``);
``observation_space`` / ``action_space`` are their batched forms (``(K, D)`` float32,
``MultiDiscrete([81] * K)`` or a ``(K, 2)`` box). Rewards, terminations and truncations are the
robot's (``(K,)`` arrays). Infos: ``RobotEnv``'s keys as arrays with gymnasium's ``_key`` masks:
``event``, ``time_s``, ``min_distance_m``, ``discomfort``, ``progress_m``, ``collided_with``
(``None``, ``"human_k"`` or ``"obstacle"``), ``speed_limited``.

Autoreset (``autoreset_mode``, gymnasium's :class:`~gymnasium.vector.AutoresetMode`):
``NEXT_STEP`` (gymnasium's default: the step after an episode ends returns the next episode's
first observation, reward 0, and ignores that world's action), ``SAME_STEP`` (the ending step
returns the next episode's first observation, with ``final_obs`` and ``final_info`` in the infos),
or ``DISABLED`` (reset ended worlds yourself with ``reset(options={"reset_mask": mask})``).
Seeds: ``reset(seed=s)`` gives world ``k`` the seed ``s + k``, as ``SyncVectorEnv`` does; later
episodes continue each world's generator.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from crowdnav_mz import policies
from crowdnav_mz.batched import EVENTS, BatchedCrowdEnv, BatchStep, using_threads
from crowdnav_mz.env import ROBOT, CrowdNavParallelEnv

__all__ = ["RobotVectorEnv"]


class RobotVectorEnv(gym.vector.VectorEnv):
    """``RobotVectorEnv("complex", num_envs=64, humans="orca", threads=2)``: ``K`` robot envs.

    ``humans`` / ``humans_params``: the crowd model, as for ``RobotEnv`` (default: the
    scenario's). ``split``, scenario overrides (``table__key=value``), ``threads`` (numba threads
    for the world and the crowd), ``autoreset_mode`` (see the module docstring).
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, scenario: Any = "complex", num_envs: int = 64, humans: Any = None, *,
                 humans_params: dict | None = None, split: str = "train", threads: int = 1,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 **overrides: Any) -> None:
        self.autoreset_mode = _mode(autoreset_mode)
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        self.world = BatchedCrowdEnv(scenario, num_envs, split=split, threads=threads,
                                     autoreset=self.autoreset_mode == AutoresetMode.SAME_STEP,
                                     draw_crowd_seeds=True, copy=False, **overrides)
        w = self.world
        self.num_envs = w.num_worlds
        spec = humans if humans is not None else w.scenario.crowd.policy
        self.crowd = policies.make(spec, **(humans_params or {}))
        if hasattr(self.crowd, "bind"):
            self.crowd.bind(w.crowd_spec())
        # The single env's spaces, from a ParallelEnv of the same scenario (one source).
        single = CrowdNavParallelEnv(w.scenario, split=split)
        self.single_observation_space = single.observation_space(ROBOT)
        self.single_action_space = single.action_space(ROBOT)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._pending = np.zeros(self.num_envs, dtype=bool)    # NEXT_STEP: reset on next step

    @property
    def scenario(self):
        return self.world.scenario

    # ------------------------------------------------------------------------ reset
    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        """Start every world (or, with ``options={"reset_mask": mask}``, the masked ones)."""
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if options:
            raise ValueError(f"reset() options are 'reset_mask' only, got {sorted(options)}")
        w = self.world
        if mask is None:
            seeds = ([None] * self.num_envs if seed is None else
                     [int(seed) + k for k in range(self.num_envs)] if np.ndim(seed) == 0
                     else list(seed))
            w.reset(seeds)
            self.crowd.reset(seed=int(w.crowd_seeds[0]))
            idx = np.arange(self.num_envs)
        else:
            mask = np.asarray(mask, dtype=bool)
            idx = np.flatnonzero(mask)
            seeds = (None if seed is None else
                     [int(seed) + int(k) for k in idx] if np.ndim(seed) == 0 else list(seed))
            w.reset_worlds(idx.tolist(), seeds)
        self._pending[idx] = False
        infos: dict[str, Any] = {}
        for k in idx.tolist():
            infos = self._add_info(infos, {"event": "running", "time_s": 0.0}, k)
        return w.robot_obs.copy(), infos

    # ------------------------------------------------------------------------- step
    def step(self, actions: Any):
        w = self.world
        K = self.num_envs
        pending = self._pending.copy()
        if pending.any():                                   # NEXT_STEP: start those episodes
            w.reset_worlds(np.flatnonzero(pending).tolist())
        if self.autoreset_mode == AutoresetMode.DISABLED and not w.active.all():
            idle = np.flatnonzero(~w.active)
            raise RuntimeError(f"world(s) {idle.tolist()} ended and autoreset is disabled:"
                               " reset them with reset(options={'reset_mask': mask})")
        stepped = ~pending
        actions = np.asarray(actions)
        if self.world.kinematics != "velocity" and actions.dtype.kind in "iu":
            actions = actions.astype(np.int64)
        with using_threads(w.threads):
            n = w.n_humans
            hv = (np.asarray(self.crowd.act(w.human_obs.reshape(K * n, -1)), dtype=np.float64)
                  .reshape(K, n, 2) if n else None)
        res = w.step(actions, hv, worlds=stepped if pending.any() else None)
        reward = np.where(stepped, res.robot_reward, 0.0)
        terminated = res.terminated & stepped
        truncated = res.truncated & stepped
        infos: dict[str, Any] = {}
        ended = {int(k): j for j, k in enumerate(res.ended.tolist())}
        for k in range(K):
            if not stepped[k]:
                infos = self._add_info(infos, {"event": "running", "time_s": 0.0}, k)
                continue
            info = _info(res, k, w)
            if self.autoreset_mode == AutoresetMode.SAME_STEP and k in ended:
                infos = self._add_info(infos, {"final_obs": res.final_robot_obs[ended[k]],
                                               "final_info": info}, k)
                info = {"event": "running", "time_s": 0.0}
            infos = self._add_info(infos, info, k)
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            self._pending = res.done & stepped
        self._pending[pending] = False
        return w.robot_obs.copy(), reward, terminated, truncated, infos

    def close_extras(self, **kwargs: Any) -> None:
        """Nothing to release: the worlds are arrays."""


def _info(res: BatchStep, k: int, w: BatchedCrowdEnv) -> dict[str, Any]:
    hit = int(res.hit[k])
    d_min = float(res.min_distance_m[k])
    return {"event": EVENTS[res.event[k]], "time_s": float(res.time_s[k]),
            "min_distance_m": d_min, "discomfort": d_min < w.scenario.reward.discomfort_dist_m,
            "progress_m": float(res.progress_m[k]),
            "collided_with": None if hit == -1 else "obstacle" if hit == -2 else f"human_{hit}",
            "speed_limited": bool(res.speed_limited[k])}


def _mode(mode: Any) -> AutoresetMode:
    if isinstance(mode, AutoresetMode):
        return mode
    for m in AutoresetMode:
        if mode in (m.value, m.name, m.name.lower()):
            return m
    raise ValueError(f"autoreset_mode must be one of {', '.join(m.name for m in AutoresetMode)},"
                     f" got {mode!r}")
