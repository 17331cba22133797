"""JuPedSim's pedestrian models as crowds of the suite: :class:`JuPedSimSpeedModel` (JuPedSim's
collision-free speed model), :class:`JuPedSimSocialForce` (JuPedSim's social-force model) and
:class:`JuPedSimAnticipationModel` (JuPedSim's anticipation velocity model), driving the humans
through the crowd-model protocol of :mod:`crowdnav_mz.policies.base`.

JuPedSim (https://www.jupedsim.org, LGPL-3.0) is an optional extra, tested with 1.4.2. Its wheel
declares PySide6 and VTK for its viewer, which nothing here needs; the lean install is::

    pip install shapely deprecated && pip install --no-deps jupedsim==1.4.2

Without it the suite works as before; building one of these models raises
:class:`JuPedSimNotInstalled` (an ``ImportError`` and a ``ValueError``) naming that command.

The models (JuPedSim's own code computes every step; nothing of them is re-implemented here)
-----------------------------------------------------------------------------------------------
* ``JuPedSimSpeedModel`` (``name = "jupedsim_cfsm"``): ``jupedsim.CollisionFreeSpeedModel``,
  Tordeux, Chraibi & Seyfried (2016), "Collision-free speed model for pedestrian dynamics". A
  pedestrian moves along the unit vector of its desired direction plus exponential repulsions
  from neighbours and walls, at ``min(max(s / T, 0), v0)``, ``s`` the free spacing ahead of it.
  Parameters, JuPedSim's defaults: ``strength_neighbor_repulsion=8.0``,
  ``range_neighbor_repulsion=0.1`` (m), ``strength_geometry_repulsion=5.0``,
  ``range_geometry_repulsion=0.02`` (m) (the model's), ``time_gap=1.0`` (s, ``T``, per agent;
  JuPedSim accepts 0.1 to 10).
* ``JuPedSimSpeedModelWeidmann`` (``name = "jupedsim_cfsm_weidmann"``): the same model with
  ``time_gap=0.7`` and ``range_neighbor_repulsion=0.15``, calibrated against Weidmann's
  fundamental diagram in one-way flow (its docstring says how).
* ``JuPedSimSocialForce`` (``name = "jupedsim_sfm"``): ``jupedsim.SocialForceModel``, Helbing,
  Farkas & Vicsek (2000), "Simulating dynamical features of escape panic": relaxation to the
  desired velocity over ``reaction_time``, exponential repulsion ``A exp((r_ij − d) / B)`` from
  neighbours and walls, body force and sliding friction on contact, integrated with the
  velocity as state. Parameters, JuPedSim's defaults: ``body_force=120000`` (kg/s², ``k``),
  ``friction=240000`` (kg/(m s), ``κ``) (the model's); ``mass=80`` (kg), ``reaction_time=0.5``
  (s, ``τ``), ``agent_scale=2000`` (N, ``A`` for neighbours), ``obstacle_scale=2000`` (N, ``A``
  for walls), ``force_distance=0.08`` (m, ``B``) (per agent).
* ``JuPedSimAnticipationModel`` (``name = "jupedsim_avm"``):
  ``jupedsim.AnticipationVelocityModel``, Xu, Chraibi & Seyfried (2021), "Anticipation in a
  velocity-based model for pedestrian dynamics". A pedestrian's direction is its desired
  direction plus sideways pushes from the neighbours it perceives (ahead along its desired
  direction or its orientation), each ``strength_neighbor_repulsion`` times an exponential
  (range ``range_neighbor_repulsion``) of the gap left once their approach over
  ``anticipation_time`` is taken off, sent to the side away from where the neighbour will be
  after its ``anticipation_time`` (a tie, that place within 1 mm of the line ahead, goes to a
  side drawn from JuPedSim's generator); its orientation turns towards that direction over
  ``reaction_time``; near the nearest wall segment its direction keeps only the part along it,
  plus ``pushout_strength`` outwards, within ``wall_buffer_distance`` plus its radius (heading
  for the wall from up to twice that, the part across it shrinks gradually); it walks along its
  orientation at the speed model's ``min(max(s / T, 0), v0)``. Its state: each agent's
  orientation and velocity. Parameters, JuPedSim's defaults (and the ranges JuPedSim accepts):
  ``pushout_strength=0.3`` and ``rng_seed=0`` (the generator's seed, an integer in [0, 2**64 −
  1]; JuPedSim's default is drawn at random when it is imported, here it is fixed so that runs
  repeat) (the model's); ``time_gap=1.06`` (s, ``T``, (0, 10]),
  ``strength_neighbor_repulsion=8.0`` ([0, 20]), ``range_neighbor_repulsion=0.1`` (m, (0, 5]),
  ``wall_buffer_distance=0.1`` (m, [0, 1]), ``anticipation_time=1.0`` (s, [0, 5]),
  ``reaction_time=0.3`` (s, (0, 1]) (per agent).

Each human's desired speed is its ``V_PREF`` column and its radius its ``RADIUS`` column (these
replace JuPedSim's per-agent defaults of 1.2 or 0.8 m/s and 0.2 or 0.3 m). Every parameter is
checked with :func:`~crowdnav_mz.policies.base.real_param`, and against JuPedSim's range where it
has one (a ``ValueError`` naming it; ``rng_seed`` as an integer), and ``params()`` returns them
with the adapter's own:

``dt_s=0.01``             JuPedSim's iteration step (its default); must divide the env's time
                          step (``ValueError`` otherwise, at ``bind`` or at construction with
                          ``time_step_s``): a 0.25 s step is 25 iterations
``area_margin_m=100.0``   size of the open floor around the scene (see Geometry)
``wall_thickness_m=0.02`` thickness given to wall segments (see Geometry)
``obstacles=None``        obstacles besides the scenario's (vertex lists; two vertices: a wall)
``time_step_s=None``      the env step, normally from ``bind(spec)``, which overrides it

Geometry
--------
JuPedSim walks agents in a walkable area: one polygon with holes. It is the square spanning the
scene — the origin and every obstacle vertex (``spec.obstacles``, which ``bind`` adds to
``obstacles``) — widened by ``area_margin_m`` on each side, minus the union of the obstacles.
The margin of 100 m is more than any human walks in an episode of the suite (its scenes lie
within 7 m of the origin, and 30 s at 1.3 m/s is 39 m); a larger area only makes creating a
simulation slower (measured: 0.5 ms at 100 m, 4 ms at 1000 m, 67 ms at 10 km), which happens
once per world slot (below). A human whose centre lies outside the area, or inside an
obstacle, is a ``ValueError`` naming its row and position (and saying to raise
``area_margin_m`` when it is beyond the square); so is a goal there, since JuPedSim only steers
towards points of its walkable area.

A polygon obstacle is its own shape. A wall (two vertices) has no area, and a hole in JuPedSim's
area needs one: it becomes a strip ``wall_thickness_m`` = 2 cm thick centred on the segment,
with square ends reaching 1 cm past its end points. Thin, so that the wall's faces move only
1 cm towards the humans (the 3 m corridor becomes 2.98 m, for humans 0.6 m wide); a real strip
of area for JuPedSim's triangulation and its inside tests. The strip contains the segment, so a
human that JuPedSim keeps off the strip is off the wall for the env as well (the env's wall test
is the centre's distance to the segment). Obstacles that cut the area into separate parts (a
closed room) give each part its own JuPedSim simulation; a human and its goal must lie in the
same part.

Goals are JuPedSim waypoint stages (one per goal, the only stage of its journey), so JuPedSim's
routing walks a human round an obstacle between it and its goal, as JuPedSim does, wherever
an obstacle can block the way (a part with holes or a non-convex outline); on a convex part (an
open floor) a direct-steering target at the goal does the same with nothing to route. Goals can
change from step to step (non-stop humans): each step uses the goals of its observation.

The robot and the humans that have left
---------------------------------------
Rows are driven agents: JuPedSim moves them and their motion is the result. Every filled
neighbour slot that is not one of the rows is a *held* agent, at its observed position with its
observed radius, with desired speed 0 and its own position as target, and with its observed
velocity as the social-force model's velocity state (the speed model keeps none; the
anticipation model's held agent faces along its observed velocity and has velocity 0, as a
standing agent of that model does); its motion during the step is discarded. That is how a
visible robot (``N_IS_ROBOT = 1``) appears to the pedestrians — as a standing JuPedSim agent
that they avoid as they avoid each other — and so do humans that have left the crowd's env
(standing at their goals, still in the others' slots). An invisible robot fills no slot, and the
pedestrians do not see it. A held agent whose centre is outside the walkable area (inside an
obstacle) cannot be placed and is left out. Rows whose radius is 0 (the all-zero rows of humans
that have left a vector env) are not simulated and get velocity 0.

Time stepping
-------------
Per env step of ``T`` (``spec.time_step_s``) JuPedSim iterates ``T / dt_s`` times (the
anticipation model after one more that sets up its state, see below), and the commanded
velocity is ``(position after − position before) / T``, so the env's integration ``p += v·T``
puts each human where JuPedSim put it (to the float32 rounding of the observed positions, about
1e-7 m; tested).

The speed limit. JuPedSim lets the social-force model's speed exceed the desired speed (the
forces add to the drive), while the env limits every human's speed to ``V_PREF``. Limiting only
a step's result would leave a pushed human short of the place its neighbours' motion was
computed against, so that they walk into it: in a one-way crowd at 2–4 /m² (the
fundamental-diagram corridor, :mod:`crowdnav_mz.fundamental`) overlaps of 0.1–0.2 m within a
few steps, where JuPedSim's explicit integration at ``dt_s = 0.01`` diverges (the contact
friction's ``κ (r − d) dt / m`` exceeds 1 beyond a few cm of overlap) and flings humans through
walls and out of the walkable area (JuPedSim's ``RuntimeError: Point (...) is outside of
accessible area``; tested). So the social-force model's limit is applied inside the simulation,
as the maximal speed of Helbing & Molnár's (1995) social-force model: after every iteration a
driven agent's velocity longer than its ``V_PREF`` is scaled down to it, and its neighbours'
next iteration reacts to that motion. An iteration moves the agent with its velocity before the
scaling, so a step can still exceed ``V_PREF`` by up to one iteration's acceleration; ``act``
scales such a velocity down to ``V_PREF`` (the env refuses a velocity outside its action box),
so that step ends that little short of JuPedSim's position. Runs that stay below the limit are
unchanged; the speed and anticipation models never exceed their desired speed.

Rows and worlds: the scene rebuilt from each observation
--------------------------------------------------------
Every ``act`` builds the JuPedSim scene of each world from the observation alone and simulates
one env step of it. The rows are split into worlds by their neighbour slots: each row lists
every other agent of its world (``K = n_humans`` slots: every other human, and the robot when
visible), and a slot whose position, velocity and radius equal a row's own (to 1e-4) is that
row's human (a compiled scan over the rows sorted by x). So any stacking works — one world
(``m = n_humans``), ``K`` worlds stacked world-major (``m = K·n_humans``, batched evaluation),
subsets of humans in any order (the crowd's env passes only those still walking), identical
worlds (computed once) — and each world gets what it gets alone, to the bit (tested, the batched
world against ParallelEnvs). Rows that cannot be split consistently (a row that does not list
the same agents as the rest of its world, two different rows at the same position) are a
``ValueError`` saying so.

Rebuilding loses nothing of the models. The speed model has no state but positions (its
orientation only serves when its direction vector is exactly zero); the social-force model's
state is position and velocity, and the velocity is carried: after each step the model remembers
each human's instantaneous end velocity, keyed by the state the next observation will show (its
new position and its commanded velocity), and a row that shows that state (to 1e-4 m and m/s)
starts from it; any other row starts from its ``VX, VY`` columns (a new episode, a velocity the
env changed: a stop at a renewed goal); the anticipation model's orientation and velocity are
carried alike (The anticipation model's state). The memory holds the last two ``act`` calls,
which covers the suite's one call per env step (and a repeated call); ``reset`` keeps it, since
it is found by state (humans at rest at their spawns match nothing), so a batched evaluation,
which resets the model whenever one of its worlds starts an episode, gives each world what it
gets alone. Tested: with float64 observations a run rebuilt every step for 20 s equals one
JuPedSim simulation kept across the steps, to 1e-9 m, for the speed and social-force models
(humans passing and crossing, walls, no speed limit reached); the social-force model seeded from
``VX, VY`` instead (each step's mean velocity) falls 1.8 m behind it by slower acceleration.
With the env's float32 observations each step is still JuPedSim's step from the observed state,
but over many steps the 1e-7 m rounding, like any perturbation, grows where the models branch
(the speed model's spacing test, the to-and-fro at a goal, symmetric jams): measured over 15 s,
1e-7 m (speed model) and 6e-6 m (social force) in the passing and crossing scenes of the tests
(tested to 1e-4 m; 3 mm by 20 s, once they stand at their goals), 1–2 cm in other small scenes
(the to-and-fro at a goal), up to 0.1 m for the speed model in ``complex``'s ten-human crossing;
and the social-force model's runs part from a kept simulation (which has no speed limit)
wherever the speed limit applies (by metres within 15 s in ``complex``, measured when the limit
applied to each step's result only).

The anticipation model's state
------------------------------
Its state is each agent's orientation (the walking direction, which turns towards the computed
direction over ``reaction_time``, and the half-plane ahead in which it perceives neighbours) and
its velocity (which its neighbours anticipate), and JuPedSim 1.4.2 cannot give either to an
agent: a new agent has both zero, and neither can be passed or set. So every step starts with
one *setting-up* iteration, JuPedSim's own update, that makes them: every agent is added with a
radius of 4e-7 m, neighbour repulsion 0, wall buffer 0 and a time gap of 1e-9 s, so that only
its aim steers it and nothing ahead slows it. A driven agent with a velocity ``v`` and
orientation ``o`` starts one iteration back, at ``p − o·|v|·dt_s``, aiming along ``o`` at
desired speed ``|v|``: the iteration brings it to ``p`` (to about 1e-16 m; measured) with
orientation ``o`` and velocity ``o·|v|`` (the model writes its new direction as the orientation
and direction × speed as the velocity, which are therefore parallel). Every other agent (one
with no velocity to carry, a held agent, or a start that would not lie clear of the boundary or
of another agent's start) stands at its place at desired speed 0, aiming along its orientation
(or at itself: the orientation stays zero), and does not move at all. Then each agent gets its
radius, parameters, desired speed and target or route back, and the step's ``T / dt_s``
iterations run. What is carried, as the social-force model's velocity is: JuPedSim's orientation
at the end of the step and the velocity of its last iteration (its displacement over ``dt_s``);
a row without a carried state starts oriented along its observed velocity, with that velocity
(at rest: JuPedSim's new agent). Tested: with float64 observations a run rebuilt every step for
20 s equals one kept JuPedSim simulation to 1e-9 m (measured 2e-13 m: two humans passing and one
along a wall, by a box; 4e-13 m for the social-force scene's four crossing humans, who jam at
the centre, in JuPedSim's own run as well); 8e-7 m from float32 observations over 15 s. Started
every step from the observed velocity instead, the runs part from it by 0.09 m and 4.4 m. The
1e-16 m is not nothing where the model branches on the last bit: a human standing at its goal
swings its desired direction and with it the half-plane in which it perceives a neighbour, so in
a scene whose goals lie 1.7 m apart the rebuilt run parts from the kept one by 2e-6 m once all
stand at their goals, and by 2 cm by 20 s (the tests' scene keeps its goals out of JuPedSim's
3 m neighbourhood of each other).

The ties. JuPedSim's generator (``rng_seed``) belongs to the simulation and advances with every
tie, and with every neighbour of a standing agent (whose desired direction is zero, which counts
as a tie; its side is then of no consequence). A reused simulation would make a step depend on
the steps that simulation ran before — the world's place in the call, the earlier episodes — and
not on the observation alone. So the anticipation model builds a new simulation for every world
of every step, which starts the generator from ``rng_seed``: a step is a function of its
observation (and ``rng_seed``), so that stacked worlds, subsets and worker processes agree
(tested), and a tie that lasts over steps goes the same way each step. A kept simulation draws
on; where a tie falls the two part (measured: 0.2 m in a head-on meeting near a box, where two
kept simulations seeded differently part by 1.3 m). The new simulation is built from JuPedSim's
native geometry and model, made once per part, in about 0.1 ms, where ``jupedsim.Simulation``
takes 0.4–0.7 ms (it converts the polygon anew); for that it sets ``jupedsim.Simulation``'s
private ``_obj`` and ``_writer`` (1.4.2's; its runs equal ``jupedsim.Simulation``'s, to the bit).

Why rebuild rather than keep one simulation per world, with a consistency check: keeping one
needs a row-to-agent map that survives subsets, resets and batches, and a rebuild anyway
whenever the env intervenes (renewed goals stop humans, speed limits); JuPedSim cannot move an
agent, so the robot would be removed and added every step all the same. It would save the adding
and the bookkeeping, not JuPedSim's iterations. Measured per env step at 10 humans (``complex``,
this 2-core machine while two training runs used it): ``act`` 0.52–0.64 ms (speed model) and
0.71 ms (social force) in the ParallelEnv, of which JuPedSim's 25 iterations take 0.18–0.25 ms
and adding the 10 agents 0.11–0.23 ms; 0.81 ms and 1.10 ms in ``benchmarks/crowd_quality.py``
(the crowd's env, up to 10 humans; ORCA there: 9 µs). The anticipation model, measured later
under heavier load: 0.9–1.4 ms in the ParallelEnv (speed model in the same runs 0.50–0.76 ms,
social force 0.94–1.35 ms) and 1.0–1.35 ms in ``crowd_quality.py`` over 200 episodes (two runs;
2.0 ms in a 50-episode run in which the speed model took 0.65 ms and social force 1.03 ms); its
extra is the new simulation (about 0.15 ms with its stages), the setting-up iteration and giving
each agent its parameters back. A kept simulation would cost about the iterations and the
reading, roughly 0.3 ms. Creating a new ``Simulation`` each step would add 0.3–0.7 ms, so the
simulations are reused instead: one per part of the walkable area and per world of a call (by
its place in the call), emptied after each step (its agents marked for removal and one empty
iteration, 8 µs), so every step starts from an empty simulation. A simulation that has gathered
64 waypoint stages (JuPedSim cannot remove one, and each costs every iteration a little) is
replaced by a new one (the anticipation model instead builds a new simulation every step, see
The ties). At 64 worlds of 5 humans (``doorway``, the batched world) ``act`` takes 43 ms (speed
model) and 57 ms (social force) a step, 0.7–0.9 ms a world. These social-force figures predate
the speed limit's check after every iteration (Time stepping), which adds about a quarter:
1.14 → 1.42 ms per ``act`` on the same 60 ``complex`` observations. Measured later (under heavier
load) with the anticipation model: 49 ms (speed model), 64 ms (social force), 88 ms
(anticipation model), 1.4 ms a world.

What is faithful to JuPedSim and what is not
--------------------------------------------
Faithful: the models' equations, parameters and integration are JuPedSim's own code, run with its
``dt``; walls and polygons are JuPedSim geometry, and its routing takes humans to their goals;
a run over many env steps is one JuPedSim simulation (tested, to 1e-9 m from float64
observations). Not faithful, by the suite's contract or JuPedSim's limits:

* the robot (and a left human) is a held JuPedSim agent: the pedestrians see it where it stands
  at the start of the step, not moving with its velocity during the step (the speed model
  ignores neighbours' velocities anyway; the social-force model uses the held agent's velocity
  in its contact friction only; the anticipation model, which anticipates its neighbours'
  motion, anticipates none of it: it faces along its velocity, at velocity 0);
* JuPedSim refuses to add overlapping agents or agents too close to a wall (rules for starting
  a simulation, not part of the models). The env allows both (ORCA or a robot can cause them),
  so such agents are added with a smaller radius (the anticipation model's with its setting-up
  radius) and given their true radius straight after, before the first iteration: the
  simulation then holds the real, overlapping state, which the models resolve (tested: the
  speed and social-force models push an overlap apart within the step, the anticipation model,
  5 cm off head-on, within two; exactly head-on JuPedSim 1.4.2's anticipation model holds an
  overlapping pair still, its speed being the spacing ahead over the time gap);
* at its goal a pedestrian keeps stepping to and fro within one iteration's length (1 cm, the
  speed and anticipation models) or overshoots and settles (social force); a human of the suite
  counts as arrived within its radius;
* the anticipation model's state is made by one more JuPedSim iteration per step (The
  anticipation model's state), and its ties are drawn from a generator started from
  ``rng_seed`` every step rather than one drawing on (The ties);
* the social-force model's velocities are limited to ``V_PREF`` after every iteration (the env's
  speed limit, see Time stepping), which JuPedSim's model does not have;
* the observations are float32 (see above).

In counterflow through ``doorway``'s 1.4 m door about 15 % of the speed and social-force
models' humans jam and do not reach their goals within the time limit (of ORCA's, 58 %;
``benchmarks/crowd_quality.py``): the models' behaviour, not the adapter's. JuPedSim 1.4.2's
anticipation model jams there almost entirely: 5.5 % of its humans reach their goals (200
episodes; JuPedSim's own simulation of the same episodes alike: 0.08 on the first 10, as the
adapter's, tested). Its walls turn a pedestrian only away from the nearest wall segment, so it
cuts convex corners (a door post, a wall's end): 22 % of its humans in ``doorway`` touch a
post, by up to 0.24 m, the centres staying out (a lone human round a door post in JuPedSim's
own run: 0.16 m); in ``corridor``, along straight walls, none touch one. JuPedSim's development
version changes both (pull request #1516: simpler wall handling, and a creep speed against such
freezes).

The models are deterministic: ``reset(seed)`` only reseeds the unused generator (the
anticipation model's ties come from JuPedSim's generator, started from ``rng_seed`` every
step). A model pickles without its JuPedSim simulations (for ``--workers``), which it rebuilds
on first use.
"""

from __future__ import annotations

import math
import operator
from collections import deque
from typing import Any

import numba as nb
import numpy as np

from crowdnav_mz.spaces import (GX, GY, N_DX, N_DY, N_IS_ROBOT, N_MASK, N_RADIUS, N_VX, N_VY,
                                NEIGHBOR_DIM, PX, PY, RADIUS, SELF_DIM, V_PREF, VX, VY, CrowdSpec)

from .base import HumanPolicy, real_param

__all__ = ["JUPEDSIM_VERSION", "LEAN_INSTALL", "JuPedSimAnticipationModel", "JuPedSimNotInstalled",
           "JuPedSimSocialForce", "JuPedSimSpeedModel", "import_jupedsim"]

JUPEDSIM_VERSION = "1.4.2"
"""The JuPedSim release these models were written and tested against."""
LEAN_INSTALL = ('pip install "shapely~=2.0" "deprecated~=1.2.18" && pip install --no-deps'
                f" jupedsim=={JUPEDSIM_VERSION}")
"""JuPedSim without its viewer's PySide6 and VTK: its other requirements as its wheel pins them
(numpy~=2.2 is the suite's own), then itself without dependencies."""

_MATCH_TOL = 1e-4
"""Largest difference (m, m/s; each of position, velocity, radius) at which a neighbour slot is
taken to hold the human of a row (float32 observations agree to about 1e-7)."""
_CARRY_TOL = 1e-4
"""The same for a row showing the state a carried state (the social-force model's velocity, the
anticipation model's orientation and velocity) was stored for."""
_CARRY_CALLS = 2
"""How many ``act`` calls' end states are remembered."""
_MAX_ADD_RADIUS_M = 1.99
"""Largest radius passed to ``add_agent`` (the speed model accepts radii in (0, 2] m); a larger
one is set on the agent right after."""
_MIN_GAP_M = 1e-6
"""Centres closer than this to each other or to the walkable area's boundary cannot be placed."""
_MAX_WAYPOINTS = 64
"""Waypoint stages a simulation may gather (one per goal) before it is replaced by a new one:
JuPedSim cannot remove a stage, and each one costs every iteration a little (measured: 100
stages +0.4 ms per 25 iterations, 1000 +1.6 ms)."""
_WAYPOINT_DISTANCE_M = 0.1
"""A waypoint stage's arrival distance (the only stage of its journey: arriving changes nothing)."""
_SETUP_RADIUS_M = 0.4 * _MIN_GAP_M
"""Every agent's radius in the anticipation model's setting-up iteration: JuPedSim accepts centres
``_MIN_GAP_M`` apart and off the boundary, and no neighbour or wall is within reach of it."""
_SETUP_TIME_GAP_S = 1e-9
"""The time gap in the setting-up iteration: no spacing ahead (at least ``_MIN_GAP_M`` minus two
setting-up radii) slows an agent below its speed."""
_AVM_MAX_SPEED_MPS = 10.0
"""The largest desired speed JuPedSim's anticipation model accepts when adding an agent."""


class JuPedSimNotInstalled(ImportError, ValueError):
    """JuPedSim (an optional extra) is not installed; the message gives the lean install command.
    An ``ImportError``, and a ``ValueError`` so that the commands report it in one line."""


def import_jupedsim(model: str = "a JuPedSim crowd") -> tuple[Any, Any]:
    """``(jupedsim, shapely)``, or :class:`JuPedSimNotInstalled` naming :data:`LEAN_INSTALL`."""
    try:
        import jupedsim
        import shapely
    except ImportError as exc:
        raise JuPedSimNotInstalled(
            f"{model} needs JuPedSim, an optional extra that is not installed ({exc}); install it"
            f" without its viewer's PySide6 and VTK: {LEAN_INSTALL}") from exc
    return jupedsim, shapely


class _Part:
    """One connected part of the walkable area, and the JuPedSim simulations reused for it (one
    per world of an ``act`` call, by the world's place in the call)."""

    def __init__(self, polygon: Any, shapely: Any) -> None:
        self.polygon = polygon
        shapely.prepare(polygon)
        rings = [np.asarray(polygon.exterior.coords)]
        rings += [np.asarray(r.coords) for r in polygon.interiors]
        self.edges = np.vstack([np.hstack([c[:-1], c[1:]]) for c in rings])
        self.routed = (bool(polygon.interiors)
                       or polygon.convex_hull.area > polygon.area * (1 + 1e-12))
        """Whether a straight line can leave the part (holes, or a non-convex outline): then
        humans walk to their goals along JuPedSim's routes (waypoint stages)."""
        self.sims: list[_Sim | None] = []
        self.native: Any = None
        """JuPedSim's native geometry and model for simulations built afresh every step (the
        anticipation model), made on first use."""

    def contains(self, shapely: Any, xy: np.ndarray) -> np.ndarray:
        return shapely.contains_xy(self.polygon, xy[:, 0], xy[:, 1])


class _Sim:
    """A JuPedSim simulation of one part, empty between uses: a direct-steering journey (held
    agents, and humans where no route is needed) and a waypoint stage per goal seen."""

    def __init__(self, jps: Any, model: Any, polygon: Any, dt: float, sim: Any = None) -> None:
        self.jps = jps
        self.sim = jps.Simulation(model=model, geometry=polygon, dt=dt) if sim is None else sim
        self.steer_stage = self.sim.add_direct_steering_stage()
        self.steer_journey = self.sim.add_journey(jps.JourneyDescription([self.steer_stage]))
        self.waypoints: dict[tuple[float, float], tuple[int, int]] = {}

    def waypoint(self, goal: tuple[float, float]) -> tuple[int, int]:
        """``(journey, stage)`` of the single-waypoint journey to ``goal``."""
        got = self.waypoints.get(goal)
        if got is None:
            stage = self.sim.add_waypoint_stage(goal, _WAYPOINT_DISTANCE_M)
            journey = self.sim.add_journey(self.jps.JourneyDescription([stage]))
            got = self.waypoints[goal] = (journey, stage)
        return got


@nb.njit(cache=True)
def _within(a, b, tol):
    for c in range(a.shape[0]):
        if abs(a[c] - b[c]) > tol:
            return False
    return True


@nb.njit(cache=True)
def _group_rows(own, slot_feat, human, filled, tol):
    """The kernel of :func:`_split_worlds`: rows sorted by x, slots matched by a scan within
    ``tol`` of their x. Returns ``(rep, match, world, n_worlds, error, a, b)``: the row each row
    duplicates, the (representative) row of each slot's human or -1, each distinct row's world
    (-1 for duplicates), and an error code (0 none; 1 rows ``a`` and ``b`` coincide but differ;
    2 row ``a`` does not list the agents of the world of row ``b``)."""
    u, K = human.shape
    feat = np.empty((u, 5))
    feat[:, 0], feat[:, 1], feat[:, 2] = own[:, PX], own[:, PY], own[:, VX]
    feat[:, 3], feat[:, 4] = own[:, VY], own[:, RADIUS]
    order = np.argsort(feat[:, 0], kind="mergesort")
    xs = feat[order, 0]
    rep = np.arange(u)
    match = np.full((u, K), -1, dtype=np.int64)
    world = np.full(u, -1, dtype=np.int64)
    for a_ in range(u):
        for b_ in range(a_ + 1, u):
            if xs[b_] - xs[a_] > tol:
                break
            lo, hi = min(order[a_], order[b_]), max(order[a_], order[b_])
            if _within(feat[lo], feat[hi], tol):
                for c in range(own.shape[1]):
                    if own[lo, c] != own[hi, c]:
                        return rep, match, world, 0, 1, lo, hi
                rep[hi] = min(rep[hi], lo)
    for r in range(u):
        for k in range(K):
            if not human[r, k]:
                continue
            x = slot_feat[r, k, 0]
            best, best_d = -1, tol
            for b_ in range(np.searchsorted(xs, x - tol), u):
                if xs[b_] > x + tol:
                    break
                j = order[b_]
                d = 0.0
                for c in range(5):
                    d = max(d, abs(slot_feat[r, k, c] - feat[j, c]))
                if d <= best_d:
                    best, best_d = j, d
            if best >= 0:
                match[r, k] = rep[best]
    in_world = np.zeros(u, dtype=np.bool_)
    stamp = np.full(u, -1, dtype=np.int64)
    members = np.empty(u, dtype=np.int64)
    n_worlds = 0
    for i in range(u):
        if rep[i] != i or world[i] >= 0:
            continue
        nm = 1
        members[0] = i
        in_world[i] = True
        held = 0
        for k in range(K):
            j = match[i, k]
            if j >= 0 and j != i and not in_world[j]:
                members[nm] = j
                nm += 1
                in_world[j] = True
            elif j < 0 and filled[i, k]:
                held += 1
        for a_ in range(nm):
            j = members[a_]
            if world[j] >= 0:
                return rep, match, world, n_worlds, 2, j, i
            seen, held_j = 0, 0
            for k in range(K):
                x = match[j, k]
                if x >= 0 and x != j:
                    if not in_world[x]:
                        return rep, match, world, n_worlds, 2, j, i
                    if stamp[x] != j:
                        stamp[x] = j
                        seen += 1
                elif x < 0 and filled[j, k]:
                    held_j += 1
            if seen != nm - 1 or held_j != held:
                return rep, match, world, n_worlds, 2, j, i
            world[j] = n_worlds
        for a_ in range(nm):
            in_world[members[a_]] = False
        n_worlds += 1
    return rep, match, world, n_worlds, 0, -1, -1


def _split_worlds(obs: np.ndarray, rows: np.ndarray, label: str):
    """Split the rows ``rows`` of ``obs`` into worlds (module docstring, "Rows and worlds").

    Returns ``(worlds, rep)``: ``worlds`` a list of ``(members, held)`` — ``members`` the row
    indices of the world's distinct humans in ascending order, ``held`` ``(h, 5)`` float64 rows
    ``x, y, vx, vy, radius`` of the filled slots that are none of the rows (the robot, humans
    that left) — and ``rep`` the position in ``rows`` of the row each row duplicates (its own
    when distinct)."""
    own = np.ascontiguousarray(obs[rows])
    u = len(rows)
    n_slots = (obs.shape[1] - SELF_DIM) // NEIGHBOR_DIM
    nb_ = own[:, SELF_DIM:].reshape(u, n_slots, NEIGHBOR_DIM)
    filled = nb_[:, :, N_MASK] > 0.5
    slot_feat = np.concatenate([own[:, None, [PX, PY]] + nb_[:, :, [N_DX, N_DY]],
                                nb_[:, :, [N_VX, N_VY, N_RADIUS]]], axis=2)
    human = filled & (nb_[:, :, N_IS_ROBOT] < 0.5)
    rep, match, world, n_worlds, error, a, b = _group_rows(own, slot_feat, human, filled,
                                                           _MATCH_TOL)
    if error == 1:
        raise ValueError(
            f"{label}: rows {rows[a]} and {rows[b]} show humans at the same position, velocity and"
            f" radius ({own[a, PX]:.4f}, {own[a, PY]:.4f}) with different goals or neighbours: the"
            " rows cannot be split into worlds")
    if error == 2:
        raise ValueError(
            f"{label}: cannot split the observation rows into worlds: row {rows[a]} does not list"
            f" the same agents in its neighbour slots as row {rows[b]}, a row of its world (every"
            " row must list every other agent of its world, as the suite's envs give them with"
            " K = n_humans slots; stack whole worlds, or subsets of their humans)")
    held_slot = filled & (match < 0)
    order = np.argsort(world, kind="stable")
    starts = np.searchsorted(world[order], np.arange(n_worlds + 1))
    worlds = []
    for w in range(n_worlds):
        members = order[starts[w]:starts[w + 1]]
        first = members[0]
        worlds.append((rows[members], slot_feat[first][held_slot[first]]))
    return worlds, rep


@nb.njit(cache=True)
def _wall_distances(xy, edges):
    """Distance of each point to the nearest of the boundary edges (rows ``x1, y1, x2, y2``)."""
    n = xy.shape[0]
    wall = np.full(n, np.inf)
    for k in range(n):
        for e in range(edges.shape[0]):
            ax, ay = edges[e, 0], edges[e, 1]
            ex, ey = edges[e, 2] - ax, edges[e, 3] - ay
            len2 = ex * ex + ey * ey
            t = 0.0
            if len2 > 0.0:
                t = min(1.0, max(0.0, ((xy[k, 0] - ax) * ex + (xy[k, 1] - ay) * ey) / len2))
            wall[k] = min(wall[k], math.hypot(xy[k, 0] - ax - t * ex, xy[k, 1] - ay - t * ey))
    return wall


@nb.njit(cache=True)
def _radii_to_add(xy, radius, n_driven, edges, min_gap, max_radius):
    """Radii to add the agents with (JuPedSim's rules for adding, module docstring: below half
    the distance to an agent they would touch, below the distance to the nearest boundary edge,
    at most ``max_radius``) and which held agents (``n_driven`` on) can be placed at all.
    Returns ``(add, keep, error, a, b)``: error 1 when driven agents ``a`` and ``b`` coincide,
    2 when driven agent ``a`` is on the boundary."""
    n = xy.shape[0]
    wall = _wall_distances(xy, edges)
    keep = np.ones(n, dtype=np.bool_)
    add = radius.copy()
    for a in range(n_driven):
        if wall[a] < min_gap:
            return add, keep, 2, a, -1
        for b in range(a):
            if math.hypot(xy[a, 0] - xy[b, 0], xy[a, 1] - xy[b, 1]) < min_gap:
                return add, keep, 1, b, a
    for k in range(n_driven, n):             # a held agent on the boundary or on another: out
        if wall[k] < min_gap:
            keep[k] = False
            continue
        for j in range(k):
            if keep[j] and math.hypot(xy[k, 0] - xy[j, 0], xy[k, 1] - xy[j, 1]) < min_gap:
                keep[k] = False
                break
    for a in range(n):
        if not keep[a]:
            continue
        for b in range(n):
            if b != a and keep[b]:
                d = math.hypot(xy[a, 0] - xy[b, 0], xy[a, 1] - xy[b, 1])
                if radius[a] + radius[b] >= d:
                    add[a] = min(add[a], 0.45 * d)
        if add[a] >= wall[a]:
            add[a] = 0.9 * wall[a]
        add[a] = min(add[a], max_radius)
    return add, keep, 0, -1, -1


@nb.njit(cache=True)
def _setting_up(xy, keep, state, n_driven, edges, dt, min_gap, max_speed):
    """Where the anticipation model's setting-up iteration (module docstring, "The anticipation
    model's state") starts each agent, the point it aims at, and its speed: ``state`` rows
    ``ox, oy, vx, vy`` (unit orientation or zero, velocity). A driven agent with a velocity
    starts one iteration's motion ``o·|v|·dt`` back, where that leaves it inside the walkable
    area, ``2·min_gap`` off its boundary and ``min_gap`` from every other start, and walks at
    ``|v|``; any other agent stands at its place (speed 0). Every agent with an orientation aims
    along it, at most 1 m and at most half its start's distance to the boundary (so the aim lies
    in the walkable area); one without aims at its start. Returns ``(start, aim, speed)``."""
    n = xy.shape[0]
    wall = _wall_distances(xy, edges)
    start = xy.copy()
    aim = xy.copy()
    speed = np.zeros(n)
    back = np.zeros(n, dtype=np.bool_)
    for k in range(min(n_driven, n)):
        s = math.hypot(state[k, 2], state[k, 3])
        oriented = state[k, 0] != 0.0 or state[k, 1] != 0.0
        if oriented and 0.0 < s <= max_speed and s * dt + 2.0 * min_gap < wall[k]:
            back[k] = True
            speed[k] = s
            start[k, 0] = xy[k, 0] - state[k, 0] * s * dt
            start[k, 1] = xy[k, 1] - state[k, 1] * s * dt
    changed = True
    while changed:                       # a start too close to another: that agent stands instead
        changed = False
        for a in range(n):
            if not back[a]:
                continue
            for b in range(n):
                if b != a and keep[b] and math.hypot(start[a, 0] - start[b, 0],
                                                     start[a, 1] - start[b, 1]) < min_gap:
                    back[a] = False
                    start[a, 0], start[a, 1] = xy[a, 0], xy[a, 1]
                    speed[a] = 0.0
                    changed = True
                    break
    for k in range(n):
        if keep[k] and (state[k, 0] != 0.0 or state[k, 1] != 0.0):
            room = wall[k] - (speed[k] * dt if back[k] else 0.0)
            reach = min(1.0, 0.5 * room)
            aim[k, 0] = start[k, 0] + state[k, 0] * reach
            aim[k, 1] = start[k, 1] + state[k, 1] * reach
    return start, aim, speed


class _JuPedSimCrowd(HumanPolicy):
    """The adapter the JuPedSim models share (module docstring); subclasses name the model."""

    name = "jupedsim"
    _model_name = "JuPedSim crowd"
    _carries_state = False
    """Whether the model's state at the end of a step is remembered and carried into the next
    (module docstring, "Rows and worlds")."""
    _fresh_simulations = False
    """Whether every world of every step gets a new simulation instead of a reused one."""

    def __init__(self, *, dt_s: float = 0.01, area_margin_m: float = 100.0,
                 wall_thickness_m: float = 0.02, obstacles: Any = None,
                 time_step_s: float | None = None) -> None:
        super().__init__()
        self._jps, self._shapely = import_jupedsim(type(self).__name__)
        self.dt_s = self._real("dt_s", dt_s, positive=True)
        self.area_margin_m = self._real("area_margin_m", area_margin_m, positive=True)
        self.wall_thickness_m = self._real("wall_thickness_m", wall_thickness_m, positive=True)
        self.obstacles = [self._vertices(o, f"obstacles[{k}]")
                          for k, o in enumerate(obstacles or [])]
        self.time_step_s = None
        self.substeps = 0
        """JuPedSim iterations per env step (``time_step_s / dt_s``)."""
        if time_step_s is not None:
            self._set_time_step(self._real("time_step_s", time_step_s, positive=True))
        self._obs_dim: int | None = None
        self._scene_obstacles: list = []
        self._parts: list[_Part] | None = None
        self._area_bounds = (0.0, 0.0, 0.0, 0.0)
        self._carried: deque = deque(maxlen=_CARRY_CALLS)

    # ------------------------------------------------------------------ parameters
    def _real(self, name: str, value: Any, **kw: Any) -> float:
        return real_param(type(self).__name__, name, value, **kw)

    def _vertices(self, verts: Any, where: str) -> tuple[tuple[float, float], ...]:
        who = type(self).__name__
        try:
            v = np.asarray(verts, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"{who} {where} must be a list of (x, y) vertices,"
                             f" got {verts!r}") from None
        if v.ndim != 2 or v.shape[1] != 2 or len(v) < 2:
            raise ValueError(f"{who} {where} must be a list of at least two (x, y) vertices,"
                             f" got shape {v.shape}")
        if not np.isfinite(v).all():
            raise ValueError(f"{who} {where} must be finite")
        return tuple(map(tuple, v.tolist()))

    def _set_time_step(self, time_step_s: float) -> None:
        n = round(time_step_s / self.dt_s)
        if n < 1 or abs(n * self.dt_s - time_step_s) > 1e-9 * time_step_s:
            fit = time_step_s / max(1, math.ceil(time_step_s / self.dt_s))
            raise ValueError(f"{type(self).__name__} dt_s={self.dt_s!r} must divide the env's time"
                             f" step of {time_step_s!r} s into whole JuPedSim iterations (e.g."
                             f" dt_s={fit!r})")
        self.time_step_s, self.substeps = time_step_s, int(n)

    def _common_params(self) -> dict[str, Any]:
        return {"dt_s": self.dt_s, "area_margin_m": self.area_margin_m,
                "wall_thickness_m": self.wall_thickness_m,
                "obstacles": [list(map(list, o)) for o in self.obstacles]}

    # ------------------------------------------------------------------ protocol
    def bind(self, spec: CrowdSpec) -> None:
        """Take the time step (``dt_s`` must divide it), the observation length and the
        scenario's obstacles (added to ``obstacles``) from the environment."""
        self._set_time_step(self._real("time_step_s (spec)", spec.time_step_s, positive=True))
        super().bind(spec)
        self._obs_dim = int(spec.obs_dim)
        self._scene_obstacles = [self._vertices(o, f"spec.obstacles[{k}]")
                                 for k, o in enumerate(getattr(spec, "obstacles", ()))]
        self._parts = None

    def reset(self, seed: int | None = None) -> None:
        """Start an episode: reseed the (unused) generator. The carried states stay: they are
        found by state, and humans at rest at their spawns match none (so that a batched
        evaluation, which resets the model whenever one of its worlds starts an episode, gives
        every world what it gets alone)."""
        super().reset(seed)

    def __getstate__(self) -> dict[str, Any]:
        """Pickled without the JuPedSim modules and simulations (rebuilt on first use)."""
        state = self.__dict__.copy()
        for k in ("_jps", "_shapely", "_parts"):
            state.pop(k, None)
        state["_carried"] = deque(maxlen=_CARRY_CALLS)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._jps, self._shapely = import_jupedsim(type(self).__name__)
        self._parts = None

    @property
    def walkable_area(self):
        """JuPedSim's walkable area (a shapely polygon or multipolygon), built on first use."""
        parts = self._walkable_parts()
        return parts[0].polygon if len(parts) == 1 else self._shapely.MultiPolygon(
            [p.polygon for p in parts])

    def _walkable_parts(self) -> list[_Part]:
        if self._parts is None:
            self._parts = self._build_parts(self.obstacles + self._scene_obstacles)
        return self._parts

    def _build_parts(self, obstacles: list) -> list[_Part]:
        shp = self._shapely
        half = self.wall_thickness_m / 2.0
        shapes, points = [], [(0.0, 0.0)]
        for k, v in enumerate(obstacles):
            points.extend(v)
            if len(v) == 2:
                if v[0] == v[1]:
                    raise ValueError(f"{type(self).__name__} obstacle {k} is a wall of zero length"
                                     f" ({list(v)})")
                shapes.append(shp.LineString(v).buffer(half, cap_style="square",
                                                       join_style="mitre"))
            else:
                poly = shp.Polygon(v)
                if not poly.is_valid or poly.area <= 0.0:
                    raise ValueError(f"{type(self).__name__} obstacle {k} is not a simple polygon"
                                     f" ({list(v)})")
                shapes.append(poly)
        pts = np.asarray(points)
        lo, hi = pts.min(0) - self.area_margin_m, pts.max(0) + self.area_margin_m
        self._area_bounds = (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))
        area = shp.box(lo[0], lo[1], hi[0], hi[1])
        walk = area.difference(shp.unary_union(shapes)) if shapes else area
        polys = [walk] if walk.geom_type == "Polygon" else [g for g in walk.geoms if g.area > 0]
        return [_Part(p, shp) for p in polys]

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Velocities ``(m, 2)`` float64 (m/s, world frame) for stacked human observations
        ``(m, D)``: one env step of JuPedSim for every world among the rows."""
        label = type(self).__name__
        if self.time_step_s is None:
            raise ValueError(f"{label} needs the time step: call bind(spec) with the"
                             f" environment's CrowdSpec first, or build it with"
                             f" {label}(time_step_s=...)")
        obs = np.array(obs, dtype=np.float64)
        shape = obs.shape
        expected = self._obs_dim
        if len(shape) != 2 or (shape[1] != expected if expected is not None
                               else (shape[1] < SELF_DIM or (shape[1] - SELF_DIM) % NEIGHBOR_DIM)):
            want = (f"(m, {expected})" if expected is not None
                    else f"(m, {SELF_DIM} + {NEIGHBOR_DIM}*K)")
            raise ValueError(f"{label}.act expects human observations of shape {want}, got {shape}")
        if not np.isfinite(obs).all():
            bad = int(np.flatnonzero(~np.isfinite(obs).all(1))[0])
            raise ValueError(f"{label}.act: row {bad} of the observations is not finite")
        out = np.zeros((shape[0], 2))
        rows = np.flatnonzero(obs[:, RADIUS] > 0.0)
        if len(rows) == 0:
            self._carried.append(None)
            return out
        parts = self._walkable_parts()
        worlds, rep = _split_worlds(obs, rows, label)
        start = self._start_state(obs)
        if self._carries_state:
            self._lookup_carried(obs, rows[rep == np.arange(len(rows))], start)
        keys, values = [], []
        for slot, (members, held) in enumerate(worlds):
            self._step_world(parts, slot, obs, members, held, start, out, keys, values)
        dup = rep != np.arange(len(rows))
        out[rows[dup]] = out[rows[rep[dup]]]
        if self._carries_state:
            self._carried.append((np.vstack(keys), np.vstack(values)) if keys else None)
        return out

    # ------------------------------------------------------------------ one world
    def _locate(self, parts: list[_Part], xy: np.ndarray) -> np.ndarray:
        """Index of the part holding each point, -1 for none."""
        if len(parts) == 1:
            return np.where(parts[0].contains(self._shapely, xy), 0, -1)
        where = np.full(len(xy), -1)
        for k, part in enumerate(parts):
            where[(where < 0) & part.contains(self._shapely, xy)] = k
        return where

    def _outside(self, what: str, xy: np.ndarray) -> str:
        x0, x1, y0, y1 = self._area_bounds
        at = f"{what} at ({xy[0]:.4f}, {xy[1]:.4f})"
        if not (x0 < xy[0] < x1 and y0 < xy[1] < y1):
            area = f"[{x0:g}, {x1:g}] x [{y0:g}, {y1:g}] m"
            return (f"{at} is outside JuPedSim's walkable area {area} (the scene widened by"
                    f" area_margin_m={self.area_margin_m:g}); build the model with a larger"
                    " area_margin_m")
        return (f"{at} is inside an obstacle (JuPedSim's walkable area leaves out the obstacles,"
                f" walls as strips {self.wall_thickness_m:g} m thick)")

    def _step_world(self, parts, slot, obs, members, held, start, out, keys, values) -> None:
        label = type(self).__name__
        n = len(members)
        pos = obs[members][:, [PX, PY]]
        goal = obs[members][:, [GX, GY]]
        located = self._locate(parts, np.vstack([pos, goal, held[:, :2]]))
        where, goal_where, held_where = located[:n], located[n:2 * n], located[2 * n:]
        for k in np.flatnonzero(where < 0):
            raise ValueError(f"{label}: {self._outside(f'human row {members[k]}', pos[k])}")
        for k in np.flatnonzero(goal_where != where):
            if goal_where[k] < 0:
                what = f"the goal of human row {members[k]}"
                raise ValueError(f"{label}: {self._outside(what, goal[k])};"
                                 " JuPedSim steers only towards points of its walkable area")
            raise ValueError(f"{label}: the goal ({goal[k, 0]:.4f}, {goal[k, 1]:.4f}) of human row"
                             f" {members[k]} lies in a part of the walkable area that the obstacles"
                             " cut off from the human's")
        for p in np.unique(where):
            mine = where == p
            self._simulate(parts[p], slot, obs, members[mine], goal[mine], start[members[mine]],
                           held[held_where == p], out, keys, values)

    def _placeable_radii(self, part: _Part, xy: np.ndarray, radius: np.ndarray, n_driven: int,
                         label: str, rows: np.ndarray):
        """:func:`_radii_to_add`, its errors named."""
        add, keep, error, a, b = _radii_to_add(xy, radius, n_driven, part.edges, _MIN_GAP_M,
                                               _MAX_ADD_RADIUS_M)
        if error == 1:
            raise ValueError(f"{label}: human rows {rows[a]} and {rows[b]} are at the same position"
                             f" ({xy[a, 0]:.4f}, {xy[a, 1]:.4f}); JuPedSim cannot hold both")
        if error == 2:
            raise ValueError(f"{label}: human row {rows[a]} at ({xy[a, 0]:.4f}, {xy[a, 1]:.4f}) is"
                             " on the boundary of JuPedSim's walkable area")
        return add, keep

    def _simulate(self, part, slot, obs, members, goal, start, held, out, keys, values) -> None:
        label = type(self).__name__
        n = len(members)
        pos = obs[members][:, [PX, PY]]
        xy = np.vstack([pos, held[:, :2]])
        radius = np.concatenate([obs[members, RADIUS], held[:, 4]])
        add_r, keep = self._placeable_radii(part, xy, radius, n, label, members)
        state = np.vstack([start, self._held_state(held)])
        speed = np.concatenate([obs[members, V_PREF], np.zeros(len(held))])
        target = np.vstack([goal, held[:, :2]])
        holder = self._holder(part, slot, n)
        sim = holder.sim
        try:
            ids = self._add_agents(part, holder, xy, add_r, keep, radius, speed, state, target, n)
            memo = self._iterate(sim, ids[:n], speed[:n].tolist())
            after = np.array([sim.agent(i).position for i in ids[:n]], dtype=np.float64)
            end = self._end_state(sim, ids[:n], after, memo) if self._carries_state else None
            if not self._fresh_simulations:
                for i in ids:
                    sim.mark_agent_for_removal(i)
                sim.iterate(1)                    # removes them: an empty simulation for the next
        except BaseException:
            if slot < len(part.sims):
                part.sims[slot] = None            # whatever state it is in: start a fresh one
            raise
        if not np.isfinite(after).all():
            raise ValueError(f"{label}: JuPedSim returned a non-finite position for rows {members}")
        v = (after - pos) / self.time_step_s
        v_pref = obs[members, V_PREF]
        s = np.hypot(v[:, 0], v[:, 1])
        over = s > v_pref
        v[over] *= (v_pref[over] / s[over])[:, None]
        out[members] = v
        if self._carries_state:
            keys.append(np.hstack([pos + v * self.time_step_s, v]))
            values.append(end)

    def _holder(self, part: _Part, slot: int, n: int) -> _Sim:
        """The simulation of ``part`` for the world in place ``slot`` of the call, empty."""
        while len(part.sims) <= slot:
            part.sims.append(None)
        holder = part.sims[slot]
        if holder is None or len(holder.waypoints) + n > max(_MAX_WAYPOINTS, 2 * n):
            holder = part.sims[slot] = _Sim(self._jps, self._jupedsim_model(), part.polygon,
                                            self.dt_s)
        return holder

    def _add_agents(self, part, holder, xy, add_r, keep, radius, speed, state, target,
                    n) -> list[int]:
        """Add the kept agents (the ``n`` rows' humans first, then the held ones) to the empty
        simulation of ``holder``, each with its start state (a row of ``state``), towards its
        target; their ids."""
        sim = holder.sim
        ids = []
        params = self._agent_parameters(holder.steer_journey, holder.steer_stage)
        xy_l, state_l, target_l = xy.tolist(), state.tolist(), target.tolist()
        add_l, radius_l, speed_l = add_r.tolist(), radius.tolist(), speed.tolist()
        for k in np.flatnonzero(keep).tolist():
            self._set_agent(params, tuple(xy_l[k]), add_l[k], speed_l[k], tuple(state_l[k]))
            routed = part.routed and k < n
            if routed:
                params.journey_id, params.stage_id = holder.waypoint(tuple(target_l[k]))
            ids.append(sim.add_agent(params))
            if routed:
                params.journey_id, params.stage_id = holder.steer_journey, holder.steer_stage
            agent = sim.agent(ids[-1])
            if not routed:
                agent.target = tuple(target_l[k])
            if add_l[k] != radius_l[k]:
                agent.model.radius = radius_l[k]
        return ids

    def _lookup_carried(self, obs: np.ndarray, rows: np.ndarray, start: np.ndarray) -> None:
        """Replace ``start`` of the rows that show a remembered state by its end state."""
        stored = [c for c in reversed(self._carried) if c is not None and len(c[0])]
        if not stored or not len(rows):
            return
        from scipy.spatial import cKDTree

        key = np.vstack([c[0] for c in stored])
        val = np.vstack([c[1] for c in stored])
        d, j = cKDTree(key).query(obs[rows][:, [PX, PY, VX, VY]], distance_upper_bound=_CARRY_TOL,
                                  p=np.inf)
        hit = np.isfinite(d)
        start[rows[hit]] = val[j[hit]]

    # ------------------------------------------------------------------ model hooks
    def _start_state(self, obs: np.ndarray) -> np.ndarray:
        """Each row's start state when none is carried (``(m, c)``): its observed velocity (the
        social-force model's state; the speed model ignores it)."""
        return obs[:, [VX, VY]].copy()

    def _held_state(self, held: np.ndarray) -> np.ndarray:
        """The start state of held agents (rows ``x, y, vx, vy, radius``): their velocity."""
        return held[:, 2:4]

    def _iterate(self, sim: Any, driven: list[int], v_pref: list[float]) -> Any:
        """One env step of JuPedSim iterations; ``driven`` the ids of the rows' agents and
        ``v_pref`` their speed limits. The speed model never exceeds its desired speed. What it
        returns is passed on to :meth:`_end_state`."""
        sim.iterate(self.substeps)

    def _end_state(self, sim: Any, driven: list[int], after: np.ndarray, memo: Any) -> np.ndarray:
        """The state carried from the end of the step (``_carries_state``): the velocities."""
        return np.array([self._velocity(sim.agent(i)) for i in driven], dtype=np.float64)

    def _jupedsim_model(self) -> Any:  # pragma: no cover - abstract
        raise NotImplementedError

    def _agent_parameters(self, journey: int, stage: int) -> Any:  # pragma: no cover - abstract
        raise NotImplementedError

    def _set_agent(self, params: Any, position, radius, desired_speed,
                   velocity) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _velocity(self, agent: Any) -> tuple[float, float]:  # pragma: no cover - abstract
        raise NotImplementedError


class JuPedSimSpeedModel(_JuPedSimCrowd):
    """JuPedSim's collision-free speed model (Tordeux et al. 2016) as a crowd model.

    ``JuPedSimSpeedModel(strength_neighbor_repulsion=8.0, range_neighbor_repulsion=0.1,
    strength_geometry_repulsion=5.0, range_geometry_repulsion=0.02, time_gap=1.0, dt_s=0.01,
    area_margin_m=100.0, wall_thickness_m=0.02, obstacles=None, time_step_s=None)``: JuPedSim's
    defaults; see the module docstring.
    """

    name = "jupedsim_cfsm"

    def __init__(self, *, strength_neighbor_repulsion: float = 8.0,
                 range_neighbor_repulsion: float = 0.1, strength_geometry_repulsion: float = 5.0,
                 range_geometry_repulsion: float = 0.02, time_gap: float = 1.0,
                 dt_s: float = 0.01, area_margin_m: float = 100.0, wall_thickness_m: float = 0.02,
                 obstacles: Any = None, time_step_s: float | None = None) -> None:
        super().__init__(dt_s=dt_s, area_margin_m=area_margin_m, wall_thickness_m=wall_thickness_m,
                         obstacles=obstacles, time_step_s=time_step_s)
        self.strength_neighbor_repulsion = self._real("strength_neighbor_repulsion",
                                                      strength_neighbor_repulsion)
        self.range_neighbor_repulsion = self._real("range_neighbor_repulsion",
                                                   range_neighbor_repulsion, positive=True)
        self.strength_geometry_repulsion = self._real("strength_geometry_repulsion",
                                                      strength_geometry_repulsion)
        self.range_geometry_repulsion = self._real("range_geometry_repulsion",
                                                   range_geometry_repulsion, positive=True)
        self.time_gap = self._real("time_gap", time_gap, positive=True)
        if not 0.1 <= self.time_gap <= 10.0:                  # JuPedSim refuses agents outside
            raise ValueError(f"JuPedSimSpeedModel time_gap must lie in [0.1, 10] s (JuPedSim's"
                             f" range), got {self.time_gap!r}")

    def _jupedsim_model(self) -> Any:
        return self._jps.CollisionFreeSpeedModel(
            strength_neighbor_repulsion=self.strength_neighbor_repulsion,
            range_neighbor_repulsion=self.range_neighbor_repulsion,
            strength_geometry_repulsion=self.strength_geometry_repulsion,
            range_geometry_repulsion=self.range_geometry_repulsion)

    def _agent_parameters(self, journey: int, stage: int) -> Any:
        return self._jps.CollisionFreeSpeedModelAgentParameters(
            time_gap=self.time_gap, journey_id=journey, stage_id=stage)

    def _set_agent(self, params, position, radius, desired_speed, velocity) -> None:
        params.position, params.radius, params.desired_speed = position, radius, desired_speed

    def params(self) -> dict[str, Any]:
        return {"strength_neighbor_repulsion": self.strength_neighbor_repulsion,
                "range_neighbor_repulsion": self.range_neighbor_repulsion,
                "strength_geometry_repulsion": self.strength_geometry_repulsion,
                "range_geometry_repulsion": self.range_geometry_repulsion,
                "time_gap": self.time_gap, **self._common_params()}


class JuPedSimSpeedModelWeidmann(JuPedSimSpeedModel):
    """JuPedSim's collision-free speed model calibrated to Weidmann's fundamental diagram.

    ``JuPedSimSpeedModelWeidmann(**kwargs)`` is :class:`JuPedSimSpeedModel` with two defaults
    changed (any keyword still overrides them): ``time_gap=0.7`` (s; JuPedSim's 1.0) and
    ``range_neighbor_repulsion=0.15`` (m; 0.1). A shorter time gap lets a pedestrian walk closer
    behind the one ahead, and the wider sideways repulsion steers it round a slower one instead
    of queueing behind it.

    How they were chosen (``benchmarks/calibrate_fd.py``; the README's "Crowds against real
    pedestrians" has the command and the figures): grids of time gap (0.5 / 0.6 / 0.7 s),
    repulsion range (0.15 to 0.6 m) and strength (4 to 16) walked the one-way corridor of
    :mod:`crowdnav_mz.fundamental` on one draw per density, scored by the largest error against
    Weidmann's curve over the 0.5 /m² bins from 0.5 to 3 /m²; the best were measured again on
    two draws the calibration never saw, and on 200 test episodes of ``complex``. Of those
    within 0.15 m/s one-way on the new draws whose humans reach their goals in ``complex`` at
    least 98 % of the time (wider or stronger repulsion jams the circle crossing: 82–96 %), this
    one is the closest to Weidmann in two-way flow. Calibrated for one-way flow; two-way it is
    still slower than Weidmann's curve, though less so than JuPedSim's defaults.
    """

    name = "jupedsim_cfsm_weidmann"

    def __init__(self, *, range_neighbor_repulsion: float = 0.15, time_gap: float = 0.7,
                 **kwargs: Any) -> None:
        super().__init__(range_neighbor_repulsion=range_neighbor_repulsion, time_gap=time_gap,
                         **kwargs)


class JuPedSimSocialForce(_JuPedSimCrowd):
    """JuPedSim's social-force model (Helbing, Farkas & Vicsek 2000) as a crowd model.

    ``JuPedSimSocialForce(body_force=120000, friction=240000, mass=80.0, reaction_time=0.5,
    agent_scale=2000, obstacle_scale=2000, force_distance=0.08, dt_s=0.01, area_margin_m=100.0,
    wall_thickness_m=0.02, obstacles=None, time_step_s=None)``: JuPedSim's defaults; see the
    module docstring (the velocity state is carried between steps, and limited to ``V_PREF``
    after every iteration).
    """

    name = "jupedsim_sfm"
    _carries_state = True

    def __init__(self, *, body_force: float = 120000.0, friction: float = 240000.0,
                 mass: float = 80.0, reaction_time: float = 0.5, agent_scale: float = 2000.0,
                 obstacle_scale: float = 2000.0, force_distance: float = 0.08,
                 dt_s: float = 0.01, area_margin_m: float = 100.0, wall_thickness_m: float = 0.02,
                 obstacles: Any = None, time_step_s: float | None = None) -> None:
        super().__init__(dt_s=dt_s, area_margin_m=area_margin_m, wall_thickness_m=wall_thickness_m,
                         obstacles=obstacles, time_step_s=time_step_s)
        self.body_force = self._real("body_force", body_force)
        self.friction = self._real("friction", friction)
        self.mass = self._real("mass", mass, positive=True)
        self.reaction_time = self._real("reaction_time", reaction_time, positive=True)
        self.agent_scale = self._real("agent_scale", agent_scale)
        self.obstacle_scale = self._real("obstacle_scale", obstacle_scale)
        self.force_distance = self._real("force_distance", force_distance, positive=True)

    def _jupedsim_model(self) -> Any:
        return self._jps.SocialForceModel(body_force=self.body_force, friction=self.friction)

    def _agent_parameters(self, journey: int, stage: int) -> Any:
        return self._jps.SocialForceModelAgentParameters(
            journey_id=journey, stage_id=stage, mass=self.mass, reaction_time=self.reaction_time,
            agent_scale=self.agent_scale, obstacle_scale=self.obstacle_scale,
            force_distance=self.force_distance)

    def _set_agent(self, params, position, radius, desired_speed, velocity) -> None:
        params.position, params.radius, params.desired_speed = position, radius, desired_speed
        params.velocity = velocity
        s = math.hypot(*velocity)
        params.orientation = (velocity[0] / s, velocity[1] / s) if s > 0.0 else (0.0, 0.0)

    def _velocity(self, agent: Any) -> tuple[float, float]:
        return agent.model.velocity

    def _iterate(self, sim: Any, driven: list[int], v_pref: list[float]) -> None:
        """The speed limit inside the simulation (module docstring, Time stepping): after every
        iteration a driven agent's velocity state longer than its ``V_PREF`` is scaled down to
        it, so that its neighbours' next iteration reacts to the motion the env will allow."""
        states = [sim.agent(i).model for i in driven]     # no agent is added or removed below
        limited = list(zip(states, v_pref))
        for _ in range(self.substeps):
            sim.iterate(1)
            for state, v_max in limited:
                vx, vy = state.velocity
                s = math.hypot(vx, vy)
                if s > v_max:
                    f = v_max / s
                    state.velocity = (vx * f, vy * f)

    def params(self) -> dict[str, Any]:
        return {"body_force": self.body_force, "friction": self.friction, "mass": self.mass,
                "reaction_time": self.reaction_time, "agent_scale": self.agent_scale,
                "obstacle_scale": self.obstacle_scale, "force_distance": self.force_distance,
                **self._common_params()}


class JuPedSimAnticipationModel(_JuPedSimCrowd):
    """JuPedSim's anticipation velocity model (Xu, Chraibi & Seyfried 2021) as a crowd model.

    ``JuPedSimAnticipationModel(pushout_strength=0.3, rng_seed=0, time_gap=1.06,
    strength_neighbor_repulsion=8.0, range_neighbor_repulsion=0.1, wall_buffer_distance=0.1,
    anticipation_time=1.0, reaction_time=0.3, dt_s=0.01, area_margin_m=100.0,
    wall_thickness_m=0.02, obstacles=None, time_step_s=None)``: JuPedSim's defaults, but for a
    fixed ``rng_seed``; see the module docstring (the orientation and velocity are carried between
    steps, set up by one JuPedSim iteration; every world of every step is a new simulation).
    """

    name = "jupedsim_avm"
    _carries_state = True
    _fresh_simulations = True

    def __init__(self, *, pushout_strength: float = 0.3, rng_seed: int = 0,
                 time_gap: float = 1.06, strength_neighbor_repulsion: float = 8.0,
                 range_neighbor_repulsion: float = 0.1, wall_buffer_distance: float = 0.1,
                 anticipation_time: float = 1.0, reaction_time: float = 0.3,
                 dt_s: float = 0.01, area_margin_m: float = 100.0, wall_thickness_m: float = 0.02,
                 obstacles: Any = None, time_step_s: float | None = None) -> None:
        super().__init__(dt_s=dt_s, area_margin_m=area_margin_m, wall_thickness_m=wall_thickness_m,
                         obstacles=obstacles, time_step_s=time_step_s)
        self.pushout_strength = self._real("pushout_strength", pushout_strength)
        self.rng_seed = self._seed(rng_seed)
        # JuPedSim's ranges (it refuses agents outside them): (0, 10], [0, 20], (0, 5], [0, 1],
        # [0, 5], (0, 1]
        self.time_gap = self._ranged("time_gap", time_gap, 10.0, "s", positive=True)
        self.strength_neighbor_repulsion = self._ranged("strength_neighbor_repulsion",
                                                        strength_neighbor_repulsion, 20.0, "")
        self.range_neighbor_repulsion = self._ranged("range_neighbor_repulsion",
                                                     range_neighbor_repulsion, 5.0, "m",
                                                     positive=True)
        self.wall_buffer_distance = self._ranged("wall_buffer_distance", wall_buffer_distance, 1.0,
                                                 "m")
        self.anticipation_time = self._ranged("anticipation_time", anticipation_time, 5.0, "s")
        self.reaction_time = self._ranged("reaction_time", reaction_time, 1.0, "s", positive=True)

    def _ranged(self, name: str, value: Any, high: float, unit: str,
                positive: bool = False) -> float:
        x = self._real(name, value, positive=positive)
        if x > high:
            low = "(0" if positive else "[0"
            raise ValueError(f"{type(self).__name__} {name} must lie in {low}, {high:g}]"
                             f"{' ' + unit if unit else ''} (JuPedSim's range), got {x!r}")
        return x

    def _seed(self, value: Any) -> int:
        who = f"{type(self).__name__} rng_seed"
        if isinstance(value, bool):
            raise ValueError(f"{who} must be an integer, got {value!r}")
        try:
            seed = operator.index(value)
        except TypeError:
            raise ValueError(f"{who} must be an integer, got {value!r}") from None
        if not 0 <= seed < 2**64:
            raise ValueError(f"{who} must lie in [0, 2**64 - 1] (JuPedSim's generator), got {seed}")
        return int(seed)

    def _jupedsim_model(self) -> Any:
        return self._jps.AnticipationVelocityModel(pushout_strength=self.pushout_strength,
                                                   rng_seed=self.rng_seed)

    def _agent_parameters(self, journey: int, stage: int) -> Any:
        return self._jps.AnticipationVelocityModelAgentParameters(
            time_gap=self.time_gap, strength_neighbor_repulsion=self.strength_neighbor_repulsion,
            range_neighbor_repulsion=self.range_neighbor_repulsion,
            wall_buffer_distance=self.wall_buffer_distance,
            anticipation_time=self.anticipation_time, reaction_time=self.reaction_time,
            journey_id=journey, stage_id=stage)

    def _set_agent(self, params, position, radius, desired_speed, state) -> None:
        """A new JuPedSim agent, as JuPedSim adds it: orientation and velocity zero (``state`` is
        set up by :meth:`_add_agents` instead)."""
        params.position, params.radius, params.desired_speed = position, radius, desired_speed

    # ---------------------------------------------------------------- the carried state
    @staticmethod
    def _state_from_velocity(v: np.ndarray) -> np.ndarray:
        """``ox, oy, vx, vy``: the velocity's direction (zero for none) and the velocity."""
        s = np.hypot(v[:, 0], v[:, 1])
        o = np.divide(v, s[:, None], out=np.zeros_like(v), where=s[:, None] > 0.0)
        return np.hstack([o, v])

    def _start_state(self, obs: np.ndarray) -> np.ndarray:
        """Without a carried state a row starts oriented along its observed velocity, with that
        velocity (at rest: JuPedSim's new agent, orientation and velocity zero)."""
        return self._state_from_velocity(obs[:, [VX, VY]])

    def _held_state(self, held: np.ndarray) -> np.ndarray:
        """A held agent faces along its observed velocity; it stands (its velocity is zero once
        set up, as its desired speed is)."""
        return self._state_from_velocity(held[:, 2:4])

    def _holder(self, part: _Part, slot: int, n: int) -> _Sim:
        """A new simulation, so that JuPedSim's generator (ties, module docstring) starts from
        ``rng_seed`` every step. It is built from JuPedSim's native geometry and model made once
        per part, which is ``jupedsim.Simulation`` without converting the polygon again."""
        jps = self._jps
        if part.native is None:
            geometry = jps.geometry_utils.build_geometry(part.polygon)._obj
            model = jps.native.AnticipationVelocityModelBuilder(
                pushout_strength=self.pushout_strength, rng_seed=self.rng_seed).build()
            part.native = (geometry, model)
        geometry, model = part.native
        sim = jps.Simulation.__new__(jps.Simulation)
        sim._obj = jps.native.Simulation(model=model, geometry=geometry, dt=self.dt_s)
        sim._writer = None
        return _Sim(jps, None, None, self.dt_s, sim=sim)

    def _add_agents(self, part, holder, xy, add_r, keep, radius, speed, state, target,
                    n) -> list[int]:
        """Add every agent in its setting-up form, run the setting-up iteration (module
        docstring), then give each agent its parameters, radius, desired speed and target."""
        sim = holder.sim
        start, aim, walk = _setting_up(xy, keep, state, n, part.edges, self.dt_s, _MIN_GAP_M,
                                       _AVM_MAX_SPEED_MPS)
        params = self._agent_parameters(holder.steer_journey, holder.steer_stage)
        params.radius, params.time_gap = _SETUP_RADIUS_M, _SETUP_TIME_GAP_S
        params.strength_neighbor_repulsion = params.wall_buffer_distance = 0.0
        kept = np.flatnonzero(keep).tolist()
        start_l, aim_l, walk_l = start.tolist(), aim.tolist(), walk.tolist()
        ids = []
        for k in kept:
            params.position, params.desired_speed = tuple(start_l[k]), walk_l[k]
            ids.append(sim.add_agent(params))
            sim.agent(ids[-1]).target = tuple(aim_l[k])
        sim.iterate(1)                                      # the setting-up iteration
        target_l, radius_l, speed_l = target.tolist(), radius.tolist(), speed.tolist()
        for i, k in zip(ids, kept):
            agent = sim.agent(i)
            model = agent.model
            model.radius, model.desired_speed = radius_l[k], speed_l[k]
            model.time_gap = self.time_gap
            model.strength_neighbor_repulsion = self.strength_neighbor_repulsion
            model.wall_buffer_distance = self.wall_buffer_distance
            if part.routed and k < n:
                sim.switch_agent_journey(i, *holder.waypoint(tuple(target_l[k])))
            else:
                agent.target = tuple(target_l[k])
        return ids

    def _iterate(self, sim: Any, driven: list[int], v_pref: list[float]) -> np.ndarray:
        """The step's iterations, the positions before the last one returned (its velocity)."""
        sim.iterate(self.substeps - 1)
        before = np.array([sim.agent(i).position for i in driven], dtype=np.float64)
        sim.iterate(1)
        return before

    def _end_state(self, sim: Any, driven: list[int], after: np.ndarray,
                   before: np.ndarray) -> np.ndarray:
        """The orientation JuPedSim ends the step with, and the velocity of its last iteration."""
        orientation = np.array([sim.agent(i).orientation for i in driven], dtype=np.float64)
        return np.hstack([orientation.reshape(-1, 2), (after - before) / self.dt_s])

    def params(self) -> dict[str, Any]:
        return {"pushout_strength": self.pushout_strength, "rng_seed": self.rng_seed,
                "time_gap": self.time_gap,
                "strength_neighbor_repulsion": self.strength_neighbor_repulsion,
                "range_neighbor_repulsion": self.range_neighbor_repulsion,
                "wall_buffer_distance": self.wall_buffer_distance,
                "anticipation_time": self.anticipation_time, "reaction_time": self.reaction_time,
                **self._common_params()}
