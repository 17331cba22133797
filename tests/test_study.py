"""The embedding-size study: table, bar chart geometry, and the command on a trained run."""

import pytest
from conftest import FEW_HUMANS

from crowdnav_mz import study
from crowdnav_mz.plot import panel_box
from crowdnav_mz.train import Options, train


def _row(name, geometry, e, success, nav):
    return {"ref": name, "name": name, "geometry": geometry, "embedding_dim": e, "parameters": 1000 + e,
            "agent": "hyp2nav" if geometry == "hyperbolic" else "sgd3qn", "curiosity": "hyper",
            "summary": {"scenario": "complex", "episodes": 100, "success_rate": success,
                        "success_ci95": (max(0.0, success - 0.05), min(1.0, success + 0.05)),
                        "collision_rate": 1 - success, "timeout_rate": 0.0,
                        "navigation_time_s": nav, "average_return": 0.5}}


ROWS = [_row("h2", "hyperbolic", 2, 0.9, 12.0), _row("e2", "Euclidean", 2, 0.2, 20.0),
        _row("h128", "hyperbolic", 128, 0.5, 10.0), _row("e128", "Euclidean", 128, 1.0, float("nan"))]


def _bar_top(img, panel, group, bar, n_groups=2, n_bars=2):
    """Topmost row of the bar's colour in the middle column of that bar."""
    left, top, right, bottom = panel_box(panel)
    group_w = (right - left) / n_groups
    bar_w = group_w * 0.7 / n_bars
    x = int(left + group * group_w + group_w * 0.15 + bar * bar_w + bar_w / 4)
    color = list(study.GEOMETRY_COLORS["hyperbolic" if bar == 0 else "Euclidean"])
    ys = [y for y in range(top, bottom + 1) if list(img[y, x]) == color]
    return (min(ys) if ys else None), top, bottom


def test_bars_are_as_tall_as_their_values():
    img = study.draw(ROWS)
    # success panel: 0..108 %; the hyperbolic E=2 bar reaches 90 %, the Euclidean one 20 %.
    for group, bar, value, y_hi in ((0, 0, 90, 108), (0, 1, 20, 108), (1, 0, 50, 108), (1, 1, 100, 108)):
        y, top, bottom = _bar_top(img, 0, group, bar)
        assert y == pytest.approx(bottom - value / y_hi * (bottom - top), abs=2)
    # navigation time: axis to 1.15x the longest (20 s); the NaN bar is not drawn.
    y, top, bottom = _bar_top(img, 1, 0, 1)
    assert y == pytest.approx(bottom - 20 / 23 * (bottom - top), abs=2)
    assert _bar_top(img, 1, 1, 1)[0] is None


def test_table_orders_by_size_then_geometry_and_rejects_duplicate_bars():
    lines = study.format_table(ROWS).splitlines()
    assert [ln.split()[0] for ln in lines[2:]] == ["e2", "h2", "e128", "h128"]
    assert "90.0 [85.0, 95.0]" in lines[3] and "n/a" in lines[4]
    with pytest.raises(ValueError, match="'h2' and 'again' are both hyperbolic with E = 2"):
        study.draw(ROWS + [_row("again", "hyperbolic", 2, 0.1, 1.0)])


def test_command_evaluates_runs_and_writes_the_chart(tmp_path, scenario_file, capsys):
    sc = scenario_file(FEW_HUMANS, "two_circle")
    for name, agent, e in (("hyp", "hyp2nav", 2), ("euc", "sgd3qn", 8)):
        train(Options(scenario=str(sc), out=str(tmp_path / name), agent=agent, embedding_dim=e,
                      episodes=2, validate_every=2, val_episodes=1, checkpoint_every=2,
                      batches_per_episode=1, batch_size=8, buffer_size=500, target_update_episodes=1,
                      progress=False, threads=1, compile=False))
    out = tmp_path / "s.png"
    assert study.main(["embedding", str(tmp_path / "hyp"), str(tmp_path / "euc"), "--scenario",
                       "simple", "--episodes", "2", "--out", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "hyp  " in text and "hyperbolic" in text and "Euclidean" in text and " 8 " in text
    from PIL import Image
    assert Image.open(out).size[0] > 0
    with pytest.raises(SystemExit):
        study.main(["embedding", str(tmp_path / "nothing"), "--no-progress"])
    assert "neither a run directory" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        study.main(["embedding", str(tmp_path / "hyp"), "--compile", "--workers", "2", "--no-progress"])
    assert "do not combine" in capsys.readouterr().err
