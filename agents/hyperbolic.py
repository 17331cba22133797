"""Poincaré-ball operations for the Hyp²Nav model (SPEC section 4), in plain PyTorch.

The ball of curvature ``-c`` (``c > 0``) is ``{x : |x| < 1/sqrt(c)}``. Every function takes ``c``
as a Python float or a 0-d tensor, broadcasts over leading dimensions and works along the last one.
Formulas and identities follow Ganea, Bécigneul & Hofmann (2018), "Hyperbolic Neural Networks",
in geoopt's conventions (geoopt's ``k`` is ``-c``): ``dist(0, expmap0(u)) = 2|u|``.

Why not geoopt at runtime
-------------------------
geoopt is general (any sign of curvature, a learnable curvature behind a softplus, ``dim``
arguments, Taylor branches near ``k = 0``, a ``torch.where`` for ``Mx = 0``), and every call pays
for that in extra tensor ops. At the batch size of a decision (1) the cost of a torch op is its
dispatch overhead (~1.5-4 µs on CPU, whatever its size), so the op count is the latency. Measured
on the development CPU (2 threads, shared with other jobs; torch 2.13.0+cpu, geoopt 0.5.1),
``expmap0 → mobius_matvec (32 × 32) → mobius_add`` on a (1, 32) float32 tensor, c = 1, best /
median of 25 × 2000 calls:

* under ``torch.no_grad()``: this module 71 / 76 µs, geoopt's ``PoincareBall`` methods 305 / 342 µs;
* recording autograd: this module 106 / 124 µs, geoopt 433 / 507 µs.

(A whole :class:`HypLinear` forward is 86 µs under ``no_grad``.)

geoopt stays a test dependency only: ``tests/test_hyperbolic.py`` checks these functions against
``geoopt.manifolds.stereographic.math``.

Optimiser
---------
No parameter here lives on the manifold: a :class:`HypLinear` weight is an ordinary Euclidean
matrix, and its bias is a tangent vector at the origin (``T_0`` of the ball is ``R^n``), mapped
into the ball by ``expmap0`` in ``forward``. For such parameters the Riemannian gradient is the
Euclidean one and the retraction is addition, so geoopt's ``RiemannianAdam`` would act exactly
as ``torch.optim.Adam`` (SPEC section 7 notes the same of the reference code). Use plain Adam.

Numerical guards
----------------
All tolerances are the module constants below, each with its reason; no other literal tolerance.
Outputs and gradients stay finite for zero vectors, points on or outside the boundary, and
inputs with components from 1e-30 to 1e38, in float32 and float64.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["ARTANH_CLAMP", "BALL_EPS", "MAX_COMPONENT", "MIN_DENOM", "MIN_NORM", "HypLinear", "dist",
           "expmap0", "hyp_relu", "logmap0", "mobius_add", "mobius_matvec", "project"]

Curvature = float | Tensor

# --- numerical guards (the only tolerances in this module) ---------------------------------------

MIN_NORM = 1e-15
"""Norms are clamped below at this, so tanh(s)/s and artanh(s)/s take their limit 1 at a zero (or
underflowed) vector and sqrt's gradient stays finite; exact, since both ratios are 1 to machine
precision for s < 1e-8."""

MAX_COMPONENT = 1e15
"""Inputs of project, expmap0, logmap0, mobius_matvec and hyp_relu are clipped to ±1e15 per
component before norms are squared, so float32 squares stay below 1e30·dim (a component of 1e38
would otherwise square to inf). Exact whenever no component exceeds it; a vector that has one is
deep in tanh's saturation (expmap0) or far outside the ball (logmap0) anyway."""

MIN_DENOM = 1e-15
"""Lower clamp of the Möbius-addition denominator, which is ≥ (1 - c|x||y|)² and vanishes only for
antipodal boundary points."""

BALL_EPS = {torch.float32: 4e-3, torch.float64: 1e-5}
"""project() keeps sqrt(c)|x| ≤ 1 - eps: nearer the boundary, rounding of |x| dominates
1 - sqrt(c)|x| and artanh (log map, distance) loses its accuracy (geoopt's values)."""

ARTANH_CLAMP = {torch.float32: 1.0 - 1e-7, torch.float64: 1.0 - 1e-15}
"""Largest argument given to artanh, so a point on or outside the boundary maps to a finite tangent
vector (artanh = 8.3 / 17.6) with a finite gradient instead of inf."""


def _check_dtype(dtype: torch.dtype) -> None:
    if dtype not in BALL_EPS:
        raise TypeError(f"Poincaré-ball ops support float32 and float64 tensors, got {dtype}")


def _guard(table: dict[torch.dtype, float], dtype: torch.dtype) -> float:
    _check_dtype(dtype)
    return table[dtype]


def _sqrt(c: Curvature) -> Curvature:
    if isinstance(c, Tensor):
        return c.sqrt()
    if not c > 0:
        raise ValueError(f"curvature c must be > 0, got {c!r}")
    return math.sqrt(c)


def _times(t: Tensor, k: Curvature) -> Tensor:
    """``t * k``, skipping the op for the Python float 1 (c = 1 is the reference curvature)."""
    return t if (not isinstance(k, Tensor) and k == 1.0) else t * k


def _norm(x: Tensor) -> Tensor:
    """|x| along the last dim (keepdim), clamped below at MIN_NORM."""
    return torch.linalg.vector_norm(x, dim=-1, keepdim=True).clamp_min(MIN_NORM)


def _clip(x: Tensor) -> Tensor:
    _check_dtype(x.dtype)
    return x.clamp(-MAX_COMPONENT, MAX_COMPONENT)


# The cores below take sqrt(c) and assume inputs whose squares cannot overflow (components within
# ±MAX_COMPONENT; ball points for _mobius_add). The public functions clip and call them;
# HypLinear calls them directly where its own intermediate results already satisfy that.


def _project(x: Tensor, sc: Curvature) -> Tensor:
    radius = (1.0 - _guard(BALL_EPS, x.dtype)) / sc
    return x * (radius / _norm(x)).clamp_max(1.0)


def _expmap0(u: Tensor, sc: Curvature) -> Tensor:
    s = _times(_norm(u), sc)
    # tanh(s) clamped at 1 - eps is exactly project() of the result, whose norm is tanh(s)/sqrt(c)
    return u * (torch.tanh(s).clamp_max(1.0 - _guard(BALL_EPS, u.dtype)) / s)


def _logmap0(y: Tensor, sc: Curvature) -> Tensor:
    s = _times(_norm(y), sc)
    return y * (torch.atanh(s.clamp_max(_guard(ARTANH_CLAMP, y.dtype))) / s)


def _mobius_add(x: Tensor, y: Tensor, c: Curvature) -> Tensor:
    cx = _times(x, c)
    cx2 = (cx * x).sum(-1, keepdim=True)
    cy2 = _times((y * y).sum(-1, keepdim=True), c)
    t = (cx * y).sum(-1, keepdim=True) * 2.0 + 1.0  # 1 + 2c<x,y>
    num = torch.addcmul((t + cy2) * x, 1.0 - cx2, y)
    return num / torch.addcmul(t, cx2, cy2).clamp_min(MIN_DENOM)


# --- the operations --------------------------------------------------------------------------------


def project(x: Tensor, c: Curvature) -> Tensor:
    """Pull ``x`` radially into the ball of radius ``R = (1 - BALL_EPS[dtype]) / sqrt(c)``.

    ``project(x) = x · min(1, R / |x|)``.

    Identities: ``project(x) == x`` (bitwise) for ``|x| ≤ R``; ``|project(x)| ≤ R`` and
    idempotent (up to rounding); keeps the direction of ``x`` (components beyond ±MAX_COMPONENT
    are clipped first).
    """
    return _project(_clip(x), _sqrt(c))


def expmap0(u: Tensor, c: Curvature) -> Tensor:
    """Exponential map at the origin, result projected.

    ``expmap0(u) = tanh(sqrt(c)|u|) · u / (sqrt(c)|u|)``, then :func:`project`.

    Identities: ``expmap0(0) = 0``; ``|expmap0(u)| = tanh(sqrt(c)|u|) / sqrt(c)``;
    ``logmap0(expmap0(u)) = u`` below saturation; ``expmap0(-u) = -expmap0(u)``;
    ``dist(0, expmap0(u)) = 2|u|``.
    """
    return _expmap0(_clip(u), _sqrt(c))


def logmap0(y: Tensor, c: Curvature) -> Tensor:
    """Logarithmic map at the origin (inverse of :func:`expmap0`).

    ``logmap0(y) = artanh(sqrt(c)|y|) · y / (sqrt(c)|y|)``, artanh's argument clamped at
    ARTANH_CLAMP (points on or outside the boundary map to the largest finite tangent vector).

    Identities: ``logmap0(0) = 0``; ``|logmap0(y)| = artanh(sqrt(c)|y|) / sqrt(c)``;
    ``expmap0(logmap0(y)) = y`` inside the projected ball; ``logmap0(-y) = -logmap0(y)``.
    """
    return _logmap0(_clip(y), _sqrt(c))


def mobius_add(x: Tensor, y: Tensor, c: Curvature) -> Tensor:
    """Möbius addition ``x ⊕ y`` (not projected: wrap in :func:`project` where it matters).

    ``x ⊕ y = ((1 + 2c<x,y> + c|y|²) x + (1 - c|x|²) y) / (1 + 2c<x,y> + c²|x|²|y|²)``.

    Identities: ``x ⊕ 0 = 0 ⊕ x = x``; ``(-x) ⊕ x = x ⊕ (-x) = 0``; left cancellation
    ``(-x) ⊕ (x ⊕ y) = y``; ``x ↦ a ⊕ x`` is an isometry of :func:`dist`; it tends to ``x + y``
    as ``c → 0``; neither commutative nor associative. Inputs are ball points: their components
    are clipped to ±1/sqrt(c) (exact for every ball point) so that invalid inputs stay finite.
    """
    r = 1.0 / _sqrt(c)
    if isinstance(r, Tensor):
        r = r.to(x.dtype)
        return _mobius_add(torch.clamp(x, -r, r), torch.clamp(y, -r, r), c)
    return _mobius_add(x.clamp(-r, r), y.clamp(-r, r), c)


def mobius_matvec(weight: Tensor, x: Tensor, c: Curvature) -> Tensor:
    """Möbius matrix-vector product ``M ⊗ x``, ``weight`` of shape (out, in) as in ``nn.Linear``.

    ``M ⊗ x = tanh(|Mx|/|x| · artanh(sqrt(c)|x|)) · Mx / (sqrt(c)|Mx|)``, and ``0`` where
    ``Mx = 0``; computed as ``expmap0(M logmap0(x))`` (the same thing), result projected.

    Identities: ``I ⊗ x = x``; ``(M1 M2) ⊗ x = M1 ⊗ (M2 ⊗ x)``;
    ``M ⊗ x = expmap0(M logmap0(x))``; ``|Q ⊗ x| = |x|`` for orthogonal ``Q``; ``M ⊗ 0 = 0``.
    """
    sc = _sqrt(c)
    # |M logmap0(x)| <= |M| * artanh(ARTANH_CLAMP) / sqrt(c): no clip needed before the exp map
    return _expmap0(F.linear(_logmap0(_clip(x), sc), weight), sc)


def dist(x: Tensor, y: Tensor, c: Curvature, keepdim: bool = False) -> Tensor:
    """Geodesic distance ``d(x, y) = 2/sqrt(c) · artanh(sqrt(c) |(-x) ⊕ y|)``.

    Identities: ``d(x, y) = d(y, x)``; ``d(x, x) = 0``; ``d(x, z) ≤ d(x, y) + d(y, z)``;
    ``d(0, x) = 2/sqrt(c) · artanh(sqrt(c)|x|)``; ``d(0, expmap0(u)) = 2|u|``;
    ``d(a ⊕ x, a ⊕ y) = d(x, y)`` (Möbius translations are isometries).
    """
    sc = _sqrt(c)
    n = _times(torch.linalg.vector_norm(mobius_add(-x, y, c), dim=-1, keepdim=keepdim), sc)
    return torch.atanh(n.clamp_max(_guard(ARTANH_CLAMP, n.dtype))) * (2.0 / sc)


def hyp_relu(x: Tensor, c: Curvature) -> Tensor:
    """Hyperbolic ReLU ``expmap0(relu(logmap0(x)))`` (the Möbius version of ReLU).

    Identities: ``hyp_relu(x)`` is a non-negative multiple of ``relu(x)`` (logmap0 and expmap0
    only rescale); points with all components ≥ 0 are unchanged (inside the projected ball), points
    with all components ≤ 0 map to the origin.
    """
    sc = _sqrt(c)
    return _expmap0(torch.relu(_logmap0(_clip(x), sc)), sc)


class HypLinear(nn.Module):
    """Hyperbolic linear layer (SPEC section 4): ``y = project((W ⊗ x) ⊕ expmap0(b))``.

    Parameters are exactly those of ``nn.Linear(in_features, out_features, bias)``:
    ``weight`` (out, in) and ``bias`` (out,), ``in·out + out`` in all; both Euclidean (the bias is a
    tangent vector at the origin), so plain Adam is the right optimiser. Initialisation: ``weight``
    as ``nn.Linear`` (Kaiming uniform, ``a = sqrt(5)``); ``bias`` uniform in ±1e-3 (not
    ``nn.Linear``'s ±1/sqrt(in): a large random bias would translate every output off the origin).
    ``forward(x, c)`` takes the curvature of the model it belongs to.
    """

    BIAS_INIT = 1e-3

    def __init__(self, in_features: int, out_features: int, bias: bool = True) -> None:
        super().__init__()
        self.in_features = in_features
        self.out_features = out_features
        self.weight = nn.Parameter(torch.empty(out_features, in_features))
        if bias:
            self.bias = nn.Parameter(torch.empty(out_features))
        else:
            self.register_parameter("bias", None)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        nn.init.kaiming_uniform_(self.weight, a=math.sqrt(5))
        if self.bias is not None:
            nn.init.uniform_(self.bias, -self.BIAS_INIT, self.BIAS_INIT)

    def forward(self, x: Tensor, c: Curvature) -> Tensor:
        mx = mobius_matvec(self.weight, x, c)
        if self.bias is None:
            return mx
        sc = _sqrt(c)
        # both terms are projected ball points, so the unclipped cores are exact and safe here
        return _project(_mobius_add(mx, _expmap0(_clip(self.bias), sc), c), sc)

    def extra_repr(self) -> str:
        return (f"in_features={self.in_features}, out_features={self.out_features}, "
                f"bias={self.bias is not None}")
