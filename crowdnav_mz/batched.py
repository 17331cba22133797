"""A batched world: ``K`` worlds of one scenario stepped together by compiled code, arrays in and
arrays out.

:class:`BatchedCrowdEnv` is the :class:`~crowdnav_mz.env.CrowdNavParallelEnv` of ``K`` worlds at
once, without the per-agent dicts. World ``k``'s episodes are the ParallelEnv's for the same seed,
step for step and to the bit (observations, rewards, flags; tested for every scenario): each world
runs the single-world kernels of :mod:`crowdnav_mz._kernels` in the ParallelEnv's order, with its
own generator for its draws (spawns, new goals; the compiled passes draw from them as a numba
typed list). A step is two compiled passes over all worlds
(:func:`~crowdnav_mz._kernels.step_worlds`, the non-stop humans' new goals included, then
:func:`~crowdnav_mz._kernels.observe_worlds`), and resets one more
(:func:`~crowdnav_mz._kernels.spawn_worlds`); with ``threads > 1`` the worlds are split across
that many threads (numba), which changes no result.

Spaces
------
The ParallelEnv's, with a leading world axis: robot actions ``(K,)`` integers in
``[0, N_ACTIONS)`` (unicycle and holonomic kinematics) or ``(K, 2)`` velocities in the robot's
observation frame (``"velocity"``); human velocities ``(K, n, 2)`` (world frame, m/s, each
component within the human's ``±v_pref`` box; longer than ``v_pref`` is scaled down to it).
Observations: ``robot_obs`` ``(K, 9 + 5n [+ 7w])`` and ``human_obs`` ``(K, n, 8 + 7n)``, float32,
the layouts tabled in :mod:`crowdnav_mz.env`. A bad action — a wrong shape, NaN, an index outside
``[0, N_ACTIONS)``, a component beyond its box — raises ``ValueError`` naming the world and the
agent.

Rewards, terminations, infos
----------------------------
:class:`BatchStep` holds, per world, the robot's reward and each human's (SPEC section 2, the
ParallelEnv's formulas), the robot's ``event`` (:data:`EVENTS`), ``terminated`` (success or
collision) and ``truncated`` (the time limit), and the ParallelEnv's infos as arrays: ``time_s``,
``min_distance_m``, ``progress_m``, ``hit`` (``-1`` none, ``-2`` an obstacle, ``i >= 0``
``human_i``), ``speed_limited``, and per human ``goal_reached`` and ``collided`` (and the
distances behind them: ``robot_gap``, ``human_gap``, ``wall_gap``). By default the episode ends
for every agent of a world with its robot's (``episode_end="robot"``); with
``episode_end="time_limit"`` a robot that succeeds or collides leaves (``terminated`` on that
step, then ``robot_in`` false: it stands where it stopped, its actions ignored) and the humans
walk on until the time limit, as in the ParallelEnv.

Resets
------
``reset(seed)`` starts every world: ``seed`` an integer (world ``k`` takes ``seed + k``), one
seed per world, or ``None`` (each world's stream goes on). With ``autoreset=True`` (the default)
a world whose episode ends starts its next one at once, continuing its own generator as
``CrowdNavParallelEnv.reset(seed=None)`` does, or from the next seed of a queue given with
:meth:`BatchedCrowdEnv.queue_seeds`; the step's result then carries the ending observation in
``final_robot_obs`` / ``final_human_obs`` and the new episode's in ``robot_obs`` / ``human_obs``
(gymnasium's same-step autoreset), for the worlds listed in ``ended``. With ``autoreset=False`` a finished world stands idle (its
``active`` flag false, its actions ignored) until :meth:`BatchedCrowdEnv.reset_worlds` starts it.

``draw_crowd_seeds=True`` makes every reset also draw one seed from the world's generator after
spawning, as :class:`crowdnav_mz.wrappers.RobotEnv` does for its crowd model, so that a world's
episodes equal a ``RobotEnv``'s for the same seed (:attr:`BatchedCrowdEnv.crowd_seeds` holds them).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from crowdnav_mz import _kernels as _k
from crowdnav_mz.env import EPISODE_ENDS, SPEED_TOLERANCE, SPLITS, velocity_action
from crowdnav_mz.scenario import (MAX_SPAWN_TRIES, Scenario, load_scenario, spawn_failure,
                                  spawn_tables)
from crowdnav_mz.spaces import (N_ACTIONS, CrowdSpec, holonomic_actions, human_obs_dim,
                                robot_obs_dim, unicycle_actions)
from crowdnav_mz.world import World

EVENTS = ("running", "success", "collision", "timeout")
"""The robot's events, indexed by :attr:`BatchStep.event`'s codes."""
_KINEMATICS = {"unicycle": _k.KIN_UNICYCLE, "holonomic": _k.KIN_HOLONOMIC,
               "velocity": _k.KIN_VELOCITY}

__all__ = ["EVENTS", "BatchStep", "BatchedCrowdEnv", "using_threads"]


@dataclass
class BatchStep:
    """What one :meth:`BatchedCrowdEnv.step` returns, one row per world (``K`` rows)."""

    robot_obs: np.ndarray        # (K, robot_obs_dim) float32: the current episode's
    human_obs: np.ndarray        # (K, n, human_obs_dim) float32
    robot_reward: np.ndarray     # (K,) float64
    human_reward: np.ndarray     # (K, n) float64
    event: np.ndarray            # (K,) int8, an index into EVENTS
    terminated: np.ndarray       # (K,) bool: success or collision
    truncated: np.ndarray        # (K,) bool: the time limit
    time_s: np.ndarray           # (K,) float64: the episode's time after the step
    min_distance_m: np.ndarray   # (K,) float64: closest surface distance to a human in the step
    progress_m: np.ndarray       # (K,) float64
    hit: np.ndarray              # (K,) int64: -1 none, -2 an obstacle, i >= 0 human_i
    speed_limited: np.ndarray    # (K,) bool
    goal_reached: np.ndarray     # (K, n) bool
    collided: np.ndarray         # (K, n) bool
    robot_gap: np.ndarray        # (K, n): each human's closest approach to the robot (m)
    human_gap: np.ndarray        # (K, n): end-of-step gap to the nearest other human (m)
    wall_gap: np.ndarray         # (K, n): end-of-step gap to the nearest obstacle (m; inf: none)
    robot_was_in: np.ndarray     # (K,) bool: the robot was in its episode for this step
    active: np.ndarray           # (K,) bool: the world stepped (False: idle, its row is stale)
    ended: np.ndarray            # (E,) int64: the worlds whose episode ended in this step
    final_robot_obs: np.ndarray  # (E, robot_obs_dim): their ending observations
    final_human_obs: np.ndarray  # (E, n, human_obs_dim)
    reset: np.ndarray            # (K,) bool: the world ended an episode and started the next

    @property
    def done(self) -> np.ndarray:
        """The worlds whose episode ended in this step (with ``episode_end="time_limit"``, a
        robot's success or collision does not end it)."""
        done = np.zeros(len(self.active), dtype=bool)
        done[self.ended] = True
        return done


class BatchedCrowdEnv:
    """``K`` worlds of one scenario stepped together (module docstring: spaces, rewards, resets).

    ``BatchedCrowdEnv("complex", num_worlds=64, split="test", threads=2, autoreset=True,
    draw_crowd_seeds=False, copy=True, episode_end="robot", **overrides)``: the scenario by
    name, path or :class:`~crowdnav_mz.scenario.Scenario`, with ``table__key=value`` overrides
    as for the ParallelEnv. ``threads``: how many threads the compiled passes split the worlds over.
    ``copy=False``: :meth:`step` returns the env's own observation buffers
    (:attr:`robot_obs`, :attr:`human_obs`), which the next step overwrites.
    """

    def __init__(self, scenario: str | Scenario = "complex", num_worlds: int = 64, *,
                 split: str = "train", threads: int = 1, autoreset: bool = True,
                 draw_crowd_seeds: bool = False, copy: bool = True, episode_end: str = "robot",
                 **overrides: Any) -> None:
        if isinstance(num_worlds, bool) or not isinstance(num_worlds, (int, np.integer)) \
                or num_worlds < 1:
            raise ValueError(f"num_worlds must be an integer >= 1, got {num_worlds!r}")
        self.threads = _check_threads(threads)
        if split not in SPLITS:
            raise ValueError(f"split must be one of {', '.join(SPLITS)}, got {split!r}")
        self.split = split
        self.autoreset = bool(autoreset)
        self.copy = bool(copy)
        if episode_end not in EPISODE_ENDS:
            raise ValueError(f"episode_end must be one of {', '.join(map(repr, EPISODE_ENDS))},"
                             f" got {episode_end!r}")
        self.episode_end = episode_end
        self.draw_crowd_seeds = bool(draw_crowd_seeds)
        self.scenario = s = load_scenario(scenario, **overrides)
        self.num_worlds = K = int(num_worlds)
        self.n_humans = n = s.n_humans
        self.kinematics = s.robot.kinematics
        self.robot_visible = s.robot.visible
        self.robot_radius = s.robot.radius_m
        self.robot_v_pref = s.robot.v_pref_mps
        self.robot_goal = np.array(s.robot.goal, dtype=np.float64)
        self.dt = s.time_step_s
        # The geometry every world shares (a World builds and checks it once).
        shape = World(np.concatenate([[s.robot.radius_m], s.human_radii()]),
                      [o.vertices for o in s.obstacles], s.time_step_s)
        self.walls, self.wall_polygon, self.wall_outward = (shape.walls, shape.wall_polygon,
                                                            shape.wall_outward)
        self.wall_nodes = s.robot.wall_nodes
        self.robot_obs_dim = robot_obs_dim(n, self.wall_nodes)
        self.human_obs_dim = human_obs_dim(n)
        if self.kinematics == "velocity":
            self._angle = self._speed = np.zeros(1)
        else:
            table = unicycle_actions if self.kinematics == "unicycle" else holonomic_actions
            self._angle, self._speed = table(self.robot_v_pref)
        self.human_speed_bounds = s.human_v_prefs()
        """Each human's action-box bound (m/s) ``(n,)``: the largest preferred speed it may draw."""
        self._box_limit = self.human_speed_bounds * (1 + SPEED_TOLERANCE)
        self._tables = spawn_tables(s)
        self._weights = np.array([s.reward.success, s.reward.collision, s.reward.progress,
                                  s.reward.discomfort, s.reward.discomfort_dist_m])

        self.position = np.zeros((K, n + 1, 2))
        """World positions ``(K, n + 1, 2)`` (m); agent 0 is the robot (the state lives here)."""
        self.prev_position = np.zeros((K, n + 1, 2))
        self.velocity = np.zeros((K, n + 1, 2))
        self.heading = np.zeros((K, n + 1))
        self.radius = np.tile(np.concatenate([[s.robot.radius_m], s.human_radii()]), (K, 1))
        self.human_goals = np.zeros((K, n, 2))
        self.human_v_pref = np.tile(s.human_v_prefs(), (K, 1))
        self.reach_count = np.zeros((K, n), dtype=np.int64)
        self.step_count = np.zeros(K, dtype=np.int64)
        self.active = np.zeros(K, dtype=bool)
        self.robot_in = np.zeros(K, dtype=bool)
        """Whether each world's robot is still in its episode (``episode_end="time_limit"``: a
        robot that succeeded or collided stands still where it stopped until the time limit)."""
        self.crowd_seeds = np.zeros(K, dtype=np.int64)
        """The seed each world's current episode drew for its crowd (``draw_crowd_seeds``)."""
        self.episode_seeds = np.full(K, -1, dtype=np.int64)
        """The seed each world's current episode started from (-1: its stream went on)."""
        self.robot_obs = np.zeros((K, self.robot_obs_dim), np.float32)
        self.human_obs = np.zeros((K, n, self.human_obs_dim), np.float32)
        self._rngs: list[np.random.Generator | None] = [None] * K
        # The same generators as a numba typed list, for the compiled passes (spawns and new
        # goals draw from them; the states are shared with the Python objects).
        placeholder = np.random.default_rng(0)
        self._gens = numba.typed.List([placeholder] * K)
        c = s.crowd
        self._renewal = (float(c.new_goal_circle_radius_m), float(c.new_goal_noise_m),
                         float(c.new_goal_clearance_m),
                         self._tables.arrays[1] + c.spawn_clearance_m, MAX_SPAWN_TRIES)
        self._queue: deque[int] = deque()

    # ------------------------------------------------------------------------ facts
    @property
    def max_steps(self) -> int:
        return self.scenario.max_steps

    def crowd_spec(self) -> CrowdSpec:
        """The facts a crowd model needs (``policy.bind``), the ParallelEnv's."""
        return CrowdSpec(time_step_s=self.dt, n_humans=self.n_humans,
                         n_neighbor_slots=self.n_humans, robot_visible=self.robot_visible,
                         walls=tuple(map(tuple, self.walls.tolist())),
                         obstacles=tuple(o.vertices for o in self.scenario.obstacles))

    # ----------------------------------------------------------------------- resets
    def reset(self, seed: int | Sequence[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Start an episode in every world and return ``(robot_obs, human_obs)`` (copies).
        ``seed``: an integer (world ``k`` takes ``seed + k``), ``K`` seeds, or ``None`` (every
        world's stream goes on). Forgets queued seeds."""
        K = self.num_worlds
        if seed is None:
            seeds: list[int | None] = [None] * K
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + k for k in range(K)]
        else:
            seeds = list(seed)
            if len(seeds) != K:
                raise ValueError(f"reset() takes one seed per world ({K}), got {len(seeds)}")
        self._queue.clear()
        self.reset_worlds(range(K), seeds)
        return self.robot_obs.copy(), self.human_obs.copy()

    def queue_seeds(self, seeds: Iterable[int]) -> None:
        """Seeds for the next episodes that start by autoreset, taken in order (a world whose
        episode ends takes the next one; with the queue empty its stream goes on). With
        ``autoreset=False``, :meth:`reset_worlds` without seeds takes them too."""
        for s in seeds:
            self._queue.append(_check_seed(s))

    @property
    def queued(self) -> int:
        """Seeds left in the queue."""
        return len(self._queue)

    def reset_worlds(self, worlds: Iterable[int], seeds: Sequence[int | None] | None = None) -> None:
        """Start a new episode in each of ``worlds`` (indices; their observations are updated in
        :attr:`robot_obs` / :attr:`human_obs`), from ``seeds`` (one each, ``None``: the stream
        goes on) or, without ``seeds``, from the queue while it lasts."""
        idx = [_check_world(w, self.num_worlds) for w in worlds]
        if seeds is None:
            seeds = [self._queue.popleft() if self._queue else None for _ in idx]
        elif len(seeds) != len(idx):
            raise ValueError(f"reset_worlds() takes one seed per world, got {len(seeds)} seeds"
                             f" for {len(idx)} worlds")
        mask = np.zeros(self.num_worlds, dtype=bool)
        s = self.scenario
        for k, seed in zip(idx, seeds):
            if seed is not None:
                seed = _check_seed(seed)
                self._set_rng(k, np.random.default_rng(
                    np.random.SeedSequence(seed, spawn_key=(SPLITS[self.split],))))
            elif self._rngs[k] is None:
                self._set_rng(k, np.random.default_rng())
            self.episode_seeds[k] = -1 if seed is None else seed
            if s.randomised_humans:
                radii, v_prefs = s.draw_human_attributes(self._rngs[k])
                self.radius[k, 1:] = radii
                self.human_v_pref[k] = v_prefs
            mask[k] = True
        t = self._tables
        starts = np.zeros((self.num_worlds, self.n_humans, 2))
        failed = np.full(self.num_worlds, -1, dtype=np.int64)
        with using_threads(self.threads):
            _k.spawn_worlds(mask, self._gens, t.arrays[0], np.ascontiguousarray(self.radius[:, 1:]),
                            *t.arrays[2:], t.robot_radius, t.robot_start, t.robot_goal,
                            float(s.crowd.spawn_clearance_m), MAX_SPAWN_TRIES, t.walls, t.closed,
                            starts, self.human_goals, failed)
        if (failed >= 0).any():
            raise spawn_failure(s, int(failed[failed >= 0][0]))
        self.position[mask, 0] = s.robot.start
        self.position[mask, 1:] = starts[mask]
        self.prev_position[mask] = self.position[mask]
        self.velocity[mask] = 0.0
        self.heading[mask] = 0.0
        self.heading[mask, 0] = s.robot.heading_rad
        self.reach_count[mask] = 0
        self.step_count[mask] = 0
        self.active[mask] = True
        self.robot_in[mask] = True
        if self.draw_crowd_seeds:
            for k in idx:
                self.crowd_seeds[k] = int(self._rngs[k].integers(2**63))
        self._observe(mask)

    def place_robot(self, worlds: Iterable[int], position: Sequence[float]) -> None:
        """Put the robot of each of ``worlds`` at ``position`` (world frame, m), at rest, as the
        ParallelEnv's ``set_state(robot_position=…, robot_velocity=(0, 0))`` does (their
        observations are updated)."""
        mask = np.zeros(self.num_worlds, dtype=bool)
        for w in worlds:
            mask[_check_world(w, self.num_worlds)] = True
        p = np.asarray(position, dtype=np.float64)
        if p.shape != (2,) or not np.all(np.isfinite(p)):
            raise ValueError(f"position must be a finite (x, y), got {position!r}")
        self.position[mask, 0] = p
        self.velocity[mask, 0] = 0.0
        self.prev_position[mask] = self.position[mask]
        self.reach_count[mask] = 0
        self._observe(mask)

    def deactivate(self, worlds: Iterable[int]) -> None:
        """Stop stepping ``worlds`` until :meth:`reset_worlds` starts them again."""
        for w in worlds:
            self.active[_check_world(w, self.num_worlds)] = False

    def _set_rng(self, k: int, rng: np.random.Generator) -> None:
        self._rngs[k] = rng
        self._gens[k] = rng

    # ------------------------------------------------------------------------- step
    def step(self, robot_actions: Any, human_velocities: Any = None,
             worlds: np.ndarray | None = None) -> BatchStep:
        """Step every active world: ``robot_actions`` ``(K,)`` or ``(K, 2)``, ``human_velocities``
        ``(K, n, 2)`` (``None`` with no humans). Rows of idle worlds are ignored; so are the
        rows of worlds left out of the bool mask ``worlds`` (default: all), which stand still."""
        K, n = self.num_worlds, self.n_humans
        if worlds is not None:
            worlds = np.asarray(worlds)
            if worlds.shape != (K,) or worlds.dtype != np.bool_:
                raise ValueError(f"worlds must be a bool mask of shape ({K},), got {worlds.dtype}"
                                 f" of shape {worlds.shape}")
        active = self.active.copy() if worlds is None else self.active & worlds
        if not active.any():
            raise RuntimeError("step() with no active world: call reset() first")
        index, vel_action = self._robot_actions(robot_actions, active & self.robot_in)
        human_vel = self._human_velocities(human_velocities, active)
        r_reward = np.zeros(K)
        h_reward = np.zeros((K, n))
        event = np.zeros(K, dtype=np.int8)
        hit = np.full(K, _k.HIT_NONE, dtype=np.int64)
        d_min = np.full(K, np.inf)
        progress = np.zeros(K)
        limited = np.zeros(K, dtype=np.bool_)
        goal_reached = np.zeros((K, n), dtype=np.bool_)
        collided = np.zeros((K, n), dtype=np.bool_)
        robot_gap = np.full((K, n), np.inf)
        human_gap = np.full((K, n), np.inf)
        wall_gap = np.full((K, n), np.inf)
        robot_was_in = self.robot_in.copy()
        stays = self.episode_end == "time_limit"
        s = self.scenario
        with using_threads(self.threads):
            _k.step_worlds(active, _KINEMATICS[self.kinematics], index, vel_action, self._angle,
                           self._speed, float(self.robot_v_pref), self.position,
                           self.prev_position, self.velocity, self.heading, self.radius,
                           self.robot_goal, self.human_goals, self.human_v_pref, human_vel,
                           float(self.dt), self.walls, self.wall_polygon, self._weights,
                           self.reach_count, self.step_count, s.max_steps,
                           s.crowd.goal_reach_steps, s.crowd.non_stop, self._gens, *self._renewal,
                           self.robot_in, stays, r_reward, h_reward, event, hit, d_min, progress,
                           limited, goal_reached, collided, robot_gap, human_gap, wall_gap)
            self._observe(active)
        terminated = active & ((event == _k.EVENT_SUCCESS) | (event == _k.EVENT_COLLISION))
        truncated = active & (event == _k.EVENT_TIMEOUT)
        left = terminated & stays                 # the robot leaves; the humans walk on
        done = active & (event != _k.EVENT_RUNNING) & ~left
        self.velocity[left, 0] = 0.0
        time_s = self.step_count * self.dt
        ended = np.flatnonzero(done)
        final_robot = self.robot_obs[ended]
        final_human = self.human_obs[ended]
        if len(ended):
            self.active[ended] = False
            if self.autoreset:
                self.reset_worlds(ended.tolist())
        reset = done & self.active
        robot_obs, human_obs = ((self.robot_obs.copy(), self.human_obs.copy()) if self.copy
                                else (self.robot_obs, self.human_obs))
        return BatchStep(robot_obs=robot_obs, human_obs=human_obs, robot_reward=r_reward,
                         human_reward=h_reward, event=event, terminated=terminated,
                         truncated=truncated, time_s=time_s, min_distance_m=d_min,
                         progress_m=progress, hit=hit, speed_limited=limited,
                         goal_reached=goal_reached, collided=collided, robot_gap=robot_gap,
                         human_gap=human_gap, wall_gap=wall_gap, robot_was_in=robot_was_in,
                         active=active,
                         ended=ended, final_robot_obs=final_robot, final_human_obs=final_human,
                         reset=reset)

    def _observe(self, mask: np.ndarray) -> None:
        with using_threads(self.threads):
            _k.observe_worlds(mask, self.position, self.velocity, self.heading, self.radius,
                              self.robot_goal, self.human_goals, self.human_v_pref,
                              float(self.robot_v_pref), self.robot_visible, self.walls,
                              self.wall_outward, float(self.scenario.robot.wall_range_m),
                              self.wall_nodes, self.robot_obs, self.human_obs)

    # ------------------------------------------------------------------ checking
    def _robot_actions(self, actions: Any, active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        K = self.num_worlds
        live = np.flatnonzero(active)
        if self.kinematics == "velocity":
            try:
                v = np.asarray(actions, dtype=np.float64)
            except (ValueError, TypeError):
                raise ValueError(f"robot actions must be (vx, vy) velocities of shape ({K}, 2),"
                                 f" got {actions!r}") from None
            if v.shape != (K, 2):
                raise ValueError(f"robot actions must have shape ({K}, 2) (one velocity per"
                                 f" world), got {v.shape}")
            bad = ~np.isfinite(v[live]).all(1) | (np.abs(v[live]) > self.robot_v_pref
                                                  * (1 + SPEED_TOLERANCE)).any(1)
            if bad.any():
                k = int(live[np.argmax(bad)])
                velocity_action(v[k], f"robot_0 of world {k}", self.robot_v_pref)
            return np.zeros(K, dtype=np.int64), np.ascontiguousarray(v)
        a = np.asarray(actions)
        if a.shape != (K,) or not (np.issubdtype(a.dtype, np.integer)):
            raise ValueError(f"robot actions must be integers in [0, {N_ACTIONS}) of shape ({K},)"
                             f" (one per world), got {a.dtype} of shape {a.shape}")
        bad = (a[live] < 0) | (a[live] >= N_ACTIONS)
        if bad.any():
            k = int(live[np.argmax(bad)])
            raise ValueError(f"action for robot_0 of world {k} must be an integer in"
                             f" [0, {N_ACTIONS}), got {int(a[k])}")
        return np.where(active, a, 0).astype(np.int64), np.zeros((K, 2))

    def _human_velocities(self, velocities: Any, active: np.ndarray) -> np.ndarray:
        K, n = self.num_worlds, self.n_humans
        if velocities is None and n == 0:
            return np.zeros((K, 0, 2))
        try:
            v = np.asarray(velocities, dtype=np.float64)
        except (ValueError, TypeError):
            raise ValueError(f"human velocities must be an array of shape ({K}, {n}, 2), got"
                             f" {velocities!r}") from None
        if v.shape != (K, n, 2):
            raise ValueError(f"human velocities must have shape ({K}, {n}, 2) (world, human,"
                             f" (vx, vy)), got {v.shape}")
        bad = active[:, None] & (~np.isfinite(v).all(2)
                               | (np.abs(v) > self._box_limit[None, :, None]).any(2))
        if bad.any():
            k, i = (int(x) for x in np.argwhere(bad)[0])
            velocity_action(v[k, i], f"human_{i} of world {k}", self.human_speed_bounds[i])
        return np.ascontiguousarray(v)


class using_threads:
    """``with using_threads(n):`` numba's thread count for the compiled calls inside (restored
    after): what a crowd model's batched ``act`` runs on (:class:`crowdnav_mz.policies.ORCA`
    splits a large batch across them)."""

    def __init__(self, n: int) -> None:
        self.n = n

    def __enter__(self) -> None:
        self.before = numba.get_num_threads()
        if self.n != self.before:
            numba.set_num_threads(self.n)

    def __exit__(self, *exc: Any) -> None:
        if self.n != self.before:
            numba.set_num_threads(self.before)


def _check_threads(threads: Any) -> int:
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
        raise ValueError(f"threads must be an integer >= 1, got {threads!r}")
    if threads > numba.config.NUMBA_NUM_THREADS:
        raise ValueError(f"threads={threads} is more than numba's {numba.config.NUMBA_NUM_THREADS}"
                         " (NUMBA_NUM_THREADS)")
    return int(threads)


def _check_world(w: Any, K: int) -> int:
    if isinstance(w, bool) or not isinstance(w, (int, np.integer)) or not 0 <= w < K:
        raise ValueError(f"world index must be an integer in [0, {K}), got {w!r}")
    return int(w)


def _check_seed(seed: Any) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return int(seed)
