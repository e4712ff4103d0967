"""Tests for mpcbench.model.gp against independent references (scikit-learn, finite
differences, brute-force re-implementations)."""

import warnings

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

from mpcbench.model.gp import (
    FitReport,
    GpHyper,
    casadi_mean,
    casadi_params,
    cholesky_jitter,
    fit_alpha,
    fit_hyperparameters,
    log_marginal_likelihood,
    predict_mean,
    predict_var,
    se_ard_kernel,
)
from mpcbench.model.gp_support import OnlineWindow, lhs_box, online_support, select_greedy_dmin, select_support


def smooth_target(X):
    return np.sin(X[:, 0]) + 0.5 * X[:, 1] ** 2 + 0.3 * X[:, 2] * X[:, 3] + 0.2 * np.cos(X[:, -1])


@pytest.fixture(scope="module")
def data10():
    rng = np.random.default_rng(42)
    X = rng.uniform(-2.0, 2.0, size=(40, 10))
    y = smooth_target(X) + 0.01 * rng.standard_normal(40)
    ls = rng.uniform(0.8, 3.0, size=10)
    return X, y, ls, 1.3, 0.02


def sk_fixed(ls, sf2, sn2):
    kern = ConstantKernel(sf2, constant_value_bounds="fixed") * RBF(ls, length_scale_bounds="fixed") + WhiteKernel(
        sn2, noise_level_bounds="fixed"
    )
    return GaussianProcessRegressor(kernel=kern, optimizer=None, alpha=0.0)


def rel_err(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300)


# ------------------------------------------------------------------ vs scikit-learn
def test_kernel_matches_sklearn(data10):
    X, _, ls, sf2, _ = data10
    ref = (ConstantKernel(sf2) * RBF(ls))(X[:7], X[5:])
    np.testing.assert_allclose(se_ard_kernel(X[:7], X[5:], ls, sf2), ref, rtol=1e-12)


def test_lml_mean_var_match_sklearn(data10):
    X, y, ls, sf2, sn2 = data10
    gpr = sk_fixed(ls, sf2, sn2).fit(X, y)
    lml = log_marginal_likelihood(X, y, ls, sf2, sn2)
    assert lml == pytest.approx(gpr.log_marginal_likelihood_value_, rel=1e-6)

    hyper = GpHyper(ls[None, :], np.array([sf2]), np.array([sn2]))
    alpha = fit_alpha(X, y[:, None], hyper)
    Xq = np.random.default_rng(1).uniform(-2.0, 2.0, size=(15, 10))
    mu_sk, std_sk = gpr.predict(Xq, return_std=True)
    mu = predict_mean(Xq, X, alpha, hyper)
    assert mu.shape == (15, 1)
    np.testing.assert_allclose(mu[:, 0], mu_sk, rtol=1e-6, atol=1e-12)
    var = predict_var(Xq, X, hyper)
    np.testing.assert_allclose(var[:, 0], std_sk**2 - sn2, rtol=1e-5)


def test_lml_gradient_matches_finite_difference(data10):
    X, y, _, _, _ = data10
    rng = np.random.default_rng(7)
    theta = np.concatenate([np.log(rng.uniform(0.5, 3.0, 10)), [np.log(0.8), np.log(0.05)]])

    def f(th):
        return log_marginal_likelihood(X, y, np.exp(th[:10]), np.exp(th[10]), np.exp(th[11]))

    lml, g = log_marginal_likelihood(X, y, np.exp(theta[:10]), np.exp(theta[10]), np.exp(theta[11]), grad=True)
    assert lml == pytest.approx(f(theta), rel=1e-14)
    h = 1e-5
    g_fd = np.array([(f(theta + h * e) - f(theta - h * e)) / (2 * h) for e in np.eye(12)])
    assert g.shape == (12,)
    assert rel_err(g, g_fd) < 1e-5
    # element-wise as well, relative to the gradient's scale
    np.testing.assert_allclose(g, g_fd, rtol=1e-5, atol=1e-5 * np.abs(g_fd).max())


def test_optimiser_not_worse_than_sklearn():
    """scikit-learn's own fit (its L-BFGS-B, its random restarts) on the same data and the same box is
    the independent reference: our fit's LML is at least as good. Where they differ is printed
    (pytest -s): sklearn has no noise floor of its own here (the same box is given), so the two differ
    only where the likelihood is flat."""
    rng = np.random.default_rng(3)
    X = rng.uniform(-1.0, 1.0, size=(30, 3))
    y = np.sin(2.0 * X[:, 0]) + 0.5 * X[:, 1] + 0.05 * rng.standard_normal(30)
    hyper, rep = fit_hyperparameters(X, y[:, None], restarts=3)
    assert isinstance(rep, FitReport) and rep.restarts == 3
    assert rep.restart_lml.shape == (1, 4) and rep.lml[0] == pytest.approx(np.max(rep.restart_lml[0]), abs=1e-3)
    # the reported LML is the LML at the returned hyperparameters
    assert rep.lml[0] == pytest.approx(
        log_marginal_likelihood(X, y, hyper.lengthscales[0], hyper.sf2[0], hyper.sn2[0]),
        rel=1e-10,
    )
    b = {k: np.exp(v[0]) for k, v in rep.bounds.items()}  # same box, linear space
    rng_i = X.max(0) - X.min(0)
    kern = ConstantKernel(y.var(), constant_value_bounds=tuple(b["log_sf2"])) * RBF(
        rng_i, length_scale_bounds=b["log_l"]
    ) + WhiteKernel(1e-2 * y.var(), noise_level_bounds=tuple(b["log_sn2"]))
    gpr = GaussianProcessRegressor(kernel=kern, alpha=0.0, n_restarts_optimizer=3, random_state=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        gpr.fit(X, y)
    assert rep.lml[0] >= gpr.log_marginal_likelihood_value_ - 1e-3
    k = gpr.kernel_
    sk = np.concatenate([k.k1.k2.length_scale, [k.k1.k1.constant_value, k.k2.noise_level]])
    ours = np.concatenate([hyper.lengthscales[0], [hyper.sf2[0], hyper.sn2[0]]])
    print(
        f"LML ours {rep.lml[0]:.6f} sklearn {gpr.log_marginal_likelihood_value_:.6f}; "
        f"relative difference of [l, sf2, sn2]: {np.abs(ours - sk) / np.abs(sk)}"
    )


def test_fit_reports_bounds_and_irrelevant_inputs():
    rng = np.random.default_rng(11)
    X = rng.uniform(0.0, 10.0, size=(40, 4))
    X[:, 3] *= 100.0  # different units
    Y = np.stack([np.sin(X[:, 0] / 3.0), np.cos(X[:, 1] / 2.0) * 5.0], axis=1)  # inputs 2,3 irrelevant
    hyper, rep = fit_hyperparameters(X, Y, restarts=1)
    assert hyper.lengthscales.shape == (2, 4) and hyper.sf2.shape == (2,) and hyper.sn2.shape == (2,)
    assert rep.lml.shape == (2,) and len(rep.at_bound) == 2
    assert rep.bounds["log_l"].shape == (2, 4, 2)
    # the box is relative to the data: length-scales in units of each input's standard deviation,
    # sf2 and sn2 in units of each target's mean square (the sn2 floor is 1e-6 of it)
    np.testing.assert_allclose(rep.bounds["log_l"][0, :, 1], np.log(100.0 * X.std(0)))
    np.testing.assert_allclose(rep.bounds["log_l"][1, :, 0], np.log(0.1 * X.std(0)))
    np.testing.assert_allclose(rep.bounds["log_sn2"][1, 0], np.log(1e-6 * np.mean(Y[:, 1] ** 2)))
    np.testing.assert_allclose(rep.bounds["log_sf2"][0], np.log(np.array([1e-3, 1e2]) * np.mean(Y[:, 0] ** 2)))
    for j in range(2):
        lo, hi = rep.bounds["log_l"][j, :, 0], rep.bounds["log_l"][j, :, 1]
        th = np.log(hyper.lengthscales[j])
        assert np.all(th >= lo - 1e-9) and np.all(th <= hi + 1e-9)
        for i in range(4):
            assert (f"l[{i}]=upper" in rep.at_bound[j]) == (hi[i] - th[i] <= 1e-3 + 1e-9)
            assert (f"l[{i}]=lower" in rep.at_bound[j]) == (th[i] - lo[i] <= 1e-3 + 1e-9)
        for name, val in [("sf2", hyper.sf2[j]), ("sn2", hyper.sn2[j])]:
            blo, bhi = rep.bounds["log_" + name][j]
            assert (f"{name}=lower" in rep.at_bound[j]) == (np.log(val) - blo <= 1e-3 + 1e-9)
            assert (f"{name}=upper" in rep.at_bound[j]) == (bhi - np.log(val) <= 1e-3 + 1e-9)
    # noise-free smooth data: the noise variance runs to its floor, and the fit says so
    assert "sn2=lower" in rep.at_bound[0]
    assert "output 0: sn2 at its lower bound" in rep.warnings
    # an irrelevant input's length-scale runs to the upper bound: flagged, not a warning
    assert "l[3]=upper" in rep.at_bound[0]
    assert not any("l[3]" in w for w in rep.warnings)
    # custom bounds (physical units) are honoured
    hyper2, rep2 = fit_hyperparameters(X, Y, bounds={"log_sn2": [np.log(0.1), np.log(0.2)]}, restarts=0)
    assert np.all(hyper2.sn2 >= 0.1 * (1 - 1e-9)) and np.all(hyper2.sn2 <= 0.2 * (1 + 1e-9))
    np.testing.assert_allclose(rep2.bounds["log_sn2"], np.log([[0.1, 0.2]] * 2))


def test_restarts_escape_poor_default_start():
    # high-frequency target: the default start (l = data range) ends in a poor optimum
    rng = np.random.default_rng(0)
    X = rng.uniform(0.0, 1.0, size=(60, 2))
    y = np.sin(30.0 * X[:, 0]) + 0.01 * rng.standard_normal(60)
    _, r0 = fit_hyperparameters(X, y, restarts=0)
    h3, r3 = fit_hyperparameters(X, y, restarts=8)
    assert r3.lml[0] > r0.lml[0] + 1.0
    assert h3.lengthscales[0, 0] < h3.lengthscales[0, 1]  # x0 is the relevant input


def test_fit_deterministic_and_order_free():
    """No random numbers: the same data give the same fit bit for bit, in any row order."""
    rng = np.random.default_rng(5)
    X = rng.uniform(-1.0, 1.0, size=(25, 3))
    Y = np.stack([np.sin(3 * X[:, 0]), X[:, 1] * X[:, 2]], axis=1)
    h1, r1 = fit_hyperparameters(X, Y, restarts=4)
    perm = rng.permutation(25)
    h2, r2 = fit_hyperparameters(X[perm], Y[perm], restarts=4)
    assert np.array_equal(h1.lengthscales, h2.lengthscales)
    assert np.array_equal(h1.sf2, h2.sf2) and np.array_equal(h1.sn2, h2.sn2)
    assert np.array_equal(r1.lml, r2.lml) and np.array_equal(r1.restart_lml, r2.restart_lml)


# ------------------------------------------------------------------------- jitter
def test_cholesky_jitter_duplicate_rows():
    rng = np.random.default_rng(0)
    base = rng.uniform(-1.0, 1.0, size=(10, 3))
    X = np.vstack([base, base, base])  # exact duplicates
    K = se_ard_kernel(X, X, np.full(3, 5.0), 1.0)  # sn2 = 0: singular
    with pytest.raises(np.linalg.LinAlgError):
        np.linalg.cholesky(K)
    L, jit = cholesky_jitter(K)
    assert jit > 0.0
    np.testing.assert_allclose(L @ L.T, K + jit * np.eye(len(K)), atol=1e-10)
    assert np.allclose(L, np.tril(L))
    # well-conditioned matrix: no jitter
    L0, jit0 = cholesky_jitter(K + 0.1 * np.eye(len(K)))
    assert jit0 == 0.0
    # hopeless matrix raises
    with pytest.raises(np.linalg.LinAlgError):
        cholesky_jitter(-np.eye(3), max_tries=3)
    # fit_alpha with sn2 = 0 on duplicates does not crash
    hyper = GpHyper(np.full((1, 3), 5.0), np.array([1.0]), np.array([0.0]))
    alpha = fit_alpha(X, np.sin(X[:, :1]), hyper)
    assert np.all(np.isfinite(alpha))


# ------------------------------------------------------------------------- casadi
@pytest.fixture(scope="module")
def support():
    rng = np.random.default_rng(21)
    n_in, n_out, M = 10, 4, 20
    Xs = rng.uniform(-1.0, 1.0, size=(M, n_in)) * np.arange(1, n_in + 1)
    Ys = rng.standard_normal((M, n_out))
    hyper = GpHyper(
        rng.uniform(0.5, 3.0, size=(n_out, n_in)) * np.arange(1, n_in + 1),
        rng.uniform(0.5, 2.0, n_out),
        rng.uniform(1e-3, 1e-2, n_out),
    )
    return Xs, Ys, hyper, fit_alpha(Xs, Ys, hyper)


def test_casadi_mean_value_and_jacobian(support):
    Xs, _, hyper, alpha = support
    M, n_in = Xs.shape
    n_out = alpha.shape[1]
    f = casadi_mean(n_in, n_out, M)
    assert f.name() == "gp_mean" and f.n_in() == 5 and f.n_out() == 1
    assert f.is_a("SXFunction")
    p = casadi_params(Xs, alpha, hyper)
    assert [a.size for a in p] == [M * n_in, M * n_out, n_out * n_in, n_out]
    rng = np.random.default_rng(2)
    Zq = Xs[rng.integers(0, M, 6)] + 0.3 * rng.standard_normal((6, n_in))
    mu_ref = predict_mean(Zq, Xs, alpha, hyper)
    for z, m in zip(Zq, mu_ref):
        val = np.asarray(f(z, *p)).reshape(-1)
        np.testing.assert_allclose(val, m, rtol=1e-10, atol=1e-10)

    zs = ca.SX.sym("z", n_in)
    J = ca.Function("J", [zs], [ca.jacobian(f(zs, *p), zs)])
    h = 1e-6
    for z in Zq[:3]:
        Jc = np.asarray(J(z))
        Jfd = np.column_stack(
            [
                (predict_mean(z + h * e, Xs, alpha, hyper)[0] - predict_mean(z - h * e, Xs, alpha, hyper)[0]) / (2 * h)
                for e in np.eye(n_in)
            ]
        )
        assert Jc.shape == (n_out, n_in)
        assert rel_err(Jc, Jfd) < 1e-5


def test_casadi_parameters_change_without_rebuild(support):
    Xs, Ys, hyper, alpha = support
    f = casadi_mean(Xs.shape[1], alpha.shape[1], Xs.shape[0])
    z = Xs[0] + 0.1
    v1 = np.asarray(f(z, *casadi_params(Xs, alpha, hyper))).ravel()
    Xs2 = Xs[::-1].copy()
    alpha2 = fit_alpha(Xs2, 2.0 * Ys[::-1], hyper)
    v2 = np.asarray(f(z, *casadi_params(Xs2, alpha2, hyper))).ravel()
    np.testing.assert_allclose(v2, 2.0 * v1, rtol=1e-9)


# ------------------------------------------------------------------- LHS & support
def test_lhs_box_strata():
    lower, upper = np.array([-2.0, 0.0, 5.0, -1e3]), np.array([3.0, 1.0, 100.0, 1e3])
    S = lhs_box(lower, upper, 100, seed=4)
    assert S.shape == (100, 4)
    assert np.all(S >= lower) and np.all(S <= upper)
    strata = np.floor((S - lower) / (upper - lower) * 100).astype(int)
    for c in range(4):
        assert np.array_equal(np.sort(strata[:, c]), np.arange(100))
    assert np.array_equal(S, lhs_box(lower, upper, 100, seed=4))
    assert not np.array_equal(S, lhs_box(lower, upper, 100, seed=5))


def greedy_reference(X, d_min):
    Z = np.asarray(X, float)
    lo, hi = Z.min(0), Z.max(0)
    span = np.where(hi > lo, hi - lo, 1.0)
    Z = (Z - lo) / span
    kept = []
    for i in range(len(Z)):
        if all(np.sqrt(np.sum((Z[i] - Z[k]) ** 2)) > d_min for k in kept):
            kept.append(i)
    return kept


def test_select_greedy_dmin_matches_reference():
    X = lhs_box(np.zeros(4), np.array([1.0, 10.0, 100.0, 5.0]), 60, seed=8)
    for d in [-1.0, 0.0, 0.1, 0.3, 0.5, 0.8, 2.5]:
        assert list(select_greedy_dmin(X, d)) == greedy_reference(X, d)
    # strict ">" : a duplicate (distance 0) is rejected at d_min = 0, a point at exactly
    # d_min is rejected too
    Xd = np.array([[0.0, 0.0], [1.0, 1.0], [0.0, 0.0], [0.5, 0.0], [1.0, 0.0]])
    assert list(select_greedy_dmin(Xd, 0.0)) == greedy_reference(Xd, 0.0) == [0, 1, 3, 4]
    assert list(select_greedy_dmin(Xd, 0.5)) == greedy_reference(Xd, 0.5) == [0, 1, 4]


@pytest.mark.parametrize("rule", ["greedy_dmin", "farthest"])
@pytest.mark.parametrize("M", [1, 5, 20, 100])
def test_select_support_exact_size(rule, M):
    X = lhs_box(-np.ones(10), np.ones(10) * np.arange(1, 11), 100, seed=0)
    idx, info = select_support(X, M, rule=rule)
    assert len(idx) == M and len(np.unique(idx)) == M
    assert np.all(np.diff(idx) > 0) and idx.min() >= 0 and idx.max() < 100
    assert set(info) >= {"rule", "d_min", "exact", "dropped"}
    assert info["rule"] == rule
    if rule == "greedy_dmin":
        assert isinstance(info["d_min"], float)
        assert info["exact"] is True and info["dropped"] == 0
        # the reported d_min reproduces the set with the paper's rule
        assert list(idx) == greedy_reference(X, info["d_min"])
    else:
        assert info["d_min"] is None and info["dropped"] == 0


def test_select_farthest_matches_reference():
    X = lhs_box(np.zeros(3), np.array([1.0, 2.0, 4.0]), 50, seed=3)
    Z = (X - X.min(0)) / (X.max(0) - X.min(0))
    chosen = [int(np.argmin(np.linalg.norm(Z - 0.5, axis=1)))]
    while len(chosen) < 8:
        dmin = [min(np.linalg.norm(Z[i] - Z[k]) for k in chosen) if i not in chosen else -1 for i in range(len(Z))]
        chosen.append(int(np.argmax(dmin)))
    idx, _ = select_support(X, 8, rule="farthest")
    assert list(idx) == sorted(chosen)


def test_select_support_fallback_drop():
    # counts reachable by the greedy rule: 4 (d<0), 2 (0<=d<1), 1 -> M=3 impossible
    X = np.array([[0.0], [0.0], [0.0], [1.0]])
    idx, info = select_support(X, 3)
    assert info["exact"] is False and info["dropped"] == 1
    assert list(idx) == [0, 1, 3]  # tie between duplicates: drop the higher index
    # all-identical points
    idx, info = select_support(np.ones((6, 2)), 4)
    assert list(idx) == [0, 1, 2, 3] and info["dropped"] == 2 and info["exact"] is False
    # farthest hits it anyway
    idx, info = select_support(X, 3, rule="farthest")
    assert len(np.unique(idx)) == 3 and info["exact"] is True


def test_select_support_many_sizes_and_errors():
    # seed 3: the count is non-monotone enough that bisection alone misses sizes 4 and 23
    X = lhs_box(np.zeros(6), np.ones(6), 80, seed=3)
    # brute force: the greedy set is constant for d_min in [u_k, u_{k+1}), so evaluating
    # it at every distinct pairwise distance (and below all) gives every reachable size
    Z = (X - X.min(0)) / (X.max(0) - X.min(0))
    u = np.unique(np.linalg.norm(Z[:, None] - Z[None], axis=-1)[np.triu_indices(80, 1)])
    reachable = {len(select_greedy_dmin(X, d)) for d in np.concatenate([[-1.0], u])}
    assert len(reachable) < 80  # some sizes cannot be hit: the fallback is exercised
    for M in range(1, 81):
        idx, info = select_support(X, M)
        assert len(np.unique(idx)) == M
        assert info["exact"] == (M in reachable)
        if info["exact"]:
            assert info["dropped"] == 0
            assert list(idx) == greedy_reference(X, info["d_min"])
        else:
            assert info["dropped"] == min(r for r in reachable if r > M) - M
            assert set(idx) <= set(select_greedy_dmin(X, info["d_min"]))
    for bad in [0, 81, -1, 2.5]:
        with pytest.raises(ValueError):
            select_support(X, bad)
    with pytest.raises(ValueError):
        select_support(X, 3, rule="nope")


# ------------------------------------------------------------------------ online
def test_online_window_fifo():
    w = OnlineWindow(3, n_in=2, n_out=1)
    assert w.count == 0
    Xw, Yw = w.arrays()
    assert Xw.shape == (0, 2) and Yw.shape == (0, 1)
    for k in range(1, 6):
        w.push([k, -k], [10 * k])
        assert w.count == min(k, 3)
        Xw, Yw = w.arrays()
        first = max(1, k - 2)
        np.testing.assert_array_equal(Xw[:, 0], np.arange(first, k + 1))
        np.testing.assert_array_equal(Yw[:, 0], 10 * np.arange(first, k + 1))
    with pytest.raises(ValueError):
        w.push([1.0, 2.0, 3.0], [0.0])


@settings(max_examples=30, deadline=None)
@given(size=st.integers(1, 6), pushes=st.lists(st.floats(-1e3, 1e3), max_size=20))
def test_online_window_matches_list_model(size, pushes):
    w = OnlineWindow(size, 1, 1)
    model = []
    for v in pushes:
        w.push([v], [2 * v])
        model = (model + [v])[-size:]
        assert w.count == len(model)
    Xw, Yw = w.arrays()
    np.testing.assert_array_equal(Xw[:, 0], model)
    np.testing.assert_array_equal(Yw[:, 0], 2 * np.array(model))


def test_online_support(support):
    Xs0, Ys0, hyper, _ = support
    n_off, n_in = 15, Xs0.shape[1]
    n_out = Ys0.shape[1]
    Xoff, Yoff = Xs0[:n_off], Ys0[:n_off]
    w = OnlineWindow(5, n_in, n_out)
    rng = np.random.default_rng(9)
    f = casadi_mean(n_in, n_out, n_off + 5)
    Xq = rng.uniform(-1, 1, size=(4, n_in)) * np.arange(1, n_in + 1)
    for step in range(8):  # empty, partially filled, full and rolling over
        Xs, alpha = online_support(Xoff, Yoff, w, hyper)
        assert Xs.shape == (n_off + 5, n_in) and alpha.shape == (n_off + 5, n_out)
        n_real = n_off + w.count
        assert np.all(alpha[n_real:] == 0.0)
        assert np.all(Xs[n_real:] == Xoff[0]) and np.all(np.isfinite(Xs))
        Xw, Yw = w.arrays()
        Xr, Yr = np.vstack([Xoff, Xw]), np.vstack([Yoff, Yw])
        np.testing.assert_array_equal(Xs[:n_real], Xr)
        a_ref = fit_alpha(Xr, Yr, hyper)
        np.testing.assert_allclose(alpha[:n_real], a_ref, rtol=1e-10, atol=1e-10)
        mu = predict_mean(Xq, Xs, alpha, hyper)
        np.testing.assert_allclose(mu, predict_mean(Xq, Xr, a_ref, hyper), rtol=1e-10, atol=1e-10)
        # the same fixed-size casadi function serves every step
        p = casadi_params(Xs, alpha, hyper)
        np.testing.assert_allclose(np.asarray(f(Xq[0], *p)).ravel(), mu[0], rtol=1e-10, atol=1e-10)
        x_new = rng.uniform(-1, 1, n_in) * np.arange(1, n_in + 1)
        w.push(x_new, rng.standard_normal(n_out))


def test_surface_dimensions():
    """Nothing is tied to 10 inputs / 4 outputs (6 / 3 for a surface vehicle)."""
    X = lhs_box(-np.ones(6), np.ones(6), 30, seed=1)
    Y = np.stack([np.sin(X[:, 0]), X[:, 1] * X[:, 2], np.cos(X[:, 5])], axis=1)
    hyper, rep = fit_hyperparameters(X, Y, restarts=0)
    assert hyper.lengthscales.shape == (3, 6)
    idx, _ = select_support(X, 12)
    alpha = fit_alpha(X[idx], Y[idx], hyper)
    f = casadi_mean(6, 3, 12)
    z = X[0] * 0.5
    np.testing.assert_allclose(
        np.asarray(f(z, *casadi_params(X[idx], alpha, hyper))).ravel(),
        predict_mean(z, X[idx], alpha, hyper)[0],
        rtol=1e-10,
        atol=1e-12,
    )
    # the fit explains the training data well
    mu = predict_mean(X, X, fit_alpha(X, Y, hyper), hyper)
    assert np.max(np.abs(mu - Y)) < 1e-2
