"""The regression gate's statistics on log ratios: per-cell means and intervals (paired or Welch), one-sided
p-values and bounds, Holm's step-down over a family of tests, and the empirical-Bayes moderation of the
per-cell variances over a family (Smyth 2004, limma's ``fitFDist`` / ``squeezeVar``)."""

from __future__ import annotations

import math

import numpy as np


def log_ratio_stats(a: list[float], b: list[float]) -> tuple[float, float, float]:
    """(log of the ratio of geometric means B / A, its standard error, Welch-Satterthwaite df) of the
    per-repeat values ``a`` and ``b`` (at least 2 each); df is inf when the standard error is 0."""
    la, lb = np.log(np.asarray(a, float)), np.log(np.asarray(b, float))
    d = float(lb.mean() - la.mean())
    va, vb = float(la.var(ddof=1)) / len(la), float(lb.var(ddof=1)) / len(lb)
    se = math.sqrt(va + vb)
    if se == 0.0:
        return d, 0.0, math.inf
    df = (va + vb) ** 2 / ((va**2 / (len(la) - 1) if va else 0.0) + (vb**2 / (len(lb) - 1) if vb else 0.0))
    return d, se, df


def paired_log_stats(pairs: list[tuple[float, float]]) -> tuple[float, float, float]:
    """(mean log ratio B / A over the rounds of an interleaved session, its standard error, df = n - 1)
    of (a, b) pairs measured side by side (at least 2); df is inf when the standard error is 0."""
    d = np.log([b for _, b in pairs]) - np.log([a for a, _ in pairs])
    se = float(d.std(ddof=1)) / math.sqrt(len(d))
    return float(d.mean()), se, (len(d) - 1.0 if se > 0 else math.inf)


def pooled_log_stats(a: list[float], b: list[float]) -> tuple[float, float, float, float]:
    """(log ratio of geometric means B / A, pooled variance of the log values, its df = na + nb - 2, the
    factor 1 / na + 1 / nb: se = sqrt(variance x factor)) of unpaired per-repeat values (at least 2 each)."""
    la, lb = np.log(np.asarray(a, float)), np.log(np.asarray(b, float))
    df = len(la) + len(lb) - 2.0
    s2 = (float(la.var(ddof=1)) * (len(la) - 1) + float(lb.var(ddof=1)) * (len(lb) - 1)) / df
    return float(lb.mean() - la.mean()), s2, df, 1.0 / len(la) + 1.0 / len(lb)


def trigamma_inverse(x: float) -> float:
    """The y > 0 with trigamma(y) = x (Newton's method on 1 / trigamma, as limma's ``trigammaInverse``)."""
    from scipy import special

    if x > 1e7:
        return 1.0 / math.sqrt(x)
    if x < 1e-6:
        return 1.0 / x
    y = 0.5 + 1.0 / x
    for _ in range(50):
        tri = float(special.polygamma(1, y))
        dif = tri * (1.0 - tri / x) / float(special.polygamma(2, y))
        y += dif
        if -dif / y < 1e-8:
            break
    return y


def fit_prior_variance(s2: list[float], df: list[float]) -> tuple[float, float]:
    """(prior df d0, prior variance s0^2) of per-cell variances ``s2`` with ``df`` degrees of freedom, by the
    method of moments on log s^2 (Smyth 2004, limma's ``fitFDist``): s^2 / s0^2 ~ F(df, d0). d0 = inf when
    the variances are no more spread than sampling alone explains; (0, nan) with fewer than 3 positive
    variances (nothing to pool: each cell keeps its own)."""
    from scipy import special

    ok = [(v, d) for v, d in zip(s2, df) if v > 0 and d > 0 and math.isfinite(d)]
    if len(ok) < 3:
        return 0.0, math.nan
    v = np.array([x for x, _ in ok])
    d = np.array([y for _, y in ok])
    e = np.log(v) - special.digamma(d / 2) + np.log(d / 2)
    emean = float(e.mean())
    evar = float(((e - emean) ** 2).sum() / (len(e) - 1)) - float(special.polygamma(1, d / 2).mean())
    if evar <= 0:
        return math.inf, math.exp(emean)
    d0 = 2.0 * trigamma_inverse(evar)
    return d0, math.exp(emean + float(special.digamma(d0 / 2)) - math.log(d0 / 2))


def moderated_variance(s2: float, df: float, d0: float, s02: float, df_total: float) -> tuple[float, float]:
    """(posterior variance, its df) of one cell's variance ``s2`` (``df``) shrunk to the prior (d0, s0^2):
    (d0 s0^2 + df s2) / (d0 + df) with d0 + df degrees of freedom, capped at ``df_total`` (the family's
    summed df, as limma does); the cell's own (s2, df) when d0 = 0."""
    if d0 <= 0:
        return s2, df
    if math.isinf(d0):
        return s02, df_total
    return (d0 * s02 + df * s2) / (d0 + df), min(d0 + df, df_total)


def welch_log(a: list[float], b: list[float], alpha: float) -> tuple[float, float, float, float]:
    """(ratio of geometric means B / A, two-sided 1 - alpha interval low, high, two-sided p of ratio = 1)
    of Welch's t-test on logs."""
    from scipy import stats

    d, se, df = log_ratio_stats(a, b)
    if se == 0.0:  # identical repeats on both sides: the difference is exact
        return math.exp(d), math.exp(d), math.exp(d), (1.0 if d == 0.0 else 0.0)
    p = float(2 * stats.t.sf(abs(d / se), df))
    q = float(stats.t.ppf(1 - alpha / 2, df))
    return math.exp(d), math.exp(d - q * se), math.exp(d + q * se), p


def one_sided_p(d: float, se: float, df: float, log_bound: float, direction: str) -> float:
    """One-sided p of H0 "log ratio <= log_bound" (direction "slower") or ">= log_bound" ("faster")."""
    from scipy import special  # stdtr: Student's t CDF (scipy.stats.t.sf's value, without its overhead)

    z = d - log_bound if direction == "slower" else log_bound - d
    if se == 0.0:
        return 0.0 if z > 0 else 1.0
    return float(special.stdtr(df, -z / se))


def one_sided_bound(d: float, se: float, df: float, level: float, side: str) -> float:
    """One-sided confidence bound of the ratio at level 1 - ``level``: "lower" or "upper"."""
    from scipy import special  # stdtrit: Student's t quantile (scipy.stats.t.ppf's value)

    if se == 0.0:
        return math.exp(d)
    q = float(special.stdtrit(df, 1 - level))
    return math.exp(d - q * se if side == "lower" else d + q * se)


def holm(p: list[float]) -> tuple[list[float], list[int]]:
    """Holm's step-down adjusted p-values of ``p`` (reject H_i at level alpha iff adjusted p_i < alpha),
    and each hypothesis' divisor m - rank + 1 (its Holm level is alpha / divisor)."""
    m = len(p)
    order = sorted(range(m), key=lambda i: p[i])
    adj, div = [0.0] * m, [0] * m
    running = 0.0
    for rank, i in enumerate(order):
        div[i] = m - rank
        running = max(running, min(1.0, div[i] * p[i]))
        adj[i] = running
    return adj, div


def _gmean(v: list[float]) -> float | None:
    return float(np.exp(np.mean(np.log(v)))) if v else None
