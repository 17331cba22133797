"""python -m crowdnav_mz.render: attention colours, frames, files."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from crowdnav_mz.render import HIGH, LOW, attention_colors, frames, main, record_episode, write_mp4


def _checkpoint(tmp_path):
    from crowdnav_mz.agents.checkpoint import save_checkpoint
    from crowdnav_mz.agents.d3qn import D3QNLearner
    from crowdnav_mz.agents.networks import ModelConfig
    from crowdnav_mz.scenario import scenario_to_dict, load_scenario

    path = tmp_path / "robot.pt"
    save_checkpoint(path, D3QNLearner(ModelConfig(), time_step_s=0.25), label="hyp2nav",
                    scenario=scenario_to_dict(load_scenario("simple")), episode=0)
    return path


def test_attention_colours_relative_to_self():
    c = attention_colors(np.array([0.4, 0.0, 0.2, 0.4, 0.8]))
    assert np.allclose(c[0], LOW) and np.allclose(c[2], HIGH) and np.allclose(c[3], HIGH)
    assert np.allclose(c[1], LOW + 0.5 * (HIGH - LOW))


def test_frames_and_a_written_gif(tmp_path):
    from crowdnav_mz.agents.checkpoint import load_robot

    robot = load_robot(_checkpoint(tmp_path))
    ep = record_episode(robot, "simple", seed=1)
    imgs = frames(ep)
    assert len(imgs) == len(ep["steps"]) >= 2
    assert all(f.shape == (600, 600, 3) and f.dtype == np.uint8 for f in imgs)
    assert all(0.0 <= s["attention"].min() and abs(s["attention"].sum() - 1) < 1e-5
               for s in ep["steps"])
    # the panel traces the radius it is told to (default: the state embedding's, 2|s|)
    head = record_episode(robot, "simple", seed=1, radius="head")
    assert [s["time_s"] for s in head["steps"]] == [s["time_s"] for s in ep["steps"]]
    assert head["radius_of"] == "head" and ep["radius_of"] == "state"
    assert not np.allclose([s["radius"] for s in head["steps"]], [s["radius"] for s in ep["steps"]])
    out = tmp_path / "ep.gif"
    assert main(["--checkpoint", str(_checkpoint(tmp_path)), "--scenario", "simple", "--seed", "1",
                 "--out", str(out), "--radius", "head"]) == 0
    assert Image.open(out).n_frames >= 2


def test_render_errors(tmp_path, monkeypatch, capsys):
    with pytest.raises(SystemExit):
        main(["--checkpoint", "x.pt", "--out", str(tmp_path / "a.avi")])
    assert ".gif, .mp4 or .png" in capsys.readouterr().err
    monkeypatch.setenv("PATH", str(tmp_path))                  # no ffmpeg there
    with pytest.raises(ValueError, match="ffmpeg"):
        write_mp4([np.zeros((4, 4, 3), np.uint8)], tmp_path / "a.mp4")


@pytest.mark.skipif(__import__("shutil").which("ffmpeg") is None, reason="ffmpeg is not installed")
def test_mp4_through_ffmpeg(tmp_path):
    import subprocess

    imgs = [np.full((60, 80, 3), 40 * k, np.uint8) for k in range(5)]
    out = tmp_path / "clip.mp4"
    write_mp4(imgs, out, fps=4)
    probe = subprocess.run(["ffprobe", "-v", "error", "-count_frames", "-show_entries",
                            "stream=codec_name,width,height,nb_read_frames", "-of", "csv=p=0",
                            str(out)], capture_output=True, text=True)
    assert probe.stdout.strip() == "h264,80,60,5"
