"""The crowd world: a pymunk space holding one circle body per agent and the static obstacles.

State lives in numpy arrays, in one place (:attr:`World.position`, :attr:`World.velocity`,
:attr:`World.heading`, :attr:`World.radius`; agent 0 is the robot, agents ``1…n`` the humans).
A step integrates commanded velocities exactly, ``p ← p + v·dt``, as the reference world does
(agents are kinematic: they move at the velocity they are given; nothing pushes them).

Obstacles are walls (two vertices: one segment) or simple polygons (three or more vertices,
convex or not), checked by :func:`crowdnav_mz.scenario.obstacle_shape_error`. Each means its
real shape to every query, the same edges the humans' wall kernels and ORCA use
(:func:`crowdnav_mz.scenario.obstacle_edges`): in pymunk every edge is a radius-0
:class:`pymunk.Segment` (never a :class:`pymunk.Poly`, which would fill the convex hull), and
"inside a polygon" is the exact even-odd test of
:func:`crowdnav_mz._kernels.signed_wall_distance`, so a circle wholly inside a polygon is in
contact with it and a circle in a U-shaped polygon's opening is not.

The pymunk :class:`pymunk.Space` mirrors that state for geometric queries — contacts with
obstacles (swept circles over the step), nearest-obstacle distances and ray casts. Its kinematic
bodies are synchronised from the arrays lazily, the first time a query needs them after a step,
so a world without queries (the benchmark crowds have no obstacles) pays nothing for pymunk on
its hot path. Pymunk would integrate kinematic bodies with the same ``p + v·dt``; the arrays are
the single source of truth.

Units: metres, seconds, radians.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pymunk

from crowdnav_mz import _kernels
from crowdnav_mz.scenario import obstacle_edges, obstacle_shape_error

AGENT_CATEGORY = 0b01
OBSTACLE_CATEGORY = 0b10
_OBSTACLES_ONLY = pymunk.ShapeFilter(mask=OBSTACLE_CATEGORY)


def closest_approach(p_a: np.ndarray, v_a: np.ndarray, p_b: np.ndarray, v_b: np.ndarray,
                     dt: float) -> np.ndarray:
    """Smallest centre distance between agents moving linearly over ``[t, t + dt]``.

    ``p_*`` are positions at ``t``, ``v_*`` constant velocities over the step (broadcasting
    ``(..., 2)`` arrays). The relative motion ``d(τ) = Δp + Δv·τ`` is closest at
    ``τ* = clip(−Δp·Δv / |Δv|², 0, dt)`` (``τ* = 0`` when ``Δv = 0``).
    """
    dp = p_b - p_a
    dv = v_b - v_a
    a = np.einsum("...i,...i->...", dv, dv)
    b = np.einsum("...i,...i->...", dp, dv)
    with np.errstate(divide="ignore", invalid="ignore"):
        tau = np.where(a > 0.0, np.clip(-b / np.where(a > 0.0, a, 1.0), 0.0, dt), 0.0)
    closest = dp + dv * tau[..., None]
    return np.sqrt(np.einsum("...i,...i->...", closest, closest))


class World:
    """Agents as kinematic pymunk circles plus static obstacle shapes, state in numpy arrays.

    Parameters
    ----------
    radii:
        ``(n_agents,)`` agent radii in metres (agent 0 is the robot).
    obstacles:
        Sequences of ``(x, y)`` vertices: two make a wall segment, three or more a simple
        polygon (either orientation, closed implicitly; convex or not). A degenerate or
        self-intersecting one raises :class:`ValueError` naming ``obstacles[k]``.
    time_step_s:
        The step of :meth:`integrate`.
    """

    def __init__(self, radii: np.ndarray, obstacles: Sequence[Sequence[Sequence[float]]] = (),
                 time_step_s: float = 0.25) -> None:
        self.radius = np.asarray(radii, dtype=np.float64).copy()
        if self.radius.ndim != 1 or np.any(self.radius <= 0) or not np.all(np.isfinite(self.radius)):
            raise ValueError(f"radii must be a 1-D array of positive numbers, got {radii!r}")
        if not time_step_s > 0:
            raise ValueError(f"time_step_s must be > 0, got {time_step_s!r}")
        self.time_step_s = float(time_step_s)
        n = len(self.radius)
        self.position = np.zeros((n, 2))
        self.velocity = np.zeros((n, 2))
        self.heading = np.zeros(n)
        self.prev_position = np.zeros((n, 2))

        self.space = pymunk.Space()
        self.bodies: list[pymunk.Body] = []
        self.circles: list[pymunk.Circle] = []
        for r in self.radius:
            body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            shape = pymunk.Circle(body, float(r))
            shape.filter = pymunk.ShapeFilter(categories=AGENT_CATEGORY)
            self.space.add(body, shape)
            self.bodies.append(body)
            self.circles.append(shape)
        self.obstacles = [np.asarray(o, dtype=np.float64) for o in obstacles]
        for k, verts in enumerate(self.obstacles):
            if verts.ndim != 2 or verts.shape[1] != 2 or len(verts) < 2:
                raise ValueError(f"obstacles[{k}] needs at least two (x, y) vertices, got {verts!r}")
            problem = obstacle_shape_error(verts.tolist())
            if problem is not None:
                raise ValueError(f"obstacles[{k}]: {problem}")
        # Every obstacle edge (k, 4) and the polygon it bounds (k,) (0: a wall).
        self.walls, self.wall_polygon = obstacle_edges(self.obstacles)
        self.obstacle_shapes: list[pymunk.Shape] = []
        for x1, y1, x2, y2 in self.walls.tolist():
            shape = pymunk.Segment(self.space.static_body, (x1, y1), (x2, y2), 0.0)
            shape.filter = pymunk.ShapeFilter(categories=OBSTACLE_CATEGORY)
            self.space.add(shape)
            self.obstacle_shapes.append(shape)
        self._synced = False

    def set_radii(self, radii: np.ndarray) -> None:
        """Change every agent's radius (randomised humans draw theirs each episode)."""
        r = np.asarray(radii, dtype=np.float64)
        if r.shape != self.radius.shape or np.any(r <= 0) or not np.all(np.isfinite(r)):
            raise ValueError(f"radii must be {len(self.radius)} positive numbers, got {radii!r}")
        self.radius[:] = r
        for shape, value in zip(self.circles, r.tolist()):
            shape.unsafe_set_radius(value)
        self._synced = False

    @property
    def n_agents(self) -> int:
        return len(self.radius)

    # ----------------------------------------------------------------------------- state
    def set_state(self, position: np.ndarray, velocity: np.ndarray | None = None,
                  heading: np.ndarray | None = None) -> None:
        """Place every agent (arrays of shape ``(n_agents, 2)`` and ``(n_agents,)``)."""
        self.position = np.array(position, dtype=np.float64).reshape(self.n_agents, 2)
        self.prev_position = self.position.copy()
        self.velocity = (np.zeros((self.n_agents, 2)) if velocity is None
                         else np.array(velocity, dtype=np.float64).reshape(self.n_agents, 2))
        if heading is not None:
            self.heading = np.array(heading, dtype=np.float64).reshape(self.n_agents)
        self._synced = False

    def integrate(self, velocity: np.ndarray) -> None:
        """Advance one step: ``prev_position ← position``, ``position ← position + v·dt``."""
        self.prev_position = self.position
        self.velocity = velocity
        self.position = self.position + velocity * self.time_step_s
        self._synced = False

    def state(self) -> dict[str, np.ndarray]:
        """A copy of the world state as arrays: positions, velocities, headings, radii."""
        return {"position": self.position.copy(), "velocity": self.velocity.copy(),
                "heading": self.heading.copy(), "radius": self.radius.copy()}

    # ------------------------------------------------------------------------- queries
    def sync(self) -> None:
        """Copy the arrays into the pymunk bodies (done lazily by every query)."""
        if self._synced:
            return
        for body, p, v in zip(self.bodies, self.position.tolist(), self.velocity.tolist()):
            body.position = p
            body.velocity = v
        for body in self.bodies:
            self.space.reindex_shapes_for_body(body)
        self._synced = True

    def closest_approach_to(self, agent: int, others: np.ndarray | slice = slice(None)) -> np.ndarray:
        """Closest surface distance (m) between ``agent`` and ``others`` during the last step,
        under linear relative motion (negative: the circles overlapped)."""
        idx = np.arange(self.n_agents)[others]
        centre = closest_approach(self.prev_position[agent], self.velocity[agent],
                                  self.prev_position[idx], self.velocity[idx], self.time_step_s)
        return centre - self.radius[agent] - self.radius[idx]

    def obstacle_contact_during_step(self, agent: int) -> bool:
        """Whether ``agent``'s circle, swept from its previous to its current position, touches
        an obstacle: the swept circle meets an edge (pymunk segment query with the agent's
        radius against the edge segments), or the circle ends inside a polygon (a sweep that
        meets no edge stays wholly inside or wholly outside each polygon)."""
        if not self.obstacle_shapes:
            return False
        a = tuple(self.prev_position[agent])
        b = tuple(self.position[agent])
        r = float(self.radius[agent])
        if self.space.segment_query_first(a, b, r, _OBSTACLES_ONLY) is not None:
            return True
        return self.obstacle_distance(agent) < 0.0

    def obstacle_distance(self, agent: int, max_distance: float = 1e3) -> float:
        """Surface distance (m) from ``agent``'s circle to the nearest obstacle: the centre's
        distance to the nearest edge (negated when the centre is inside a polygon) minus the
        radius, so negative on contact; inf with no obstacle within ``max_distance``. It is
        :func:`crowdnav_mz._kernels.signed_wall_distance`, the humans' wall distance."""
        if not self.obstacle_shapes:
            return float("inf")
        x, y = self.position[agent].tolist()
        d = float(_kernels.signed_wall_distance(x, y, self.walls, self.wall_polygon))
        if d > max_distance:
            return float("inf")
        return d - float(self.radius[agent])

    def ray_cast(self, origin: Sequence[float], angles: np.ndarray, max_range_m: float,
                 include_agents: bool = True, exclude: int | None = None) -> np.ndarray:
        """Distances along rays from ``origin`` at world-frame ``angles`` to the first agent or
        obstacle edge hit, ``max_range_m`` where nothing is hit (0 on every ray when ``origin``
        is inside a polygon). ``exclude`` skips one agent (the one casting the rays)."""
        self.sync()
        angles = np.asarray(angles, dtype=np.float64)
        ox, oy = float(origin[0]), float(origin[1])
        if self.obstacle_shapes and _kernels.signed_wall_distance(ox, oy, self.walls,
                                                                  self.wall_polygon) < 0.0:
            return np.zeros(angles.shape)
        mask = OBSTACLE_CATEGORY | (AGENT_CATEGORY if include_agents else 0)
        filt = pymunk.ShapeFilter(mask=mask)
        skip = None if exclude is None else list(self.bodies[exclude].shapes)[0]
        out = np.full(angles.shape, float(max_range_m))
        for k, ang in enumerate(angles.ravel()):
            end = (ox + max_range_m * np.cos(ang), oy + max_range_m * np.sin(ang))
            best = max_range_m
            for hit in self.space.segment_query((ox, oy), end, 0.0, filt):
                if hit.shape is skip:
                    continue
                best = min(best, hit.alpha * max_range_m)
            out.flat[k] = best
        return out
