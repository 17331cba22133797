"""A small, dependency-light renderer for the 2-D crowd world.

Everything the caller passes is in world units (metres, radians); pixels appear only inside the
drawing code. The world rectangle ``extent_m = (xmin, xmax, ymin, ymax)`` is mapped onto the
image with one uniform scale (circles stay round): if the aspect ratios of ``extent_m`` and
``size_px`` differ, the world is centred and the spare margin is left blank. The y axis points
up on screen.

Only numpy is imported at module import time; Pillow is imported inside the functions that
draw or write, and pygame only by :class:`HumanWindow`.

Public API
----------
* :func:`draw_frame` -- one RGB frame, ``uint8`` array of shape ``(H, W, 3)``.
* :func:`write_gif` -- an animated GIF from a list of frames, written atomically.
* :class:`HumanWindow` -- a pygame window for ``render_mode="human"``.
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from crowdnav_mz.files import write_atomically

__all__ = ["DEFAULT_EXTENT_M", "DEFAULT_SIZE_PX", "BACKGROUND_COLOR", "ROBOT_COLOR", "GOAL_COLOR",
           "HUMAN_PALETTE", "draw_frame", "world_to_pixel", "write_gif", "HumanWindow"]

DEFAULT_EXTENT_M: tuple[float, float, float, float] = (-6.0, 6.0, -6.0, 6.0)
"""Default world rectangle ``(xmin, xmax, ymin, ymax)`` in metres."""

DEFAULT_SIZE_PX: tuple[int, int] = (600, 600)
"""Default image size ``(width, height)`` in pixels."""

BACKGROUND_COLOR = (255, 255, 255)
GRID_COLOR = (236, 236, 236)
OUTLINE_COLOR = (40, 40, 40)
ROBOT_COLOR = (255, 196, 0)
"""Fill colour of the robot disc (gold)."""
ROBOT_OUTLINE_COLOR = (120, 80, 0)
HEADING_COLOR = (20, 20, 20)
GOAL_COLOR = (220, 20, 20)
"""Colour of the robot's goal star."""
OBSTACLE_FILL = (150, 150, 150)
OBSTACLE_OUTLINE = (70, 70, 70)
WALL_NODE_COLOR = (150, 20, 20)
TEXT_COLOR = (0, 0, 0)

HUMAN_PALETTE: tuple[tuple[int, int, int], ...] = (
    (114, 158, 206), (255, 158, 74), (103, 191, 92), (237, 102, 93), (173, 139, 201),
    (168, 120, 110), (237, 151, 202), (162, 162, 162), (205, 204, 93), (109, 204, 218))
"""Default human fill colours, cycled by human index (robot excluded)."""

_MIN_SIZE_PX = 16
_MAX_SIZE_PX = 8192
_MAX_GRID_LINES = 200


# ------------------------------------------------------------------------- validation helpers
def _as_float_array(name: str, value: Any) -> np.ndarray:
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numeric array-like, got {type(value).__name__}") from exc


def _shaped(name: str, value: Any, shape: tuple[int | None, ...], wanted: str,
            finite: bool = True) -> np.ndarray:
    """``value`` as a float64 array of ``shape`` (``None``: any length), else ``ValueError``
    ``"{name} must have shape {wanted}"``; with ``finite``, every entry finite."""
    arr = _as_float_array(name, value)
    if arr.ndim != len(shape) or any(k is not None and k != m for k, m in zip(shape, arr.shape)):
        raise ValueError(f"{name} must have shape {wanted}, got {arr.shape}")
    if finite:
        _check_finite(name, arr)
    return arr


def _check_finite(name: str, arr: np.ndarray) -> None:
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))
        where = tuple(int(i) for i in bad[0]) if bad.size else ()
        raise ValueError(f"{name} must be finite; found a non-finite value at index {where}")


def _validate_extent(extent_m: Any) -> tuple[float, float, float, float]:
    if extent_m is None:
        return DEFAULT_EXTENT_M
    ext = _as_float_array("extent_m", extent_m)
    if ext.shape != (4,):
        raise ValueError(f"extent_m must be (xmin, xmax, ymin, ymax), got an array of shape"
                         f" {ext.shape}")
    _check_finite("extent_m", ext)
    xmin, xmax, ymin, ymax = (float(v) for v in ext)
    if not (xmax > xmin and ymax > ymin):
        raise ValueError(f"extent_m must satisfy xmin < xmax and ymin < ymax,"
                         f" got {tuple(ext.tolist())}")
    return xmin, xmax, ymin, ymax


def _validate_size(size_px: Any) -> tuple[int, int]:
    try:
        w, h = size_px
    except (TypeError, ValueError) as exc:
        raise ValueError(f"size_px must be a (width, height) pair, got {size_px!r}") from exc
    for label, v in (("width", w), ("height", h)):
        if not _MIN_SIZE_PX <= _validate_int(f"size_px {label}", v) <= _MAX_SIZE_PX:
            raise ValueError(f"size_px {label} must be in [{_MIN_SIZE_PX}, {_MAX_SIZE_PX}],"
                             f" got {int(v)}")
    return int(w), int(h)


def _validate_int(name: str, value: Any) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an int, got {value!r}")
    return int(value)


def _validate_lines(text: Any) -> list[str]:
    if text is None:
        return []
    if isinstance(text, str):
        return text.splitlines() or [text]
    try:
        lines = list(text)
    except TypeError as exc:
        raise ValueError(f"text must be a sequence of strings, got {type(text).__name__}") from exc
    out: list[str] = []
    for i, line in enumerate(lines):
        if not isinstance(line, str):
            raise ValueError(f"text[{i}] must be a str, got {type(line).__name__}")
        out.extend(line.splitlines() or [""])
    return out


# ----------------------------------------------------------------------------------- geometry
class _Transform:
    """World (metres, y up) to pixel (x right, y down) mapping with a uniform scale."""

    __slots__ = ("scale", "ox", "oy", "xmin", "ymax")

    def __init__(self, extent: tuple[float, float, float, float], size: tuple[int, int]):
        xmin, xmax, ymin, ymax = extent
        w, h = size
        self.scale = min(w / (xmax - xmin), h / (ymax - ymin))
        # centre the world rectangle in the image
        self.ox = 0.5 * (w - (xmax - xmin) * self.scale)
        self.oy = 0.5 * (h - (ymax - ymin) * self.scale)
        self.xmin = xmin
        self.ymax = ymax

    def points(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=np.float64)
        out = np.empty_like(xy)
        out[..., 0] = self.ox + (xy[..., 0] - self.xmin) * self.scale
        out[..., 1] = self.oy + (self.ymax - xy[..., 1]) * self.scale
        return out


def world_to_pixel(xy: Any, *, extent_m: Any = None, size_px: Any = DEFAULT_SIZE_PX) -> np.ndarray:
    """Project world points ``(..., 2)`` (metres) to pixel coordinates ``(..., 2)``.

    Pixel coordinates are ``(column, row)`` floats, the same mapping :func:`draw_frame` uses:
    the pixel containing a point is ``frame[int(row), int(col)]``.
    """
    arr = _as_float_array("xy", xy)
    if arr.ndim == 0 or arr.shape[-1] != 2:
        raise ValueError(f"xy must have shape (..., 2), got {arr.shape}")
    return _Transform(_validate_extent(extent_m), _validate_size(size_px)).points(arr)


def _blend(color: Sequence[int], toward: Sequence[int], t: float) -> tuple[int, int, int]:
    """Mix ``color`` with ``toward`` by fraction ``t`` (0 keeps ``color``)."""
    return tuple(int(round(c + (b - c) * t)) for c, b in zip(color, toward))  # type: ignore[return-value]


def _star(cx: float, cy: float, r_out: float, r_in: float, n: int = 5) -> list[tuple[float, float]]:
    pts = []
    for k in range(2 * n):
        r = r_out if k % 2 == 0 else r_in
        a = -math.pi / 2 + k * math.pi / n
        pts.append((cx + r * math.cos(a), cy + r * math.sin(a)))
    return pts


@functools.lru_cache(maxsize=4)
def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except (TypeError, OSError, AttributeError):  # Pillow without FreeType / old Pillow
        return ImageFont.load_default()


@functools.lru_cache(maxsize=512)
def _label_mask(label: str, font_size: int):
    """An ``L`` mask of ``label`` (cached: pasting it is ~10x faster than drawing text)."""
    from PIL import Image, ImageDraw

    font = _font(font_size)
    _, _, right, bottom = font.getbbox(label)
    mask = Image.new("L", (max(1, int(right)), max(1, int(bottom))), 0)
    ImageDraw.Draw(mask).text((0, 0), label, fill=255, font=font)
    return mask


# --------------------------------------------------------------------------------- draw_frame
def draw_frame(*, positions: Any, radii: Any, robot_index: int | None = 0,
               robot_heading: float | None = None, robot_goal: Any = None, human_goals: Any = None,
               trails: Any = None, colors: Any = None, obstacles: Sequence[Any] = (),
               extent_m: Any = None, size_px: Any = DEFAULT_SIZE_PX, text: Sequence[str] | str = (),
               inset: Mapping[str, Any] | None = None, wall_points: Any = None,
               wall_colors: Any = None) -> np.ndarray:
    """Draw one frame of the crowd world and return it as a ``uint8`` array ``(H, W, 3)``.

    Parameters (world units are metres, angles radians)
    ----------------------------------------------------
    positions : ``(n, 2)`` agent centres, finite.
    radii : ``(n,)`` agent radii, finite and > 0.
    robot_index : index of the robot among the ``n`` agents (drawn as a gold disc), or ``None``
        for a frame with humans only.
    robot_heading : robot heading angle (0 = +x, counter-clockwise); draws a heading tick.
    robot_goal : ``(2,)`` robot goal, drawn as a red star.
    human_goals : ``(n, 2)`` goals for every agent (the robot's row is ignored), drawn as faint
        dots in each human's colour.
    trails : ``(T, n, 2)`` past positions, oldest first; drawn as polylines that fade with age.
        Non-finite points are gaps (e.g. an agent that did not exist yet).
    colors : ``(n, 3)`` RGB floats in ``[0, 1]`` overriding the human fill colours (the robot's
        row is ignored).
    obstacles : sequence of ``(k, 2)`` arrays: a thick segment when ``k == 2`` (a wall), else the
        polygon through the vertices, filled as it is (a non-convex polygon keeps its notches:
        never its convex hull), the shape the world collides with. A shape that
        :func:`crowdnav_mz.scenario.obstacle_shape_error` refuses raises ``ValueError``.
    extent_m : ``(xmin, xmax, ymin, ymax)`` world rectangle; default ``(-6, 6, -6, 6)``.
    size_px : ``(width, height)`` of the image; the returned array is ``(height, width, 3)``.
    text : lines drawn in the top-left corner (a single ``str`` is split on newlines).
    inset : ``{"values": 1-D array, "current": int, "label": str}`` -- a small line plot in a
        bottom-right panel with the ``current`` step marked; ``current`` and ``label`` are
        optional. Non-finite values are left out of the curve.
    wall_points : ``(k, 2)`` points on the obstacles the robot sees (its wall nodes' closest
        points), drawn as diamonds joined to the robot by a thin line.
    wall_colors : ``(k, 3)`` RGB floats in ``[0, 1]`` for them (default dark red).

    Raises ``ValueError`` naming the offending argument on bad shapes or values.
    """
    # ---- validate ---------------------------------------------------------------------------
    pos = _shaped("positions", positions, (None, 2), "(n, 2)")
    n = pos.shape[0]
    rad = _shaped("radii", radii, (n,), f"({n},) to match positions")
    if n and np.any(rad <= 0):
        raise ValueError(f"radii must be > 0, got min {float(rad.min())}")

    if robot_index is not None:
        robot_index = _validate_int("robot_index", robot_index)
        if not 0 <= robot_index < n:
            raise ValueError(f"robot_index must be in [0, {n}) for {n} agents, got {robot_index}")

    heading: float | None = None
    if robot_heading is not None:
        if robot_index is None:
            raise ValueError("robot_heading was given but robot_index is None")
        try:
            heading = float(robot_heading)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"robot_heading must be a float, got {robot_heading!r}") from exc
        if not math.isfinite(heading):
            raise ValueError(f"robot_heading must be finite, got {heading}")

    goal = None if robot_goal is None else _shaped("robot_goal", robot_goal, (2,), "(2,)")
    hgoals = (None if human_goals is None
              else _shaped("human_goals", human_goals, (n, 2), f"({n}, 2)"))
    tr = (None if trails is None  # non-finite points are gaps
          else _shaped("trails", trails, (None, n, 2), f"(T, {n}, 2)", finite=False))
    cols = None if colors is None else _shaped("colors", colors, (n, 3), f"({n}, 3)")
    if cols is not None and (np.any(cols < 0.0) or np.any(cols > 1.0)):
        raise ValueError("colors must be RGB floats in [0, 1]")

    wpts = (np.zeros((0, 2)) if wall_points is None
            else _shaped("wall_points", wall_points, (None, 2), "(k, 2)"))
    wcols = (np.tile(np.array(WALL_NODE_COLOR, float) / 255, (len(wpts), 1)) if wall_colors is None
             else _shaped("wall_colors", wall_colors, (len(wpts), 3), f"({len(wpts)}, 3)"))
    if np.any(wcols < 0.0) or np.any(wcols > 1.0):
        raise ValueError("wall_colors must be RGB floats in [0, 1]")

    if obstacles is None:
        obstacles = ()
    obs_list: list[np.ndarray] = []
    try:
        obs_iter = list(obstacles)
    except TypeError as exc:
        raise ValueError(f"obstacles must be a sequence of (k, 2) arrays,"
                         f" got {type(obstacles).__name__}") from exc
    for i, ob in enumerate(obs_iter):
        arr = _as_float_array(f"obstacles[{i}]", ob)
        if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 2:
            raise ValueError(f"obstacles[{i}] must have shape (k, 2) with k >= 2, got {arr.shape}")
        _check_finite(f"obstacles[{i}]", arr)
        obs_list.append(arr)
    if obs_list:                          # then the geometry, as the world checks it
        from crowdnav_mz.scenario import obstacle_shape_error

        for i, arr in enumerate(obs_list):
            problem = obstacle_shape_error(arr.tolist())
            if problem is not None:
                raise ValueError(f"obstacles[{i}]: {problem}")

    extent = _validate_extent(extent_m)
    size = _validate_size(size_px)
    lines = _validate_lines(text)
    inset_spec = _validate_inset(inset)

    # ---- draw -------------------------------------------------------------------------------
    from PIL import Image, ImageDraw

    tf = _Transform(extent, size)
    s = tf.scale
    img = Image.new("RGB", size, BACKGROUND_COLOR)
    d = ImageDraw.Draw(img)

    _draw_grid(d, tf, extent)

    for arr in obs_list:
        pts = [tuple(p) for p in tf.points(arr).tolist()]
        if len(pts) >= 3:
            d.polygon(pts, fill=OBSTACLE_FILL, outline=OBSTACLE_OUTLINE)
        else:
            d.line(pts, fill=OBSTACLE_OUTLINE, width=max(2, int(round(0.06 * s))))

    human_fill: list[tuple[int, int, int]] = []
    hi = 0
    for i in range(n):
        if i == robot_index:
            human_fill.append(ROBOT_COLOR)
            continue
        if cols is not None:
            human_fill.append(tuple(int(round(c * 255)) for c in cols[i]))  # type: ignore[arg-type]
        else:
            human_fill.append(HUMAN_PALETTE[hi % len(HUMAN_PALETTE)])
        hi += 1

    # trails: fading short polylines, oldest segments palest
    if tr is not None and tr.shape[0] >= 2:
        tp = tf.points(tr)  # (T, n, 2) pixels
        ok = np.all(np.isfinite(tr), axis=2)  # (T, n)
        n_seg = tp.shape[0] - 1
        width = max(1, int(round(0.03 * s)))
        seg_ok = (ok[:-1] & ok[1:]).tolist()  # (n_seg, n)
        # segments are grouped into a few fade levels, each run drawn as one polyline;
        # level 0 (newest) mixes in 25 % background, the oldest level up to 90 %
        n_lev = min(n_seg, 6)
        age = (n_seg - 1 - np.arange(n_seg)) / max(1, n_seg - 1)  # 0 newest .. 1 oldest
        level = np.minimum((age * n_lev).astype(int), n_lev - 1).tolist()
        fade = 0.25 + 0.65 * (np.arange(n_lev) + 0.5) / n_lev
        bg = np.asarray(BACKGROUND_COLOR, dtype=np.float64)
        tpl = tp.tolist()
        for i in range(n):
            base = np.asarray(ROBOT_OUTLINE_COLOR if i == robot_index else human_fill[i], float)
            lev_cols = [tuple(c) for c in np.rint(base + (bg - base) * fade[:, None]).astype(int).tolist()]
            k = 0
            while k < n_seg:
                if not seg_ok[k][i]:
                    k += 1
                    continue
                k_end = k
                while k_end + 1 < n_seg and seg_ok[k_end + 1][i] and level[k_end + 1] == level[k]:
                    k_end += 1
                pts = [tuple(tpl[j][i]) for j in range(k, k_end + 2)]
                d.line(pts, fill=lev_cols[level[k]], width=width, joint="curve" if width > 2 else None)
                k = k_end + 1

    # human goals: faint dots
    if hgoals is not None:
        gp = tf.points(hgoals)
        gr = max(2.0, 0.06 * s)
        for i in range(n):
            if i == robot_index:
                continue
            c = _blend(human_fill[i], BACKGROUND_COLOR, 0.45)
            x, y = gp[i]
            d.ellipse([x - gr, y - gr, x + gr, y + gr], fill=c)

    # robot goal: red star (under the agents)
    if goal is not None:
        gx, gy = tf.points(goal)
        r_out = max(6.0, 0.25 * s)
        d.polygon(_star(gx, gy, r_out, 0.45 * r_out), fill=GOAL_COLOR, outline=(120, 0, 0))

    # the robot's wall nodes: a line from the robot and a diamond at each seen point
    if len(wpts):
        wp = tf.points(wpts)
        rx, ry = tf.points(pos[robot_index]) if robot_index is not None else (None, None)
        dr = max(3.0, 0.12 * s)
        for (x, y), c in zip(wp.tolist(), wcols.tolist()):
            rgb = tuple(int(round(v * 255)) for v in c)
            if rx is not None:
                d.line([(rx, ry), (x, y)], fill=_blend(rgb, BACKGROUND_COLOR, 0.5), width=1)
            d.polygon([(x, y - dr), (x + dr, y), (x, y + dr), (x - dr, y)], fill=rgb,
                      outline=OUTLINE_COLOR)

    # agents
    pp = tf.points(pos)
    rp = rad * s
    label_jobs: list[tuple[float, float, float, str]] = []
    for i in range(n):
        if i == robot_index:
            continue
        x, y = pp[i]
        r = max(1.5, float(rp[i]))
        d.ellipse([x - r, y - r, x + r, y + r], fill=human_fill[i], outline=OUTLINE_COLOR,
                  width=1 if r < 8 else 2)
        # humans are numbered in order, skipping the robot (agent 1 is human_0 when the robot is 0)
        k = i if robot_index is None or i < robot_index else i - 1
        label_jobs.append((x, y, r, str(k)))

    if robot_index is not None:
        x, y = pp[robot_index]
        r = max(2.0, float(rp[robot_index]))
        d.ellipse([x - r, y - r, x + r, y + r], fill=ROBOT_COLOR, outline=ROBOT_OUTLINE_COLOR,
                  width=1 if r < 8 else 2)
        if heading is not None:
            ux, uy = math.cos(heading), -math.sin(heading)  # screen y is down
            d.line(
                [(x + 0.35 * r * ux, y + 0.35 * r * uy), (x + 1.45 * r * ux, y + 1.45 * r * uy)],
                fill=HEADING_COLOR,
                width=max(2, int(round(0.15 * r))),
            )

    # labels last, so neighbours never hide them; beside the disc, keeping the centre clean
    if label_jobs:
        font_size = max(8, min(14, int(round(0.18 * s))))
        for x, y, r, label in label_jobs:
            mask = _label_mask(label, font_size)
            off = 0.72 * r
            img.paste(TEXT_COLOR, (int(round(x + off)), int(round(y - off - mask.height))), mask)

    if lines:
        _draw_text_block(d, lines, _font(12))

    if inset_spec is not None:
        _draw_inset(d, inset_spec, size)

    return np.array(img, dtype=np.uint8)


def _draw_grid(d, tf: _Transform, extent) -> None:
    """Light 1 m grid over the world rectangle; the axes x = 0, y = 0 a little darker."""
    xmin, xmax, ymin, ymax = extent
    if (math.floor(xmax) - math.ceil(xmin)) + (math.floor(ymax) - math.ceil(ymin)) > _MAX_GRID_LINES:
        return
    x0, y0 = tf.points(np.array([xmin, ymin]))
    x1, y1 = tf.points(np.array([xmax, ymax]))
    for gx in range(math.ceil(xmin), math.floor(xmax) + 1):
        px = tf.ox + (gx - xmin) * tf.scale
        d.line([(px, y1), (px, y0)], fill=GRID_COLOR if gx else (215, 215, 215), width=1)
    for gy in range(math.ceil(ymin), math.floor(ymax) + 1):
        py = tf.oy + (ymax - gy) * tf.scale
        d.line([(x0, py), (x1, py)], fill=GRID_COLOR if gy else (215, 215, 215), width=1)


def _draw_text_block(d, lines: list[str], font) -> None:
    pad = 4
    x, y = pad + 2, pad + 2
    boxes = [d.textbbox((0, 0), ln or " ", font=font) for ln in lines]
    line_h = max(b[3] for b in boxes) + 2
    width = max(b[2] for b in boxes)
    d.rectangle([x - pad, y - pad, x + width + pad, y + line_h * len(lines) + pad - 2],
                fill=(250, 250, 250), outline=(200, 200, 200))
    for k, ln in enumerate(lines):
        d.text((x, y + k * line_h), ln, fill=TEXT_COLOR, font=font)


def _validate_inset(inset: Any) -> dict[str, Any] | None:
    if inset is None:
        return None
    if not isinstance(inset, Mapping):
        raise ValueError(f"inset must be a dict with 'values', got {type(inset).__name__}")
    unknown = set(inset) - {"values", "current", "label"}
    if unknown:
        raise ValueError(f"inset has unknown keys {sorted(unknown)}; allowed: values, current, label")
    if "values" not in inset:
        raise ValueError("inset must have a 'values' entry (1-D array)")
    vals = _as_float_array("inset['values']", inset["values"])
    if vals.ndim != 1 or vals.shape[0] < 1:
        raise ValueError(f"inset['values'] must be a non-empty 1-D array, got shape {vals.shape}")
    cur = inset.get("current")
    if cur is not None:
        cur = _validate_int("inset['current']", cur)
        if not 0 <= cur < vals.shape[0]:
            raise ValueError(f"inset['current'] must be in [0, {vals.shape[0]}), got {cur}")
    label = "" if inset.get("label") is None else inset["label"]
    if not isinstance(label, str):
        raise ValueError(f"inset['label'] must be a str, got {type(label).__name__}")
    return {"values": vals, "current": cur, "label": label}


def _fmt(v: float) -> str:
    return f"{v:.3g}"


def _draw_inset(d, spec: dict[str, Any], size) -> None:
    w, h = size
    vals: np.ndarray = spec["values"]
    cur: int | None = spec["current"]
    label: str = spec["label"]
    font = _font(10)

    pw = max(60, int(0.36 * w))
    ph = max(40, int(0.22 * h))
    margin = 6
    x0, y0 = w - pw - margin, h - ph - margin
    x1, y1 = w - margin, h - margin
    d.rectangle([x0, y0, x1, y1], fill=(252, 252, 252), outline=(120, 120, 120))

    # plot area inside the panel
    head = 14 if label else 4
    ax0, ax1 = x0 + 34, x1 - 6
    ay0, ay1 = y0 + head, y1 - 6
    if label:
        d.text((x0 + 4, y0 + 2), label, fill=TEXT_COLOR, font=font)

    finite = np.isfinite(vals)
    if not np.any(finite):
        return
    lo, hi = float(vals[finite].min()), float(vals[finite].max())
    if hi - lo < 1e-12:
        lo, hi = lo - 0.5, hi + 0.5
    d.text((x0 + 3, ay0 - 1), _fmt(hi), fill=(90, 90, 90), font=font)
    d.text((x0 + 3, ay1 - 10), _fmt(lo), fill=(90, 90, 90), font=font)
    d.line([(ax0, ay0), (ax0, ay1), (ax1, ay1)], fill=(160, 160, 160), width=1)

    m = vals.shape[0]
    xs = ax0 + (np.arange(m) / max(1, m - 1)) * (ax1 - ax0) if m > 1 else np.array([0.5 * (ax0 + ax1)])
    ys = ay1 - (np.where(finite, vals, lo) - lo) / (hi - lo) * (ay1 - ay0)

    # polyline over runs of finite values
    run: list[tuple[float, float]] = []
    for k in range(m):
        if finite[k]:
            run.append((float(xs[k]), float(ys[k])))
        else:
            if len(run) >= 2:
                d.line(run, fill=(40, 90, 180), width=2)
            run = []
    if len(run) >= 2:
        d.line(run, fill=(40, 90, 180), width=2)
    elif len(run) == 1:
        px, py = run[0]
        d.ellipse([px - 1.5, py - 1.5, px + 1.5, py + 1.5], fill=(40, 90, 180))

    if cur is not None:
        cx = float(xs[cur])
        d.line([(cx, ay0), (cx, ay1)], fill=(200, 200, 200), width=1)
        if finite[cur]:
            cy = float(ys[cur])
            d.ellipse([cx - 3, cy - 3, cx + 3, cy + 3], fill=GOAL_COLOR)
            txt = _fmt(float(vals[cur]))
            tw = d.textbbox((0, 0), txt, font=font)[2]
            d.text((x1 - tw - 4, y0 + 2), txt, fill=GOAL_COLOR, font=font)


# --------------------------------------------------------------------------------- GIF output
def _positive_fps(fps: Any, wanted: str) -> float:
    try:
        fps_f = float(fps)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"fps must be {wanted}, got {fps!r}") from exc
    if not math.isfinite(fps_f) or fps_f <= 0:
        raise ValueError(f"fps must be {wanted}, got {fps!r}")
    return fps_f


def _validate_frames(frames: Any, name: str = "frames") -> list[np.ndarray]:
    if frames is None:
        raise ValueError(f"{name} must be a non-empty list of uint8 (H, W, 3) arrays")
    frames = list(frames)
    if not frames:
        raise ValueError(f"{name} is empty: need at least one frame")
    out = []
    shape0 = None
    for i, f in enumerate(frames):
        arr = np.asarray(f)
        if arr.dtype != np.uint8 or arr.ndim != 3 or arr.shape[2] != 3:
            raise ValueError(f"{name}[{i}] must be a uint8 array of shape (H, W, 3), "
                             f"got dtype {arr.dtype} shape {arr.shape}")
        if shape0 is None:
            shape0 = arr.shape
        elif arr.shape != shape0:
            raise ValueError(f"{name}[{i}] has shape {arr.shape}, but {name}[0] has shape"
                             f" {shape0}: all frames must have the same shape")
        out.append(np.ascontiguousarray(arr))
    return out


def write_gif(frames: Sequence[np.ndarray], path: str | os.PathLike[str], fps: float = 4) -> None:
    """Write ``frames`` (uint8 ``(H, W, 3)``, all one shape) as a looping animated GIF.

    Parent directories are created; the file is written to a temporary file in the same
    directory and moved into place with :func:`os.replace`, so readers never see a partial GIF.
    GIF stores frame delays in 1/100 s, so ``fps`` is rounded to that resolution. Pillow merges
    consecutive identical frames into one longer frame (the total duration is kept).
    """
    arrs = _validate_frames(frames)
    duration_ms = max(10, int(round(1000.0 / _positive_fps(fps, "a positive number") / 10.0)) * 10)

    from PIL import Image

    images = [Image.fromarray(a) for a in arrs]

    def save(file) -> None:
        images[0].save(file, format="GIF", save_all=True, append_images=images[1:],
                       duration=duration_ms, loop=0)

    write_atomically(path, save)


# ------------------------------------------------------------------------ render_mode="human"
class HumanWindow:
    """A pygame window that shows frames, for ``render_mode="human"``.

    pygame is imported when the window is created (``ImportError`` with an install hint when it
    is missing); the display opens at the first :meth:`show`, sized to the frame, and resizes
    when the frame size changes. Closing the window by hand closes it; the next :meth:`show`
    opens it again. Usable as a context manager.
    """

    def __init__(self, caption: str = "crowdnav-mz") -> None:
        try:
            import pygame  # noqa: F401
        except ImportError as exc:
            raise ImportError("render_mode='human' needs pygame: pip install pygame") from exc
        self._pygame = pygame
        self._caption = str(caption)
        self._screen = None
        self._clock = None
        self._size: tuple[int, int] | None = None

    @property
    def is_open(self) -> bool:
        return self._screen is not None

    def show(self, frame: np.ndarray, fps: float | None = None) -> None:
        """Display ``frame`` (uint8 ``(H, W, 3)``); with ``fps`` > 0, wait to keep that rate."""
        arr = _validate_frames([frame], name="frame")[0]
        fps_f = None if fps is None else _positive_fps(fps, "a positive number or None")
        pg = self._pygame
        h, w = arr.shape[:2]
        if self._screen is None or self._size != (w, h):
            if not pg.display.get_init():
                pg.display.init()
            self._screen = pg.display.set_mode((w, h))
            pg.display.set_caption(self._caption)
            self._size = (w, h)
            if self._clock is None:
                self._clock = pg.time.Clock()
        surface = pg.image.frombuffer(arr.tobytes(), (w, h), "RGB")
        self._screen.blit(surface, (0, 0))
        pg.display.flip()
        for event in pg.event.get():
            if event.type == pg.QUIT:
                self.close()
                return
        if fps_f is not None and self._clock is not None:
            self._clock.tick(fps_f)

    def close(self) -> None:
        """Close the window (idempotent)."""
        if self._screen is not None:
            self._pygame.display.quit()
        self._screen = None
        self._size = None
        self._clock = None

    def __enter__(self) -> "HumanWindow":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # best effort
        try:
            if self._screen is not None:
                self.close()
        except Exception:
            pass
