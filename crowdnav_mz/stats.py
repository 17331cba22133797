"""Correlations with intervals for samples made of episodes: Pearson's r and Spearman's ρ (as
``scipy.stats`` computes them), Fisher-z intervals, and a bootstrap over whole episodes
(``scipy.stats.bootstrap``) whose statistic weighs each step by how often its episode was drawn.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

__all__ = ["correlation_grid", "correlations", "fisher_interval", "pearson", "rankdata", "spearman"]


def rankdata(x: np.ndarray) -> np.ndarray:
    """Ranks ``1 … n`` with ties given their average rank (``scipy.stats.rankdata``)."""
    from scipy.stats import rankdata as ranks

    return ranks(np.asarray(x, dtype=np.float64), method="average")


def _check_pair(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    if len(x) != len(y) or len(x) < 3:
        raise ValueError(f"need two samples of the same length >= 3, got {len(x)} and {len(y)}")
    return x, y


def pearson(x: np.ndarray, y: np.ndarray) -> float:
    """Pearson's r (``scipy.stats.pearsonr``); NaN when a sample is constant."""
    return _correlation("pearsonr", *_check_pair(x, y))


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's ρ, Pearson's r of the average ranks (``scipy.stats.spearmanr``)."""
    return _correlation("spearmanr", *_check_pair(x, y))


def _correlation(name: str, x: np.ndarray, y: np.ndarray) -> float:
    import warnings

    from scipy import stats

    if np.ptp(x) == 0 or np.ptp(y) == 0:
        return math.nan
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", stats.ConstantInputWarning)
        return float(getattr(stats, name)(x, y).statistic)


def _weighted_pearson(x: np.ndarray, y: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Pearson's r of each row of weights ``w`` ``(B, N)`` over the steps ``x``, ``y`` (``(N,)``
    or ``(B, N)``): the r of the sample with step ``i`` repeated ``w[b, i]`` times. NaN where
    either is constant."""
    total = w.sum(axis=1, keepdims=True)
    dx = x - (w * x).sum(axis=1, keepdims=True) / total
    dy = y - (w * y).sum(axis=1, keepdims=True) / total
    sxy, sxx, syy = (w * dx * dy).sum(1), (w * dx * dx).sum(1), (w * dy * dy).sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = sxy / np.sqrt(sxx * syy)
    drawn = w > 0                    # constant over the drawn steps: no correlation (scipy: NaN)
    flat_x = np.where(drawn, np.abs(dx), 0.0).max(axis=1) <= 1e-12 * np.maximum(1.0, np.abs(x).max())
    flat_y = np.where(drawn, np.abs(dy), 0.0).max(axis=1) <= 1e-12 * np.maximum(1.0, np.abs(y).max())
    r[(sxx <= 0) | (syy <= 0) | flat_x | flat_y] = math.nan
    return np.clip(r, -1.0, 1.0)


def _tie_classes(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The sort order of ``x``, the start of each class of equal values in it, and each step's
    class."""
    order = np.argsort(x, kind="stable")
    xs = x[order]
    starts = np.flatnonzero(np.r_[True, xs[1:] != xs[:-1]])
    cls_sorted = np.cumsum(np.r_[True, xs[1:] != xs[:-1]]) - 1
    cls = np.empty(len(x), np.int64)
    cls[order] = cls_sorted
    return order, starts, cls


def _weighted_ranks(order: np.ndarray, starts: np.ndarray, cls: np.ndarray,
                    w: np.ndarray) -> np.ndarray:
    """Each step's average rank in the sample that repeats step ``i`` ``w[b, i]`` times
    (:func:`_tie_classes` of the values): a class of equal values that holds ``W`` of the
    sample's steps after ``before`` smaller ones ranks ``before + (W + 1) / 2``."""
    per_class = np.add.reduceat(w[:, order], starts, axis=1)
    before = np.cumsum(per_class, axis=1) - per_class
    return (before + (per_class + 1.0) / 2.0)[:, cls]


def fisher_interval(r: float, n: int, se: float | None = None) -> tuple[float, float]:
    """95 % interval of a correlation through Fisher's z (standard error ``1/√(n − 3)`` unless
    given; with it, the interval ``scipy.stats.pearsonr`` gives for Pearson's r)."""
    if n <= 3 or not math.isfinite(r):
        return (math.nan, math.nan)
    from scipy.stats import norm

    r = min(max(r, -0.9999999), 0.9999999)
    z = math.atanh(r)
    se = 1.0 / math.sqrt(n - 3) if se is None else se
    q = float(norm.ppf(0.975))
    return (math.tanh(z - q * se), math.tanh(z + q * se))


def correlations(x: np.ndarray, y: np.ndarray, groups: np.ndarray | None = None,
                 n_boot: int = 1000, seed: int = 0) -> dict[str, Any]:
    """Pearson and Spearman with Fisher-z and (with ``groups``) group-bootstrap intervals: the
    95 % percentile interval (``scipy.stats.bootstrap``) of the correlations of ``n_boot``
    resamples of the groups, each resample's steps pooled. It is NaN for a single group, or when
    ``x`` or ``y`` is constant in a resample (it has no correlation)."""
    return correlation_grid({"x": x}, {"y": y}, groups, n_boot, seed)[("x", "y")]


def correlation_grid(xs: Mapping[str, np.ndarray], ys: Mapping[str, np.ndarray],
                     groups: np.ndarray | None = None, n_boot: int = 1000,
                     seed: int = 0) -> dict[tuple[str, str], dict[str, Any]]:
    """:func:`correlations` of every ``(x, y)`` pair of the named samples (all of one length,
    all finite), from one bootstrap: every pair's interval comes from the same resamples of the
    groups, and each sample is ranked once per resample."""
    cols = {k: np.asarray(v, np.float64) for k, v in {**xs, **ys}.items()}
    lengths = {len(v) for v in cols.values()}
    if len(lengths) != 1:
        raise ValueError(f"need samples of one length, got lengths {sorted(lengths)}")
    (n,) = lengths
    for k, v in cols.items():
        if not np.isfinite(v).all():
            raise ValueError(f"sample {k!r} has values that are not finite")
    pairs = [(kx, ky) for kx in xs for ky in ys]
    out: dict[tuple[str, str], dict[str, Any]] = {}
    for kx, ky in pairs:
        x, y = cols[kx], cols[ky]
        r, rho = pearson(x, y), spearman(x, y)
        out[(kx, ky)] = {
            "n": n, "pearson": r, "pearson_ci95": list(fisher_interval(r, n)),
            "spearman": rho,
            "spearman_ci95": list(fisher_interval(rho, n, math.sqrt((1 + rho * rho / 2) / (n - 3))
                                                  if n > 3 and math.isfinite(rho) else None)),
        }
    if groups is None:
        return out
    import warnings

    from scipy.stats import DegenerateDataWarning, bootstrap

    ids, group_of = np.unique(np.asarray(groups), return_inverse=True)
    if len(group_of) != n:
        raise ValueError(f"groups has {len(group_of)} entries for samples of {n}")
    g = len(ids)
    ranked = {k: _tie_classes(v) for k, v in cols.items()}

    def pooled(drawn: np.ndarray, axis: int = -1) -> np.ndarray:
        # drawn (B, G): group indices of each resample. Its steps pooled are the steps weighted
        # by how often their group was drawn; the correlations of the weighted steps are those of
        # the pooled resample (ties averaged as in the pooled ranks).
        drawn = np.atleast_2d(drawn)
        b = drawn.shape[0]
        flat = (drawn + g * np.arange(b)[:, None]).ravel()
        counts = np.bincount(flat, minlength=b * g).reshape(b, g).astype(np.float64)
        w = counts[:, group_of]
        ranks = {k: _weighted_ranks(*ranked[k], w) for k in cols}
        res = []
        for kx, ky in pairs:
            res.append(_weighted_pearson(cols[kx], cols[ky], w))
            res.append(_weighted_pearson(ranks[kx], ranks[ky], w))
        return np.stack(res)

    low = high = np.full(2 * len(pairs), math.nan)       # one group: nothing to resample
    if g > 1:
        # Resamples of the groups (with replacement, as many as there are), percentile
        # interval; a NaN interval is in the result (scipy's warning of it speaks of BCa).
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DegenerateDataWarning)
            ci = bootstrap((np.arange(g),), pooled, n_resamples=n_boot, vectorized=True,
                           batch=max(1, int(2e6 // max(n * len(cols), 1))), method="percentile",
                           rng=np.random.default_rng(seed)).confidence_interval
        low, high = np.atleast_1d(ci.low), np.atleast_1d(ci.high)
    for i, key in enumerate(pairs):
        out[key]["groups"] = g
        out[key]["pearson_bootstrap_ci95"] = [float(low[2 * i]), float(high[2 * i])]
        out[key]["spearman_bootstrap_ci95"] = [float(low[2 * i + 1]), float(high[2 * i + 1])]
    return out
