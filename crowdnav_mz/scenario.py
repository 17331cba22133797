"""Scenarios: typed, validated TOML data plus the spawn rules that turn them into episodes.

A scenario file (``scenarios/*.toml``, or any path) has these tables; every key is checked, an
unknown key or an impossible value raises :class:`ScenarioError` naming the key.

``name``, ``description``, ``time_step_s`` (within :data:`TIME_STEP_RANGE_S`, 1 ms to 10 s;
default :data:`crowdnav_mz.spaces.DEFAULT_TIME_STEP_S`; the time step of every component of a run),
``time_limit_s`` (at least one step and at most :data:`MAX_EPISODE_STEPS` = 100,000 of them:
every episode ends)

``[robot]``  ``radius_m``, ``v_pref_mps``, ``start = [x, y]``, ``goal = [x, y]``,
``heading_rad``, ``kinematics`` (``"unicycle"``: the heading-relative discrete actions;
``"holonomic"``: the absolute-heading discrete actions with exponential speeds, both tabled in
:mod:`crowdnav_mz.spaces`; ``"velocity"``: a continuous velocity in the robot's observation
frame, as the ORCA robot uses), ``visible`` (do humans see the robot), ``wall_nodes`` (how
many obstacle edges the robot's observation holds, :mod:`crowdnav_mz.spaces`; default
:data:`DEFAULT_WALL_NODES` = 6 when the scenario has obstacles, 0 on an open floor, whose
observation is then the paper's), ``wall_range_m`` (the range within which an edge is seen,
default 4 m).

``[[humans]]`` groups, in order (human indices follow the groups): ``count``, ``spawn``
(``"circle"``, ``"square"`` or ``"static"``), ``radius_m``, ``v_pref_mps`` and the spawn rule's
own keys: circle ``circle_radius_m``, ``noise_m``; square and static ``square_width_m`` (and
``square_height_m``, the y extent, default the width).
Randomised humans: ``radius_range_m = [low, high]`` and ``v_pref_range_mps = [low, high]``
replace ``radius_m`` / ``v_pref_mps`` by a uniform draw per human and per episode (from the
episode's seed, before spawning; spaces and capacity checks use ``high``).

``[crowd]``  ``policy`` (default crowd model for the command lines), ``non_stop`` (humans get a
new goal once they reach theirs), ``goal_reach_steps``, ``spawn_clearance_m``,
``new_goal_clearance_m``, ``new_goal_circle_radius_m``, ``new_goal_noise_m``.

``[reward]``  ``success``, ``collision``, ``progress``, ``discomfort_dist_m``, ``discomfort``.

``[[obstacles]]``  ``vertices = [[x, y], ...]``: two distinct vertices make a wall segment;
three or more a simple polygon, convex or not, in either orientation, closed implicitly (the
edge from the last vertex back to the first is part of it; do not repeat the first vertex).
A polygon is solid: its edges and its inside. Every consumer sees exactly that shape — the
robot's contacts and distances in :mod:`crowdnav_mz.world`, the humans' wall kernels and the
spawn rules, ORCA's obstacle tree, the social-force and learned crowds' walls, the renderer
(:func:`obstacle_edges`; overlapping polygons mean their union). Degenerate and
self-intersecting shapes are refused, naming ``obstacles[i]`` and the vertex (the list of
refused shapes: :func:`obstacle_shape_error`).

Bounds: every coordinate (robot start and goal, obstacle vertices) within
``±COORDINATE_LIMIT_M`` = 10 km, and the spawn regions' sizes (circle radius + noise, square
width and height, new-goal circle radius + noise) and the radii at most that: float32
observations keep sub-millimetre resolution there and never overflow. Preferred speeds are at most
:data:`MAX_SPEED_MPS` = 100 m/s. The robot's start and goal must be outside every obstacle and at
least ``robot.radius_m`` from its edges (a start touching a wall collides at the first step).

Spawn rules (SPEC section 2, the CrowdNav / SG-D3QN benchmark):

* circle: angle ~ U(0, 2π) on a circle of radius ``circle_radius_m``, plus U(−noise, noise) on
  each axis; the goal is the start mirrored through the origin.
* square: ``px = U(0, w/2)·s``, ``py = U(−h/2, h/2)``, ``gx = U(0, w/2)·(−s)``,
  ``gy = U(−h/2, h/2)``, ``s = ±1`` at random (``w = square_width_m``, ``h = square_height_m``,
  by default ``w``).
* static: a start drawn as a square start and the goal equal to it (a standing human).
* rejection: a new human's start is at least ``r_i + r_j + spawn_clearance_m`` from every
  earlier start (robot included) and its goal that far from every earlier goal; a circle human's
  start is also kept that far from the earlier goals (the reference rule). With obstacles,
  starts, goals and non-stop humans' new goals are also kept ``r_i + spawn_clearance_m`` from
  every obstacle edge and outside every polygon.
"""

from __future__ import annotations

import functools
import math
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from crowdnav_mz.spaces import DEFAULT_TIME_STEP_S

KINEMATICS = ("unicycle", "holonomic", "velocity")
SPAWN_RULES = ("circle", "square", "static")  # codes 0, 1, 2 of _kernels.spawn
MAX_SPAWN_TRIES = 2000
"""Rejection-sampling attempts per human before a spawn is declared impossible."""
COORDINATE_LIMIT_M = 1e4
"""Largest ``|x|`` or ``|y|`` (m) a scenario may put anything at — the robot's start and goal,
obstacle vertices, the humans' spawn regions and new-goal circle — and the largest radius.
Observations are float32: within 10 km their spacing is under a millimetre (``2**-10`` m at
1e4 m), while a goal at 1e39 m would already be ``inf`` in the robot's observation."""
MAX_SPEED_MPS = 100.0
"""Largest preferred speed (m/s) of the robot or a human (it bounds the action spaces)."""
TIME_STEP_RANGE_S = (1e-3, 10.0)
"""Allowed ``time_step_s``: from 1 ms (finer than any crowd controller runs) to 10 s."""
MAX_EPISODE_STEPS = 100_000
"""Most steps an episode may last (``time_limit_s / time_step_s``): every episode must end, and
the 30 s benchmark episodes have 120 steps."""
DEGENERATE_REL_TOL = 1e-9
"""A polygon whose vertices all lie within this fraction of its size of one line has zero area
(the shoelace sum of collinear points is round-off, not an area)."""


class ScenarioError(ValueError):
    """A scenario file or option is invalid; the message names the key."""


@dataclass(frozen=True)
class RobotSpec:
    radius_m: float = 0.3
    v_pref_mps: float = 1.0
    start: tuple[float, float] = (0.0, -4.0)
    goal: tuple[float, float] = (0.0, 4.0)
    heading_rad: float = math.pi / 2
    kinematics: str = "unicycle"
    visible: bool = False
    wall_nodes: int | None = None
    """Wall nodes in the robot's observation (:mod:`crowdnav_mz.spaces`); ``None`` in a file
    means :data:`DEFAULT_WALL_NODES` with obstacles and 0 without (a loaded scenario always
    holds the number)."""
    wall_range_m: float = 4.0
    """The robot sees an obstacle edge as a wall node when its closest point is this near (m)."""


DEFAULT_WALL_NODES = 6
"""Wall nodes of a scenario with obstacles that states no ``robot.wall_nodes``."""


@dataclass(frozen=True)
class HumanGroup:
    count: int
    spawn: str
    radius_m: float = 0.3
    v_pref_mps: float = 1.0
    circle_radius_m: float = 4.0
    noise_m: float = 0.5
    square_width_m: float = 10.0
    square_height_m: float | None = None
    radius_range_m: tuple[float, float] | None = None
    v_pref_range_mps: tuple[float, float] | None = None

    @property
    def height_m(self) -> float:
        """The y extent of a square / static spawn region (``square_height_m``, else the width)."""
        return self.square_width_m if self.square_height_m is None else self.square_height_m

    @property
    def max_radius_m(self) -> float:
        return self.radius_range_m[1] if self.radius_range_m else self.radius_m

    @property
    def max_v_pref_mps(self) -> float:
        return self.v_pref_range_mps[1] if self.v_pref_range_mps else self.v_pref_mps


@dataclass(frozen=True)
class CrowdSpecData:
    policy: str = "orca"
    non_stop: bool = True
    goal_reach_steps: int = 2
    spawn_clearance_m: float = 0.2
    new_goal_clearance_m: float = 0.8
    new_goal_circle_radius_m: float = 4.0
    new_goal_noise_m: float = 0.5


@dataclass(frozen=True)
class RewardSpec:
    success: float = 0.25
    collision: float = -0.25
    progress: float = 0.2
    discomfort_dist_m: float = 0.2
    discomfort: float = 1.0


@dataclass(frozen=True)
class Obstacle:
    """A static obstacle: two vertices are a wall (one segment), three or more a simple polygon
    (its edges, the closing one included, and its inside). Checked by
    :func:`obstacle_shape_error`."""

    vertices: tuple[tuple[float, float], ...]


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str = ""
    time_step_s: float = DEFAULT_TIME_STEP_S
    time_limit_s: float = 30.0
    robot: RobotSpec = field(default_factory=RobotSpec)
    humans: tuple[HumanGroup, ...] = ()
    crowd: CrowdSpecData = field(default_factory=CrowdSpecData)
    reward: RewardSpec = field(default_factory=RewardSpec)
    obstacles: tuple[Obstacle, ...] = ()
    source: str = ""

    @property
    def n_humans(self) -> int:
        return sum(g.count for g in self.humans)

    @property
    def max_steps(self) -> int:
        """Steps until the time limit truncates the episode."""
        return int(round(self.time_limit_s / self.time_step_s))

    def human_radii(self) -> np.ndarray:
        """Each human's radius; for a group with ``radius_range_m``, the range's upper end (the
        largest it can be: what spaces and capacity checks use; episodes draw their own)."""
        return np.concatenate([np.full(g.count, g.max_radius_m) for g in self.humans] or [np.zeros(0)])

    def human_v_prefs(self) -> np.ndarray:
        """Each human's preferred speed (for a ``v_pref_range_mps`` group, the upper end)."""
        return np.concatenate([np.full(g.count, g.max_v_pref_mps) for g in self.humans]
                              or [np.zeros(0)])

    @property
    def randomised_humans(self) -> bool:
        """Whether any group draws radii or preferred speeds per episode."""
        return any(g.radius_range_m or g.v_pref_range_mps for g in self.humans)

    def draw_human_attributes(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Radii and preferred speeds ``(n,)`` of one episode: uniform in each group's range,
        the fixed value elsewhere. Draws nothing from ``rng`` when no group has a range."""
        radii, v_prefs = [], []
        for g in self.humans:
            radii.append(rng.uniform(*g.radius_range_m, g.count) if g.radius_range_m
                         else np.full(g.count, g.radius_m))
            v_prefs.append(rng.uniform(*g.v_pref_range_mps, g.count) if g.v_pref_range_mps
                           else np.full(g.count, g.v_pref_mps))
        return (np.concatenate(radii or [np.zeros(0)]), np.concatenate(v_prefs or [np.zeros(0)]))

    def wall_segments(self) -> np.ndarray:
        """Every obstacle edge as a segment ``(k, 4)``: ``x1, y1, x2, y2`` (a polygon's edges
        include the closing one; a two-vertex obstacle is one segment); see
        :func:`obstacle_edges`."""
        return obstacle_edges([o.vertices for o in self.obstacles])[0]

    def wall_closed(self) -> np.ndarray:
        """For each segment of :meth:`wall_segments`, the polygon it bounds: ``i + 1`` for an
        edge of polygon ``obstacles[i]``, ``0`` for a wall (so it is true exactly for the edges
        of closed polygons); see :func:`obstacle_edges`."""
        return obstacle_edges([o.vertices for o in self.obstacles])[1]

    def human_spawn_rules(self) -> list[str]:
        return [g.spawn for g in self.humans for _ in range(g.count)]


# ------------------------------------------------------------------------------ obstacle geometry
def obstacle_edges(obstacles: Any) -> tuple[np.ndarray, np.ndarray]:
    """The edges of ``obstacles`` (vertex sequences) as segments ``(k, 4)`` ``x1, y1, x2, y2``
    and, per edge, the polygon it bounds ``(k,)`` int64: ``i + 1`` for an edge of polygon
    ``obstacles[i]``, ``0`` for a wall. A polygon's edges are consecutive, the closing one
    last; a two-vertex obstacle is one segment.

    The one edge list of every consumer: the world's contacts, distances and ray casts, the
    humans' wall kernels and spawn rules (:mod:`crowdnav_mz._kernels`), the crowd models'
    walls (``CrowdSpec.walls``). ORCA builds its obstacle tree from the same vertex lists.
    """
    segs: list[tuple[float, float, float, float]] = []
    polygon: list[int] = []
    for i, verts in enumerate(obstacles):
        v = [(float(p[0]), float(p[1])) for p in verts]
        pairs = [(v[0], v[1])] if len(v) == 2 else list(zip(v, v[1:] + v[:1]))
        segs += [(a[0], a[1], b[0], b[1]) for a, b in pairs]
        polygon += [0 if len(v) == 2 else i + 1] * len(pairs)
    return (np.array(segs, dtype=np.float64).reshape(-1, 4), np.array(polygon, dtype=np.int64))


def obstacle_shape_error(vertices: Any) -> str | None:
    """Why ``vertices`` (a sequence of ``(x, y)``) is not an obstacle, or ``None`` when it is one.

    An obstacle is either a wall — two distinct vertices, one segment — or a simple polygon —
    three or more vertices in either orientation, closed implicitly from the last vertex back to
    the first. Refused: fewer than two vertices, non-finite coordinates, a vertex equal to the
    next one (a zero-length wall or edge; for a polygon also the last equal to the first: the
    closing edge is implied, so repeating the first vertex is an error, not a no-op), all
    vertices on one line (zero area, :data:`DEGENERATE_REL_TOL`), an edge folding back over the
    previous one, and two non-adjacent edges that cross or touch (self-intersection).
    The check is quadratic in the vertex count, so its answers are cached (every world and
    crowd model of a scenario asks about the same shapes).
    """
    return _shape_error(tuple((float(p[0]), float(p[1])) for p in vertices))


@functools.lru_cache(maxsize=1024)
def _shape_error(v: tuple[tuple[float, float], ...]) -> str | None:
    n = len(v)
    if n < 2:
        return f"needs at least two [x, y] vertices, got {n}"
    for j, p in enumerate(v):
        if not (math.isfinite(p[0]) and math.isfinite(p[1])):
            return f"vertices[{j}] is not finite ({_fmt_point(p)})"
    if n == 2:
        if v[0] == v[1]:
            return f"zero-length wall: vertices[1] equals vertices[0] ({_fmt_point(v[0])})"
        return None
    for j in range(n - 1):
        if v[j] == v[j + 1]:
            return (f"vertices[{j + 1}] repeats vertices[{j}] ({_fmt_point(v[j])}):"
                    " a zero-length edge")
    if v[-1] == v[0]:
        return (f"vertices[{n - 1}] repeats vertices[0] ({_fmt_point(v[0])}): a polygon closes"
                " by itself, leave the repeated first vertex out")
    if _collinear(v):
        return "zero area: all its vertices lie on one line (a wall has two vertices)"
    for j in range(n):
        u = _sub(v[j], v[j - 1])
        w = _sub(v[(j + 1) % n], v[j])
        if _cross(u, w) == 0.0 and u[0] * w[0] + u[1] * w[1] < 0.0:
            return f"self-intersecting: it folds back on itself at vertices[{j}]"
    for a in range(n):
        for b in range(a + 2, n):
            if a == 0 and b == n - 1:
                continue                              # adjacent through the closing edge
            if _segments_meet(v[a], v[(a + 1) % n], v[b], v[(b + 1) % n]):
                return (f"self-intersecting: edge vertices[{a}]-vertices[{(a + 1) % n}] meets edge"
                        f" vertices[{b}]-vertices[{(b + 1) % n}]")
    return None


def _fmt_point(p: tuple[float, float]) -> str:
    return f"[{p[0]!r}, {p[1]!r}]"


def _sub(a: tuple[float, float], b: tuple[float, float]) -> tuple[float, float]:
    return (a[0] - b[0], a[1] - b[1])


def _cross(u: tuple[float, float], w: tuple[float, float]) -> float:
    return u[0] * w[1] - u[1] * w[0]


def _collinear(v: tuple[tuple[float, float], ...]) -> bool:
    """Every vertex within ``DEGENERATE_REL_TOL`` of the polygon's size from the line through
    ``v[0]`` and the vertex farthest from it."""
    far = max(v, key=lambda p: math.hypot(*_sub(p, v[0])))
    d = _sub(far, v[0])
    size = math.hypot(*d)
    return all(abs(_cross(d, _sub(p, v[0]))) <= DEGENERATE_REL_TOL * size * size for p in v)


def _segments_meet(p1, p2, q1, q2) -> bool:
    """Whether the closed segments ``p1 p2`` and ``q1 q2`` share a point (orientation tests;
    a zero orientation with the point on the other segment is a touch)."""
    def on(a, b, c) -> bool:          # c, collinear with a b, lies within its bounding box
        return min(a[0], b[0]) <= c[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= c[1] <= max(a[1], b[1])

    d1 = _cross(_sub(q2, q1), _sub(p1, q1))
    d2 = _cross(_sub(q2, q1), _sub(p2, q1))
    d3 = _cross(_sub(p2, p1), _sub(q1, p1))
    d4 = _cross(_sub(p2, p1), _sub(q2, p1))
    if ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and 0 not in (d1, d2, d3, d4):
        return True
    return ((d1 == 0 and on(q1, q2, p1)) or (d2 == 0 and on(q1, q2, p2))
            or (d3 == 0 and on(p1, p2, q1)) or (d4 == 0 and on(p1, p2, q2)))


# --------------------------------------------------------------------------------------- loading
_TOP_KEYS = {"name", "description", "time_step_s", "time_limit_s", "robot", "humans", "crowd",
             "reward", "obstacles"}
_GROUP_KEYS = {"count", "spawn", "radius_m", "v_pref_mps", "circle_radius_m", "noise_m",
               "square_width_m", "square_height_m", "radius_range_m", "v_pref_range_mps"}


def available_scenarios() -> list[str]:
    """Names of the scenarios shipped with the package."""
    root = resources.files("crowdnav_mz.scenarios")
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def load_scenario(name_or_path: str | Path | Scenario, **overrides: Any) -> Scenario:
    """Load a shipped scenario by name (``"complex"``) or a TOML file by path.

    ``overrides`` replace top-level keys or, as ``"table.key"``/``table__key``, keys of a table:
    ``load_scenario("complex", **{"robot.visible": True})``.
    """
    if isinstance(name_or_path, Scenario):
        scenario = name_or_path
        if not overrides:
            return scenario
        data, source = scenario_to_dict(scenario), scenario.source
    else:
        text, source = _read_scenario_text(name_or_path)
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ScenarioError(f"{source}: not valid TOML: {exc}") from exc
    for key, value in overrides.items():
        table, _, sub = key.replace("__", ".").partition(".")
        if sub:
            if table not in ("robot", "crowd", "reward"):
                raise ScenarioError(f"override {key!r}: unknown table {table!r}")
            data.setdefault(table, {})[sub] = value
        else:
            data[table] = value
    return _parse(data, source)


def _read_scenario_text(name_or_path: str | Path) -> tuple[str, str]:
    """The text of a scenario file (a ``.toml`` path or any existing file) or of a shipped
    scenario (a name), and the source it is reported under."""
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.is_file():
        if path.is_dir():
            raise ScenarioError(f"scenario file {str(path)!r} is a directory, not a scenario file")
        if not path.is_file():
            raise ScenarioError(f"scenario file {str(path)!r} does not exist")
        try:
            return path.read_text(encoding="utf-8"), str(path)
        except UnicodeDecodeError as exc:
            raise ScenarioError(f"scenario file {str(path)!r} is not UTF-8 text: {exc}") from exc
        except OSError as exc:
            raise ScenarioError(f"scenario file {str(path)!r} cannot be read: {exc.strerror}") from exc
    name = str(name_or_path)
    resource = resources.files("crowdnav_mz.scenarios") / f"{name}.toml"
    if not resource.is_file():
        what = f"{name!r} is a directory, not a scenario file" if path.is_dir() else \
            f"unknown scenario {name!r}"
        raise ScenarioError(f"{what}; shipped scenarios: {', '.join(available_scenarios())}"
                            " (or give a path to a .toml file)")
    return resource.read_text(), name


def scenario_to_dict(s: Scenario) -> dict[str, Any]:
    """``s`` as plain data (what checkpoints store; ``load_scenario`` reads it back)."""
    from dataclasses import asdict

    data = asdict(s)
    data.pop("source")
    data["obstacles"] = [{"vertices": [list(v) for v in o.vertices]} for o in s.obstacles]
    data["robot"]["start"] = list(s.robot.start)
    data["robot"]["goal"] = list(s.robot.goal)
    data["humans"] = [asdict(g) for g in s.humans]
    return data


def _check_keys(table: dict[str, Any], allowed: set[str], where: str) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ScenarioError(f"unknown key{'s' if len(unknown) > 1 else ''}"
                            f" {', '.join(repr(f'{where}{k}') for k in unknown)};"
                            f" allowed: {', '.join(sorted(allowed))}")


_BOUNDS = {"length": (COORDINATE_LIMIT_M, "COORDINATE_LIMIT_M", " m"),
           "speed": (MAX_SPEED_MPS, "MAX_SPEED_MPS", " m/s")}
"""Upper bounds of ``_number(..., bound=...)``: value, the constant's name, unit."""


def _number(value: Any, key: str, *, positive: bool = False, nonneg: bool = False,
            bound: str | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"{key} must be a number, got {value!r}")
    try:
        x = float(value)
    except OverflowError:                       # an integer beyond the float range
        x = math.inf
    if not math.isfinite(x):
        raise ScenarioError(f"{key} must be finite, got {value!r}")
    if positive and x <= 0:
        raise ScenarioError(f"{key} must be > 0, got {value!r}")
    if nonneg and x < 0:
        raise ScenarioError(f"{key} must be >= 0, got {value!r}")
    if bound is not None:
        limit, name, unit = _BOUNDS[bound]
        if abs(x) > limit:
            allowed = f"<= {limit:g}" if positive or nonneg else f"within ±{limit:g}"
            raise ScenarioError(f"{key} must be {allowed}{unit} (scenario.{name}), got {value!r}")
    return x


def _integer(value: Any, key: str, *, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ScenarioError(f"{key} must be an integer, got {value!r}")
    if value < minimum:
        raise ScenarioError(f"{key} must be >= {minimum}, got {value!r}")
    return int(value)


def _point(value: Any, key: str) -> tuple[float, float]:
    """A position ``[x, y]``, each coordinate within ``±COORDINATE_LIMIT_M``."""
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ScenarioError(f"{key} must be a pair [x, y], got {value!r}")
    return (_number(value[0], f"{key}[0]", bound="length"),
            _number(value[1], f"{key}[1]", bound="length"))


def _range(value: Any, key: str, bound: str) -> tuple[float, float] | None:
    """``[low, high]`` with ``0 < low <= high`` (both within ``bound``), or ``None``."""
    if value is None:
        return None
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ScenarioError(f"{key} must be a pair [low, high], got {value!r}")
    lo = _number(value[0], f"{key}[0]", positive=True, bound=bound)
    hi = _number(value[1], f"{key}[1]", positive=True, bound=bound)
    if lo > hi:
        raise ScenarioError(f"{key} must have low <= high, got {value!r}")
    return (lo, hi)


def _boolean(value: Any, key: str) -> bool:
    if not isinstance(value, bool):
        raise ScenarioError(f"{key} must be true or false, got {value!r}")
    return value


def _choice(value: Any, key: str, options: tuple[str, ...]) -> str:
    if value not in options:
        raise ScenarioError(f"{key} must be one of {', '.join(map(repr, options))}, got {value!r}")
    return str(value)


def _policy_name(value: Any, key: str) -> str:
    if not isinstance(value, str) or not value:
        raise ScenarioError(f"{key} must be a policy name or 'module:Class', got {value!r}")
    return value


def _reader(table: dict[str, Any], where: str, defaults: Any):
    """``read(key, check=_number, **options)``: ``table[key]``, else the attribute ``key`` of
    ``defaults``, checked by ``check(value, where + key, **options)``."""
    def read(key: str, check=_number, **options: Any) -> Any:
        return check(table.get(key, getattr(defaults, key)), where + key, **options)
    return read


def _table_reader(data: dict[str, Any], name: str, defaults: Any):
    """The :func:`_reader` of the table ``data[name]`` (a table of ``defaults``' fields)."""
    table = data.get(name, {})
    if not isinstance(table, dict):
        raise ScenarioError(f"{name} must be a table")
    _check_keys(table, set(type(defaults).__dataclass_fields__), f"{name}.")
    return _reader(table, f"{name}.", defaults)


def _parse(data: dict[str, Any], source: str) -> Scenario:
    _check_keys(data, _TOP_KEYS, "")
    if "name" not in data:
        raise ScenarioError(f"{source}: missing key 'name'")
    name = data["name"]
    if not isinstance(name, str) or not name:
        raise ScenarioError(f"name must be a non-empty string, got {name!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ScenarioError(f"description must be a string, got {description!r}")
    dt = _number(data.get("time_step_s", DEFAULT_TIME_STEP_S), "time_step_s", positive=True)
    lo, hi = TIME_STEP_RANGE_S
    if not lo <= dt <= hi:
        raise ScenarioError(f"time_step_s must be between {lo:g} and {hi:g} s"
                            f" (scenario.TIME_STEP_RANGE_S), got {dt!r}")
    limit = _number(data.get("time_limit_s", 30.0), "time_limit_s", positive=True)
    if limit < dt:
        raise ScenarioError(f"time_limit_s ({limit}) must be at least time_step_s ({dt})")
    if limit / dt > MAX_EPISODE_STEPS:
        raise ScenarioError(f"time_limit_s / time_step_s = {limit:g} / {dt:g} = {limit / dt:.6g}"
                            f" steps; an episode may have at most {MAX_EPISODE_STEPS}"
                            " (scenario.MAX_EPISODE_STEPS): lower time_limit_s or raise time_step_s")

    r = _table_reader(data, "robot", RobotSpec())
    robot = RobotSpec(radius_m=r("radius_m", positive=True, bound="length"),
                      v_pref_mps=r("v_pref_mps", positive=True, bound="speed"),
                      start=r("start", _point), goal=r("goal", _point), heading_rad=r("heading_rad"),
                      kinematics=r("kinematics", _choice, options=KINEMATICS),
                      visible=r("visible", _boolean),
                      wall_nodes=(None if data.get("robot", {}).get("wall_nodes") is None
                                  else r("wall_nodes", _integer)),
                      wall_range_m=r("wall_range_m", positive=True, bound="length"))

    groups_raw = data.get("humans", [])
    if not isinstance(groups_raw, list):
        raise ScenarioError("humans must be an array of tables ([[humans]])")
    groups = []
    for i, g in enumerate(groups_raw):
        where = f"humans[{i}]."
        if not isinstance(g, dict):
            raise ScenarioError(f"humans[{i}] must be a table")
        _check_keys(g, _GROUP_KEYS, where)
        if "count" not in g or "spawn" not in g:
            raise ScenarioError(f"{where}count and {where}spawn are required")
        h = _reader(g, where, HumanGroup(count=0, spawn="circle"))
        group = HumanGroup(
            count=h("count", _integer), spawn=h("spawn", _choice, options=SPAWN_RULES),
            radius_m=h("radius_m", positive=True, bound="length"),
            v_pref_mps=h("v_pref_mps", positive=True, bound="speed"),
            circle_radius_m=h("circle_radius_m", positive=True, bound="length"),
            noise_m=h("noise_m", nonneg=True, bound="length"),
            square_width_m=h("square_width_m", positive=True, bound="length"),
            square_height_m=(None if g.get("square_height_m") is None else
                             h("square_height_m", positive=True, bound="length")),
            radius_range_m=h("radius_range_m", _range, bound="length"),
            v_pref_range_mps=h("v_pref_range_mps", _range, bound="speed"))
        if group.spawn == "circle":
            _check_extent(group.circle_radius_m + group.noise_m,
                          f"{where}circle_radius_m + {where}noise_m")
        groups.append(group)

    c = _table_reader(data, "crowd", CrowdSpecData())
    crowd = CrowdSpecData(
        policy=c("policy", _policy_name), non_stop=c("non_stop", _boolean),
        goal_reach_steps=c("goal_reach_steps", _integer, minimum=1),
        spawn_clearance_m=c("spawn_clearance_m", nonneg=True),
        new_goal_clearance_m=c("new_goal_clearance_m", nonneg=True),
        new_goal_circle_radius_m=c("new_goal_circle_radius_m", positive=True, bound="length"),
        new_goal_noise_m=c("new_goal_noise_m", nonneg=True, bound="length"))
    _check_extent(crowd.new_goal_circle_radius_m + crowd.new_goal_noise_m,
                  "crowd.new_goal_circle_radius_m + crowd.new_goal_noise_m")

    w = _table_reader(data, "reward", RewardSpec())
    reward = RewardSpec(success=w("success"), collision=w("collision"), progress=w("progress"),
                        discomfort_dist_m=w("discomfort_dist_m", nonneg=True),
                        discomfort=w("discomfort", nonneg=True))

    obstacles = []
    obs_raw = data.get("obstacles", [])
    if not isinstance(obs_raw, list):
        raise ScenarioError("obstacles must be an array of tables ([[obstacles]])")
    for i, o in enumerate(obs_raw):
        if not isinstance(o, dict):
            raise ScenarioError(f"obstacles[{i}] must be a table")
        _check_keys(o, {"vertices"}, f"obstacles[{i}].")
        verts = o.get("vertices")
        if not isinstance(verts, list) or len(verts) < 2:
            raise ScenarioError(f"obstacles[{i}].vertices must list at least two [x, y] points")
        obstacle = Obstacle(tuple(_point(v, f"obstacles[{i}].vertices[{j}]")
                                  for j, v in enumerate(verts)))
        problem = obstacle_shape_error(obstacle.vertices)
        if problem is not None:
            raise ScenarioError(f"obstacles[{i}].vertices: {problem}")
        obstacles.append(obstacle)

    if robot.wall_nodes is None:
        robot = replace(robot, wall_nodes=DEFAULT_WALL_NODES if obstacles else 0)
    scenario = Scenario(name=name, description=description, time_step_s=dt, time_limit_s=limit,
                        robot=robot, humans=tuple(groups), crowd=crowd, reward=reward,
                        obstacles=tuple(obstacles), source=source)
    _check_capacity(scenario)
    _check_robot_clear_of_obstacles(scenario)
    return scenario


def _check_extent(extent: float, key: str) -> None:
    """A spawn region reaching ``extent`` from the origin stays within the coordinate bound."""
    if extent > COORDINATE_LIMIT_M:
        raise ScenarioError(f"{key} = {extent:g} m must be <= {COORDINATE_LIMIT_M:g} m"
                            " (scenario.COORDINATE_LIMIT_M)")


def _check_robot_clear_of_obstacles(s: Scenario) -> None:
    """The robot's start and goal are outside every obstacle and at least ``robot.radius_m``
    from its edges (the distance of :func:`crowdnav_mz._kernels.signed_wall_distance`, the one
    the world's contact test uses): otherwise an episode collides at its first step, or its
    goal cannot be reached."""
    if not s.obstacles:
        return
    from crowdnav_mz import _kernels

    r = s.robot.radius_m
    for i, o in enumerate(s.obstacles):
        walls, closed = obstacle_edges([o.vertices])
        for key, point in (("robot.start", s.robot.start), ("robot.goal", s.robot.goal)):
            d = float(_kernels.signed_wall_distance(point[0], point[1], walls, closed))
            if d < 0.0:
                raise ScenarioError(f"{key} {_fmt_point(point)} is inside obstacles[{i}]")
            if d < r:
                raise ScenarioError(f"{key} {_fmt_point(point)} is {d:.6g} m from obstacles[{i}],"
                                    f" closer than robot.radius_m = {r:g}")


def _check_capacity(s: Scenario) -> None:
    """Reject crowds that cannot fit their spawn region, by a dense-packing bound.

    Points that must stay ``min_gap`` apart occupy at least a hexagonal cell of area
    ``sqrt(3)/2 * min_gap**2`` each. A circle group places ``2 * count`` such points (starts and
    their mirrored goals) in an annulus of width ``2 * noise + min_gap``; a square or static group
    places ``count`` starts in the ``(w + min_gap)**2`` square. Random rejection sampling fills
    roughly half of that bound, so an over-full group that passes this check still fails at reset
    with an error naming it.
    """
    clearance = s.crowd.spawn_clearance_m
    for i, g in enumerate(s.humans):
        min_gap = 2 * g.max_radius_m + clearance
        cell = math.sqrt(3) / 2 * min_gap**2
        if g.spawn == "circle":
            area = 2 * math.pi * g.circle_radius_m * (2 * g.noise_m + min_gap)
            capacity = int(area / cell / 2)
        else:
            capacity = int((g.square_width_m + min_gap) * (g.height_m + min_gap) / cell)
        if g.count > capacity:
            raise ScenarioError(f"humans[{i}].count = {g.count}: humans of radius"
                                f" {g.max_radius_m} m cannot be spawned {clearance} m apart in"
                                f" their {g.spawn} region (at most {capacity} fit)")


# ---------------------------------------------------------------------------------------- spawning
def spawn_humans(s: Scenario, rng: np.random.Generator, radii: np.ndarray | None = None,
                 tables: SpawnTables | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Draw every human's start and goal ``(n, 2)`` by the scenario's spawn rules (the compiled
    rejection sampler :func:`crowdnav_mz._kernels.spawn`), for the humans' ``radii`` of the
    episode (default: the scenario's fixed radii). ``tables``: :func:`spawn_tables` of ``s``,
    computed once by a caller that spawns often (the batched world).

    Raises :class:`ScenarioError` naming the group when rejection sampling cannot place a human.
    """
    from crowdnav_mz import _kernels

    n = s.n_humans
    starts = np.zeros((n, 2))
    goals = np.zeros((n, 2))
    t = tables if tables is not None else spawn_tables(s)
    arrays = t.arrays
    if radii is not None:
        arrays = (arrays[0], np.asarray(radii, dtype=np.float64), *arrays[2:])
    failed = _kernels.spawn(rng, *arrays, t.robot_radius, t.robot_start, t.robot_goal,
                            float(s.crowd.spawn_clearance_m), MAX_SPAWN_TRIES, t.walls, t.closed,
                            starts, goals)
    if failed >= 0:
        raise spawn_failure(s, failed)
    return starts, goals


def spawn_failure(s: Scenario, failed: int) -> ScenarioError:
    """The error for a spawn in which human ``failed`` could not be placed."""
    gi = int(np.searchsorted(np.cumsum([g.count for g in s.humans]), failed, side="right"))
    return ScenarioError(f"humans[{gi}]: could not place human {failed} ({s.humans[gi].spawn}"
                         f" spawn) at least {s.crowd.spawn_clearance_m} m from the others after"
                         f" {MAX_SPAWN_TRIES} tries; lower humans[{gi}].count or"
                         " crowd.spawn_clearance_m")


@dataclass(frozen=True)
class SpawnTables:
    """A scenario's spawn and goal-renewal parameters as the compiled samplers take them."""

    arrays: tuple[np.ndarray, ...]   # per human: rule code, radius, circle radius, noise, width, height
    robot_radius: float
    robot_start: np.ndarray
    robot_goal: np.ndarray
    walls: np.ndarray
    closed: np.ndarray


def spawn_tables(s: Scenario) -> SpawnTables:
    """The :class:`SpawnTables` of ``s``."""
    def per_human(attr: str) -> np.ndarray:
        return np.array([getattr(g, attr) for g in s.humans for _ in range(g.count)], dtype=np.float64)

    rule = np.array([SPAWN_RULES.index(r) for r in s.human_spawn_rules()], dtype=np.int64)
    arrays = (rule, s.human_radii(), per_human("circle_radius_m"), per_human("noise_m"),
              per_human("square_width_m"), per_human("height_m"))
    return SpawnTables(arrays=arrays, robot_radius=float(s.robot.radius_m),
                       robot_start=np.array(s.robot.start, dtype=np.float64),
                       robot_goal=np.array(s.robot.goal, dtype=np.float64),
                       walls=s.wall_segments(), closed=s.wall_closed())


def draw_new_goal(s: Scenario, rng: np.random.Generator, human: int, goals: np.ndarray,
                  robot_goal: np.ndarray, tables: SpawnTables | None = None) -> np.ndarray:
    """A non-stop human's next goal: on the crowd's goal circle with the same noise, at least
    ``new_goal_clearance_m`` from every other current goal (the robot's included).

    Falls back to the last draw if no clear point is found in ``MAX_SPAWN_TRIES`` tries (a goal
    is a target, not a body, so an overlap there cannot cause a collision by itself).
    ``tables``: :func:`spawn_tables` of ``s``, for a caller that renews goals often.
    """
    from crowdnav_mz import _kernels

    c = s.crowd
    t = tables if tables is not None else spawn_tables(s)
    margin = float(t.arrays[1][human]) + c.spawn_clearance_m
    gx, gy = _kernels.new_goal(rng, int(human), goals, robot_goal, c.new_goal_circle_radius_m,
                               c.new_goal_noise_m, c.new_goal_clearance_m, MAX_SPAWN_TRIES,
                               t.walls, t.closed, margin)
    return np.array([gx, gy])
