"""One-step look-ahead in the robot's observation frame: robot kinematics, frame change, and the
reward estimator of SG-D3QN's planner (SPEC sections 2 and 4).

All functions are batched torch code on observations in the environment's layout
(:mod:`crowdnav_mz.env`): ``(B, 9 + 5n)``, robot at the origin, x axis towards the goal. Human
states ``(B, n, 5)`` are ``(px, py, vx, vy, r_h + r_robot)``.

Given the current observation ``s`` (frame ``F_t``), a unicycle action and the humans' next
states expressed in ``F_t``, :func:`next_observation` builds the next observation exactly as the
environment would (frame ``F_{t+1}``: origin at the robot's new position, x axis to the goal);
:func:`estimate_reward` scores the step with the environment's reward, from the closest approach
under linear relative motion. With the humans' true next states both are exact (tested against
the environment); in planning the humans come from the state predictor.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from crowdnav_mz.agents.networks import HUMAN_DIM, ROBOT_DIM
from crowdnav_mz.env import unicycle_actions
from crowdnav_mz.scenario import RewardSpec

def _wrap(a: Tensor) -> Tensor:
    return torch.remainder(a + math.pi, 2 * math.pi) - math.pi


class Lookahead:
    """Kinematics and reward model of one scenario: ``Lookahead(time_step_s, scenario.reward)``."""

    def __init__(self, time_step_s: float = 0.25, weights: RewardSpec = RewardSpec()) -> None:
        self.dt = float(time_step_s)
        self.w = weights
        rot, speed = unicycle_actions(1.0)   # speeds scale with the observation's v_pref
        self.rotation = torch.tensor(rot, dtype=torch.float32)
        self.speed_fraction = torch.tensor(speed, dtype=torch.float32)

    def displacement(self, obs: Tensor, action: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Robot velocity ``(B, 2)``, heading ``(B,)`` after the action, and displacement
        ``(B, 2)``, all in the observation frame."""
        heading = obs[:, 8] + self.rotation[action]
        speed = self.speed_fraction[action] * obs[:, 7]
        vel = torch.stack([speed * torch.cos(heading), speed * torch.sin(heading)], -1)
        return vel, heading, vel * self.dt

    def next_observation(self, obs: Tensor, action: Tensor, humans_next: Tensor) -> Tensor:
        """The observation after ``action`` given the humans' next states in the current frame."""
        vel, heading, p = self.displacement(obs, action)
        gx = obs[:, 5] - p[:, 0]
        gy = -p[:, 1]
        phi = torch.atan2(gy, gx)
        c, s = torch.cos(phi), torch.sin(phi)
        out = torch.empty_like(obs)
        out[:, 0:2] = 0.0
        out[:, 2] = vel[:, 0] * c + vel[:, 1] * s
        out[:, 3] = -vel[:, 0] * s + vel[:, 1] * c
        out[:, 4] = obs[:, 4]
        out[:, 5] = torch.sqrt(gx * gx + gy * gy)
        out[:, 6] = 0.0
        out[:, 7] = obs[:, 7]
        out[:, 8] = _wrap(heading - phi)
        if humans_next.shape[1]:
            c, s = c[:, None], s[:, None]
            rx = humans_next[..., 0] - p[:, None, 0]
            ry = humans_next[..., 1] - p[:, None, 1]
            vx, vy = humans_next[..., 2], humans_next[..., 3]
            h = torch.stack([rx * c + ry * s, -rx * s + ry * c, vx * c + vy * s, -vx * s + vy * c,
                             humans_next[..., 4]], -1)
            out[:, ROBOT_DIM:] = h.reshape(obs.shape[0], -1)
        return out

    def previous_frame_humans(self, obs: Tensor, action: Tensor, next_obs: Tensor) -> Tensor:
        """Invert the frame change: the humans of ``next_obs`` expressed in ``obs``'s frame
        (the state predictor's training target)."""
        _, _, p = self.displacement(obs, action)
        phi = torch.atan2(-p[:, 1], obs[:, 5] - p[:, 0])
        c, s = torch.cos(phi)[:, None], torch.sin(phi)[:, None]
        b = obs.shape[0]
        h = next_obs[:, ROBOT_DIM:].reshape(b, -1, HUMAN_DIM)
        x, y, vx, vy = h[..., 0], h[..., 1], h[..., 2], h[..., 3]
        return torch.stack([x * c - y * s + p[:, None, 0], x * s + y * c + p[:, None, 1],
                            vx * c - vy * s, vx * s + vy * c, h[..., 4]], -1)

    def estimate_reward(self, obs: Tensor, action: Tensor, humans_next: Tensor
                        ) -> tuple[Tensor, Tensor]:
        """Reward ``(B,)`` and termination ``(B,)`` (bool: collision or success) of the step,
        the environment's formula with the humans moving linearly to ``humans_next``."""
        w = self.w
        _, _, p = self.displacement(obs, action)
        dg_before = obs[:, 5]
        dg_after = torch.sqrt((obs[:, 5] - p[:, 0]) ** 2 + p[:, 1] ** 2)
        b = obs.shape[0]
        humans = obs[:, ROBOT_DIM:].reshape(b, -1, HUMAN_DIM)
        if humans.shape[1]:
            d0 = humans[..., :2]                                  # relative position at t
            d1 = humans_next[..., :2] - p[:, None, :]             # at t + dt
            dd = d1 - d0
            denom = (dd * dd).sum(-1)
            tau = torch.where(denom > 0, -(d0 * dd).sum(-1) / denom.clamp_min(1e-12),
                              torch.zeros_like(denom)).clamp(0.0, 1.0)
            closest = d0 + tau[..., None] * dd
            gap = torch.sqrt((closest * closest).sum(-1)) - humans[..., 4]
            collision = (gap < 0).any(-1)
            discomfort = torch.clamp(gap - w.discomfort_dist_m, max=0.0).sum(-1)
        else:
            collision = torch.zeros(b, dtype=torch.bool)
            discomfort = torch.zeros(b)
        success = (dg_after < obs[:, 4]) & ~collision
        terminal = torch.where(collision, torch.full_like(dg_after, w.collision),
                               torch.where(success, torch.full_like(dg_after, w.success),
                                           torch.zeros_like(dg_after)))
        reward = terminal + w.progress * (dg_before - dg_after) + w.discomfort * discomfort
        return reward, collision | success
