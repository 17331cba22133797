"""Tests for crowdnav_mz.rendering: frames, GIF output, input validation, the pygame window."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from crowdnav_mz.rendering import (
    BACKGROUND_COLOR,
    GOAL_COLOR,
    ROBOT_COLOR,
    HumanWindow,
    draw_frame,
    world_to_pixel,
    write_gif,
)


def _scene(n: int = 5, seed: int = 0):
    rng = np.random.default_rng(seed)
    # a ring keeps agents apart, so no disc covers another's centre
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    pos = np.stack([4 * np.cos(ang), 4 * np.sin(ang)], axis=1)
    radii = np.full(n, 0.3)
    return rng, pos, radii


def _pixel(frame: np.ndarray, xy, **kw) -> tuple[int, int, int]:
    col, row = world_to_pixel(np.asarray(xy, float), **kw)
    return tuple(int(v) for v in frame[int(row), int(col)])


# ---------------------------------------------------------------------------------------------
# frames
# ---------------------------------------------------------------------------------------------


def test_default_frame_dtype_and_shape():
    _, pos, radii = _scene()
    frame = draw_frame(positions=pos, radii=radii)
    assert isinstance(frame, np.ndarray)
    assert frame.dtype == np.uint8
    assert frame.shape == (600, 600, 3)
    assert frame.flags.writeable


@pytest.mark.parametrize("size", [(320, 200), (200, 320), (641, 357)])
def test_size_px_is_width_height(size):
    _, pos, radii = _scene()
    frame = draw_frame(positions=pos, radii=radii, size_px=size)
    w, h = size
    assert frame.shape == (h, w, 3)


def test_robot_colour_at_robot_centre():
    _, pos, radii = _scene(n=6)
    for robot_index in (0, 3):
        frame = draw_frame(positions=pos, radii=radii, robot_index=robot_index, robot_heading=1.0)
        assert _pixel(frame, pos[robot_index]) == ROBOT_COLOR
        # no human is gold
        for j in range(len(pos)):
            if j != robot_index:
                assert _pixel(frame, pos[j]) != ROBOT_COLOR


def test_robot_colour_at_centre_with_non_default_extent_and_size():
    pos = np.array([[12.0, 3.0], [15.0, 7.0]])
    radii = np.array([0.4, 0.3])
    ext = (10.0, 20.0, 0.0, 8.0)
    size = (500, 300)
    frame = draw_frame(positions=pos, radii=radii, extent_m=ext, size_px=size)
    assert _pixel(frame, pos[0], extent_m=ext, size_px=size) == ROBOT_COLOR


def test_colors_override_human_fill():
    _, pos, radii = _scene(n=5)
    colors = np.zeros((5, 3))
    colors[2] = (0.2, 0.4, 0.8)
    colors[4] = (1.0, 0.0, 0.0)
    frame = draw_frame(positions=pos, radii=radii, colors=colors)
    assert _pixel(frame, pos[2]) == (51, 102, 204)
    assert _pixel(frame, pos[4]) == (255, 0, 0)
    # the robot row of colors is ignored
    assert _pixel(frame, pos[0]) == ROBOT_COLOR


def test_default_humans_are_not_background():
    _, pos, radii = _scene(n=4)
    frame = draw_frame(positions=pos, radii=radii)
    for j in range(1, 4):
        assert _pixel(frame, pos[j]) != BACKGROUND_COLOR


def test_y_axis_points_up():
    pos = np.array([[0.0, 4.0], [0.0, -4.0]])  # the robot at +y, a human at -y
    radii = np.array([0.3, 0.3])
    frame = draw_frame(positions=pos, radii=radii)
    gold = np.all(frame == np.array(ROBOT_COLOR, np.uint8), axis=2)
    rows, cols = np.nonzero(gold)
    assert rows.size > 0
    h, w = frame.shape[:2]
    assert rows.max() < h / 2  # entirely in the upper half
    assert abs(cols.mean() - w / 2) < 3  # and centred in x

    # +x is to the right
    frame = draw_frame(positions=np.array([[4.0, 0.0], [-4.0, 0.0]]), radii=radii)
    rows, cols = np.nonzero(np.all(frame == np.array(ROBOT_COLOR, np.uint8), axis=2))
    assert cols.min() > w / 2


def test_world_to_pixel_corners():
    px = world_to_pixel([[-6.0, 6.0], [6.0, -6.0], [0.0, 0.0]])
    np.testing.assert_allclose(px, [[0, 0], [600, 600], [300, 300]])
    # uniform scale with a letterbox when aspect ratios differ
    px = world_to_pixel([[-6.0, 6.0], [6.0, -6.0]], size_px=(800, 600))
    np.testing.assert_allclose(px, [[100, 0], [700, 600]])


def test_robot_goal_is_drawn_red():
    _, pos, radii = _scene()
    goal = np.array([1.0, -1.0])
    frame = draw_frame(positions=pos, radii=radii, robot_goal=goal)
    assert _pixel(frame, goal) == GOAL_COLOR


def test_obstacles_polygon_and_segment_change_pixels():
    _, pos, radii = _scene()
    base = draw_frame(positions=pos, radii=radii)
    square = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    seg = np.array([[-3.0, 2.5], [3.0, 2.5]])
    frame = draw_frame(positions=pos, radii=radii, obstacles=[square, seg])
    assert _pixel(base, (0.0, 0.0)) != _pixel(frame, (0.0, 0.0))
    assert _pixel(frame, (0.5, 0.5)) not in (BACKGROUND_COLOR,)
    assert _pixel(frame, (0.0, 2.5)) != _pixel(base, (0.0, 2.5))


def test_optional_layers_draw_something():
    rng, pos, radii = _scene(n=6)
    base = draw_frame(positions=pos, radii=radii)
    trails = pos[None] + np.cumsum(rng.normal(0, 0.2, (6, 6, 2)), axis=0)
    trails[:2, 3] = np.nan  # gaps are allowed in trails
    goals = -pos
    full = draw_frame(
        positions=pos,
        radii=radii,
        robot_heading=0.5,
        human_goals=goals,
        trails=trails,
        text=["t = 3.25 s", "step 13"],
        inset={"values": np.linspace(0.0, 2.0, 30), "current": 7, "label": "radius"},
    )
    assert full.shape == base.shape
    assert not np.array_equal(full, base)
    # text is in the top-left corner, the inset in the bottom-right corner
    tl = full[:40, :120]
    assert np.any(tl != base[:40, :120])
    br = full[-100:, -180:]
    assert np.any(br != base[-100:, -180:])
    # a human goal dot at the (unoccupied) mirrored position is not background
    assert _pixel(full, goals[2]) != BACKGROUND_COLOR


def test_inset_current_optional_and_nan_values():
    _, pos, radii = _scene()
    vals = np.array([1.0, np.nan, 2.0, 3.0, np.inf, 2.5])
    frame = draw_frame(positions=pos, radii=radii, inset={"values": vals})
    assert frame.shape == (600, 600, 3)
    frame = draw_frame(positions=pos, radii=radii, inset={"values": [1.0], "current": 0})
    assert frame.shape == (600, 600, 3)


def test_robot_index_none_draws_only_humans():
    _, pos, radii = _scene()
    frame = draw_frame(positions=pos, radii=radii, robot_index=None)
    assert not np.any(np.all(frame == np.array(ROBOT_COLOR, np.uint8), axis=2))


def test_empty_crowd_and_single_agent():
    frame = draw_frame(positions=np.zeros((0, 2)), radii=np.zeros(0), robot_index=None)
    assert frame.shape == (600, 600, 3)
    frame = draw_frame(positions=[[0.0, 0.0]], radii=[0.3])
    assert _pixel(frame, (0.0, 0.0)) == ROBOT_COLOR


def test_frame_is_deterministic():
    rng, pos, radii = _scene(n=8)
    kw = dict(positions=pos, radii=radii, robot_heading=0.1, text=["a"], trails=np.stack([pos] * 3))
    assert np.array_equal(draw_frame(**kw), draw_frame(**kw))


# ---------------------------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------------------------

_P = np.zeros((3, 2)) + np.array([[0, 0], [2, 0], [0, 2]])
_R = np.full(3, 0.3)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(positions=np.zeros((3, 3)), radii=_R), r"positions must have shape \(n, 2\)"),
        (dict(positions=np.zeros(6), radii=_R), r"positions must have shape"),
        (dict(positions=[[0, 0], [np.nan, 1], [2, 2]], radii=_R), r"positions must be finite"),
        (dict(positions=[[0, 0], [np.inf, 1], [2, 2]], radii=_R), r"positions must be finite"),
        (dict(positions=_P, radii=np.full(4, 0.3)), r"radii must have shape \(3,\)"),
        (dict(positions=_P, radii=[0.3, 0.0, 0.3]), r"radii must be > 0"),
        (dict(positions=_P, radii=[0.3, np.nan, 0.3]), r"radii must be finite"),
        (dict(positions=_P, radii=_R, robot_index=3), r"robot_index must be in \[0, 3\)"),
        (dict(positions=_P, radii=_R, robot_index=-1), r"robot_index"),
        (dict(positions=_P, radii=_R, robot_index=1.0), r"robot_index must be an int"),
        (dict(positions=_P, radii=_R, robot_heading=np.nan), r"robot_heading must be finite"),
        (dict(positions=_P, radii=_R, robot_goal=[1, 2, 3]), r"robot_goal must have shape \(2,\)"),
        (dict(positions=_P, radii=_R, robot_goal=[1, np.nan]), r"robot_goal must be finite"),
        (dict(positions=_P, radii=_R, human_goals=np.zeros((2, 2))), r"human_goals must have shape \(3, 2\)"),
        (dict(positions=_P, radii=_R, trails=np.zeros((4, 2, 2))), r"trails must have shape \(T, 3, 2\)"),
        (dict(positions=_P, radii=_R, trails=np.zeros((3, 2))), r"trails must have shape"),
        (dict(positions=_P, radii=_R, colors=np.zeros((3, 4))), r"colors must have shape \(3, 3\)"),
        (dict(positions=_P, radii=_R, colors=np.full((3, 3), 2.0)), r"colors must be RGB floats in \[0, 1\]"),
        (dict(positions=_P, radii=_R, colors=np.full((3, 3), 255)), r"colors must be RGB floats"),
        (dict(positions=_P, radii=_R, obstacles=[np.zeros((1, 2))]), r"obstacles\[0\] must have shape \(k, 2\) with k >= 2"),
        (dict(positions=_P, radii=_R, obstacles=[np.zeros((2, 2)), np.zeros((3, 3))]), r"obstacles\[1\]"),
        (dict(positions=_P, radii=_R, obstacles=[[[0, 0], [np.nan, 1]]]), r"obstacles\[0\] must be finite"),
        (dict(positions=_P, radii=_R, extent_m=(0, 1, 0)), r"extent_m must be \(xmin, xmax, ymin, ymax\)"),
        (dict(positions=_P, radii=_R, extent_m=(1, 0, 0, 1)), r"extent_m must satisfy xmin < xmax"),
        (dict(positions=_P, radii=_R, size_px=(600,)), r"size_px must be a \(width, height\) pair"),
        (dict(positions=_P, radii=_R, size_px=(600.0, 600)), r"size_px width must be an int"),
        (dict(positions=_P, radii=_R, size_px=(600, 4)), r"size_px height must be in"),
        (dict(positions=_P, radii=_R, text=["ok", 3]), r"text\[1\] must be a str"),
        (dict(positions=_P, radii=_R, inset={"current": 0}), r"inset must have a 'values' entry"),
        (dict(positions=_P, radii=_R, inset={"values": np.zeros((2, 2))}), r"inset\['values'\] must be a non-empty 1-D"),
        (dict(positions=_P, radii=_R, inset={"values": []}), r"inset\['values'\] must be a non-empty 1-D"),
        (dict(positions=_P, radii=_R, inset={"values": [1, 2], "current": 2}), r"inset\['current'\] must be in \[0, 2\)"),
        (dict(positions=_P, radii=_R, inset={"values": [1, 2], "colour": 1}), r"inset has unknown keys"),
        (dict(positions=_P, radii=_R, inset=[1, 2, 3]), r"inset must be a dict"),
        (dict(positions=_P, radii=_R, inset={"values": [1], "label": 5}), r"inset\['label'\] must be a str"),
    ],
)
def test_bad_input_raises_value_error_naming_argument(kwargs, match):
    with pytest.raises(ValueError, match=match):
        draw_frame(**kwargs)


def test_arguments_are_keyword_only():
    with pytest.raises(TypeError):
        draw_frame(_P, _R)  # type: ignore[misc]


def test_text_as_single_string_is_accepted():
    frame = draw_frame(positions=_P, radii=_R, text="t = 1.00 s\nstep 4")
    assert frame.shape == (600, 600, 3)


# ---------------------------------------------------------------------------------------------
# write_gif
# ---------------------------------------------------------------------------------------------


def _distinct_frames(k: int, size=(160, 120)):
    frames = []
    for t in range(k):
        pos = np.array([[-4.0 + t, 0.0], [2.0, 2.0 - t * 0.5]])
        frames.append(draw_frame(positions=pos, radii=[0.4, 0.3], size_px=size, text=[f"t = {t}"]))
    return frames


def test_write_gif_round_trip(tmp_path):
    frames = _distinct_frames(5)
    path = tmp_path / "deep" / "er" / "episode.gif"  # parent directories are created
    write_gif(frames, path, fps=5)
    assert path.is_file()
    with Image.open(path) as im:
        assert im.format == "GIF"
        assert im.n_frames == 5
        assert im.size == (160, 120)
        assert im.info.get("loop") == 0
        durations = []
        for k in range(im.n_frames):
            im.seek(k)
            durations.append(im.info["duration"])
            rgb = np.asarray(im.convert("RGB"))
            assert rgb.shape == (120, 160, 3)
        assert durations == [200] * 5
    # no temporary file is left behind
    assert sorted(p.name for p in path.parent.iterdir()) == ["episode.gif"]


def test_write_gif_first_frame_content(tmp_path):
    frames = _distinct_frames(2)
    path = tmp_path / "a.gif"
    write_gif(frames, str(path), fps=4)
    with Image.open(path) as im:
        im.seek(0)
        rgb = np.asarray(im.convert("RGB")).astype(int)
    # palette quantisation is near-lossless for these few-colour frames
    assert np.mean(np.abs(rgb - frames[0].astype(int))) < 2.0


def test_write_gif_single_frame_and_overwrite(tmp_path):
    path = tmp_path / "one.gif"
    write_gif(_distinct_frames(3), path)
    write_gif(_distinct_frames(1), path)
    with Image.open(path) as im:
        assert im.n_frames == 1


def test_write_gif_rejects_empty_and_mismatched(tmp_path):
    path = tmp_path / "bad.gif"
    with pytest.raises(ValueError, match="frames is empty"):
        write_gif([], path)
    a = np.zeros((20, 30, 3), np.uint8)
    b = np.zeros((30, 20, 3), np.uint8)
    with pytest.raises(ValueError, match=r"frames\[1\] has shape \(30, 20, 3\).*same shape"):
        write_gif([a, b], path)
    with pytest.raises(ValueError, match=r"frames\[0\] must be a uint8 array"):
        write_gif([a.astype(np.float32)], path)
    with pytest.raises(ValueError, match=r"frames\[0\] must be a uint8 array of shape \(H, W, 3\)"):
        write_gif([np.zeros((20, 30), np.uint8)], path)
    with pytest.raises(ValueError, match="fps must be a positive number"):
        write_gif([a], path, fps=0)
    assert not path.exists()
    assert list(tmp_path.iterdir()) == []


def test_write_gif_failure_leaves_no_partial_file(tmp_path, monkeypatch):
    from PIL import Image as PILImage

    path = tmp_path / "x.gif"

    def boom(self, *a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(PILImage.Image, "save", boom)
    with pytest.raises(OSError, match="disk full"):
        write_gif(_distinct_frames(2), path)
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------------------------
# module import cost and HumanWindow
# ---------------------------------------------------------------------------------------------


def test_import_does_not_load_pil_or_pygame():
    code = (
        "import sys, crowdnav_mz.rendering\n"
        "bad = [m for m in ('PIL', 'pygame', 'matplotlib', 'torch') if m in sys.modules]\n"
        "print(bad)\n"
        "assert not bad, bad\n"
    )
    env = dict(os.environ)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert res.returncode == 0, res.stdout + res.stderr


def test_human_window_missing_pygame_message(monkeypatch):
    # make `import pygame` fail even where pygame is installed
    monkeypatch.setitem(sys.modules, "pygame", None)
    with pytest.raises(ImportError, match=r"render_mode='human' needs pygame: pip install pygame"):
        HumanWindow()


def test_human_window_shows_frames(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("SDL_AUDIODRIVER", "dummy")
    monkeypatch.setenv("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    pygame = pytest.importorskip("pygame")
    frame = draw_frame(positions=_P, radii=_R, size_px=(200, 150))
    win = HumanWindow()
    try:
        win.show(frame, fps=1000)
        assert win.is_open
        surf = pygame.display.get_surface()
        assert surf.get_size() == (200, 150)
        col, row = world_to_pixel(_P[0], size_px=(200, 150))
        assert tuple(surf.get_at((int(col), int(row))))[:3] == ROBOT_COLOR
        # a new size resizes the window
        win.show(draw_frame(positions=_P, radii=_R, size_px=(120, 90)), fps=None)
        assert pygame.display.get_surface().get_size() == (120, 90)
        with pytest.raises(ValueError, match="frame"):
            win.show(np.zeros((10, 10), np.uint8))
        with pytest.raises(ValueError, match="fps"):
            win.show(frame, fps=-1)
        # closing the window by hand closes it; the next show opens it again
        pygame.event.post(pygame.event.Event(pygame.QUIT))
        win.show(frame)
        assert not win.is_open
        win.show(frame)
        assert win.is_open
    finally:
        win.close()
    assert not win.is_open
    win.close()  # idempotent
    with HumanWindow() as w2:
        w2.show(frame)
    assert not w2.is_open
