"""One-step look-ahead in the robot's observation frame: robot kinematics, frame change, and the
reward estimator of SG-D3QN's planner (SPEC sections 2 and 4).

All functions are batched torch code on observations in the environment's layout (the columns of
:mod:`crowdnav_mz.spaces`, tabled in :mod:`crowdnav_mz.env`): ``(B, 9 + 5n)``, or
``(B, 9 + 5n + 7w)`` with ``w`` wall nodes, robot at the origin, x axis towards the goal. Human states ``(B, n, HUMAN_DIM)`` are the human rows of that
layout, ``(px, py, vx, vy, r_h + r_robot)``.

Given the current observation ``s`` (frame ``F_t``), a unicycle action and the humans' next
states expressed in ``F_t``, :meth:`Lookahead.next_observation` builds the next observation
exactly as the environment would (frame ``F_{t+1}``: origin at the robot's new position, x axis
to the goal); :meth:`Lookahead.estimate_reward` scores the step with the environment's reward,
from the closest approach under linear relative motion (:func:`closest_approach`), and with
wall nodes a collision when the robot's path over the step comes within its radius of a node's
edge (:func:`segment_distance`). With the humans' true next states both are exact (tested
against the environment; wall nodes while the nearest edges stay the same); in planning the
humans come from the state predictor, and the walls stay where they are.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from crowdnav_mz.agents.networks import split_walls
from crowdnav_mz.scenario import RewardSpec
from crowdnav_mz.spaces import (DEFAULT_TIME_STEP_S, H_POS, H_VEL, H_PX, H_PY, H_RADIUS_SUM, H_VX, H_VY,
                                HUMAN_DIM, R_GOAL_DIST, R_GOAL_HEADING, R_HEADING, R_POS,
                                R_RADIUS, R_V_PREF, R_VX, R_VY, ROBOT_DIM, W_AHEAD, W_BACK, W_DIR,
                                W_DX, W_DY, W_MASK, W_POS, W_PX, W_PY, WALL_DIM, unicycle_actions)


def _wrap(a: Tensor) -> Tensor:
    return torch.remainder(a + math.pi, 2 * math.pi) - math.pi


def _human_rows(columns: dict[int, Tensor]) -> Tensor:
    """Human rows ``(..., HUMAN_DIM)`` from their columns, keyed by column index."""
    return torch.stack([columns[k] for k in range(HUMAN_DIM)], -1)


def closest_approach(d0: Tensor, d1: Tensor) -> Tensor:
    """Smallest distance ``(...)`` over a step between agents moving linearly from relative
    positions ``d0`` at its start to ``d1`` at its end (``(..., 2)``).

    The formula of the environment's :func:`crowdnav_mz._kernels.closest_approach` with the
    step's relative displacement ``dd = d1 − d0 = Δv·dt`` in place of ``Δv``: closest at the
    fraction ``s* = clip(−d0·dd / |dd|², 0, 1)`` of the step (``τ* = s*·dt``; ``s* = 0`` when
    ``dd = 0``), the distance ``|d0 + s*·dd|``. It stays a torch function because the planner
    evaluates it batched over every action and human on tensors, in float32 (from the true next
    states it reproduces the environment's float64 rewards to 1e-4, ``tests/test_learner.py``),
    and the shipped robots were trained and evaluated with exactly this arithmetic.
    """
    dd = d1 - d0
    denom = (dd * dd).sum(-1)
    tau = torch.where(denom > 0, -(d0 * dd).sum(-1) / denom.clamp_min(1e-12),
                      torch.zeros_like(denom)).clamp(0.0, 1.0)
    closest = d0 + tau[..., None] * dd
    return torch.sqrt((closest * closest).sum(-1))


def _cross(u: Tensor, v: Tensor) -> Tensor:
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def point_segment_distance(q: Tensor, a: Tensor, b: Tensor) -> Tensor:
    """Distance ``(...)`` from points ``q`` to segments ``a``–``b`` (``(..., 2)``; a segment of
    length 0 is its point)."""
    ab = b - a
    len2 = (ab * ab).sum(-1)
    t = torch.where(len2 > 0, ((q - a) * ab).sum(-1) / len2.clamp_min(1e-12),
                    torch.zeros_like(len2)).clamp(0.0, 1.0)
    d = q - (a + t[..., None] * ab)
    return torch.sqrt((d * d).sum(-1))


def segment_distance(p0: Tensor, p1: Tensor, a: Tensor, b: Tensor) -> Tensor:
    """Distance ``(...)`` between segments ``p0``–``p1`` and ``a``–``b`` (``(..., 2)``): 0 where
    they cross, else the least of the four endpoint-to-segment distances."""
    d = torch.minimum(torch.minimum(point_segment_distance(p0, a, b), point_segment_distance(p1, a, b)),
                      torch.minimum(point_segment_distance(a, p0, p1), point_segment_distance(b, p0, p1)))
    e, f = p1 - p0, b - a
    crosses = ((_cross(e, a - p0) * _cross(e, b - p0)) < 0) & ((_cross(f, p0 - a) * _cross(f, p1 - a)) < 0)
    return torch.where(crosses, torch.zeros_like(d), d)


def time_to_contact(rel_pos: torch.Tensor, rel_vel: torch.Tensor, reach: torch.Tensor
                    ) -> torch.Tensor:
    """Time ``(...)`` until discs at relative position ``rel_pos`` ``(..., 2)``, moving at relative
    velocity ``rel_vel`` ``(..., 2)``, come within ``reach`` (their radius sum) of each other: 0
    if they already are, ``inf`` if they never will; the torch form of
    :func:`crowdnav_mz.metrics.time_to_collision`."""
    a = (rel_vel * rel_vel).sum(-1)
    b = 2 * (rel_pos * rel_vel).sum(-1)
    c = (rel_pos * rel_pos).sum(-1) - reach * reach
    disc = b * b - 4 * a * c
    tau = (-b - torch.sqrt(disc.clamp_min(0))) / (2 * a).clamp_min(1e-12)
    hit = (a > 0) & (b < 0) & (disc >= 0)
    return torch.where(c <= 0, torch.zeros_like(tau),
                       torch.where(hit, tau, torch.full_like(tau, float("inf"))))


def wall_segments(walls: Tensor) -> tuple[Tensor, Tensor]:
    """The two ends ``(..., 2)`` of wall nodes ``walls`` ``(..., WALL_DIM)``: the closest point
    minus ``W_BACK`` and plus ``W_AHEAD`` times the edge's direction."""
    c, d = walls[..., W_POS], walls[..., W_DIR]
    return c - walls[..., W_BACK, None] * d, c + walls[..., W_AHEAD, None] * d


class Lookahead:
    """Kinematics and reward model of one scenario: ``Lookahead(time_step_s, scenario.reward,
    scenario.robot.wall_nodes)``.

    With wall nodes, :meth:`next_observation` moves each node into the next frame exactly (a
    node is its whole segment: the closest point to the robot's new position on it, turned so the
    robot is on its left), keeping the nodes and their order (the environment picks the nearest
    edges again each step, so a node may differ from the environment's when the nearest edges
    change); :meth:`estimate_reward` charges a collision when the robot's path over the step comes
    within its radius of a node's segment, the environment's swept-circle test
    (:meth:`crowdnav_mz.world.World.obstacle_contact_during_step`) on the edges it sees.

    With ``foresight_weight`` ``W > 0`` (and ``foresight_s`` ``H > 0``; both 0, off, unless a
    planner sets them: :meth:`crowdnav_mz.agents.d3qn.D3QNLearner.set_planning_foresight`),
    :meth:`estimate_reward` also charges ``W`` times the collision reward times the step's
    :meth:`foresight_risk`, the risk of a contact up to ``H`` s after the step, and the full
    ``W`` times the collision reward for a step that collides, so that no risk is charged more
    than a collision; a step that reaches the goal is charged nothing."""

    def __init__(self, time_step_s: float = DEFAULT_TIME_STEP_S,
                 weights: RewardSpec = RewardSpec(), wall_nodes: int = 0) -> None:
        self.dt = float(time_step_s)
        self.w = weights
        self.wall_nodes = int(wall_nodes)
        self.foresight_s = 0.0
        self.foresight_weight = 0.0
        rot, speed = unicycle_actions(1.0)   # speeds scale with the observation's v_pref
        self.rotation = torch.tensor(rot, dtype=torch.float32)
        self.speed_fraction = torch.tensor(speed, dtype=torch.float32)

    def to(self, device: torch.device | str) -> Lookahead:
        """Keep the action tables on ``device`` (that of the observations it is given)."""
        self.rotation = self.rotation.to(device)
        self.speed_fraction = self.speed_fraction.to(device)
        return self

    def displacement(self, obs: Tensor, action: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Robot velocity ``(B, 2)``, heading ``(B,)`` after the action, and displacement
        ``(B, 2)``, all in the observation frame."""
        heading = obs[:, R_HEADING] + self.rotation[action]
        speed = self.speed_fraction[action] * obs[:, R_V_PREF]
        vel = torch.stack([speed * torch.cos(heading), speed * torch.sin(heading)], -1)
        return vel, heading, vel * self.dt

    def next_observation(self, obs: Tensor, action: Tensor, humans_next: Tensor) -> Tensor:
        """The observation after ``action`` given the humans' next states in the current frame."""
        vel, heading, p = self.displacement(obs, action)
        gx = obs[:, R_GOAL_DIST] - p[:, 0]
        gy = -p[:, 1]
        phi = torch.atan2(gy, gx)
        c, s = torch.cos(phi), torch.sin(phi)
        out = torch.empty_like(obs)
        out[:, R_POS] = 0.0
        out[:, R_VX] = vel[:, 0] * c + vel[:, 1] * s
        out[:, R_VY] = -vel[:, 0] * s + vel[:, 1] * c
        out[:, R_RADIUS] = obs[:, R_RADIUS]
        out[:, R_GOAL_DIST] = torch.sqrt(gx * gx + gy * gy)
        out[:, R_GOAL_HEADING] = 0.0
        out[:, R_V_PREF] = obs[:, R_V_PREF]
        out[:, R_HEADING] = _wrap(heading - phi)
        c, s = c[:, None], s[:, None]
        n = humans_next.shape[1]
        if n:
            rx = humans_next[..., H_PX] - p[:, None, 0]
            ry = humans_next[..., H_PY] - p[:, None, 1]
            vx, vy = humans_next[..., H_VX], humans_next[..., H_VY]
            h = _human_rows({H_PX: rx * c + ry * s, H_PY: -rx * s + ry * c,
                             H_VX: vx * c + vy * s, H_VY: -vx * s + vy * c,
                             H_RADIUS_SUM: humans_next[..., H_RADIUS_SUM]})
            out[:, ROBOT_DIM:ROBOT_DIM + HUMAN_DIM * n] = h.reshape(obs.shape[0], -1)
        if self.wall_nodes:
            walls = split_walls(obs, self.wall_nodes)[2]
            out[:, ROBOT_DIM + HUMAN_DIM * n:] = self._move_walls(walls, p, c, s).reshape(obs.shape[0], -1)
        return out

    @staticmethod
    def _move_walls(walls: Tensor, p: Tensor, c: Tensor, s: Tensor) -> Tensor:
        """Wall nodes ``(B, w, WALL_DIM)`` of the current frame seen from the robot's new
        position ``p`` ``(B, 2)``, in the next frame (rotation ``cos, sin`` ``(B, 1)``)."""
        q = walls[..., W_POS]
        d = walls[..., W_DIR]
        back, ahead = walls[..., W_BACK], walls[..., W_AHEAD]
        rel = p[:, None, :] - q
        t = torch.minimum(torch.maximum((rel * d).sum(-1), -back), ahead)
        q = q + t[..., None] * d
        back, ahead = back + t, ahead - t
        flip = _cross(d, p[:, None, :] - q) < 0                 # the robot passed to the other side
        d = torch.where(flip[..., None], -d, d)
        back, ahead = torch.where(flip, ahead, back), torch.where(flip, back, ahead)
        rx, ry = q[..., 0] - p[:, None, 0], q[..., 1] - p[:, None, 1]
        dx, dy = d[..., 0], d[..., 1]
        mask = walls[..., W_MASK]
        columns = {W_PX: rx * c + ry * s, W_PY: -rx * s + ry * c, W_DX: dx * c + dy * s,
                   W_DY: -dx * s + dy * c, W_BACK: back, W_AHEAD: ahead, W_MASK: mask}
        return torch.stack([columns[k] for k in range(WALL_DIM)], -1) * mask[..., None]

    def previous_frame_humans(self, obs: Tensor, action: Tensor, next_obs: Tensor) -> Tensor:
        """Invert the frame change: the humans of ``next_obs`` expressed in ``obs``'s frame
        (the state predictor's training target)."""
        _, _, p = self.displacement(obs, action)
        phi = torch.atan2(-p[:, 1], obs[:, R_GOAL_DIST] - p[:, 0])
        c, s = torch.cos(phi)[:, None], torch.sin(phi)[:, None]
        h = split_walls(next_obs, self.wall_nodes)[1]
        x, y, vx, vy = h[..., H_PX], h[..., H_PY], h[..., H_VX], h[..., H_VY]
        return _human_rows({H_PX: x * c - y * s + p[:, None, 0],
                            H_PY: x * s + y * c + p[:, None, 1],
                            H_VX: vx * c - vy * s, H_VY: vx * s + vy * c,
                            H_RADIUS_SUM: h[..., H_RADIUS_SUM]})

    def estimate_reward(self, obs: Tensor, action: Tensor, humans_next: Tensor
                        ) -> tuple[Tensor, Tensor]:
        """Reward ``(B,)`` and termination ``(B,)`` (bool: collision or success) of the step,
        the environment's formula with the humans moving linearly to ``humans_next``."""
        w = self.w
        _, _, p = self.displacement(obs, action)
        dg_before = obs[:, R_GOAL_DIST]
        dg_after = torch.sqrt((obs[:, R_GOAL_DIST] - p[:, 0]) ** 2 + p[:, 1] ** 2)
        b = obs.shape[0]
        _, humans, walls = split_walls(obs, self.wall_nodes)
        if humans.shape[1]:
            d0 = humans[..., H_POS]                               # relative position at t
            d1 = humans_next[..., H_POS] - p[:, None, :]          # at t + dt
            gap = closest_approach(d0, d1) - humans[..., H_RADIUS_SUM]
            collision = (gap < 0).any(-1)
            discomfort = torch.clamp(gap - w.discomfort_dist_m, max=0.0).sum(-1)
        else:
            collision = torch.zeros(b, dtype=torch.bool, device=obs.device)
            discomfort = torch.zeros(b, device=obs.device)
        if self.wall_nodes:
            a, e = wall_segments(walls)
            start = torch.zeros_like(p)[:, None, :].expand_as(a)
            near = segment_distance(start, p[:, None, :].expand_as(a), a, e) < obs[:, None, R_RADIUS]
            collision = collision | (near & (walls[..., W_MASK] > 0.5)).any(-1)
        success = (dg_after < obs[:, R_RADIUS]) & ~collision
        terminal = torch.where(collision, torch.full_like(dg_after, w.collision),
                               torch.where(success, torch.full_like(dg_after, w.success),
                                           torch.zeros_like(dg_after)))
        reward = terminal + w.progress * (dg_before - dg_after) + w.discomfort * discomfort
        if self.foresight_weight > 0:
            risk = torch.where(collision, torch.ones_like(dg_after),
                               self.foresight_risk(obs, action, humans_next) * ~success)
            reward = reward + self.foresight_weight * w.collision * risk
        return reward, collision | success

    def contact_after_step(self, obs: Tensor, action: Tensor, humans_next: Tensor) -> Tensor:
        """The time ``(B,)`` after the step until the robot, moving on at the action's velocity,
        first touches a human moving on at its velocity in ``humans_next`` (``inf`` without
        humans or contact)."""
        vel, _, p = self.displacement(obs, action)
        humans = split_walls(obs, self.wall_nodes)[1]
        if not humans.shape[1]:
            return torch.full((obs.shape[0],), float("inf"), device=obs.device)
        return time_to_contact(humans_next[..., H_POS] - p[:, None, :],
                               humans_next[..., H_VEL] - vel[:, None, :],
                               humans[..., H_RADIUS_SUM]).amin(-1)

    def foresight_risk(self, obs: Tensor, action: Tensor, humans_next: Tensor) -> Tensor:
        """``clamp(1 − τ/H, 0, 1)`` ``(B,)``, ``H`` = :attr:`foresight_s`, ``τ`` the
        :meth:`contact_after_step` (0 without humans or with ``H = 0``)."""
        if self.foresight_s <= 0:
            return torch.zeros(obs.shape[0], device=obs.device)
        tau = self.contact_after_step(obs, action, humans_next)
        return torch.clamp(1 - tau / self.foresight_s, 0.0, 1.0)
