"""Learned humans: a small policy network acting from the human observation.

``Learned()`` (``--humans learned``) loads the crowd model shipped with the suite, trained on
``complex``, ``corridor`` and ``doorway`` together by ``python -m crowdnav_mz.train_humans``;
``Learned(checkpoint=PATH)`` loads another one (a ``best.pt`` or ``last.pt`` of a
``train_humans`` run). One network drives every human (parameter sharing); it sees only that
human's observation (:mod:`crowdnav_mz.policies.base`) and the walls of the scenario it is bound
to, so it drives crowds of any size.

Features (:func:`features`), in each human's *goal frame* (x axis from the human towards its goal,
y axis 90° to its left), so a policy is the same whichever way the scene is turned:

* own state (5): ``min(d_goal, 6)/3``, velocity along x and y over ``v_pref``, radius, ``v_pref``;
* per neighbour slot (8): relative position over 3 (x, y), relative velocity (neighbour's minus
  own) over ``v_pref`` (x, y), surface gap ``|Δp| − r − r_k`` clipped to ``[−1, 3]``, ``r + r_k``,
  ``is_robot``, ``is_wall`` (0); padding slots are masked out;
* per wall segment of the bound scenario (``CrowdSpec.walls``), after the neighbour slots, the
  same 8 features of the segment's closest point as a standing agent of radius 0 (``is_wall`` 1);
  a segment whose gap is :data:`WALL_RANGE_M` or more is masked out.

Network (:class:`CrowdPolicyNet`): an actor and a critic of the same shape, each a deep set —
neighbour encoder ``8 → 64 → 64`` (tanh) pooled by masked mean and masked max, own-state encoder
``5 → 64`` (tanh), then ``192 → 64 → out`` (tanh hidden layer); the actor outputs the mean of an
isotropic Gaussian over a velocity in the goal frame in units of ``v_pref`` (one learned log
standard deviation), the critic a value. ``act`` takes the mean, turns it into the world frame,
shortens it to length 1 if longer and multiplies by ``v_pref``: a velocity in m/s.

Inference (:func:`actor_mean`) and the features are numba loops that sum in a fixed order, with
a ``tanh`` of their own, so that the crowd moves the same on every x86-64 CPU (numpy's matrix
products and ``tanh`` have CPU-specific kernels, which moved the humans by up to 2 mm within ten
episodes); they agree with the torch module to float32 rounding (tested). About 40 / 90 / 290 µs
per crowd step at 5 / 10 / 20 humans on this machine (``python benchmarks/env_throughput.py
--crowds learned``; the numpy version it replaced: 55 / 80 / 205 µs in the same session), most
of it the 64×64 neighbour layer over every pair. :func:`_np_deepset` is the plain numpy version,
kept as the reference the tests compare with.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numba
import numpy as np

from crowdnav_mz.datafiles import CROWD_FORMAT, CROWD_VERSION, load_data
from crowdnav_mz.spaces import (GOAL, GX, GY, N_DX, N_DY, N_IS_ROBOT, N_MASK, N_RADIUS, N_VX,
                                N_VY, NEIGHBOR_DIM, POS, PX, PY, RADIUS, SELF_DIM, V_PREF, VX, VY,
                                split_human_obs)

from .base import HumanPolicy

F_GOAL_DIST, F_VX, F_VY, F_RADIUS, F_V_PREF = range(5)
"""Columns of the own-state features (:func:`features`): capped goal distance, goal-frame
velocity over ``v_pref`` (x, y), radius, ``v_pref``."""
SELF_FEATURES = 5
NEIGHBOR_FEATURES = 8
WALL_RANGE_M = 3.0
"""Wall segments farther than this (surface gap, m) are masked out of a human's features."""
FORMAT, VERSION = CROWD_FORMAT, CROWD_VERSION
"""The format and version of learned-crowd checkpoints (named where every kind of file is read:
:mod:`crowdnav_mz.agents.checkpoint`)."""
DATA_DIR = Path(__file__).resolve().parent / "data"
SHIPPED = {"default": "learned_default.pt", "reactive": "learned_reactive.pt"}
"""Shipped crowd models by name (files in ``crowdnav_mz/policies/data``): ``default`` (the
robot-blind crowd, ``--humans learned``) and ``reactive`` (trained with robots in the scene,
``--humans learned_reactive``)."""

_DIST_CAP_M = 6.0
_POS_SCALE_M = 3.0
_GAP_RANGE_M = (-1.0, 3.0)


def _walls_array(walls) -> np.ndarray:
    w = np.zeros((0, 4), np.float32) if walls is None else np.asarray(walls, np.float32)
    if w.size == 0:
        return np.zeros((0, 4), np.float32)
    if w.ndim != 2 or w.shape[1] != 4 or not np.all(np.isfinite(w)):
        raise ValueError(f"walls must be finite segments (k, 4), got shape {w.shape}")
    return np.ascontiguousarray(w)


def features(obs: np.ndarray, walls=None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Goal-frame features of stacked human observations ``(m, 8 + 7K)`` and wall segments
    ``walls`` ``(W, 4)`` (``x1, y1, x2, y2``; none by default).

    Returns ``own (m, 5)``, ``neighbors (m, K + W, 8)``, ``mask (m, K + W)`` (1.0 for a filled
    slot or a wall in range) and
    ``frame (m, 2)``: the unit vector from each human to its goal (``(1, 0)`` when it stands on
    it), whose rotation turns goal-frame vectors ``(x, y)`` into ``x·frame + y·frame⊥``."""
    own, nb = split_human_obs(obs)
    own = own.astype(np.float32, copy=False)
    nb = nb.astype(np.float32, copy=False)
    to_goal = own[:, GOAL] - own[:, POS]
    dist = np.hypot(to_goal[:, 0], to_goal[:, 1])
    safe = np.where(dist > 1e-6, dist, 1.0)
    ux = np.where(dist > 1e-6, to_goal[:, 0] / safe, 1.0).astype(np.float32)
    uy = np.where(dist > 1e-6, to_goal[:, 1] / safe, 0.0).astype(np.float32)
    v_pref = own[:, V_PREF]
    inv_v = 1.0 / np.maximum(v_pref, 1e-6)
    vx, vy = own[:, VX], own[:, VY]
    own_f = np.stack([np.minimum(dist, _DIST_CAP_M) / _POS_SCALE_M,
                      (vx * ux + vy * uy) * inv_v, (-vx * uy + vy * ux) * inv_v,
                      own[:, RADIUS], v_pref], axis=1)
    ux_, uy_ = ux[:, None], uy[:, None]
    dx, dy = nb[:, :, N_DX], nb[:, :, N_DY]
    wx, wy = nb[:, :, N_VX] - vx[:, None], nb[:, :, N_VY] - vy[:, None]
    r_sum = nb[:, :, N_RADIUS] + own[:, RADIUS][:, None]
    gap = np.clip(np.hypot(dx, dy) - r_sum, *_GAP_RANGE_M)
    mask = nb[:, :, N_MASK]
    # Walls: the closest point of each segment, as a standing agent of radius 0.
    w = _walls_array(walls)
    a, e = w[None, :, :2], w[None, :, 2:] - w[None, :, :2]
    p = own[:, None, [PX, PY]]
    len2 = (e * e).sum(-1)
    t = np.clip(((p - a) * e).sum(-1) / np.where(len2 > 0, len2, 1.0), 0.0, 1.0)
    c = a + t[..., None] * e - p                                         # (m, W, 2)
    w_gap = np.hypot(c[..., 0], c[..., 1]) - own[:, RADIUS][:, None]
    dx = np.concatenate([dx, c[..., 0]], axis=1)
    dy = np.concatenate([dy, c[..., 1]], axis=1)
    wx = np.concatenate([wx, np.broadcast_to(-vx[:, None], w_gap.shape)], axis=1)
    wy = np.concatenate([wy, np.broadcast_to(-vy[:, None], w_gap.shape)], axis=1)
    gap = np.concatenate([gap, np.clip(w_gap, *_GAP_RANGE_M)], axis=1)
    r_sum = np.concatenate([r_sum, np.broadcast_to(own[:, RADIUS][:, None], w_gap.shape)], axis=1)
    is_robot = np.concatenate([nb[:, :, N_IS_ROBOT], np.zeros_like(w_gap)], axis=1)
    is_wall = np.concatenate([np.zeros_like(mask), np.ones_like(w_gap)], axis=1)
    mask = np.concatenate([mask, (w_gap < WALL_RANGE_M).astype(np.float32)], axis=1)
    nb_f = np.stack([(dx * ux_ + dy * uy_) / _POS_SCALE_M, (-dx * uy_ + dy * ux_) / _POS_SCALE_M,
                     (wx * ux_ + wy * uy_) * inv_v[:, None], (-wx * uy_ + wy * ux_) * inv_v[:, None],
                     gap, r_sum, is_robot, is_wall], axis=2) * mask[:, :, None]
    return (own_f.astype(np.float32), nb_f.astype(np.float32), mask.astype(np.float32),
            np.stack([ux, uy], axis=1))


@numba.njit(cache=True)
def _features_kernel(obs, walls, own_f, nb_f, mask, frame):
    """:func:`features` in one loop (float32 throughout, the numpy version's arithmetic)."""
    m = obs.shape[0]
    K = (obs.shape[1] - SELF_DIM) // NEIGHBOR_DIM
    W = walls.shape[0]
    w_range = np.float32(WALL_RANGE_M)
    lo, hi = np.float32(_GAP_RANGE_M[0]), np.float32(_GAP_RANGE_M[1])
    scale, cap = np.float32(_POS_SCALE_M), np.float32(_DIST_CAP_M)
    for i in range(m):
        px, py, vx, vy, r = obs[i, PX], obs[i, PY], obs[i, VX], obs[i, VY], obs[i, RADIUS]
        ex, ey, vp = obs[i, GX] - px, obs[i, GY] - py, obs[i, V_PREF]
        d = np.float32(np.sqrt(ex * ex + ey * ey))
        if d > 1e-6:
            ux, uy = ex / d, ey / d
        else:
            ux, uy = np.float32(1.0), np.float32(0.0)
        inv_v = np.float32(1.0) / max(vp, np.float32(1e-6))
        frame[i, 0], frame[i, 1] = ux, uy
        own_f[i, F_GOAL_DIST] = min(d, cap) / scale
        own_f[i, F_VX] = (vx * ux + vy * uy) * inv_v
        own_f[i, F_VY] = (-vx * uy + vy * ux) * inv_v
        own_f[i, F_RADIUS] = r
        own_f[i, F_V_PREF] = vp
        for k in range(K):
            b = SELF_DIM + NEIGHBOR_DIM * k
            mk = obs[i, b + N_MASK]
            mask[i, k] = mk
            dx, dy = obs[i, b + N_DX], obs[i, b + N_DY]
            wx, wy = obs[i, b + N_VX] - vx, obs[i, b + N_VY] - vy
            r_sum = obs[i, b + N_RADIUS] + r
            gap = min(max(np.float32(np.sqrt(dx * dx + dy * dy)) - r_sum, lo), hi)
            nb_f[i, k, 0] = (dx * ux + dy * uy) / scale * mk
            nb_f[i, k, 1] = (-dx * uy + dy * ux) / scale * mk
            nb_f[i, k, 2] = (wx * ux + wy * uy) * inv_v * mk
            nb_f[i, k, 3] = (-wx * uy + wy * ux) * inv_v * mk
            nb_f[i, k, 4] = gap * mk
            nb_f[i, k, 5] = r_sum * mk
            nb_f[i, k, 6] = obs[i, b + N_IS_ROBOT] * mk
            nb_f[i, k, 7] = 0.0
        for j in range(W):
            ax, ay = walls[j, 0], walls[j, 1]
            ex, ey = walls[j, 2] - ax, walls[j, 3] - ay
            len2 = ex * ex + ey * ey
            t = np.float32(0.0)
            if len2 > 0:
                t = min(max(((px - ax) * ex + (py - ay) * ey) / len2, np.float32(0.0)), np.float32(1.0))
            dx, dy = ax + t * ex - px, ay + t * ey - py
            w_gap = np.float32(np.sqrt(dx * dx + dy * dy)) - r
            mk = np.float32(1.0) if w_gap < w_range else np.float32(0.0)
            k = K + j
            mask[i, k] = mk
            nb_f[i, k, 0] = (dx * ux + dy * uy) / scale * mk
            nb_f[i, k, 1] = (-dx * uy + dy * ux) / scale * mk
            nb_f[i, k, 2] = (-vx * ux - vy * uy) * inv_v * mk
            nb_f[i, k, 3] = (vx * uy - vy * ux) * inv_v * mk
            nb_f[i, k, 4] = min(max(w_gap, lo), hi) * mk
            nb_f[i, k, 5] = r * mk
            nb_f[i, k, 6] = 0.0
            nb_f[i, k, 7] = mk


def fast_features(obs: np.ndarray, walls=None):
    """:func:`features` through one numba loop (the same values to float32 rounding)."""
    own, _ = split_human_obs(obs)          # checks the layout
    obs = np.ascontiguousarray(obs, dtype=np.float32)
    w = _walls_array(walls)
    m, K = obs.shape[0], (obs.shape[1] - SELF_DIM) // NEIGHBOR_DIM + w.shape[0]
    own_f = np.empty((m, SELF_FEATURES), np.float32)
    nb_f = np.empty((m, K, NEIGHBOR_FEATURES), np.float32)
    mask = np.empty((m, K), np.float32)
    frame = np.empty((m, 2), np.float32)
    _features_kernel(obs, w, own_f, nb_f, mask, frame)
    return own_f, nb_f, mask, frame


def to_world(action: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """Goal-frame vectors ``(m, 2)`` into the world frame."""
    ux, uy = frame[:, 0], frame[:, 1]
    return np.stack([action[:, 0] * ux - action[:, 1] * uy,
                     action[:, 0] * uy + action[:, 1] * ux], axis=1)


def velocity_from_action(action: np.ndarray, frame: np.ndarray, v_pref: np.ndarray) -> np.ndarray:
    """A goal-frame action in units of ``v_pref`` → a world-frame velocity in m/s, shortened to
    ``v_pref`` when longer."""
    w = to_world(np.asarray(action, dtype=np.float64), frame.astype(np.float64))
    norm = np.hypot(w[:, 0], w[:, 1])
    w *= (np.minimum(1.0, 1.0 / np.maximum(norm, 1e-12)) * v_pref)[:, None]
    return w


# --------------------------------------------------------------------------------- torch module

def _torch_module():
    import torch
    from torch import nn

    class DeepSet(nn.Module):
        def __init__(self, hidden: int, out: int) -> None:
            super().__init__()
            self.nb1 = nn.Linear(NEIGHBOR_FEATURES, hidden)
            self.nb2 = nn.Linear(hidden, hidden)
            self.own = nn.Linear(SELF_FEATURES, hidden)
            self.head1 = nn.Linear(3 * hidden, hidden)
            self.head2 = nn.Linear(hidden, out)

        def forward(self, own, nb, mask):
            h = torch.tanh(self.nb2(torch.tanh(self.nb1(nb))))            # (m, K, H)
            m = mask.unsqueeze(-1)
            count = m.sum(1)
            mean = (h * m).sum(1) / count.clamp(min=1.0)
            mx = torch.where(m > 0, h, torch.full_like(h, -2.0)).amax(1) if h.shape[1] else \
                torch.zeros_like(mean)
            mx = torch.where(count > 0, mx, torch.zeros_like(mx))
            z = torch.cat([torch.tanh(self.own(own)), mean, mx], dim=-1)
            return self.head2(torch.tanh(self.head1(z)))

    class CrowdPolicyNet(nn.Module):
        """Actor (goal-frame velocity mean, in v_pref units) and critic, each a deep set."""

        def __init__(self, hidden: int = 64, log_std: float = -0.5) -> None:
            super().__init__()
            self.hidden = hidden
            self.actor = DeepSet(hidden, 2)
            self.critic = DeepSet(hidden, 1)
            self.log_std = nn.Parameter(torch.tensor(float(log_std)))
            for mod in self.modules():
                if isinstance(mod, nn.Linear):
                    nn.init.orthogonal_(mod.weight, 2 ** 0.5)
                    nn.init.zeros_(mod.bias)
            nn.init.orthogonal_(self.actor.head2.weight, 0.01)
            nn.init.orthogonal_(self.critic.head2.weight, 1.0)

        def forward(self, own, nb, mask):
            return self.actor(own, nb, mask), self.critic(own, nb, mask).squeeze(-1)

    return CrowdPolicyNet


def CrowdPolicyNet(hidden: int = 64, log_std: float = -0.5):
    """The torch actor–critic (built lazily so that importing this module needs no torch)."""
    return _torch_module()(hidden=hidden, log_std=log_std)


# ------------------------------------------------------------------------------ numpy forward

def _np_deepset(w: dict[str, np.ndarray], prefix: str, own, nb, mask) -> np.ndarray:
    def lin(x, name):
        key = f"{prefix}.{name}" if prefix else name
        return x @ w[f"{key}.weight"].T + w[f"{key}.bias"]

    h = np.tanh(lin(np.tanh(lin(nb, "nb1")), "nb2"))                     # (m, K, H)
    m = mask[:, :, None]
    count = m.sum(1)
    mean = (h * m).sum(1) / np.maximum(count, 1.0)
    if h.shape[1]:
        mx = np.where(m > 0, h, -2.0).max(1)
    else:
        mx = np.zeros_like(mean)
    mx = np.where(count > 0, mx, 0.0)
    z = np.concatenate([np.tanh(lin(own, "own")), mean, mx], axis=-1)
    return lin(np.tanh(lin(z, "head1")), "head2")


@numba.njit(cache=True, inline="always", error_model="numpy")
def _tanh32(x):
    """``tanh`` of a float32, computed in float64 with ``+ − × ÷`` and comparisons only (no libm
    call, which numba could not vectorise and whose code path may depend on the CPU).

    With ``a = min(|x|, 10)``, ``tanh a = (1 − t) / (1 + t)``, ``t = exp(−2a) = exp(−a/4)^8``;
    ``exp(−a/4)``, with ``−a/4`` in ``[−2.5, 0]``, is its Taylor series to degree 18 in Horner
    form, written out so that numba vectorises it (remainder below 1e-16 relative); squaring
    three times multiplies that error by 8. At ``a = 10`` the result rounds to 1 in float32, as ``tanh`` does for every larger ``a``; below
    ``a = 1e-5`` the series ``a − a³/3`` is exact in float32 and avoids ``1 − t``'s
    cancellation. Checked against float64 ``tanh`` rounded to float32 on 2.2 million points of
    ``[−12, 12]`` and down to 1e-30: equal on every one.
    """
    a = np.abs(np.float64(x))
    a = 10.0 if a > 10.0 else a
    r = a * -0.25
    p = 1.0 / 6402373705728000.0
    p = p * r + 1.0 / 355687428096000.0
    p = p * r + 1.0 / 20922789888000.0
    p = p * r + 1.0 / 1307674368000.0
    p = p * r + 1.0 / 87178291200.0
    p = p * r + 1.0 / 6227020800.0
    p = p * r + 1.0 / 479001600.0
    p = p * r + 1.0 / 39916800.0
    p = p * r + 1.0 / 3628800.0
    p = p * r + 1.0 / 362880.0
    p = p * r + 1.0 / 40320.0
    p = p * r + 1.0 / 5040.0
    p = p * r + 1.0 / 720.0
    p = p * r + 1.0 / 120.0
    p = p * r + 1.0 / 24.0
    p = p * r + 1.0 / 6.0
    p = p * r + 1.0 / 2.0
    p = p * r + 1.0
    p = p * r + 1.0
    p = p * p
    p = p * p
    p = p * p
    y = (1.0 - p) / (1.0 + p)
    y = a - a * a * a * (1.0 / 3.0) if a < 1e-5 else y
    return np.float32(-y if x < 0 else y)


@numba.njit(cache=True, error_model="numpy")
def _dense(x, wt, b, out, squash):
    """``out[:] = x @ wt + b`` (``tanh`` of it with ``squash``) for one row ``x``; ``wt`` is the
    layer's weight transposed, ``(inputs, outputs)``. Each output's sum runs over the inputs in
    index order in float32 (the loop is vectorised across outputs, which reorders no sum), so
    the result does not depend on the CPU's vector width: no BLAS, whose blocking does."""
    for o in range(wt.shape[1]):
        out[o] = b[o]
    for i in range(wt.shape[0]):
        xi = x[i]
        for o in range(wt.shape[1]):
            out[o] += xi * wt[i, o]
    if squash:
        for o in range(wt.shape[1]):
            out[o] = _tanh32(out[o])


@numba.njit(cache=True, error_model="numpy")
def _actor_kernel(own, nb, mask, wt_nb1, b_nb1, wt_nb2, b_nb2, wt_own, b_own, wt_h1, b_h1,
                  wt_h2, b_h2, out):
    """:func:`_np_deepset` of the actor, one human at a time, in float32 with a fixed order of
    operations (numba without fastmath neither reorders nor fuses them)."""
    m, k_max = nb.shape[0], nb.shape[1]
    hidden = wt_nb1.shape[1]
    h1 = np.empty(hidden, np.float32)
    h = np.empty(hidden, np.float32)
    z = np.empty(3 * hidden, np.float32)
    g = np.empty(hidden, np.float32)
    total = np.empty(hidden, np.float32)
    mx = np.empty(hidden, np.float32)
    for i in range(m):
        total[:] = 0.0
        mx[:] = -2.0
        count = np.float32(0.0)
        for k in range(k_max):
            mk = mask[i, k]
            count += mk
            if mk == 0:                    # masked: adds 0 to the sum, never the max
                continue
            _dense(nb[i, k], wt_nb1, b_nb1, h1, True)
            _dense(h1, wt_nb2, b_nb2, h, True)
            for j in range(hidden):
                total[j] += h[j] * mk
                if h[j] > mx[j]:
                    mx[j] = h[j]
        _dense(own[i], wt_own, b_own, z[:hidden], True)
        scale = max(count, np.float32(1.0))
        for j in range(hidden):
            z[hidden + j] = total[j] / scale
            z[2 * hidden + j] = mx[j] if count > 0 else np.float32(0.0)
        _dense(z, wt_h1, b_h1, g, True)
        _dense(g, wt_h2, b_h2, out[i], False)


def actor_arrays(w: dict[str, np.ndarray]) -> tuple[np.ndarray, ...]:
    """The actor's layers as :func:`actor_mean` takes them: (weight transposed, bias) per layer,
    contiguous float32."""
    return tuple(np.ascontiguousarray(w[f"{n}.weight"].T if p == "weight" else w[f"{n}.bias"],
                                      dtype=np.float32)
                 for n in _ACTOR_LAYERS for p in ("weight", "bias"))


def actor_mean(layers: tuple[np.ndarray, ...], own: np.ndarray, nb: np.ndarray,
               mask: np.ndarray) -> np.ndarray:
    """The actor's mean action ``(m, 2)`` (goal frame, ``v_pref`` units) from
    :func:`fast_features`' arrays and :func:`actor_arrays`: :func:`_np_deepset` to float32
    rounding, computed by numba loops whose sums run in a fixed order, so that a learned crowd
    moves the same on every x86-64 CPU. (numpy's matrix products go through OpenBLAS, whose
    kernels, and so whose rounding, depend on the CPU it finds, and numpy's float32 ``tanh``
    has CPU-specific SIMD versions: AVX-512, AVX2 and older code paths gave trajectories up to
    2 mm apart within ten test episodes.) A masked neighbour is skipped: it contributes
    nothing in :func:`_np_deepset` either."""
    f32 = lambda a: np.ascontiguousarray(a, dtype=np.float32)  # noqa: E731
    out = np.empty((own.shape[0], layers[-1].shape[0]), np.float32)
    _actor_kernel(f32(own), f32(nb), f32(mask), *layers, out)
    return out


def resolve_checkpoint(checkpoint: str | os.PathLike) -> Path:
    """A shipped model's name or a file path → the file."""
    if isinstance(checkpoint, str) and checkpoint in SHIPPED:
        path = DATA_DIR / SHIPPED[checkpoint]
        if not path.is_file():
            raise ValueError(f"the shipped learned crowd {checkpoint!r} is missing ({path});"
                             " the installation is incomplete")
        return path
    path = Path(checkpoint)
    if not path.is_file():
        raise ValueError(f"learned crowd checkpoint {str(checkpoint)!r} is neither a shipped model"
                         f" ({', '.join(SHIPPED)}) nor a file")
    return path


def load_checkpoint(checkpoint: str | os.PathLike) -> dict[str, Any]:
    """Read a learned-crowd checkpoint (a ``torch.save`` dict, format :data:`FORMAT`) as data
    only (:func:`crowdnav_mz.agents.checkpoint.load_data`); ``ValueError`` naming the file for
    anything else, a robot checkpoint or a crafted file among them."""
    path = resolve_checkpoint(checkpoint)
    data = load_data(path, FORMAT)
    if not isinstance(data.get("actor"), dict):
        raise ValueError(f"{str(path)!r}: a learned-crowd checkpoint without its actor's weights")
    return data


_ACTOR_LAYERS = ("nb1", "nb2", "own", "head1", "head2")


def _actor_weights(state: dict[str, Any], where: str) -> dict[str, np.ndarray]:
    w = {k: np.asarray(v.detach().cpu().numpy() if hasattr(v, "detach") else v, dtype=np.float32)
         for k, v in state.items()}
    missing = [f"{n}.{p}" for n in _ACTOR_LAYERS for p in ("weight", "bias") if f"{n}.{p}" not in w]
    if missing:
        raise ValueError(f"learned crowd weights {where}: missing {', '.join(missing)}")
    if w["nb1.weight"].shape[1] != NEIGHBOR_FEATURES or w["own.weight"].shape[1] != SELF_FEATURES:
        raise ValueError(f"learned crowd weights {where}: input sizes {w['own.weight'].shape[1]},"
                         f" {w['nb1.weight'].shape[1]}; this version reads {SELF_FEATURES},"
                         f" {NEIGHBOR_FEATURES}")
    return w


class Learned(HumanPolicy):
    """A trained crowd model (see the module docstring); deterministic: the actor's mean."""

    name = "learned"

    def __init__(self, checkpoint: str | os.PathLike = "default") -> None:
        super().__init__()
        data = load_checkpoint(checkpoint)
        self.checkpoint = str(checkpoint)
        self.info = {k: data[k] for k in ("scenario", "update", "agent_steps", "metrics", "config",
                                          "manifest") if k in data}
        self._w = _actor_weights(data["actor"], str(checkpoint))
        self._layers = actor_arrays(self._w)

    @classmethod
    def from_weights(cls, actor_state: dict[str, Any]) -> "Learned":
        """From an actor state dict (``CrowdPolicyNet().actor.state_dict()``) in memory."""
        self = cls.__new__(cls)
        HumanPolicy.__init__(self)
        self.checkpoint = "<in memory>"
        self.info = {}
        self._w = _actor_weights(actor_state, "<in memory>")
        self._layers = actor_arrays(self._w)
        return self

    def bind(self, spec) -> None:
        """Take the scenario's walls (``spec.walls``) into the features."""
        super().bind(spec)
        self._walls = _walls_array(getattr(spec, "walls", ()) or None)

    def act(self, obs: np.ndarray) -> np.ndarray:
        own, nb, mask, frame = fast_features(obs, getattr(self, "_walls", None))
        mean = actor_mean(self._layers, own, nb, mask)
        return velocity_from_action(mean, frame, own[:, F_V_PREF].astype(np.float64))

    def params(self) -> dict[str, Any]:
        return {"checkpoint": self.checkpoint}


class LearnedReactive(Learned):
    """The shipped robot-aware crowd (``--humans learned_reactive``): :class:`Learned` with the
    ``reactive`` model, trained by ``python -m crowdnav_mz.train_humans --robots orca,still,linear``
    with the robot in the scene and visible to the humans (its manifest says how). Another
    checkpoint can be given as for :class:`Learned`."""

    name = "learned_reactive"

    def __init__(self, checkpoint: str | os.PathLike = "reactive") -> None:
        super().__init__(checkpoint)
