"""The contract between the environment and everything that acts in it or reads its observations.

This module imports nothing of the project. It names:

* the robot observation's columns (the rotated joint state of SG-D3QN, ``9 + 5n`` columns, then
  ``7`` per wall node in scenarios with obstacles);
* the human observation's columns (own state, then neighbour slots, ``8 + 7K`` columns);
* the robot's discrete action tables and their count;
* the default time step, and the crowd-model interface (:class:`CrowdSpec`,
  :class:`HumanPolicyProtocol`).

No other module states a column index, a width or an action count: the environment writes the
columns named here, the crowd models, the robot agents and the learners read them by these
names. The tables of both layouts, with the meaning of each column, are in the docstring of
:mod:`crowdnav_mz.env` (``tests/test_spaces.py`` checks them row by row against these names and
against the environment's spaces).

Units: metres, seconds, radians, metres per second; angles in ``[−π, π)`` where wrapped.

Robot observation (float32, robot frame: origin at the robot, x axis towards its goal)
--------------------------------------------------------------------------------------
Columns ``0 … ROBOT_DIM − 1`` are the robot's own row (``R_*``); human ``i`` fills columns
``ROBOT_DIM + HUMAN_DIM·i + H_*``; in a scenario with wall nodes (``robot.wall_nodes`` ``w``,
0 on open floors), wall node ``k`` then fills ``ROBOT_DIM + HUMAN_DIM·n + WALL_DIM·k + W_*``.
:func:`robot_obs_dim` gives the width for ``n`` humans and ``w`` wall nodes.

A wall node is one obstacle edge near the robot: the edge's closest point to the robot's
centre, its direction (a unit vector turned so that the robot is on its left) and how far the
edge extends behind and ahead of that point; from these the whole segment is known, so a
look-ahead can move the node into the next frame exactly. The nodes are the nearest ``w``
edges whose closest point is within ``robot.wall_range_m``, nearest first; a polygon's edges
count only when the robot is on their outer side (the edges facing away are behind the
others); padding nodes are zeros with ``W_MASK = 0``.

Human observation (float32, world frame)
----------------------------------------
Columns ``0 … SELF_DIM − 1`` are the human's own state (``PX … V_PREF``); neighbour slot ``k``
fills columns ``SELF_DIM + NEIGHBOR_DIM·k + N_*``. :func:`human_obs_dim` gives the width for
``K`` slots.

The compiled kernels read these integers as compile-time constants; numba's on-disk cache of a
kernel does not notice a change here, so after changing a column clear the ``__pycache__``
folders of :mod:`crowdnav_mz` and its crowd models.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

DEFAULT_TIME_STEP_S = 0.25
"""The time step (s) of a scenario that states none, and of the components built without one
(the world, the robot agents, the look-ahead); a scenario's ``time_step_s`` is the time step of
its runs, handed to every component from there."""

# ------------------------------------------------------------------------- robot observation
R_PX, R_PY = 0, 1  # Robot position in its own frame (always 0, 0).
R_VX, R_VY = 2, 3  # Robot velocity (m/s), rotated into the frame.
R_RADIUS = 4  # Robot radius (m).
R_GOAL_DIST = 5  # Distance from the robot to its goal (m).
R_GOAL_HEADING = 6  # Direction of the goal in the frame (always 0).
R_V_PREF = 7  # Robot preferred speed (m/s).
R_HEADING = 8  # Robot heading relative to the goal direction (rad), wrapped to ``[−π, π)``.
ROBOT_DIM = 9  # Columns of the robot's own row, at the start of a robot observation.

H_PX, H_PY = 0, 1  # A human's position relative to the robot (m), rotated into the frame.
H_VX, H_VY = 2, 3  # A human's velocity (m/s), rotated into the frame.
H_RADIUS_SUM = 4  # A human's radius plus the robot's (m).
HUMAN_DIM = 5  # Columns of one human's row in a robot observation.

# The two-column quantities as slices (``obs[..., R_VEL]``: the robot's velocity).
R_POS = slice(R_PX, R_PY + 1)
R_VEL = slice(R_VX, R_VY + 1)
H_POS = slice(H_PX, H_PY + 1)
H_VEL = slice(H_VX, H_VY + 1)


W_PX, W_PY = 0, 1  # A wall node: the closest point of an obstacle edge to the robot (m), rotated.
W_DX, W_DY = 2, 3  # The edge's unit direction, rotated, oriented so the robot is on its left.
W_BACK = 4  # Length of the edge behind the closest point, along −(W_DX, W_DY) (m).
W_AHEAD = 5  # Length of the edge ahead of the closest point, along +(W_DX, W_DY) (m).
W_MASK = 6  # 1.0 when the node holds an edge, 0.0 for a padding node (all its columns 0).
WALL_DIM = 7  # Columns of one wall node, after the human rows of a robot observation.
WALL_FEATURES = W_MASK  # The columns the networks read (all but the mask).

W_POS = slice(W_PX, W_PY + 1)
W_DIR = slice(W_DX, W_DY + 1)


def robot_obs_dim(n_humans: int, n_walls: int = 0) -> int:
    """Width of a robot observation with ``n_humans`` humans and ``n_walls`` wall nodes:
    ``ROBOT_DIM + HUMAN_DIM·n + WALL_DIM·w`` (open floors: ``w = 0``, ``9 + 5n``)."""
    return ROBOT_DIM + HUMAN_DIM * n_humans + WALL_DIM * n_walls


def robot_obs_n_humans(width: int, n_walls: int = 0) -> int:
    """The number of humans in a robot observation of ``width`` columns with ``n_walls`` wall
    nodes; ``ValueError`` when ``width`` is not ``9 + 5n + 7·n_walls`` for some ``n >= 0``."""
    extra = width - ROBOT_DIM - WALL_DIM * n_walls
    if extra < 0 or extra % HUMAN_DIM:
        walls = f" + {WALL_DIM}·{n_walls}" if n_walls else ""
        raise ValueError(f"a robot observation has {ROBOT_DIM} + {HUMAN_DIM}n{walls} entries,"
                         f" got {width}")
    return extra // HUMAN_DIM


# ------------------------------------------------------------------------- human observation
PX, PY = 0, 1  # Own position (m).
VX, VY = 2, 3  # Own velocity (m/s): the velocity of the last step.
RADIUS = 4  # Own radius (m).
GX, GY = 5, 6  # Own goal (m).
V_PREF = 7  # Own preferred speed (m/s).
SELF_DIM = 8  # Number of own-state columns at the start of a human observation.

N_DX, N_DY = 0, 1  # A neighbour's position minus own position (m).
N_VX, N_VY = 2, 3  # A neighbour's velocity (m/s).
N_RADIUS = 4  # A neighbour's radius (m).
N_IS_ROBOT = 5  # 1.0 when the neighbour is the robot, else 0.0.
N_MASK = 6  # 1.0 when the slot holds an agent, 0.0 for a padding slot (all its columns 0).
NEIGHBOR_DIM = 7  # Number of columns of one neighbour slot.

# The two-column quantities as slices (``obs[..., GOAL]``: the own goal).
POS = slice(PX, PY + 1)
VEL = slice(VX, VY + 1)
GOAL = slice(GX, GY + 1)
N_POS = slice(N_DX, N_DY + 1)
N_VEL = slice(N_VX, N_VY + 1)


def human_obs_dim(n_slots: int) -> int:
    """Width of a human observation with ``n_slots`` neighbour slots: ``SELF_DIM +
    NEIGHBOR_DIM·K``."""
    return SELF_DIM + NEIGHBOR_DIM * n_slots


def human_obs_n_slots(width: int) -> int:
    """The number of neighbour slots in a human observation of ``width`` columns;
    ``ValueError`` when ``width`` is not ``8 + 7K`` for some ``K >= 0``."""
    extra = width - SELF_DIM
    if extra < 0 or extra % NEIGHBOR_DIM:
        raise ValueError(f"human observation length {width} is not {SELF_DIM} + {NEIGHBOR_DIM}*K")
    return extra // NEIGHBOR_DIM


def split_human_obs(obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split stacked human observations ``(m, D)`` into own state ``(m, SELF_DIM)`` and
    neighbour slots ``(m, K, NEIGHBOR_DIM)`` (views, no copy).

    Raises ``ValueError`` when ``D`` is not ``8 + 7K`` for some ``K >= 0``.
    """
    obs = np.asarray(obs)
    if obs.ndim != 2:
        raise ValueError(f"human observations must be a 2-D batch (m, D), got shape {obs.shape}")
    human_obs_n_slots(obs.shape[1])
    return obs[:, :SELF_DIM], obs[:, SELF_DIM:].reshape(obs.shape[0], -1, NEIGHBOR_DIM)


# --------------------------------------------------------------------------- robot actions
N_ROTATIONS = 16
"""Directions of the discrete robot actions."""
N_SPEEDS = 5
"""Speeds of the discrete robot actions, per direction."""
STOP_ACTION = 0
"""The discrete action that stops the robot."""
N_ACTIONS = 1 + N_ROTATIONS * N_SPEEDS
"""Discrete robot actions (81): :data:`STOP_ACTION`, then ``1 + N_SPEEDS·i + j`` for direction
``i`` and speed ``j``."""


def unicycle_actions(v_pref: float) -> tuple[np.ndarray, np.ndarray]:
    """``(rotation, speed)`` of each of the :data:`N_ACTIONS` heading-relative actions: action
    ``1 + N_SPEEDS·i + j`` turns by ``linspace(−π, π, N_ROTATIONS, endpoint=False)[i]`` (rad)
    and moves at ``(j + 1)/N_SPEEDS · v_pref`` (m/s); action 0 stops."""
    rot = np.linspace(-np.pi, np.pi, N_ROTATIONS, endpoint=False)
    speeds = (np.arange(1, N_SPEEDS + 1) / N_SPEEDS) * v_pref
    return (np.concatenate([[0.0], np.repeat(rot, N_SPEEDS)]),
            np.concatenate([[0.0], np.tile(speeds, N_ROTATIONS)]))


def holonomic_actions(v_pref: float) -> tuple[np.ndarray, np.ndarray]:
    """``(absolute heading, speed)`` of each of the :data:`N_ACTIONS` holonomic actions: action
    ``1 + N_SPEEDS·i + j`` moves along ``linspace(0, 2π, N_ROTATIONS, endpoint=False)[i]`` (rad)
    at ``(e^((j+1)/N_SPEEDS) − 1)/(e − 1) · v_pref`` (m/s); action 0 stops."""
    headings = np.linspace(0.0, 2 * np.pi, N_ROTATIONS, endpoint=False)
    speeds = (np.exp((np.arange(N_SPEEDS) + 1) / N_SPEEDS) - 1) / (np.e - 1) * v_pref
    return (np.concatenate([[0.0], np.repeat(headings, N_SPEEDS)]),
            np.concatenate([[0.0], np.tile(speeds, N_ROTATIONS)]))


# ----------------------------------------------------------------------- crowd-model interface
@dataclass(frozen=True)
class CrowdSpec:
    """What a crowd model may know about the environment it drives (``policy.bind(spec)``)."""

    time_step_s: float
    """The scenario's time step (s)."""
    n_humans: int
    n_neighbor_slots: int
    """``K`` of the human observations (:func:`human_obs_dim`)."""
    robot_visible: bool
    """Whether the robot fills a neighbour slot."""
    walls: tuple[tuple[float, float, float, float], ...] = ()
    """The scenario's static obstacles as segments ``(x1, y1, x2, y2)`` (polygon edges)."""
    obstacles: tuple[tuple[tuple[float, float], ...], ...] = ()
    """The same obstacles as vertex lists (two vertices: a wall; more: a closed polygon)."""

    @property
    def obs_dim(self) -> int:
        """Width of the human observations the model will get."""
        return human_obs_dim(self.n_neighbor_slots)


@runtime_checkable
class HumanPolicyProtocol(Protocol):
    """The minimum a crowd model must provide (``bind(spec)`` is optional): ``reset(seed)``
    starts an episode; ``act(obs)`` maps stacked human observations ``(m, obs_dim)`` (float32)
    to commanded velocities ``(m, 2)`` in m/s, world frame."""

    def reset(self, seed: int | None = None) -> None: ...

    def act(self, obs: np.ndarray) -> np.ndarray: ...
