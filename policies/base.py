"""The human-policy protocol, the human observation layout, and a base class for crowd models.

A crowd model is a small object:

* built with its own parameters (``ORCA(time_horizon_s=5.0)``);
* ``bind(spec)`` (optional) tells it the facts of the environment it will drive —
  the time step and the observation layout (a :class:`~crowdnav_mz.spaces.CrowdSpec`) — before
  the first episode;
* ``reset(seed)`` starts an episode, with every random draw from a generator made from ``seed``;
* ``act(obs)`` maps a stacked batch of human observations ``(m, obs_dim)`` (float32) to their
  commanded velocities ``(m, 2)`` in m/s, world frame.

Any object with ``reset`` and ``act`` works (duck typing:
:class:`~crowdnav_mz.spaces.HumanPolicyProtocol`); :class:`HumanPolicy` is a convenient base
class.

Human observation layout (float32, world frame, metres, m/s)
------------------------------------------------------------
The contract between the environment and every crowd model, named in :mod:`crowdnav_mz.spaces`
(and re-exported here) and tabled in :mod:`crowdnav_mz.env`: the own state ``PX, PY`` (position),
``VX, VY`` (the velocity of the last step), ``RADIUS``, ``GX, GY`` (goal), ``V_PREF``
(``SELF_DIM`` = 8 columns), then ``K`` neighbour slots of ``NEIGHBOR_DIM`` = 7 columns each,
slot ``k`` at ``SELF_DIM + NEIGHBOR_DIM·k``: ``N_DX, N_DY`` (neighbour position minus own
position), ``N_VX, N_VY`` (neighbour velocity), ``N_RADIUS``, ``N_IS_ROBOT`` (1.0 for the robot),
``N_MASK`` (1.0 if the slot holds an agent, 0.0 for padding).

``K = n_humans``: every other human plus one slot for the robot. Filled slots come first, sorted
by centre distance (nearest first); padding slots are all zeros. The robot fills a slot only when
the scenario makes it visible to humans (``robot.visible = true``).
"""

from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np

from crowdnav_mz.spaces import (GOAL, GX, GY, N_DX, N_DY, N_IS_ROBOT, N_MASK, N_RADIUS, N_VX,
                                N_VY, NEIGHBOR_DIM, POS, PX, PY, RADIUS, SELF_DIM, V_PREF, VEL, VX,
                                VY, CrowdSpec, HumanPolicyProtocol, human_obs_dim,
                                human_obs_n_slots, split_human_obs)

__all__ = ["GOAL", "GX", "GY", "N_DX", "N_DY", "N_IS_ROBOT", "N_MASK", "N_RADIUS", "N_VX", "N_VY",
           "NEIGHBOR_DIM", "POS", "PX", "PY", "RADIUS", "SELF_DIM", "V_PREF", "VEL", "VX", "VY",
           "CrowdSpec", "HumanPolicy", "HumanPolicyProtocol", "WalledPolicy", "human_obs_dim",
           "check_obs_shape", "human_obs_n_slots", "real_param", "split_human_obs", "wall_segments"]


def real_param(model: str, name: str, value: Any, *, positive: bool = False,
               allow_inf: bool = False) -> float:
    """A model parameter checked to be a non-negative real (``> 0`` with ``positive``; ``+inf``
    allowed with ``allow_inf``), as a float; otherwise ``ValueError`` naming model and parameter."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{model} {name} must be a real number, got {value!r}")
    x = float(value)
    if math.isnan(x):
        raise ValueError(f"{model} {name} must not be NaN")
    if math.isinf(x) and not (allow_inf and x > 0):
        raise ValueError(f"{model} {name} must be finite, got {x!r}")
    if positive and not x > 0.0:
        raise ValueError(f"{model} {name} must be > 0, got {x!r}")
    if x < 0.0:
        raise ValueError(f"{model} {name} must be >= 0, got {x!r}")
    return x


def wall_segments(model: str, walls: Any) -> np.ndarray:
    """``walls`` (``None`` or segments ``(k, 4)``: ``x1, y1, x2, y2``) as a contiguous float64
    array, checked: the right shape, finite, no segment of zero length (the world refuses those
    too); otherwise ``ValueError`` naming ``model`` and the segment."""
    if walls is None:
        return np.zeros((0, 4))
    w = np.asarray(walls, dtype=np.float64)
    if w.ndim != 2 or w.shape[1] != 4:
        raise ValueError(f"{model} walls must be segments of shape (k, 4) (x1, y1, x2, y2),"
                         f" got shape {w.shape}")
    if not np.isfinite(w).all():
        raise ValueError(f"{model} walls must be finite")
    zero = np.flatnonzero((w[:, 0] == w[:, 2]) & (w[:, 1] == w[:, 3]))
    if len(zero):
        raise ValueError(f"{model} walls[{zero[0]}] has zero length ({w[zero[0]].tolist()})")
    return np.ascontiguousarray(w)


def check_obs_shape(model: str, shape: tuple[int, ...], expected: int | None) -> None:
    """``ValueError`` unless ``shape`` is that of stacked human observations ``(m, expected)``
    (``(m, 8 + 7K)`` for some ``K`` when ``expected`` is ``None``: the model is not bound yet)."""
    if len(shape) != 2 or (shape[1] != expected if expected is not None
                           else (shape[1] < SELF_DIM or (shape[1] - SELF_DIM) % NEIGHBOR_DIM)):
        want = f"(m, {expected})" if expected is not None else f"(m, {SELF_DIM} + {NEIGHBOR_DIM}*K)"
        raise ValueError(f"{model}.act expects human observations of shape {want}, got {shape}")


class HumanPolicy:
    """Base class for crowd models: stores the bound :class:`CrowdSpec` and a generator."""

    name: str = "human_policy"

    def __init__(self) -> None:
        self.spec: CrowdSpec | None = None
        self.rng = np.random.default_rng()

    def bind(self, spec: CrowdSpec) -> None:
        """Receive the environment's facts (time step, layout) before the first episode."""
        self.spec = spec

    def reset(self, seed: int | None = None) -> None:
        """Start an episode; every random draw of the policy comes from ``self.rng``."""
        self.rng = np.random.default_rng(seed)

    def act(self, obs: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def params(self) -> dict[str, Any]:
        """The parameters the policy was built with (for logs and checkpoints)."""
        return {}

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.params().items())
        return f"{type(self).__name__}({args})"


class WalledPolicy(HumanPolicy):
    """A crowd model that integrates one time step and feels wall segments: its own ``walls``
    (checked by :func:`wall_segments`, named by ``label``) plus, from ``bind(spec)``, the
    scenario's. Subclasses set ``self.walls``, ``self._all_walls``, ``self.time_step_s`` and
    ``self._obs_dim`` in their constructor."""

    label: str = "WalledPolicy"

    def _walls(self, walls: Any) -> np.ndarray:
        return wall_segments(self.label, walls)

    def bind(self, spec: CrowdSpec) -> None:
        """Take the time step, the observation length and the scenario's walls (added to the
        ``walls`` given at construction) from the environment."""
        self.time_step_s = real_param(self.label, "time_step_s (spec)", spec.time_step_s,
                                      positive=True)
        super().bind(spec)
        self._obs_dim = int(spec.obs_dim)
        scene = self._walls(list(getattr(spec, "walls", ())) or None)
        self._all_walls = np.ascontiguousarray(np.vstack([self.walls, scene]))
