"""ORCA crowd model: Optimal Reciprocal Collision Avoidance (van den Berg et al. 2011), as RVO2
computes it.

The model
---------
Every agent ``A`` takes, from the same pre-step state, the new velocity closest to its preferred
velocity among the velocities (within its max-speed disc) that satisfy one half-plane constraint
per neighbour ``B``: the ORCA line, built from the truncated velocity obstacle of ``B`` over
``time_horizon`` (a cone with its apex at the origin, cut off by the disc of radius
``(r_A + r_B) / time_horizon`` centred at ``(p_B - p_A) / time_horizon``). ``A`` takes half the
responsibility: the line passes through ``v_A + u / 2`` where ``u`` is the smallest change of
the relative velocity that leaves the obstacle. Agents already overlapping use the obstacle of one
time step instead (they push apart within the step). The constrained optimum is the 2-D linear
programme of RVO2 (``Agent.cc``): :func:`linear_program2` adds the constraints one by one
(incremental, each new active one solved by the 1-D programme :func:`linear_program1`); when
the constraints cannot all be met, :func:`linear_program3` instead minimises the largest
violation of the agent lines (obstacle lines, once added, stay hard constraints).

The arithmetic follows RVO2 2.0.3 step by step (branch tests, strict/non-strict comparisons, the
order in which constraints are added), but in float64. RVO2 runs in float32: on its own 300
test scenes the kernels agree to 1e-5 m/s (median 9e-8) except in 7 scenes, up to 2.6e-4 m/s,
where linearProgram3 meets nearly parallel lines whose intersection point lies far away and
float32 cancellation in linearProgram1's discriminant moves RVO2's answer (it then even leaves
the max-speed disc by up to 2.2e-4); there the float64 result is the exact optimum.

RVO2 behaviours reproduced on purpose: two exactly collinear agents (head-on, no lateral offset,
nothing else around) only ever get collinear ORCA lines and stop face to face; in dense
infeasible crowds (linearProgram3) agents can overlap slightly, since only the worst violation
is minimised.

Neighbours (RVO2 ``Agent::insertAgentNeighbor``): a candidate is kept only if its squared centre
distance is ``< neighbor_dist**2``; at most ``max_neighbors`` are kept, the nearest ones, in a list
sorted by ascending distance (insertion sort; once the list is full its range shrinks to the
farthest kept distance, so an equally distant later candidate does not replace it). ORCA lines
are added in that order. ``max_neighbors == 0`` means no agent constraints at all.

Parameters (:class:`ORCA`, SPEC section 3 defaults)
----------------------------------------------------
``neighbor_dist_m=10.0``     neighbours farther than this (centre to centre) are ignored
``max_neighbors=10``         at most this many nearest neighbours are considered
``time_horizon_s=5.0``       horizon of the agent velocity obstacles
``time_horizon_obst_s=5.0``  horizon of the obstacle velocity obstacles
``radius_margin_m=0.01``     added to every radius (own and neighbours') in the ORCA geometry
``safety_space_m=0.0``       added to every radius as well (0 for humans)
``max_speed_mps=None``       max speed of every human; ``None``: each human's own ``v_pref``
``time_step_s=None``         simulation step (used for overlapping agents); normally taken from
                             ``bind(spec)``, which overrides it
``obstacles=None``           static obstacles (vertex lists; two vertices make a wall) besides
                             the scenario's, which ``bind(spec)`` adds

Preferred velocity: ``goal - position``, scaled to length ``v_pref`` when longer than ``v_pref``
(SPEC: unit length with ``v_pref = 1``).

Observations
------------
:func:`orca_from_obs` reads the stacked human observations of :mod:`.base` directly: the own
state (position, last velocity, radius, goal, ``v_pref``) and the ``K`` neighbour slots
``dx, dy, vx, vy, radius, is_robot, mask``. Padding slots (``mask == 0``) are ignored whatever
they hold. A filled robot slot (``is_robot == 1``, ``mask == 1``) is an ordinary ORCA neighbour,
with the same radius margin and safety space; humans therefore take half the responsibility
for avoiding the robot, exactly as if the robot were an RVO2 agent with its observed velocity.
An invisible robot has a mask-0 slot and is ignored.

Tolerances and degenerate cases
-------------------------------
``RVO_EPSILON = 1e-5`` is RVO2's only tolerance: two lines with ``|det(d1, d2)| <= RVO_EPSILON``
are treated as parallel (in the 1-D programme and in the projection of the 3rd programme).
One case where RVO2 divides by zero (and returns NaN) is handled: two overlapping agents with
``v_A - v_B == (p_B - p_A) / time_step`` exactly (e.g. identical positions and velocities). The
push direction then falls back to ``-(p_B - p_A)``; with identical positions no constraint is
added (there is no direction to separate along that both agents would agree on).

Global-array entry point
------------------------
:func:`orca_step` computes one RVO2 ``doStep`` for ``n`` agents given as global arrays with
per-agent parameters (every agent a candidate neighbour of every other; radii used as given).
Both entry points share :func:`agent_new_velocity`, the per-agent routine.

Obstacles
---------
Static obstacles follow RVO2 exactly (:mod:`.orca_obstacles`: its vertex list, its obstacle k-d
tree with the edge splitting of its construction, its neighbour query and obstacle ORCA lines).
The constraint buffer of :func:`agent_new_velocity` holds those ``num_obst_lines`` lines first
and :func:`linear_program3` keeps them hard. On 300 random RVO2 scenes with 1–3 obstacles the
velocities agree to 1e-6 m/s (``tests/data/rvo2_orca_obstacles.json``).
"""

from __future__ import annotations

import math
import operator
from typing import Any

import numba
import numpy as np

from crowdnav_mz.spaces import (GX, GY, N_DX, N_DY, N_MASK, N_RADIUS, N_VX, N_VY, NEIGHBOR_DIM, PX,
                                PY, RADIUS, SELF_DIM, V_PREF, VX, VY, CrowdSpec)

from .base import HumanPolicy, check_obs_shape, real_param
from .orca_obstacles import (LINE_DX, LINE_DY, LINE_PX, LINE_PY, RVO_EPSILON, Obstacles,
                             build_obstacles, obstacle_lines_for)

__all__ = ["RVO_EPSILON", "ORCA", "orca_step", "orca_from_obs", "orca_from_obs_obstacles",
           "agent_new_velocity", "select_neighbors", "agent_orca_lines", "linear_program1",
           "linear_program2", "linear_program3"]

# Columns of a candidate neighbour in the (K, 5) candidate buffers.
_CRX, _CRY, _CVX, _CVY, _CR = 0, 1, 2, 3, 4
_CAND_DIM = 5


@numba.njit(cache=True, inline="always")
def _det(ax, ay, bx, by):
    return ax * by - ay * bx


# --------------------------------------------------------------------------------------------
# Neighbours and ORCA lines
# --------------------------------------------------------------------------------------------


@numba.njit(cache=True)
def select_neighbors(cand, n_cand, range_sq, max_neighbors, nbr_idx, nbr_dsq):
    """RVO2's neighbour list: indices (into ``cand``) of the ``max_neighbors`` nearest candidates
    with squared distance ``< range_sq``, written to ``nbr_idx`` in ascending distance order.

    ``cand[c, 0:2]`` is the candidate's position relative to the agent. Returns the count.
    """
    if max_neighbors <= 0:
        return 0
    size = 0
    for c in range(n_cand):
        rx = cand[c, _CRX]
        ry = cand[c, _CRY]
        dsq = rx * rx + ry * ry
        if dsq < range_sq:
            if size < max_neighbors:
                size += 1
            i = size - 1
            while i != 0 and dsq < nbr_dsq[i - 1]:
                nbr_dsq[i] = nbr_dsq[i - 1]
                nbr_idx[i] = nbr_idx[i - 1]
                i -= 1
            nbr_dsq[i] = dsq
            nbr_idx[i] = c
            if size == max_neighbors:
                range_sq = nbr_dsq[size - 1]
    return size


@numba.njit(cache=True)
def agent_orca_lines(vel_x, vel_y, radius, cand, nbr_idx, n_nbr, inv_time_horizon,
                     inv_time_step, lines, first_line):
    """Write the ORCA line of each selected neighbour into ``lines[first_line:]``, in the order of
    ``nbr_idx``; return the index one past the last line written."""
    n = first_line
    for k in range(n_nbr):
        c = nbr_idx[k]
        rpx = cand[c, _CRX]
        rpy = cand[c, _CRY]
        rvx = vel_x - cand[c, _CVX]
        rvy = vel_y - cand[c, _CVY]
        dist_sq = rpx * rpx + rpy * rpy
        combined_radius = radius + cand[c, _CR]
        combined_radius_sq = combined_radius * combined_radius

        if dist_sq > combined_radius_sq:
            # No collision. w: from the cut-off centre to the relative velocity.
            wx = rvx - inv_time_horizon * rpx
            wy = rvy - inv_time_horizon * rpy
            w_length_sq = wx * wx + wy * wy
            dot1 = wx * rpx + wy * rpy
            if dot1 < 0.0 and dot1 * dot1 > combined_radius_sq * w_length_sq:
                # Project on the cut-off circle.
                w_length = math.sqrt(w_length_sq)
                uwx = wx / w_length
                uwy = wy / w_length
                dx = uwy
                dy = -uwx
                s = combined_radius * inv_time_horizon - w_length
                ux = s * uwx
                uy = s * uwy
            else:
                # Project on the legs.
                leg = math.sqrt(dist_sq - combined_radius_sq)
                if _det(rpx, rpy, wx, wy) > 0.0:
                    # Left leg.
                    dx = (rpx * leg - rpy * combined_radius) / dist_sq
                    dy = (rpx * combined_radius + rpy * leg) / dist_sq
                else:
                    # Right leg.
                    dx = -(rpx * leg + rpy * combined_radius) / dist_sq
                    dy = -(-rpx * combined_radius + rpy * leg) / dist_sq
                dot2 = rvx * dx + rvy * dy
                ux = dot2 * dx - rvx
                uy = dot2 * dy - rvy
        else:
            # Collision: project on the cut-off circle of one time step.
            wx = rvx - inv_time_step * rpx
            wy = rvy - inv_time_step * rpy
            w_length = math.sqrt(wx * wx + wy * wy)
            if w_length > 0.0:
                uwx = wx / w_length
                uwy = wy / w_length
            else:
                # RVO2 divides by zero here. Separate along -(p_B - p_A) if there is one.
                rp = math.sqrt(dist_sq)
                if rp == 0.0:
                    continue
                uwx = -rpx / rp
                uwy = -rpy / rp
            dx = uwy
            dy = -uwx
            s = combined_radius * inv_time_step - w_length
            ux = s * uwx
            uy = s * uwy

        lines[n, LINE_PX] = vel_x + 0.5 * ux
        lines[n, LINE_PY] = vel_y + 0.5 * uy
        lines[n, LINE_DX] = dx
        lines[n, LINE_DY] = dy
        n += 1
    return n


# --------------------------------------------------------------------------------------------
# Linear programmes (RVO2 linearProgram1/2/3)
# --------------------------------------------------------------------------------------------


@numba.njit(cache=True)
def linear_program1(lines, line_no, radius, opt_x, opt_y, direction_opt):
    """Optimise on line ``line_no`` subject to lines ``0 … line_no-1`` and the speed disc.

    Returns ``(ok, x, y)``; ``ok`` is False when the constraints leave nothing on the line.
    """
    px = lines[line_no, LINE_PX]
    py = lines[line_no, LINE_PY]
    dx = lines[line_no, LINE_DX]
    dy = lines[line_no, LINE_DY]
    dot = px * dx + py * dy
    discriminant = dot * dot + radius * radius - (px * px + py * py)
    if discriminant < 0.0:
        # The max-speed disc fully invalidates this line.
        return False, 0.0, 0.0
    sqrt_disc = math.sqrt(discriminant)
    t_left = -dot - sqrt_disc
    t_right = -dot + sqrt_disc

    for i in range(line_no):
        idx = lines[i, LINE_DX]
        idy = lines[i, LINE_DY]
        denominator = _det(dx, dy, idx, idy)
        numerator = _det(idx, idy, px - lines[i, LINE_PX], py - lines[i, LINE_PY])
        if abs(denominator) <= RVO_EPSILON:
            # (Almost) parallel lines.
            if numerator < 0.0:
                return False, 0.0, 0.0
            continue
        t = numerator / denominator
        if denominator >= 0.0:
            # Line i bounds this line on the right.
            t_right = min(t_right, t)
        else:
            # Line i bounds this line on the left.
            t_left = max(t_left, t)
        if t_left > t_right:
            return False, 0.0, 0.0

    if direction_opt:
        if opt_x * dx + opt_y * dy > 0.0:
            t = t_right
        else:
            t = t_left
    else:
        t = dx * (opt_x - px) + dy * (opt_y - py)
        if t < t_left:
            t = t_left
        elif t > t_right:
            t = t_right
    return True, px + t * dx, py + t * dy


@numba.njit(cache=True)
def linear_program2(lines, n_lines, radius, opt_x, opt_y, direction_opt):
    """Optimise over the first ``n_lines`` half-planes and the disc of ``radius``.

    ``direction_opt``: maximise along the unit vector ``opt`` instead of taking the point
    closest to ``opt``. Returns ``(fail, x, y)``: ``fail == n_lines`` on success, otherwise the
    index of the first line that could not be met and the result before it.
    """
    if direction_opt:
        rx = opt_x * radius
        ry = opt_y * radius
    elif opt_x * opt_x + opt_y * opt_y > radius * radius:
        norm = math.sqrt(opt_x * opt_x + opt_y * opt_y)
        rx = opt_x / norm * radius
        ry = opt_y / norm * radius
    else:
        rx = opt_x
        ry = opt_y

    for i in range(n_lines):
        if _det(lines[i, LINE_DX], lines[i, LINE_DY], lines[i, LINE_PX] - rx, lines[i, LINE_PY] - ry) > 0.0:
            # The result violates line i: optimise on line i.
            ok, nx, ny = linear_program1(lines, i, radius, opt_x, opt_y, direction_opt)
            if not ok:
                return i, rx, ry
            rx = nx
            ry = ny
    return n_lines, rx, ry


@numba.njit(cache=True)
def linear_program3(lines, n_lines, num_obst_lines, begin_line, radius, rx, ry, proj_lines):
    """Infeasible case: minimise the largest violation of the agent lines from ``begin_line`` on,
    keeping the ``num_obst_lines`` obstacle lines hard. ``proj_lines`` is a scratch buffer with
    at least ``n_lines`` rows. Returns the new ``(x, y)``."""
    distance = 0.0
    for i in range(begin_line, n_lines):
        idx = lines[i, LINE_DX]
        idy = lines[i, LINE_DY]
        ipx = lines[i, LINE_PX]
        ipy = lines[i, LINE_PY]
        if _det(idx, idy, ipx - rx, ipy - ry) > distance:
            # The result violates line i by more than the current worst violation.
            n_proj = 0
            for j in range(num_obst_lines):
                for col in range(4):
                    proj_lines[n_proj, col] = lines[j, col]
                n_proj += 1
            for j in range(num_obst_lines, i):
                jdx = lines[j, LINE_DX]
                jdy = lines[j, LINE_DY]
                jpx = lines[j, LINE_PX]
                jpy = lines[j, LINE_PY]
                determinant = _det(idx, idy, jdx, jdy)
                if abs(determinant) <= RVO_EPSILON:
                    # Parallel lines.
                    if idx * jdx + idy * jdy > 0.0:
                        # Same direction.
                        continue
                    # Opposite directions.
                    lpx = 0.5 * (ipx + jpx)
                    lpy = 0.5 * (ipy + jpy)
                else:
                    s = _det(jdx, jdy, ipx - jpx, ipy - jpy) / determinant
                    lpx = ipx + s * idx
                    lpy = ipy + s * idy
                ddx = jdx - idx
                ddy = jdy - idy
                norm = math.sqrt(ddx * ddx + ddy * ddy)
                proj_lines[n_proj, LINE_PX] = lpx
                proj_lines[n_proj, LINE_PY] = lpy
                proj_lines[n_proj, LINE_DX] = ddx / norm
                proj_lines[n_proj, LINE_DY] = ddy / norm
                n_proj += 1

            fail, nx, ny = linear_program2(proj_lines, n_proj, radius, -idy, idx, True)
            if fail >= n_proj:
                rx = nx
                ry = ny
            # Otherwise (rounding only, in principle impossible) keep the current result.
            distance = _det(idx, idy, ipx - rx, ipy - ry)
    return rx, ry


# --------------------------------------------------------------------------------------------
# The per-agent routine and the two entry points
# --------------------------------------------------------------------------------------------


@numba.njit(cache=True)
def agent_new_velocity(vel_x, vel_y, radius, pref_x, pref_y, max_speed, neighbor_dist,
                       max_neighbors, time_horizon, time_step, cand, n_cand, lines,
                       num_obst_lines, proj_lines, nbr_idx, nbr_dsq):
    """RVO2 ``computeNeighbors`` + ``computeNewVelocity`` for one agent; returns ``(vx, vy)``.

    ``cand[:n_cand]`` holds the candidate neighbours (relative position, velocity, radius);
    ``lines[:num_obst_lines]`` holds the obstacle lines already (none for now); ``lines`` and
    ``proj_lines`` need ``num_obst_lines + n_cand`` rows, ``nbr_idx``/``nbr_dsq`` ``n_cand``.
    """
    n_nbr = select_neighbors(cand, n_cand, neighbor_dist * neighbor_dist, max_neighbors,
                             nbr_idx, nbr_dsq)
    n_lines = agent_orca_lines(vel_x, vel_y, radius, cand, nbr_idx, n_nbr, 1.0 / time_horizon,
                               1.0 / time_step, lines, num_obst_lines)
    fail, rx, ry = linear_program2(lines, n_lines, max_speed, pref_x, pref_y, False)
    if fail < n_lines:
        rx, ry = linear_program3(lines, n_lines, num_obst_lines, fail, max_speed, rx, ry,
                                 proj_lines)
    return rx, ry


@numba.njit(cache=True)
def orca_step(positions, velocities, pref_velocities, radii, max_speeds, neighbor_dists,
              max_neighbors, time_horizons, time_step):
    """One RVO2 ``doStep`` velocity update for ``n`` agents (global arrays, per-agent
    parameters; every other agent is a candidate neighbour; radii used as given).

    Shapes: ``positions``, ``velocities``, ``pref_velocities`` ``(n, 2)``; ``radii``,
    ``max_speeds``, ``neighbor_dists``, ``time_horizons`` ``(n,)``; ``max_neighbors`` ``(n,)``
    integers. Returns the new velocities ``(n, 2)`` float64, all from the same pre-step state.
    """
    n = positions.shape[0]
    out = np.empty((n, 2), dtype=np.float64)
    k = max(n - 1, 1)
    cand = np.empty((k, _CAND_DIM), dtype=np.float64)
    lines = np.empty((k, 4), dtype=np.float64)
    proj = np.empty((k, 4), dtype=np.float64)
    nbr_idx = np.empty(k, dtype=np.int64)
    nbr_dsq = np.empty(k, dtype=np.float64)
    for a in range(n):
        pax = np.float64(positions[a, 0])
        pay = np.float64(positions[a, 1])
        c = 0
        for b in range(n):
            if b == a:
                continue
            cand[c, _CRX] = positions[b, 0] - pax
            cand[c, _CRY] = positions[b, 1] - pay
            cand[c, _CVX] = velocities[b, 0]
            cand[c, _CVY] = velocities[b, 1]
            cand[c, _CR] = radii[b]
            c += 1
        vx, vy = agent_new_velocity(
            np.float64(velocities[a, 0]), np.float64(velocities[a, 1]), np.float64(radii[a]),
            np.float64(pref_velocities[a, 0]), np.float64(pref_velocities[a, 1]),
            np.float64(max_speeds[a]), np.float64(neighbor_dists[a]), np.int64(max_neighbors[a]),
            np.float64(time_horizons[a]), np.float64(time_step), cand, c, lines, 0, proj,
            nbr_idx, nbr_dsq)
        out[a, 0] = vx
        out[a, 1] = vy
    return out


@numba.njit(cache=True)
def orca_from_obs(obs, time_step, neighbor_dist, max_neighbors, time_horizon, radius_margin,
                  safety_space, max_speed_override):
    """ORCA velocities for stacked human observations ``(m, 8 + 7K)`` (layout of :mod:`.base`),
    without static obstacles (see :func:`orca_from_obs_obstacles`).

    Preferred velocity ``goal - position`` capped at length ``v_pref``; max speed ``v_pref``
    unless ``max_speed_override > 0``; every radius plus ``radius_margin + safety_space``;
    slots with ``mask == 0`` ignored. Returns ``(m, 2)`` float64.
    """
    no_i = np.empty(0, dtype=np.int64)
    return orca_from_obs_obstacles(obs, time_step, neighbor_dist, max_neighbors, time_horizon,
                                   radius_margin, safety_space, max_speed_override, 5.0,
                                   np.empty((0, 2)), np.empty((0, 2)), no_i, no_i,
                                   np.empty(0, dtype=np.bool_), no_i, no_i, no_i, -1)


@numba.njit(cache=True)
def orca_from_obs_obstacles(obs, time_step, neighbor_dist, max_neighbors, time_horizon,
                            radius_margin, safety_space, max_speed_override, time_horizon_obst,
                            o_point, o_unit, o_next, o_prev, o_convex, node_obstacle, node_left,
                            node_right, root):
    """:func:`orca_from_obs` with RVO2's static-obstacle constraints: the obstacle arrays of
    :func:`crowdnav_mz.policies.orca_obstacles.build_obstacles` (``root = -1``: none). Each
    human's position is its own absolute one from the observation; its obstacle lines come first
    and stay hard constraints (RVO2)."""
    m = obs.shape[0]
    n_slots = (obs.shape[1] - SELF_DIM) // NEIGHBOR_DIM
    out = np.empty((m, 2), dtype=np.float64)
    k = max(n_slots, 1)
    n_vert = o_point.shape[0]
    cand = np.empty((k, _CAND_DIM), dtype=np.float64)
    lines = np.empty((k + n_vert, 4), dtype=np.float64)
    proj = np.empty((k + n_vert, 4), dtype=np.float64)
    nbr_idx = np.empty(k, dtype=np.int64)
    nbr_dsq = np.empty(k, dtype=np.float64)
    o_idx = np.empty(max(n_vert, 1), dtype=np.int64)
    o_dsq = np.empty(max(n_vert, 1), dtype=np.float64)
    stack_node = np.empty(2 * node_obstacle.shape[0] + 2, dtype=np.int64)
    stack_state = np.empty(2 * node_obstacle.shape[0] + 2, dtype=np.int64)
    inflate = radius_margin + safety_space
    for a in range(m):
        px = np.float64(obs[a, PX])
        py = np.float64(obs[a, PY])
        vx = np.float64(obs[a, VX])
        vy = np.float64(obs[a, VY])
        radius = np.float64(obs[a, RADIUS]) + inflate
        v_pref = np.float64(obs[a, V_PREF])
        pref_x = np.float64(obs[a, GX]) - px
        pref_y = np.float64(obs[a, GY]) - py
        dist = math.sqrt(pref_x * pref_x + pref_y * pref_y)
        if dist > v_pref:
            scale = v_pref / dist
            pref_x *= scale
            pref_y *= scale
        max_speed = max_speed_override if max_speed_override > 0.0 else v_pref
        n_obst = 0
        if root >= 0:
            n_obst = obstacle_lines_for(px, py, vx, vy, radius, max_speed, time_horizon_obst,
                                        o_point, o_unit, o_next, o_prev, o_convex, node_obstacle,
                                        node_left, node_right, root, lines, o_idx, o_dsq,
                                        stack_node, stack_state)
        c = 0
        for s in range(n_slots):
            base = SELF_DIM + NEIGHBOR_DIM * s
            if obs[a, base + N_MASK] == 0.0:
                continue  # padding (or an invisible robot): ignored whatever it holds
            cand[c, _CRX] = obs[a, base + N_DX]
            cand[c, _CRY] = obs[a, base + N_DY]
            cand[c, _CVX] = obs[a, base + N_VX]
            cand[c, _CVY] = obs[a, base + N_VY]
            cand[c, _CR] = np.float64(obs[a, base + N_RADIUS]) + inflate
            c += 1
        nvx, nvy = agent_new_velocity(vx, vy, radius, pref_x, pref_y, max_speed, neighbor_dist,
                                      max_neighbors, time_horizon, time_step, cand, c, lines,
                                      n_obst, proj, nbr_idx, nbr_dsq)
        out[a, 0] = nvx
        out[a, 1] = nvy
    return out


PARALLEL_ROWS = 256
"""Stacked observations of at least this many rows (a batched world's crowd) are split into
blocks of :data:`_BLOCK_ROWS` run on numba's threads (:func:`orca_from_obs_blocks`); each row's
velocity is the same either way."""
_BLOCK_ROWS = 64
_NONE_I = np.empty(0, dtype=np.int64)
_NO_OBSTACLES = Obstacles(point=np.empty((0, 2)), unit_dir=np.empty((0, 2)), next=_NONE_I,
                          prev=_NONE_I, convex=np.empty(0, dtype=np.bool_), node_obstacle=_NONE_I,
                          node_left=_NONE_I, node_right=_NONE_I, root=-1)


@numba.njit(cache=True, parallel=True, nogil=True)
def orca_from_obs_blocks(obs, time_step, neighbor_dist, max_neighbors, time_horizon,
                         radius_margin, safety_space, max_speed_override, time_horizon_obst,
                         o_point, o_unit, o_next, o_prev, o_convex, node_obstacle, node_left,
                         node_right, root):
    """:func:`orca_from_obs_obstacles` on blocks of :data:`_BLOCK_ROWS` rows across numba's
    threads (every row is computed alone, so the result does not depend on the split)."""
    m = obs.shape[0]
    out = np.empty((m, 2), dtype=np.float64)
    n_blocks = (m + _BLOCK_ROWS - 1) // _BLOCK_ROWS
    for blk in numba.prange(n_blocks):
        lo = blk * _BLOCK_ROWS
        hi = min(m, lo + _BLOCK_ROWS)
        out[lo:hi] = orca_from_obs_obstacles(
            obs[lo:hi], time_step, neighbor_dist, max_neighbors, time_horizon, radius_margin,
            safety_space, max_speed_override, time_horizon_obst, o_point, o_unit, o_next, o_prev,
            o_convex, node_obstacle, node_left, node_right, root)
    return out


# --------------------------------------------------------------------------------------------
# The policy class
# --------------------------------------------------------------------------------------------


def _real(name: str, value: Any, *, positive: bool = False, allow_inf: bool = False) -> float:
    return real_param("ORCA", name, value, positive=positive, allow_inf=allow_inf)


class ORCA(HumanPolicy):
    """ORCA crowd model (RVO2 semantics) driving every human from its observation.

    See the module docstring for the model and the parameters. ``act(obs)`` takes stacked human
    observations ``(m, 8 + 7K)`` and returns ``(m, 2)`` float64 velocities (m/s, world frame).
    The model is deterministic: ``reset`` only reseeds the (unused) generator.
    """

    name = "orca"

    def __init__(self, *, neighbor_dist_m: float = 10.0, max_neighbors: int = 10,
                 time_horizon_s: float = 5.0, time_horizon_obst_s: float = 5.0,
                 radius_margin_m: float = 0.01, safety_space_m: float = 0.0,
                 max_speed_mps: float | None = None, time_step_s: float | None = None,
                 obstacles: Any = None) -> None:
        super().__init__()
        self.neighbor_dist_m = _real("neighbor_dist_m", neighbor_dist_m, allow_inf=True)
        if isinstance(max_neighbors, bool):
            raise ValueError(f"ORCA max_neighbors must be an integer, got {max_neighbors!r}")
        try:
            max_nb = operator.index(max_neighbors)
        except TypeError:
            raise ValueError(f"ORCA max_neighbors must be an integer, got {max_neighbors!r}") from None
        if max_nb < 0:
            raise ValueError(f"ORCA max_neighbors must be >= 0, got {max_nb}")
        self.max_neighbors = int(max_nb)
        self.kernel_max_neighbors = min(self.max_neighbors, 2**62)
        """``max_neighbors`` as the kernels take it (an int64)."""
        self.time_horizon_s = _real("time_horizon_s", time_horizon_s, positive=True)
        self.time_horizon_obst_s = _real("time_horizon_obst_s", time_horizon_obst_s, positive=True)
        self.radius_margin_m = _real("radius_margin_m", radius_margin_m)
        self.safety_space_m = _real("safety_space_m", safety_space_m)
        self.max_speed_mps = (None if max_speed_mps is None
                              else _real("max_speed_mps", max_speed_mps, positive=True))
        self.time_step_s = None if time_step_s is None else _real("time_step_s", time_step_s, positive=True)
        self._obs_dim: int | None = None
        self.kernel_max_speed = -1.0 if self.max_speed_mps is None else self.max_speed_mps
        """``max_speed_mps`` as the kernels take it (-1: each agent's own preferred speed)."""
        self.obstacles = [tuple(map(tuple, o)) for o in (obstacles or [])]
        self._set_obstacles(self.obstacles)

    def _set_obstacles(self, polygons: list) -> None:
        try:
            self._obstacles = build_obstacles(polygons) if polygons else None
        except ValueError as exc:
            raise ValueError(f"ORCA obstacles: {exc}") from None

    def bind(self, spec: CrowdSpec) -> None:
        """Take the time step and the observation length from the environment."""
        self.time_step_s = _real("time_step_s (spec)", spec.time_step_s, positive=True)
        super().bind(spec)
        self._obs_dim = int(spec.obs_dim)
        self._set_obstacles(self.obstacles + [tuple(o) for o in getattr(spec, "obstacles", ())])

    def act(self, obs: np.ndarray) -> np.ndarray:
        """New velocities ``(m, 2)`` float64 for stacked human observations ``(m, D)``."""
        dt = self.time_step_s
        if dt is None:
            raise ValueError("ORCA needs the time step: call bind(spec) with the environment's CrowdSpec "
                             "first, or build it with ORCA(time_step_s=...)")
        if type(obs) is not np.ndarray:
            obs = np.asarray(obs, dtype=np.float32)
        shape = obs.shape
        check_obs_shape("ORCA", shape, self._obs_dim)
        ob = self._obstacles
        if shape[0] >= PARALLEL_ROWS and numba.get_num_threads() > 1:
            o = ob if ob is not None else _NO_OBSTACLES
            return orca_from_obs_blocks(
                obs, dt, self.neighbor_dist_m, self.kernel_max_neighbors, self.time_horizon_s,
                self.radius_margin_m, self.safety_space_m, self.kernel_max_speed,
                self.time_horizon_obst_s, o.point, o.unit_dir, o.next, o.prev, o.convex,
                o.node_obstacle, o.node_left, o.node_right, o.root)
        if ob is None:
            return orca_from_obs(obs, dt, self.neighbor_dist_m, self.kernel_max_neighbors,
                                 self.time_horizon_s, self.radius_margin_m, self.safety_space_m,
                                 self.kernel_max_speed)
        return orca_from_obs_obstacles(
            obs, dt, self.neighbor_dist_m, self.kernel_max_neighbors, self.time_horizon_s,
            self.radius_margin_m, self.safety_space_m, self.kernel_max_speed, self.time_horizon_obst_s,
            ob.point, ob.unit_dir, ob.next, ob.prev, ob.convex, ob.node_obstacle, ob.node_left,
            ob.node_right, ob.root)

    def params(self) -> dict[str, Any]:
        return {"neighbor_dist_m": self.neighbor_dist_m, "max_neighbors": self.max_neighbors,
                "time_horizon_s": self.time_horizon_s, "time_horizon_obst_s": self.time_horizon_obst_s,
                "radius_margin_m": self.radius_margin_m, "safety_space_m": self.safety_space_m,
                "max_speed_mps": self.max_speed_mps,
                "obstacles": [list(map(list, o)) for o in self.obstacles]}
