"""Body-force social force: Helbing, Farkas & Vicsek (2000), "Simulating dynamical features of
escape panic", Nature 407, 487 — pedestrians with bodies, integrated in sub-steps.

The reference's social force (:mod:`crowdnav_mz.policies.social_force`, Helbing & Molnár 1995)
treats pedestrians as points in a potential, so nothing stops two of them from walking through
each other. This model gives every agent its radius ``r_i`` and three forces from each other
agent ``j`` (``d`` the distance between centres, ``n`` the unit vector from ``j`` to ``i``,
``t = (−n_y, n_x)``, ``g = r_i + r_j − d`` the overlap, ``[g]⁺ = max(g, 0)``):

* **social repulsion** ``A · exp(g / B) · n``, felt at any distance (it falls by ``e`` every
  ``B`` = 8 cm of gap);
* **body compression** ``k · [g]⁺ · n``, only on contact;
* **sliding friction** ``κ · [g]⁺ · ((v_j − v_i) · t) · t``, only on contact, against the
  relative tangential velocity.

Walls (the scenario's obstacle edges as segments) act the same way with ``d`` the distance from
the agent's centre to the nearest point of the segment and ``n`` pointing from that point to the
centre: ``(A · exp((r_i − d) / B) + k · [r_i − d]⁺) · n − κ · [r_i − d]⁺ · (v_i · t) · t``.
The driving force relaxes the velocity towards the desired one, ``m (w_i − v_i) / τ``, with
``w_i`` as in the other crowd models (``goal − position``, scaled to length ``v_pref`` when
longer). The forces are isotropic, as in the paper (no field of view).

Integration
-----------
The body forces are stiff (``k / m`` = 1500 s⁻², a contact oscillates at about 6 Hz, and
friction damps tangential slip at ``κ [g]⁺ / m``, 150 s⁻¹ at 5 cm of overlap), so one env step
(0.25 s) is integrated in ``ceil(time_step / sub_step_s)`` equal sub-steps (0.01 s by default:
25 sub-steps) by semi-implicit Euler, ``v ← v + h · F / m``, ``v`` limited to the agent's
``v_pref`` (the env's speed limit for humans), ``p ← p + h · v``. The velocity returned is the
step's mean, ``(p_end − p_start) / time_step``, so the env's exact integration puts each human
where the sub-steps did. The model keeps no state between calls: each step starts from the
observed velocity (the previous step's mean).

Who moves with whom: the rows of one ``act`` call that the observation shows to be each other's
neighbours (a neighbour slot whose position, velocity and radius match another row to 1 mm, 10⁻⁴
m/s and 10⁻⁶ m, matched uniquely) are integrated together, so the pair forces between them are
equal and opposite at every sub-step. A neighbour that is not a row of the call — the robot when
it is visible, humans driven by another model, or an ambiguous match — moves on at its observed
velocity through the step and is not pushed back. K worlds stacked in one call therefore need no
bookkeeping: rows only ever pair with rows of their own world.

Parameters (:class:`BodySocialForce`, the paper's values)
---------------------------------------------------------
``mass_kg=80.0``           mass ``m``
``tau_s=0.5``              relaxation time ``τ``
``a_n=2000.0``             social repulsion strength ``A`` (N)
``b_m=0.08``               social repulsion range ``B``
``k_kg_s2=1.2e5``          body compression ``k`` (kg/s²)
``kappa_kg_ms=2.4e5``      sliding friction ``κ`` (kg/(m·s))
``sub_step_s=0.01``        longest sub-step
``walls=None``             extra wall segments ``(k, 4)``: ``x1, y1, x2, y2``, besides the
                           scenario's obstacles (from ``bind(spec)``)

The paper draws radii from [0.25, 0.35] m; here each human has its scenario's radius. The
desired speed is each human's ``v_pref`` (the paper's ``v⁰``). The model is deterministic.
"""

from __future__ import annotations

import math
from typing import Any

import numba as nb
import numpy as np

from crowdnav_mz.spaces import (GX, GY, N_DX, N_DY, N_IS_ROBOT, N_MASK, N_RADIUS, N_VX, N_VY,
                                NEIGHBOR_DIM, PX, PY, RADIUS, SELF_DIM, V_PREF, VX, VY)

from .base import WalledPolicy, check_obs_shape, real_param

MATCH_POSITION_M = 1e-3
"""How close a neighbour slot's position must be to a row's to be that row (float32 rounding of
the observation is ~1e-5 m at 100 m from the origin)."""
MATCH_VELOCITY_MPS = 1e-4
MATCH_RADIUS_M = 1e-6


@nb.njit(cache=True, fastmath=False)
def pair_force(rx, ry, vx, vy, ri, rj, a, b, k, kappa):
    """The force on agent ``i`` from agent ``j``, split into its three terms.

    ``(rx, ry)`` is ``p_i − p_j``, ``(vx, vy)`` is ``v_j − v_i``. Returns ``(social_x, social_y,
    body_x, body_y, friction_x, friction_y)`` in newtons; all zero for coincident centres, where
    the direction is undefined.
    """
    d = math.sqrt(rx * rx + ry * ry)
    if d == 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    nx, ny = rx / d, ry / d
    g = ri + rj - d
    s = a * math.exp(g / b)
    if g > 0.0:
        tx, ty = -ny, nx
        body = k * g
        fric = kappa * g * (vx * tx + vy * ty)
        return s * nx, s * ny, body * nx, body * ny, fric * tx, fric * ty
    return s * nx, s * ny, 0.0, 0.0, 0.0, 0.0


@nb.njit(cache=True, fastmath=False)
def wall_force(px, py, vx, vy, radius, wall, a, b, k, kappa):
    """The force on an agent at ``(px, py)`` moving at ``(vx, vy)`` from one wall segment
    ``(x1, y1, x2, y2)``: ``(fx, fy)`` in newtons, zero for a centre exactly on the segment."""
    ax, ay, bx, by = wall[0], wall[1], wall[2], wall[3]
    ex, ey = bx - ax, by - ay
    len2 = ex * ex + ey * ey
    t = 0.0
    if len2 > 0.0:
        t = min(1.0, max(0.0, ((px - ax) * ex + (py - ay) * ey) / len2))
    dx, dy = px - (ax + t * ex), py - (ay + t * ey)
    d = math.sqrt(dx * dx + dy * dy)
    if d == 0.0:
        return 0.0, 0.0
    nx, ny = dx / d, dy / d
    g = radius - d
    f = a * math.exp(g / b)
    fx, fy = f * nx, f * ny
    if g > 0.0:
        tx, ty = -ny, nx
        fx += k * g * nx
        fy += k * g * ny
        slip = kappa * g * (vx * tx + vy * ty)
        fx -= slip * tx
        fy -= slip * ty
    return fx, fy


@nb.njit(cache=True, fastmath=False)
def match_neighbors(obs, tol_p, tol_v, tol_r):
    """``(m, K)`` int64: the row each neighbour slot is (matched uniquely on position, velocity
    and radius), or −1 (padding, the robot, no row or more than one)."""
    m = obs.shape[0]
    n_slots = (obs.shape[1] - SELF_DIM) // NEIGHBOR_DIM
    out = np.full((m, n_slots), -1, dtype=np.int64)
    order = np.argsort(obs[:, PX])
    xs = obs[order, PX]
    for i in range(m):
        px, py = obs[i, PX], obs[i, PY]
        for s in range(n_slots):
            base = SELF_DIM + NEIGHBOR_DIM * s
            if obs[i, base + N_MASK] == 0.0 or obs[i, base + N_IS_ROBOT] != 0.0:
                continue
            qx, qy = px + obs[i, base + N_DX], py + obs[i, base + N_DY]
            lo = np.searchsorted(xs, qx - tol_p)
            found = -1
            count = 0
            for o in range(lo, m):
                if xs[o] > qx + tol_p:
                    break
                j = order[o]
                if j == i or abs(obs[j, PY] - qy) > tol_p:
                    continue
                if (abs(obs[j, VX] - obs[i, base + N_VX]) > tol_v
                        or abs(obs[j, VY] - obs[i, base + N_VY]) > tol_v
                        or abs(obs[j, RADIUS] - obs[i, base + N_RADIUS]) > tol_r):
                    continue
                found = j
                count += 1
            if count == 1:
                out[i, s] = found
    return out


@nb.njit(cache=True, fastmath=False)
def body_force_step(obs, partner, dt, n_sub, mass, tau, a, b, k, kappa, walls):
    """Mean velocities ``(m, 2)`` over one env step of ``n_sub`` sub-steps for stacked human
    observations ``(m, 8 + 7K)`` (float64) and their :func:`match_neighbors` table."""
    m = obs.shape[0]
    n_slots = partner.shape[1]
    h = dt / n_sub
    p = np.empty((m, 2))
    v = np.empty((m, 2))
    f = np.empty((m, 2))
    for i in range(m):
        p[i, 0], p[i, 1] = obs[i, PX], obs[i, PY]
        v[i, 0], v[i, 1] = obs[i, VX], obs[i, VY]
    for sub in range(n_sub):
        t_now = sub * h
        for i in range(m):
            ri, vpref = obs[i, RADIUS], obs[i, V_PREF]
            gx, gy = obs[i, GX] - p[i, 0], obs[i, GY] - p[i, 1]
            dist = math.sqrt(gx * gx + gy * gy)
            if dist > vpref:
                gx, gy = gx / dist * vpref, gy / dist * vpref
            fx = mass * (gx - v[i, 0]) / tau
            fy = mass * (gy - v[i, 1]) / tau
            for s in range(n_slots):
                base = SELF_DIM + NEIGHBOR_DIM * s
                if obs[i, base + N_MASK] == 0.0:
                    continue
                j = partner[i, s]
                if j >= 0:
                    qx, qy, wx, wy = p[j, 0], p[j, 1], v[j, 0], v[j, 1]
                else:        # not a row of this call: it walks on at its observed velocity
                    wx, wy = obs[i, base + N_VX], obs[i, base + N_VY]
                    qx = obs[i, PX] + obs[i, base + N_DX] + wx * t_now
                    qy = obs[i, PY] + obs[i, base + N_DY] + wy * t_now
                sx, sy, bx, by, cx, cy = pair_force(p[i, 0] - qx, p[i, 1] - qy, wx - v[i, 0],
                                                    wy - v[i, 1], ri, obs[i, base + N_RADIUS],
                                                    a, b, k, kappa)
                fx += sx + bx + cx
                fy += sy + by + cy
            for w in range(walls.shape[0]):
                wx, wy = wall_force(p[i, 0], p[i, 1], v[i, 0], v[i, 1], ri, walls[w], a, b, k,
                                    kappa)
                fx += wx
                fy += wy
            f[i, 0], f[i, 1] = fx, fy
        for i in range(m):
            nvx = v[i, 0] + h * f[i, 0] / mass
            nvy = v[i, 1] + h * f[i, 1] / mass
            vpref = obs[i, V_PREF]
            speed = math.sqrt(nvx * nvx + nvy * nvy)
            if speed > vpref:
                if vpref > 0.0:
                    nvx, nvy = nvx / speed * vpref, nvy / speed * vpref
                else:
                    nvx, nvy = 0.0, 0.0
            v[i, 0], v[i, 1] = nvx, nvy
            p[i, 0] += h * nvx
            p[i, 1] += h * nvy
    out = np.empty((m, 2))
    for i in range(m):
        out[i, 0] = (p[i, 0] - obs[i, PX]) / dt
        out[i, 1] = (p[i, 1] - obs[i, PY]) / dt
    return out


def _real(name: str, value: Any, *, positive: bool = False) -> float:
    return real_param("BodySocialForce", name, value, positive=positive)


class BodySocialForce(WalledPolicy):
    """Helbing–Farkas–Vicsek social force with body compression and sliding friction.

    See the module docstring for the model, the integration and the parameters. ``act(obs)``
    takes stacked human observations ``(m, 8 + 7K)`` and returns ``(m, 2)`` float64 velocities
    (m/s, world frame), each at most the human's ``v_pref``.
    """

    label = "BodySocialForce"
    name = "social_force_body"

    def __init__(self, *, mass_kg: float = 80.0, tau_s: float = 0.5, a_n: float = 2000.0,
                 b_m: float = 0.08, k_kg_s2: float = 1.2e5, kappa_kg_ms: float = 2.4e5,
                 sub_step_s: float = 0.01, walls: Any = None,
                 time_step_s: float | None = None) -> None:
        super().__init__()
        self.mass_kg = _real("mass_kg", mass_kg, positive=True)
        self.tau_s = _real("tau_s", tau_s, positive=True)
        self.a_n = _real("a_n", a_n)
        self.b_m = _real("b_m", b_m, positive=True)
        self.k_kg_s2 = _real("k_kg_s2", k_kg_s2)
        self.kappa_kg_ms = _real("kappa_kg_ms", kappa_kg_ms)
        self.sub_step_s = _real("sub_step_s", sub_step_s, positive=True)
        self.time_step_s = (None if time_step_s is None
                            else _real("time_step_s", time_step_s, positive=True))
        self.walls = self._walls(walls)
        self._all_walls = self.walls
        self._obs_dim: int | None = None

    @property
    def n_sub_steps(self) -> int:
        """Sub-steps per env step: ``ceil(time_step_s / sub_step_s)``."""
        if self.time_step_s is None:
            raise ValueError("BodySocialForce needs the time step: call bind(spec) with the"
                             " environment's CrowdSpec first, or build it with"
                             " BodySocialForce(time_step_s=...)")
        return max(1, math.ceil(self.time_step_s / self.sub_step_s - 1e-9))

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Mean velocities ``(m, 2)`` float64 over the step for observations ``(m, D)``."""
        n_sub = self.n_sub_steps
        obs = np.ascontiguousarray(obs, dtype=np.float64)
        check_obs_shape("BodySocialForce", obs.shape, self._obs_dim)
        if not np.isfinite(obs).all():
            raise ValueError("BodySocialForce.act got a non-finite observation")
        partner = match_neighbors(obs, MATCH_POSITION_M, MATCH_VELOCITY_MPS, MATCH_RADIUS_M)
        return body_force_step(obs, partner, self.time_step_s, n_sub, self.mass_kg, self.tau_s,
                               self.a_n, self.b_m, self.k_kg_s2, self.kappa_kg_ms,
                               self._all_walls)

    def params(self) -> dict[str, Any]:
        return {"mass_kg": self.mass_kg, "tau_s": self.tau_s, "a_n": self.a_n, "b_m": self.b_m,
                "k_kg_s2": self.k_kg_s2, "kappa_kg_ms": self.kappa_kg_ms,
                "sub_step_s": self.sub_step_s, "walls": self.walls.tolist()}
