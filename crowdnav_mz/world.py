"""The crowd world: a pymunk space holding one circle body per agent and the static obstacles.

The world is the sole owner of the agents' state and of the geometry computed from it. State
lives in numpy arrays, in one place (:attr:`World.position`, :attr:`World.velocity`,
:attr:`World.heading`, :attr:`World.radius`, and :attr:`World.prev_position`, the positions
before the last step; agent 0 is the robot, agents ``1…n`` the humans), handed out as arrays.

A step (:meth:`World.step`) integrates the commanded velocities exactly, ``p ← p + v·dt``, as
the reference world does (agents are kinematic: they move at the velocity they are given;
nothing pushes them), and measures it in the same compiled pass
(:func:`crowdnav_mz._kernels.advance`): the robot's closest approach to every human during the
step and each human's end-of-step gap to the nearest other human. The closest approach under
linear relative motion has one implementation, :func:`crowdnav_mz._kernels.closest_approach`,
used by the step and by :meth:`World.closest_approach_to`.

Obstacles are walls (two vertices: one segment) or simple polygons (three or more vertices,
convex or not), checked by :func:`crowdnav_mz.scenario.obstacle_shape_error`. Each means its
real shape to every query, the same edges the crowd models and ORCA use
(:func:`crowdnav_mz.scenario.obstacle_edges`): in pymunk every edge is a radius-0
:class:`pymunk.Segment` (never a :class:`pymunk.Poly`, which would fill the convex hull), and
"inside a polygon" is the exact even-odd test of
:func:`crowdnav_mz._kernels.signed_wall_distance`, so a circle wholly inside a polygon is in
contact with it and a circle in a U-shaped polygon's opening is not.

Wall contact has one path for every agent, robot and humans alike: the humans' wall contact
(:mod:`crowdnav_mz.human_env`) is an end-of-step :meth:`World.obstacle_gaps` below 0; the
robot's obstacle collision (:mod:`crowdnav_mz.env`) is :meth:`World.obstacle_contact_during_step`,
contact at any time during the step (the compiled swept-circle test
:func:`crowdnav_mz._kernels.swept_wall_contact`, which the batched world makes too).

The pymunk :class:`pymunk.Space` mirrors that state for geometric queries (ray casts). Its
kinematic bodies are synchronised from the arrays lazily, the first time a query needs them after
a step, so a world without queries pays nothing for pymunk on its hot path. The arrays are the single source of truth.

Units: metres, seconds, radians.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pymunk

from crowdnav_mz import _kernels
from crowdnav_mz.scenario import obstacle_edges, obstacle_shape_error
from crowdnav_mz.spaces import DEFAULT_TIME_STEP_S

AGENT_CATEGORY = 0b01
OBSTACLE_CATEGORY = 0b10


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
        The time step of :meth:`step` (s); the environment passes its scenario's.
    """

    def __init__(self, radii: np.ndarray, obstacles: Sequence[Sequence[Sequence[float]]] = (),
                 time_step_s: float = DEFAULT_TIME_STEP_S) -> None:
        self.radius = np.asarray(radii, dtype=np.float64).copy()
        if self.radius.ndim != 1 or np.any(self.radius <= 0) or not np.all(np.isfinite(self.radius)):
            raise ValueError(f"radii must be a 1-D array of positive numbers, got {radii!r}")
        if not time_step_s > 0:
            raise ValueError(f"time_step_s must be > 0, got {time_step_s!r}")
        self._time_step_s = float(time_step_s)
        n = len(self.radius)
        self.position = np.zeros((n, 2))
        self.velocity = np.zeros((n, 2))
        self.heading = np.zeros(n)
        self.prev_position = np.zeros((n, 2))
        self.robot_approach = np.full(max(n - 1, 0), np.inf)
        """The last :meth:`step`'s closest robot–human surface distances (m), one per human."""
        self.human_gap = np.full(max(n - 1, 0), np.inf)
        """The last :meth:`step`'s end-of-step gap (m) from each human to its nearest other human."""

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
        # Every obstacle edge (k, 4) x1, y1, x2, y2 and the polygon it bounds (k,) (0: a wall).
        self.walls, self.wall_polygon = obstacle_edges(self.obstacles)
        self.wall_outward = _outward_normals(self.obstacles, self.walls, self.wall_polygon)
        """Each edge's outward unit normal ``(k, 2)`` (a polygon's edges; zeros for a two-sided
        wall): which side of an edge the robot's wall nodes see it from."""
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

    @property
    def time_step_s(self) -> float:
        """The time step of :meth:`step` (s)."""
        return self._time_step_s

    @property
    def has_obstacles(self) -> bool:
        """Whether the world has any obstacle."""
        return bool(self.obstacle_shapes)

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
        self.robot_approach = np.full(max(self.n_agents - 1, 0), np.inf)
        self.human_gap = np.full(max(self.n_agents - 1, 0), np.inf)
        self._synced = False

    def step(self, velocity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Advance one step with ``velocity`` ``(n_agents, 2)`` (m/s) held over it, and measure it.

        ``prev_position ← position``, ``position ← position + velocity·dt``, ``velocity`` kept
        (a copy) as :attr:`velocity`. Returns, for the humans (agents ``1…n``):

        * ``robot_approach`` ``(n,)``: the closest surface distance (m) between the robot and
          each human during the step, under linear relative motion (negative: they overlapped);
          :meth:`closest_approach_to` ``(0, slice(1, None))``;
        * ``human_gap`` ``(n,)``: each human's end-of-step surface distance (m) to the nearest
          other human (inf with one human).

        Both come from the same compiled pass as the integration
        (:func:`crowdnav_mz._kernels.advance`), and stay readable until the next step as
        :attr:`robot_approach` and :attr:`human_gap`.
        """
        velocity = np.array(velocity, dtype=np.float64)
        if velocity.shape != self.position.shape:
            raise ValueError(f"velocity must have shape {self.position.shape}, got {velocity.shape}")
        position = np.empty_like(self.position)
        n = max(self.n_agents - 1, 0)
        robot_approach, human_gap = np.empty(n), np.empty(n)
        _kernels.advance(self.position, velocity, self.radius, self._time_step_s, position,
                         robot_approach, human_gap)
        self.prev_position = self.position
        self.position = position
        self.velocity = velocity
        self._synced = False
        self.robot_approach, self.human_gap = robot_approach, human_gap
        return robot_approach, human_gap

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
        """Closest surface distance (m) between ``agent`` and ``others`` (indices or a slice)
        during the last step, under linear relative motion (negative: the circles overlapped):
        :func:`crowdnav_mz._kernels.closest_approach`, as :meth:`step` measures it."""
        idx = np.ascontiguousarray(np.arange(self.n_agents)[others], dtype=np.int64)
        out = np.empty(len(idx))
        _kernels.closest_approaches(self.prev_position, self.velocity, self.radius,
                                    self._time_step_s, int(agent), idx, out)
        return out

    def obstacle_gaps(self, agents: Sequence[int] | slice = slice(None)) -> np.ndarray:
        """End-of-step surface distance (m) from each of ``agents``' circles (indices or a slice;
        default all) to the nearest obstacle: the centre's distance to the nearest edge
        (negated when the centre is inside a polygon) minus the radius, so negative on overlap;
        inf without obstacles."""
        position = self.position[agents]
        radius = self.radius[agents]
        out = np.full(len(radius), np.inf)
        if self.obstacle_shapes:
            _kernels.wall_gaps(position, radius, self.walls, self.wall_polygon, out)
        return out

    def obstacle_distance(self, agent: int) -> float:
        """:meth:`obstacle_gaps` of one agent, as a float."""
        return float(self.obstacle_gaps([agent])[0])

    def obstacle_contact_during_step(self, agents: int | Sequence[int]) -> bool | np.ndarray:
        """Whether each of ``agents`` (one index: a bool; a sequence: a bool array) touched an
        obstacle during the last step: its circle, swept from its previous to its current
        position, comes closer than its radius to an edge, or it ends overlapping an obstacle
        (:meth:`obstacle_gaps` below 0: a sweep that meets no edge stays wholly inside or wholly
        outside each polygon) — :func:`crowdnav_mz._kernels.swept_wall_contact`, the test the
        batched world (:mod:`crowdnav_mz.batched`) makes too."""
        single = np.ndim(agents) == 0
        idx = np.atleast_1d(np.asarray(agents, dtype=np.int64))
        contact = np.zeros(len(idx), dtype=bool)
        if self.obstacle_shapes:
            p0, p1, r = self.prev_position, self.position, self.radius
            for k, a in enumerate(idx.tolist()):
                contact[k] = _kernels.swept_wall_contact(p0[a, 0], p0[a, 1], p1[a, 0], p1[a, 1],
                                                         r[a], self.walls, self.wall_polygon)
        return bool(contact[0]) if single else contact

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


def _outward_normals(obstacles: Sequence[np.ndarray], walls: np.ndarray, polygon: np.ndarray
                     ) -> np.ndarray:
    """The outward unit normal of every polygon edge of ``walls`` (zeros for the walls): the
    right-hand normal of each edge of a counter-clockwise polygon, the left-hand one of a
    clockwise polygon (orientation from the shoelace sum)."""
    out = np.zeros((len(walls), 2))
    for e in range(len(walls)):
        if polygon[e] == 0:
            continue
        v = obstacles[polygon[e] - 1]
        area2 = float(np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1]))
        ex, ey = walls[e, 2] - walls[e, 0], walls[e, 3] - walls[e, 1]
        n = np.array([ey, -ex]) if area2 > 0 else np.array([-ey, ex])
        out[e] = n / np.hypot(ex, ey)
    return out
