"""Learning-curve plots from training logs."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from crowdnav_mz.plot import COLORS, draw, load_curves, main, panel_box
from crowdnav_mz.train import TRAIN_FIELDS, VAL_FIELDS


def _robot_run(path, success=(0.0, 1.0)):
    path.mkdir()
    rows = [",".join(VAL_FIELDS)]
    for k, s in enumerate(success):
        row = {"episode": 500 * (k + 1), "success_rate": s, "collision_rate": 1 - s,
               "timeout_rate": 0.0, "navigation_time_s": 12.0 - k, "average_return": 0.3 + 0.3 * k,
               "best": "True", "wall_s": 600.0 * (k + 1)}
        rows.append(",".join(str(row[f]) for f in VAL_FIELDS))
    (path / "validation.csv").write_text("\n".join(rows) + "\n")
    rows = [",".join(TRAIN_FIELDS)]
    for e in range(1, 11):
        row = dict.fromkeys(TRAIN_FIELDS, "")
        row.update(episode=e, success_rate_100=e / 10, event="success", wall_s=e)
        rows.append(",".join(str(row[f]) for f in TRAIN_FIELDS))
    (path / "train.csv").write_text("\n".join(rows) + "\n")
    return path


def test_a_rising_success_curve_runs_corner_to_corner(tmp_path):
    run = _robot_run(tmp_path / "r1")
    kind, runs = load_curves([run])
    assert kind == "robot" and runs[0]["name"] == "r1"
    img = draw(kind, runs)
    left, top, right, bottom = panel_box(0)
    # success 0 → 1 over the whole x range: the line passes through the panel's centre
    cx, cy = (left + right) // 2, (top + bottom) // 2
    patch = img[cy - 2:cy + 3, cx - 2:cx + 3].reshape(-1, 3)
    assert any(tuple(p) == COLORS[0] for p in patch)
    # and not through the top-left corner region
    assert not any(tuple(p) == COLORS[0] for p in img[top + 5:top + 15, left + 5:left + 15].reshape(-1, 3))


def test_cli_writes_a_png_with_one_legend_row_per_run(tmp_path):
    a, b = _robot_run(tmp_path / "a"), _robot_run(tmp_path / "b", (0.5, 0.7))
    out = tmp_path / "curves.png"
    assert main([str(a), str(b), "--out", str(out), "--x", "wall"]) == 0
    im = Image.open(out)
    assert im.size == (1040, 2 * 300 + 2 * 18 + 12)
    assert np.asarray(im).std() > 0
    import os
    umask = os.umask(0)
    os.umask(umask)
    assert out.stat().st_mode & 0o777 == 0o666 & ~umask      # not mkstemp's private 0600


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
