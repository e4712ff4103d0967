"""Drift of the online GP's incremental posterior (model/gp_online.py) over a long stream of samples.

A script, not a timing case: ``python benchmarks/gp_online_drift.py [N]`` (default N = 10000 pushes,
a few minutes). For each case (the `lemniscate` problem's fitted hyperparameters, whose noise to
signal ratios sn2/sf2 go down to 1e-11, and well-conditioned synthetic ones with sn2/sf2 = 1e-2;
offline points + window of 15 + 5, 20 + 20, 60 + 20) it pushes N samples of a random walk
through the GP's input box, without periodic refactorisation, and prints after every push the
largest normwise difference from the full refit (``max_i |alpha_i - alpha_full_i| / max_i
|alpha_full_i|`` per output, the median over the first and the last 1000 pushes to show whether it
grows) and, every 500 pushes, the factor's backward error ``||R^T R - K||_F / ||K||_F``.
"""

from __future__ import annotations

import sys

import numpy as np

from mpcbench.model import gp, gp_support
from mpcbench.model.gp_online import IncrementalPosterior
from mpcbench.model.residual import fit_residual_model
from mpcbench.spec.catalog import get_problem


def main(N: int = 10000) -> None:
    rm = fit_residual_model(get_problem("lemniscate"))
    n_in, n_out = rm.X.shape[1], rm.Y.shape[1]
    rng0 = np.random.default_rng(1)
    synth = gp.GpHyper(
        lengthscales=rng0.uniform(0.5, 2, (n_out, n_in)) * (rm.X.max(0) - rm.X.min(0)),
        sf2=np.ones(n_out),
        sn2=np.full(n_out, 1e-2),
    )
    for name, h in (("lemniscate hyperparameters", rm.hyper), ("synthetic sn2/sf2 = 1e-2", synth)):
        for n_off, w in ((15, 5), (20, 20), (60, 20)):
            rng = np.random.default_rng(0)
            idx, _ = gp_support.select_support(rm.X, n_off)
            Xoff, Yoff = rm.X[idx], rm.Y[idx]
            lo, hi = rm.X.min(0), rm.X.max(0)
            post = IncrementalPosterior(Xoff, Yoff, w, h)
            win = gp_support.OnlineWindow(w, n_in, n_out)
            x = rm.X[0].copy()
            e_max, hist, g_max = np.zeros(n_out), [], 0.0
            for k in range(N):
                x = np.clip(x + 0.02 * (hi - lo) * rng.standard_normal(n_in), lo, hi)
                y = rm.Y.std(0) * rng.standard_normal(n_out)
                post.push(x, y)
                win.push(x, y)
                _, af = gp_support.online_support(Xoff, Yoff, win, h)
                e = np.max(np.abs(post.alpha - af), axis=0) / np.max(np.abs(af), axis=0)
                e_max = np.maximum(e_max, e)
                hist.append(e.max())
                if k % 500 == 0 or k == N - 1:
                    g_max = max(g_max, float(post.gram_residual().max()))
            hist = np.asarray(hist)
            print(
                f"{name}, {n_off} + {w}: alpha vs full refit, max per output "
                f"{np.array2string(e_max, precision=2)}; median first/last 1000 pushes "
                f"{np.median(hist[:1000]):.2e} / {np.median(hist[-1000:]):.2e}; "
                f"max ||R^T R - K||/||K|| {g_max:.2e}; {post.info()['refactorizations']} refactorisations",
                flush=True,
            )


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 10000)
