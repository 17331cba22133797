"""Learning-curve plots from training logs: the figure's axes, ticks, lines and legend."""

from __future__ import annotations

import os

import numpy as np
import pytest
from matplotlib.colors import to_rgb
from PIL import Image

from crowdnav_mz.plot import COLORS, draw, figure, load_curves, main
from crowdnav_mz.train import TRAIN_FIELDS, VAL_FIELDS


def _robot_run(path, success=(0.0, 1.0), every=500, train_episodes=10, nav=None):
    path.mkdir()
    rows = [",".join(VAL_FIELDS)]
    for k, s in enumerate(success):
        row = {"episode": every * (k + 1), "success_rate": s, "collision_rate": 1 - s,
               "timeout_rate": 0.0, "navigation_time_s": 12.0 - k if nav is None else nav[k],
               "average_return": 0.3 + 0.3 * k,
               "best": "True", "wall_s": 600.0 * (k + 1)}
        rows.append(",".join(str(row[f]) for f in VAL_FIELDS))
    (path / "validation.csv").write_text("\n".join(rows) + "\n")
    rows = [",".join(TRAIN_FIELDS)]
    for e in range(1, train_episodes + 1):
        row = dict.fromkeys(TRAIN_FIELDS, "")
        row.update(episode=e, success_rate_100=e / train_episodes, event="success", wall_s=e)
        rows.append(",".join(str(row[f]) for f in TRAIN_FIELDS))
    (path / "train.csv").write_text("\n".join(rows) + "\n")
    return path


def _tick_labels(axis) -> list[str]:
    """The tick labels of an axis within its limits, as drawn."""
    lo, hi = sorted(axis.get_view_interval())
    return [t.get_text() for t, v in zip(axis.get_ticklabels(), axis.get_ticklocs())
            if lo <= v <= hi]


def test_each_panel_draws_each_run_s_values_and_the_legend_names_every_run(tmp_path):
    a = _robot_run(tmp_path / "a")
    b = _robot_run(tmp_path / "b", (0.5, 0.7, float("nan"), 0.9))
    kind, runs = load_curves([a, b])
    assert kind == "robot" and [r["name"] for r in runs] == ["a", "b"]
    fig = figure(kind, runs)
    axes = fig.axes
    assert [ax.get_title(loc="left") for ax in axes] == [
        "validation success rate", "validation navigation time (s)", "validation average return",
        "training success rate (last 100)"]
    assert all(ax.get_xlabel() == "episode" for ax in axes)
    success = axes[0].get_lines()
    assert [to_rgb(line.get_color()) for line in success] == [to_rgb(c) for c in COLORS[:2]]
    assert success[0].get_xydata().tolist() == [[500, 0.0], [1000, 1.0]]
    assert success[1].get_xydata().tolist() == [[500, 0.5], [1000, 0.7], [2000, 0.9]]  # NaN out
    assert axes[0].get_ylim() == pytest.approx((-0.03, 1.03))                   # a rate: 0-1
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["a", "b"]
    assert axes[3].get_lines()[0].get_marker() == "o"                           # 10 points


def test_a_10000_episode_curve_has_a_10000_tick_and_no_markers(tmp_path):
    run = _robot_run(tmp_path / "long", success=np.linspace(0.5, 1.0, 20), train_episodes=10000)
    fig = figure(*load_curves([run]))
    for ax in fig.axes:
        assert ax.get_xlim()[1] >= 10000
        assert "10000" in _tick_labels(ax.xaxis)
    assert fig.axes[3].get_lines()[0].get_marker() in ("None", None, "")
    assert fig.axes[0].get_lines()[0].get_marker() == "o"                       # 20 points


def test_wall_clock_minutes_on_the_x_axis(tmp_path):
    fig = figure(*load_curves([_robot_run(tmp_path / "r")], x="wall"), x="wall")
    assert all(ax.get_xlabel() == "wall-clock (min)" for ax in fig.axes)
    assert fig.axes[0].get_lines()[0].get_xdata().tolist() == [10.0, 20.0]      # 600 s, 1200 s


def test_a_panel_without_finite_values_says_so(tmp_path):
    run = _robot_run(tmp_path / "r", success=(0.0, 0.0), nav=("nan", ""))
    fig = figure(*load_curves([run]))
    assert [t.get_text() for t in fig.axes[1].texts] == ["no finite values"]
    assert len(fig.axes[0].texts) == 0


def test_cli_writes_a_png_of_the_figure_s_size_with_ordinary_permissions(tmp_path):
    a, b = _robot_run(tmp_path / "a"), _robot_run(tmp_path / "b", (0.5, 0.7))
    out = tmp_path / "curves.png"
    assert main([str(a), str(b), "--out", str(out), "--x", "wall"]) == 0
    im = Image.open(out)
    fig = figure(*load_curves([a, b], x="wall"), x="wall")
    assert im.size == tuple(round(v) for v in fig.get_size_inches() * fig.dpi)
    assert im.size[0] == 1040
    pixels = np.asarray(im.convert("RGB"))
    assert (pixels == (np.array(to_rgb(COLORS[1])) * 255).round()).all(axis=2).any()  # run b
    assert draw(*load_curves([a, b])).shape == (im.size[1], im.size[0], 3)
    umask = os.umask(0)
    os.umask(umask)
    assert out.stat().st_mode & 0o777 == 0o666 & ~umask      # not mkstemp's private 0600
    assert [p.name for p in tmp_path.iterdir() if p.is_file()] == ["curves.png"]  # no temporaries


def test_plot_errors(tmp_path):
    with pytest.raises(ValueError, match="no such log"):
        load_curves([tmp_path / "missing"])
    crowd = tmp_path / "crowd"
    crowd.mkdir()
    (crowd / "validation.csv").write_text("update,goal_rate\n1,0.5\n")
    with pytest.raises(ValueError, match="cannot share a figure"):
        load_curves([_robot_run(tmp_path / "r"), crowd])
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "validation.csv").write_text("episode,success_rate\n")
    with pytest.raises(ValueError, match="no rows yet"):
        load_curves([tmp_path / "empty"])
