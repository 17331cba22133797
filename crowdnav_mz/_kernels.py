"""Compiled (numba) kernels of one environment step: integration, closest approaches, goal
distances, wall distances and both observation layouts. Pure functions on arrays; the world and
the environment do the bookkeeping in Python around one call of each.

Agent 0 is the robot, agents ``1…n`` the humans; the observation columns are the names of
:mod:`crowdnav_mz.spaces` (read here as compile-time constants), tabled in :mod:`crowdnav_mz.env`.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from crowdnav_mz.spaces import (GX, GY, H_PX, H_PY, H_RADIUS_SUM, H_VX, H_VY, HUMAN_DIM, N_DX,
                                N_DY, N_IS_ROBOT, N_MASK, N_RADIUS, N_VX, N_VY, NEIGHBOR_DIM, PX,
                                PY, R_GOAL_DIST, R_GOAL_HEADING, R_HEADING, R_PX, R_PY, R_RADIUS,
                                R_V_PREF, R_VX, R_VY, RADIUS, ROBOT_DIM, SELF_DIM, V_PREF, VX, VY,
                                W_AHEAD, W_BACK, W_DX, W_DY, W_MASK, W_PX, W_PY, WALL_DIM)

_jit = numba.njit(cache=True, fastmath=False, nogil=True)
_GAP_WINDOW = 1e-9
"""How far above a human's smallest sqrt-estimated gap (m) :func:`advance` still computes the
exact hypot gap: far more than the estimate's error (a few ulps of metres), far less than any
real difference."""


@_jit
def first_bad_velocity(v: np.ndarray, limit: np.ndarray) -> int:
    """Index of the first row of ``v`` that is non-finite or has a component beyond ``±limit``,
    or -1 when all rows are valid."""
    for i in range(v.shape[0]):
        for k in range(2):
            x = v[i, k]
            if not math.isfinite(x) or abs(x) > limit[i]:
                return i
    return -1


@_jit
def limit_speed(v: np.ndarray, v_max: np.ndarray) -> None:
    """Scale rows of ``v`` longer than ``v_max`` down to ``v_max`` (in place)."""
    for i in range(v.shape[0]):
        s = math.hypot(v[i, 0], v[i, 1])
        if s > v_max[i]:
            f = v_max[i] / s
            v[i, 0] *= f
            v[i, 1] *= f


@numba.njit(cache=True, fastmath=False, nogil=True, inline="always")
def closest_approach(dpx, dpy, dvx, dvy, dt):
    """Smallest centre distance over ``[t, t + dt]`` between two agents moving linearly, from
    their relative position ``Δp = (dpx, dpy)`` at ``t`` and relative velocity ``Δv = (dvx, dvy)``
    (other minus own, or the reverse: the distance is the same).

    The relative motion ``d(τ) = Δp + Δv·τ`` is closest at ``τ* = clip(−Δp·Δv / |Δv|², 0, dt)``
    (``τ* = 0`` when ``Δv = 0``). The one implementation of the formula in the environment: the
    step (:func:`advance`) and the world's query (:func:`closest_approaches`) call it; the
    planner's batched torch estimate (:func:`crowdnav_mz.agents.planning.closest_approach`) is
    the same formula over the step's displacements.
    """
    vv = dvx * dvx + dvy * dvy
    tau = 0.0
    if vv > 0.0:
        tau = -(dpx * dvx + dpy * dvy) / vv
        tau = min(max(tau, 0.0), dt)
    cx = dpx + dvx * tau
    cy = dpy + dvy * tau
    return math.sqrt(cx * cx + cy * cy)


@_jit
def advance(pos, vel, radius, dt, new_pos, d_robot, h_gap):
    """One kinematic step, ``new_pos = pos + vel·dt``, and the step's distances.

    Writes ``d_robot[i]``: closest surface distance robot–human ``i`` during the step under linear
    relative motion (:func:`closest_approach` minus both radii); ``h_gap[i]``: smallest
    end-of-step surface distance from human ``i`` to another human (inf with one human).
    """
    n_all = pos.shape[0]
    n = n_all - 1
    for a in range(n_all):
        new_pos[a, 0] = pos[a, 0] + vel[a, 0] * dt
        new_pos[a, 1] = pos[a, 1] + vel[a, 1] * dt
    for i in range(n):
        a = i + 1
        d_robot[i] = closest_approach(pos[a, 0] - pos[0, 0], pos[a, 1] - pos[0, 1],
                                      vel[a, 0] - vel[0, 0], vel[a, 1] - vel[0, 1], dt) \
            - radius[0] - radius[a]
        h_gap[i] = np.inf
    # The gaps are hypot distances minus the radii. A cheap sqrt pass finds, for each human,
    # the pairs within _GAP_WINDOW of its smallest gap (sqrt and hypot differ by a few ulps, far
    # less), and only those get the hypot: the minimum is the same number as over all pairs.
    approx = np.empty((n, n))
    best = np.full(n, np.inf)
    for i in range(n):
        a = i + 1
        for j in range(i + 1, n):
            b = j + 1
            dx = new_pos[b, 0] - new_pos[a, 0]
            dy = new_pos[b, 1] - new_pos[a, 1]
            g = math.sqrt(dx * dx + dy * dy) - radius[a] - radius[b]
            approx[i, j] = g
            if g < best[i]:
                best[i] = g
            if g < best[j]:
                best[j] = g
    for i in range(n):
        a = i + 1
        for j in range(i + 1, n):
            near_i = approx[i, j] <= best[i] + _GAP_WINDOW
            near_j = approx[i, j] <= best[j] + _GAP_WINDOW
            if not (near_i or near_j):
                continue
            b = j + 1
            g = math.hypot(new_pos[b, 0] - new_pos[a, 0], new_pos[b, 1] - new_pos[a, 1]) \
                - radius[a] - radius[b]
            if near_i and g < h_gap[i]:
                h_gap[i] = g
            if near_j and g < h_gap[j]:
                h_gap[j] = g


@_jit
def closest_approaches(pos, vel, radius, dt, agent, others, out):
    """``out[k]``: closest surface distance between ``agent`` and agent ``others[k]`` over a step
    from ``pos`` at velocities ``vel`` (:func:`closest_approach` minus both radii)."""
    for k in range(others.shape[0]):
        b = others[k]
        out[k] = closest_approach(pos[b, 0] - pos[agent, 0], pos[b, 1] - pos[agent, 1],
                                  vel[b, 0] - vel[agent, 0], vel[b, 1] - vel[agent, 1], dt) \
            - radius[agent] - radius[b]


@_jit
def goal_distances(before, after, robot_goal, human_goals, h_goal_before, h_goal_after):
    """Each human's distance to its goal at the positions ``before`` and ``after`` a step
    (``(n + 1, 2)``, robot first) into ``h_goal_before/after``; returns the robot's, before and
    after."""
    for i in range(human_goals.shape[0]):
        a = i + 1
        h_goal_before[i] = math.hypot(human_goals[i, 0] - before[a, 0],
                                      human_goals[i, 1] - before[a, 1])
        h_goal_after[i] = math.hypot(human_goals[i, 0] - after[a, 0],
                                     human_goals[i, 1] - after[a, 1])
    return (math.hypot(robot_goal[0] - before[0, 0], robot_goal[1] - before[0, 1]),
            math.hypot(robot_goal[0] - after[0, 0], robot_goal[1] - after[0, 1]))


@_jit
def observe(pos, vel, radius, robot_heading, robot_goal, human_goals, human_v_pref, robot_v_pref,
            robot_visible, robot_obs, human_obs):
    """Fill the robot observation ``(ROBOT_DIM + HUMAN_DIM·n,)`` and the human observations
    ``(n, SELF_DIM + NEIGHBOR_DIM·n)`` (columns of :mod:`crowdnav_mz.spaces`)."""
    n = pos.shape[0] - 1
    gx = robot_goal[0] - pos[0, 0]
    gy = robot_goal[1] - pos[0, 1]
    rot = math.atan2(gy, gx)
    c = math.cos(rot)
    s = math.sin(rot)
    robot_obs[R_PX] = 0.0
    robot_obs[R_PY] = 0.0
    robot_obs[R_VX] = vel[0, 0] * c + vel[0, 1] * s
    robot_obs[R_VY] = -vel[0, 0] * s + vel[0, 1] * c
    robot_obs[R_RADIUS] = radius[0]
    robot_obs[R_GOAL_DIST] = math.sqrt(gx * gx + gy * gy)
    robot_obs[R_GOAL_HEADING] = 0.0
    robot_obs[R_V_PREF] = robot_v_pref
    th = robot_heading - rot
    robot_obs[R_HEADING] = (th + math.pi) % (2.0 * math.pi) - math.pi
    for i in range(n):
        a = i + 1
        rx = pos[a, 0] - pos[0, 0]
        ry = pos[a, 1] - pos[0, 1]
        o = ROBOT_DIM + HUMAN_DIM * i
        robot_obs[o + H_PX] = rx * c + ry * s
        robot_obs[o + H_PY] = -rx * s + ry * c
        robot_obs[o + H_VX] = vel[a, 0] * c + vel[a, 1] * s
        robot_obs[o + H_VY] = -vel[a, 0] * s + vel[a, 1] * c
        robot_obs[o + H_RADIUS_SUM] = radius[a] + radius[0]

    # Centre distances, compared squared (the same order as the distances themselves), each
    # pair once.
    d2 = np.empty((n + 1, n + 1))
    for a in range(n + 1):
        d2[a, a] = 0.0
        for b in range(a + 1, n + 1):
            dx = pos[b, 0] - pos[a, 0]
            dy = pos[b, 1] - pos[a, 1]
            d2[a, b] = d2[b, a] = dx * dx + dy * dy
    dist = np.empty(n + 1)
    order = np.empty(n + 1, dtype=np.int64)
    for i in range(n):
        a = i + 1
        row = human_obs[i]
        row[PX] = pos[a, 0]
        row[PY] = pos[a, 1]
        row[VX] = vel[a, 0]
        row[VY] = vel[a, 1]
        row[RADIUS] = radius[a]
        row[GX] = human_goals[i, 0]
        row[GY] = human_goals[i, 1]
        row[V_PREF] = human_v_pref[i]
        # Candidates sorted by centre distance (insertion sort; ties keep index order).
        m = 0
        for b in range(n + 1):
            if b == a or (b == 0 and not robot_visible):
                continue
            d = d2[a, b]
            k = m
            while k > 0 and dist[k - 1] > d:
                dist[k] = dist[k - 1]
                order[k] = order[k - 1]
                k -= 1
            dist[k] = d
            order[k] = b
            m += 1
        for k in range(m):
            b = order[k]
            o = SELF_DIM + NEIGHBOR_DIM * k
            row[o + N_DX] = pos[b, 0] - pos[a, 0]
            row[o + N_DY] = pos[b, 1] - pos[a, 1]
            row[o + N_VX] = vel[b, 0]
            row[o + N_VY] = vel[b, 1]
            row[o + N_RADIUS] = radius[b]
            row[o + N_IS_ROBOT] = 1.0 if b == 0 else 0.0
            row[o + N_MASK] = 1.0
        for j in range(SELF_DIM + NEIGHBOR_DIM * m, row.shape[0]):
            row[j] = 0.0                          # padding slots


@_jit
def signed_wall_distance(x, y, walls, closed):
    """Distance from ``(x, y)`` to the nearest segment of ``walls`` ``(k, 4)`` (``inf`` without
    walls), negative when the point is inside a closed polygon.

    ``closed[k]`` says which polygon segment ``k`` bounds: ``0`` for an open wall, the same
    non-zero id for the (consecutive) edges of one polygon
    (:func:`crowdnav_mz.scenario.obstacle_edges`). Inside is the even-odd rule per polygon, and
    a point inside any polygon is inside: overlapping polygons mean their union.
    """
    best = np.inf
    inside = False
    crossings = 0
    current = 0
    for k in range(walls.shape[0]):
        ax, ay, bx, by = walls[k, 0], walls[k, 1], walls[k, 2], walls[k, 3]
        ex, ey = bx - ax, by - ay
        len2 = ex * ex + ey * ey
        t = 0.0
        if len2 > 0.0:
            t = min(1.0, max(0.0, ((x - ax) * ex + (y - ay) * ey) / len2))
        d = math.hypot(x - ax - t * ex, y - ay - t * ey)
        if d < best:
            best = d
        polygon = int(closed[k])
        if polygon != current:                 # the edges of the next polygon begin
            inside = inside or crossings % 2 == 1
            crossings = 0
            current = polygon
        if polygon != 0 and (ay > y) != (by > y):
            if x < ax + (y - ay) * ex / ey:
                crossings += 1
    inside = inside or crossings % 2 == 1
    return -best if inside else best


@_jit
def wall_gaps(pos, radius, walls, closed, out):
    """Surface distance of each circle ``pos[i]``, ``radius[i]`` to the walls into ``out``
    (:func:`signed_wall_distance` minus the radius: negative when it overlaps one)."""
    for i in range(pos.shape[0]):
        out[i] = signed_wall_distance(pos[i, 0], pos[i, 1], walls, closed) - radius[i]


@_jit
def robot_wall_nodes(px, py, rot, walls, outward, range_m, out, dist):
    """Fill the robot observation's wall nodes ``out`` ``(w, WALL_DIM)`` (zeroed first) for a
    robot at ``(px, py)`` whose frame's x axis is at angle ``rot``: the nearest ``w`` edges of
    ``walls`` ``(k, 4)`` whose closest point is within ``range_m``, nearest first (ties: the
    lower edge index). ``outward`` ``(k, 2)``: each polygon edge's outward unit normal (zeros for a
    two-sided wall); a polygon edge counts only when the robot is strictly on its outer side.
    ``dist`` ``(k,)`` is scratch space. Columns: :mod:`crowdnav_mz.spaces` (``W_*``)."""
    w = out.shape[0]
    k = walls.shape[0]
    for i in range(w):
        for j in range(WALL_DIM):
            out[i, j] = 0.0
    if w == 0:
        return
    c = math.cos(rot)
    s = math.sin(rot)
    for e in range(k):
        ax, ay = walls[e, 0], walls[e, 1]
        ex, ey = walls[e, 2] - ax, walls[e, 3] - ay
        len2 = ex * ex + ey * ey
        t = min(1.0, max(0.0, ((px - ax) * ex + (py - ay) * ey) / len2))
        qx, qy = ax + t * ex, ay + t * ey
        d = math.hypot(px - qx, py - qy)
        nx, ny = outward[e, 0], outward[e, 1]
        if (nx != 0.0 or ny != 0.0) and (px - qx) * nx + (py - qy) * ny <= 0.0:
            d = np.inf                              # a polygon edge facing away from the robot
        dist[e] = d if d <= range_m else np.inf
    for i in range(w):
        best = -1
        for e in range(k):
            if dist[e] < np.inf and (best < 0 or dist[e] < dist[best]):
                best = e
        if best < 0:
            return
        ax, ay = walls[best, 0], walls[best, 1]
        ex, ey = walls[best, 2] - ax, walls[best, 3] - ay
        length = math.sqrt(ex * ex + ey * ey)
        ux, uy = ex / length, ey / length
        t = min(length, max(0.0, (px - ax) * ux + (py - ay) * uy))
        qx, qy = ax + t * ux, ay + t * uy
        back, ahead = t, length - t
        if ux * (py - qy) - uy * (px - qx) < 0.0:   # turn the edge so the robot is on its left
            ux, uy = -ux, -uy
            back, ahead = ahead, back
        rx, ry = qx - px, qy - py
        out[i, W_PX] = rx * c + ry * s
        out[i, W_PY] = -rx * s + ry * c
        out[i, W_DX] = ux * c + uy * s
        out[i, W_DY] = -ux * s + uy * c
        out[i, W_BACK] = back
        out[i, W_AHEAD] = ahead
        out[i, W_MASK] = 1.0
        dist[best] = np.inf


SPAWN_CIRCLE, SPAWN_SQUARE, SPAWN_STATIC = 0, 1, 2


@_jit
def clear_of_obstacles(x, y, margin, walls, closed):
    """Whether ``(x, y)`` is at least ``margin`` (>= 0) from every segment of ``walls`` ``(k, 4)``
    and outside every closed polygon (``closed``: the polygon ids of
    :func:`signed_wall_distance`)."""
    return signed_wall_distance(x, y, walls, closed) >= margin


@_jit
def spawn(rng, rule, radius, circle_radius, noise, square_width, square_height, robot_radius,
          robot_start, robot_goal, clearance, max_tries, walls, closed, starts, goals):
    """Rejection sampling of every human's start and goal (rules of :mod:`crowdnav_mz.scenario`).

    Per human ``i`` (in order): draw by ``rule[i]`` until the start is at least
    ``r_i + r_j + clearance`` from every earlier start (robot included) and the goal that far
    from every earlier goal (circle humans: the start also that far from the earlier goals),
    and both are ``r_i + clearance`` clear of every obstacle (:func:`clear_of_obstacles`).
    Fills ``starts``/``goals`` ``(n, 2)``; returns -1, or the index of the first human that could
    not be placed in ``max_tries`` draws.
    """
    n = rule.shape[0]
    for i in range(n):
        placed = False
        for _ in range(max_tries):
            if rule[i] == SPAWN_CIRCLE:
                angle = rng.random() * 2.0 * math.pi
                nx = (rng.random() - 0.5) * 2.0 * noise[i]
                ny = (rng.random() - 0.5) * 2.0 * noise[i]
                sx = circle_radius[i] * math.cos(angle) + nx
                sy = circle_radius[i] * math.sin(angle) + ny
                gx, gy = -sx, -sy
            else:
                half = square_width[i] / 2.0
                sign = 1.0 if rng.random() > 0.5 else -1.0
                sx = rng.random() * half * sign
                sy = (rng.random() - 0.5) * square_height[i]
                if rule[i] == SPAWN_STATIC:
                    gx, gy = sx, sy
                else:
                    gx = rng.random() * half * -sign
                    gy = (rng.random() - 0.5) * square_height[i]
            ok = True
            if walls.shape[0]:
                m = radius[i] + clearance
                ok = clear_of_obstacles(sx, sy, m, walls, closed) and \
                    clear_of_obstacles(gx, gy, m, walls, closed)
                if not ok:
                    continue
            for j in range(i + 1):  # j = 0: the robot; j >= 1: human j - 1
                if j == 0:
                    rj, px, py, qx, qy = robot_radius, robot_start[0], robot_start[1], \
                        robot_goal[0], robot_goal[1]
                else:
                    rj, px, py, qx, qy = radius[j - 1], starts[j - 1, 0], starts[j - 1, 1], \
                        goals[j - 1, 0], goals[j - 1, 1]
                d_min = radius[i] + rj + clearance
                if math.hypot(sx - px, sy - py) < d_min or math.hypot(gx - qx, gy - qy) < d_min:
                    ok = False
                    break
                if rule[i] == SPAWN_CIRCLE and math.hypot(sx - qx, sy - qy) < d_min:
                    ok = False
                    break
            if ok:
                starts[i, 0], starts[i, 1] = sx, sy
                goals[i, 0], goals[i, 1] = gx, gy
                placed = True
                break
        if not placed:
            return i
    return -1


@_jit
def new_goal(rng, human, goals, robot_goal, circle_radius, noise, clearance, max_tries, walls,
             closed, wall_margin):
    """A non-stop human's next goal on the circle (same noise), at least ``clearance`` from every
    other current goal and the robot's and ``wall_margin`` clear of the obstacles; the last draw
    if none is clear in ``max_tries``."""
    gx = gy = 0.0
    for _ in range(max_tries):
        angle = rng.random() * 2.0 * math.pi
        nx = (rng.random() - 0.5) * 2.0 * noise
        ny = (rng.random() - 0.5) * 2.0 * noise
        gx = circle_radius * math.cos(angle) + nx
        gy = circle_radius * math.sin(angle) + ny
        ok = math.hypot(gx - robot_goal[0], gy - robot_goal[1]) >= clearance
        if ok and walls.shape[0]:
            ok = clear_of_obstacles(gx, gy, wall_margin, walls, closed)
        for j in range(goals.shape[0]):
            if not ok:
                break
            if j != human and math.hypot(gx - goals[j, 0], gy - goals[j, 1]) < clearance:
                ok = False
        if ok:
            break
    return gx, gy


@_jit
def human_rewards(h_goal_before, h_goal_after, radius, h_gap, d_robot, reach_count,
                  w_progress, w_success, w_collision, rewards, goal_reached):
    """Each human's reward (progress + success on first arrival + collision on overlap) into
    ``rewards``; ``goal_reached`` flags first arrivals; ``reach_count`` counts consecutive steps
    within the goal (updated in place)."""
    for i in range(rewards.shape[0]):
        within = h_goal_after[i] < radius[i]
        goal_reached[i] = within and reach_count[i] == 0
        r = w_progress * (h_goal_before[i] - h_goal_after[i])
        if goal_reached[i]:
            r += w_success
        if h_gap[i] < 0.0 or d_robot[i] < 0.0:
            r += w_collision
        rewards[i] = r
        reach_count[i] = reach_count[i] + 1 if within else 0


@_jit
def _point_segment_distance(px, py, ax, ay, bx, by):
    ex, ey = bx - ax, by - ay
    len2 = ex * ex + ey * ey
    t = 0.0
    if len2 > 0.0:
        t = min(1.0, max(0.0, ((px - ax) * ex + (py - ay) * ey) / len2))
    return math.hypot(px - ax - t * ex, py - ay - t * ey)


@_jit
def _orient(ax, ay, bx, by, cx, cy):
    v = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    return 1 if v > 0.0 else (-1 if v < 0.0 else 0)


@_jit
def segment_segment_distance(ax, ay, bx, by, cx, cy, dx, dy):
    """Smallest distance between the segments ``a–b`` and ``c–d`` (0 when they cross or touch)."""
    o1 = _orient(ax, ay, bx, by, cx, cy)
    o2 = _orient(ax, ay, bx, by, dx, dy)
    o3 = _orient(cx, cy, dx, dy, ax, ay)
    o4 = _orient(cx, cy, dx, dy, bx, by)
    if o1 * o2 < 0 and o3 * o4 < 0:
        return 0.0
    return min(min(_point_segment_distance(ax, ay, cx, cy, dx, dy),
                   _point_segment_distance(bx, by, cx, cy, dx, dy)),
               min(_point_segment_distance(cx, cy, ax, ay, bx, by),
                   _point_segment_distance(dx, dy, ax, ay, bx, by)))


@_jit
def swept_wall_contact(x0, y0, x1, y1, radius, walls, closed):
    """Whether a circle of ``radius`` moving straight from ``(x0, y0)`` to ``(x1, y1)`` touches an
    obstacle: its path comes closer than ``radius`` to an edge of ``walls`` ``(k, 4)``, or it ends
    overlapping one (:func:`signed_wall_distance` below ``radius``: a circle inside a polygon)."""
    if walls.shape[0] == 0:
        return False
    if signed_wall_distance(x1, y1, walls, closed) - radius < 0.0:
        return True
    for e in range(walls.shape[0]):
        if segment_segment_distance(x0, y0, x1, y1, walls[e, 0], walls[e, 1], walls[e, 2],
                                    walls[e, 3]) < radius:
            return True
    return False


# --------------------------------------------------------------------------------------------
# Many worlds at once (crowdnav_mz.batched): K worlds of one scenario, arrays with a leading
# world axis, one compiled call per phase of the step. Each world runs the single-world
# kernels above in the order the ParallelEnv calls them, so its numbers are the same to the bit;
# the worlds are independent, so splitting them across threads changes nothing.
# --------------------------------------------------------------------------------------------

_pjit = numba.njit(cache=True, fastmath=False, nogil=True, parallel=True)

KIN_UNICYCLE, KIN_HOLONOMIC, KIN_VELOCITY = 0, 1, 2
EVENT_RUNNING, EVENT_SUCCESS, EVENT_COLLISION, EVENT_TIMEOUT = 0, 1, 2, 3
HIT_NONE, HIT_OBSTACLE = -1, -2
"""``hit`` codes of :func:`step_worlds`: no collision, an obstacle (``>= 0``: that human)."""


@_jit
def pairwise_sum(a):
    """``a.sum()`` as numpy computes it for a contiguous float64 vector (its pairwise summation:
    sequential below 8 elements, eight interleaved partial sums up to 128, halves beyond), so a
    compiled kernel adds up the same bits as the ParallelEnv's ``np.sum``."""
    n = a.shape[0]
    if n < 8:
        r = 0.0
        for i in range(n):
            r += a[i]
        return r
    if n <= 128:
        r0, r1, r2, r3 = a[0], a[1], a[2], a[3]
        r4, r5, r6, r7 = a[4], a[5], a[6], a[7]
        i = 8
        end = n - n % 8
        while i < end:
            r0 += a[i]
            r1 += a[i + 1]
            r2 += a[i + 2]
            r3 += a[i + 3]
            r4 += a[i + 4]
            r5 += a[i + 5]
            r6 += a[i + 6]
            r7 += a[i + 7]
            i += 8
        res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        while i < n:
            res += a[i]
            i += 1
        return res
    n2 = n // 2
    n2 -= n2 % 8
    return pairwise_sum(a[:n2]) + pairwise_sum(a[n2:])


@_pjit
def step_worlds(active, kinematics, action_index, action_velocity, angle_table, speed_table,
                robot_v_pref, pos, prev_pos, vel, heading, radius, robot_goal, human_goals,
                human_v_pref, human_vel, dt, walls, closed, weights, reach_count, step_count,
                max_steps, goal_reach_steps, non_stop, gens, goal_circle, goal_noise,
                goal_clearance, goal_margin, max_tries, robot_in, stays,
                r_reward, h_reward, event, hit, d_min, progress, limited, goal_reached, collided,
                robot_gap, human_gap, wall_gap):
    """One step of every world ``k`` with ``active[k]``: the ParallelEnv's step from the
    commanded actions to the rewards and the non-stop humans' new goals (drawn from world
    ``k``'s generator ``gens[k]`` by :func:`new_goal` with the goal circle, noise, clearance,
    each human's wall margin ``goal_margin`` and ``max_tries``), without the observations.

    Inputs per world: the robot's action (``action_index[k]`` for the unicycle and holonomic
    tables ``angle_table``/``speed_table``, ``action_velocity[k]`` in the observation frame for
    ``kinematics == KIN_VELOCITY``) and the humans' checked velocities ``human_vel[k]`` ``(n, 2)``
    (limited to ``human_v_pref[k]`` here). State arrays (``pos``, ``prev_pos``, ``vel``,
    ``heading``, ``reach_count``, ``step_count``) advance in place. ``weights``: success,
    collision, progress and discomfort weights and the discomfort distance.

    ``robot_in[k]``: the robot is still in its episode (with ``stays``, the ParallelEnv's
    ``episode_end="time_limit"``, a robot that succeeds or collides leaves it, ``robot_in[k]``
    turns false, and from then on it stands still and only the time limit ends the world's
    episode).

    Outputs per world: the robot's reward, each human's reward, the event code
    (``EVENT_*``), ``hit`` (``HIT_NONE``, ``HIT_OBSTACLE`` or the human collided with), the
    closest surface distance to a human during the step, the progress to the goal, whether the
    robot's velocity was speed-limited, each human's first arrival and collision flags, and per
    human the closest approach to the robot during the step (``robot_gap``, the world's
    ``robot_approach``), the end-of-step gap to the nearest other human (``human_gap``) and to
    the nearest obstacle (``wall_gap``, :func:`wall_gaps`; inf without obstacles).
    """
    n_worlds = pos.shape[0]
    n = pos.shape[1] - 1
    w_success, w_collision, w_progress, w_discomfort, disc_dist = \
        weights[0], weights[1], weights[2], weights[3], weights[4]
    robot_radius_all = radius[:, 0]
    for j in numba.prange(n_worlds):
        k = np.int64(j)                  # a signed index for the typed list of generators
        if not active[k]:
            continue
        h0 = heading[k, 0]
        lim = False
        here = robot_in[k]
        if not here:
            vx0 = vy0 = 0.0
        elif kinematics == KIN_VELOCITY:
            rot = math.atan2(robot_goal[1] - pos[k, 0, 1], robot_goal[0] - pos[k, 0, 0])
            c, s = math.cos(rot), math.sin(rot)
            ax, ay = action_velocity[k, 0], action_velocity[k, 1]
            vx0 = ax * c - ay * s
            vy0 = ax * s + ay * c
            speed = math.hypot(vx0, vy0)
            lim = speed > robot_v_pref
            if lim:
                f = robot_v_pref / speed
                vx0 *= f
                vy0 *= f
            if speed > 0:
                h0 = math.atan2(vy0, vx0)
        else:
            idx = action_index[k]
            speed = speed_table[idx]
            if kinematics == KIN_UNICYCLE:
                h0 = (h0 + angle_table[idx] + math.pi) % (2 * math.pi) - math.pi
                direction = h0
            else:
                direction = angle_table[idx]
                if speed > 0:
                    h0 = direction
            vx0 = speed * math.cos(direction)
            vy0 = speed * math.sin(direction)
        v = np.empty((n + 1, 2))
        v[0, 0] = vx0
        v[0, 1] = vy0
        for i in range(n):
            v[i + 1, 0] = human_vel[k, i, 0]
            v[i + 1, 1] = human_vel[k, i, 1]
        limit_speed(v[1:], human_v_pref[k])
        heading[k, 0] = h0
        new = np.empty((n + 1, 2))
        d_h = np.empty(n)
        gap = np.empty(n)
        advance(pos[k], v, radius[k], dt, new, d_h, gap)
        for a in range(n + 1):
            prev_pos[k, a, 0] = pos[k, a, 0]
            prev_pos[k, a, 1] = pos[k, a, 1]
            pos[k, a, 0] = new[a, 0]
            pos[k, a, 1] = new[a, 1]
            vel[k, a, 0] = v[a, 0]
            vel[k, a, 1] = v[a, 1]
        hgb = np.empty(n)
        hga = np.empty(n)
        dgb, dga = goal_distances(prev_pos[k], pos[k], robot_goal, human_goals[k], hgb, hga)
        step_count[k] += 1

        k_min = -1
        dm = np.inf
        for i in range(n):                 # np.argmin: the first of equal minima
            if k_min < 0 or d_h[i] < dm:
                k_min = i
                dm = d_h[i]
        who = HIT_NONE
        if not here:
            pass
        elif n and dm < 0.0:
            who = k_min
        elif walls.shape[0] and swept_wall_contact(prev_pos[k, 0, 0], prev_pos[k, 0, 1],
                                                   pos[k, 0, 0], pos[k, 0, 1],
                                                   robot_radius_all[k], walls, closed):
            who = HIT_OBSTACLE
        if who != HIT_NONE:
            ev, terminal = EVENT_COLLISION, w_collision
        elif here and dga < robot_radius_all[k]:
            ev, terminal = EVENT_SUCCESS, w_success
        else:
            ev, terminal = (EVENT_TIMEOUT if step_count[k] >= max_steps else EVENT_RUNNING), 0.0
        prog = dgb - dga
        disc = 0.0
        if n:
            close = np.empty(n)
            for i in range(n):
                close[i] = min(d_h[i] - disc_dist, 0.0)
            disc = pairwise_sum(close)
        if here:
            r_reward[k] = terminal + w_progress * prog + w_discomfort * disc
            if stays and ev != EVENT_RUNNING and ev != EVENT_TIMEOUT:
                robot_in[k] = False
        event[k] = ev
        hit[k] = who
        d_min[k] = dm
        progress[k] = prog
        limited[k] = lim
        if n:
            human_rewards(hgb, hga, radius[k, 1:], gap, d_h, reach_count[k], w_progress,
                          w_success, w_collision, h_reward[k], goal_reached[k])
            for i in range(n):
                collided[k, i] = gap[i] < 0.0 or d_h[i] < 0.0
                robot_gap[k, i] = d_h[i]
                human_gap[k, i] = gap[i]
                wall_gap[k, i] = np.inf
                if walls.shape[0]:
                    wall_gap[k, i] = signed_wall_distance(pos[k, i + 1, 0], pos[k, i + 1, 1],
                                                          walls, closed) - radius[k, i + 1]
            if non_stop:
                for i in range(n):           # the ParallelEnv's renewals, in human order
                    if reach_count[k, i] >= goal_reach_steps:
                        gx, gy = new_goal(gens[k], i, human_goals[k], robot_goal, goal_circle,
                                          goal_noise, goal_clearance, max_tries, walls, closed,
                                          goal_margin[i])
                        human_goals[k, i, 0] = gx
                        human_goals[k, i, 1] = gy
                        vel[k, i + 1, 0] = 0.0
                        vel[k, i + 1, 1] = 0.0
                        reach_count[k, i] = 0


@_pjit
def observe_worlds(mask, pos, vel, heading, radius, robot_goal, human_goals, human_v_pref,
                   robot_v_pref, robot_visible, walls, outward, wall_range_m, n_wall_nodes,
                   robot_obs, human_obs):
    """Both observation layouts of every world ``k`` with ``mask[k]`` (:func:`observe`, then
    the robot's ``n_wall_nodes`` wall nodes, :func:`robot_wall_nodes`) into ``robot_obs[k]``
    and ``human_obs[k]``."""
    n_worlds = pos.shape[0]
    n = pos.shape[1] - 1
    base = ROBOT_DIM + HUMAN_DIM * n
    for k in numba.prange(n_worlds):
        if not mask[k]:
            continue
        observe(pos[k], vel[k], radius[k], heading[k, 0], robot_goal, human_goals[k],
                human_v_pref[k], robot_v_pref, robot_visible, robot_obs[k], human_obs[k])
        if n_wall_nodes:
            px, py = pos[k, 0, 0], pos[k, 0, 1]
            rot = math.atan2(robot_goal[1] - py, robot_goal[0] - px)
            nodes = np.empty((n_wall_nodes, WALL_DIM))
            scratch = np.empty(walls.shape[0])
            robot_wall_nodes(px, py, rot, walls, outward, wall_range_m, nodes, scratch)
            for j in range(n_wall_nodes):
                for c in range(WALL_DIM):
                    robot_obs[k, base + WALL_DIM * j + c] = nodes[j, c]


@_pjit
def spawn_worlds(mask, gens, rule, radius, circle_radius, noise, square_width, square_height,
                 robot_radius, robot_start, robot_goal, clearance, max_tries, walls, closed,
                 starts, goals, failed):
    """:func:`spawn` for every world ``k`` with ``mask[k]``, from its generator ``gens[k]`` and
    its humans' radii ``radius[k]``, into ``starts[k]`` / ``goals[k]``; ``failed[k]``: -1 or the
    first human that could not be placed."""
    for j in numba.prange(mask.shape[0]):
        k = np.int64(j)                  # a signed index for the typed list of generators
        if mask[k]:
            failed[k] = spawn(gens[k], rule, radius[k], circle_radius, noise, square_width,
                              square_height, robot_radius, robot_start, robot_goal, clearance,
                              max_tries, walls, closed, starts[k], goals[k])
