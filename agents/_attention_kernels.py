"""Fused pair-scoring kernels of the graph attention layers (numba), with a torch autograd wrapper.

The attention score of SG-D3QN's graph layer is an MLP on concatenated node pairs,
``s_ij = w2 · ReLU(W1a x_i + W1b x_j + b1) + b2``. In plain torch that materialises a
``(B, N, N, 64)`` tensor three times (sum, ReLU, product), which dominated training time (a
600-state batch: ~5 ms per layer on two cores). These kernels compute ``s`` and its gradients in
one pass over the pairs without storing the hidden layer (~15x faster at that size).

``pair_attention(left, right, w2, b2, slope, allowed)``: ``left = W1a x + b1`` ``(B, M, H)`` for
the query nodes and ``right = W1b x`` ``(B, N, H)``; the result is the ``(B, M, N)`` attention
weights ``softmax_j(LeakyReLU(s_ij))`` over the allowed pairs. Gradients flow to ``left``,
``right``, ``w2`` and ``b2``.
"""

from __future__ import annotations

import types

import numba as nb
import numpy as np
import torch


@nb.njit(parallel=True, fastmath=True, cache=True)
def _attention_forward(left, right, w2, b2, slope, allowed, key_mask, scores, weights):
    """Scores ``s``, then LeakyReLU, masked row softmax → ``weights``: pair ``(i, j)`` of sample
    ``b`` takes part when ``allowed[i, j]`` and ``key_mask[b, j]`` (the per-sample mask of
    padding nodes; all true without them)."""
    n_b, m, h = left.shape
    n = right.shape[1]
    for b in nb.prange(n_b):
        for i in range(m):
            top = -np.inf
            for j in range(n):
                s = b2
                for k in range(h):
                    v = left[b, i, k] + right[b, j, k]
                    if v > 0:
                        s += w2[k] * v
                scores[b, i, j] = s
                e = s if s > 0 else slope * s
                if allowed[i, j] and key_mask[b, j] and e > top:
                    top = e
            total = 0.0
            for j in range(n):
                if allowed[i, j] and key_mask[b, j]:
                    s = scores[b, i, j]
                    e = s if s > 0 else slope * s
                    x = np.exp(e - top)
                    weights[b, i, j] = x
                    total += x
                else:
                    weights[b, i, j] = 0.0
            for j in range(n):
                weights[b, i, j] /= total


@nb.njit(parallel=True, fastmath=True, cache=True)
def _attention_backward(left, right, w2, slope, scores, weights, grad, d_left, d_right,
                        d_w2_rows, d_b2_rows):
    n_b, m, h = left.shape
    n = right.shape[1]
    for b in nb.prange(n_b):
        for i in range(m):
            dot = 0.0
            for j in range(n):
                dot += weights[b, i, j] * grad[b, i, j]
            for j in range(n):
                a = weights[b, i, j]
                if a == 0:
                    continue
                g = a * (grad[b, i, j] - dot)
                if scores[b, i, j] <= 0:
                    g *= slope
                d_b2_rows[b] += g
                for k in range(h):
                    v = left[b, i, k] + right[b, j, k]
                    if v > 0:
                        gk = g * w2[k]
                        d_left[b, i, k] += gk
                        d_right[b, j, k] += gk
                        d_w2_rows[b, k] += g * v


# Serial builds of the same kernels for small inputs (a decision: 82 states): numba's thread pool
# costs more than it saves there, and much more when the other core is busy.
def _serial(kernel):
    # A copy of the function under its own name: numba's on-disk cache is keyed by the name, not
    # by the parallel flag, so the two builds must not share one.
    f = kernel.py_func
    g = types.FunctionType(f.__code__, f.__globals__, f.__name__ + "_serial", f.__defaults__,
                           f.__closure__)
    g.__qualname__ = f.__qualname__ + "_serial"
    return nb.njit(fastmath=True, cache=True)(g)


_attention_forward_serial = _serial(_attention_forward)
_attention_backward_serial = _serial(_attention_backward)
PARALLEL_MIN_WORK = 1 << 20
"""Pair-hidden units (``B·M·N·H``) from which the parallel kernels are used."""


def _forward_kernel(left: np.ndarray, right: np.ndarray):
    work = left.shape[0] * left.shape[1] * right.shape[1] * left.shape[2]
    return _attention_forward if work >= PARALLEL_MIN_WORK else _attention_forward_serial


def _key_mask(key_mask: torch.Tensor | None, b: int, n: int) -> np.ndarray:
    """The key mask as a ``(B, N)`` bool array (all true when ``None``)."""
    if key_mask is None:
        return np.ones((b, n), dtype=np.bool_)
    return np.ascontiguousarray(key_mask.detach().numpy())


def _backward_kernel(left: np.ndarray, right: np.ndarray):
    work = left.shape[0] * left.shape[1] * right.shape[1] * left.shape[2]
    return _attention_backward if work >= PARALLEL_MIN_WORK else _attention_backward_serial


class _PairAttention(torch.autograd.Function):
    @staticmethod
    def forward(ctx, left, right, w2, b2, slope, allowed, key_mask):
        l_np, r_np, w_np = _np(left), _np(right), _np(w2)
        shape = left.shape[:2] + (right.shape[1],)
        scores = np.empty(shape, dtype=l_np.dtype)
        weights = np.empty(shape, dtype=l_np.dtype)
        dt = l_np.dtype.type
        _forward_kernel(l_np, r_np)(l_np, r_np, w_np, dt(b2.item()), dt(slope), allowed, key_mask,
                                    scores, weights)
        ctx.slope = slope
        ctx.np_saved = (scores, weights)
        ctx.save_for_backward(left, right, w2)
        return torch.from_numpy(weights)

    @staticmethod
    def backward(ctx, grad):
        left, right, w2 = ctx.saved_tensors
        scores, weights = ctx.np_saved
        l_np, r_np, w_np, g_np = _np(left), _np(right), _np(w2), _np(grad)
        d_left = np.zeros_like(l_np)
        d_right = np.zeros_like(r_np)
        d_w2_rows = np.zeros((l_np.shape[0], l_np.shape[2]), dtype=l_np.dtype)
        d_b2_rows = np.zeros(l_np.shape[0], dtype=l_np.dtype)
        _backward_kernel(l_np, r_np)(l_np, r_np, w_np, l_np.dtype.type(ctx.slope), scores, weights, g_np,
                            d_left, d_right, d_w2_rows, d_b2_rows)
        return (torch.from_numpy(d_left), torch.from_numpy(d_right),
                torch.from_numpy(d_w2_rows.sum(0)), torch.from_numpy(d_b2_rows.sum(0, keepdims=True)),
                None, None, None)


def pair_attention(left: torch.Tensor, right: torch.Tensor, w2: torch.Tensor, b2: torch.Tensor,
                   slope: float, allowed: np.ndarray, key_mask: torch.Tensor | None = None
                   ) -> torch.Tensor:
    """Attention weights ``(B, M, N)`` of ``M`` query nodes (``left``, ``(B, M, H)``) over ``N``
    nodes (``right``, ``(B, N, H)``): ``softmax_j(LeakyReLU_slope(s_ij))`` over the pairs with
    ``allowed[i, j]`` (a boolean ``(M, N)`` array) and, when ``key_mask`` ``(B, N)`` (bool) is
    given, ``key_mask[b, j]``; every row must keep at least one ``j``. ``s`` as in
    :func:`pair_scores`. Pairs left out get weight 0 exactly."""
    if left.device.type != "cpu":
        return torch_attention(left, right, w2, b2, slope, allowed, key_mask)
    mask_np = _key_mask(key_mask, left.shape[0], right.shape[1])
    if torch.is_grad_enabled() and (left.requires_grad or right.requires_grad or w2.requires_grad
                                    or b2.requires_grad):
        return _PairAttention.apply(left, right, w2, b2, float(slope), allowed, mask_np)
    # No gradient wanted (targets, planning): call the kernel without autograd's bookkeeping.
    l_np = _np(left)
    shape = left.shape[:2] + (right.shape[1],)
    scores = np.empty(shape, dtype=l_np.dtype)
    weights = np.empty(shape, dtype=l_np.dtype)
    dt = l_np.dtype.type
    r_np = _np(right)
    _forward_kernel(l_np, r_np)(l_np, r_np, _np(w2), dt(b2.item()), dt(slope), allowed, mask_np,
                                scores, weights)
    return torch.from_numpy(weights)


def torch_attention(left: torch.Tensor, right: torch.Tensor, w2: torch.Tensor, b2: torch.Tensor,
                    slope: float, allowed: np.ndarray, key_mask: torch.Tensor | None = None
                    ) -> torch.Tensor:
    """:func:`pair_attention` in plain torch on any device (what it runs for tensors that are not
    on the CPU, e.g. a GPU's; autograd gives the gradients). It stores the ``(B, M, N, H)``
    hidden layer the kernels avoid."""
    e = torch.nn.functional.leaky_relu(pair_scores(left, right, w2, b2), slope)
    forbidden = ~torch.as_tensor(allowed, device=e.device)
    if key_mask is not None:
        forbidden = forbidden | ~key_mask[:, None, :]
    return torch.softmax(e.masked_fill(forbidden, float("-inf")), -1)


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().contiguous().numpy()


def pair_scores(left: torch.Tensor, right: torch.Tensor, w2: torch.Tensor, b2: torch.Tensor) -> torch.Tensor:
    """``s[b, i, j] = w2 · relu(left[b, i] + right[b, j]) + b2``, in plain torch (the reference the
    kernels are tested against, and the path for non-CPU tensors)."""
    return torch.relu(left.unsqueeze(2) + right.unsqueeze(1)) @ w2 + b2
