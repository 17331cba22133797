"""A route round what blocks a stalled robot: the learned robot's recovery mode.

A D3QN robot plans one step ahead with its Q network's ten best actions
(:meth:`crowdnav_mz.agents.d3qn.D3QNLearner.plan_blocks`). Where humans stand between it and
its goal, in a corridor for instance, none of those actions may make progress, and the robot
waits or hovers until the time limit, though a way round exists that asks it to step back or
sideways first. :class:`RouteRecovery` wraps such a robot and watches its progress: when the
distance to the goal has fallen by less than ``stall_progress_m`` over the last ``stall_s``
seconds, it plans a shortest route to the goal (:func:`route_field`) and follows it, one of the
81 actions per step, until the robot is ``release_m`` closer to the goal than where it stalled
(or ``max_route_s`` have passed); then the learned planner acts again.

The route is planned on what the robot observes, in its own frame: a grid of ``cell_m`` cells
round the robot and its goal, in which a cell is blocked when the robot centred there would be
within ``wall_margin_m`` of a wall node's segment or within ``margin_m`` of a standing human
(speed below ``standing_mps``; moving humans block the cells where they are now, without the
margin); the distance to the goal along free cells (8-connected, Dijkstra) is the route's
field. Each step of the route takes the action that ends the step where the field is lowest,
among the actions the look-ahead (:class:`crowdnav_mz.agents.planning.Lookahead`, with the
robot's own state predictor) does not see colliding within the step and that keep at least
``contact_s`` seconds from contact with every human afterwards, both moving on at their
velocities; with none such, the learned planner acts.

With ``shield_s`` ``T > 0`` the robot is also shielded while its learned planner acts: where the
planned action collides within the step or leaves less than ``T`` seconds to a contact with a
human after it (the same test), and some action does not, it takes the safe action of highest
Q instead (:meth:`RouteRecovery.shielded`). ``evaluate --route-recovery`` shields at 0.25 s.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import torch
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from crowdnav_mz.agents.networks import split_walls
from crowdnav_mz.agents.planning import wall_segments
from crowdnav_mz.spaces import (H_POS, H_RADIUS_SUM, H_VEL, N_ACTIONS, R_GOAL_DIST, R_RADIUS,
                                W_MASK)


@dataclass(frozen=True)
class RouteConfig:
    """When the robot counts as stalled, and how its route is planned (module docstring)."""

    stall_s: float = 5.0
    stall_progress_m: float = 0.3
    release_m: float = 1.0
    max_route_s: float = 10.0
    margin_m: float = 0.1
    wall_margin_m: float = 0.05
    standing_mps: float = 0.2
    contact_s: float = 0.5
    shield_s: float = 0.0
    cell_m: float = 0.05
    behind_m: float = 3.0
    side_m: float = 4.0

    def __post_init__(self) -> None:
        for name in ("stall_s", "stall_progress_m", "release_m", "max_route_s", "cell_m",
                     "behind_m", "side_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"route {name} must be finite and > 0, got {v!r}")
        for name in ("margin_m", "wall_margin_m", "standing_mps", "contact_s", "shield_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"route {name} must be finite and >= 0, got {v!r}")


def route_field(obs: np.ndarray, n_walls: int, config: RouteConfig = RouteConfig()
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The route's distance field for one robot observation ``(D,)``: ``(field, xs, ys)``, with
    ``field[i, j]`` the length (m) of the shortest 8-connected route of free cells from cell
    ``(xs[i], ys[j])`` (robot frame) to a free cell within the robot's radius of the goal,
    ``inf`` where none exists or the cell is blocked (module docstring)."""
    c = config
    o = torch.as_tensor(obs, dtype=torch.float32)[None]
    robot, humans, walls = (t[0].numpy().astype(np.float64) for t in split_walls(o, n_walls))
    goal = float(robot[R_GOAL_DIST])
    radius = float(robot[R_RADIUS])
    xs = np.arange(-c.behind_m, goal + c.behind_m / 2 + c.cell_m, c.cell_m)
    ys = np.arange(-c.side_m, c.side_m + c.cell_m / 2, c.cell_m)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    blocked = np.zeros(gx.shape, dtype=bool)
    speed = np.linalg.norm(humans[:, H_VEL], axis=-1)
    reach = humans[:, H_RADIUS_SUM] + np.where(speed < c.standing_mps, c.margin_m, 0.0)
    for (hx, hy), r in zip(humans[:, H_POS], reach):
        blocked |= (gx - hx) ** 2 + (gy - hy) ** 2 < r * r
    walls = walls[walls[:, W_MASK] > 0.5] if n_walls else walls
    reach = radius + c.wall_margin_m
    for a, e in zip(*(t.numpy().astype(np.float64) for t in wall_segments(torch.as_tensor(walls)))):
        ab = e - a
        t = np.clip(((gx - a[0]) * ab[0] + (gy - a[1]) * ab[1]) / max(float(ab @ ab), 1e-12), 0, 1)
        blocked |= (gx - a[0] - t * ab[0]) ** 2 + (gy - a[1] - t * ab[1]) ** 2 < reach * reach
    free = ~blocked
    index = np.full(gx.shape, -1)
    index[free] = np.arange(free.sum())
    rows, cols, weights = [], [], []
    for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
        a_sl = (slice(0, gx.shape[0] - di), slice(max(0, -dj), gx.shape[1] - max(0, dj)))
        b_sl = (slice(di, None), slice(max(0, dj), gx.shape[1] + min(0, dj) or None))
        both = free[a_sl] & free[b_sl]
        rows.append(index[a_sl][both])
        cols.append(index[b_sl][both])
        weights.append(np.full(both.sum(), c.cell_m * math.hypot(di, dj)))
    n = int(free.sum())
    field = np.full(gx.shape, np.inf)
    sources = index[free & (np.hypot(gx - goal, gy) < radius)]
    if n == 0 or sources.size == 0:
        return field, xs, ys
    graph = coo_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
                       shape=(n, n)).tocsr()
    dist = dijkstra(graph, directed=False, indices=sources, min_only=True)
    field[free] = dist
    return field, xs, ys


def field_at(field: np.ndarray, xs: np.ndarray, ys: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``field`` at the cells nearest to ``points`` ``(N, 2)`` (``inf`` off the grid)."""
    h = xs[1] - xs[0]
    i = np.rint((points[:, 0] - xs[0]) / h).astype(int)
    j = np.rint((points[:, 1] - ys[0]) / h).astype(int)
    ok = (i >= 0) & (j >= 0) & (i < len(xs)) & (j < len(ys))
    return np.where(ok, field[np.clip(i, 0, len(xs) - 1), np.clip(j, 0, len(ys) - 1)], np.inf)


class RouteRecovery:
    """A D3QN robot (:class:`crowdnav_mz.agents.d3qn.D3QNRobot`) with the route recovery mode
    (module docstring). It plays one episode at a time (its stall watch keeps state between
    steps; ``reset`` clears it). ``route_steps`` counts the steps of the current episode that
    the route chose; ``routed_seeds`` lists the episodes (by the seed ``reset`` was given) in
    which it chose any."""

    acts_on_batches = False

    def __init__(self, robot, config: RouteConfig = RouteConfig()) -> None:
        self.robot = robot
        self.learner = robot.learner
        self.config = config
        self.kinematics = robot.kinematics
        self.name = f"{robot.name}+route"
        self.routed_seeds: list[int | None] = []
        self.reset()

    def bind(self, env) -> None:
        self.robot.bind(env)

    def reset(self, seed: int | None = None) -> None:
        self.robot.reset(seed)
        self._seed = seed
        self._goal_dist: list[float] = []
        self._route_from: float | None = None
        self._route_steps = 0
        self.route_steps = 0

    def _stalled(self) -> bool:
        n = int(round(self.config.stall_s / self.learner.time_step_s))
        h = self._goal_dist
        return len(h) > n and h[-n - 1] - h[-1] < self.config.stall_progress_m

    def act(self, obs: np.ndarray) -> int:
        if np.ndim(obs) != 1:
            raise ValueError("the route-recovery robot acts on one observation at a time, got"
                             f" shape {np.shape(obs)}")
        c = self.config
        g = float(obs[R_GOAL_DIST])
        self._goal_dist.append(g)
        if self._route_from is not None:
            self._route_steps += 1
            if (g < self._route_from - c.release_m
                    or self._route_steps * self.learner.time_step_s >= c.max_route_s):
                self._route_from = None
                self._goal_dist = [g]          # the stall watch starts afresh
        elif self._stalled():
            self._route_from, self._route_steps = g, 0
        if self._route_from is not None:
            a = self.route_action(obs)
            if a is not None:
                if not self.route_steps:
                    self.routed_seeds.append(self._seed)
                self.route_steps += 1
                return a
        a = int(self.robot.act(obs))
        return self.shielded(obs, a) if self.config.shield_s > 0 else a

    def _unsafe(self, obs: np.ndarray, contact_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Each action's end of step ``(81, 2)`` and whether it is unsafe ``(81,)``: the
        look-ahead sees it colliding within the step, or it leaves less than ``contact_s`` s to
        a contact with a human after it, both moving on at their velocities."""
        la = self.learner.lookahead
        with torch.inference_mode():
            x = torch.as_tensor(obs[None], dtype=torch.float32, device=self.learner.device)
            humans_next = self.learner.predictor(x).repeat(N_ACTIONS, 1, 1)
            xa = x.repeat(N_ACTIONS, 1)
            actions = torch.arange(N_ACTIONS, device=x.device)
            r, done = la.estimate_reward(xa, actions, humans_next)
            _, _, p = la.displacement(xa, actions)
            reached = torch.hypot(xa[:, R_GOAL_DIST] - p[:, 0], p[:, 1]) < xa[:, R_RADIUS]
            tau = la.contact_after_step(xa, actions, humans_next)
            unsafe = (done & ~reached) | ((tau < contact_s) & ~done)
        return p.cpu().numpy().astype(np.float64), unsafe.cpu().numpy()

    def shielded(self, obs: np.ndarray, action: int) -> int:
        """``action``, or where it is unsafe at ``shield_s`` (:meth:`_unsafe`) and a safe one
        exists, the safe action of highest Q."""
        ends, unsafe = self._unsafe(obs, self.config.shield_s)
        if not unsafe[action] or unsafe.all():
            return action
        with torch.inference_mode():
            x = torch.as_tensor(obs[None], dtype=torch.float32, device=self.learner.device)
            q = self.learner.q(x)[0].cpu().numpy()
        return int(np.argmax(np.where(unsafe, -np.inf, q)))

    def route_action(self, obs: np.ndarray) -> int | None:
        """The route's action for ``obs`` (module docstring), ``None`` when no free route or no
        safe action exists."""
        la = self.learner.lookahead
        ends, unsafe = self._unsafe(obs, self.config.contact_s)
        for margin in (self.config.margin_m, 0.0):       # a squeeze only where nothing wider
            field, xs, ys = route_field(obs, la.wall_nodes,
                                        dataclasses.replace(self.config, margin_m=margin))
            value = np.where(unsafe, np.inf, field_at(field, xs, ys, ends))
            if np.isfinite(value).any():
                return int(np.argmin(value))
        return None
