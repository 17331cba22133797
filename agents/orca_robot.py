"""The ORCA robot baseline (SPEC sections 1 and 3): ORCA from the robot's own observation.

The robot runs the same RVO2-equivalent kernel as the ORCA crowd, on the rotated joint state it
observes (ORCA is invariant under rotation, so working in the robot-centred frame is exact):
its own position (the origin), velocity, radius, goal (at ``(d_goal, 0)``) and preferred speed,
and each human's relative position, velocity and radius. Its output is a velocity in that same
frame, which is what the environment's ``"velocity"`` kinematics takes.

Parameters: SPEC's ORCA values (neighbour distance 10 m, 10 neighbours, horizon 5 s, radius
margin 0.01 m) plus ``safety_space_m`` = 0.2 m. ``safety_on`` says where the safety space goes:
``"humans"`` (default, SPEC: added to the humans' radii) or ``"both"`` (the CrowdNav code adds it
to every radius of the robot's ORCA simulation, the robot's own included).

The robot is meant for scenarios where it is invisible: the humans do not react to it, so all
the avoiding is its own.

Static obstacles: the observation carries no walls, so in a scenario with ``[[obstacles]]`` the
robot uses the map — ``bind(env)`` takes the scenario's obstacles (RVO2's obstacle tree, built
once), and each ``act`` reads the observation frame's pose in the world from that environment
(:meth:`~crowdnav_mz.env.CrowdNavParallelEnv.robot_frame`) to express them in it (a
map-and-localisation baseline). Without obstacles it uses the observation
only.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from crowdnav_mz.policies.orca import ORCA, orca_from_obs, orca_from_obs_obstacles
from crowdnav_mz.policies.orca_obstacles import build_obstacles
from crowdnav_mz.spaces import (DEFAULT_TIME_STEP_S, GX, H_POS, H_RADIUS_SUM, H_VEL, HUMAN_DIM,
                                N_MASK, N_POS, N_RADIUS, N_VEL, NEIGHBOR_DIM, R_GOAL_DIST,
                                R_RADIUS, R_V_PREF, R_VEL, RADIUS, ROBOT_DIM, SELF_DIM, V_PREF,
                                VEL, human_obs_dim, robot_obs_n_humans)


class ORCARobot:
    """ORCA acting from the robot observation; ``act(obs)`` returns an observation-frame velocity."""

    name = "orca"
    kinematics = "velocity"

    def __init__(self, *, time_step_s: float = DEFAULT_TIME_STEP_S, safety_space_m: float = 0.2,
                 safety_on: str = "humans", **orca_params: Any) -> None:
        if safety_on not in ("humans", "both"):
            raise ValueError(f"safety_on must be 'humans' or 'both', got {safety_on!r}")
        # Validation of every ORCA parameter lives in the ORCA class.
        self._orca = ORCA(time_step_s=time_step_s, safety_space_m=safety_space_m, **orca_params)
        self.safety_on = safety_on
        self._env: Any = None
        self._obstacles = None
        self._wall_nodes = 0

    def bind(self, env: Any) -> None:
        """Take the time step of the environment the robot will act in, and its obstacles."""
        self._orca.time_step_s = float(env.dt)
        scenario = getattr(env, "scenario", None)
        obstacles = [o.vertices for o in getattr(scenario, "obstacles", ())]
        self._obstacles = build_obstacles(obstacles) if obstacles else None
        self._env = env if obstacles else None
        self._wall_nodes = int(getattr(env, "wall_nodes", 0))

    def _frame_obstacles(self) -> tuple[np.ndarray, np.ndarray]:
        """The obstacle vertices and edge directions in the robot's observation frame."""
        p, phi = self._env.robot_frame()
        c, s = math.cos(phi), math.sin(phi)
        to_frame = np.array([[c, -s], [s, c]])          # row vectors: v @ to_frame = R(-phi) v
        ob = self._obstacles
        return (np.ascontiguousarray((ob.point - p) @ to_frame),
                np.ascontiguousarray(ob.unit_dir @ to_frame))

    def reset(self, seed: int | None = None) -> None:
        """ORCA is deterministic; nothing to reset."""

    def joint_state_rows(self, obs: np.ndarray) -> np.ndarray:
        """The robot observation(s) ``(B, 9 + 5n)`` rewritten in the human-observation layout
        ``(B, 8 + 7n)`` (:mod:`crowdnav_mz.spaces`): own state at the origin (goal at
        ``(d_goal, 0)``), then the humans as neighbour slots."""
        obs = np.atleast_2d(np.asarray(obs, dtype=np.float32))
        n = robot_obs_n_humans(obs.shape[1], self._wall_nodes)   # the wall nodes: ORCA reads the map
        b = obs.shape[0]
        rows = np.zeros((b, human_obs_dim(n)), np.float32)
        r_robot = obs[:, R_RADIUS]
        rows[:, VEL] = obs[:, R_VEL]
        rows[:, RADIUS] = r_robot
        rows[:, GX] = obs[:, R_GOAL_DIST]
        rows[:, V_PREF] = obs[:, R_V_PREF]
        humans = obs[:, ROBOT_DIM:ROBOT_DIM + HUMAN_DIM * n].reshape(b, n, HUMAN_DIM)
        slots = rows[:, SELF_DIM:].reshape(b, n, NEIGHBOR_DIM)
        slots[..., N_POS] = humans[..., H_POS]
        slots[..., N_VEL] = humans[..., H_VEL]
        slots[..., N_RADIUS] = humans[..., H_RADIUS_SUM] - r_robot[:, None]
        if self.safety_on == "humans":
            slots[..., N_RADIUS] += self._orca.safety_space_m
        slots[..., N_MASK] = 1.0
        return rows

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Velocity ``(2,)`` (or ``(B, 2)`` for a batch) in the observation frame."""
        single = np.ndim(obs) == 1
        rows = self.joint_state_rows(obs)
        o = self._orca
        # The kernel inflates every radius (own and neighbours') by margin + its safety argument;
        # with safety on the humans only, joint_state_rows has already added it to their radii.
        own_safety = o.safety_space_m if self.safety_on == "both" else 0.0
        if self._obstacles is None:
            v = orca_from_obs(rows, o.time_step_s, o.neighbor_dist_m, o.kernel_max_neighbors,
                              o.time_horizon_s, o.radius_margin_m, own_safety, o.kernel_max_speed)
            return v[0] if single else v
        if not single:
            raise ValueError("with obstacles the ORCA robot acts on one observation at a time"
                             " (it reads its pose from the environment it is bound to)")
        ob = self._obstacles
        point, unit = self._frame_obstacles()
        v = orca_from_obs_obstacles(rows, o.time_step_s, o.neighbor_dist_m, o.kernel_max_neighbors,
                                    o.time_horizon_s, o.radius_margin_m, own_safety,
                                    o.kernel_max_speed, o.time_horizon_obst_s, point, unit, ob.next,
                                    ob.prev, ob.convex, ob.node_obstacle, ob.node_left,
                                    ob.node_right, ob.root)
        return v[0]

    def params(self) -> dict[str, Any]:
        return {**self._orca.params(), "safety_on": self.safety_on}
