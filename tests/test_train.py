"""The trainer end to end: checkpoints that evaluate, resume equivalence, determinism, learning."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import FEW_HUMANS

from crowdnav_mz.agents.checkpoint import RESUME_FORMAT, load_checkpoint, load_data
from crowdnav_mz.train import Options, main, train

NO_HUMANS = """
name = "open_floor"
description = "No humans: the robot only has to reach its goal."
time_step_s = 0.25
time_limit_s = 20.0
humans = []
"""



def _tiny(tmp_path, scenario, name, **kw):
    base = dict(scenario=str(scenario), out=str(tmp_path / name), episodes=6, validate_every=3,
                val_episodes=2, checkpoint_every=2, batches_per_episode=2, batch_size=16,
                buffer_size=2000, target_update_episodes=2, progress=False, threads=1,
                compile=False)
    base.update(kw)
    return Options(**base)


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_short_run_writes_checkpoints_that_evaluate(tmp_path, scenario_file, capsys):
    sc = scenario_file(FEW_HUMANS, "two_circle")
    summary = train(_tiny(tmp_path, sc, "run"))
    out = tmp_path / "run"
    for f in ("best.pt", "last.pt", "resume.pt", "train.csv", "validation.csv", "config.json"):
        assert (out / f).is_file(), f
    assert list((out / "tb").glob("events.out.tfevents.*"))
    rows = _rows(out / "train.csv")
    assert [int(r["episode"]) for r in rows] == list(range(1, 7))
    assert len(_rows(out / "validation.csv")) == 2
    ck = load_checkpoint(out / "last.pt")
    assert ck.episode == 6 and ck.learner.parameter_counts()["total"] == 55_492
    assert summary["parameters"]["total"] == 55_492
    assert json.loads((out / "config.json").read_text())["model"]["embedding_dim"] == 2
    # The checkpoint evaluates from the command line, against another crowd model and size.
    from crowdnav_mz.evaluate import main as evaluate_main
    capsys.readouterr()
    assert evaluate_main(["--checkpoint", str(out / "best.pt"), "--scenario", "simple",
                          "--humans", "linear", "--episodes", "3", "--no-progress"]) == 0
    assert "success" in capsys.readouterr().out


def test_resume_continues_exactly(tmp_path, scenario_file):
    sc = scenario_file(FEW_HUMANS, "two_circle")
    train(_tiny(tmp_path, sc, "straight"))
    train(_tiny(tmp_path, sc, "split", episodes=4))          # "killed" after its checkpoint at 4
    with pytest.raises(FileExistsError, match="--resume"):
        train(_tiny(tmp_path, sc, "split"))
    train(_tiny(tmp_path, sc, "split", resume=True))
    a = load_checkpoint(tmp_path / "straight" / "last.pt").learner
    b = load_checkpoint(tmp_path / "split" / "last.pt").learner
    for (na, pa), (nb, pb) in zip(a.q.state_dict().items(), b.q.state_dict().items()):
        assert na == nb and torch.equal(pa, pb), na
    ra, rb = _rows(tmp_path / "straight" / "train.csv"), _rows(tmp_path / "split" / "train.csv")
    timing = {"wall_s", "act_s", "learn_s"}
    strip = lambda rows: [{k: v for k, v in r.items() if k not in timing} for r in rows]  # noqa: E731
    assert strip(ra) == strip(rb)


def test_kept_checkpoints_are_each_validations_robot(tmp_path, scenario_file):
    """``--keep-checkpoints`` keeps the robot of every validation beside best.pt and last.pt, and
    is not part of the run: a run resumed without it goes on."""
    sc = scenario_file(FEW_HUMANS, "two_circle")
    train(_tiny(tmp_path, sc, "plain", episodes=3))
    assert not (tmp_path / "plain" / "checkpoints").exists()
    train(_tiny(tmp_path, sc, "kept", episodes=6, keep_checkpoints=True))
    out = tmp_path / "kept"
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ["episode-00003.pt",
                                                                       "episode-00006.pt"]
    vals = _rows(out / "validation.csv")
    for row in vals:
        ck = load_checkpoint(out / "checkpoints" / f"episode-{int(row['episode']):05d}.pt")
        assert ck.episode == int(row["episode"])
        assert ck.metrics["validation"]["average_return"] == pytest.approx(
            float(row["average_return"]), rel=1e-6)
    last = load_checkpoint(out / "last.pt").learner
    kept = load_checkpoint(out / "checkpoints" / "episode-00006.pt").learner
    for (na, pa), (nb, pb) in zip(last.q.state_dict().items(), kept.q.state_dict().items()):
        assert na == nb and torch.equal(pa, pb), na
    assert "keep_checkpoints" not in json.loads((out / "config.json").read_text())["options"]
    train(_tiny(tmp_path, sc, "kept", episodes=9, resume=True))
    assert len(list((out / "checkpoints").iterdir())) == 2


def test_same_seed_same_run_other_seed_other_run(tmp_path, scenario_file):
    sc = scenario_file(FEW_HUMANS, "two_circle")
    runs = {name: train(_tiny(tmp_path, sc, name, episodes=3, seed=seed))
            for name, seed in (("a", 5), ("b", 5), ("c", 6))}
    assert runs["a"]["episodes"] == 3
    q = {n: load_checkpoint(tmp_path / n / "last.pt").learner.q.state_dict() for n in runs}
    assert all(torch.equal(q["a"][k], q["b"][k]) for k in q["a"])
    assert not all(torch.equal(q["a"][k], q["c"][k]) for k in q["a"])


def test_two_threads_give_the_run_of_one(tmp_path, scenario_file):
    """``--threads 2`` runs half of every gradient step on a second thread; the run is the one
    ``--threads 1`` gives, bit for bit."""
    sc = scenario_file(FEW_HUMANS, "two_circle")
    for name, threads in (("one", 1), ("two", 2)):
        train(_tiny(tmp_path, sc, name, episodes=3, threads=threads))
    nets = {n: load_checkpoint(tmp_path / n / "last.pt").learner.networks_state() for n in ("one", "two")}
    for part in ("q", "predictor", "curiosity"):
        one, two = nets["one"][part], nets["two"][part]
        assert all(torch.equal(one[k], two[k]) for k in one), part
    assert torch.get_num_threads() == 1              # two threads of one torch thread each
    train(_tiny(tmp_path, sc, "one", episodes=4, threads=2, resume=True))   # same arithmetic: allowed
    try:
        with pytest.raises(ValueError, match="threads"):
            train(_tiny(tmp_path, sc, "one", episodes=5, threads=4, resume=True))
    finally:
        torch.set_num_threads(1)


def test_resume_refuses_changed_options(tmp_path, scenario_file):
    sc = scenario_file(FEW_HUMANS, "two_circle")
    train(_tiny(tmp_path, sc, "run", episodes=2))
    with pytest.raises(ValueError, match="lr"):
        train(_tiny(tmp_path, sc, "run", resume=True, lr=5e-4))


def test_init_starts_a_run_from_another_robots_networks(tmp_path, scenario_file):
    sc = scenario_file(FEW_HUMANS, "two_circle")
    train(_tiny(tmp_path, sc, "source", episodes=2))
    source = load_checkpoint(tmp_path / "source" / "last.pt").learner
    # One episode with a batch larger than it: no gradient step, so the networks are the source's.
    train(_tiny(tmp_path, sc, "tuned", episodes=1, batch_size=1000,
                init=str(tmp_path / "source" / "last.pt"), seed=9))
    tuned = load_checkpoint(tmp_path / "tuned" / "last.pt").learner
    for part in ("q", "predictor", "curiosity"):
        a, b = source.networks_state()[part], tuned.networks_state()[part]
        assert all(torch.equal(a[k], b[k]) for k in a), part
    fresh = train(_tiny(tmp_path, sc, "fresh", episodes=1, batch_size=1000, seed=9))
    assert fresh["parameters"] == source.parameter_counts()
    q = load_checkpoint(tmp_path / "fresh" / "last.pt").learner.q.state_dict()
    assert not all(torch.equal(q[k], source.q.state_dict()[k]) for k in q)
    assert json.loads((tmp_path / "tuned" / "config.json").read_text())["options"]["init"].endswith("last.pt")
    with pytest.raises(ValueError, match="embedding_dim"):
        train(_tiny(tmp_path, sc, "other_e", embedding_dim=8, init=str(tmp_path / "source" / "last.pt")))
    assert not (tmp_path / "other_e").exists()
    with pytest.raises(ValueError, match="shipped robot"):
        train(_tiny(tmp_path, sc, "bad", init="no-such-robot"))
    # A resumed run has its own networks: it no longer needs the robot it started from.
    (tmp_path / "source" / "last.pt").unlink()
    train(_tiny(tmp_path, sc, "tuned", episodes=2, batch_size=1000,
                init=str(tmp_path / "source" / "last.pt"), seed=9, resume=True))
    assert load_checkpoint(tmp_path / "tuned" / "last.pt").episode == 2


@pytest.mark.parametrize("timeouts", ["truncate", "terminal"])
def test_timeouts_truncate_or_end_the_stored_episode(tmp_path, scenario_file, timeouts):
    """The replay's done flags: one per collision or success, and with ``timeouts='terminal'``
    also one on the last transition of every timed-out episode; ``'truncate'`` lets it bootstrap."""
    sc = scenario_file(FEW_HUMANS, "two_circle")
    train(_tiny(tmp_path, sc, timeouts, episodes=6, timeouts=timeouts))
    rows = _rows(tmp_path / timeouts / "train.csv")
    events = [r["event"] for r in rows]
    assert "timeout" in events                      # an untrained robot times out within 10 s
    buf = load_data(tmp_path / timeouts / "resume.pt", RESUME_FORMAT)["buffer"]
    assert buf["size"] == sum(int(r["steps"]) for r in rows)
    ends = np.cumsum([int(r["steps"]) for r in rows]) - 1
    done = buf["done"]
    expected = [e != "timeout" or timeouts == "terminal" for e in events]
    assert [bool(done[i]) for i in ends] == expected
    assert done.sum() == sum(expected)
    cfg = json.loads((tmp_path / timeouts / "config.json").read_text())
    assert cfg["options"]["timeouts"] == timeouts


def test_intrinsic_fade_sets_each_episodes_weight_and_is_recorded(tmp_path, scenario_file, monkeypatch):
    """With ``intrinsic_fade=(2, 4)`` the gradient steps after episodes 1–6 use weights
    1, 1, 0.5, 0, 0, 0; a resumed run picks the schedule up from its episode."""
    from crowdnav_mz.agents.d3qn import D3QNLearner

    seen = []
    update = D3QNLearner.update

    def recording(self, batch):
        seen.append(self.intrinsic_weight)
        return update(self, batch)

    monkeypatch.setattr(D3QNLearner, "update", recording)
    sc = scenario_file(FEW_HUMANS, "two_circle")
    train(_tiny(tmp_path, sc, "fade", episodes=4, intrinsic_fade=(2, 4), batches_per_episode=1,
                batch_size=8))
    train(_tiny(tmp_path, sc, "fade", episodes=6, intrinsic_fade=(2, 4), batches_per_episode=1,
                batch_size=8, resume=True))
    assert seen == [1.0, 1.0, 0.5, 0.0, 0.0, 0.0]
    cfg = json.loads((tmp_path / "fade" / "config.json").read_text())
    assert cfg["options"]["intrinsic_fade"] == [2, 4] == cfg["train"]["intrinsic_fade"]
    with pytest.raises(ValueError, match="intrinsic_fade"):
        train(_tiny(tmp_path, sc, "fade", episodes=8, intrinsic_fade=(2, 5), resume=True))


def test_the_fade_is_the_cli_default_and_no_intrinsic_fade_turns_it_off(tmp_path, scenario_file, capsys):
    """``--intrinsic-fade 3000 6000`` is the default; ``--no-intrinsic-fade`` records none, and
    resuming such a run without the flag names it; the two flags exclude each other."""
    sc = scenario_file(FEW_HUMANS, "two_circle")

    def tiny(episodes=1):
        return ["--scenario", str(sc), "--episodes", str(episodes), "--validate-every", "1",
                "--val-episodes", "1", "--batches-per-episode", "1", "--batch-size", "8",
                "--buffer-size", "500", "--threads", "1", "--no-compile", "--no-progress"]

    assert Options().intrinsic_fade == (3000, 6000)
    assert main(tiny() + ["--out", str(tmp_path / "faded")]) == 0
    assert json.loads((tmp_path / "faded" / "config.json").read_text())["options"]["intrinsic_fade"] == [3000, 6000]
    assert main(tiny() + ["--no-intrinsic-fade", "--out", str(tmp_path / "flat")]) == 0
    cfg = json.loads((tmp_path / "flat" / "config.json").read_text())
    assert cfg["options"]["intrinsic_fade"] is None and cfg["train"]["intrinsic_fade"] is None
    capsys.readouterr()
    with pytest.raises(SystemExit):
        main(tiny(episodes=2) + ["--out", str(tmp_path / "flat"), "--resume"])
    err = capsys.readouterr().err
    assert "intrinsic_fade" in err and "resume it with --no-intrinsic-fade" in err
    with pytest.raises(SystemExit):
        main(tiny() + ["--intrinsic-fade", "1", "2", "--no-intrinsic-fade", "--out", str(tmp_path / "both")])
    assert "not allowed with argument" in capsys.readouterr().err


def test_cli_rejects_bad_options(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["--episodes", "0", "--out", str(tmp_path / "x"), "--no-progress"])
    assert "--episodes must be a positive integer" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--agent", "hyp2nav", "--embedding-dim", "0", "--out", str(tmp_path / "y"),
              "--no-progress"])
    assert "embedding_dim" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--intrinsic-cap", "-0.01", "--out", str(tmp_path / "z"), "--no-progress"])
    assert "intrinsic_cap must be a positive number" in capsys.readouterr().err
    assert not (tmp_path / "z").exists()
    with pytest.raises(SystemExit):
        main(["--intrinsic-fade", "6000", "3000", "--out", str(tmp_path / "f"), "--no-progress"])
    assert "intrinsic_fade must be None or two episode counts" in capsys.readouterr().err
    assert not (tmp_path / "f").exists()
    with pytest.raises(SystemExit):
        main(["--timeouts", "never", "--out", str(tmp_path / "w"), "--no-progress"])
    assert "--timeouts" in capsys.readouterr().err
    for flag, value, says in (("--step-penalty", "-0.01", "a finite number >= 0"),
                              ("--epsilon-floor", "2", "in [0, 1]")):
        with pytest.raises(SystemExit):
            main([flag, value, "--out", str(tmp_path / "p"), "--no-progress"])
        assert f"{flag} must be {says}, got" in capsys.readouterr().err
        assert not (tmp_path / "p").exists()


def _greedy_distances(learner, scenario) -> tuple[list[float], str]:
    """The goal distance after every step of one validation episode of ``learner``'s planner,
    and how the episode ended."""
    from crowdnav_mz.agents.d3qn import D3QNRobot
    from crowdnav_mz.wrappers import RobotEnv

    env, robot = RobotEnv(scenario, split="val"), D3QNRobot(learner)
    obs, _ = env.reset(seed=0)
    goal, dist = np.array(env.scenario.robot.goal), []
    while True:
        obs, _, terminated, truncated, info = env.step(robot.act(obs))
        dist.append(float(np.hypot(*(env.env.world.position[0] - goal))))
        if terminated or truncated:
            return dist, info["event"]


EMPTY_FLOOR_RECIPE = dict(episodes=60, validate_every=60, val_episodes=2, checkpoint_every=60,
                          batches_per_episode=20, batch_size=64, buffer_size=2000,
                          curiosity="none", target_update_episodes=10, timeouts="terminal",
                          progress=False, compile=False)
"""The empty-floor learning test's training run (``benchmarks/learning_seeds.py`` runs it over
many seeds)."""


def empty_floor_run(scenario_path, out, seed: int, threads: int = 1):
    """Train :data:`EMPTY_FLOOR_RECIPE` on ``scenario_path`` into ``out``; returns the greedy
    robot's closest distance to the goal in a validation episode, the time (s) at which it
    first came within 0.5 m (None if never) and how the episode ended."""
    from crowdnav_mz.scenario import load_scenario

    train(Options(scenario=str(scenario_path), out=str(out), seed=seed, threads=threads,
                  **EMPTY_FLOOR_RECIPE))
    scenario = load_scenario(scenario_path)
    dist, event = _greedy_distances(load_checkpoint(Path(out) / "last.pt").learner, scenario)
    within = [k for k, d in enumerate(dist) if d <= 0.5]
    return min(dist), (within[0] + 1) * scenario.time_step_s if within else None, event


def test_learning_on_an_empty_floor_brings_the_greedy_robot_to_its_goal(tmp_path, scenario_file):
    """With no humans the robot must learn to drive 8 m to its goal: after 60 ε-greedy episodes
    (ε ≈ 0.5) its greedy planner comes within 0.5 m of the goal in 10 s (a straight drive takes
    7.5 s), which untrained networks almost never do.

    Measured with this recipe over training seeds 0–19 (one thread; two give the same run;
    ``python benchmarks/learning_seeds.py --seeds 0-19``): the greedy robot came within 0.33 m
    on every seed, within 0.5 m after 7.5–8.25 s; 16 of the 20 ended inside the 0.3 m success
    disk. The other four parked 0.30–0.33 m from the goal until the time limit, which is why the
    test asks for the approach, not for success: there the 81 actions' planned values lie within
    about 0.015 of one another, while arriving now rather than one step later is worth only
    0.25·(1 − γ̄) ≈ 0.007 (γ̄ = 0.9^0.25), so after 1,200 gradient steps the planner's ``max Q``
    of the next state, a maximum over noisy estimates, can make one more step look as good as
    arriving. Training's ε-greedy episodes arrive from there because almost any random action
    lands inside the disk. Greedy selection is the same in training and in validation (one
    planner, ``D3QNRobot.act``). With ``timeouts='truncate'`` the parked robot's time-outs
    bootstrap on those inflated values and 4 of seeds 0–9 park, one of them 0.499 m away, at the
    test's bound (``--timeouts truncate``); ``'terminal'`` stores them at their reward, as the
    reference's trainer does, and its worst seed stays 0.33 m away.
    Untrained networks of seeds 0–9 came within 0.5 m of the goal once (seed 8's drives straight
    from the start)."""
    from crowdnav_mz.agents.d3qn import D3QNLearner, TrainConfig
    from crowdnav_mz.agents.networks import ModelConfig
    from crowdnav_mz.scenario import load_scenario

    sc = scenario_file(NO_HUMANS, "open_floor")
    scenario = load_scenario(sc)
    untrained = []
    for seed in range(10):
        torch.manual_seed(seed)
        learner = D3QNLearner(ModelConfig(agent="hyp2nav", embedding_dim=2, curiosity="none"),
                              TrainConfig(), time_step_s=0.25)
        untrained.append(min(_greedy_distances(learner, scenario)[0]))
    assert sum(d <= 0.5 for d in untrained) <= 3, untrained
    closest, arrival_s, event = empty_floor_run(sc, tmp_path / "learn", seed=0, threads=2)
    assert arrival_s is not None and arrival_s <= 10.0, (closest, event)


def test_runs_from_before_intrinsic_centring_resume_only_as_they_were(tmp_path, scenario_file):
    """A resume.pt without the centring setting trained with the raw bonus: resuming it with
    centring (the default now) is refused by name; without it the run goes on."""
    sc = scenario_file(FEW_HUMANS, "two_circle")
    train(_tiny(tmp_path, sc, "old", episodes=2, centre_intrinsic=False))
    path = tmp_path / "old" / "resume.pt"
    st = load_data(path, RESUME_FORMAT)
    del st["run_config"]["options"]["centre_intrinsic"], st["run_config"]["train"]["centre_intrinsic"]
    del st["run_config"]["options"]["intrinsic_cap"], st["run_config"]["train"]["intrinsic_cap"]
    del st["learner"]["intrinsic_mean_ema"], st["run_config"]["options"]["timeouts"]
    torch.save(st, path)
    with pytest.raises(ValueError, match="centre_intrinsic"):
        train(_tiny(tmp_path, sc, "old", episodes=4, resume=True))
    train(_tiny(tmp_path, sc, "old", episodes=4, resume=True, centre_intrinsic=False))
    assert load_checkpoint(tmp_path / "old" / "last.pt").episode == 4
    commits = json.loads((tmp_path / "old" / "config.json").read_text())["commits"]
    assert commits[0]["from_episode"] == 0 and len(commits) == 1


def test_one_robot_trains_on_several_scenarios_in_turn(tmp_path, scenario_file, monkeypatch):
    """``--scenario a,b``: episodes take the scenarios in turn, each keeps its own replay (of
    its own observation size), the gradient steps take their batches from each in turn once
    both hold a batch, the checkpoint names the mix, and a resumed run continues exactly."""
    from conftest import WALLED

    from crowdnav_mz.agents.d3qn import D3QNLearner
    from crowdnav_mz.spaces import robot_obs_dim

    a = scenario_file(WALLED, "walled")
    b = scenario_file(WALLED.replace('name = "walled"', 'name = "walled3"').replace("count = 2", "count = 3"),
                      "walled3")
    dims: list[int] = []
    update = D3QNLearner.update
    monkeypatch.setattr(D3QNLearner, "update", lambda self, batch: (dims.append(batch["obs"].shape[1]),
                                                                    update(self, batch))[1])
    mix = f"{a},{b}"
    train(_tiny(tmp_path, mix, "mix", episodes=4, batch_size=8, batches_per_episode=4))
    da, db = robot_obs_dim(2, 6), robot_obs_dim(3, 6)
    assert dims[:4] == [da] * 4                      # after episode 1 only the first replay is filled
    assert dims[4:] == [da, db] * 6                  # then both, in turn
    rows = _rows(tmp_path / "mix" / "train.csv")
    st = load_data(tmp_path / "mix" / "resume.pt", RESUME_FORMAT)
    assert [int(x["obs_dim"]) for x in st["buffers"]] == [da, db]
    steps = [int(r["steps"]) for r in rows]
    assert [int(x["size"]) for x in st["buffers"]] == [steps[0] + steps[2], steps[1] + steps[3]]
    assert [int(x["capacity"]) for x in st["buffers"]] == [1000, 1000]     # --buffer-size 2000 / 2
    ck = load_checkpoint(tmp_path / "mix" / "last.pt")
    assert ck.scenario["name"] == "walled+walled3"
    assert [s["name"] for s in ck.scenario["mix"]] == ["walled", "walled3"]
    train(_tiny(tmp_path, mix, "split", episodes=2, batch_size=8, batches_per_episode=4))
    train(_tiny(tmp_path, mix, "split", episodes=4, batch_size=8, batches_per_episode=4, resume=True))
    q = load_checkpoint(tmp_path / "split" / "last.pt").learner.q.state_dict()
    for name, p in ck.learner.q.state_dict().items():
        assert torch.equal(p, q[name]), name


def test_scenarios_of_one_run_must_agree(tmp_path, scenario_file):
    """Scenarios that differ in what fixes the learner (time step, wall nodes, …) are refused
    before anything is written, naming both and what differs; so is a repeated scenario."""
    from conftest import WALLED

    walled = scenario_file(WALLED, "walled")
    slow = scenario_file(WALLED.replace("time_step_s = 0.25", "time_step_s = 0.5")
                         .replace('name = "walled"', 'name = "slow"'), "slow")
    cases = [(f"{walled},{slow}", "'walled' and 'slow' differ in time_step_s"),
             (f"{walled},simple", "differ in robot.wall_nodes"),
             (f"{walled},{walled}", "names a scenario twice"),
             (f"{walled},", "an empty name between commas")]
    for spec, message in cases:
        with pytest.raises(ValueError, match=message):
            train(_tiny(tmp_path, spec, "bad"))
        assert not (tmp_path / "bad").exists()


def test_discomfort_replaces_the_reward_weight_the_robot_trains_with(tmp_path, scenario_file, capsys):
    """``--discomfort W`` trains with the reward's discomfort weight W: the checkpoint's
    scenario and the planner's reward estimate carry W, and the recipe records it; a negative
    weight is refused before anything is written."""
    sc = scenario_file(FEW_HUMANS, "two_circle")
    train(_tiny(tmp_path, sc, "soft", episodes=2, discomfort=0.25))
    ck = load_checkpoint(tmp_path / "soft" / "last.pt")
    assert ck.scenario["reward"]["discomfort"] == 0.25
    assert ck.learner.reward_weights.discomfort == 0.25
    assert ck.learner.lookahead.w.discomfort == 0.25
    cfg = json.loads((tmp_path / "soft" / "config.json").read_text())
    assert cfg["options"]["discomfort"] == 0.25
    train(_tiny(tmp_path, sc, "plain", episodes=2))
    assert load_checkpoint(tmp_path / "plain" / "last.pt").learner.reward_weights.discomfort == 1.0
    with pytest.raises(SystemExit):
        main(["--discomfort", "-1", "--out", str(tmp_path / "neg"), "--no-progress"])
    assert "--discomfort must be a finite number >= 0, got -1.0" in capsys.readouterr().err
    assert not (tmp_path / "neg").exists()


def test_discomfort_dist_replaces_the_distance_the_robot_trains_with(tmp_path, scenario_file, capsys):
    """``--discomfort-dist M`` charges the discomfort term within M m: the checkpoint's scenario
    and the planner's reward estimate carry M (the weight stays the scenario's), the recipe
    records it and the command that trains the run names it; a negative distance is refused
    before anything is written."""
    from crowdnav_mz.robot_training import command_line

    sc = scenario_file(FEW_HUMANS, "two_circle")
    options = _tiny(tmp_path, sc, "near", episodes=2, discomfort_dist=0.1)
    train(options)
    ck = load_checkpoint(tmp_path / "near" / "last.pt")
    assert ck.scenario["reward"]["discomfort_dist_m"] == 0.1
    assert ck.scenario["reward"]["discomfort"] == 1.0
    assert ck.learner.reward_weights.discomfort_dist_m == 0.1
    assert ck.learner.lookahead.w.discomfort_dist_m == 0.1
    cfg = json.loads((tmp_path / "near" / "config.json").read_text())
    assert cfg["options"]["discomfort_dist"] == 0.1
    assert "--discomfort-dist 0.1" in command_line(options)
    with pytest.raises(SystemExit):
        main(["--discomfort-dist", "-0.5", "--out", str(tmp_path / "neg"), "--no-progress"])
    assert "--discomfort-dist must be a finite number >= 0, got -0.5" in capsys.readouterr().err
    assert not (tmp_path / "neg").exists()
