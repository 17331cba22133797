"""ORCA's static-obstacle constraints, as RVO2 2.0.3 computes them.

RVO2 keeps obstacles as a linked list of vertices (each vertex starts an edge to the next one;
a polygon closes, a two-vertex obstacle is one wall whose two edges point at each other), marks
each vertex convex or not, and stores the edges in a k-d tree whose construction *splits* every
edge that crosses the supporting line of the edge chosen for a node (the split point becomes a
new, convex vertex). An agent's obstacle neighbours are the edges of that tree within
``(time_horizon_obst · max_speed + radius)`` whose outer (right) side it is on, sorted by
distance; their ORCA lines are built before the agents' ones and stay hard constraints in
linear programme 3. This module reproduces all three steps:

* :func:`build_obstacles` (Python, once per scenario): RVO2's ``addObstacle`` and
  ``buildObstacleTreeRecursive``, splitting included, into flat arrays (:class:`Obstacles`).
  Polygons may be given in either orientation; they are turned counter-clockwise, as RVO2
  requires. Obstacles are the scenario's: walls or simple polygons, convex or not; anything
  :func:`crowdnav_mz.scenario.obstacle_shape_error` refuses (repeated vertices, zero area,
  self-intersection, non-finite coordinates) raises :class:`ValueError` here too, so ORCA, the
  world and the other crowd models never see different shapes.
* :func:`obstacle_neighbors` (numba): ``queryObstacleTreeRecursive`` and
  ``insertObstacleNeighbor``, with an explicit stack in RVO2's visiting order.
* :func:`obstacle_orca_lines` (numba): the obstacle part of ``Agent::computeNewVelocity``.

Computed in float64 (RVO2 uses float32; see :mod:`.orca`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numba
import numpy as np

from crowdnav_mz.scenario import obstacle_shape_error

RVO_EPSILON = 1e-5
"""RVO2's only tolerance: lines whose direction determinant is at most this are parallel (and
the tree's side test allows this much slack)."""

LINE_PX, LINE_PY, LINE_DX, LINE_DY = 0, 1, 2, 3
"""Columns of a constraint line in the ``(L, 4)`` line buffers of ORCA: a point on the line and
its unit direction; the permitted half-plane lies to the left of the direction."""


@dataclass(frozen=True)
class Obstacles:
    """RVO2's obstacle vertices and k-d tree as arrays (``-1`` for none).

    ``point (k, 2)``, ``unit_dir (k, 2)`` (towards the next vertex), ``next``/``prev (k,)``,
    ``convex (k,)``; tree nodes ``node_obstacle``, ``node_left``, ``node_right (t,)``, ``root``.
    """

    point: np.ndarray
    unit_dir: np.ndarray
    next: np.ndarray
    prev: np.ndarray
    convex: np.ndarray
    node_obstacle: np.ndarray
    node_left: np.ndarray
    node_right: np.ndarray
    root: int

    @property
    def n_vertices(self) -> int:
        return len(self.point)


def _left_of(a, b, c) -> float:
    """RVO2 ``leftOf``: ``det(a − c, b − a)``, > 0 when ``c`` is left of the line a→b."""
    return (a[0] - c[0]) * (b[1] - a[1]) - (a[1] - c[1]) * (b[0] - a[0])


def build_obstacles(polygons: Sequence[Sequence[Sequence[float]]], *,
                    keep_orientation: bool = False, check_shapes: bool = True) -> Obstacles:
    """RVO2's obstacle list and k-d tree for ``polygons`` (each a sequence of ``(x, y)``; two
    vertices make a wall, more a simple polygon). Polygons are made counter-clockwise unless
    ``keep_orientation``. Raises :class:`ValueError` naming ``obstacles[k]`` for a shape
    :func:`crowdnav_mz.scenario.obstacle_shape_error` refuses; ``check_shapes=False`` keeps
    RVO2's own leniency instead (any finite vertex list without a zero-length edge: the RVO2
    reference scenes include self-intersecting polygons), for comparisons with RVO2 only."""
    point: list[list[float]] = []
    nxt: list[int] = []
    prv: list[int] = []
    unit: list[list[float]] = []
    convex: list[bool] = []
    for k, poly in enumerate(polygons):
        v = [list(map(float, p)) for p in poly]
        if any(len(p) != 2 for p in v):
            raise ValueError(f"obstacles[{k}] must be a sequence of (x, y) vertices, got {poly!r}")
        if check_shapes:
            problem = obstacle_shape_error(v)
            if problem is not None:
                raise ValueError(f"obstacles[{k}]: {problem}")
        elif len(v) < 2 or not all(math.isfinite(c) for p in v for c in p):
            raise ValueError(f"obstacles[{k}] needs at least two finite (x, y) vertices")
        if len(v) > 2 and not keep_orientation:
            area = sum(a[0] * b[1] - a[1] * b[0] for a, b in zip(v, v[1:] + v[:1]))
            if area < 0:
                v = v[::-1]
        first = len(point)
        m = len(v)
        for i in range(m):
            point.append(v[i])
            prv.append(first + (i - 1) % m)
            nxt.append(first + (i + 1) % m)
            d = np.subtract(v[(i + 1) % m], v[i])
            n = float(np.hypot(*d))
            if n == 0.0:
                raise ValueError(f"obstacles[{k}]: vertices[{(i + 1) % m}] repeats vertices[{i}]")
            unit.append((d / n).tolist())
            convex.append(True if m == 2 else _left_of(v[(i - 1) % m], v[i], v[(i + 1) % m]) >= 0.0)

    node_obstacle: list[int] = []
    node_left: list[int] = []
    node_right: list[int] = []

    def side(i1: int, j1: int) -> tuple[int, float]:
        """Where edge ``j1`` lies against the supporting line of edge ``i1``: 1 left, -1 right,
        0 across it (RVO2's tolerances), and ``leftOf`` of its start vertex."""
        i2, j2 = nxt[i1], nxt[j1]
        l1 = _left_of(point[i1], point[i2], point[j1])
        l2 = _left_of(point[i1], point[i2], point[j2])
        if l1 >= -RVO_EPSILON and l2 >= -RVO_EPSILON:
            return 1, l1
        if l1 <= RVO_EPSILON and l2 <= RVO_EPSILON:
            return -1, l1
        return 0, l1

    def build(ids: list[int]) -> int:
        if not ids:
            return -1
        n = len(ids)
        optimal, min_left, min_right = 0, n, n
        for i in range(n):
            left_size = right_size = 0
            for j in range(n):
                if i == j:
                    continue
                where, _ = side(ids[i], ids[j])
                left_size += where >= 0
                right_size += where <= 0
                if (max(left_size, right_size), min(left_size, right_size)) >= \
                        (max(min_left, min_right), min(min_left, min_right)):
                    break
            if (max(left_size, right_size), min(left_size, right_size)) < \
                    (max(min_left, min_right), min(min_left, min_right)):
                min_left, min_right, optimal = left_size, right_size, i
        left_ids: list[int] = []
        right_ids: list[int] = []
        i1, i2 = ids[optimal], nxt[ids[optimal]]
        for j in range(n):
            if j == optimal:
                continue
            j1, j2 = ids[j], nxt[ids[j]]
            where, l1 = side(i1, j1)
            if where == 1:
                left_ids.append(j1)
            elif where == -1:
                right_ids.append(j1)
            else:
                # Split edge j at the supporting line of edge i.
                a = np.subtract(point[i2], point[i1])
                t = ((a[0] * (point[j1][1] - point[i1][1]) - a[1] * (point[j1][0] - point[i1][0]))
                     / (a[0] * (point[j1][1] - point[j2][1]) - a[1] * (point[j1][0] - point[j2][0])))
                split = [point[j1][0] + t * (point[j2][0] - point[j1][0]),
                         point[j1][1] + t * (point[j2][1] - point[j1][1])]
                new = len(point)
                point.append(split)
                prv.append(j1)
                nxt.append(j2)
                convex.append(True)
                unit.append(list(unit[j1]))
                nxt[j1] = new
                prv[j2] = new
                if l1 > 0.0:
                    left_ids.append(j1)
                    right_ids.append(new)
                else:
                    right_ids.append(j1)
                    left_ids.append(new)
        node = len(node_obstacle)
        node_obstacle.append(i1)
        node_left.append(-1)
        node_right.append(-1)
        node_left[node] = build(left_ids)
        node_right[node] = build(right_ids)
        return node

    root = build(list(range(len(point))))
    return Obstacles(point=np.array(point, dtype=np.float64).reshape(-1, 2),
                     unit_dir=np.array(unit, dtype=np.float64).reshape(-1, 2),
                     next=np.array(nxt, dtype=np.int64), prev=np.array(prv, dtype=np.int64),
                     convex=np.array(convex, dtype=np.bool_),
                     node_obstacle=np.array(node_obstacle, dtype=np.int64),
                     node_left=np.array(node_left, dtype=np.int64),
                     node_right=np.array(node_right, dtype=np.int64), root=int(root))


@numba.njit(cache=True, inline="always")
def _lo(ax, ay, bx, by, cx, cy):
    return (ax - cx) * (by - ay) - (ay - cy) * (bx - ax)


@numba.njit(cache=True)
def obstacle_neighbors(px, py, range_sq, point, nxt, node_obstacle, node_left, node_right, root,
                       out_idx, out_dsq, stack_node, stack_state):
    """RVO2's obstacle neighbours of an agent at ``(px, py)``: edge (start-vertex) indices into
    ``out_idx`` sorted by squared distance (``out_dsq``); returns their count."""
    size = 0
    top = 0
    if root >= 0:
        stack_node[0] = root
        stack_state[0] = 0
        top = 1
    while top > 0:
        top -= 1
        node = stack_node[top]
        state = stack_state[top]
        o1 = node_obstacle[node]
        o2 = nxt[o1]
        left = _lo(point[o1, 0], point[o1, 1], point[o2, 0], point[o2, 1], px, py)
        if state == 0:
            stack_node[top] = node
            stack_state[top] = 1
            top += 1
            child = node_left[node] if left >= 0.0 else node_right[node]
            if child >= 0:
                stack_node[top] = child
                stack_state[top] = 0
                top += 1
            continue
        ex = point[o2, 0] - point[o1, 0]
        ey = point[o2, 1] - point[o1, 1]
        dist_sq_line = left * left / (ex * ex + ey * ey)
        if dist_sq_line < range_sq:
            if left < 0.0:
                # insertObstacleNeighbor: distance to the segment, insertion sort
                r = ((px - point[o1, 0]) * ex + (py - point[o1, 1]) * ey) / (ex * ex + ey * ey)
                if r < 0.0:
                    dx, dy = px - point[o1, 0], py - point[o1, 1]
                elif r > 1.0:
                    dx, dy = px - point[o2, 0], py - point[o2, 1]
                else:
                    dx, dy = px - (point[o1, 0] + r * ex), py - (point[o1, 1] + r * ey)
                dsq = dx * dx + dy * dy
                if dsq < range_sq:
                    i = size
                    size += 1
                    while i != 0 and dsq < out_dsq[i - 1]:
                        out_dsq[i] = out_dsq[i - 1]
                        out_idx[i] = out_idx[i - 1]
                        i -= 1
                    out_dsq[i] = dsq
                    out_idx[i] = o1
            child = node_right[node] if left >= 0.0 else node_left[node]
            if child >= 0:
                stack_node[top] = child
                stack_state[top] = 0
                top += 1
    return size


@numba.njit(cache=True, inline="always")
def _det(ax, ay, bx, by):
    return ax * by - ay * bx


@numba.njit(cache=True, inline="always")
def _cutoff_circle_line(lines, n, vx, vy, cx, cy, r):
    """The line tangent to the cut-off circle (centre ``c``, radius ``r``) facing ``v``."""
    wx, wy = vx - cx, vy - cy
    wn = math.sqrt(wx * wx + wy * wy)
    ux, uy = wx / wn, wy / wn
    lines[n, LINE_PX] = cx + r * ux
    lines[n, LINE_PY] = cy + r * uy
    lines[n, LINE_DX] = uy
    lines[n, LINE_DY] = -ux


@numba.njit(cache=True)
def obstacle_orca_lines(px, py, vx, vy, radius, time_horizon_obst, nbr, n_nbr, point, unit_dir,
                        nxt, prv, convex, lines):
    """The obstacle ORCA lines of one agent (RVO2 ``computeNewVelocity``, obstacle part) for its
    neighbour edges ``nbr[:n_nbr]``, written to ``lines[0:]``; returns their count."""
    inv = 1.0 / time_horizon_obst
    n_lines = 0
    radius_sq = radius * radius
    for k in range(n_nbr):
        o1 = nbr[k]
        o2 = nxt[o1]
        r1x, r1y = point[o1, 0] - px, point[o1, 1] - py
        r2x, r2y = point[o2, 0] - px, point[o2, 1] - py
        covered = False
        for j in range(n_lines):
            lpx, lpy, ldx, ldy = lines[j, LINE_PX], lines[j, LINE_PY], lines[j, LINE_DX], lines[j, LINE_DY]
            if (_det(inv * r1x - lpx, inv * r1y - lpy, ldx, ldy) - inv * radius >= -RVO_EPSILON
                    and _det(inv * r2x - lpx, inv * r2y - lpy, ldx, ldy) - inv * radius >= -RVO_EPSILON):
                covered = True
                break
        if covered:
            continue
        dist_sq1 = r1x * r1x + r1y * r1y
        dist_sq2 = r2x * r2x + r2y * r2y
        ovx, ovy = point[o2, 0] - point[o1, 0], point[o2, 1] - point[o1, 1]
        s = (-r1x * ovx - r1y * ovy) / (ovx * ovx + ovy * ovy)
        qx, qy = -r1x - s * ovx, -r1y - s * ovy
        dist_sq_line = qx * qx + qy * qy

        if s < 0.0 and dist_sq1 <= radius_sq:
            # Collision with the left vertex; ignored if non-convex.
            if convex[o1]:
                n = math.sqrt(dist_sq1)
                lines[n_lines, LINE_PX] = 0.0
                lines[n_lines, LINE_PY] = 0.0
                lines[n_lines, LINE_DX] = -r1y / n
                lines[n_lines, LINE_DY] = r1x / n
                n_lines += 1
            continue
        elif s > 1.0 and dist_sq2 <= radius_sq:
            # Collision with the right vertex; ignored if non-convex or if the next edge takes it.
            if convex[o2] and _det(r2x, r2y, unit_dir[o2, 0], unit_dir[o2, 1]) >= 0.0:
                n = math.sqrt(dist_sq2)
                lines[n_lines, LINE_PX] = 0.0
                lines[n_lines, LINE_PY] = 0.0
                lines[n_lines, LINE_DX] = -r2y / n
                lines[n_lines, LINE_DY] = r2x / n
                n_lines += 1
            continue
        elif s >= 0.0 and s < 1.0 and dist_sq_line <= radius_sq:
            # Collision with the edge.
            lines[n_lines, LINE_PX] = 0.0
            lines[n_lines, LINE_PY] = 0.0
            lines[n_lines, LINE_DX] = -unit_dir[o1, 0]
            lines[n_lines, LINE_DY] = -unit_dir[o1, 1]
            n_lines += 1
            continue

        # No collision: the legs (both from one vertex when the edge is seen obliquely).
        if s < 0.0 and dist_sq_line <= radius_sq:
            if not convex[o1]:
                continue
            o2 = o1
            leg1 = math.sqrt(dist_sq1 - radius_sq)
            llx = (r1x * leg1 - r1y * radius) / dist_sq1
            lly = (r1x * radius + r1y * leg1) / dist_sq1
            rlx = (r1x * leg1 + r1y * radius) / dist_sq1
            rly = (-r1x * radius + r1y * leg1) / dist_sq1
        elif s > 1.0 and dist_sq_line <= radius_sq:
            if not convex[o2]:
                continue
            o1 = o2
            leg2 = math.sqrt(dist_sq2 - radius_sq)
            llx = (r2x * leg2 - r2y * radius) / dist_sq2
            lly = (r2x * radius + r2y * leg2) / dist_sq2
            rlx = (r2x * leg2 + r2y * radius) / dist_sq2
            rly = (-r2x * radius + r2y * leg2) / dist_sq2
        else:
            if convex[o1]:
                leg1 = math.sqrt(dist_sq1 - radius_sq)
                llx = (r1x * leg1 - r1y * radius) / dist_sq1
                lly = (r1x * radius + r1y * leg1) / dist_sq1
            else:
                llx, lly = -unit_dir[o1, 0], -unit_dir[o1, 1]
            if convex[o2]:
                leg2 = math.sqrt(dist_sq2 - radius_sq)
                rlx = (r2x * leg2 + r2y * radius) / dist_sq2
                rly = (-r2x * radius + r2y * leg2) / dist_sq2
            else:
                rlx, rly = unit_dir[o1, 0], unit_dir[o1, 1]

        # A leg never points into the neighbouring edge at a convex vertex: take that edge's
        # cut-off line instead ("foreign" leg: no constraint if the velocity projects on it).
        left_nb = prv[o1]
        left_foreign = False
        right_foreign = False
        if convex[o1] and _det(llx, lly, -unit_dir[left_nb, 0], -unit_dir[left_nb, 1]) >= 0.0:
            llx, lly = -unit_dir[left_nb, 0], -unit_dir[left_nb, 1]
            left_foreign = True
        if convex[o2] and _det(rlx, rly, unit_dir[o2, 0], unit_dir[o2, 1]) <= 0.0:
            rlx, rly = unit_dir[o2, 0], unit_dir[o2, 1]
            right_foreign = True

        lcx, lcy = inv * (point[o1, 0] - px), inv * (point[o1, 1] - py)
        rcx, rcy = inv * (point[o2, 0] - px), inv * (point[o2, 1] - py)
        cvx, cvy = rcx - lcx, rcy - lcy
        same = o1 == o2
        t = 0.5 if same else ((vx - lcx) * cvx + (vy - lcy) * cvy) / (cvx * cvx + cvy * cvy)
        t_left = (vx - lcx) * llx + (vy - lcy) * lly
        t_right = (vx - rcx) * rlx + (vy - rcy) * rly

        if (t < 0.0 and t_left < 0.0) or (same and t_left < 0.0 and t_right < 0.0):
            # Project on the left cut-off circle.
            _cutoff_circle_line(lines, n_lines, vx, vy, lcx, lcy, radius * inv)
            n_lines += 1
            continue
        elif t > 1.0 and t_right < 0.0:
            # Project on the right cut-off circle.
            _cutoff_circle_line(lines, n_lines, vx, vy, rcx, rcy, radius * inv)
            n_lines += 1
            continue

        # Project on the left leg, the right leg or the cut-off line, whichever is closest.
        if t < 0.0 or t > 1.0 or same:
            d_cut = np.inf
        else:
            ax, ay = vx - (lcx + t * cvx), vy - (lcy + t * cvy)
            d_cut = ax * ax + ay * ay
        if t_left < 0.0:
            d_left = np.inf
        else:
            ax, ay = vx - (lcx + t_left * llx), vy - (lcy + t_left * lly)
            d_left = ax * ax + ay * ay
        if t_right < 0.0:
            d_right = np.inf
        else:
            ax, ay = vx - (rcx + t_right * rlx), vy - (rcy + t_right * rly)
            d_right = ax * ax + ay * ay

        if d_cut <= d_left and d_cut <= d_right:
            dx, dy = -unit_dir[o1, 0], -unit_dir[o1, 1]
            lines[n_lines, LINE_PX] = lcx + radius * inv * -dy
            lines[n_lines, LINE_PY] = lcy + radius * inv * dx
        elif d_left <= d_right:
            if left_foreign:
                continue
            dx, dy = llx, lly
            lines[n_lines, LINE_PX] = lcx + radius * inv * -dy
            lines[n_lines, LINE_PY] = lcy + radius * inv * dx
        else:
            if right_foreign:
                continue
            dx, dy = -rlx, -rly
            lines[n_lines, LINE_PX] = rcx + radius * inv * -dy
            lines[n_lines, LINE_PY] = rcy + radius * inv * dx
        lines[n_lines, LINE_DX] = dx
        lines[n_lines, LINE_DY] = dy
        n_lines += 1
    return n_lines


@numba.njit(cache=True)
def obstacle_lines_for(px, py, vx, vy, radius, max_speed, time_horizon_obst, point, unit_dir, nxt,
                       prv, convex, node_obstacle, node_left, node_right, root, lines, nbr_idx,
                       nbr_dsq, stack_node, stack_state):
    """Neighbour query and obstacle lines of one agent (``lines[:count]``); returns the count."""
    reach = time_horizon_obst * max_speed + radius
    n_nbr = obstacle_neighbors(px, py, reach * reach, point, nxt, node_obstacle, node_left,
                               node_right, root, nbr_idx, nbr_dsq, stack_node, stack_state)
    return obstacle_orca_lines(px, py, vx, vy, radius, time_horizon_obst, nbr_idx, n_nbr, point,
                               unit_dir, nxt, prv, convex, lines)


def scratch(obstacles: Obstacles, n_agent_lines: int) -> tuple[np.ndarray, ...]:
    """Buffers for :func:`obstacle_lines_for` plus ``n_agent_lines`` agent lines."""
    k = max(obstacles.n_vertices, 1)
    t = max(len(obstacles.node_obstacle), 1)
    return (np.empty((k + n_agent_lines, 4)), np.empty(k, np.int64), np.empty(k),
            np.empty(2 * t + 2, np.int64), np.empty(2 * t + 2, np.int64))
