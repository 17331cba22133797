"""The D3QN learner of SG-D3QN and Hyp²Nav (SPEC section 5) and the robot that acts with it.

:class:`D3QNLearner` holds the Q network and its target copy, the state predictor, the curiosity
module and their optimisers, and does one training step on a batch of real transitions:

* **Double DQN, 1-step, MSE.** ``y = r + r_int + γ̄ (1 − done) Q_target(s', argmax_a Q(s', a))``
  with ``γ̄ = γ^(dt·v_pref)`` (γ = 0.9 per second). ``done`` is true for collisions and
  successes; a time-out truncates by default, so its last transition bootstraps (the trainer's
  ``--timeouts terminal`` stores it as terminal — nothing bootstraps past it, and no time-out
  penalty is added — as the reference's trainer does).
* **Simulated transitions (SG-D3QN).** Each sampled state is also rolled one step with its
  top-5 actions under Q, with the humans' true next states and the analytic reward of
  :mod:`crowdnav_mz.agents.planning`; their TD error is added as a second loss term of equal
  weight (the reference takes a second optimiser step on it instead).
* **Intrinsic rewards computed fresh** for every sampled (and simulated) transition by the
  current curiosity module, never stored in the replay buffer. HyperCuriosity and ICM are trained
  on the real transitions of each batch with their own Adam (lr 1e-4); RE3 is not trained.
* **Intrinsic rewards centred** (``centre_intrinsic``, default on; not in the reference): the
  batch's mean intrinsic reward is subtracted before it enters the targets. A positive reward on
  every step is a bonus for *staying in the episode*: a success ends the stream, which is worth
  about ``r̄_int / (1 − γ̄)``, and once ``r̄_int`` exceeds ``(1 − γ̄)·0.25 ≈ 0.0066`` per step
  (the success reward's worth) hovering near the goal until the time-out pays more than reaching
  it. A full default complex run did exactly that after episode 5,500 (validation success 98 % →
  9 %, the robot parked 1–1.4 m from its goal; ``docs/design.md``). Centred, the bonus only
  ranks transitions by novelty; it no longer pays for not finishing. The logged
  ``intrinsic_reward`` is the raw mean.
* **Intrinsic rewards capped** (``intrinsic_cap``, default off; not in the reference): with a cap
  c, every intrinsic reward is multiplied by ``min(1, c / m)``, m an exponential moving average
  (over the last ~100 training steps) of the raw batch mean, so the bonus's mean never exceeds c
  and its spread shrinks with it. The curiosity modules' raw scale grows with their size:
  HyperCuriosity pays about 0.005 per step at E = 2 and 0.015–0.05 at E = 128, as large as the
  goal-progress reward of a step (0.2·0.25 m); ``docs/design.md`` has the runs.
* **Intrinsic rewards faded** (``intrinsic_fade``, default ``(3000, 6000)``; not in the
  reference, ``None`` is its constant weight): with ``(start, end)`` the intrinsic rewards enter
  the targets times a weight that is 1 up to episode ``start`` and falls linearly to 0 at ``end``
  (the curiosity module keeps training, and its raw bonus is still logged); the trainer sets the
  weight before each episode's gradient steps. Why: late in a full run HyperCuriosity's bonus is
  largest within 1.5 m of the goal (4–6 times its value beyond 4 m; ``docs/design.md`` has the
  figures), so once the policy has learnt the task the bonus pays the robot for staying near its
  goal rather than ending the episode there. Without the fade the full complex recipe fell from
  99 % validation success (episode 6,000) to 56 % (10,000); with it, it held 95–100 %.
* **A step penalty** (``step_penalty`` p ≥ 0, default 0; not in the reference): every TD target,
  real and simulated, is ``r − p + …``. The environment's reward and the evaluation are
  unchanged; only what the learner is taught differs. Under the reference's reward a robot that
  waits loses only discounting (γ̄ ≈ 0.974 a step); with p each waiting step also costs p. It
  shifts every action's ``r̂`` alike, so the planner's ranking changes only through Q. Keep
  ``p < (1 − γ̄)·0.25 ≈ 0.0065``: above it, waiting for ever (−p / (1 − γ̄)) is worth less than
  a collision (−0.25).
* **An ε floor after the fade** (``epsilon_floor``, default 0): with curiosity, training acts
  ε-greedily with ε = ``epsilon_floor · (1 − intrinsic weight)``, so exploration goes on once
  the bonus has faded (with the reference's ε = 0 a robot that waits never tries passing again).
* The **state predictor** is trained on the humans' next states (MSE) with its own Adam.
* **Two threads** (``parallel``, the trainer's ``--threads 2``): the curiosity module's and the
  predictor's parts of a step (their forward and backward passes and the curiosity features of
  the simulated next states) run on a worker thread while Q's part is computed; they share no
  parameters, so the result is the sequential one, bit for bit with one torch thread each.

:class:`D3QNRobot` acts with depth-1, width-10 planning: the 10 actions of highest Q are
re-scored as ``(r̂ + γ̄ (1 − donê) max_a' Q(ŝ', a') + Q(s, a)) / 2``, ``ŝ'`` and ``r̂`` from the
state predictor and the reward estimator. The learner's exploration is ε-greedy without
curiosity (ε from 0.5 to 0.1 over 4,000 episodes); with curiosity ε = 0 unless
``epsilon_floor`` is set.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from crowdnav_mz.agents.device import cpu_copy, resolve_device
from crowdnav_mz.agents.networks import (N_ACTIONS, ROBOT_DIM, ModelConfig, QNetwork, StatePredictor,
                                         count_parameters, make_curiosity)
from crowdnav_mz.agents.planning import Lookahead
from crowdnav_mz.scenario import RewardSpec
from crowdnav_mz.spaces import DEFAULT_TIME_STEP_S, robot_obs_dim


@dataclass(frozen=True)
class TrainConfig:
    """Training values (SPEC section 5 defaults)."""

    gamma_per_s: float = 0.9
    batch_size: int = 100
    batches_per_episode: int = 50
    buffer_size: int = 100_000
    lr: float = 1e-3
    predictor_lr: float = 1e-3
    curiosity_lr: float = 1e-4
    target_update_episodes: int = 500
    epsilon_start: float = 0.5
    epsilon_end: float = 0.1
    epsilon_decay_episodes: int = 4000
    planning_width: int = 10
    simulated_width: int = 5
    centre_intrinsic: bool = True
    intrinsic_cap: float | None = None
    intrinsic_fade: tuple[int, int] | None = (3000, 6000)
    step_penalty: float = 0.0
    epsilon_floor: float = 0.0

    def __post_init__(self) -> None:
        for name in ("batch_size", "batches_per_episode", "buffer_size", "target_update_episodes",
                     "planning_width", "simulated_width"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < (0 if name == "simulated_width" else 1):
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        if self.planning_width > N_ACTIONS or self.simulated_width > N_ACTIONS:
            raise ValueError(f"planning_width and simulated_width must be at most {N_ACTIONS}")
        if not 0 < self.gamma_per_s <= 1:
            raise ValueError(f"gamma_per_s must be in (0, 1], got {self.gamma_per_s}")
        if self.intrinsic_cap is not None and not (isinstance(self.intrinsic_cap, (int, float))
                                                   and math.isfinite(self.intrinsic_cap)
                                                   and self.intrinsic_cap > 0):
            raise ValueError(f"intrinsic_cap must be a positive number or None, got {self.intrinsic_cap!r}")
        if self.intrinsic_fade is not None:
            fade = self.intrinsic_fade
            ok = (isinstance(fade, (tuple, list)) and len(fade) == 2
                  and all(isinstance(v, int) and not isinstance(v, bool) for v in fade)
                  and 0 <= fade[0] <= fade[1])
            if not ok:
                raise ValueError("intrinsic_fade must be None or two episode counts (start, end) with"
                                 f" 0 <= start <= end, got {fade!r}")
            object.__setattr__(self, "intrinsic_fade", (int(fade[0]), int(fade[1])))
        for name, hi in (("step_penalty", math.inf), ("epsilon_floor", 1.0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and 0 <= v <= hi):
                span = "in [0, 1]" if hi == 1.0 else "a finite number >= 0"
                raise ValueError(f"{name} must be {span}, got {v!r}")
        for name in ("lr", "predictor_lr", "curiosity_lr"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")

    def intrinsic_weight(self, episodes_played: int) -> float:
        """The weight of the intrinsic rewards in the gradient steps that follow the
        ``episodes_played``-th episode: 1 without ``intrinsic_fade``; with ``(start, end)``, 1 up to
        ``start``, falling linearly to 0 at ``end`` and 0 after it."""
        if self.intrinsic_fade is None:
            return 1.0
        start, end = self.intrinsic_fade
        if episodes_played <= start:
            return 1.0 if episodes_played < end else 0.0
        if episodes_played >= end:
            return 0.0
        return (end - episodes_played) / (end - start)

    def epsilon(self, episode: int, curiosity: str) -> float:
        """The ε-greedy rate of training episode ``episode`` (0-based). Without curiosity, from
        ``epsilon_start`` to ``epsilon_end`` over ``epsilon_decay_episodes``. With curiosity,
        ``epsilon_floor`` times the part of the intrinsic bonus faded so far (``1 −
        intrinsic_weight``): 0 while the bonus explores, ``epsilon_floor`` once it has faded
        (0 by default, the reference's ε = 0)."""
        if curiosity != "none":
            return self.epsilon_floor * (1.0 - self.intrinsic_weight(episode))
        frac = min(1.0, episode / max(1, self.epsilon_decay_episodes))
        return self.epsilon_start + frac * (self.epsilon_end - self.epsilon_start)


class ReplayBuffer:
    """Uniform replay of ``(obs, action, reward, done, next_obs)``, a ring of fixed capacity."""

    def __init__(self, capacity: int, obs_dim: int) -> None:
        self.capacity, self.obs_dim = int(capacity), int(obs_dim)
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.action = np.zeros(capacity, np.int64)
        self.reward = np.zeros(capacity, np.float32)
        self.done = np.zeros(capacity, np.float32)
        self.size = 0
        self.cursor = 0

    def add(self, obs, action: int, reward: float, done: bool, next_obs) -> None:
        i = self.cursor
        self.obs[i] = obs
        self.next_obs[i] = next_obs
        self.action[i] = action
        self.reward[i] = reward
        self.done[i] = float(done)
        self.cursor = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, rng: np.random.Generator, batch_size: int) -> dict[str, Tensor]:
        idx = rng.integers(0, self.size, size=batch_size)
        return {"obs": torch.from_numpy(self.obs[idx]), "action": torch.from_numpy(self.action[idx]),
                "reward": torch.from_numpy(self.reward[idx]), "done": torch.from_numpy(self.done[idx]),
                "next_obs": torch.from_numpy(self.next_obs[idx])}

    def state_dict(self) -> dict[str, Any]:
        n = self.size
        return {"capacity": self.capacity, "obs_dim": self.obs_dim, "size": n, "cursor": self.cursor,
                "obs": self.obs[:n].copy(), "next_obs": self.next_obs[:n].copy(),
                "action": self.action[:n].copy(), "reward": self.reward[:n].copy(),
                "done": self.done[:n].copy()}

    @classmethod
    def from_state_dict(cls, d: dict[str, Any]) -> "ReplayBuffer":
        buf = cls(d["capacity"], d["obs_dim"])
        n = d["size"]
        for k in ("obs", "next_obs", "action", "reward", "done"):
            getattr(buf, k)[:n] = d[k]
        buf.size, buf.cursor = n, d["cursor"]
        return buf


PLAN_ROW_MULTIPLE = 32
"""Rows of every tensor in :meth:`D3QNLearner.plan_blocks` come in multiples of this. Measured
on this machine with torch's AVX-512, AVX2 and default kernels and MKL held to AVX2: with 32 (or
64, 96) every decision's values are the same bits in any batch; with 16 or 48 some rows of the
hyperbolic head still move by an ulp (a reduction over short rows works in chunks of 32 rows)."""


def _pad_rows(x: Tensor) -> Tensor:
    """``x`` with its last row repeated up to a multiple of :data:`PLAN_ROW_MULTIPLE` rows."""
    extra = -x.shape[0] % PLAN_ROW_MULTIPLE
    if not extra:
        return x
    return torch.cat([x, x[-1:].expand(extra, *x.shape[1:])])


def _compiled(fn, owner: Any, slot: str, options: dict | None = None):
    """``torch.compile(fn)`` (with inductor ``options``) that, if compiling fails on its first
    call (a dynamo/inductor error, a C++ compiler error or a missing compiler), warns, puts the
    eager function back in ``owner.slot`` and returns its result. Errors of the function itself
    propagate unchanged."""
    compiled = torch.compile(fn, dynamic=False, options=options)
    eager = getattr(owner, slot)

    def first_call(*args):
        from torch._dynamo.exc import TorchDynamoException
        from torch._inductor.exc import CppCompileError

        try:
            out = compiled(*args)
        except (TorchDynamoException, CppCompileError, OSError) as exc:
            warnings.warn(f"torch.compile failed ({type(exc).__name__}: {str(exc).splitlines()[0]});"
                          " continuing without compilation", RuntimeWarning, stacklevel=3)
            setattr(owner, slot, eager)
            return eager(*args)
        setattr(owner, slot, compiled)
        return out

    return first_call


def _q_select(q: Tensor, action: Tensor) -> Tensor:
    return q.gather(-1, action.unsqueeze(-1)).squeeze(-1)


class D3QNLearner:
    """Networks, optimisers and the training step. ``time_step_s`` and ``v_pref`` fix γ̄; the
    reward weights are the scenario's (they define the simulated transitions' rewards)."""

    def __init__(self, model: ModelConfig = ModelConfig(), train: TrainConfig = TrainConfig(), *,
                 time_step_s: float = DEFAULT_TIME_STEP_S, v_pref: float = 1.0,
                 reward_weights: RewardSpec = RewardSpec(), device: Any = "cpu") -> None:
        self.model_config, self.train_config = model, train
        self.device = resolve_device(device)
        """Where the networks, the optimisers' state and every tensor of a step live
        (:func:`crowdnav_mz.agents.device.resolve_device`); batches and observations are moved
        there, saved states come back to the CPU."""
        self.time_step_s, self.v_pref = float(time_step_s), float(v_pref)
        self.gamma_bar = train.gamma_per_s ** (self.time_step_s * self.v_pref)
        self.lookahead = Lookahead(self.time_step_s, reward_weights, model.wall_nodes)
        self.reward_weights = reward_weights
        self.q = QNetwork(model)
        self.q_target = copy.deepcopy(self.q)
        for p in self.q_target.parameters():
            p.requires_grad_(False)
        self.predictor = StatePredictor(self.time_step_s, model.wall_nodes)
        self.curiosity = make_curiosity(model)
        self.curiosity_loaded = True
        """False when :meth:`load_networks` was given no curiosity weights (a shipped robot): the
        module is then as initialised, not trained."""
        # built on the CPU (the same initial weights on every device), then moved
        for module in (self.q, self.q_target, self.predictor, self.curiosity):
            if module is not None:
                module.to(self.device)
        self.lookahead.to(self.device)
        self.q_opt = torch.optim.Adam(self.q.parameters(), lr=train.lr, fused=True)
        self.predictor_opt = torch.optim.Adam(self.predictor.parameters(), lr=train.predictor_lr, fused=True)
        trainable = [p for p in self.curiosity.parameters() if p.requires_grad] if self.curiosity else []
        self.curiosity_opt = torch.optim.Adam(trainable, lr=train.curiosity_lr, fused=True) if trainable else None
        self.updates = 0
        self.intrinsic_mean_ema: float | None = None   # for intrinsic_cap
        self.intrinsic_weight = 1.0    # TrainConfig.intrinsic_weight of the episode; the trainer sets it
        self._front_fn, self._next_fn, self._td_fn = self._front, self._next, self._td
        self._cur_fn, self._sim_features_fn = self._curiosity_real, self._sim_features
        self._pred_fn = self._predictor_loss
        self._plan_fn = self._plan_eager
        self.compiled = False
        self.parallel = False
        """Run the curiosity half of each step on a worker thread (see :meth:`update`)."""
        self._warm = False
        self._worker = None
        self._pending: list = []

    # ------------------------------------------------------------------------- sizes
    def parameter_counts(self) -> dict[str, int]:
        """Parameters of each part and in total (the target copy is not counted)."""
        c = {"encoder": count_parameters(self.q.encoder), "head": count_parameters(self.q.head),
             "state_predictor": count_parameters(self.predictor),
             "curiosity": count_parameters(self.curiosity)}
        c["total"] = sum(c.values())
        return c

    # --------------------------------------------------------------- planning reward
    def set_planning_discomfort(self, weight: float | None = None,
                                distance_m: float | None = None) -> RewardSpec:
        """Plan with another discomfort term in the look-ahead's reward estimate ``r̂``: weight
        ``weight`` (of ``Σ_i min(0, gap_i − distance_m)``) and distance ``distance_m`` instead of
        the reward weights the robot was trained with (``None`` keeps that one). A safety margin
        chosen at deployment: only the planner's ranking of its candidate actions changes; the
        networks, the environment's reward (and so the reported return) and the weights a
        checkpoint saves (:attr:`reward_weights`) stay as they are. Meant for a robot that plays;
        a training run takes the discomfort weight from its scenario (``train --discomfort``).
        Returns the weights the planner now uses; ``ValueError`` names a value that is not a
        finite number ``>= 0``."""
        changes = {}
        for label, key, value in (("discomfort weight", "discomfort", weight),
                                  ("discomfort distance", "discomfort_dist_m", distance_m)):
            if value is None:
                continue
            if (isinstance(value, bool) or not isinstance(value, (int, float))
                    or not (math.isfinite(value) and value >= 0)):
                raise ValueError(f"the planner's {label} must be a finite number >= 0,"
                                 f" got {value!r}")
            changes[key] = float(value)
        if changes and self.compiled:
            raise ValueError("set the planner's discomfort before compiling the learner (the"
                             " compiled planner keeps the weights it was traced with)")
        self.lookahead.w = dataclasses.replace(self.lookahead.w, **changes)
        return self.lookahead.w

    def set_planning_foresight(self, horizon_s: float, weight: float) -> None:
        """Plan with foresight: the look-ahead's reward estimate also charges the risk of a
        contact up to ``horizon_s`` s after the step, ``weight`` times the collision reward at
        its fullest (:class:`crowdnav_mz.agents.planning.Lookahead`; ``weight`` 0 turns it off).
        Like :meth:`set_planning_discomfort`, only the planner's ranking changes; ``ValueError``
        names a value out of range."""
        for label, value, low in (("foresight horizon", horizon_s, "> 0"),
                                  ("foresight weight", weight, ">= 0")):
            if (isinstance(value, bool) or not isinstance(value, (int, float))
                    or not math.isfinite(value) or value < 0 or (low == "> 0" and value == 0)):
                raise ValueError(f"the planner's {label} must be a finite number {low},"
                                 f" got {value!r}")
        if self.compiled:
            raise ValueError("set the planner's foresight before compiling the learner (the"
                             " compiled planner keeps the reward estimate it was traced with)")
        self.lookahead.foresight_s, self.lookahead.foresight_weight = float(horizon_s), float(weight)

    @property
    def planning_foresight(self) -> dict[str, float] | None:
        """The planner's foresight horizon and weight where :meth:`set_planning_foresight` set
        them, else ``None``."""
        la = self.lookahead
        if la.foresight_weight <= 0:
            return None
        return {"horizon_s": la.foresight_s, "weight": la.foresight_weight}

    @property
    def planning_discomfort(self) -> dict[str, float] | None:
        """The planner's discomfort weight and distance where :meth:`set_planning_discomfort`
        made them differ from the trained reward weights, else ``None``."""
        w, t = self.lookahead.w, self.reward_weights
        if (w.discomfort, w.discomfort_dist_m) == (t.discomfort, t.discomfort_dist_m):
            return None
        return {"discomfort": w.discomfort, "discomfort_dist_m": w.discomfort_dist_m,
                "trained_discomfort": t.discomfort, "trained_discomfort_dist_m": t.discomfort_dist_m}

    # ------------------------------------------------------------------- compilation
    def compile(self) -> None:
        """Run the training step's forward and backward passes and the planner through
        ``torch.compile`` (inductor; static shapes, so each crowd size compiles once).

        Same mathematics, different kernels: the elementwise chains of the hyperbolic maps and the
        attention's pair MLP are fused into a few generated C++ loops instead of thousands of
        small torch calls, which is what a step costs on a CPU at these sizes (benchmarks:
        ``decision_latency.py``, ``train_throughput.py``). Results agree with eager mode to float
        rounding, so a compiled and an eager run of the same seed drift apart slowly; each is
        reproducible by itself. The first step and the first decision compile (measured cold on
        two cores: about two minutes for the step, 10–20 s for the planner; inductor caches the
        result under the system's temp directory, so later runs start in seconds).
        Needs a C++ compiler; if compiling fails, a warning says why and the learner goes on
        uncompiled."""
        import torch._dynamo.config

        if self.compiled:
            return
        self.compiled = True
        # dynamo keeps one compiled variant per (learner, input shape) on the same code object;
        # its default limit of 8 is reached by a few learners evaluated at a few crowd sizes.
        torch._dynamo.config.recompile_limit = max(torch._dynamo.config.recompile_limit, 64)
        # cpp_wrapper: each compiled graph runs as one C++ function that releases the GIL, so the
        # two halves of a parallel step really run side by side (with inductor's default Python
        # wrapper they serialise on the GIL); the kernels are the same.
        for slot in ("_front_fn", "_next_fn", "_td_fn", "_cur_fn", "_sim_features_fn", "_pred_fn"):
            setattr(self, slot, _compiled(getattr(self, slot), self, slot, {"cpp_wrapper": True}))
        self._plan_fn = _compiled(self._plan_no_grad, self, "_plan_fn")

    # ----------------------------------------------------------------------- acting
    def plan(self, obs: Tensor) -> Tensor:
        """Planned actions ``(B,)`` for observations ``(B, D)`` (depth 1, width ``planning_width``)."""
        return self._plan_fn(obs)

    def _plan_no_grad(self, obs: Tensor) -> Tensor:
        with torch.no_grad():
            return self._plan(obs)

    @torch.inference_mode()
    def _plan_eager(self, obs: Tensor) -> Tensor:
        return self._plan(obs)

    @torch.inference_mode()
    def plan_blocks(self, obs: Tensor) -> Tensor:
        """:meth:`plan`'s decisions, computed so that a decision does not depend on how many are
        planned together, and with the look-ahead only where it counts.

        Two network passes instead of one: the Q values of the observations pick each one's
        top ``planning_width`` actions, and only those actions' next states are predicted and
        valued (the others' scores are never read, so the decisions are :meth:`plan`'s). Every
        tensor of the passes has a multiple of :data:`PLAN_ROW_MULTIPLE` rows (the last row is
        repeated to fill): torch's vectorised loops treat the last elements of a tensor
        differently from the rest (a transcendental function's tail goes through its scalar
        path, and some reductions over short rows work in chunks of rows), so without that the
        same observation gets values a few ulps apart in a batch of 1 and of 64; with it each
        row's values are equal to the bit for any batch, and batched evaluation
        (:func:`crowdnav_mz.evaluation.run_episodes` ``batch``) plays the episodes it plays one
        by one. The robot agent (:class:`D3QNRobot`) acts with it."""
        b = obs.shape[0]
        w = self.train_config.planning_width
        padded = _pad_rows(obs)
        q = self.q(padded)[:b]                                               # (B, 81)
        top = q.topk(w, dim=-1).indices                                      # (B, w)
        humans_next = self.predictor(padded)[:b]                             # (B, n, 5)
        a = top.reshape(-1)
        obs_a = _pad_rows(obs.repeat_interleave(w, 0))
        hn_a = _pad_rows(humans_next.repeat_interleave(w, 0))
        a_pad = _pad_rows(a)
        nxt = self.lookahead.next_observation(obs_a, a_pad, hn_a)
        r, done = self.lookahead.estimate_reward(obs_a, a_pad, hn_a)
        q_next = self.q(nxt).max(-1).values[:b * w].reshape(b, w)
        r, done = r[:b * w].reshape(b, w), done[:b * w].reshape(b, w)
        score = (r + self.gamma_bar * (~done) * q_next + q.gather(1, top)) / 2
        best = score.argmax(-1)
        return top.gather(1, best[:, None]).squeeze(1)

    def _plan(self, obs: Tensor) -> Tensor:
        """Depth-1 planning. The look-ahead states of all 81 actions go through the Q network in
        the same call as the current states (one network call instead of two; only the top
        ``planning_width`` are scored, so the result is that of width-limited planning)."""
        b, d = obs.shape
        humans_next = self.predictor(obs)                                  # (B, n, 5)
        a = torch.arange(N_ACTIONS, device=obs.device).repeat(b)
        obs_a = obs.repeat_interleave(N_ACTIONS, 0)
        hn_a = humans_next.repeat_interleave(N_ACTIONS, 0)
        nxt = self.lookahead.next_observation(obs_a, a, hn_a)
        r, done = self.lookahead.estimate_reward(obs_a, a, hn_a)
        q_all = self.q(torch.cat([obs, nxt]))
        q, q_next = q_all[:b], q_all[b:].max(-1).values.reshape(b, N_ACTIONS)
        score = (r.reshape(b, N_ACTIONS) + self.gamma_bar * (~done).reshape(b, N_ACTIONS) * q_next
                 + q) / 2
        top = q.topk(self.train_config.planning_width, dim=-1).indices     # (B, w)
        best = score.gather(1, top).argmax(-1)
        return top.gather(1, best[:, None]).squeeze(1)

    # --------------------------------------------------------------------- learning
    def update(self, batch: dict[str, Tensor]) -> dict[str, float]:
        """One training step on a batch of real transitions; returns the losses.

        The step has two halves with disjoint parameters: the learned curiosity module's and the
        predictor's part (the curiosity loss, backward pass and intrinsic rewards on the real
        transitions, its features of the simulated next states, the predictor's loss and
        backward pass) and Q's part (Q on the batch, the simulated transitions, online and target
        Q on all next states, the targets, the TD losses and their backward pass). With
        ``parallel`` set the first part runs on a worker thread while the second is computed
        (from the second step on: the first one compiles); the arithmetic is the same either
        way, so the results are identical."""
        try:
            return self._update(batch)
        except BaseException:
            # let the worker finish this step's jobs before the error leaves: none of them may
            # still be writing gradients when the caller goes on
            from concurrent.futures import wait

            wait(self._pending)
            raise
        finally:
            self._pending = []

    def _update(self, batch: dict[str, Tensor]) -> dict[str, float]:
        dev = self.device
        obs, action, reward, done, next_obs = (batch[k].to(dev) for k in
                                               ("obs", "action", "reward", "done", "next_obs"))
        has_humans = obs.shape[1] > robot_obs_dim(0, self.model_config.wall_nodes)
        learned = self.curiosity_opt is not None
        self.q_opt.zero_grad(set_to_none=True)
        self.predictor_opt.zero_grad(set_to_none=True)
        if learned:
            self.curiosity_opt.zero_grad(set_to_none=True)
            curiosity_half = self._run_beside(self._curiosity_step, obs, action, next_obs)
        q_all, humans_next, sim_action, sim_next, all_next, all_reward, all_done = self._front_fn(
            obs, action, reward, done, next_obs)
        sim_features = None
        if learned and sim_next is not None:
            sim_half = self._run_beside(self._sim_features_fn, sim_next)
        if has_humans:
            predictor_half = self._run_beside(self._predictor_step, obs, humans_next)
        q_next, other_intrinsic = self._next_fn(obs, action, all_next, sim_action)
        cur_loss, r_real, phi = curiosity_half() if learned else (torch.zeros((), device=dev), None,
                                                                  None)
        if learned and sim_next is not None:
            sim_features = sim_half()
        loss, real_loss, sim_loss, intrinsic = self._td_fn(
            q_all, action, sim_action, all_reward, all_done, q_next, r_real, phi, sim_features,
            other_intrinsic, torch.tensor(self.intrinsic_scale(), device=dev))
        loss.backward()
        self.q_opt.step()
        pred_loss = predictor_half() if has_humans else torch.zeros((), device=dev)
        if has_humans:
            self.predictor_opt.step()
        if learned:
            self.curiosity_opt.step()
        self.updates += 1
        self._warm = True
        if self.curiosity is not None and self.train_config.intrinsic_cap is not None:
            m = intrinsic.item()
            self.intrinsic_mean_ema = m if self.intrinsic_mean_ema is None else (
                0.99 * self.intrinsic_mean_ema + 0.01 * m)
        return {"td": real_loss.item(), "td_simulated": sim_loss.item(),
                "predictor": pred_loss.item(), "curiosity": cur_loss.item(),
                "intrinsic_reward": intrinsic.item()}

    def _run_beside(self, fn, *args):
        """Start ``fn(*args)`` on the worker thread (``parallel``, after the first step, whose
        calls compile) or run it now; returns a function that gives its result. The worker runs
        its jobs in the order they were started."""
        if self.parallel and self._warm:
            if self._worker is None:
                from concurrent.futures import ThreadPoolExecutor

                n = torch.get_num_threads()
                self._worker = ThreadPoolExecutor(1, thread_name_prefix="d3qn-curiosity",
                                                  initializer=torch.set_num_threads, initargs=(n,))
            future = self._worker.submit(fn, *args)
            self._pending.append(future)
            return future.result
        out = fn(*args)
        return lambda: out

    def _curiosity_step(self, obs: Tensor, action: Tensor, next_obs: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """The curiosity half: loss on the real transitions and its backward pass; returns the
        loss, the real transitions' intrinsic rewards and ``φ(obs)`` (both detached)."""
        loss, rewards, phi = self._cur_fn(obs, action, next_obs)
        loss.backward()
        return loss.detach(), rewards, phi

    def _curiosity_real(self, obs: Tensor, action: Tensor, next_obs: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        return self.curiosity.real_step(obs, action, next_obs)

    def _predictor_step(self, obs: Tensor, humans_next: Tensor) -> Tensor:
        """The predictor's loss on the humans' true next states and its backward pass."""
        loss = self._pred_fn(obs, humans_next)
        loss.backward()
        return loss.detach()

    def _predictor_loss(self, obs: Tensor, humans_next: Tensor) -> Tensor:
        return F.mse_loss(self.predictor(obs), humans_next)

    def _sim_features(self, sim_next: Tensor) -> Tensor:
        with torch.no_grad():
            return self.curiosity.features(sim_next)

    def intrinsic_scale(self) -> float:
        """The factor applied to the intrinsic rewards of the next step: ``intrinsic_weight``
        times ``min(1, cap / m)`` with ``intrinsic_cap`` set and a running mean m of the raw bonus
        (times 1 without a cap)."""
        cap, m = self.train_config.intrinsic_cap, self.intrinsic_mean_ema
        if cap is None or m is None or m <= cap:
            return self.intrinsic_weight
        return self.intrinsic_weight * cap / m

    def _front(self, obs: Tensor, action: Tensor, reward: Tensor, done: Tensor, next_obs: Tensor):
        """Q on the batch (with gradients), the humans' true next states and the simulated
        transitions: each state's top-``simulated_width`` actions under Q rolled one step."""
        la, k, b = self.lookahead, self.train_config.simulated_width, obs.shape[0]
        humans_next = la.previous_frame_humans(obs, action, next_obs)
        q_all = self.q(obs)
        sim_action = sim_next = None
        all_next, all_reward, all_done = next_obs, reward, done
        if k:
            with torch.no_grad():
                sim_action = q_all.detach().topk(k, dim=-1).indices.reshape(-1)   # (B·k,)
                sim_index = torch.arange(b, device=obs.device).repeat_interleave(k)
                sim_obs, sim_humans = obs[sim_index], humans_next[sim_index]
                sim_next = la.next_observation(sim_obs, sim_action, sim_humans)
                sim_reward, sim_done = la.estimate_reward(sim_obs, sim_action, sim_humans)
                all_next = torch.cat([next_obs, sim_next])
                all_reward = torch.cat([reward, sim_reward])
                all_done = torch.cat([done, sim_done.float()])
        return q_all, humans_next, sim_action, sim_next, all_next, all_reward, all_done

    def _next(self, obs: Tensor, action: Tensor, all_next: Tensor, sim_action: Tensor | None):
        """Double-DQN next values of all (real and simulated) next states and an unlearned
        curiosity's intrinsic rewards (RE3)."""
        cur, learned = self.curiosity, self.curiosity_opt is not None
        other = None
        with torch.no_grad():
            best_next = self.q(all_next).argmax(-1)
            q_next = _q_select(self.q_target(all_next), best_next)
            if cur is not None and not learned:
                b, k = obs.shape[0], self.train_config.simulated_width
                rows = torch.arange(b, device=obs.device)
                index = torch.cat([rows, rows.repeat_interleave(k)]) if k else None
                acts = torch.cat([action, sim_action]) if k else action
                other = cur.intrinsic_reward(obs, acts, all_next, index)
        return q_next, other

    def _td(self, q_all: Tensor, action: Tensor, sim_action: Tensor | None, all_reward: Tensor,
            all_done: Tensor, q_next: Tensor, r_real: Tensor | None, phi: Tensor | None,
            sim_features: Tensor | None, other_intrinsic: Tensor | None,
            intrinsic_scale: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """The targets and the TD loss (real plus simulated transitions), its two parts and the
        raw mean intrinsic reward of the real transitions
        (``intrinsic_scale`` multiplies the intrinsic rewards that enter the targets)."""
        tc, b = self.train_config, q_all.shape[0]
        k = tc.simulated_width
        with torch.no_grad():
            if r_real is not None:           # learned curiosity: fresh rewards of this batch
                intrinsic = r_real
                if k:
                    start = phi[torch.arange(b, device=phi.device).repeat_interleave(k)]
                    intrinsic = torch.cat([r_real, self.curiosity.extra_rewards(start, sim_action, sim_features)])
            elif other_intrinsic is not None:
                intrinsic = other_intrinsic
            else:
                intrinsic = torch.zeros_like(all_reward)
            raw_mean = intrinsic[:b].mean()
            intrinsic = intrinsic * intrinsic_scale
            if tc.centre_intrinsic and self.curiosity is not None:
                intrinsic = intrinsic - intrinsic.mean()
            target = (all_reward - tc.step_penalty + intrinsic
                      + self.gamma_bar * (1.0 - all_done) * q_next)
        real_loss = F.mse_loss(_q_select(q_all, action), target[:b])
        loss = real_loss
        sim_loss = torch.zeros((), device=q_all.device)
        if k:
            sim_loss = F.mse_loss(q_all.gather(1, sim_action.reshape(b, k)).reshape(-1), target[b:])
            loss = real_loss + sim_loss
        return loss, real_loss.detach(), sim_loss.detach(), raw_mean

    def intrinsic_rewards(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
        """The raw intrinsic rewards of a batch as a training step would compute them now: the
        real transitions' ``(B,)`` and the simulated ones' ``(B·k,)`` (row ``j`` starts from
        state ``j // k``, ``k = simulated_width``), before the step scales and centres them.
        Nothing is trained."""
        if self.curiosity is None:
            raise ValueError("this learner has no curiosity module, so no intrinsic rewards")
        obs, action, reward, done, next_obs = (batch[k].to(self.device) for k in
                                               ("obs", "action", "reward", "done", "next_obs"))
        b, k = obs.shape[0], self.train_config.simulated_width
        with torch.no_grad():
            _, _, sim_action, sim_next, all_next, _, _ = self._front(obs, action, reward, done, next_obs)
            if self.curiosity_opt is not None:
                _, real, phi = self.curiosity.real_step(obs, action, next_obs)
                start = phi[torch.arange(b, device=phi.device).repeat_interleave(k)]
                sim = (self.curiosity.extra_rewards(start, sim_action, self.curiosity.features(sim_next))
                       if k else real.new_zeros(0))
            else:
                _, other = self._next(obs, action, all_next, sim_action)
                real, sim = other[:b], other[b:]
        return real, sim

    def update_target(self) -> None:
        self.q_target.load_state_dict(self.q.state_dict())

    # ------------------------------------------------------------------ persistence
    def networks_state(self) -> dict[str, Any]:
        """The networks' weights, on the CPU (a file saved from any device loads on any)."""
        return cpu_copy({"q": self.q.state_dict(), "predictor": self.predictor.state_dict(),
                         "curiosity": self.curiosity.state_dict() if self.curiosity is not None
                         else None})

    def load_networks(self, state: dict[str, Any]) -> None:
        self.q.load_state_dict(state["q"])
        self.predictor.load_state_dict(state["predictor"])
        self.curiosity_loaded = state.get("curiosity") is not None
        if self.curiosity is not None and self.curiosity_loaded:
            self.curiosity.load_state_dict(state["curiosity"])

    def training_state(self) -> dict[str, Any]:
        s = {"networks": self.networks_state(), "q_target": cpu_copy(self.q_target.state_dict()),
             "q_opt": cpu_copy(self.q_opt.state_dict()),
             "predictor_opt": cpu_copy(self.predictor_opt.state_dict()),
             "updates": self.updates, "intrinsic_mean_ema": self.intrinsic_mean_ema}
        if self.curiosity_opt is not None:
            s["curiosity_opt"] = cpu_copy(self.curiosity_opt.state_dict())
        return s

    def load_training_state(self, s: dict[str, Any]) -> None:
        self.load_networks(s["networks"])
        self.q_target.load_state_dict(s["q_target"])
        self.q_opt.load_state_dict(s["q_opt"])
        self.predictor_opt.load_state_dict(s["predictor_opt"])
        if self.curiosity_opt is not None:
            self.curiosity_opt.load_state_dict(s["curiosity_opt"])
        self.updates = s["updates"]
        self.intrinsic_mean_ema = s.get("intrinsic_mean_ema")


class D3QNRobot:
    """A trained (or training) learner as a robot agent for
    :func:`crowdnav_mz.evaluation.run_episodes`: ``act(obs)`` returns the planned action index
    (unicycle kinematics). A saved one loads with :func:`crowdnav_mz.agents.checkpoint.load_robot`."""

    kinematics = "unicycle"

    def __init__(self, learner: D3QNLearner, name: str = "hyp2nav") -> None:
        self.learner = learner
        self.name = name

    def bind(self, env: Any) -> None:
        if getattr(env, "kinematics", "unicycle") != "unicycle":
            raise ValueError(f"the D3QN robot acts with unicycle kinematics; the scenario uses"
                             f" {env.kinematics!r}")
        if not math.isclose(float(env.dt), self.learner.time_step_s):
            raise ValueError(f"the robot was trained with a {self.learner.time_step_s} s time step;"
                             f" the scenario has {env.dt} s")
        walls = getattr(env, "wall_nodes", 0)
        if walls != self.learner.model_config.wall_nodes:
            raise ValueError(
                f"the robot reads observations with {self.learner.model_config.wall_nodes} wall"
                f" nodes; the scenario's robot observation has {walls} (robot.wall_nodes): train"
                f" a robot for it, or set the scenario's robot.wall_nodes to"
                f" {self.learner.model_config.wall_nodes}")

    def reset(self, seed: int | None = None) -> None:
        """The planner is deterministic; nothing to reset."""

    @property
    def acts_on_batches(self) -> bool:
        """Whether ``act`` takes a batch of observations ``(B, D)`` with each decision the one it
        would be alone (:meth:`D3QNLearner.plan_blocks`), so that one agent can drive many
        episodes at once: yes, unless the learner is compiled (``evaluate --compile``), whose
        robot acts with the compiled one-pass planner, one observation at a time."""
        return not self.learner.compiled

    def act(self, obs: np.ndarray) -> int | np.ndarray:
        """The planned action for one observation ``(D,)``, or actions ``(B,)`` for a batch
        (:meth:`D3QNLearner.plan_blocks`; a compiled learner: :meth:`D3QNLearner.plan`)."""
        single = np.ndim(obs) == 1
        x = torch.as_tensor(np.atleast_2d(obs), dtype=torch.float32, device=self.learner.device)
        planner = self.learner.plan if self.learner.compiled else self.learner.plan_blocks
        a = planner(x).cpu().numpy()
        return int(a[0]) if single else a

    def act_while_training(self, obs: np.ndarray) -> int:
        """The training loop's greedy action for one observation: :meth:`D3QNLearner.plan`, the
        one-pass planner, as training has always acted (compiled with ``--compile``). It
        follows :meth:`act`'s rule; the two differ only in the last bits of their values."""
        return int(self.learner.plan(torch.as_tensor(obs[None], dtype=torch.float32,
                                                     device=self.learner.device))[0])
