"""Social force crowd model: Helbing & Molnár (1995), "Social force model for pedestrian
dynamics", Phys. Rev. E 51, 4282 — batched like ORCA, from the stacked human observations.

The model
---------
Each human ``α`` is accelerated by

* **goal attraction with relaxation**: ``(w_α − v_α) / τ``, ``w_α`` the preferred velocity (the
  same as ORCA's: ``goal − position``, scaled to length ``v_pref`` when longer, so a human slows
  down on its last metre instead of orbiting its goal);
* **repulsion from every other agent** ``β`` in its neighbour slots (the robot too, when the
  scenario makes it visible): ``f_αβ = −∇_r V(b)``, ``V(b) = V0 · exp(−b / σ)``, where ``b`` is
  the semi-minor axis of the ellipse through ``α`` with foci ``β`` and ``β``'s next step
  ``s = v_β Δt`` (``2b = sqrt((|r| + |r − s|)² − |s|²)``, ``r = r_α − r_β``), so the repulsion
  is stretched along ``β``'s direction of motion. The gradient is analytic:
  ``∇_r b = (|r| + |r − s|) / (4b) · (r / |r| + (r − s) / |r − s|)``;
* **anisotropy**: a repulsion whose source lies outside ``α``'s field of view (a cone of
  ``2φ = 200°`` around its desired direction ``e_α``), i.e. ``e_α · (−f) < |f| cos φ``, is
  weighted by ``c = 0.5``;
* **repulsion from walls** (line segments): ``U(d) = U0 · exp(−d / R)``, ``d`` the distance from
  ``α``'s centre to the nearest point of the segment, pushing along the normal from that point
  (no field-of-view weighting, as in the paper).

The velocity is integrated over one time step, ``v' = v + dt · Σ f``, then limited to
``max_speed_factor · v_pref`` (default 1: each human's preferred speed; Helbing & Molnár use
1.3). Agents are points in the potentials (the paper's model: radii do not enter them).

Degenerate geometry is handled explicitly: coincident centres (``|r| = 0``) and a vanishing
ellipse (``b = 0``, ``α`` exactly on ``β``'s step segment) exert no force (the gradient is
undefined there); a human at its goal with zero velocity has no desired direction, and then
every repulsion gets full weight.

Parameters (:class:`SocialForce`, SPEC section 3 defaults)
-----------------------------------------------------------
``tau_s=0.5``              relaxation time τ
``v0=2.1``                 agent potential strength V0 (m²/s²)
``sigma_m=0.3``            agent potential range σ
``step_width_s=2.0``       Δt of the ellipse: how far ahead ``β``'s motion stretches it
``fov_deg=200.0``          field of view 2φ
``outside_fov_weight=0.5`` weight c of repulsions from outside the field of view
``u0=10.0``                wall potential strength U0 (m²/s²)
``wall_range_m=0.2``       wall potential range R
``max_speed_factor=1.0``   speed limit as a multiple of each human's ``v_pref``
``walls=None``             wall segments ``(k, 4)``: ``x1, y1, x2, y2`` in metres, each of
                           length > 0, besides the scenario's obstacles (their edges, the
                           closing edge of a polygon included, from ``bind(spec)``)

The model is deterministic: ``reset`` only reseeds the (unused) generator.
"""

from __future__ import annotations

import math
from typing import Any

import numba as nb
import numpy as np

from crowdnav_mz.spaces import (GX, GY, N_DX, N_DY, N_MASK, N_VX, N_VY, NEIGHBOR_DIM, PX, PY,
                                SELF_DIM, V_PREF, VX, VY)

from .base import WalledPolicy, check_obs_shape, real_param


@nb.njit(cache=True, fastmath=False)
def _agent_force(rx, ry, sx, sy, v0, sigma):
    """Repulsion ``−∇_r V(b)`` on an agent at ``r`` (relative to the source) from a source whose
    next step is ``s``; zero where the gradient is undefined."""
    n1 = math.sqrt(rx * rx + ry * ry)
    qx, qy = rx - sx, ry - sy
    n2 = math.sqrt(qx * qx + qy * qy)
    ns2 = sx * sx + sy * sy
    b2 = (n1 + n2) * (n1 + n2) - ns2
    if n1 == 0.0 or n2 == 0.0 or b2 <= 0.0:
        return 0.0, 0.0
    b = 0.5 * math.sqrt(b2)
    k = (n1 + n2) / (4.0 * b)
    gx = k * (rx / n1 + qx / n2)
    gy = k * (ry / n1 + qy / n2)
    mag = v0 / sigma * math.exp(-b / sigma)          # −V'(b)
    return mag * gx, mag * gy


@nb.njit(cache=True, fastmath=False)
def _wall_force(px, py, wall, u0, wall_range):
    """Repulsion ``−∇U(d)`` from one segment ``(x1, y1, x2, y2)``."""
    ax, ay, bx, by = wall[0], wall[1], wall[2], wall[3]
    ex, ey = bx - ax, by - ay
    len2 = ex * ex + ey * ey
    t = 0.0
    if len2 > 0.0:
        t = ((px - ax) * ex + (py - ay) * ey) / len2
        t = min(1.0, max(0.0, t))
    dx, dy = px - (ax + t * ex), py - (ay + t * ey)
    d = math.sqrt(dx * dx + dy * dy)
    if d == 0.0:
        return 0.0, 0.0
    mag = u0 / wall_range * math.exp(-d / wall_range)
    return mag * dx / d, mag * dy / d


@nb.njit(cache=True, fastmath=False)
def social_force_from_obs(obs, dt, tau, v0, sigma, step_width, cos_phi, outside_weight, u0,
                          wall_range, max_speed_factor, walls):
    """New velocities ``(m, 2)`` float64 for stacked human observations ``(m, 8 + 7K)``."""
    m = obs.shape[0]
    n_slots = (obs.shape[1] - SELF_DIM) // NEIGHBOR_DIM
    out = np.empty((m, 2))
    for i in range(m):
        px, py = float(obs[i, PX]), float(obs[i, PY])
        vx, vy = float(obs[i, VX]), float(obs[i, VY])
        gx, gy = float(obs[i, GX]) - px, float(obs[i, GY]) - py
        v_pref = float(obs[i, V_PREF])
        dist = math.sqrt(gx * gx + gy * gy)
        wx, wy = gx, gy
        if dist > v_pref:
            wx, wy = gx / dist * v_pref, gy / dist * v_pref
        # desired direction for the field of view: towards the goal, else the current heading
        ex, ey = wx, wy
        en = math.sqrt(ex * ex + ey * ey)
        if en == 0.0:
            ex, ey = vx, vy
            en = math.sqrt(ex * ex + ey * ey)
        if en > 0.0:
            ex, ey = ex / en, ey / en
        fx = (wx - vx) / tau
        fy = (wy - vy) / tau
        for k in range(n_slots):
            base = SELF_DIM + NEIGHBOR_DIM * k
            if obs[i, base + N_MASK] == 0.0:
                continue
            rx, ry = -float(obs[i, base + N_DX]), -float(obs[i, base + N_DY])
            sx = float(obs[i, base + N_VX]) * step_width
            sy = float(obs[i, base + N_VY]) * step_width
            ax, ay = _agent_force(rx, ry, sx, sy, v0, sigma)
            if en > 0.0:
                fn = math.sqrt(ax * ax + ay * ay)
                if -(ex * ax + ey * ay) < fn * cos_phi:
                    ax, ay = ax * outside_weight, ay * outside_weight
            fx += ax
            fy += ay
        for w in range(walls.shape[0]):
            ax, ay = _wall_force(px, py, walls[w], u0, wall_range)
            fx += ax
            fy += ay
        nvx, nvy = vx + dt * fx, vy + dt * fy
        limit = max_speed_factor * v_pref
        speed = math.sqrt(nvx * nvx + nvy * nvy)
        if speed > limit:
            if limit > 0.0:
                nvx, nvy = nvx / speed * limit, nvy / speed * limit
            else:
                nvx, nvy = 0.0, 0.0
        out[i, 0] = nvx
        out[i, 1] = nvy
    return out


def _real(name: str, value: Any, *, positive: bool = False) -> float:
    return real_param("SocialForce", name, value, positive=positive)


class SocialForce(WalledPolicy):
    """Helbing–Molnár social force driving every human from its observation.

    See the module docstring for the model and the parameters. ``act(obs)`` takes stacked human
    observations ``(m, 8 + 7K)`` and returns ``(m, 2)`` float64 velocities (m/s, world frame).
    """

    label = "SocialForce"
    name = "social_force"

    def __init__(self, *, tau_s: float = 0.5, v0: float = 2.1, sigma_m: float = 0.3,
                 step_width_s: float = 2.0, fov_deg: float = 200.0,
                 outside_fov_weight: float = 0.5, u0: float = 10.0, wall_range_m: float = 0.2,
                 max_speed_factor: float = 1.0, walls: Any = None,
                 time_step_s: float | None = None) -> None:
        super().__init__()
        self.tau_s = _real("tau_s", tau_s, positive=True)
        self.v0 = _real("v0", v0)
        self.sigma_m = _real("sigma_m", sigma_m, positive=True)
        self.step_width_s = _real("step_width_s", step_width_s)
        self.fov_deg = _real("fov_deg", fov_deg)
        if self.fov_deg > 360.0:
            raise ValueError(f"SocialForce fov_deg must be at most 360, got {self.fov_deg!r}")
        self.outside_fov_weight = _real("outside_fov_weight", outside_fov_weight)
        self.u0 = _real("u0", u0)
        self.wall_range_m = _real("wall_range_m", wall_range_m, positive=True)
        self.max_speed_factor = _real("max_speed_factor", max_speed_factor)
        self.time_step_s = None if time_step_s is None else _real("time_step_s", time_step_s, positive=True)
        self.walls = self._walls(walls)
        self._all_walls = self.walls
        self._cos_phi = math.cos(math.radians(self.fov_deg / 2.0))
        self._obs_dim: int | None = None

    def act(self, obs: np.ndarray) -> np.ndarray:
        """New velocities ``(m, 2)`` float64 for stacked human observations ``(m, D)``."""
        dt = self.time_step_s
        if dt is None:
            raise ValueError("SocialForce needs the time step: call bind(spec) with the"
                             " environment's CrowdSpec first, or build it with"
                             " SocialForce(time_step_s=...)")
        obs = np.ascontiguousarray(obs, dtype=np.float64)   # the env's float32, computed in float64
        check_obs_shape("SocialForce", obs.shape, self._obs_dim)
        return social_force_from_obs(obs, dt, self.tau_s, self.v0, self.sigma_m, self.step_width_s,
                                     self._cos_phi, self.outside_fov_weight, self.u0,
                                     self.wall_range_m, self.max_speed_factor, self._all_walls)

    def params(self) -> dict[str, Any]:
        return {"tau_s": self.tau_s, "v0": self.v0, "sigma_m": self.sigma_m,
                "step_width_s": self.step_width_s, "fov_deg": self.fov_deg,
                "outside_fov_weight": self.outside_fov_weight, "u0": self.u0,
                "wall_range_m": self.wall_range_m, "max_speed_factor": self.max_speed_factor,
                "walls": self.walls.tolist()}
