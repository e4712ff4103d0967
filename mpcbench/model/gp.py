"""Multi-output Gaussian-process residual model (spec section 5).

One independent zero-mean GP per output dimension, each with a squared-exponential
ARD kernel

    k(a, b) = sf2 * exp(-0.5 * sum_i (a_i - b_i)^2 / l_i^2)

and noise variance ``sn2`` on the training diagonal.  Everything is in the physical
units of the data (no hidden normalisation), and nothing is tied to a particular
input/output dimension.

Contents
--------
* kernel, jittered Cholesky, log marginal likelihood with analytic gradient;
* hyperparameter fitting by L-BFGS-B in log space with explicit bounds and restarts;
* posterior weights ``alpha``, mean and latent variance;
* a CasADi symbolic posterior mean whose data all enter as Function inputs.

Where the support set comes from (Latin-hypercube sampling, support-set selection, the
online window) is `mpcbench.model.gp_support`.

Default hyperparameter bounds (log space, per output j, per input i), used by
:func:`fit_hyperparameters` when ``bounds`` does not override them::

    log l_i  in [log(1e-2 * range_i), log(1e3 * range_i)]
    log sf2  in [log(1e-6 * var_j),   log(1e3 * var_j)]
    log sn2  in [log(1e-10 * var_j + 1e-12), log(var_j + 1e-12)]

``range_i`` is max - min of input column i (replaced by 1.0 when it is 0), ``var_j``
the population variance of output column j (replaced by 1.0 when it is 0).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import cho_solve, solve_triangular
from scipy.optimize import minimize
from scipy.spatial.distance import cdist

__all__ = [
    "GpHyper",
    "FitReport",
    "se_ard_kernel",
    "cholesky_jitter",
    "kernel_cholesky",
    "log_marginal_likelihood",
    "fit_hyperparameters",
    "fit_alpha",
    "predict_mean",
    "predict_var",
    "casadi_mean",
    "casadi_params",
]

_LOG2PI = np.log(2.0 * np.pi)
_BOUND_TOL = 1e-3  # log-space distance below which a parameter is reported at a bound


# --------------------------------------------------------------------------- types
@dataclass(frozen=True)
class GpHyper:
    """Hyperparameters of ``n_out`` independent SE-ARD GPs on ``n_in`` inputs."""

    lengthscales: np.ndarray  # (n_out, n_in), in the units of each input
    sf2: np.ndarray  # (n_out,) signal variance, in output units^2
    sn2: np.ndarray  # (n_out,) noise variance, in output units^2

    @property
    def n_out(self) -> int:
        return int(np.shape(self.lengthscales)[0])

    @property
    def n_in(self) -> int:
        return int(np.shape(self.lengthscales)[1])


@dataclass(frozen=True)
class FitReport:
    """Diagnostics of :func:`fit_hyperparameters`."""

    lml: np.ndarray  # (n_out,) final log marginal likelihood per output
    at_bound: list = field(default_factory=list)  # per output: ["l[3]=upper", "sn2=lower", ...]
    restarts: int = 0  # number of random starts in addition to the default start
    bounds: dict = field(default_factory=dict)  # log-space bounds used


def _hyper_arrays(hyper: GpHyper):
    ls = np.atleast_2d(np.asarray(hyper.lengthscales, dtype=float))
    sf2 = np.atleast_1d(np.asarray(hyper.sf2, dtype=float))
    sn2 = np.atleast_1d(np.asarray(hyper.sn2, dtype=float))
    n_out = ls.shape[0]
    if sf2.shape != (n_out,) or sn2.shape != (n_out,):
        raise ValueError(
            f"hyper shapes inconsistent: lengthscales {ls.shape}, sf2 {sf2.shape}, sn2 {sn2.shape}"
        )
    return ls, sf2, sn2


def as_2d(X, name="X") -> np.ndarray:
    """X as a float (n, d) array (a 1-D X is one row); ValueError naming `name` otherwise."""
    X = np.asarray(X, dtype=float)
    if X.ndim == 1:
        X = X[None, :]
    if X.ndim != 2:
        raise ValueError(f"{name} must be 2-D, got shape {X.shape}")
    return X


# --------------------------------------------------------------------- linear algebra
def se_ard_kernel(A, B, lengthscales, sf2) -> np.ndarray:
    """SE-ARD kernel matrix for one output: A (n, d), B (m, d), lengthscales (d,) -> (n, m)."""
    A = as_2d(A, "A")
    B = as_2d(B, "B")
    ls = np.asarray(lengthscales, dtype=float).reshape(-1)
    if A.shape[1] != ls.size or B.shape[1] != ls.size:
        raise ValueError(f"dimension mismatch: A {A.shape}, B {B.shape}, lengthscales {ls.shape}")
    d2 = cdist(A / ls, B / ls, "sqeuclidean")
    return float(sf2) * np.exp(-0.5 * d2)


def cholesky_jitter(K, jitter0=1e-10, max_tries=10) -> tuple[np.ndarray, float]:
    """Lower Cholesky factor of K, adding diagonal jitter if needed.

    First tries K as is (jitter 0).  On failure adds ``jitter0 * mean(diag K) * 10**i``
    for i = 0 .. max_tries-1.  Returns ``(L, jitter_used)``; raises
    ``np.linalg.LinAlgError`` if every attempt fails.
    """
    K = np.asarray(K, dtype=float)
    try:
        return np.linalg.cholesky(K), 0.0
    except np.linalg.LinAlgError:
        pass
    scale = float(np.mean(np.diag(K)))
    if not np.isfinite(scale) or scale <= 0.0:
        scale = 1.0
    eye = np.eye(K.shape[0])
    for i in range(max_tries):
        jit = jitter0 * scale * 10.0**i
        try:
            return np.linalg.cholesky(K + jit * eye), jit
        except np.linalg.LinAlgError:
            continue
    raise np.linalg.LinAlgError(
        f"cholesky_jitter: matrix not positive definite after {max_tries} jitter attempts "
        f"(last jitter {jitter0 * scale * 10.0 ** (max_tries - 1):.3g})"
    )


# ------------------------------------------------------------------------------- LML
def _lml_core(Xc, y, ls, sf2, sn2, grad):
    """LML (and gradient w.r.t. [log l, log sf2, log sn2]) for one output.

    ``Xc`` should be column-centred (the kernel is translation invariant; centring
    keeps the gradient identity below free of cancellation)."""
    n = Xc.shape[0]
    Kse = se_ard_kernel(Xc, Xc, ls, sf2)
    K = Kse + sn2 * np.eye(n)
    L, _ = cholesky_jitter(K)
    a = cho_solve((L, True), y)
    lml = -0.5 * float(y @ a) - float(np.sum(np.log(np.diag(L)))) - 0.5 * n * _LOG2PI
    if not grad:
        return lml
    Kinv = cho_solve((L, True), np.eye(n))
    W = np.outer(a, a) - Kinv
    WK = W * Kse
    # dK/dlog l_i = Kse * (x_ai - x_bi)^2 / l_i^2, and for symmetric WK
    # sum_ab WK_ab (x_a - x_b)^2 = 2 s.x^2 - 2 x^T WK x   (s = row sums of WK)
    s = WK.sum(axis=1)
    quad = np.sum(Xc * (WK @ Xc), axis=0)
    g_l = (s @ (Xc**2) - quad) / ls**2
    g_sf2 = 0.5 * float(np.sum(WK))
    g_sn2 = 0.5 * sn2 * float(np.trace(W))
    return lml, np.concatenate([g_l, [g_sf2, g_sn2]])


def log_marginal_likelihood(X, y, lengthscales, sf2, sn2, grad=False):
    """Log marginal likelihood of one zero-mean SE-ARD GP.

    ``lml = -0.5 y^T a - sum(log diag L) - n/2 log(2 pi)``, ``a = (K + sn2 I)^-1 y``.
    With ``grad=True`` returns ``(lml, g)`` where g is the analytic gradient w.r.t.
    ``theta = [log l (d), log sf2, log sn2]``.
    """
    X = as_2d(X)
    y = np.asarray(y, dtype=float).reshape(-1)
    if y.size != X.shape[0]:
        raise ValueError(f"y has {y.size} entries, X has {X.shape[0]} rows")
    ls = np.asarray(lengthscales, dtype=float).reshape(-1)
    Xc = X - X.mean(axis=0)
    return _lml_core(Xc, y, ls, float(sf2), float(sn2), grad)


# ------------------------------------------------------------------------------- fit
def _default_bounds(X, Y):
    n_in = X.shape[1]
    n_out = Y.shape[1]
    rng_i = X.max(axis=0) - X.min(axis=0)
    rng_i = np.where(rng_i > 0, rng_i, 1.0)
    var_y = Y.var(axis=0)
    var_y = np.where(var_y > 0, var_y, 1.0)
    log_l = np.empty((n_out, n_in, 2))
    log_l[:, :, 0] = np.log(1e-2 * rng_i)
    log_l[:, :, 1] = np.log(1e3 * rng_i)
    log_sf2 = np.stack([np.log(1e-6 * var_y), np.log(1e3 * var_y)], axis=1)
    log_sn2 = np.stack([np.log(1e-10 * var_y + 1e-12), np.log(var_y + 1e-12)], axis=1)
    return {"log_l": log_l, "log_sf2": log_sf2, "log_sn2": log_sn2}, rng_i, var_y


def fit_hyperparameters(X, Y, *, bounds=None, restarts=3, seed=0) -> tuple[GpHyper, FitReport]:
    """Maximise the LML of each output's GP (L-BFGS-B on log-parameters, analytic gradient).

    Parameters
    ----------
    X : (n, n_in) inputs;  Y : (n, n_out) outputs (a 1-D Y is treated as one output).
    bounds : optional dict overriding the log-space box, keys (all optional)
        ``"log_l"`` broadcastable to (n_out, n_in, 2), ``"log_sf2"`` and ``"log_sn2"``
        broadcastable to (n_out, 2); last axis = (lower, upper).  Defaults: see the
        module docstring.
    restarts : number of random starts *in addition to* the default start
        (l = range_i, sf2 = var_y, sn2 = 1e-2 var_y, clipped into the box).  Random
        starts are uniform in the log box, drawn from ``np.random.default_rng(seed)``
        (outputs in order, so the result is deterministic under ``seed``).

    Returns ``(GpHyper, FitReport)``; the report lists parameters that ended within
    1e-3 (log space) of a bound.
    """
    X = as_2d(X)
    Y = np.asarray(Y, dtype=float)
    if Y.ndim == 1:
        Y = Y[:, None]
    n, n_in = X.shape
    if Y.shape[0] != n:
        raise ValueError(f"X has {n} rows, Y has {Y.shape[0]}")
    if restarts < 0:
        raise ValueError("restarts must be >= 0")
    n_out = Y.shape[1]
    bd, rng_i, var_y = _default_bounds(X, Y)
    if bounds:
        shapes = {"log_l": (n_out, n_in, 2), "log_sf2": (n_out, 2), "log_sn2": (n_out, 2)}
        for key, val in bounds.items():
            if key not in shapes:
                raise ValueError(f"unknown bounds key {key!r}; use {sorted(shapes)}")
            bd[key] = np.broadcast_to(np.asarray(val, dtype=float), shapes[key]).copy()
    for key in bd:
        if np.any(bd[key][..., 0] > bd[key][..., 1]):
            raise ValueError(f"bounds {key}: lower > upper")

    Xc = X - X.mean(axis=0)
    rng = np.random.default_rng(seed)
    ls_out = np.empty((n_out, n_in))
    sf2_out = np.empty(n_out)
    sn2_out = np.empty(n_out)
    lml_out = np.empty(n_out)
    at_bound: list[list[str]] = []

    for j in range(n_out):
        y = Y[:, j]
        lo = np.concatenate([bd["log_l"][j, :, 0], [bd["log_sf2"][j, 0], bd["log_sn2"][j, 0]]])
        hi = np.concatenate([bd["log_l"][j, :, 1], [bd["log_sf2"][j, 1], bd["log_sn2"][j, 1]]])

        def obj(theta, y=y):
            th = np.clip(theta, lo, hi)
            try:
                lml, g = _lml_core(
                    Xc, y, np.exp(th[:n_in]), np.exp(th[n_in]), np.exp(th[n_in + 1]), True
                )
            except np.linalg.LinAlgError:
                return 1e25, np.zeros_like(theta)
            if not np.isfinite(lml):
                return 1e25, np.zeros_like(theta)
            return -lml, -g

        theta0 = np.concatenate([np.log(rng_i), [np.log(var_y[j]), np.log(1e-2 * var_y[j])]])
        starts = [np.clip(theta0, lo, hi)]
        for _ in range(restarts):
            starts.append(rng.uniform(lo, hi))

        best_f, best_th = np.inf, starts[0]
        for th0 in starts:
            res = minimize(
                obj, th0, jac=True, method="L-BFGS-B", bounds=list(zip(lo, hi)),
                options={"maxiter": 1000},
            )
            if res.fun < best_f:
                best_f, best_th = float(res.fun), np.clip(res.x, lo, hi)
        ls_out[j] = np.exp(best_th[:n_in])
        sf2_out[j] = np.exp(best_th[n_in])
        sn2_out[j] = np.exp(best_th[n_in + 1])
        lml_out[j] = -best_f
        names = [f"l[{i}]" for i in range(n_in)] + ["sf2", "sn2"]
        flags = []
        for k, name in enumerate(names):
            if best_th[k] - lo[k] <= _BOUND_TOL:
                flags.append(f"{name}=lower")
            elif hi[k] - best_th[k] <= _BOUND_TOL:
                flags.append(f"{name}=upper")
        at_bound.append(flags)

    hyper = GpHyper(lengthscales=ls_out, sf2=sf2_out, sn2=sn2_out)
    report = FitReport(lml=lml_out, at_bound=at_bound, restarts=int(restarts), bounds=bd)
    return hyper, report


# ------------------------------------------------------------------------ prediction
def kernel_cholesky(Xs, ls_j, sf2_j, sn2_j) -> tuple[np.ndarray, float]:
    """Lower Cholesky factor of one output's ``K = k(Xs, Xs) + sn2 I`` and the jitter it needed
    (`cholesky_jitter`): the factorisation `fit_alpha` and `predict_var` use."""
    K = se_ard_kernel(Xs, Xs, ls_j, sf2_j) + sn2_j * np.eye(Xs.shape[0])
    return cholesky_jitter(K)


def _chol_output(Xs, ls_j, sf2_j, sn2_j):
    return kernel_cholesky(Xs, ls_j, sf2_j, sn2_j)[0]


def fit_alpha(Xs, Ys, hyper: GpHyper) -> np.ndarray:
    """Posterior weights: column j = (K_j(Xs, Xs) + sn2_j I)^-1 Ys[:, j]; returns (M, n_out)."""
    Xs = as_2d(Xs, "Xs")
    Ys = np.asarray(Ys, dtype=float)
    if Ys.ndim == 1:
        Ys = Ys[:, None]
    ls, sf2, sn2 = _hyper_arrays(hyper)
    if Ys.shape != (Xs.shape[0], ls.shape[0]):
        raise ValueError(f"Ys shape {Ys.shape}, expected {(Xs.shape[0], ls.shape[0])}")
    alpha = np.empty_like(Ys)
    for j in range(ls.shape[0]):
        L = _chol_output(Xs, ls[j], sf2[j], sn2[j])
        alpha[:, j] = cho_solve((L, True), Ys[:, j])
    return alpha


def predict_mean(Xq, Xs, alpha, hyper) -> np.ndarray:
    """Posterior mean at Xq (q, n_in): mu_j = k_j(Xq, Xs) alpha[:, j]; returns (q, n_out)."""
    Xq = as_2d(Xq, "Xq")
    Xs = as_2d(Xs, "Xs")
    alpha = np.asarray(alpha, dtype=float).reshape(Xs.shape[0], -1)
    ls, sf2, _ = _hyper_arrays(hyper)
    mu = np.empty((Xq.shape[0], ls.shape[0]))
    for j in range(ls.shape[0]):
        mu[:, j] = se_ard_kernel(Xq, Xs, ls[j], sf2[j]) @ alpha[:, j]
    return mu


def predict_var(Xq, Xs, hyper) -> np.ndarray:
    """Latent posterior variance (noise excluded) at Xq; returns (q, n_out), clipped at 0."""
    Xq = as_2d(Xq, "Xq")
    Xs = as_2d(Xs, "Xs")
    ls, sf2, sn2 = _hyper_arrays(hyper)
    var = np.empty((Xq.shape[0], ls.shape[0]))
    for j in range(ls.shape[0]):
        L = _chol_output(Xs, ls[j], sf2[j], sn2[j])
        V = solve_triangular(L, se_ard_kernel(Xs, Xq, ls[j], sf2[j]), lower=True)
        var[:, j] = np.maximum(sf2[j] - np.sum(V**2, axis=0), 0.0)
    return var


# -------------------------------------------------------------------------- CasADi
def casadi_mean(n_in: int, n_out: int, M: int):
    """SX Function ``gp_mean(z, Xs, alpha, inv_l2, sf2) -> mu``.

    Inputs: z (n_in), Xs (M*n_in, row-major ``Xs.reshape(-1)``), alpha (M*n_out,
    row-major), inv_l2 (n_out*n_in, row-major ``(1/lengthscales**2).reshape(-1)``),
    sf2 (n_out).  Output mu (n_out).  All data are Function inputs, so an OCP built
    with it need not be rebuilt when the support set changes.
    """
    import casadi as ca

    n_in, n_out, M = int(n_in), int(n_out), int(M)
    z = ca.SX.sym("z", n_in)
    xs = ca.SX.sym("Xs", M * n_in)
    al = ca.SX.sym("alpha", M * n_out)
    il2 = ca.SX.sym("inv_l2", n_out * n_in)
    sf2 = ca.SX.sym("sf2", n_out)
    # casadi reshape is column-major: column m of Xmat is support row m
    Xmat = ca.reshape(xs, n_in, M)
    Amat = ca.reshape(al, n_out, M)
    Lmat = ca.reshape(il2, n_in, n_out)
    sq = (Xmat - ca.repmat(z, 1, M)) ** 2  # (n_in, M)
    mus = []
    for j in range(n_out):
        r2 = ca.mtimes(Lmat[:, j].T, sq)  # (1, M)
        k = sf2[j] * ca.exp(-0.5 * r2)
        mus.append(ca.mtimes(k, Amat[j, :].T))
    mu = ca.vertcat(*mus)
    return ca.Function(
        "gp_mean", [z, xs, al, il2, sf2], [mu],
        ["z", "Xs", "alpha", "inv_l2", "sf2"], ["mu"],
    )


def casadi_params(Xs, alpha, hyper) -> list[np.ndarray]:
    """Numeric [Xs, alpha, inv_l2, sf2] flattened (row-major) as :func:`casadi_mean` expects."""
    Xs = as_2d(Xs, "Xs")
    ls, sf2, _ = _hyper_arrays(hyper)
    alpha = np.asarray(alpha, dtype=float).reshape(Xs.shape[0], ls.shape[0])
    return [
        np.ascontiguousarray(Xs).reshape(-1).copy(),
        np.ascontiguousarray(alpha).reshape(-1).copy(),
        (1.0 / ls**2).reshape(-1),
        sf2.copy(),
    ]
