"""The online GP's posterior weights kept by Cholesky updates instead of a refit each step.

The online support set (spec section 5, `gp_support.online_support`) is the fixed offline
points followed by a FIFO window of the newest closed-loop samples, oldest first, padded to
a fixed size with rows equal to ``Xoff[0]`` that carry ``alpha = 0``. Per output j the real
rows have ``K_j = k_j(X, X) + sn2_j I = R_j^T R_j`` (R_j upper triangular). Instead of
forming and factorising ``K_j`` again for every sample, `IncrementalPosterior` keeps ``R_j``:

* **append** the newest sample (rank extension): ``r = R^-T k(X, x)``,
  ``d = sqrt(k(x, x) + sn2 - r.r)``, ``R <- [[R, r], [0, d]]``; O(M^2);
* **delete** the oldest window sample once the window is full. It sits at row/column
  ``n_off`` of K; removing column ``n_off`` of R leaves R upper Hessenberg in its trailing
  ``window`` rows, which ``scipy.linalg.qr_delete`` re-triangularises with Givens rotations
  (equivalently a rank-1 *update* of the trailing block, never a downdate, so it cannot break
  down); the offline rows of R do not change apart from losing that column;
* ``alpha_j = R_j^-1 R_j^-T y_j`` (LAPACK ``dpotrs``); padding rows get exactly 0.

scipy has no Cholesky update/downdate routine (``scipy.linalg`` offers ``cholesky``,
``cho_solve``, ``solve_triangular`` and the QR updates ``qr_insert/qr_delete/qr_update``);
the deletion uses ``qr_delete`` on the trailing block, the extension is written here.

**When the factor is refactorised from scratch** (exactly as ``gp.fit_alpha`` does it,
``cholesky_jitter`` included), per output, and counted in ``refactorizations``:

* ``"conditioning"``: the full refit is not guaranteed to factorise ``K_j`` without jitter.
  Demmel's sufficient condition (Higham, *Accuracy and Stability of Numerical Algorithms*,
  2nd ed., Thm 10.7): Cholesky succeeds in floating point if ``lambda_min(H) > n g/(1 - g)``,
  ``g = gamma_{n+1} = (n+1)u / (1 - (n+1)u)``, H = K scaled to unit diagonal; for the SE
  kernel ``lambda_min(H) >= sn2/(sf2 + sn2)``. Below `CONDITIONING_SAFETY` times that bound
  (or with sn2 = 0) every step of that output is a full refactorisation, so the incremental
  path never differs from the refit where the refit might have needed jitter;
* ``"jitter"``: the last refactorisation of that output needed jitter (its factor is of
  ``K + jitter I``, not K), so the next step refactorises again;
* ``"pivot"``: the extension's pivot ``d^2`` came out below ``sn2 / 2`` or not finite
  (in exact arithmetic ``d^2 >= sn2``): accuracy lost;
* ``"periodic"``: every ``refactor_every`` pushes (None: never), to bound drift.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import cho_solve, lapack, qr_delete

from mpcbench.model import gp
from mpcbench.model.gp_support import OnlineWindow

__all__ = ["IncrementalPosterior", "CONDITIONING_SAFETY", "REFACTOR_REASONS", "cholesky_guaranteed"]

CONDITIONING_SAFETY = 10.0  # margin on Demmel's bound (kernel round-off, blocked LAPACK orderings)
REFACTOR_REASONS = ("conditioning", "jitter", "pivot", "periodic")
_U = np.finfo(float).eps / 2.0  # unit round-off


def cholesky_guaranteed(sn2: float, sf2: float, n: int, safety: float = CONDITIONING_SAFETY) -> bool:
    """True if an n x n SE-kernel matrix ``Kse + sn2 I`` (signal variance sf2) is guaranteed,
    with margin ``safety``, to factorise in floating point without jitter (module docstring)."""
    if n <= 1:
        return sn2 + sf2 > 0.0
    g = (n + 1) * _U / (1.0 - (n + 1) * _U)
    return float(sn2) / (float(sf2) + float(sn2)) > safety * n * g / (1.0 - g)


class IncrementalPosterior:
    """Fixed-size online support set (Xs, alpha) of `gp_support.online_support`, kept by
    Cholesky extension/deletion per output (module docstring).

    Xoff (n_off, n_in), Yoff (n_off, n_out): the offline support points and their residuals
    (GP output units); window: FIFO size; hyper: `gp.GpHyper`, held fixed. ``refactor_every``:
    refactorise every output after this many pushes (None: only when a check asks for it).
    """

    def __init__(self, Xoff, Yoff, window: int, hyper: gp.GpHyper, *, refactor_every: int | None = None):
        Xoff = gp.as_2d(Xoff, "Xoff")
        Yoff = np.asarray(Yoff, dtype=float)
        if Yoff.ndim == 1:
            Yoff = Yoff[:, None]
        ls, sf2, sn2 = gp._hyper_arrays(hyper)
        if Xoff.shape[0] < 1:
            raise ValueError("need at least one offline support point")
        if Xoff.shape[1] != ls.shape[1] or Yoff.shape != (Xoff.shape[0], ls.shape[0]):
            raise ValueError(
                f"Xoff {Xoff.shape} / Yoff {Yoff.shape} do not match hyper (n_in {ls.shape[1]}, n_out {ls.shape[0]})"
            )
        if int(window) < 0:
            raise ValueError("window must be >= 0")
        if refactor_every is not None and (isinstance(refactor_every, bool) or int(refactor_every) < 1):
            raise ValueError(f"refactor_every must be None or an integer >= 1, got {refactor_every!r}")
        self.hyper = hyper
        self.Xoff, self.Yoff = Xoff.copy(), Yoff.copy()
        self.n_off, self.n_in = Xoff.shape
        self.n_out = Yoff.shape[1]
        self.size = int(window)
        self.n_tot = self.n_off + self.size
        self.refactor_every = None if refactor_every is None else int(refactor_every)
        self._ls, self._sf2, self._sn2 = ls, sf2, sn2
        self._inv_l2 = 1.0 / ls**2  # (n_out, n_in)
        # per output and real-row count n: may the incremental path be used at all?
        self._guaranteed = np.array(
            [[cholesky_guaranteed(sn2[j], sf2[j], n) for n in range(self.n_tot + 1)] for j in range(self.n_out)]
        )
        self.reset()

    # ---- state ---------------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the offline points only (empty window), factor from scratch, counters at 0."""
        self.window = OnlineWindow(self.size, self.n_in, self.n_out)
        self.n = self.n_off  # real rows (offline + window samples)
        self.Xs = np.empty((self.n_tot, self.n_in))
        self.Xs[: self.n_off] = self.Xoff
        self.Xs[self.n_off :] = self.Xoff[0]  # padding rows
        self._Yt = np.zeros((self.n_out, self.n_tot))  # residuals per output; padding 0 gives alpha 0
        self._Yt[:, : self.n_off] = self.Yoff.T
        # R_j = self._R[j], upper, a Fortran-ordered view (LAPACK takes it without a copy) of one
        # C-ordered buffer, so shifts act on every output at once; unused slots hold the identity
        self._L = np.zeros((self.n_out, self.n_tot, self.n_tot))
        self._R = self._L.transpose(0, 2, 1)
        self._exact = np.ones(self.n_out, dtype=bool)  # factor is of K itself (no jitter)
        self.alpha = np.zeros((self.n_tot, self.n_out))
        self._rhs = np.zeros(self.n_tot)
        self._eye_w = np.eye(self.size)
        self.pushes = 0
        self.refactorizations = 0
        self.reasons = dict.fromkeys(REFACTOR_REASONS, 0)
        self.jitter_steps = 0  # refactorisations that needed jitter
        self._solve({j: self._refactor(j) for j in range(self.n_out)})

    def info(self) -> dict:
        """What the run records: the method, the refactorisation rule and counts since reset."""
        return {
            "online_refit": "cholesky-update",
            "refactor_every": self.refactor_every,
            "pushes": self.pushes,
            "refactorizations": self.refactorizations,
            "refactorization_reasons": dict(self.reasons),
            "refactorizations_with_jitter": self.jitter_steps,
        }

    def support(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the fixed-size support set: Xs (n_off + window, n_in), alpha (n_off + window, n_out)."""
        return self.Xs.copy(), self.alpha.copy()

    def gram_residual(self) -> np.ndarray:
        """Per output ``||R^T R - K||_F / ||K||_F`` over the real rows (the factor's backward error)."""
        n, out = self.n, np.empty(self.n_out)
        for j in range(self.n_out):
            R = self._R[j, :n, :n]
            K = gp.se_ard_kernel(self.Xs[:n], self.Xs[:n], self._ls[j], self._sf2[j]) + self._sn2[j] * np.eye(n)
            out[j] = np.linalg.norm(R.T @ R - K) / np.linalg.norm(K)
        return out

    # ---- updates -------------------------------------------------------------------------------
    def push(self, x_in, y) -> None:
        """Add the newest sample (GP input x_in (n_in,), residual y (n_out,)); the oldest window
        sample leaves when the window is full; alpha is updated."""
        x_in = np.asarray(x_in, dtype=float).reshape(-1)
        y = np.asarray(y, dtype=float).reshape(-1)
        self.window.push(x_in, y)  # validates the sizes
        if self.size == 0:
            return
        self.pushes += 1
        full = self.n == self.n_tot
        n = self.n - 1 if full else self.n  # real rows before the new one
        periodic = self.refactor_every is not None and self.pushes % self.refactor_every == 0
        reasons = [
            "periodic"
            if periodic
            else "conditioning"
            if not self._guaranteed[j, n + 1]
            else "jitter"
            if not self._exact[j]
            else None
            for j in range(self.n_out)
        ]
        inc = [j for j in range(self.n_out) if reasons[j] is None]
        if full:  # the oldest window sample, row n_off, leaves
            k = self.n_off
            self.Xs[k:n] = self.Xs[k + 1 : n + 1]
            self._Yt[:, k:n] = self._Yt[:, k + 1 : n + 1]
            if inc:
                self._delete(inc)
        self.Xs[n] = x_in
        self._Yt[:, n] = y
        self.n = n + 1
        if inc:  # k_j(X, x_new) for every output at once
            kvec = self._sf2[:, None] * np.exp(-0.5 * (self._inv_l2 @ ((self.Xs[:n] - x_in) ** 2).T))
            for j in inc:
                if not self._extend(j, kvec[j], n):
                    reasons[j] = "pivot"
        fresh = {}
        for j, reason in enumerate(reasons):
            if reason is not None:
                fresh[j] = self._refactor(j)
                self.refactorizations += 1
                self.reasons[reason] += 1
        self._solve(fresh)

    def _delete(self, outputs: list) -> None:
        """Remove row/column n_off of R_j for j in ``outputs`` (n_tot real rows -> n_tot - 1; the freed
        last slot -> identity)."""
        R, k, n = self._R, self.n_off, self.n_tot
        m = n - k  # the window block, the deleted column first
        R[:, :k, k : n - 1] = R[:, :k, k + 1 : n]  # offline rows: the column goes, nothing else
        if m > 1:
            for j in outputs:  # Givens on the (upper Hessenberg) window block
                _, T1 = qr_delete(self._eye_w, R[j, k:n, k:n], 0, 1, "col", check_finite=False)
                T1 = T1[: m - 1]  # (m-1, m-1); its last row was 0
                T1 *= np.sign(np.diagonal(T1))[:, None]  # qr_delete leaves signs free: diag > 0 again
                R[j, k : n - 1, k : n - 1] = T1
        R[:, n - 1, :] = 0.0
        R[:, :, n - 1] = 0.0
        R[:, n - 1, n - 1] = 1.0

    def _extend(self, j: int, kv: np.ndarray, n: int) -> bool:
        """Append the new row (index n) to R_j from k_j(X[:n], x_new); False if the pivot fails."""
        R = self._R[j]
        rhs = self._rhs
        rhs[:n] = kv
        rhs[n:] = 0.0
        # R^T r = k on the whole buffer: columns n.. of R are identity/zero, so r[n:] = 0 exactly
        r, info = lapack.dtrtrs(R, rhs, lower=0, trans=1)
        r = r[:n]
        d2 = self._sf2[j] + self._sn2[j] - float(r @ r)
        if info != 0 or not np.isfinite(d2) or d2 < 0.5 * self._sn2[j] or d2 <= 0.0:
            return False
        R[:n, n] = r
        R[n, n] = np.sqrt(d2)
        return True

    def _refactor(self, j: int) -> np.ndarray:
        """R_j from scratch over the real rows, exactly as `gp.fit_alpha` factorises (jitter included);
        returns the lower factor L = R_j^T of the real rows."""
        n = self.n
        L, jit = gp.kernel_cholesky(self.Xs[:n], self._ls[j], self._sf2[j], self._sn2[j])
        Lb = self._L[j]
        Lb[:] = 0.0
        Lb[:n, :n] = L
        Lb[np.arange(n, self.n_tot), np.arange(n, self.n_tot)] = 1.0
        self._exact[j] = jit == 0.0
        if jit != 0.0:
            self.jitter_steps += 1
        return L

    def _solve(self, fresh: dict) -> None:
        """alpha_j = R_j^-1 R_j^-T y_j over the full buffer (identity slots, zero y: alpha 0 there).
        Outputs refactorised this step (``fresh``: j -> L) solve as `gp.fit_alpha` does, so such a
        step gives the full refit's alpha bit for bit."""
        n = self.n
        for j in range(self.n_out):
            if j in fresh:
                self.alpha[:n, j] = cho_solve((fresh[j], True), self._Yt[j, :n])
                self.alpha[n:, j] = 0.0
                continue
            a, info = lapack.dpotrs(self._R[j], self._Yt[j], lower=0)
            if info != 0:  # pragma: no cover - dpotrs only fails on bad arguments
                raise RuntimeError(f"dpotrs failed with info {info}")
            self.alpha[:, j] = a
