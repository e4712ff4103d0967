"""Online GP: time of one alpha update per closed-loop sample, full refit against the Cholesky update.

Not part of the default timing suite (its file name does not match ``test_*.py``); run it by path,
from the repository root (``benchmarks/conftest.py`` applies the same thread and CPU hygiene):

    python -m pytest benchmarks/gp_refit.py --benchmark-json gp_refit.json

What one round times, with the window already full (the steady state of a run), for the next
sample of a fixed stream: what `MpcController.observe` does after computing the sample, i.e.

* ``full``: ``OnlineWindow.push`` + ``gp_support.online_support`` (kernel and Cholesky of every
  output from scratch) + ``gp.casadi_params``;
* ``cholesky-update``: ``IncrementalPosterior.push`` (delete the oldest window sample, extend by
  the new one, ``alpha`` by two triangular solves) + ``gp.casadi_params``.

Cases: the window size of every shipped problem (``gp.online_window``; all use the default 5),
plus 20, at total support M = offline points + window in {10, 20, 40, 80}, on `PROBLEM`'s fitted
hyperparameters (so the conditioning is the real one). The samples are a random walk through the
GP's input box (closed-loop samples are close to each other). ``extra_info`` records the method,
M, the window, and for ``cholesky-update`` the posterior's refactorisation count over the rounds
(0 means every timed round took the incremental path).
"""

from __future__ import annotations

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from mpcbench.model import gp, gp_support
from mpcbench.model.gp_online import IncrementalPosterior
from mpcbench.model.residual import fit_residual_model
from mpcbench.spec.catalog import entries, get_problem

_LIMITS = threadpool_limits(limits=1)

PROBLEM = "lemniscate"
SUPPORT_SIZES = (10, 20, 40, 80)
STREAM = 4096  # samples in the stream, cycled through by the rounds


def shipped_windows() -> list[int]:
    """The distinct ``gp.online_window`` of the shipped problems."""
    return sorted({get_problem(n).gp.online_window for n, e in entries("problems").items() if e.origin == "shipped"})


def cases() -> list:
    out = []
    for w in sorted(set(shipped_windows()) | {20}):
        for M in SUPPORT_SIZES:
            if M > w:
                for method in ("full", "cholesky-update"):
                    out.append(pytest.param(M, w, method, id=f"{method}-M{M}-w{w}"))
    return out


@pytest.fixture(scope="module")
def residual():
    return fit_residual_model(get_problem(PROBLEM))


def _stream(rm, seed=0):
    rng = np.random.default_rng(seed)
    lo, hi = rm.X.min(axis=0), rm.X.max(axis=0)
    x = rm.X[0].copy()
    X, Y = np.empty((STREAM, rm.X.shape[1])), np.empty((STREAM, rm.Y.shape[1]))
    for k in range(STREAM):
        x = np.clip(x + 0.02 * (hi - lo) * rng.standard_normal(x.size), lo, hi)
        X[k], Y[k] = x, rm.Y.std(axis=0) * rng.standard_normal(rm.Y.shape[1])
    return X, Y


@pytest.mark.parametrize(("M", "window", "method"), cases())
def test_gp_refit(benchmark, residual, M, window, method):
    """One alpha update for the next sample, window full."""
    rm, hyper = residual, residual.hyper
    Xoff, Yoff, _ = rm.support(M - window, "greedy_dmin")
    X, Y = _stream(rm)
    k = [0]
    if method == "full":
        win = gp_support.OnlineWindow(window, X.shape[1], Y.shape[1])

        def update():
            i = k[0] % STREAM
            k[0] += 1
            win.push(X[i], Y[i])
            Xs, alpha = gp_support.online_support(Xoff, Yoff, win, hyper)
            return gp.casadi_params(Xs, alpha, hyper)
    else:
        post = IncrementalPosterior(Xoff, Yoff, window, hyper)

        def update():
            i = k[0] % STREAM
            k[0] += 1
            post.push(X[i], Y[i])
            return gp.casadi_params(post.Xs, post.alpha, hyper)

    for _ in range(window):  # fill the window: every timed round deletes and appends
        update()
    benchmark.group = f"GP refit M={M} window={window}"
    benchmark.extra_info.update(
        {"problem": PROBLEM, "method": method, "M": M, "window": window, "n_offline": M - window}
    )
    params = benchmark(update)
    assert len(params) == 4 and params[1].size == M * Y.shape[1]
    if method == "cholesky-update":
        benchmark.extra_info.update(post.info())
