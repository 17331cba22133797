"""The fundamental diagram: walking speed against density in a long corridor, for any crowd
model, against Weidmann's empirical relation.

Weidmann (1993) fitted walking speed to density over many field studies:
``v(ρ) = v_free · (1 − exp(−γ · (1/ρ − 1/ρ_jam)))``, with ``v_free`` = 1.34 m/s, ``ρ_jam`` =
5.4 /m² and ``γ`` = 1.913 /m² (:func:`weidmann_speed`).

The scenario family (:func:`corridor_flow`)
-------------------------------------------
A straight corridor :data:`WIDTH_M` = 3 m wide (walls at ``y = ±1.5``), long enough that nobody
leaves it in the time limit. At the start the humans fill the band ``FILL_M`` on a jittered
lattice at the nominal density; each walks along the corridor (``+x`` for all in ``"one-way"``
flow; in ``"two-way"`` flow each human's direction is drawn 50/50), starting at its free speed,
towards a goal renewed every step :data:`GOAL_AHEAD_M` = 8 m ahead at its own ``y`` (so the
desired direction is along the corridor, and no goal lies farther than the crowd models know
goals to be). Humans have radius :data:`RADIUS_M` = 0.2 m (a shoulder
half-width; at the scenarios' 0.3 m a density of 4 /m² would not fit) and preferred speeds drawn
from a normal distribution around 1.34 m/s with standard deviation 0.26 m/s (Weidmann's free
speed and its spread), cut to [0.7, 2.0] m/s, each a human group of its own. The robot is parked
far outside, invisible. The filled band reaches far upstream (free speed times the time limit,
plus the measurement area), so the tail of the crowd never enters the measurement area.

Measurement (:func:`area_density`, :func:`area_speed`, :func:`diagram`)
-----------------------------------------------------------------------
A measurement area the corridor's width across and :data:`AREA_LENGTH_M` = 6 m long in its
middle. Each frame after a warm-up of :data:`WARM_UP_S` gives one sample: the density is the
number of centres inside the area divided by its area (``/m²``), the speed the mean over those
humans of their velocity over the next step along their own walking direction (m/s; a human
pushed backwards counts negative). Samples are binned by measured density (0.5 /m² wide bins from
0.5 to 4.0); each bin reports its mean density, its mean speed, Weidmann's speed at that mean
density and the difference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from crowdnav_mz.env import CrowdNavParallelEnv
from crowdnav_mz.scenario import (CrowdSpecData, HumanGroup, Obstacle, RewardSpec, RobotSpec,
                                  Scenario, load_scenario)

V_FREE_MPS = 1.34
RHO_JAM = 5.4
GAMMA = 1.913
FREE_SPEED_SD_MPS = 0.26
FREE_SPEED_RANGE_MPS = (0.7, 2.0)
WIDTH_M = 3.0
RADIUS_M = 0.2
AREA_LENGTH_M = 6.0
WARM_UP_S = 3.0
TIME_LIMIT_S = 12.0
TIME_STEP_S = 0.25
FLOWS = ("one-way", "two-way")
BIN_EDGES = tuple(0.5 * k for k in range(1, 9))
"""Density bins ``[0.5, 1.0), [1.0, 1.5), …, [3.5, 4.0]`` (/m²)."""
PARKED_ROBOT = (0.0, -1000.0)
GOAL_AHEAD_M = 8.0
"""Each human's goal is renewed every step this far ahead along its direction, at its own y."""


def weidmann_speed(density: Any, v_free: float = V_FREE_MPS, rho_jam: float = RHO_JAM,
                   gamma: float = GAMMA) -> np.ndarray:
    """Weidmann's walking speed (m/s) at ``density`` (/m², > 0); 0 at and beyond the jam
    density."""
    rho = np.asarray(density, dtype=np.float64)
    if np.any(~(rho > 0)):
        raise ValueError(f"densities must be > 0, got {density!r}")
    return np.maximum(0.0, v_free * (1.0 - np.exp(-gamma * (1.0 / rho - 1.0 / rho_jam))))


@dataclass(frozen=True)
class Layout:
    """One corridor run's starting state: positions ``(n, 2)``, walking directions ``(n,)``
    (+1 or −1 along x), preferred speeds ``(n,)``, and the scenario that holds them."""

    positions: np.ndarray
    directions: np.ndarray
    v_prefs: np.ndarray
    scenario: Scenario


def _fill(density: float, x0: float, x1: float, rng: np.random.Generator) -> np.ndarray:
    """Centres on a jittered rectangular lattice filling ``[x0, x1] × width`` at ``density``."""
    lanes = max(1, round(WIDTH_M * math.sqrt(density)))
    dy = WIDTH_M / lanes
    columns = max(1, round(density * (x1 - x0) * WIDTH_M / lanes))
    dx = (x1 - x0) / columns
    if min(dx, dy) <= 2 * RADIUS_M:
        raise ValueError(f"density {density} /m² does not fit humans of radius {RADIUS_M} m on a"
                         f" lattice ({dx:.3f} × {dy:.3f} m cells)")
    jx, jy = 0.45 * (dx - 2 * RADIUS_M), 0.45 * (dy - 2 * RADIUS_M)
    gx, gy = np.meshgrid(x0 + dx * (np.arange(columns) + 0.5),
                         -WIDTH_M / 2 + dy * (np.arange(lanes) + 0.5), indexing="ij")
    pos = np.column_stack([gx.ravel(), gy.ravel()])
    pos += rng.uniform(-1.0, 1.0, pos.shape) * (jx, jy)
    return pos


def corridor_flow(density: float, flow: str = "one-way", seed: int = 0,
                  time_limit_s: float = TIME_LIMIT_S) -> Layout:
    """The corridor at nominal ``density`` (/m², 0.25 to 4.5) with ``flow`` ``"one-way"`` or
    ``"two-way"``, its draws from ``seed``; see the module docstring."""
    if flow not in FLOWS:
        raise ValueError(f"flow must be one of {', '.join(FLOWS)}, got {flow!r}")
    if isinstance(density, bool) or not isinstance(density, (int, float)) \
            or not 0.25 <= density <= 4.5:
        raise ValueError(f"density must be a number from 0.25 to 4.5 /m², got {density!r}")
    rng = np.random.default_rng(seed)
    reach = FREE_SPEED_RANGE_MPS[1] * time_limit_s
    half = AREA_LENGTH_M / 2
    x0, x1 = (-(half + reach), half + 2.0) if flow == "one-way" else (-(half + reach), half + reach)
    pos = _fill(float(density), x0, x1, rng)
    n = len(pos)
    directions = (np.ones(n) if flow == "one-way"
                  else np.where(rng.random(n) < 0.5, 1.0, -1.0))
    v_prefs = np.clip(rng.normal(V_FREE_MPS, FREE_SPEED_SD_MPS, n), *FREE_SPEED_RANGE_MPS)
    end = max(abs(x0), abs(x1)) + reach + 10.0
    groups = tuple(HumanGroup(count=1, spawn="square", radius_m=RADIUS_M,
                              v_pref_mps=float(round(v, 6)), square_width_m=2 * end,
                              square_height_m=WIDTH_M - 2 * RADIUS_M - 0.01)
                   for v in v_prefs)
    walls = (Obstacle(((-end - 5, WIDTH_M / 2), (end + 5, WIDTH_M / 2))),
             Obstacle(((-end - 5, -WIDTH_M / 2), (end + 5, -WIDTH_M / 2))))
    scenario = Scenario(
        name=f"corridor-flow-{flow}-{density:g}", description=(
            f"Fundamental-diagram corridor: {WIDTH_M} m wide, {n} humans at {density:g} /m²,"
            f" {flow} flow"),
        time_step_s=TIME_STEP_S, time_limit_s=float(time_limit_s),
        robot=RobotSpec(radius_m=0.3, v_pref_mps=1.0, start=PARKED_ROBOT,
                        goal=(PARKED_ROBOT[0], PARKED_ROBOT[1] + 10.0), heading_rad=0.0,
                        kinematics="velocity", visible=False),
        humans=groups, crowd=CrowdSpecData(non_stop=False, spawn_clearance_m=0.0),
        reward=RewardSpec(), obstacles=walls)
    scenario = load_scenario(scenario, name=scenario.name)     # validated like a file
    v_prefs = np.array([g.v_pref_mps for g in scenario.humans])
    return Layout(pos, directions, v_prefs, scenario)


def run(crowd: Any, layout: Layout) -> np.ndarray:
    """Walk ``crowd`` (anything :func:`crowdnav_mz.policies.make` accepts) through ``layout``;
    the human positions of every frame, ``(steps + 1, n, 2)``."""
    from crowdnav_mz import policies

    env = CrowdNavParallelEnv(layout.scenario, split="test", episode_end="time_limit")
    model = policies.make(crowd)
    if hasattr(model, "bind"):
        model.bind(env.crowd_spec())
    env.reset(seed=0)
    model.reset(0)
    start_v = np.column_stack([layout.directions * layout.v_prefs, np.zeros(len(layout.v_prefs))])
    env.set_state(robot_position=PARKED_ROBOT, robot_velocity=(0.0, 0.0),
                  human_positions=layout.positions, human_velocities=start_v)
    frames = [env.world.position[1:].copy()]
    still = np.zeros(2, dtype=np.float32)
    while env.agents:
        here = env.world.position[1:]
        env.set_state(human_goals=np.column_stack([here[:, 0] + layout.directions * GOAL_AHEAD_M,
                                                   here[:, 1]]))
        v = np.asarray(model.act(env.human_obs_array), dtype=np.float64)
        actions = {a: v[i].astype(np.float32) for i, a in enumerate(env.human_agents)
                   if a in env.agents}
        if "robot_0" in env.agents:
            actions["robot_0"] = still
        env.step(actions)
        frames.append(env.world.position[1:].copy())
    return np.stack(frames)


def area_density(frames: np.ndarray, x_range: tuple[float, float], width_m: float) -> np.ndarray:
    """Per frame of ``frames`` ``(T, n, 2)``: centres with ``x0 <= x < x1`` divided by the area
    ``(x1 − x0) · width_m`` (/m²)."""
    x0, x1 = x_range
    if not (x1 > x0 and width_m > 0):
        raise ValueError(f"the measurement area must have x1 > x0 and width > 0, got"
                         f" {x_range!r} and {width_m!r}")
    inside = (frames[..., 0] >= x0) & (frames[..., 0] < x1)
    return inside.sum(axis=1) / ((x1 - x0) * width_m)


def area_speed(frames: np.ndarray, directions: np.ndarray, dt: float,
               x_range: tuple[float, float]) -> np.ndarray:
    """Per frame ``t < T − 1``: the mean over the humans inside the area at ``t`` of their
    velocity over the next step along their walking direction, ``d_i (x_i(t+1) − x_i(t)) / dt``
    (m/s); NaN for a frame with nobody inside."""
    x0, x1 = x_range
    inside = (frames[:-1, :, 0] >= x0) & (frames[:-1, :, 0] < x1)
    v = directions[None, :] * (frames[1:, :, 0] - frames[:-1, :, 0]) / dt
    count = inside.sum(axis=1)
    with np.errstate(invalid="ignore"):
        return np.where(count > 0, (v * inside).sum(axis=1) / np.maximum(count, 1), np.nan)


def samples(frames: np.ndarray, layout: Layout, warm_up_s: float = WARM_UP_S) -> np.ndarray:
    """The ``(density, speed)`` samples ``(k, 2)`` of one run: every frame after the warm-up
    with somebody in the measurement area."""
    dt = layout.scenario.time_step_s
    area = (-AREA_LENGTH_M / 2, AREA_LENGTH_M / 2)
    rho = area_density(frames[:-1], area, WIDTH_M)
    speed = area_speed(frames, layout.directions, dt, area)
    keep = (np.arange(len(rho)) * dt >= warm_up_s) & np.isfinite(speed)
    return np.column_stack([rho[keep], speed[keep]])


def diagram(points: np.ndarray, edges: tuple[float, ...] = BIN_EDGES) -> list[dict[str, float]]:
    """Bin ``(density, speed)`` samples by density: per bin ``[lo, hi)`` (the last one closed)
    its sample count, mean density, mean speed, Weidmann's speed at the mean density and the
    difference (m/s); bins without samples are left out."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    out = []
    for k, (lo, hi) in enumerate(zip(edges[:-1], edges[1:])):
        last = k == len(edges) - 2
        sel = (points[:, 0] >= lo) & ((points[:, 0] <= hi) if last else (points[:, 0] < hi))
        if not sel.any():
            continue
        rho, speed = float(points[sel, 0].mean()), float(points[sel, 1].mean())
        ref = float(weidmann_speed(rho))
        out.append({"bin_lo": lo, "bin_hi": hi, "samples": int(sel.sum()), "density": rho,
                    "speed_mps": speed, "weidmann_mps": ref, "error_mps": speed - ref})
    return out


def measure(crowd: Any, densities: tuple[float, ...], flow: str = "one-way",
            seeds: tuple[int, ...] = (0,), time_limit_s: float = TIME_LIMIT_S) -> dict[str, Any]:
    """Run ``crowd`` at each nominal density and seed; the pooled samples and their
    :func:`diagram`."""
    points = []
    for density in densities:
        for seed in seeds:
            layout = corridor_flow(density, flow, seed, time_limit_s)
            points.append(samples(run(crowd, layout), layout))
    pts = np.vstack(points)
    return {"flow": flow, "densities": list(densities), "seeds": list(seeds),
            "samples": pts.tolist(), "bins": diagram(pts)}
