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
    for i in range(n):
        a = i + 1
        for j in range(i + 1, n):
            b = j + 1
            g = math.hypot(new_pos[b, 0] - new_pos[a, 0], new_pos[b, 1] - new_pos[a, 1]) \
                - radius[a] - radius[b]
            if g < h_gap[i]:
                h_gap[i] = g
            if g < h_gap[j]:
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

    dist = np.empty(n + 1)
    order = np.empty(n + 1, dtype=np.int64)
    for i in range(n):
        a = i + 1
        row = human_obs[i]
        row[:] = 0.0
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
            d = math.hypot(pos[b, 0] - pos[a, 0], pos[b, 1] - pos[a, 1])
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
