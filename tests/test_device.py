"""``--device``: names, the fallback of ``auto``, the one-line error without a GPU, the attention's
device path (plain torch, what a GPU runs) against the numba kernels, and saved states that load
anywhere. This machine has no GPU: the CUDA runs themselves are measured by
``benchmarks/train_throughput.py --device cuda`` where one is lent."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from conftest import FEW_HUMANS

from crowdnav_mz.agents import _attention_kernels as ak
from crowdnav_mz.agents import networks, shipped
from crowdnav_mz.agents.d3qn import D3QNLearner, ReplayBuffer
from crowdnav_mz.agents.device import cpu_copy, playing_device, resolve_device
from crowdnav_mz.agents.networks import ModelConfig
from crowdnav_mz.spaces import robot_obs_dim


def test_device_names_and_the_fallback_of_auto(monkeypatch):
    assert resolve_device("cpu") == torch.device("cpu")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == resolve_device(None) == torch.device("cpu")
    with pytest.raises(ValueError, match=r"^--device cuda: torch sees no CUDA GPU on this machine"):
        resolve_device("cuda")
    with pytest.raises(ValueError, match="torch sees no CUDA GPU"):
        resolve_device("cuda:1")
    for bad in ("gpu", "cuda:x", "CPU", "cuda:-1"):
        with pytest.raises(ValueError, match=r"--device must be auto, cpu, cuda or cuda:N"):
            resolve_device(bad)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    assert resolve_device("auto") == torch.device("cuda", 0)
    assert resolve_device("cuda:1") == torch.device("cuda", 1)
    with pytest.raises(ValueError, match=r"this machine has 2 CUDA GPU\(s\), cuda:0 to cuda:1"):
        resolve_device("cuda:2")
    # episodes played in other processes act on the CPU
    assert playing_device("auto", elsewhere=True) == torch.device("cpu")
    assert playing_device("auto", elsewhere=False) == torch.device("cuda", 0)
    with pytest.raises(ValueError, match="act on the CPU"):
        playing_device("cuda", elsewhere=True)


@pytest.mark.parametrize("masked", [False, True])
def test_the_device_path_of_the_attention_matches_the_numba_kernels(masked):
    """:func:`torch_attention` (plain torch: any device) against the fused numba kernels on the
    CPU, float32 at training size."""
    g = torch.Generator().manual_seed(7)
    b, n, h = 64, 14, 64
    allowed = np.ones((n, n), dtype=bool)
    allowed[1:, 0] = False
    key_mask = None
    if masked:
        key_mask = torch.ones(b, n, dtype=torch.bool)
        key_mask[::3, 12:] = False                        # padding (wall) nodes
    results = []
    for fn in (ak.pair_attention, ak.torch_attention):
        gen = torch.Generator().manual_seed(3)
        left = torch.randn(b, 11, h, generator=gen, requires_grad=True)   # agents query
        right = torch.randn(b, n, h, generator=gen, requires_grad=True)
        w2 = torch.randn(h, generator=gen, requires_grad=True)
        b2 = torch.randn(1, generator=gen, requires_grad=True)
        out = fn(left, right, w2, b2, 0.04, allowed[:11], key_mask)
        (out * torch.randn(out.shape, generator=g.manual_seed(11))).sum().backward()
        results.append([out.detach(), left.grad, right.grad, w2.grad, b2.grad])
    # the weights to 1e-5; each gradient (a float32 sum over up to 10^4 pairs) to 1e-5 of its
    # largest entry
    torch.testing.assert_close(results[1][0], results[0][0], atol=1e-5, rtol=0)
    for fused, plain in zip(results[0][1:], results[1][1:]):
        torch.testing.assert_close(plain, fused, atol=1e-5 * float(fused.abs().max()), rtol=0)
    assert results[0][1].abs().sum() > 0


def _batch(n_humans=3, size=100, seed=0):
    rng = np.random.default_rng(seed)
    d = robot_obs_dim(n_humans)
    buf = ReplayBuffer(size, d)
    for _ in range(size):
        obs = rng.normal(size=d).astype(np.float32)
        obs[4] = 0.3                                      # robot radius
        obs[9 + 4::5] = 0.6                               # radius sums
        nxt = obs + 0.05 * rng.normal(size=d).astype(np.float32)
        buf.add(obs, int(rng.integers(81)), float(rng.normal()), bool(rng.random() < 0.1), nxt)
    return buf.sample(np.random.default_rng(1), 64)


def test_a_learner_on_the_device_path_steps_like_the_numba_one(monkeypatch):
    """The whole training step (Q, target, simulated transitions, predictor, HyperCuriosity) with
    the attention a GPU runs, on the CPU, against the numba kernels: losses and the weights after
    three steps agree to float tolerance.

    Adam divides each gradient by its running size, so a weight whose gradient is near zero moves
    by up to the learning rate whichever way rounding tips it: on some CPUs one weight in a
    thousand then ends 2e-5 apart. So nearly every weight (all but 0.5 % of each tensor) must
    agree to float tolerance, and none may be further apart than two Adam steps per update."""
    batch = _batch()
    runs = []
    for path in ("numba", "device"):
        if path == "device":
            monkeypatch.setattr(networks, "pair_attention", ak.torch_attention)
        torch.manual_seed(0)
        learner = D3QNLearner(ModelConfig(), device="cpu")
        losses = [learner.update(batch) for _ in range(3)]
        runs.append((losses, learner.networks_state()))
    (la, sa), (lb, sb) = runs
    for a, b in zip(la, lb):
        for k in a:
            assert b[k] == pytest.approx(a[k], rel=1e-4, abs=1e-6), k
    for part in ("q", "predictor", "curiosity"):
        for name, t in sa[part].items():
            gap = (sb[part][name] - t).abs()
            loose = gap > 1e-5 + 1e-4 * t.abs()
            assert int(loose.sum()) <= 0.005 * t.numel(), (part, name, int(loose.sum()), t.numel())
            assert float(gap.max()) <= 2 * len(la) * 1e-3, (part, name, float(gap.max()))  # lr ≤ 1e-3


def test_saved_states_are_on_the_cpu_and_keep_their_module_metadata():
    learner = D3QNLearner(ModelConfig(), device=torch.device("cpu"))
    assert learner.device == torch.device("cpu")
    learner.update(_batch())
    state = learner.training_state()
    tensors = [t for part in ("q", "predictor", "curiosity")
               for t in state["networks"][part].values()]
    tensors += [t for s in state["q_opt"]["state"].values() for t in s.values()
                if isinstance(t, torch.Tensor)]
    assert tensors and all(t.device.type == "cpu" for t in tensors)
    sd = learner.q.state_dict()
    copy = cpu_copy(sd)
    assert copy._metadata == sd._metadata and list(copy) == list(sd)
    assert cpu_copy({"a": [torch.ones(2), (3, "x")]})["a"][1] == (3, "x")
    again = D3QNLearner(ModelConfig(), device="cpu")
    again.load_training_state(state)                        # and it loads back
    torch.testing.assert_close(again.q.state_dict()["head.hyp2.weight"], sd["head.hyp2.weight"])


def test_training_on_the_cpu_by_name_is_the_default_run(tmp_path, scenario_file, monkeypatch):
    from crowdnav_mz.agents.checkpoint import load_checkpoint
    from crowdnav_mz.train import Options, train

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)   # auto is the CPU, anywhere

    sc = scenario_file(FEW_HUMANS, "two_circle")
    base = dict(scenario=str(sc), episodes=2, validate_every=2, val_episodes=1, checkpoint_every=2,
                batches_per_episode=2, batch_size=16, buffer_size=2000, target_update_episodes=2,
                progress=False, threads=1, compile=False)
    train(Options(out=str(tmp_path / "auto"), **base))
    train(Options(out=str(tmp_path / "cpu"), device="cpu", **base))
    a = load_checkpoint(tmp_path / "auto" / "last.pt").learner.q.state_dict()
    b = load_checkpoint(tmp_path / "cpu" / "last.pt").learner.q.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    # the device is not part of the run: a resume may change it
    train(Options(out=str(tmp_path / "cpu"), device="auto", resume=True,
                  **{**base, "episodes": 3}))


@pytest.mark.parametrize("command", ["train", "train_humans", "cotrain", "evaluate", "analyze",
                                     "render"])
def test_every_command_says_in_one_line_that_there_is_no_gpu(command, tmp_path, capsys,
                                                             monkeypatch):
    import importlib

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    argv = {"train": ["--episodes", "1", "--out", str(tmp_path / "r")],
            "train_humans": ["--updates", "1", "--out", str(tmp_path / "r")],
            "cotrain": ["--rounds", "1", "--out", str(tmp_path / "r")],
            "evaluate": ["--pretrained", "hyp2nav-e2-simple", "--episodes", "1"],
            "analyze": ["radius", "--checkpoint", str(shipped.path("hyp2nav-e2-simple"))],
            "render": ["--checkpoint", "x.pt", "--out", str(tmp_path / "a.gif")]}[command]
    main = importlib.import_module(f"crowdnav_mz.{command}").main
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--device", "cuda"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].endswith("--device cuda: torch sees no CUDA GPU on this machine (torch"
                            f" {torch.__version__}, CUDA build: {torch.version.cuda or 'none'});"
                            " use --device cpu or auto")
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("mc", [ModelConfig(), ModelConfig(wall_nodes=6),
                                ModelConfig(agent="sgd3qn", embedding_dim=None, curiosity="icm"),
                                ModelConfig(agent="sgd3qn", embedding_dim=None, curiosity="re3")],
                         ids=["hyp2nav", "hyp2nav-walls", "sgd3qn-icm", "sgd3qn-re3"])
def test_no_tensor_of_a_plan_or_a_step_is_left_on_the_cpu(mc, monkeypatch):
    """Without a GPU, the meta device stands in for one: its tensors carry shapes and no values,
    and an operation that mixes them with CPU tensors fails. The planners and the whole training
    step run there; the step stops only where it reads its losses as numbers (``.item()``)."""
    from crowdnav_mz.agents import d3qn

    monkeypatch.setattr(d3qn, "resolve_device", lambda spec: torch.device(spec))
    adam = torch.optim.Adam
    monkeypatch.setattr(torch.optim, "Adam",            # fused Adam has no meta kernels
                        lambda params, **kw: adam(params, **{k: v for k, v in kw.items() if k != "fused"}))
    learner = D3QNLearner(mc, device="meta")
    d = robot_obs_dim(5, mc.wall_nodes)
    obs = torch.randn(8, d, device="meta")
    assert learner.plan(obs).device.type == "meta" and learner.plan_blocks(obs).shape == (8,)
    batch = {"obs": torch.randn(16, d), "action": torch.randint(0, 81, (16,)),
             "reward": torch.randn(16), "done": torch.zeros(16), "next_obs": torch.randn(16, d)}
    with pytest.raises(RuntimeError, match=r"Tensor\.item\(\) cannot be called on meta tensors"):
        learner.update(batch)
    assert all(p.device.type == "meta" for p in learner.q.parameters())
