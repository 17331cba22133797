"""The Hyp²Nav learner's parts: sizes, graph structure, look-ahead exactness, training step."""

import math

import numpy as np
import pytest
import torch

from crowdnav_mz.agents.d3qn import D3QNLearner, ReplayBuffer, TrainConfig
from crowdnav_mz.agents.networks import (GraphEncoder, HyperCuriosity, ModelConfig, QNetwork,
                                         StatePredictor, count_parameters)
from crowdnav_mz.agents.planning import Lookahead
from crowdnav_mz.scenario import RewardSpec
from crowdnav_mz.wrappers import RobotEnv


def _learner(**model):
    return D3QNLearner(ModelConfig(**model))


# ----------------------------------------------------------------------------- sizes
@pytest.mark.parametrize("e", [2, 8, 128])
def test_hyp2nav_parts_have_the_spec_sizes(e):
    counts = _learner(agent="hyp2nav", embedding_dim=e, curiosity="hyper").parameter_counts()
    assert counts["encoder"] == 13_634
    assert counts["head"] == 3_826 + 97 * e
    assert counts["state_predictor"] == 16_071
    assert counts["curiosity"] == 21_075 + 342 * e + 2 * e * e


def test_whole_model_totals_match_the_paper():
    assert _learner(agent="hyp2nav", embedding_dim=2).parameter_counts()["total"] == 55_492
    assert _learner(agent="hyp2nav", embedding_dim=128).parameter_counts()["total"] == 143_566
    sg = _learner(agent="sgd3qn", embedding_dim=None, curiosity="icm").parameter_counts()
    assert sg["total"] == 361_326
    # SG-D3QN-RE3: the paper's "149K" (the random encoder is counted though never trained).
    assert _learner(agent="sgd3qn", embedding_dim=None, curiosity="re3").parameter_counts()["total"] == 149_021


def test_euclidean_mirror_has_the_hyperbolic_heads_size():
    for e in (2, 8, 128):
        euc = _learner(agent="sgd3qn", embedding_dim=e, curiosity="none").parameter_counts()
        assert euc["head"] == 3_826 + 97 * e
        assert euc["curiosity"] == 0


def test_curvature_is_not_a_trained_parameter_but_reaches_every_layer():
    q = QNetwork(ModelConfig(curvature=0.5))
    assert q.head.curvature == 0.5
    x = torch.randn(3, 9 + 5 * 4)
    a = q(x)
    q.head.curvature = 2.0
    assert not torch.allclose(a, q(x))


# ----------------------------------------------------------------------- structure
def test_humans_do_not_attend_to_the_robot():
    enc = GraphEncoder()
    obs = torch.randn(4, 9 + 5 * 3)
    out = enc(obs)
    changed = obs.clone()
    changed[:, :9] += torch.randn(4, 9)
    out2 = enc(changed)
    assert torch.allclose(out[:, 1:], out2[:, 1:])          # human rows ignore the robot
    assert not torch.allclose(out[:, 0], out2[:, 0])
    a = enc.last_attention                                   # the robot's attention row
    assert a.shape == (4, 4) and torch.allclose(a.sum(-1), torch.ones(4))


def test_dueling_mean_is_per_sample():
    q = QNetwork(ModelConfig())
    obs = torch.randn(5, 9 + 5 * 5)
    alone = torch.cat([q(obs[i:i + 1]) for i in range(5)])
    assert torch.allclose(q(obs), alone, atol=1e-6)
    dq = q.head.dueling
    z = torch.randn(5, 2)
    adv = dq.advantage(z)
    assert torch.allclose(dq(z) - dq.value(z), adv - adv.mean(-1, keepdim=True), atol=1e-6)


def test_networks_accept_any_number_of_humans_including_none():
    learner = _learner()
    for n in (0, 1, 5, 20):
        obs = torch.randn(2, 9 + 5 * n)
        obs[:, 5] = 4.0
        assert learner.q(obs).shape == (2, 81)
        assert learner.predictor(obs).shape == (2, n, 5)
        assert learner.plan(obs).shape == (2,)


def test_bad_config_is_rejected_with_the_name():
    with pytest.raises(ValueError, match="agent"):
        ModelConfig(agent="sarl")
    with pytest.raises(ValueError, match="curiosity"):
        ModelConfig(curiosity="rnd")
    with pytest.raises(ValueError, match="embedding_dim"):
        ModelConfig(embedding_dim=0)
    with pytest.raises(ValueError, match="curvature"):
        ModelConfig(curvature=-1.0)
    with pytest.raises(ValueError, match="batch_size"):
        TrainConfig(batch_size=0)
    with pytest.raises(ValueError, match="9 \\+ 5n"):
        QNetwork(ModelConfig())(torch.zeros(1, 12))


# ------------------------------------------------------------------ look-ahead model
def _transitions(scenario="simple", steps=400, seed=3):
    env = RobotEnv(scenario, split="train")
    rng = np.random.default_rng(seed)
    out = []
    obs, _ = env.reset(seed=seed)
    for _ in range(steps):
        a = int(rng.integers(81))
        nxt, r, term, trunc, info = env.step(a)
        out.append((obs, a, r, term, nxt, info["event"]))
        obs = nxt
        if term or trunc:
            obs, _ = env.reset()
    return out


def test_next_observation_and_reward_reproduce_the_environment():
    trans = _transitions()
    obs = torch.tensor(np.array([t[0] for t in trans]))
    act = torch.tensor([t[1] for t in trans])
    nxt = torch.tensor(np.array([t[4] for t in trans]))
    la = Lookahead(0.25, RewardSpec())
    humans = la.previous_frame_humans(obs, act, nxt)
    rebuilt = la.next_observation(obs, act, humans)
    torch.testing.assert_close(rebuilt, nxt, atol=2e-5, rtol=0)
    reward, done = la.estimate_reward(obs, act, humans)
    env_reward = torch.tensor([t[2] for t in trans], dtype=torch.float32)
    torch.testing.assert_close(reward, env_reward, atol=1e-4, rtol=0)
    events = [t[5] for t in trans]
    assert done.tolist() == [e in ("collision", "success") for e in events]
    assert "collision" in events                       # the check covered terminal steps


def test_success_is_estimated_like_the_environment(scenario_file):
    env = RobotEnv("simple", split="train")
    obs, _ = env.reset(seed=0)
    # Park the robot 0.4 m below its goal, facing it, humans far away.
    far = np.array([[10.0 + 2 * i, 10.0] for i in range(5)])
    obs = env.env.set_state(robot_position=(0.0, 3.6), robot_heading=math.pi / 2,
                            human_positions=far, human_goals=far)["robot_0"]
    action = 1 + 5 * 8 + 2                                # no turn (rotation 0), 0.6 m/s
    nxt, r, term, _, info = env.step(action)
    assert info["event"] == "success"
    la = Lookahead()
    o, a, n = torch.tensor(obs[None]), torch.tensor([action]), torch.tensor(nxt[None])
    reward, done = la.estimate_reward(o, a, la.previous_frame_humans(o, a, n))
    assert bool(done[0]) and reward.item() == pytest.approx(r, abs=1e-5)


# ---------------------------------------------------------------------- learning step
def test_update_is_finite_and_fills_every_loss():
    env = RobotEnv("simple", split="train")
    buf = ReplayBuffer(500, env.observation_space.shape[0])
    for o, a, r, term, n, _ in _transitions(steps=200):
        buf.add(o, a, r, term, n)
    for curiosity in ("hyper", "icm", "re3", "none"):
        torch.manual_seed(0)
        learner = D3QNLearner(ModelConfig(agent="hyp2nav", embedding_dim=2, curiosity=curiosity),
                              TrainConfig(batch_size=32))
        before = [p.clone() for p in learner.q.parameters()]
        rng = np.random.default_rng(0)
        for _ in range(3):
            losses = learner.update(buf.sample(rng, 32))
        assert all(math.isfinite(v) for v in losses.values()), (curiosity, losses)
        assert losses["td_simulated"] > 0 and losses["predictor"] > 0
        if curiosity == "none":
            assert losses["intrinsic_reward"] == 0
        else:
            assert losses["intrinsic_reward"] > 0
        assert any(not torch.equal(a, b) for a, b in zip(before, learner.q.parameters()))


def _filled_buffer(steps=200):
    env = RobotEnv("simple", split="train")
    buf = ReplayBuffer(500, env.observation_space.shape[0])
    for o, a, r, term, n, _ in _transitions(steps=steps):
        buf.add(o, a, r, term, n)
    return buf


def _learner_with_constant_bonus(bonus, **train):
    """An E = 2 Hyp²Nav learner (seed 0) whose HyperCuriosity still trains but pays ``bonus`` on
    every real and simulated transition."""
    torch.manual_seed(0)
    learner = D3QNLearner(ModelConfig(agent="hyp2nav", embedding_dim=2, curiosity="hyper"),
                          TrainConfig(batch_size=32, **train))
    cur = learner.curiosity
    real_step, extra_rewards = cur.real_step, cur.extra_rewards

    def constant_real(*args):
        loss, r_real, phi = real_step(*args)
        return loss, torch.full_like(r_real, bonus), phi

    cur.real_step = constant_real
    cur.extra_rewards = lambda *args: torch.full_like(extra_rewards(*args), bonus)
    return learner


def test_centred_intrinsic_reward_pays_nothing_for_staying_in_the_episode():
    """A constant intrinsic bonus on every transition is pure reward for not ending the episode;
    centred (the default) it leaves the TD targets as they are without curiosity, raw it shifts
    them. The logged intrinsic reward is the raw mean either way."""
    buf = _filled_buffer()

    def td_with_constant_bonus(bonus, centre):
        learner = _learner_with_constant_bonus(bonus, centre_intrinsic=centre)
        return learner.update(buf.sample(np.random.default_rng(0), 32))

    plain = td_with_constant_bonus(0.0, True)
    centred = td_with_constant_bonus(0.5, True)
    raw = td_with_constant_bonus(0.5, False)
    assert centred["td"] == pytest.approx(plain["td"], rel=1e-5)
    assert centred["td_simulated"] == pytest.approx(plain["td_simulated"], rel=1e-5)
    assert raw["td"] > plain["td"] + 0.1          # (Q + 0.5)² errors instead of Q²
    assert centred["intrinsic_reward"] == pytest.approx(0.5) == raw["intrinsic_reward"]


def test_intrinsic_cap_scales_the_bonus_to_its_running_mean():
    """With ``intrinsic_cap`` c and a running mean m > c of the raw bonus, the bonus enters the
    targets times c / m: a raw bonus of 0.5 with m = 0.5 and c = 0.1 trains exactly as an uncapped
    bonus of 0.1. The running mean starts at the first batch's raw mean and moves by 1 % a step,
    and it travels with the training state."""
    def learner_with_constant_bonus(bonus, cap):
        return _learner_with_constant_bonus(bonus, centre_intrinsic=False, intrinsic_cap=cap)

    batch = _filled_buffer().sample(np.random.default_rng(0), 32)
    capped = learner_with_constant_bonus(0.5, 0.1)
    assert capped.intrinsic_scale() == 1.0                 # no running mean yet
    capped.intrinsic_mean_ema = 0.5
    assert capped.intrinsic_scale() == pytest.approx(0.2)
    small = learner_with_constant_bonus(0.1, None)
    big = learner_with_constant_bonus(0.5, None)
    lc, ls, lb = capped.update(batch), small.update(batch), big.update(batch)
    assert lc["td"] == pytest.approx(ls["td"], rel=1e-5)
    assert lc["td_simulated"] == pytest.approx(ls["td_simulated"], rel=1e-5)
    assert lb["td"] > ls["td"] + 0.05
    assert lc["intrinsic_reward"] == pytest.approx(0.5)    # logged raw
    fresh = learner_with_constant_bonus(0.3, 0.1)
    fresh.update(batch)
    assert fresh.intrinsic_mean_ema == pytest.approx(0.3)
    fresh.intrinsic_mean_ema = 0.2
    fresh.update(batch)
    assert fresh.intrinsic_mean_ema == pytest.approx(0.99 * 0.2 + 0.01 * 0.3)
    resumed = learner_with_constant_bonus(0.3, 0.1)
    resumed.load_training_state(fresh.training_state())
    assert resumed.intrinsic_scale() == pytest.approx(fresh.intrinsic_scale()) == pytest.approx(0.1 / 0.201)
    assert big.intrinsic_mean_ema is None                  # no cap: nothing tracked


@pytest.mark.parametrize("cap", [0.0, -0.01, float("nan"), float("inf"), "0.1"])
def test_intrinsic_cap_must_be_a_positive_number(cap):
    with pytest.raises(ValueError, match="intrinsic_cap must be a positive number"):
        TrainConfig(intrinsic_cap=cap)


def test_intrinsic_fade_weights_the_bonus_from_start_to_end():
    """``intrinsic_fade=(start, end)``: weight 1 up to episode ``start``, linear to 0 at ``end``;
    the learner multiplies its intrinsic rewards by the weight the trainer sets, so a raw bonus of
    0.5 at weight 0.2 trains exactly as a bonus of 0.1, and at weight 0 as no bonus."""
    tc = TrainConfig(intrinsic_fade=(10, 20))
    assert [tc.intrinsic_weight(n) for n in (0, 10, 15, 19, 20, 500)] == pytest.approx(
        [1.0, 1.0, 0.5, 0.1, 0.0, 0.0])
    assert [TrainConfig(intrinsic_fade=[5, 5]).intrinsic_weight(n) for n in (4, 5, 6)] == [1.0, 0.0, 0.0]
    assert TrainConfig(intrinsic_fade=None).intrinsic_weight(10**6) == 1.0
    assert [TrainConfig().intrinsic_weight(n) for n in (3000, 4500, 6000)] == [1.0, 0.5, 0.0]   # default
    from crowdnav_mz.train import Options
    assert Options().intrinsic_fade == TrainConfig().intrinsic_fade      # the trainer's default is the learner's
    batch = _filled_buffer().sample(np.random.default_rng(0), 32)

    def td(bonus, weight):
        learner = _learner_with_constant_bonus(bonus, centre_intrinsic=False)
        learner.intrinsic_weight = weight
        return learner.update(batch)

    faded, small, off, none = td(0.5, 0.2), td(0.1, 1.0), td(0.5, 0.0), td(0.0, 1.0)
    assert faded["td"] == pytest.approx(small["td"], rel=1e-5)
    assert faded["td_simulated"] == pytest.approx(small["td_simulated"], rel=1e-5)
    assert off["td"] == pytest.approx(none["td"], rel=1e-5)
    assert small["td"] > none["td"] + 0.005
    assert faded["intrinsic_reward"] == pytest.approx(0.5)      # logged raw


@pytest.mark.parametrize("fade", [(20, 10), (-1, 5), (1.5, 3), (1,), "0,10", (True, 3)])
def test_intrinsic_fade_must_be_two_ordered_episode_counts(fade):
    with pytest.raises(ValueError, match="intrinsic_fade must be None or two episode counts"):
        TrainConfig(intrinsic_fade=fade)


def test_step_penalty_enters_every_target_as_a_constant_cost():
    """``step_penalty`` p subtracts p from the reward of every real and simulated TD target: it
    trains exactly as a constant uncentred bonus of −p, and differs from no penalty."""
    batch = _filled_buffer().sample(np.random.default_rng(0), 32)

    def td(bonus, penalty):
        return _learner_with_constant_bonus(bonus, centre_intrinsic=False,
                                            step_penalty=penalty).update(batch)

    penalised, negative_bonus, plain = td(0.0, 0.05), td(-0.05, 0.0), td(0.0, 0.0)
    assert penalised["td"] == pytest.approx(negative_bonus["td"], rel=1e-5)
    assert penalised["td_simulated"] == pytest.approx(negative_bonus["td_simulated"], rel=1e-5)
    assert abs(penalised["td"] - plain["td"]) > 1e-4
    assert penalised["intrinsic_reward"] == pytest.approx(0.0)     # the penalty is not a bonus


def test_epsilon_floor_explores_as_the_bonus_fades():
    """With curiosity, ε is ``epsilon_floor`` times the part of the bonus faded: 0 while it
    explores, the floor once it has faded; 0 throughout by default; without curiosity the
    floor does not apply (ε decays from 0.5 to 0.1)."""
    tc = TrainConfig(intrinsic_fade=(10, 20), epsilon_floor=0.1)
    assert [tc.epsilon(n, "hyper") for n in (0, 10, 15, 20, 900)] == pytest.approx(
        [0.0, 0.0, 0.05, 0.1, 0.1])
    assert TrainConfig(intrinsic_fade=(10, 20)).epsilon(900, "hyper") == 0.0
    assert TrainConfig(intrinsic_fade=None, epsilon_floor=0.1).epsilon(900, "hyper") == 0.0
    assert tc.epsilon(0, "none") == 0.5 and tc.epsilon(4000, "none") == pytest.approx(0.1)


@pytest.mark.parametrize("field,value", [("step_penalty", -0.01), ("step_penalty", float("nan")),
                                         ("step_penalty", float("inf")), ("epsilon_floor", 1.5),
                                         ("epsilon_floor", -0.1), ("epsilon_floor", "0.1")])
def test_step_penalty_and_epsilon_floor_are_checked(field, value):
    with pytest.raises(ValueError, match=field):
        TrainConfig(**{field: value})


@pytest.mark.parametrize("agent,curiosity", [("hyp2nav", "hyper"), ("sgd3qn", "re3")])
def test_intrinsic_rewards_are_those_a_training_step_uses(agent, curiosity):
    """``intrinsic_rewards`` gives a batch's raw real and simulated bonuses without training; the
    real ones' mean is what the next step logs (it computes them before it updates)."""
    torch.manual_seed(0)
    learner = D3QNLearner(ModelConfig(agent=agent, embedding_dim=2, curiosity=curiosity),
                          TrainConfig(batch_size=32))
    batch = _filled_buffer().sample(np.random.default_rng(0), 32)
    before = {k: v.clone() for k, v in learner.q.state_dict().items()}
    real, sim = learner.intrinsic_rewards(batch)
    assert real.shape == (32,) and sim.shape == (32 * 5,)
    assert bool((real >= 0).all()) and bool((sim >= 0).all()) and float(sim.std()) > 0
    assert all(torch.equal(v, learner.q.state_dict()[k]) for k, v in before.items())
    assert learner.update(batch)["intrinsic_reward"] == pytest.approx(float(real.mean()), rel=1e-5)
    with pytest.raises(ValueError, match="no curiosity module"):
        D3QNLearner(ModelConfig(agent=agent, embedding_dim=2, curiosity="none"),
                    TrainConfig(batch_size=32)).intrinsic_rewards(batch)


def test_hypercuriosity_reward_is_the_poincare_distance():
    torch.manual_seed(0)
    hc = HyperCuriosity(2)
    obs = torch.randn(6, 9 + 5 * 2)
    nxt = torch.randn(6, 9 + 5 * 2)
    act = torch.randint(0, 81, (6,))
    r = hc.intrinsic_reward(obs, act, nxt)
    phi, phi_next = hc.features(obs), hc.features(nxt)
    pred = hc.predict(phi, act)
    from crowdnav_mz.agents import hyperbolic as hyp
    torch.testing.assert_close(r, 0.1 * hyp.dist(phi_next, pred, 1.0))
    assert (r >= 0).all()
    # index maps rows of (action, next_obs) to their start state
    idx = torch.tensor([0, 0, 3])
    r2 = hc.intrinsic_reward(obs, act[:3], nxt[:3], idx)
    torch.testing.assert_close(r2, 0.1 * hyp.dist(phi_next[:3], hc.predict(phi[idx], act[:3]), 1.0))


def test_state_predictor_starts_from_constant_velocity():
    sp = StatePredictor(0.25)
    obs = torch.zeros(1, 9 + 5)
    obs[0, 9:] = torch.tensor([1.0, 2.0, 0.5, -0.5, 0.6])
    with torch.no_grad():
        for p in sp.motion[-1].parameters():
            p.zero_()
    torch.testing.assert_close(sp(obs)[0, 0], torch.tensor([1.125, 1.875, 0.5, -0.5, 0.6]))
    assert count_parameters(sp) == 16_071


def test_fused_attention_matches_torch_and_passes_gradcheck():
    from crowdnav_mz.agents._attention_kernels import pair_attention
    g = torch.Generator().manual_seed(1)
    n = 4
    allowed = np.ones((n, n), dtype=bool)
    allowed[1:, 0] = False
    args = [torch.randn(3, n, 6, dtype=torch.float64, generator=g, requires_grad=True),
            torch.randn(3, n, 6, dtype=torch.float64, generator=g, requires_grad=True),
            torch.randn(6, dtype=torch.float64, generator=g, requires_grad=True),
            torch.randn(1, dtype=torch.float64, generator=g, requires_grad=True)]
    left, right, w2, b2 = args
    e = torch.nn.functional.leaky_relu(torch.relu(left.unsqueeze(2) + right.unsqueeze(1)) @ w2 + b2, 0.04)
    ref = torch.softmax(e.masked_fill(~torch.from_numpy(allowed), float("-inf")), -1)
    out = pair_attention(*args, 0.04, allowed)
    torch.testing.assert_close(out, ref)
    with torch.no_grad():                                # the autograd-free path
        torch.testing.assert_close(pair_attention(*args, 0.04, allowed), ref)
    # float32 at training size, and M = 1 query row
    x, y, w, b = torch.randn(50, 11, 64), torch.randn(50, 11, 64), torch.randn(64), torch.randn(1)
    al = np.ones((11, 11), dtype=bool)
    al[1:, 0] = False
    e = torch.nn.functional.leaky_relu(torch.relu(x.unsqueeze(2) + y.unsqueeze(1)) @ w + b, 0.04)
    full = torch.softmax(e.masked_fill(~torch.from_numpy(al), float("-inf")), -1)
    torch.testing.assert_close(pair_attention(x, y, w, b, 0.04, al), full, atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(pair_attention(x[:, :1], y, w, b, 0.04, al[:1]), full[:, :1],
                               atol=1e-5, rtol=1e-4)
    assert (out[:, 1:, 0] == 0).all()
    assert torch.autograd.gradcheck(lambda *a: pair_attention(*a, 0.04, allowed), tuple(args))


def test_parallel_and_serial_attention_kernels_agree(monkeypatch):
    from crowdnav_mz.agents import _attention_kernels as ak

    g = torch.Generator().manual_seed(5)
    x = torch.randn(40, 11, 64, generator=g, requires_grad=True)
    y = torch.randn(40, 11, 64, generator=g, requires_grad=True)
    w = torch.randn(64, generator=g, requires_grad=True)
    b = torch.randn(1, generator=g, requires_grad=True)
    al = np.ones((11, 11), dtype=bool)
    al[1:, 0] = False
    results = []
    for threshold in (0, 1 << 62):                   # every call parallel / every call serial
        monkeypatch.setattr(ak, "PARALLEL_MIN_WORK", threshold)
        out = ak.pair_attention(x, y, w, b, 0.04, al)
        grads = torch.autograd.grad((out * torch.arange(11.0)).sum(), (x, y, w, b))
        results.append((out, *grads))
    for a, c in zip(*results):
        torch.testing.assert_close(a, c, atol=1e-5, rtol=1e-4)


def test_robot_only_embedding_equals_the_full_graph_row():
    enc = GraphEncoder()
    obs = torch.randn(7, 9 + 5 * 6)
    torch.testing.assert_close(enc.embed(obs), enc(obs)[:, 0])


# ------------------------------------------------------------------------- compiled path
def _replay(steps=300):
    env = RobotEnv("complex", split="train")
    buf = ReplayBuffer(1000, env.observation_space.shape[0])
    for o, a, r, term, n, _ in _transitions("complex", steps=steps):
        buf.add(o, a, r, term, n)
    return buf


def test_compiled_step_and_planner_match_eager_mode():
    """torch.compile changes the kernels, not the mathematics: the same losses, the same updated
    weights and the same planned actions as eager mode, to float32 rounding (the compiled step
    running its two halves on two threads)."""
    buf = _replay()
    learners = []
    for compiled in (False, True):
        torch.manual_seed(0)
        learner = D3QNLearner(ModelConfig(), TrainConfig(batch_size=32))
        if compiled:
            learner.compile()
            learner.parallel = True                    # from its second step on, on two threads
        learners.append(learner)
    eager, comp = learners
    rng_a, rng_b = np.random.default_rng(1), np.random.default_rng(1)
    for _ in range(3):
        la, lb = eager.update(buf.sample(rng_a, 32)), comp.update(buf.sample(rng_b, 32))
        for k in la:
            assert lb[k] == pytest.approx(la[k], rel=1e-3, abs=1e-6), k
    for slot, eager_fn in (("_front_fn", comp._front), ("_next_fn", comp._next), ("_td_fn", comp._td),
                           ("_cur_fn", comp._curiosity_real)):
        assert getattr(comp, slot) != eager_fn, slot  # compiled, not fallen back to eager
    for pa, pb in zip(eager.q.parameters(), comp.q.parameters()):
        torch.testing.assert_close(pa, pb, atol=1e-4, rtol=1e-3)
    obs = torch.from_numpy(buf.obs[:40])
    acts_eager = torch.cat([eager.plan(obs[i:i + 1]) for i in range(40)])
    acts_comp = torch.cat([comp.plan(obs[i:i + 1]) for i in range(40)])
    assert (acts_eager == acts_comp).sum() >= 39      # a near-tie may flip under rounding
    torch.testing.assert_close(comp.q(obs), eager.q(obs), atol=2e-3, rtol=1e-3)


def test_a_failing_compiler_falls_back_to_eager_with_a_warning(monkeypatch):
    from torch._dynamo.exc import TorchDynamoException

    def broken_compile(fn, **kw):
        def call(*a):
            raise TorchDynamoException("no C++ compiler found\nmore detail")
        return call

    monkeypatch.setattr(torch, "compile", broken_compile)
    buf = _replay(150)
    torch.manual_seed(0)
    learner = D3QNLearner(ModelConfig(), TrainConfig(batch_size=16))
    learner.compile()
    with pytest.warns(RuntimeWarning, match="torch.compile failed .*no C\\+\\+ compiler found"):
        losses = learner.update(buf.sample(np.random.default_rng(0), 16))
    assert math.isfinite(losses["td"]) and learner._td_fn == learner._td and learner._cur_fn == learner._curiosity_real
    with pytest.warns(RuntimeWarning, match="torch.compile failed"):
        action = learner.plan(torch.from_numpy(buf.obs[:1]))
    assert action.shape == (1,) and learner._plan_fn == learner._plan_eager

    # an error of the step itself is not taken for a compiler failure
    def compile_that_runs(fn, **kw):
        return fn

    monkeypatch.setattr(torch, "compile", compile_that_runs)
    other = D3QNLearner(ModelConfig(), TrainConfig(batch_size=16))
    other.compile()
    bad = buf.sample(np.random.default_rng(0), 16)
    bad["obs"] = bad["obs"][:, :-1]                     # not 9 + 5n columns
    with pytest.raises(ValueError, match="9 \\+ 5n entries"):
        other.update(bad)


@pytest.mark.parametrize("curiosity", ["hyper", "icm"])
def test_parallel_step_runs_curiosity_on_a_worker_and_changes_nothing(curiosity):
    """With ``parallel`` the curiosity half of a step (from the second step on) runs on the
    worker thread while the Q half is computed; losses and weights are bit-for-bit those of the
    sequential step."""
    import threading

    buf = _replay()
    learners, threads = [], []
    before = torch.get_num_threads()
    torch.set_num_threads(1)                           # as the trainer runs each half
    for parallel in (False, True):
        torch.manual_seed(0)
        learner = D3QNLearner(ModelConfig(curiosity=curiosity, agent="hyp2nav" if curiosity == "hyper" else "sgd3qn",
                                          embedding_dim=2 if curiosity == "hyper" else None),
                              TrainConfig(batch_size=32))
        learner.parallel = parallel
        step = learner._curiosity_step

        def recorded(*args, step=step, learner=learner):
            threads.append((learner.parallel, threading.current_thread().name))
            return step(*args)

        learner._curiosity_step = recorded
        learners.append(learner)
    seq, par = learners
    rng_a, rng_b = np.random.default_rng(2), np.random.default_rng(2)
    try:
        for _ in range(3):
            assert seq.update(buf.sample(rng_a, 32)) == par.update(buf.sample(rng_b, 32))
    finally:
        torch.set_num_threads(before)
    for name in ("q", "predictor", "curiosity"):
        for pa, pb in zip(getattr(seq, name).parameters(), getattr(par, name).parameters()):
            assert torch.equal(pa, pb), name
    on_worker = [name.startswith("d3qn-curiosity") for parallel, name in threads if parallel]
    assert on_worker == [False, True, True]            # the first step (which compiles) runs inline
    assert not any(name.startswith("d3qn-curiosity") for parallel, name in threads if not parallel)


def test_a_failing_parallel_step_waits_for_its_worker_and_names_the_error():
    """A bad batch fails with the shape error in the main thread; the worker's jobs of that
    step have ended when it does, and the learner trains on afterwards."""
    import time

    buf = _replay(150)
    torch.manual_seed(0)
    learner = D3QNLearner(ModelConfig(), TrainConfig(batch_size=16))
    learner.parallel = True
    rng = np.random.default_rng(0)
    learner.update(buf.sample(rng, 16))                 # the first step runs inline
    learner.update(buf.sample(rng, 16))                 # the second starts the worker
    submitted, submit = [], learner._worker.submit

    def recorded(*args):
        submitted.append(submit(*args))
        return submitted[-1]

    learner._worker.submit = recorded
    step = learner._curiosity_step

    def slow_step(*args):
        time.sleep(0.3)                                 # still running when the main thread fails
        return step(*args)

    learner._curiosity_step = slow_step
    bad = buf.sample(rng, 16)
    bad["obs"] = bad["obs"][:, :-1]                     # not 9 + 5n columns
    with pytest.raises(ValueError, match="9 \\+ 5n entries"):
        learner.update(bad)
    assert submitted and all(f.done() for f in submitted)
    learner._curiosity_step = step
    assert math.isfinite(learner.update(buf.sample(rng, 16))["td"])
