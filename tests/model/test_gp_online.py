"""The online GP's incremental posterior (model/gp_online.py) against the full refit
(`gp_support.online_support`), a dense numpy solve and scikit-learn's GaussianProcessRegressor."""

import numpy as np
import pytest

from mpcbench.model import gp, gp_online
from mpcbench.model.gp_online import IncrementalPosterior, cholesky_guaranteed
from mpcbench.model.gp_support import OnlineWindow, online_support

N_IN, N_OUT = 3, 2


def _case(seed, n_off=15, sn2=None):
    """Well-conditioned hyperparameters (sn2/sf2 in 1e-3..1e-1), offline points and a sample stream."""
    rng = np.random.default_rng(seed)
    hyper = gp.GpHyper(
        lengthscales=rng.uniform(0.5, 2.0, (N_OUT, N_IN)),
        sf2=rng.uniform(0.5, 2.0, N_OUT),
        sn2=rng.uniform(1e-3, 1e-1, N_OUT) if sn2 is None else np.asarray(sn2, float),
    )
    Xoff = rng.uniform(-2, 2, (n_off, N_IN))
    Yoff = rng.normal(size=(n_off, N_OUT))

    def stream(n):
        for _ in range(n):
            yield rng.uniform(-2, 2, N_IN), rng.normal(size=N_OUT)

    return hyper, Xoff, Yoff, stream


def _assert_alpha_close(a, ref, rtol=1e-9):
    """Elementwise rtol, with an absolute floor of rtol * max|alpha| per output (entries that
    cancel to near zero carry the column's round-off, not their own)."""
    for j in range(ref.shape[1]):
        np.testing.assert_allclose(a[:, j], ref[:, j], rtol=rtol, atol=rtol * np.max(np.abs(ref[:, j])))


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("window", [20, 5])
def test_matches_the_full_refit_over_300_pushes(seed, window):
    """Every step: Xs bit for bit, padding alpha exactly 0, alpha to rtol 1e-9, with no refactorisation."""
    hyper, Xoff, Yoff, stream = _case(seed)
    post = IncrementalPosterior(Xoff, Yoff, window, hyper)
    ref_window = OnlineWindow(window, N_IN, N_OUT)
    for step, (x, y) in enumerate(stream(300)):
        post.push(x, y)
        ref_window.push(x, y)
        Xs, alpha = post.support()
        Xr, ar = online_support(Xoff, Yoff, ref_window, hyper)
        np.testing.assert_array_equal(Xs, Xr)
        n_real = len(Xoff) + ref_window.count
        assert post.n == n_real and np.all(alpha[n_real:] == 0.0)
        _assert_alpha_close(alpha, ar)
    assert post.pushes == 300 and post.refactorizations == 0, post.info()  # the incremental path did the work
    assert np.all(post.gram_residual() < 1e-14)


@pytest.mark.parametrize("seed", [0, 1])
def test_matches_sklearn_and_a_dense_solve(seed):
    """Independent references at several points of the stream: sklearn's GaussianProcessRegressor with
    the kernel fixed (ConstantKernel * RBF, alpha = sn2, optimizer=None) and numpy.linalg.solve."""
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel

    hyper, Xoff, Yoff, stream = _case(seed)
    window = 20
    post = IncrementalPosterior(Xoff, Yoff, window, hyper)
    X_all, Y_all = [], []
    for step, (x, y) in enumerate(stream(120)):
        post.push(x, y)
        X_all.append(x)
        Y_all.append(y)
        if step not in (3, 19, 20, 57, 119):
            continue
        Xr = np.vstack([Xoff, np.array(X_all[-window:])])
        Yr = np.vstack([Yoff, np.array(Y_all[-window:])])
        n = len(Xr)
        np.testing.assert_array_equal(post.Xs[:n], Xr)
        for j in range(N_OUT):
            kern = ConstantKernel(hyper.sf2[j], "fixed") * RBF(hyper.lengthscales[j], "fixed")
            sk = GaussianProcessRegressor(kern, alpha=hyper.sn2[j], optimizer=None, normalize_y=False).fit(Xr, Yr[:, j])
            K = gp.se_ard_kernel(Xr, Xr, hyper.lengthscales[j], hyper.sf2[j]) + hyper.sn2[j] * np.eye(n)
            dense = np.linalg.solve(K, Yr[:, j])
            for ref in (np.ravel(sk.alpha_), dense):
                _assert_alpha_close(post.alpha[:n, j : j + 1], ref[:, None])
    assert post.refactorizations == 0


def test_window_of_one_and_of_zero():
    hyper, Xoff, Yoff, stream = _case(5)
    for size in (0, 1):
        post = IncrementalPosterior(Xoff, Yoff, size, hyper)
        w = OnlineWindow(size, N_IN, N_OUT)
        for x, y in stream(12):
            post.push(x, y)
            w.push(x, y)
            Xr, ar = online_support(Xoff, Yoff, w, hyper)
            np.testing.assert_array_equal(post.Xs, Xr)
            _assert_alpha_close(post.alpha, ar)
        assert post.window.count == size


def test_cholesky_guarantee_hand_values():
    """Demmel's bound n g/(1-g), g = (n+1)u/(1-(n+1)u): for n = 20 about 4.7e-14, times the safety 10."""
    u = np.finfo(float).eps / 2
    g = 21 * u / (1 - 21 * u)
    bound = 10.0 * 20 * g / (1 - g)
    assert bound == pytest.approx(4.66e-13, rel=1e-2)
    assert cholesky_guaranteed(1.01 * bound, 1.0 - 1.01 * bound, 20)
    assert not cholesky_guaranteed(0.99 * bound, 1.0 - 0.99 * bound, 20)
    assert not cholesky_guaranteed(0.0, 1.0, 20)
    assert cholesky_guaranteed(1.1e-11, 1.0, 80) and not cholesky_guaranteed(1.1e-11, 1.0, 120)


def test_ill_conditioned_output_is_refactorised_like_the_refit_and_counted():
    """Output 1 has sn2 = 0 and duplicated inputs: the full refit needs jitter there. The incremental
    path must not differ silently: that output is refactorised every step (counted, reason
    'conditioning') and gives the refit's alpha bit for bit; output 0 stays incremental."""
    hyper, Xoff, Yoff, stream = _case(7, sn2=[1e-2, 0.0])
    Xoff[3] = Xoff[0]  # a duplicate: K singular for sn2 = 0
    post = IncrementalPosterior(Xoff, Yoff, 5, hyper)
    w = OnlineWindow(5, N_IN, N_OUT)
    for k, (x, y) in enumerate(stream(40)):
        if k % 4 == 0:
            x = Xoff[1].copy()  # duplicates in the window too
        post.push(x, y)
        w.push(x, y)
        _, ar = online_support(Xoff, Yoff, w, hyper)
        np.testing.assert_array_equal(post.alpha[:, 1], ar[:, 1])
        _assert_alpha_close(post.alpha[:, :1], ar[:, :1])
    info = post.info()
    assert info["refactorizations"] == 40 and info["refactorization_reasons"]["conditioning"] == 40, info
    assert info["refactorizations_with_jitter"] > 0  # the refit did need jitter, and so did this path


def test_jitter_branch_refactorises_while_the_last_factor_was_jittered(monkeypatch):
    """With the conditioning check switched off (every size declared safe), a factor that needed
    jitter is still never updated incrementally: the next step refactorises (reason 'jitter')."""
    hyper, Xoff, Yoff, stream = _case(8, sn2=[0.0, 0.0])
    Xoff[2] = Xoff[0]
    monkeypatch.setattr(gp_online, "cholesky_guaranteed", lambda *a, **k: True)
    post = IncrementalPosterior(Xoff, Yoff, 4, hyper)
    assert not post._exact.any()  # the initial factors were jittered
    w = OnlineWindow(4, N_IN, N_OUT)
    for x, y in stream(6):
        post.push(x, y)
        w.push(x, y)
        np.testing.assert_array_equal(post.alpha, online_support(Xoff, Yoff, w, hyper)[1])
    assert post.reasons["jitter"] == 6 * N_OUT and post.refactorizations == 6 * N_OUT


def test_pivot_check_replaces_a_factor_that_lost_accuracy():
    """A factor that no longer matches K (here deliberately scaled by 0.1) makes the extension's pivot
    negative: detected, refactorised (reason 'pivot'), and alpha is the refit's again."""
    hyper, Xoff, Yoff, stream = _case(9)
    post = IncrementalPosterior(Xoff, Yoff, 5, hyper)
    w = OnlineWindow(5, N_IN, N_OUT)
    post._R[0][: post.n, : post.n] *= 0.1
    x, y = next(stream(1))
    post.push(x, y)
    w.push(x, y)
    assert post.reasons["pivot"] == 1 and post.refactorizations == 1
    np.testing.assert_array_equal(post.alpha[:, 0], online_support(Xoff, Yoff, w, hyper)[1][:, 0])


def test_periodic_refactorisation_and_reset_repeat_bit_for_bit():
    hyper, Xoff, Yoff, stream = _case(10)
    samples = list(stream(30))
    post = IncrementalPosterior(Xoff, Yoff, 5, hyper, refactor_every=7)
    w = OnlineWindow(5, N_IN, N_OUT)
    first = []
    for x, y in samples:
        post.push(x, y)
        w.push(x, y)
        first.append(post.alpha.copy())
        _assert_alpha_close(post.alpha, online_support(Xoff, Yoff, w, hyper)[1])
    assert post.reasons["periodic"] == 4 * N_OUT and post.refactorizations == 4 * N_OUT  # pushes 7, 14, 21, 28
    post.reset()
    assert post.window.count == 0 and post.pushes == 0 and post.refactorizations == 0
    for (x, y), a in zip(samples, first):
        post.push(x, y)
        np.testing.assert_array_equal(post.alpha, a)


def test_bad_arguments():
    hyper, Xoff, Yoff, _ = _case(0)
    with pytest.raises(ValueError, match="refactor_every"):
        IncrementalPosterior(Xoff, Yoff, 5, hyper, refactor_every=0)
    with pytest.raises(ValueError, match="do not match"):
        IncrementalPosterior(Xoff[:, :2], Yoff, 5, hyper)
    post = IncrementalPosterior(Xoff, Yoff, 5, hyper)
    with pytest.raises(ValueError, match="sample sizes"):
        post.push(np.zeros(N_IN + 1), np.zeros(N_OUT))
