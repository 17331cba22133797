"""The Poincaré-ball operations (agents/hyperbolic.py): the identities each docstring states, over
seeds, dtypes and curvatures; finite outputs and gradients on degenerate inputs; agreement with
geoopt where it is installed."""

from __future__ import annotations

import math

import pytest
import torch

from crowdnav_mz.agents import hyperbolic as hyp

DTYPES = [torch.float32, torch.float64]
DTYPE_IDS = ["float32", "float64"]
CURVATURES = [0.1, 1.0, 2.5]
SEEDS = [0, 1, 2]
DIM = 8

# Tolerances of the closed-form identities (float32 loses ~10x its eps near sqrt(c)|x| = 0.9).
TOL = {torch.float32: dict(rtol=1e-4, atol=2e-5), torch.float64: dict(rtol=1e-9, atol=1e-10)}
# Agreement with geoopt (the brief: ~1e-5 in float32, 1e-10 in float64).
GEOOPT_TOL = {torch.float32: dict(rtol=1e-5, atol=1e-5), torch.float64: dict(rtol=1e-10, atol=1e-10)}


@pytest.fixture(params=[(s, d, c) for s in SEEDS for d in DTYPES for c in CURVATURES],
                ids=lambda p: f"seed{p[0]}-{str(p[1])[6:]}-c{p[2]}")
def case(request):
    """(generator, dtype, c) for every seed × dtype × curvature."""
    seed, dtype, c = request.param
    return torch.Generator().manual_seed(seed), dtype, c


def ball_points(gen, n, c, dtype, max_radius=0.8, dim=DIM):
    """n random points with sqrt(c)|x| uniform in [0, max_radius], random directions."""
    d = torch.randn(n, dim, generator=gen, dtype=torch.float64)
    r = torch.rand(n, 1, generator=gen, dtype=torch.float64) * max_radius / math.sqrt(c)
    return (d / d.norm(dim=-1, keepdim=True) * r).to(dtype)


def tangents(gen, n, c, dtype, max_norm=2.0, dim=DIM):
    """n random tangent vectors with sqrt(c)|u| uniform in [0, max_norm] (tanh(2) stays inside
    the projection radius in both dtypes)."""
    return ball_points(gen, n, c, dtype, max_radius=max_norm, dim=dim)


def matrices(gen, dtype, out=DIM, inp=DIM, scale=0.8):
    m = torch.randn(out, inp, generator=gen, dtype=torch.float64) * scale / math.sqrt(inp)
    return m.to(dtype)


def close(a, b, dtype, tol=TOL):
    torch.testing.assert_close(a, b, **tol[dtype])


def max_radius(c, dtype):
    return (1 - hyp.BALL_EPS[dtype]) / math.sqrt(c)


# --- exp / log / project ---------------------------------------------------------------------------


def test_exp_log_are_inverse(case):
    gen, dtype, c = case
    u = tangents(gen, 64, c, dtype)
    close(hyp.logmap0(hyp.expmap0(u, c), c), u, dtype)
    x = ball_points(gen, 64, c, dtype, max_radius=0.9)
    close(hyp.expmap0(hyp.logmap0(x, c), c), x, dtype)


def test_exp_log_norms(case):
    gen, dtype, c = case
    u = tangents(gen, 64, c, dtype)
    un = u.norm(dim=-1)
    close(hyp.expmap0(u, c).norm(dim=-1), torch.tanh(math.sqrt(c) * un) / math.sqrt(c), dtype)
    close(hyp.dist(torch.zeros_like(u), hyp.expmap0(u, c), c), 2 * un, dtype)
    close(hyp.expmap0(-u, c), -hyp.expmap0(u, c), dtype)
    x = ball_points(gen, 64, c, dtype)
    xn = x.norm(dim=-1)
    close(hyp.logmap0(x, c).norm(dim=-1), torch.atanh(math.sqrt(c) * xn) / math.sqrt(c), dtype)


def test_expmap0_saturates_at_the_projection_radius(case):
    gen, dtype, c = case
    u = tangents(gen, 16, c, dtype) * 100
    torch.testing.assert_close(hyp.expmap0(u, c), hyp.project(u, c), **TOL[dtype])


def test_project(case):
    gen, dtype, c = case
    r = max_radius(c, dtype)
    inside = ball_points(gen, 32, c, dtype, max_radius=1 - hyp.BALL_EPS[dtype])
    assert torch.equal(hyp.project(inside, c), inside)  # bitwise unchanged
    outside = ball_points(gen, 32, c, dtype, max_radius=1.0)  # some in the shell beyond R
    outside = torch.cat([outside, inside * 3, inside * 1e6])
    p = hyp.project(outside, c)
    n = outside.norm(dim=-1, keepdim=True)
    expected = torch.where(n > r, outside / n * r, outside)
    close(p, expected, dtype)
    assert (p.norm(dim=-1) <= r * (1 + 4 * torch.finfo(dtype).eps)).all()
    close(hyp.project(p, c), p, dtype)  # idempotent (up to rounding of the new norm)


# --- Möbius addition -------------------------------------------------------------------------------


def test_mobius_add_identities(case):
    gen, dtype, c = case
    x, y = ball_points(gen, 64, c, dtype), ball_points(gen, 64, c, dtype)
    zero = torch.zeros_like(x)
    close(hyp.mobius_add(x, zero, c), x, dtype)
    close(hyp.mobius_add(zero, x, c), x, dtype)
    close(hyp.mobius_add(-x, x, c), zero, dtype)
    close(hyp.mobius_add(x, -x, c), zero, dtype)
    close(hyp.mobius_add(-x, hyp.mobius_add(x, y, c), c), y, dtype)  # left cancellation
    assert (hyp.mobius_add(x, y, c).norm(dim=-1) < 1 / math.sqrt(c)).all()


def test_mobius_add_tends_to_vector_addition_as_c_goes_to_zero():
    x = torch.randn(16, DIM, dtype=torch.float64)
    y = torch.randn(16, DIM, dtype=torch.float64)
    torch.testing.assert_close(hyp.mobius_add(x, y, 1e-12), x + y, rtol=1e-9, atol=1e-9)


# --- Möbius matrix-vector product ------------------------------------------------------------------


def test_mobius_matvec_identities(case):
    gen, dtype, c = case
    x = ball_points(gen, 64, c, dtype)
    m1, m2 = matrices(gen, dtype), matrices(gen, dtype)
    eye = torch.eye(DIM, dtype=dtype)
    close(hyp.mobius_matvec(eye, x, c), x, dtype)
    close(hyp.mobius_matvec(m1 @ m2, x, c),
          hyp.mobius_matvec(m1, hyp.mobius_matvec(m2, x, c), c), dtype)
    close(hyp.mobius_matvec(m1, x, c), hyp.expmap0(hyp.logmap0(x, c) @ m1.T, c), dtype)
    v = torch.randn(DIM, 1, generator=gen, dtype=torch.float64)
    q = (torch.eye(DIM, dtype=torch.float64) - 2 * v @ v.T / (v.T @ v)).to(dtype)  # a reflection
    close(hyp.mobius_matvec(q, x, c).norm(dim=-1), x.norm(dim=-1), dtype)  # rotations: isometries


def test_mobius_matvec_formula_and_shapes(case):
    gen, dtype, c = case
    x = ball_points(gen, 24, c, dtype).reshape(2, 3, 4, DIM)  # leading dims broadcast
    m = matrices(gen, dtype, out=5)
    out = hyp.mobius_matvec(m, x, c)
    assert out.shape == (2, 3, 4, 5)
    sc = math.sqrt(c)
    mx = x @ m.T
    xn, mxn = x.norm(dim=-1, keepdim=True), mx.norm(dim=-1, keepdim=True)
    close(out, torch.tanh(mxn / xn * torch.atanh(sc * xn)) * mx / (sc * mxn), dtype)


def test_mobius_matvec_zero_image_is_zero(case):
    gen, dtype, c = case
    x = ball_points(gen, 8, c, dtype)
    zero_map = torch.zeros(4, DIM, dtype=dtype)
    assert torch.equal(hyp.mobius_matvec(zero_map, x, c), torch.zeros(8, 4, dtype=dtype))
    m = matrices(gen, dtype)
    m[:, 0] = 0  # x along e0 lies in the kernel
    x0 = torch.zeros(3, DIM, dtype=dtype)
    x0[:, 0] = torch.tensor([0.1, 0.5, 0.9], dtype=dtype) / math.sqrt(c)
    assert torch.equal(hyp.mobius_matvec(m, x0, c), torch.zeros(3, DIM, dtype=dtype))
    origin = torch.zeros(2, DIM, dtype=dtype)
    assert torch.equal(hyp.mobius_matvec(m, origin, c), origin)


# --- distance --------------------------------------------------------------------------------------


def test_dist_is_a_metric(case):
    gen, dtype, c = case
    x, y, z = (ball_points(gen, 128, c, dtype) for _ in range(3))
    dxy = hyp.dist(x, y, c)
    assert dxy.shape == (128,) and (dxy >= 0).all()
    close(dxy, hyp.dist(y, x, c), dtype)
    close(hyp.dist(x, x, c), torch.zeros(128, dtype=dtype), dtype)
    slack = 1e-5 if dtype == torch.float32 else 1e-10
    assert (hyp.dist(x, z, c) <= dxy + hyp.dist(y, z, c) + slack).all()
    assert hyp.dist(x, y, c, keepdim=True).shape == (128, 1)


def test_dist_from_origin_and_translation_invariance(case):
    gen, dtype, c = case
    a, x, y = (ball_points(gen, 64, c, dtype) for _ in range(3))
    sc = math.sqrt(c)
    close(hyp.dist(torch.zeros_like(x), x, c), 2 / sc * torch.atanh(sc * x.norm(dim=-1)), dtype)
    close(hyp.dist(hyp.mobius_add(a, x, c), hyp.mobius_add(a, y, c), c), hyp.dist(x, y, c), dtype)


# --- hyperbolic ReLU -------------------------------------------------------------------------------


def test_hyp_relu(case):
    gen, dtype, c = case
    x = ball_points(gen, 64, c, dtype)
    close(hyp.hyp_relu(x, c), hyp.expmap0(torch.relu(hyp.logmap0(x, c)), c), dtype)
    out, rx = hyp.hyp_relu(x, c), torch.relu(x)
    ratio = out.norm(dim=-1, keepdim=True) / rx.norm(dim=-1, keepdim=True).clamp_min(1e-30)
    close(out, rx * ratio, dtype)  # a non-negative multiple of relu(x)
    close(hyp.hyp_relu(x.abs(), c), x.abs(), dtype)
    assert torch.equal(hyp.hyp_relu(-x.abs(), c), torch.zeros_like(x))


# --- HypLinear -------------------------------------------------------------------------------------


def test_hyp_linear_parameters_match_nn_linear():
    for bias in (True, False):
        layer, ref = hyp.HypLinear(32, 7, bias=bias), torch.nn.Linear(32, 7, bias=bias)
        assert sum(p.numel() for p in layer.parameters()) == 32 * 7 + 7 * bias
        assert [(n, p.shape) for n, p in layer.named_parameters()] == \
            [(n, p.shape) for n, p in ref.named_parameters()]
        assert list(layer.buffers()) == []
    layer = hyp.HypLinear(32, 7)
    assert layer.bias.abs().max() <= hyp.HypLinear.BIAS_INIT
    bound = 1 / math.sqrt(32)  # kaiming_uniform(a=sqrt(5)) as nn.Linear
    assert layer.weight.abs().max() <= bound


@pytest.mark.parametrize("dtype", DTYPES, ids=DTYPE_IDS)
@pytest.mark.parametrize("c", CURVATURES)
def test_hyp_linear_forward(dtype, c):
    gen = torch.Generator().manual_seed(3)
    layer = hyp.HypLinear(DIM, 5).to(dtype)
    with torch.no_grad():
        layer.bias.uniform_(-0.5, 0.5, generator=gen)
    x = ball_points(gen, 32, c, dtype).reshape(4, 8, DIM)
    y = layer(x, c)
    assert y.shape == (4, 8, 5)
    expected = hyp.project(hyp.mobius_add(hyp.mobius_matvec(layer.weight, x, c),
                                          hyp.expmap0(layer.bias, c), c), c)
    close(y, expected, dtype)
    close(layer(x, torch.tensor(c, dtype=dtype)), y, dtype)  # a 0-d tensor curvature
    assert (y.norm(dim=-1) <= max_radius(c, dtype) * (1 + 1e-6)).all()
    nobias = hyp.HypLinear(DIM, 5, bias=False).to(dtype)
    close(nobias(x, c), hyp.mobius_matvec(nobias.weight, x, c), dtype)


@pytest.mark.parametrize("dtype", DTYPES, ids=DTYPE_IDS)
@pytest.mark.parametrize("c", CURVATURES)
def test_hyp_linear_gradient_at_boundary(dtype, c):
    layer = hyp.HypLinear(DIM, 5).to(dtype)
    x = torch.cat([degenerate(name, dtype, c) for name in DEGENERATE])
    x.requires_grad_(True)
    y = layer(x, c)
    assert torch.isfinite(y).all()
    assert (y.norm(dim=-1) <= max_radius(c, dtype) * (1 + 1e-6)).all()
    y.sum().backward()
    for g in (x.grad, layer.weight.grad, layer.bias.grad):
        assert torch.isfinite(g).all()


# --- robustness: finite outputs and gradients on degenerate inputs ---------------------------------

DEGENERATE = ["zero", "tiny_norm", "tiny_components", "boundary", "axis_boundary", "outside",
              "huge_norm", "huge_components"]


def degenerate(name, dtype, c, n=4):
    g = torch.Generator().manual_seed(11)
    d = torch.randn(n, DIM, generator=g, dtype=torch.float64)
    d = d / d.norm(dim=-1, keepdim=True)
    sign = torch.where(torch.rand(n, DIM, generator=g) < 0.5, -1.0, 1.0).to(torch.float64)
    r = 1 / math.sqrt(c)
    x = {
        "zero": torch.zeros(n, DIM, dtype=torch.float64),
        "tiny_norm": d * 1e-30,
        "tiny_components": sign * 1e-30,
        "boundary": d * r,  # on the boundary up to rounding
        "axis_boundary": torch.eye(DIM, dtype=torch.float64)[:n] * r,
        "outside": d * 2 * r,
        "huge_norm": d * 1e30,
        "huge_components": sign * 1e38,
    }[name]
    return x.to(dtype)


UNARY = {"project": hyp.project, "expmap0": hyp.expmap0, "logmap0": hyp.logmap0,
         "hyp_relu": hyp.hyp_relu}
BINARY = {"mobius_add": hyp.mobius_add, "dist": hyp.dist}
IN_BALL = {"project", "expmap0", "hyp_relu", "mobius_matvec"}


def assert_finite_with_grad(out, *inputs):
    assert torch.isfinite(out).all(), out
    out.sum().backward()
    for t in inputs:
        assert t.grad is not None and torch.isfinite(t.grad).all(), t.grad


@pytest.mark.parametrize("dtype", DTYPES, ids=DTYPE_IDS)
@pytest.mark.parametrize("c", CURVATURES)
@pytest.mark.parametrize("name", DEGENERATE)
def test_degenerate_inputs_give_finite_outputs_and_gradients(name, dtype, c):
    other = ball_points(torch.Generator().manual_seed(5), 4, c, dtype)
    for op_name, op in UNARY.items():
        x = degenerate(name, dtype, c).requires_grad_(True)
        out = op(x, c)
        assert_finite_with_grad(out, x)
        if op_name in IN_BALL:
            assert (out.norm(dim=-1) <= max_radius(c, dtype) * (1 + 1e-6)).all(), op_name
    x = degenerate(name, dtype, c).requires_grad_(True)
    w = matrices(torch.Generator().manual_seed(6), dtype).requires_grad_(True)
    out = hyp.mobius_matvec(w, x, c)
    assert_finite_with_grad(out, x, w)
    assert (out.norm(dim=-1) <= max_radius(c, dtype) * (1 + 1e-6)).all()
    for op in BINARY.values():
        for pair in ("left", "right", "both", "antipodal"):
            x = degenerate(name, dtype, c).requires_grad_(True)
            y = other.clone().requires_grad_(True)
            args = {"left": (x, y), "right": (y, x), "both": (x, x), "antipodal": (-x, x)}[pair]
            used = [t for t in (x, y) if any(t is a for a in args)]
            assert_finite_with_grad(op(*args, c), *used)


def test_tiny_and_zero_inputs_are_exact():
    for dtype in DTYPES:
        x = torch.full((2, DIM), 1e-30, dtype=dtype)
        for op in (hyp.expmap0, hyp.logmap0, hyp.project, hyp.hyp_relu):
            torch.testing.assert_close(op(x, 1.0), x, rtol=1e-6, atol=0)
            assert torch.equal(op(torch.zeros_like(x), 1.0), torch.zeros_like(x))
        eye = torch.eye(DIM, dtype=dtype)
        torch.testing.assert_close(hyp.mobius_matvec(eye, x, 1.0), x, rtol=1e-6, atol=0)


def test_curvature_gradient_is_finite():
    c = torch.tensor(1.0, requires_grad=True)
    layer = hyp.HypLinear(DIM, 4)
    x = torch.cat([degenerate(n, torch.float32, 1.0) for n in DEGENERATE])
    out = hyp.dist(layer(hyp.expmap0(x, c), c), torch.zeros(4), c)
    assert_finite_with_grad(out, c)


def test_guards_reject_bad_curvature_and_dtype():
    with pytest.raises(ValueError, match="curvature"):
        hyp.expmap0(torch.zeros(3), 0.0)
    with pytest.raises(TypeError, match="float32 and float64"):
        hyp.logmap0(torch.zeros(3, dtype=torch.float16), 1.0)


def test_public_functions_document_formula_and_identities():
    for name in ("project", "expmap0", "logmap0", "mobius_add", "mobius_matvec", "dist", "hyp_relu"):
        doc = getattr(hyp, name).__doc__
        assert doc and "Identities" in doc, name


# --- agreement with geoopt -------------------------------------------------------------------------


@pytest.fixture
def gmath():
    return pytest.importorskip("geoopt.manifolds.stereographic.math")


def test_matches_geoopt_math(case, gmath):
    gen, dtype, c = case
    k = torch.tensor(-c, dtype=dtype)
    x, y = ball_points(gen, 64, c, dtype), ball_points(gen, 64, c, dtype)
    u = tangents(gen, 64, c, dtype)
    m = matrices(gen, dtype, out=5)

    def agree(ours, theirs):
        torch.testing.assert_close(ours, theirs, **GEOOPT_TOL[dtype])

    agree(hyp.expmap0(u, c), gmath.project(gmath.expmap0(u, k=k), k=k))
    agree(hyp.logmap0(x, c), gmath.logmap0(x, k=k))
    agree(hyp.mobius_add(x, y, c), gmath.mobius_add(x, y, k=k))
    agree(hyp.mobius_matvec(m, x, c), gmath.mobius_matvec(m, x, k=k))
    agree(hyp.dist(x, y, c), gmath.dist(x, y, k=k))
    agree(hyp.project(x * 2, c), gmath.project(x * 2, k=k))


@pytest.mark.parametrize("c", CURVATURES)
def test_matches_geoopt_poincare_ball(c):
    geoopt = pytest.importorskip("geoopt")
    ball = geoopt.PoincareBall(c=c)
    gen = torch.Generator().manual_seed(7)
    u = tangents(gen, 16, c, torch.float32, dim=32)
    w = matrices(gen, torch.float32, out=32, inp=32)
    b = ball_points(gen, 16, c, torch.float32, dim=32)
    ours = hyp.mobius_add(hyp.mobius_matvec(w, hyp.expmap0(u, c), c), b, c)
    theirs = ball.mobius_add(ball.mobius_matvec(w, ball.expmap0(u)), b)
    torch.testing.assert_close(ours, theirs, **GEOOPT_TOL[torch.float32])
