"""The crowd's view of the environment, for its learner: the human agents of
:class:`crowdnav_mz.env.CrowdNavParallelEnv` as a ``ParallelEnv``, and its SuperSuit vectorisation.

:class:`HumanCrowdEnv` is a scenario's :class:`~crowdnav_mz.env.CrowdNavParallelEnv` with its
human agents exposed (``human_0 … human_{n-1}``) and the robot driven from inside, so that a
crowd learner sees what a crowd in the env sees. Each human walks to its goal and *leaves the
episode* when it gets there (goals are not renewed: ``crowd.non_stop`` is overridden to false).
The robot is one of two things:

* **absent** (``robots=None``, the robot-blind crowd): parked far outside the scene
  (:data:`PARKED_ROBOT`), invisible and at rest, so no human meets or sees it — what the paper's
  scenarios show a crowd, which hide the robot from the humans;
* **present** (``robots=[robot, …]``, a robot-aware crowd): every episode one robot agent of the
  mix (anything with ``reset(seed)`` and ``act(obs)``: the ORCA, still and linear robots, a
  trained D3QN robot, a plug-in; see :func:`crowdnav_mz.evaluation.robot_by_name`) is drawn
  uniformly from the episode's seed and drives ``robot_0`` from its own observation, as it would
  in evaluation. The robot is **visible** to the humans (``robot__visible`` is overridden to
  true): it fills a neighbour slot of every human's observation flagged ``N_IS_ROBOT = 1``. Its
  episode ends as in the main env (success or collision), after which it stands where it stopped
  and the humans walk on (``episode_end="time_limit"``). Robots of different kinematics each get
  their own copy of the env (same scenario, same seeds, so the same spawns).

Action Space
------------
Every human: ``Box(−v_max, v_max, (2,), float32)``, a world-frame velocity in m/s, with ``v_max``
the largest preferred speed the scenario can give a human (the same box for all, as SuperSuit
needs). A velocity longer than the human's own ``v_pref`` is scaled down to it. Out-of-box, NaN or
wrongly shaped actions raise ``ValueError`` naming the human; an action for a human that has left
raises too.

Observation Space
-----------------
``Box(−inf, inf, (8 + 7n,), float32)``: the human observation of :mod:`crowdnav_mz.env` (its
columns named in :mod:`crowdnav_mz.spaces`); with the robot present, ``n`` slots hold the other
``n − 1`` humans and the robot.
Humans that have left stand at their goal (velocity 0) and still fill other humans' neighbour
slots.

Rewards
-------
Human ``i`` each step, with the weights of the scenario's ``[reward]`` table (``progress``,
``success``, ``collision``) and of the arguments below::

    progress · (d_goal(t) − d_goal(t+1))  + success    on the step it reaches its goal
    + collision   if it overlaps another human at the step's end, or the robot during the step
    + collision   if it ends the step overlapping an obstacle
    + robot_near_miss · min(0, d_robot − near_miss_m)
    + human_near_miss · min(0, g_human − near_miss_m)

The first three terms are the ParallelEnv's human reward (its collision term counts an overlap
with the robot); ``d_robot`` is the closest surface distance to the robot during the step
(linear relative motion, :attr:`crowdnav_mz.world.World.robot_approach`), ``g_human`` the
end-of-step surface distance to the nearest other human
(:attr:`~crowdnav_mz.world.World.human_gap`), and the obstacle term uses the world's end-of-step
wall gaps (:meth:`~crowdnav_mz.world.World.obstacle_gaps`). ``robot_near_miss`` (default
:data:`ROBOT_NEAR_MISS`, per metre) and ``human_near_miss`` (default 0, per metre) are
non-negative; ``near_miss_m`` defaults to the scenario's ``discomfort_dist_m``, the distance
inside which the robot's own reward charges discomfort. The parked robot never comes near, so its
term is 0 for a robot-blind crowd.

Episode End
-----------
A human is *terminated* on the step it comes within its radius of its goal (its reward that step
includes ``success``) and is removed from ``agents``. The remaining humans are *truncated* at the
scenario's time limit. The episode is over when ``agents`` is empty. The robot's own success or
collision ends nothing for the humans.

Infos
-----
``goal_reached`` (this step), ``collided`` (overlaps another human at the end of this step, or
the robot during it: ``human_collided`` or ``robot_collided``), ``robot_gap_m`` (``d_robot``),
``hit_wall`` (overlaps an obstacle at the end of this step), ``time_s``.

Vectorising with SuperSuit
--------------------------
SuperSuit turns a ParallelEnv into a vector env whose rows are agents
(``pettingzoo_env_to_vec_env_v1``) and concatenates copies (``concat_vec_envs_v1``). Two of its
behaviours are wrong for agents that leave mid-episode, so :func:`make_vec_env` does not use them:

* ``black_death_v3`` declares the episode over only when every agent is terminated *and*
  truncated, so an episode that ends by the time limit (truncation only) or by everyone arriving
  (termination only) is reported one step late, after a step of all-zero observations; and it
  replaces each agent's own done flags by that episode-wide flag, so the step on which a human
  reached its goal is not marked terminal and a learner bootstraps through it.
  :class:`KeepLeftAgents` is the replacement: it reports each agent's own flags on the step it
  leaves, then keeps it as a row with zero observation, zero reward, ``terminated = True`` and
  ``info["active"] = False`` until the episode ends on the step the last agent leaves.
* ``concat_vec_envs_v1`` seeds copy ``k`` of a process with ``seed + k`` and process ``p`` with
  ``seed + p``, so with several processes copy 1 of process 0 and copy 0 of process 1 run the same
  episodes. :func:`reset_vec_env` seeds copy ``j`` (counted over all processes) with
  ``seed + j``, so the episodes are distinct and the same whatever the number of processes.

The batched crowd env
---------------------
For a robot-blind crowd, :func:`make_vec_env` builds :class:`HumanVectorEnv` instead: the same
rows, flags and infos as the SuperSuit pipeline to the bit, from one compiled step of all the
copies (:mod:`crowdnav_mz.batched`) instead of a Python env per copy.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from pettingzoo import ParallelEnv
from pettingzoo.utils import BaseParallelWrapper

from crowdnav_mz.batched import BatchedCrowdEnv
from crowdnav_mz.env import ROBOT, SPEED_TOLERANCE, SPLITS, CrowdNavParallelEnv, velocity_action
from crowdnav_mz.spaces import STOP_ACTION, CrowdSpec

PARKED_ROBOT = (1.0e4, 1.0e4)
"""Where the robot waits, at rest, for a robot-blind crowd (metres, far from every scene)."""
ROBOT_NEAR_MISS = 2.0
"""Default weight (per metre) of a human's robot near-miss term (see Rewards)."""
_HUMANS = slice(1, None)
"""The humans' agents in the world (agent 0 is the robot)."""
_MIX_KEY = 0x524F424F54
"""Spawn key of the generator that draws each episode's robot from the mix."""


def _weight(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or value < 0:
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return float(value)


class HumanCrowdEnv(ParallelEnv):
    __doc__ = __doc__
    metadata = {"name": "crowdnav_mz_humans_v0", "render_modes": ["rgb_array"], "render_fps": 4,
                "is_parallelizable": True}

    def __init__(self, scenario: Any = "complex", *, split: str = "train",
                 render_mode: str | None = None, robots: Sequence[Any] | None = None,
                 robot_near_miss: float = ROBOT_NEAR_MISS, human_near_miss: float = 0.0,
                 near_miss_m: float | None = None, **overrides: Any) -> None:
        self.robot_near_miss = _weight("robot_near_miss", robot_near_miss)
        self.human_near_miss = _weight("human_near_miss", human_near_miss)
        if robots is not None:
            robots = list(robots)
            if not robots:
                raise ValueError("robots: give at least one robot agent (or None for no robot)")
            for k, r in enumerate(robots):
                missing = [m for m in ("reset", "act") if not callable(getattr(r, m, None))]
                if missing:
                    raise ValueError(f"robots[{k}] ({r!r}) is not a robot agent: it has no"
                                     f" {' and no '.join(missing)} method")
        self.robots = robots
        overrides = {**overrides, "crowd__non_stop": False}
        if robots is None:
            overrides.update(robot__visible=False, robot__kinematics="unicycle")
            self._envs = {None: CrowdNavParallelEnv(scenario, split=split, render_mode=render_mode,
                                                    **overrides)}
            self._robot_env = [None]
        else:
            overrides["robot__visible"] = True
            self._envs, self._robot_env = {}, []
            for robot in robots:
                kin = getattr(robot, "kinematics", None) or overrides.get("robot__kinematics")
                if kin not in self._envs:
                    kw = dict(overrides) if kin is None else {**overrides, "robot__kinematics": kin}
                    self._envs[kin] = CrowdNavParallelEnv(scenario, split=split,
                                                          render_mode=render_mode,
                                                          episode_end="time_limit", **kw)
                self._robot_env.append(kin)
                if hasattr(robot, "bind"):
                    robot.bind(self._envs[kin])
        self.env = next(iter(self._envs.values()))
        self.scenario = self.env.scenario
        self.near_miss_m = _weight("near_miss_m", self.scenario.reward.discomfort_dist_m
                                   if near_miss_m is None else near_miss_m)
        self.render_mode = render_mode
        self.n_humans = n = self.env.n_humans
        if n == 0:
            raise ValueError(f"scenario {self.scenario.name!r} has no humans to train")
        self.possible_agents = list(self.env.human_agents)
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self.v_max = float(max(self.env.human_speed_bounds))
        self._action_space = spaces.Box(-self.v_max, self.v_max, (2,), np.float32)
        self._observation_space = self.env.observation_space(self.possible_agents[0])
        self._active = np.zeros(n, dtype=bool)
        self._mix_rng = np.random.default_rng(
            np.random.SeedSequence(spawn_key=(SPLITS[split], _MIX_KEY)))
        self._split = SPLITS[split]
        self.robot: Any = None
        self.robot_index = -1
        self._robot_obs: np.ndarray | None = None
        self._robot_event: str | None = None
        self.step_count = 0

    def observation_space(self, agent: str) -> spaces.Box:
        self._check_agent(agent)
        return self._observation_space

    def action_space(self, agent: str) -> spaces.Box:
        self._check_agent(agent)
        return self._action_space

    def crowd_spec(self) -> CrowdSpec:
        """The facts a crowd model needs (``policy.bind``): the inner env's (the robot visible
        when it is present, invisible when parked)."""
        return self.env.crowd_spec()

    @property
    def robot_present(self) -> bool:
        """Whether a robot drives ``robot_0`` in the scene (a robot mix was given)."""
        return self.robots is not None

    @property
    def robot_event(self) -> str | None:
        """The robot's episode so far (``"running"``, ``"success"``, ``"collision"``,
        ``"timeout"``); ``None`` without a robot."""
        return self._robot_event

    @property
    def human_v_pref(self) -> np.ndarray:
        """This episode's preferred speed of each human (m/s)."""
        return self.env.human_v_pref

    @property
    def human_obs_array(self) -> np.ndarray:
        """The current observations of all humans, left ones included, stacked ``(n, 8 + 7n)``."""
        return self.env.human_obs_array

    def index_of(self, agent: str) -> int:
        """The row of ``agent`` in :attr:`human_obs_array` (``human_k`` → ``k``)."""
        self._check_agent(agent)
        return self._index[agent]

    def _check_agent(self, agent: str) -> None:
        if agent not in self._index:
            raise KeyError(f"unknown agent {agent!r}; agents are human_0 … human_{self.n_humans - 1}")

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode (``seed`` as :meth:`CrowdNavParallelEnv.reset`): the robot parked, or
        one robot of the mix drawn from the seed (without a seed: the next draw of the stream
        the last seed started) and reset with a seed of that stream."""
        if self.robots is None:
            obs, _ = self.env.reset(seed=seed, options=options)
            obs = self.env.set_state(robot_position=PARKED_ROBOT, robot_velocity=(0.0, 0.0))
        else:
            if seed is not None:
                if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
                    raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
                self._mix_rng = np.random.default_rng(
                    np.random.SeedSequence(int(seed), spawn_key=(self._split, _MIX_KEY)))
            self.robot_index = int(self._mix_rng.integers(len(self.robots)))
            self.robot = self.robots[self.robot_index]
            self.env = self._envs[self._robot_env[self.robot_index]]
            obs, _ = self.env.reset(seed=seed, options=options)
            self.robot.reset(int(self._mix_rng.integers(2**31)))
            self._robot_obs = obs[ROBOT]
            self._robot_event = "running"
        self.agents = list(self.possible_agents)
        self._active[:] = True
        self.step_count = 0
        return {a: obs[a] for a in self.agents}, {a: {} for a in self.agents}

    def step(self, actions: dict[str, Any]):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        unknown = [a for a in actions if a not in self._index]
        if unknown:
            raise KeyError(f"unknown agent(s) in actions: {', '.join(map(repr, unknown))}")
        left = [a for a in actions if not self._active[self._index[a]]]
        if left:
            raise ValueError(f"action(s) for human(s) that have left the episode: {', '.join(left)}")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise KeyError(f"missing action(s) for: {', '.join(missing)}")
        env = self.env
        v_pref = env.human_v_pref
        inner: dict[str, Any] = {}
        if self.robots is None:
            inner[ROBOT] = STOP_ACTION
        elif env.agents[0] == ROBOT:
            inner[ROBOT] = self.robot.act(self._robot_obs)
        for a, i in self._index.items():
            if self._active[i]:
                inner[a] = _limited_velocity(actions[a], a, self.v_max, float(v_pref[i]))
            else:
                inner[a] = np.zeros(2)
        obs, rewards, _, truncs, infos = env.step(inner)
        if ROBOT in obs:
            self._robot_obs = obs[ROBOT]
            self._robot_event = infos[ROBOT]["event"]
        self.step_count += 1
        world = env.world
        wall_gap = world.obstacle_gaps(_HUMANS)
        d_robot, h_gap = world.robot_approach, world.human_gap
        extra = np.where(wall_gap < 0.0, self.scenario.reward.collision, 0.0)
        if self.robot_near_miss:
            extra += self.robot_near_miss * np.minimum(d_robot - self.near_miss_m, 0.0)
        if self.human_near_miss:
            extra += self.human_near_miss * np.minimum(h_gap - self.near_miss_m, 0.0)
        time_up = truncs[self.possible_agents[0]]  # the humans' episode ends only at the time limit
        t = self.step_count * env.dt
        out_obs, out_rew, out_term, out_trunc, out_info = {}, {}, {}, {}, {}
        for a in self.agents:
            i = self._index[a]
            arrived = bool(infos[a]["goal_reached"])
            out_obs[a] = obs[a]
            out_rew[a] = rewards[a] + float(extra[i])
            out_term[a] = arrived
            out_trunc[a] = time_up and not arrived
            out_info[a] = {"goal_reached": arrived, "collided": bool(infos[a]["collided"]),
                           "human_collided": bool(h_gap[i] < 0.0),
                           "robot_collided": bool(d_robot[i] < 0.0),
                           "robot_gap_m": float(d_robot[i]), "hit_wall": bool(wall_gap[i] < 0.0),
                           "time_s": t}
            if arrived or time_up:
                self._active[i] = False
        self.agents = [a for a in self.agents if self._active[self._index[a]]]
        if time_up:
            self.agents = []
        return out_obs, out_rew, out_term, out_trunc, out_info

    def render(self):
        return self.env.render()

    def close(self):
        for env in self._envs.values():
            env.close()


def _limited_velocity(action: Any, agent: str, v_max: float, v_pref: float) -> np.ndarray:
    v = velocity_action(action, agent, v_max, bound="")
    speed = math.hypot(v[0], v[1])
    if speed > v_pref:
        v = v * (v_pref / speed)
    return v


class KeepLeftAgents(BaseParallelWrapper):
    """Keeps every agent of a ParallelEnv present until its episode ends (SuperSuit needs a fixed
    set of rows), with the per-agent flags a learner needs.

    On the step an agent leaves, its own observation, reward and flags pass through. On later
    steps of the episode it is a row with a zero observation, reward 0, ``terminated = True``,
    ``truncated = False`` and ``info = {"active": False}``; its action is ignored. Rows of agents
    still in the episode carry ``info["active"] = True``. The episode is over on the step the last
    agent leaves, so ``all(terminated | truncated)`` is true exactly then, and not before.
    """

    def __init__(self, env: ParallelEnv) -> None:
        super().__init__(env)
        for a in env.possible_agents:
            if not isinstance(env.observation_space(a), spaces.Box):
                raise TypeError(f"KeepLeftAgents needs Box observation spaces; {a} has"
                                f" {env.observation_space(a)}")
        self._zeros = {a: np.zeros(env.observation_space(a).shape, env.observation_space(a).dtype)
                       for a in env.possible_agents}

    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, infos = self.env.reset(seed=seed, options=options)
        self.agents = list(self.env.possible_agents)
        # No "active" key here: SuperSuit merges the reset infos of the next episode into the last
        # step's infos, where it would overwrite that step's flags.
        return ({a: obs.get(a, self._zeros[a]) for a in self.agents},
                {a: dict(infos.get(a, {})) for a in self.agents})

    def step(self, actions: dict[str, Any]):
        live = list(self.env.agents)
        obs, rew, term, trunc, infos = self.env.step({a: actions[a] for a in live})
        out = ({}, {}, {}, {}, {})
        for a in self.agents:
            if a in obs:
                vals = (obs[a], rew[a], bool(term[a]), bool(trunc[a]), {**infos[a], "active": True})
            else:
                vals = (self._zeros[a], 0.0, True, False, {"active": False})
            for d, v in zip(out, vals):
                d[a] = v
        if not self.env.agents:
            self.agents = []
        return out


def make_vec_env(scenario: Any = "complex", num_envs: int = 8, num_cpus: int = 0,
                 split: str = "train", batched: bool | None = None, **kwargs: Any):
    """``num_envs`` copies of :class:`HumanCrowdEnv` as one gymnasium vector env whose rows are
    humans (``num_envs · n_humans`` of them; copy ``j`` holds rows ``j·n … j·n + n − 1``).
    ``kwargs`` go to :class:`HumanCrowdEnv` (``robots``, the near-miss weights, scenario
    overrides). Seed it with :func:`reset_vec_env`; a finished copy starts its next episode on
    its own, continuing its seed's stream.

    A robot-blind crowd (no ``robots``) gets the batched :class:`HumanVectorEnv` (``batched``
    default), with ``num_cpus > 1`` numba threads (at most numba's ``NUMBA_NUM_THREADS``). With
    ``robots``, or ``batched=False``, it is built with SuperSuit's ``pettingzoo_env_to_vec_env_v1``
    and ``concat_vec_envs_v1`` over :class:`KeepLeftAgents`, each copy with its own copy of the
    robots, ``num_cpus > 1`` running the copies in that many processes. Both give the same rows
    to the bit (tested)."""
    import numba

    for name, value, low in (("num_envs", num_envs, 1), ("num_cpus", num_cpus, 0)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    robots = kwargs.get("robots")
    if batched is None:
        batched = robots is None
    if batched:
        if robots is not None:
            raise ValueError("the batched crowd env is robot-blind: give robots=None, or"
                             " batched=False for a robot mix")
        kwargs = {k: v for k, v in kwargs.items() if k != "robots"}
        threads = max(1, min(num_cpus, numba.config.NUMBA_NUM_THREADS))
        return HumanVectorEnv(scenario, num_envs, split=split, threads=threads, **kwargs)
    import supersuit as ss

    env = KeepLeftAgents(HumanCrowdEnv(scenario, split=split, **kwargs))
    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    out = ss.concat_vec_envs_v1(vec, num_envs, num_cpus=num_cpus, base_class="gymnasium")
    out.rows_per_copy = len(env.possible_agents)
    return out


class HumanVectorEnv(gym.vector.VectorEnv):
    """``HumanVectorEnv("complex", num_envs=8)``: ``K`` robot-blind :class:`HumanCrowdEnv` copies
    as one vector env whose rows are humans, stepped together by the batched world
    (:class:`crowdnav_mz.batched.BatchedCrowdEnv`).

    It is what :func:`make_vec_env` builds with SuperSuit for a robot-blind crowd, row for row
    and to the bit (tested): copy ``j`` holds rows ``j·n … j·n + n − 1``; observations
    ``(K·n, 8 + 7n)`` float32, rewards float32, terminations and truncations uint8, and infos a
    list of one dict per row, :class:`KeepLeftAgents`' rows (a human that has left is a row with
    a zero observation, reward 0, ``terminated`` and ``info["active"] = False``) with SuperSuit's
    ``terminal_observation`` on the step a copy's episode ends, when the copy starts its next
    episode (its generator's stream goes on). ``reset(seed=s)`` seeds copy ``j`` with ``s + j``.
    A bad action raises ``ValueError`` naming the copy, the human and the row.

    ``split``, ``threads`` (numba threads for the world), the near-miss weights of
    :class:`HumanCrowdEnv` (``robot_near_miss``, ``human_near_miss``, ``near_miss_m``) and
    scenario overrides.
    """

    seeds_copies_in_order = True
    """``reset(seed=s)`` seeds copy ``j`` with ``s + j`` (what :func:`reset_vec_env` needs)."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, scenario: Any = "complex", num_envs: int = 8, *, split: str = "train",
                 threads: int = 1, robot_near_miss: float = ROBOT_NEAR_MISS,
                 human_near_miss: float = 0.0, near_miss_m: float | None = None,
                 **overrides: Any) -> None:
        single = HumanCrowdEnv(scenario, split=split, robot_near_miss=robot_near_miss,
                               human_near_miss=human_near_miss, near_miss_m=near_miss_m,
                               **overrides)
        self.robot_near_miss, self.human_near_miss = single.robot_near_miss, single.human_near_miss
        self.near_miss_m = single.near_miss_m
        self.scenario = single.scenario
        self.world = BatchedCrowdEnv(single.scenario, num_envs, split=split, threads=threads,
                                     autoreset=False, copy=False)
        w = self.world
        self.copies = w.num_worlds
        self.n_humans = n = w.n_humans
        self.rows_per_copy = n
        self.num_envs = self.copies * n
        self.v_max = single.v_max
        self.single_observation_space = self.observation_space = single.observation_space(
            single.possible_agents[0])
        self.single_action_space = self.action_space = single.action_space(single.possible_agents[0])
        self._collision = float(self.scenario.reward.collision)
        self._left = np.zeros((self.copies, n), dtype=bool)
        self._stop = np.zeros(self.copies, dtype=np.int64)
        self._zero_obs = np.zeros(self.observation_space.shape, self.observation_space.dtype)
        self._agents = list(single.possible_agents)
        single.close()

    def crowd_spec(self):
        """The facts a crowd model needs (the robot invisible, parked)."""
        return self.world.crowd_spec()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start every copy (copy ``j`` with ``seed + j``; ``None``: each stream goes on)."""
        if options:
            raise ValueError(f"reset() takes no options, got {sorted(options)}")
        self._start(list(range(self.copies)), seed)
        return self.world.human_obs.reshape(self.num_envs, -1).copy(), [{} for _ in range(self.num_envs)]

    def _start(self, copies: list[int], seed: int | None = None) -> None:
        w = self.world
        seeds = None if seed is None else [int(seed) + k for k in copies]
        w.reset_worlds(copies, seeds if seeds is not None else [None] * len(copies))
        w.place_robot(copies, PARKED_ROBOT)
        self._left[copies] = False

    def step(self, actions: Any):
        """SuperSuit's step: ``(obs, rewards, terminated, truncated, infos)``, infos a list of
        one dict per row (:meth:`step_arrays` with the infos spelled out)."""
        obs, rew, term, trunc, a = self.step_arrays(actions)
        infos = []
        for r in range(self.num_envs):
            if a["active"][r]:
                infos.append({"goal_reached": bool(a["goal_reached"][r]),
                              "collided": bool(a["collided"][r]),
                              "human_collided": bool(a["human_collided"][r]),
                              "robot_collided": bool(a["robot_collided"][r]),
                              "robot_gap_m": float(a["robot_gap_m"][r]),
                              "hit_wall": bool(a["hit_wall"][r]),
                              "time_s": float(a["time_s"][r]), "active": True})
            else:
                infos.append({"active": False})
        for r in np.flatnonzero(a["ended"]).tolist():
            infos[r]["terminal_observation"] = a["terminal_observation"][r].copy()
        return obs, rew, term, trunc, infos

    def step_arrays(self, actions: Any):
        """:meth:`step` with the infos as arrays, one entry per row: ``active``,
        ``goal_reached``, ``collided``, ``human_collided``, ``robot_collided``, ``robot_gap_m``,
        ``hit_wall``, ``time_s`` (meaningful where ``active``), ``ended`` (the row's copy ended
        its episode in this step and started the next) and ``terminal_observation`` (each row's
        observation of this step, zeros for rows that had left; read it where ``ended``). The
        crowd learner's rollouts read these (:func:`crowdnav_mz.agents.ppo.collect`)."""
        w = self.world
        n = self.n_humans
        v = self._velocities(actions)
        res = w.step(self._stop, v)
        extra = np.where(res.wall_gap < 0.0, self._collision, 0.0)
        if self.robot_near_miss:
            extra += self.robot_near_miss * np.minimum(res.robot_gap - self.near_miss_m, 0.0)
        if self.human_near_miss:
            extra += self.human_near_miss * np.minimum(res.human_gap - self.near_miss_m, 0.0)
        live = ~self._left
        arrived = res.goal_reached & live
        time_up = np.repeat(res.truncated[:, None], n, axis=1)
        obs = np.where(live[..., None], res.human_obs, 0.0).astype(np.float32)
        rew = np.where(live, res.human_reward + extra, 0.0).astype(np.float32)
        term = np.where(live, arrived, True)
        trunc = live & time_up & ~arrived
        self._left |= arrived | time_up
        ended = self._left.all(1)
        info = {"active": live.reshape(-1), "goal_reached": arrived.reshape(-1),
                "collided": (res.collided & live).reshape(-1),
                "human_collided": (res.human_gap < 0.0).reshape(-1),
                "robot_collided": (res.robot_gap < 0.0).reshape(-1),
                "robot_gap_m": res.robot_gap.reshape(-1),
                "hit_wall": (res.wall_gap < 0.0).reshape(-1),
                "time_s": np.repeat(w.step_count * w.dt, n),
                "ended": np.repeat(ended, n),
                "terminal_observation": obs.reshape(self.num_envs, -1).copy()}
        if ended.any():
            idx = np.flatnonzero(ended)
            self._start(idx.tolist())
            obs[idx] = w.human_obs[idx]
        return (obs.reshape(self.num_envs, -1), rew.reshape(-1), term.reshape(-1).astype(np.uint8),
                trunc.reshape(-1).astype(np.uint8), info)

    def _velocities(self, actions: Any) -> np.ndarray:
        K, n = self.copies, self.n_humans
        try:
            a = np.asarray(actions, dtype=np.float64)
        except (ValueError, TypeError):
            raise ValueError(f"actions must be an array of shape ({self.num_envs}, 2), got"
                             f" {actions!r}") from None
        if a.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2) (one velocity per"
                             f" human row), got {a.shape}")
        a = a.reshape(K, n, 2)
        live = ~self._left
        bad = live & (~np.isfinite(a).all(2) | (np.abs(a) > self.v_max * (1 + SPEED_TOLERANCE)).any(2))
        if bad.any():
            k, i = (int(x) for x in np.argwhere(bad)[0])
            velocity_action(a[k, i], f"human_{i} of copy {k} (row {k * n + i})", self.v_max, bound="")
        speed = np.hypot(a[..., 0], a[..., 1])
        v_pref = self.world.human_v_pref
        over = live & (speed > v_pref)
        scale = np.where(over, v_pref / np.where(over, speed, 1.0), 1.0)
        v = np.where(live[..., None], a * scale[..., None], 0.0)
        return v


def reset_vec_env(vec, seed: int):
    """Reset every copy of a :func:`make_vec_env` vector env, copy ``j`` with seed ``seed + j``
    whatever the number of processes (SuperSuit's own ``reset(seed)`` gives overlapping seeds to
    copies in different processes). Returns ``(observations, infos)`` like ``vec.reset``."""
    from supersuit.vector.concat_vec_env import ConcatVecEnv
    from supersuit.vector.multiproc_vec import ProcConcatVec, numpy_deepcopy

    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    seed = int(seed)
    if getattr(vec, "seeds_copies_in_order", False) or isinstance(vec, ConcatVecEnv):
        return vec.reset(seed=seed)       # copy j gets seed + j
    if isinstance(vec, ProcConcatVec):
        rows_per_copy = getattr(vec, "rows_per_copy", None)
        if rows_per_copy is None:
            raise TypeError("reset_vec_env: this multi-process vector env was not made by"
                            " make_vec_env")
        for p, pipe in enumerate(vec.pipes):
            # Process p holds copies from idx_starts[p] / rows_per_copy on, and seeds its k-th
            # copy with the seed it is sent plus k.
            pipe.send(("reset", (seed + vec.idx_starts[p] // rows_per_copy, None)))
        infos = vec._receive_info()
        return numpy_deepcopy(vec.observations_buffers), infos
    raise TypeError(f"reset_vec_env needs a vector env from make_vec_env, got {type(vec).__name__}")


def evaluate_crowd(crowd: Any, scenario: Any = "complex", episodes: int = 100, first_seed: int = 0,
                   split: str = "test", robots: Sequence[Any] | None = None,
                   keep_times: bool = False, **overrides: Any) -> dict[str, Any]:
    """Run a crowd model on ``episodes`` episodes of :class:`HumanCrowdEnv` (seeds
    ``first_seed …``; ``robots``: the robot mix, ``None`` for no robot) and measure it per human:

    * ``goal_rate`` — humans that reached their goal before the time limit;
    * ``collision_rate`` — humans that overlapped another human at the end of a step, or the
      robot during one, at least once (before leaving);
    * ``human_collision_rate`` — humans that overlapped another human at the end of a step;
    * ``robot_collision_rate`` — humans that overlapped the robot during a step;
    * ``wall_hit_rate`` — humans that ended at least one step overlapping an obstacle;
    * ``success_rate`` — reached the goal without any such overlap or wall contact;
    * ``time_to_goal_s`` — mean time to the goal of those that reached it, and
      ``time_to_goal_quantiles_s`` its 10th, 25th, 50th, 75th and 90th percentiles (each time
      itself in ``times_to_goal_s`` with ``keep_times``);
    * ``overlap_steps_per_human`` — mean number of steps overlapping someone (human or robot);
    * ``robot_near_miss_rate`` — humans that came within ``near_miss_m`` of the robot.

    ``crowd`` is anything :func:`crowdnav_mz.policies.make` accepts; it is bound to the env and
    reset with each episode's seed, and acts for the humans still in the episode.
    """
    from crowdnav_mz import policies

    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be an integer >= 1, got {episodes!r}")
    env = HumanCrowdEnv(scenario, split=split, robots=robots, **overrides)
    policy = policies.make(crowd)
    if hasattr(policy, "bind"):
        policy.bind(env.crowd_spec())
    n = env.n_humans
    reached = collided = h_collided = r_collided = near = walled = succeeded = overlaps = 0
    humans = 0
    times: list[float] = []
    for k in range(episodes):
        env.reset(seed=first_seed + k)
        policy.reset(first_seed + k)
        hit = np.zeros(n, dtype=bool)
        hit_h = np.zeros(n, dtype=bool)
        hit_r = np.zeros(n, dtype=bool)
        close = np.zeros(n, dtype=bool)
        wall = np.zeros(n, dtype=bool)
        while env.agents:
            idx = [env.index_of(a) for a in env.agents]
            v = np.asarray(policy.act(env.human_obs_array[idx]), dtype=np.float64)
            _, _, term, _, infos = env.step(dict(zip(env.agents, v)))
            for a, info in infos.items():
                i = env.index_of(a)
                if info["collided"]:
                    hit[i] = True
                    overlaps += 1
                hit_h[i] |= info["human_collided"]
                hit_r[i] |= info["robot_collided"]
                close[i] |= info["robot_gap_m"] < env.near_miss_m
                wall[i] |= info["hit_wall"]
                if term[a]:
                    reached += 1
                    succeeded += not (hit[i] or wall[i])
                    times.append(info["time_s"])
        collided += int(hit.sum())
        h_collided += int(hit_h.sum())
        r_collided += int(hit_r.sum())
        near += int(close.sum())
        walled += int(wall.sum())
        humans += n
    env.close()
    out = {"crowd": getattr(policy, "name", type(policy).__name__), "scenario": env.scenario.name,
           "episodes": episodes, "humans": humans, "goal_rate": reached / humans,
           "collision_rate": collided / humans, "human_collision_rate": h_collided / humans,
           "robot_collision_rate": r_collided / humans, "robot_near_miss_rate": near / humans,
           "wall_hit_rate": walled / humans, "success_rate": succeeded / humans,
           "time_to_goal_s": float(np.mean(times)) if times else math.nan,
           "time_to_goal_quantiles_s": (np.percentile(times, TIME_QUANTILES).tolist() if times
                                        else [math.nan] * len(TIME_QUANTILES)),
           "overlap_steps_per_human": overlaps / humans, "first_seed": first_seed, "split": split}
    if robots is not None:
        out["robots"] = [getattr(r, "name", type(r).__name__) for r in robots]
    if keep_times:
        out["times_to_goal_s"] = times
    return out


TIME_QUANTILES = (10, 25, 50, 75, 90)
"""The percentiles of the time to goal that :func:`evaluate_crowd` reports."""
