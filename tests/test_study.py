"""The embedding-size study: table, bar chart, and the command on a trained run."""

import pytest
from conftest import FEW_HUMANS
from matplotlib.container import BarContainer

from crowdnav_mz import study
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


def _bars(ax) -> dict[str, list[tuple[float, float]]]:
    """``{geometry: [(x centre, height), …]}`` of a panel's bars."""
    return {c.get_label(): [(p.get_x() + p.get_width() / 2, p.get_height()) for p in c]
            for c in ax.containers if isinstance(c, BarContainer)}


def test_bars_are_as_tall_as_their_values_in_groups_of_one_embedding_size():
    fig = study.figure(ROWS)
    success, nav = fig.axes
    assert [t.get_text() for t in success.get_xticklabels()] == ["2", "128"]
    assert success.get_xlabel() == nav.get_xlabel() == "embedding size E"
    bars = _bars(success)
    assert [h for _, h in bars["hyperbolic"]] == pytest.approx([90, 50])
    assert [h for _, h in bars["Euclidean"]] == pytest.approx([20, 100])
    # within a group the hyperbolic bar stands left of the Euclidean one, both about its tick
    (h2, _), (h128, _) = bars["hyperbolic"]
    (e2, _), (e128, _) = bars["Euclidean"]
    assert h2 < 0 < e2 < h128 < 1 < e128
    # navigation time: the NaN bar is not drawn but says n/a; the axis holds the longest, 20 s
    nav_bars = _bars(nav)
    assert [h for _, h in nav_bars["hyperbolic"]] == pytest.approx([12, 10])
    assert [h for _, h in nav_bars["Euclidean"]] == pytest.approx([20])
    assert nav.get_ylim()[1] == pytest.approx(23)
    labels = {t.get_text() for t in nav.texts}
    assert labels == {"12.00", "10.00", "20.00", "n/a"}
    assert {t.get_text() for t in success.texts} == {"90.0", "50.0", "20.0", "100.0"}
    # the 95 % interval of each success bar, and a legend naming both geometries
    (interval_lines,) = [c for c in success.containers if isinstance(c, BarContainer)
                         and c.get_label() == "hyperbolic"][0].errorbar.lines[2]
    segments = [sorted(s[:, 1].tolist()) for s in interval_lines.get_segments()]
    assert segments == [pytest.approx([85, 95]), pytest.approx([45, 55])]
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["hyperbolic", "Euclidean"]


def test_one_geometry_only_draws_one_bar_per_size():
    fig = study.figure([r for r in ROWS if r["geometry"] == "hyperbolic"])
    assert list(_bars(fig.axes[0])) == ["hyperbolic"]
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["hyperbolic"]


def test_table_orders_by_size_then_geometry_and_rejects_duplicate_bars():
    lines = study.format_table(ROWS).splitlines()
    assert [ln.split()[0] for ln in lines[2:]] == ["e2", "h2", "e128", "h128"]
    assert "90.0 [85.0, 95.0]" in lines[3] and "n/a" in lines[4]
    with pytest.raises(ValueError, match="'h2' and 'again' are both hyperbolic with E = 2"):
        study.figure(ROWS + [_row("again", "hyperbolic", 2, 0.1, 1.0)])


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
    assert Image.open(out).size == (1040, 360)
    with pytest.raises(SystemExit):
        study.main(["embedding", str(tmp_path / "nothing"), "--no-progress"])
    assert "neither a run directory" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        study.main(["embedding", str(tmp_path / "hyp"), "--compile", "--workers", "2", "--no-progress"])
    assert "do not combine" in capsys.readouterr().err
