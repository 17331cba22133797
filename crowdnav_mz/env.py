"""The crowd-navigation PettingZoo ``ParallelEnv``: one robot and ``n`` humans, all agents.

Description
-----------
A robot crosses a crowd to its goal (SPEC section 2: the CrowdNav / SG-D3QN benchmark). The
environment contains no policy: the robot *and every human* act through :meth:`step`. Bind a
crowd model to the humans with :class:`crowdnav_mz.wrappers.RobotEnv` (a single-robot
``gymnasium.Env``) or by calling ``policy.act`` on the stacked human observations yourself.

Agents
------
``robot_0`` and ``human_0 … human_{n-1}`` (``n`` from the scenario). All stay for the whole
episode and leave together when it ends.

Action Space
------------
``robot_0``, by ``robot.kinematics``:

* ``"unicycle"`` (default) — ``Discrete(81)``. ``0`` = stop. ``1 + 5·i + j`` turns by
  ``linspace(−π, π, 16, endpoint=False)[i]`` relative to the current heading (instantly), then
  moves at speed ``(j + 1)/5 · v_pref``.
* ``"holonomic"`` — ``Discrete(81)``. ``0`` = stop. ``1 + 5·i + j`` moves along the absolute
  heading ``linspace(0, 2π, 16, endpoint=False)[i]`` at ``(e^((j+1)/5) − 1)/(e − 1) · v_pref``.
* ``"velocity"`` — ``Box(−v_pref, v_pref, (2,), float32)``: a velocity in the robot's
  observation frame (x axis towards the goal, see below), so a policy acting from its observation
  needs no world-frame information (the ORCA robot uses this mode).

In the unicycle mode the heading turns by the action; in the other two it follows the direction
of motion. Humans: ``Box(−v_pref, v_pref, (2,), float32)``, a world-frame velocity (for a group
with ``v_pref_range_mps`` the box uses the range's upper end, and the speed limit below is each
episode's drawn ``v_pref``).

Speed limit: a velocity action inside its box but longer than ``v_pref`` is scaled down to
``v_pref`` (the agent's maximum speed; the robot's info reports ``speed_limited``). Actions
outside their space — a box component beyond ``±v_pref`` (``SPEED_TOLERANCE`` relative slack for
rounding), a wrong shape, NaN, an index outside ``[0, 81)`` — raise ``ValueError`` naming the
agent and the value.

Observation Space
-----------------
Every column has a name in :mod:`crowdnav_mz.spaces` (the second column of the tables).

``robot_0``: ``Box(−inf, inf, (9 + 5n,), float32)``, the rotated joint state of SG-D3QN, in a
robot-centred frame whose x axis points from the robot to its goal:

==============  ====================  ==========================================================
column          name                  meaning
==============  ====================  ==========================================================
0, 1            R_PX, R_PY            robot position in its own frame (always 0, 0)
2, 3            R_VX, R_VY            robot velocity (rotated)
4               R_RADIUS              robot radius
5               R_GOAL_DIST           distance to the goal
6               R_GOAL_HEADING        goal heading in the frame (always 0)
7               R_V_PREF              robot preferred speed
8               R_HEADING             robot heading relative to the goal direction, in [−π, π)
9 + 5i + 0, 1   H_PX, H_PY            human ``i``: position relative to the robot (rotated)
9 + 5i + 2, 3   H_VX, H_VY            human ``i``: velocity (rotated)
9 + 5i + 4      H_RADIUS_SUM          human ``i``: its radius + the robot's radius
==============  ====================  ==========================================================

In a scenario with wall nodes (``robot.wall_nodes`` = ``w``: by default 6 when the scenario has
obstacles, 0 on an open floor, whose observation is exactly the table above) the observation is
``Box(−inf, inf, (9 + 5n + 7w,), float32)``: after the humans, ``w`` wall nodes, the nearest
obstacle edges whose closest point is within ``robot.wall_range_m`` (default 4 m), nearest
first, padding nodes all zeros (a polygon edge counts only seen from its outer side). With
``o = 9 + 5n + 7k`` for node ``k``:

==============  ====================  ==========================================================
column          name                  meaning
==============  ====================  ==========================================================
o + 0, 1        W_PX, W_PY            the edge's closest point to the robot (rotated)
o + 2, 3        W_DX, W_DY            the edge's unit direction (rotated), the robot on its left
o + 4           W_BACK                the edge's length behind that point (along −direction)
o + 5           W_AHEAD               the edge's length ahead of that point (along +direction)
o + 6           W_MASK                1.0 for an edge, 0.0 for a padding node
==============  ====================  ==========================================================

``human_k``: ``Box(−inf, inf, (8 + 7n,), float32)`` in the world frame (the layout every crowd
model reads, :mod:`crowdnav_mz.policies.base`): own state, then ``n`` neighbour slots (the other
humans and, when visible, the robot) sorted by centre distance, nearest first; padding slots are
zeros:

==============  ====================  ==========================================================
column          name                  meaning
==============  ====================  ==========================================================
0, 1            PX, PY                own position
2, 3            VX, VY                own velocity (the velocity of the last step)
4               RADIUS                own radius
5, 6            GX, GY                own goal
7               V_PREF                own preferred speed
8 + 7k + 0, 1   N_DX, N_DY            slot ``k``: neighbour position minus own position
8 + 7k + 2, 3   N_VX, N_VY            slot ``k``: neighbour velocity
8 + 7k + 4      N_RADIUS              slot ``k``: neighbour radius
8 + 7k + 5      N_IS_ROBOT            slot ``k``: 1.0 for the robot, 0.0 for a human
8 + 7k + 6      N_MASK                slot ``k``: 1.0 when it holds an agent, 0.0 for padding
==============  ====================  ==========================================================

Rewards
-------
``robot_0`` each step (SPEC section 2; weights from the scenario's ``[reward]`` table):
``terminal + progress·(d_goal(t) − d_goal(t+1)) + discomfort·Σ_i min(0, d_i − discomfort_dist_m)``
where ``terminal`` is ``success`` (+0.25) on reaching the goal, ``collision`` (−0.25) on a
collision, else 0, and ``d_i`` is the closest surface distance to human ``i`` during the step
(linear relative motion over ``[t, t + dt]``).

``human_k``: ``progress·(d_goal(t) − d_goal(t+1))`` toward its own current goal, ``+ success``
on the step it first comes within its radius of that goal, ``+ collision`` when it overlaps
another human at the end of the step or its closest approach to the robot during the step is
below the sum of radii.

Starting State
--------------
The robot at ``robot.start`` with ``robot.heading_rad``, at rest; humans spawned by the
scenario's rules (:func:`crowdnav_mz.scenario.spawn_humans`), at rest.

Episode End
-----------
* Termination (robot): collision (closest approach to a human during the step below the sum of
  radii, or the robot's swept circle touching an obstacle) — checked first; success (the robot's
  end-of-step position within its radius of the goal).
* Truncation (robot): the time limit (``time_limit_s / time_step_s`` steps) without either.
* Humans are truncated whenever the robot's episode ends: the episode ends for all at once —
  with ``episode_end="robot"`` (the default). With ``episode_end="time_limit"`` the robot leaves
  ``agents`` at its termination (success or collision) and stays in the world at rest where it
  stopped, still an agent the humans can meet (and see, when visible), while the humans go on
  until the time limit truncates them; after it has left, ``step`` takes the humans' actions
  only, returns the humans' entries only, and their ``event`` is ``"running"`` until the time
  limit's ``"timeout"``.
Human–human overlaps are not terminal. Non-stop humans (``crowd.non_stop``) that stay within
their radius of their goal for ``goal_reach_steps`` steps get a new goal and stop (v = 0).

Infos
-----
``robot_0``: ``event`` (``"running"``, ``"success"``, ``"collision"``, ``"timeout"``),
``time_s``, ``min_distance_m`` (closest surface distance to any human during the step),
``discomfort`` (that distance below ``discomfort_dist_m``), ``progress_m``, ``collided_with``
(``"human_k"``, ``"obstacle"`` or ``None``). ``human_k``: ``event``, ``goal_reached`` (first
arrival at its current goal this step) and ``collided`` (it overlaps another human at the end of
the step, or came closer to the robot than the sum of radii during it: the collision term of its
reward).

Arguments
---------
``scenario`` (name, path or :class:`~crowdnav_mz.scenario.Scenario`), ``render_mode``
(``None``, ``"rgb_array"``, ``"human"``), ``split`` (``"train"``, ``"val"``, ``"test"``: seeds of
different splits draw from independent streams, so their episodes are disjoint by construction),
``episode_end`` (``"robot"`` or ``"time_limit"``, see Episode End), and scenario overrides as
``table__key=value`` (``robot__kinematics="velocity"``, ``robot__visible=True``); an unknown key
raises ``ScenarioError``.

Version History
---------------
* v0, initial release: the four obstacle-free scenarios (``simple``, ``complex``,
  ``complex_square``, ``generalization``), the three robot kinematics, the layouts and rewards
  above.
* v0, later changes (the name stays ``crowdnav_mz_v0``: with the same seed, actions and crowd,
  the four initial scenarios run the same episodes step for step, observations and rewards
  equal to the bit; what changed adds to the contract or concerns what the initial release did
  not have):

  - human infos report ``collided``;
  - randomised humans (``radius_range_m``, ``v_pref_range_mps``): radii and preferred speeds
    drawn per episode; a human's action box uses its group's largest speed, and any action
    inside the box is accepted and limited to the drawn ``v_pref``;
  - scenarios with obstacles (``corridor``, ``doorway``): spawns and new goals keep clear of
    them; crowd models receive them (``CrowdSpec.walls`` and ``CrowdSpec.obstacles``); a
    polygon means its real shape everywhere (its edges and its inside: a non-convex polygon no
    longer fills its convex hull); shapes that are degenerate or self-intersecting, and
    scenarios that cannot run, are refused when loaded;
  - ``render()`` before the first ``reset()`` raises ``RuntimeError``; new public members
    :meth:`~CrowdNavParallelEnv.draw_seed`, :meth:`~CrowdNavParallelEnv.robot_frame`,
    :attr:`~CrowdNavParallelEnv.human_speed_bounds`, :attr:`~CrowdNavParallelEnv.time_s`,
    :func:`view_extent`; ``dt`` is read-only (the scenario's time step);
  - ``episode_end="time_limit"`` (an argument; the default ``"robot"`` is the initial
    behaviour): the robot leaves at its termination and the humans walk on to the time limit;
  - every observation column, width and action count is named in :mod:`crowdnav_mz.spaces`
    (the tables above give the names); ``CrowdSpec`` lives there, importable from
    :mod:`crowdnav_mz.policies` as before;
  - wall nodes: in scenarios with obstacles the robot's observation ends with
    ``robot.wall_nodes`` wall nodes (6 by default; ``robot__wall_nodes=0`` gives the earlier
    ``9 + 5n`` observation); :attr:`~CrowdNavParallelEnv.wall_nodes` says how many. Open
    floors are unchanged.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from crowdnav_mz import _kernels as _k
from crowdnav_mz.scenario import Scenario, draw_new_goal, load_scenario, spawn_humans
from crowdnav_mz.spaces import (HUMAN_DIM, N_ACTIONS, N_ROTATIONS, N_SPEEDS, ROBOT_DIM, WALL_DIM,
                                CrowdSpec, holonomic_actions, human_obs_dim, robot_obs_dim,
                                unicycle_actions)
from crowdnav_mz.world import World

ROBOT = "robot_0"
EPISODE_ENDS = ("robot", "time_limit")
"""When an episode ends: with the robot's (the default), or at the time limit (the robot leaves
at its termination and the humans go on)."""
SPLITS = {"train": 0, "val": 1, "test": 2}
SPEED_TOLERANCE = 1e-5
"""Relative slack on the ±v_pref bounds of velocity actions, for float32 rounding."""
ROBOT_OBS_DIM, HUMAN_IN_ROBOT_OBS_DIM = ROBOT_DIM, HUMAN_DIM
"""Older names of :data:`crowdnav_mz.spaces.ROBOT_DIM` and :data:`~crowdnav_mz.spaces.HUMAN_DIM`
(the action names ``N_ACTIONS``, ``N_ROTATIONS``, ``N_SPEEDS``, ``unicycle_actions`` and
``holonomic_actions`` are importable from here too)."""
__all__ = ["CrowdNavParallelEnv", "HUMAN_IN_ROBOT_OBS_DIM", "N_ACTIONS", "N_ROTATIONS", "N_SPEEDS",
           "ROBOT", "ROBOT_OBS_DIM", "SPEED_TOLERANCE", "SPLITS", "holonomic_actions",
           "unicycle_actions", "view_extent"]


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


class CrowdNavParallelEnv(ParallelEnv):
    __doc__ = __doc__
    metadata = {"name": "crowdnav_mz_v0", "render_modes": ["human", "rgb_array"],
                "render_fps": 4, "is_parallelizable": True}

    def __init__(self, scenario: str | Scenario = "complex", *, render_mode: str | None = None,
                 split: str = "train", episode_end: str = "robot", **overrides: Any) -> None:
        if episode_end not in EPISODE_ENDS:
            raise ValueError(f"episode_end must be one of {', '.join(map(repr, EPISODE_ENDS))},"
                             f" got {episode_end!r}")
        self.episode_end = episode_end
        self.scenario = load_scenario(scenario, **overrides)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None,"
                             f" got {render_mode!r}")
        self.render_mode = render_mode
        self.split = self._check_split(split)
        s = self.scenario
        self.n_humans = n = s.n_humans
        self.human_agents = [f"human_{i}" for i in range(n)]
        self.possible_agents = [ROBOT] + self.human_agents
        self.agents: list[str] = []
        self._agent_set = frozenset(self.possible_agents)
        self.robot_radius = s.robot.radius_m
        self.robot_v_pref = s.robot.v_pref_mps
        self.human_radius = s.human_radii()
        self.human_v_pref = s.human_v_prefs()
        self.kinematics = s.robot.kinematics
        self.robot_visible = s.robot.visible
        self.world = World(np.concatenate([[s.robot.radius_m], self.human_radius]),
                           [o.vertices for o in s.obstacles], s.time_step_s)
        self.robot_goal = np.array(s.robot.goal, dtype=np.float64)
        self.human_goals = np.zeros((n, 2))

        if self.kinematics == "velocity":
            robot_action = spaces.Box(-self.robot_v_pref, self.robot_v_pref, (2,), np.float32)
        else:
            table = unicycle_actions if self.kinematics == "unicycle" else holonomic_actions
            self._action_angle, self._action_speed = table(self.robot_v_pref)
            robot_action = spaces.Discrete(N_ACTIONS)
        self.wall_nodes = s.robot.wall_nodes
        """Wall nodes in the robot's observation (``robot.wall_nodes``; 0 on open floors)."""
        self.robot_obs_dim = robot_obs_dim(n, self.wall_nodes)
        self._wall_scratch = np.empty(len(self.world.walls))
        self._wall_nodes = np.zeros((self.wall_nodes, WALL_DIM))
        self.human_obs_dim = human_obs_dim(n)
        self._observation_spaces = {ROBOT: spaces.Box(-np.inf, np.inf, (self.robot_obs_dim,), np.float32)}
        self._action_spaces = {ROBOT: robot_action}
        for i, a in enumerate(self.human_agents):
            self._observation_spaces[a] = spaces.Box(-np.inf, np.inf, (self.human_obs_dim,), np.float32)
            vp = float(self.human_v_pref[i])
            self._action_spaces[a] = spaces.Box(-vp, vp, (2,), np.float32)
        self._human_space_v = self.human_v_pref.copy()     # the action boxes' bounds
        self._human_box_limit = self._human_space_v * (1 + SPEED_TOLERANCE)
        self._rng: np.random.Generator | None = None
        self._window = None
        self._trail: list[np.ndarray] = []
        self._last_event: str | None = None     # None until the first reset: nothing to draw
        self.step_count = 0
        self.human_obs_array = np.zeros((n, self.human_obs_dim), np.float32)

    # ---------------------------------------------------------------------- spaces
    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_spaces[self._check_agent(agent)]

    def action_space(self, agent: str) -> spaces.Space:
        return self._action_spaces[self._check_agent(agent)]

    @property
    def dt(self) -> float:
        """The time step (s): the scenario's ``time_step_s``, the one the world integrates with."""
        return self.world.time_step_s

    @property
    def time_s(self) -> float:
        """Simulated time of the episode (s): steps taken times :attr:`dt`."""
        return self.step_count * self.dt

    def crowd_spec(self) -> CrowdSpec:
        """The facts a crowd model needs (passed to ``policy.bind``)."""
        return CrowdSpec(time_step_s=self.dt, n_humans=self.n_humans,
                         n_neighbor_slots=self.n_humans, robot_visible=self.robot_visible,
                         walls=tuple(map(tuple, self.world.walls.tolist())),
                         obstacles=tuple(o.vertices for o in self.scenario.obstacles))

    @property
    def human_speed_bounds(self) -> np.ndarray:
        """Each human's action-box bound (m/s) ``(n,)``, fixed when the env is built: the
        largest preferred speed it may draw."""
        return self._human_space_v.copy()

    def robot_frame(self) -> tuple[np.ndarray, float]:
        """The pose of the robot observation's frame in the world: its origin (the robot's
        position, ``(2,)``, m) and the angle (rad) of its x axis, from the robot towards its
        goal. A world point ``q`` has frame coordinates ``R(−angle)·(q − origin)``; velocity
        actions are turned by ``R(angle)`` into the world."""
        origin = self.world.position[0].copy()
        to_goal = self.robot_goal - origin
        return origin, math.atan2(to_goal[1], to_goal[0])

    def draw_seed(self) -> int:
        """A seed drawn from the episode's own generator, for something the episode drives (a
        crowd model's ``reset``): the episode's seed then fixes it too. Call it after
        :meth:`reset`."""
        if self._rng is None:
            raise RuntimeError("draw_seed() draws from the episode's generator; call reset() first")
        return int(self._rng.integers(2**63))

    def _check_agent(self, agent: str) -> str:
        if agent not in self._agent_set:
            raise KeyError(f"unknown agent {agent!r}; agents are {self.possible_agents[0]},"
                           f" human_0 … human_{self.n_humans - 1}")
        return agent

    @staticmethod
    def _check_split(split: str) -> str:
        if split not in SPLITS:
            raise ValueError(f"split must be one of {', '.join(SPLITS)}, got {split!r}")
        return split

    # ----------------------------------------------------------------------- reset
    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode. ``seed`` (with ``options["split"]``, default the env's split) fixes
        every draw of the episode; ``seed=None`` continues the previous stream. Other options are
        ignored with a warning."""
        options = dict(options or {})
        split = self._check_split(options.pop("split", self.split))
        if options:
            # PettingZoo's API test passes arbitrary options; warn rather than fail on them.
            warnings.warn(f"reset() ignores unknown option(s) {', '.join(map(repr, options))};"
                          " the only option is 'split'", stacklevel=2)
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
                raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
            self._rng = np.random.default_rng(
                np.random.SeedSequence(int(seed), spawn_key=(SPLITS[split],)))
        elif self._rng is None:
            self._rng = np.random.default_rng()
        s = self.scenario
        if s.randomised_humans:
            radii, v_prefs = s.draw_human_attributes(self._rng)
            self.human_radius[:] = radii
            self.human_v_pref[:] = v_prefs
            self.world.set_radii(np.concatenate([[s.robot.radius_m], radii]))
            starts, self.human_goals = spawn_humans(s, self._rng, radii)
        else:
            starts, self.human_goals = spawn_humans(s, self._rng)
        position = np.vstack([np.array(s.robot.start, dtype=np.float64)[None], starts])
        heading = np.zeros(self.n_humans + 1)
        heading[0] = s.robot.heading_rad
        self.world.set_state(position, np.zeros_like(position), heading)
        self._reach_count = np.zeros(self.n_humans, dtype=np.int64)
        self.step_count = 0
        self.agents = list(self.possible_agents)
        self._trail = [position.copy()] if self.render_mode else []
        self._last_event = "running"
        obs = self._observe()
        infos = {a: {} for a in self.agents}
        infos[ROBOT] = {"event": "running", "time_s": 0.0}
        if self.render_mode == "human":
            self.render()
        return obs, infos

    def set_state(self, *, robot_position=None, robot_velocity=None, robot_heading=None,
                  human_positions=None, human_velocities=None, human_goals=None):
        """Overwrite parts of the current episode's state (hand-built situations, replays) and
        return the new observations. Call after :meth:`reset`; arrays are world-frame."""
        if not self.agents:
            raise RuntimeError("set_state() needs a running episode; call reset() first")
        w = self.world
        pos, vel = w.position.copy(), w.velocity.copy()
        if robot_position is not None:
            pos[0] = robot_position
        if robot_velocity is not None:
            vel[0] = robot_velocity
        if human_positions is not None:
            pos[1:] = np.asarray(human_positions, dtype=np.float64).reshape(self.n_humans, 2)
        if human_velocities is not None:
            vel[1:] = np.asarray(human_velocities, dtype=np.float64).reshape(self.n_humans, 2)
        if human_goals is not None:
            self.human_goals = np.asarray(human_goals, dtype=np.float64).reshape(self.n_humans, 2).copy()
        heading = w.heading.copy()
        if robot_heading is not None:
            heading[0] = robot_heading
        if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(vel)) and np.all(np.isfinite(heading))):
            raise ValueError("set_state() values must be finite")
        w.set_state(pos, vel, heading)
        self._reach_count[:] = 0
        return self._observe()

    # ------------------------------------------------------------------------ step
    def step(self, actions: dict[str, Any]):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        robot_in = self.agents[0] == ROBOT
        if actions.keys() != (self._agent_set if robot_in else self._agent_set - {ROBOT}):
            missing = [a for a in self.agents if a not in actions]
            unknown = [a for a in actions if a not in self._agent_set]
            if unknown:
                raise KeyError(f"unknown agent(s) in actions: {', '.join(map(repr, unknown))}")
            if not missing:
                raise KeyError(f"{ROBOT} has left the episode (episode_end='time_limit'); give the"
                               " humans' actions only")
            raise KeyError(f"missing action(s) for: {', '.join(missing)}")
        w = self.world
        n = self.n_humans
        velocity = np.empty((n + 1, 2))
        if robot_in:
            velocity[0], heading, speed_limited = self._robot_velocity(actions[ROBOT])
        else:
            velocity[0], heading, speed_limited = 0.0, float(w.heading[0]), False
        if n:
            velocity[1:] = self._human_velocities(actions)
        w.heading[0] = heading
        d_h, h_gap = w.step(velocity)
        hg_before, hg_after = np.empty(n), np.empty(n)
        d_goal_before, d_goal_after = _k.goal_distances(
            w.prev_position, w.position, self.robot_goal, self.human_goals, hg_before, hg_after)
        self.step_count += 1
        s, rw = self.scenario, self.scenario.reward
        t = self.time_s

        # Robot: collision (humans first, then obstacles), success, timeout.
        k_min = int(np.argmin(d_h)) if n else -1
        d_min = float(d_h[k_min]) if n else math.inf
        collided_with = None
        if robot_in and d_min < 0.0:
            collided_with = self.human_agents[k_min]
        elif robot_in and w.has_obstacles and w.obstacle_contact_during_step(0):
            collided_with = "obstacle"
        timed_out = self.step_count >= s.max_steps
        if collided_with is not None:
            event, terminal = "collision", rw.collision
        elif robot_in and d_goal_after < self.robot_radius:
            event, terminal = "success", rw.success
        else:      # after the robot has left, only the time limit ends the episode
            event, terminal = ("timeout" if timed_out else "running"), 0.0
        progress = d_goal_before - d_goal_after
        rewards = {}
        if robot_in:
            discomfort = float(np.minimum(d_h - rw.discomfort_dist_m, 0.0).sum()) if n else 0.0
            rewards[ROBOT] = terminal + rw.progress * progress + rw.discomfort * discomfort

        # Humans: progress, goal reached, overlaps; then non-stop goal renewal.
        h_rewards = np.empty(n)
        goal_reached = np.empty(n, dtype=np.bool_)
        if n:
            _k.human_rewards(hg_before, hg_after, self.human_radius, h_gap, d_h,
                             self._reach_count, rw.progress, rw.success, rw.collision,
                             h_rewards, goal_reached)
            rewards.update(zip(self.human_agents, h_rewards.tolist()))
            if s.crowd.non_stop:
                renew = np.flatnonzero(self._reach_count >= s.crowd.goal_reach_steps)
                for i in renew.tolist():
                    self.human_goals[i] = draw_new_goal(s, self._rng, i, self.human_goals,
                                                        self.robot_goal)
                    w.velocity[i + 1] = 0.0
                    self._reach_count[i] = 0

        robot_ended = event in ("collision", "success")
        stays = robot_ended and self.episode_end == "time_limit"
        done = event != "running" and not stays
        crowd_event = "running" if stays else event
        terminated = dict.fromkeys(self.agents, False)
        truncated = dict.fromkeys(self.agents, done)
        if robot_ended:
            terminated[ROBOT] = True
            truncated[ROBOT] = False
        obs = self._observe()
        collided = ((h_gap < 0.0) | (d_h < 0.0)).tolist() if n else []
        infos = {a: {"event": crowd_event, "goal_reached": g, "collided": c}
                 for a, g, c in zip(self.human_agents, goal_reached.tolist(), collided)}
        if robot_in:
            infos[ROBOT] = {"event": event, "time_s": t, "min_distance_m": d_min,
                            "discomfort": d_min < rw.discomfort_dist_m, "progress_m": progress,
                            "collided_with": collided_with, "speed_limited": speed_limited}
            self._last_event = event
        else:
            del obs[ROBOT]
            if event == "timeout":
                self._last_event = event
        if self.render_mode:
            self._trail.append(w.position.copy())
            del self._trail[:-8]
            if self.render_mode == "human":
                self.render()
        if done:
            self.agents = []
        elif stays:
            self.agents = list(self.human_agents)
            w.velocity[0] = 0.0
        return obs, rewards, terminated, truncated, infos

    def _robot_velocity(self, action: Any) -> tuple[np.ndarray, float, bool]:
        heading = float(self.world.heading[0])
        if self.kinematics == "velocity":
            v = velocity_action(action, ROBOT, self.robot_v_pref)
            # The action is in the observation frame: rotate it into the world.
            _, rot = self.robot_frame()
            c, s_ = math.cos(rot), math.sin(rot)
            v = np.array([v[0] * c - v[1] * s_, v[0] * s_ + v[1] * c])
            speed = math.hypot(v[0], v[1])
            limited = speed > self.robot_v_pref
            if limited:
                v *= self.robot_v_pref / speed
            if speed > 0:
                heading = math.atan2(v[1], v[0])
            return v, heading, limited
        index = _action_index(action)
        if index is None or not 0 <= index < N_ACTIONS:
            raise ValueError(f"action for {ROBOT} must be an integer in [0, {N_ACTIONS}), got {action!r}")
        speed = self._action_speed[index]
        if self.kinematics == "unicycle":
            heading = _wrap(heading + self._action_angle[index])
            direction = heading
        else:
            direction = self._action_angle[index]
            if speed > 0:
                heading = direction
        return np.array([speed * math.cos(direction), speed * math.sin(direction)]), heading, False

    def _human_velocities(self, actions: dict[str, Any]) -> np.ndarray:
        try:
            v = np.array([actions[a] for a in self.human_agents], dtype=np.float64)
        except (ValueError, TypeError):
            v = None
        if v is None or v.shape != (self.n_humans, 2):
            for i, a in enumerate(self.human_agents):
                velocity_action(actions[a], a, self._human_space_v[i])
            raise AssertionError("unreachable: a malformed human action passed validation")
        bad = _k.first_bad_velocity(v, self._human_box_limit)
        if bad >= 0:
            a = self.human_agents[bad]
            velocity_action(actions[a], a, self._human_space_v[bad])
        _k.limit_speed(v, self.human_v_pref)
        return v

    # ------------------------------------------------------------------ observing
    def _observe(self) -> dict[str, np.ndarray]:
        w = self.world
        robot = np.empty(self.robot_obs_dim, np.float32)
        humans = np.empty((self.n_humans, self.human_obs_dim), np.float32)
        _k.observe(w.position, w.velocity, w.radius, float(w.heading[0]), self.robot_goal,
                   self.human_goals, self.human_v_pref, self.robot_v_pref, self.robot_visible,
                   robot, humans)
        if self.wall_nodes:
            origin, rot = self.robot_frame()
            _k.robot_wall_nodes(float(origin[0]), float(origin[1]), rot, w.walls, w.wall_outward,
                                self.scenario.robot.wall_range_m, self._wall_nodes,
                                self._wall_scratch)
            robot[robot_obs_dim(self.n_humans):] = self._wall_nodes.ravel()
        self.human_obs_array = humans
        out = {ROBOT: robot}
        out.update(zip(self.human_agents, humans))
        return out

    # -------------------------------------------------------------------- render
    def render(self):
        """``rgb_array``: the current frame (uint8, H×W×3); ``human``: shows it in a window.
        Before the first :meth:`reset` there is no frame: ``RuntimeError``."""
        if self.render_mode is None:
            import gymnasium

            gymnasium.logger.warn("render() called with render_mode=None; pass render_mode"
                                  " 'rgb_array' or 'human' to the constructor")
            return None
        if self._last_event is None:
            raise RuntimeError("render() draws the current episode; call reset() before render()")
        from crowdnav_mz.rendering import draw_frame

        w = self.world
        frame = draw_frame(
            positions=w.position, radii=w.radius, robot_index=0, robot_heading=float(w.heading[0]),
            robot_goal=self.robot_goal,
            human_goals=np.vstack([self.robot_goal[None], self.human_goals]),
            trails=np.array(self._trail) if len(self._trail) > 1 else None,
            obstacles=w.obstacles, extent_m=view_extent(self.scenario),
            text=(f"{self.scenario.name}  t = {self.time_s:.2f} s",
                  "" if self._last_event == "running" else self._last_event),
        )
        if self.render_mode == "rgb_array":
            return frame
        if self._window is None:
            from crowdnav_mz.rendering import HumanWindow

            self._window = HumanWindow()
        self._window.show(frame, self.metadata["render_fps"])
        return None

    def close(self):
        if self._window is not None:
            self._window.close()
            self._window = None


def velocity_action(action: Any, agent: str, v_pref: float, bound: str = " (v_pref)"
                     ) -> np.ndarray:
    """A velocity action checked against ``Box(-v_pref, v_pref, (2,))`` (with
    :data:`SPEED_TOLERANCE`), as float64; ``ValueError`` naming ``agent`` and the value for a
    wrong shape, a non-finite value or a component beyond the bound (``bound`` names it in the
    message). The crowd's env checks its humans' actions with it too."""
    try:
        v = np.asarray(action, dtype=np.float64)
    except (ValueError, TypeError):
        raise ValueError(f"action for {agent} must be a (vx, vy) velocity, got {action!r}") from None
    if v.shape != (2,):
        raise ValueError(f"action for {agent} must be a (vx, vy) velocity of shape (2,),"
                         f" got {action!r}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"action for {agent} is not finite: {action!r}")
    if np.any(np.abs(v) > v_pref * (1 + SPEED_TOLERANCE)):
        raise ValueError(f"action for {agent} is outside its space: {v.tolist()} has a component"
                         f" beyond ±{v_pref} m/s{bound}")
    return v


def _action_index(action: Any) -> int | None:
    if isinstance(action, (bool, np.bool_)):
        return None
    if isinstance(action, (int, np.integer)):
        return int(action)
    arr = np.asarray(action)
    if arr.shape == () and np.issubdtype(arr.dtype, np.integer):
        return int(arr)
    return None


def view_extent(s: Scenario) -> tuple[float, float, float, float]:
    """The square of the world a frame of ``s`` shows, ``(xmin, xmax, ymin, ymax)`` in metres:
    at least ±6 m, wide enough for every spawn region."""
    half = 6.0
    for g in s.humans:
        half = max(half, g.square_width_m / 2 + 1.0, g.circle_radius_m + g.noise_m + 1.5)
    return (-half, half, -half, half)
