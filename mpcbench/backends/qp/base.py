"""What every QP adapter shares: the QP's form, the result record, the fixed pattern, the interface.

Every adapter solves the linearised QP of the shared OCP in its *scaled* variables::

    min 1/2 x' H x + q' x   s.t.   Aeq x = beq,   lb <= x[bounded] <= ub

``H`` (csc, constant) and the structural pattern of ``Aeq`` (``rows``, ``cols`` in CasADi's
column-major nonzero order) are fixed at set-up; each `QpAdapter.solve` passes new *values*
only: ``Aeq_values`` in that same order, ``q``, ``beq``, ``lb``, ``ub`` (lengths
``n_bounded``, finite). The persistent adapters (OSQP, ProxQP, Clarabel) set their solver up
once and update values in exactly the set-up pattern; the permutation from CasADi's order to
each solver's storage order is computed once (`Pattern`). The ``qpsolvers`` route is
stateless: it builds a new solver every call (kept as the broad route, reported separately).

Dual convention for every adapter (OSQP's): ``H x + q + Aeq' y_eq + E' y_b = 0`` with
``y_b > 0`` at an active upper bound and ``< 0`` at an active lower bound; ``QpResult.y`` is
``[y_eq, y_b]``. Native statuses map to the common ones (`mpcbench.backends.base.STATUSES`)
through each solver module's ``STATUS`` table; an unknown one is ``numerical_error`` with a
warning.

For tests, every adapter keeps copies of the arrays it last handed its solver;
``assembled()`` turns them into matrices (``P``, ``q``, ``A``, ``l``, ``u`` or Clarabel's
``b``), built lazily so the hot path pays only for the copies.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from mpcbench.backends.base import USABLE


@dataclass
class QpResult:
    """One QP solve: primal ``x`` (n), duals ``y`` ([y_eq, y_b]) or None, common status."""

    x: np.ndarray | None
    y: np.ndarray | None
    status: str
    iterations: int = 0
    native_status: str = ""
    solve_s: float = 0.0        # [s] solver call
    build_s: float = 0.0        # [s] value copies / permutations into solver arrays
    info: dict = field(default_factory=dict)


class Pattern:
    """Fixed structure of ``A = [Aeq; E]`` (E selects the bounded variables) as a CSC matrix.

    ``perm[k]`` is the index into ``concat(Aeq_values, ones(nb))`` of the k-th CSC nonzero,
    computed once from labels (so explicit/numeric zeros never change the pattern).
    """

    def __init__(self, n, rows, cols, n_eq, bounded):
        rows, cols, bounded = np.asarray(rows, int), np.asarray(cols, int), np.asarray(bounded, int)
        self.n, self.n_eq, self.nb, self.nnz_eq = n, n_eq, len(bounded), len(rows)
        self.bounded = bounded
        r = np.concatenate([rows, n_eq + np.arange(self.nb)])
        c = np.concatenate([cols, bounded])
        labels = np.arange(1, len(r) + 1, dtype=float)
        A = sp.csc_matrix((labels, (r, c)), shape=(n_eq + self.nb, n))
        A.sort_indices()
        if A.nnz != len(r):
            raise ValueError("duplicate entries in the equality pattern")
        self.perm = A.data.astype(int) - 1
        self.indices, self.indptr = A.indices.copy(), A.indptr.copy()
        self.full = np.ones(len(r))          # values buffer, Aeq part overwritten each solve
        self.shape = A.shape
        # equality block alone in CSC (ProxQP, qpsolvers)
        Ae = sp.csc_matrix((np.arange(1, len(rows) + 1, dtype=float), (rows, cols)), shape=(n_eq, n))
        Ae.sort_indices()
        self.perm_eq = Ae.data.astype(int) - 1
        self.eq_indices, self.eq_indptr = Ae.indices.copy(), Ae.indptr.copy()
        self.E = sp.csc_matrix((np.ones(self.nb), (np.arange(self.nb), bounded)), shape=(self.nb, n))

    def data(self, Aeq_values):
        """CSC values of ``[Aeq; E]`` from ``Aeq``'s values in CasADi's order."""
        self.full[: self.nnz_eq] = Aeq_values
        return self.full[self.perm]

    def matrix(self, data):
        """``[Aeq; E]`` as a CSC matrix from its CSC values."""
        return sp.csc_matrix((data, self.indices, self.indptr), shape=self.shape)

    def eq_matrix(self, Aeq_values):
        """``Aeq`` alone as a CSC matrix from its values in CasADi's order."""
        return sp.csc_matrix((np.asarray(Aeq_values, float)[self.perm_eq], self.eq_indices, self.eq_indptr),
                             shape=(self.n_eq, self.n))


def infeasible_bounds(lb, ub, t0, name) -> QpResult:
    """Crossed bounds (``lb > ub``): status infeasible without calling the solver."""
    bad = np.flatnonzero(np.asarray(lb) > np.asarray(ub))
    return QpResult(None, None, "infeasible", 0, f"{name}: lb > ub at {len(bad)} bound(s), not passed to the solver",
                    0.0, time.perf_counter() - t0)


def exception_result(exc: Exception, t_call: float, t_start: float) -> QpResult:
    """A solver exception as a recorded ``exception`` status (never let one escape)."""
    return QpResult(None, None, "exception", 0, f"{type(exc).__name__}: {exc}"[:200],
                    time.perf_counter() - t_call, t_call - t_start)


def finite_status(status: str, *arrays) -> str:
    """``status``, or ``numerical_error`` when a usable status comes with a missing or non-finite array."""
    if status in USABLE and not all(a is not None and np.all(np.isfinite(a)) for a in arrays):
        return "numerical_error"
    return status


class QpAdapter:
    """Interface: set up once in ``__init__``, then `solve` with new values each call."""

    name = ""
    persistent = True
    warm_starts = True   # uses solve(warm=...); False: the caller need not build it

    def __init__(self, H, rows, cols, n_eq, bounded, settings: dict | None = None):
        self.H = sp.csc_matrix(H)
        self.n = self.H.shape[0]
        self.pat = Pattern(self.n, rows, cols, n_eq, bounded)
        self.n_eq, self.nb = n_eq, self.pat.nb
        self.settings = dict(settings or {})
        self.last: dict = {}

    def assembled(self) -> dict:
        """The last QP handed to the solver, as matrices (test/diagnostic use)."""
        out = dict(self.last)
        if "Ax" in out:
            out["A"] = self._assemble_A(out.pop("Ax"))
        return out

    def _assemble_A(self, data):
        return self.pat.matrix(data)

    def solve(self, q, Aeq_values, beq, lb, ub, warm=None) -> QpResult:   # pragma: no cover - abstract
        """Solve with new values; ``warm = (x, [y_eq, y_b])`` or None. Never raises: failures are statuses."""
        raise NotImplementedError

    def describe(self) -> dict:
        """The adapter's name, route and every native setting it handed the solver (for the run result)."""
        return {"qp_solver": self.name, "persistent": self.persistent, "native": dict(self.settings)}

    def _stacked_eq(self, data):
        """``[Aeq; E]`` from equality values in ``Aeq``'s own CSC order (ProxQP, qpsolvers)."""
        Ae = sp.csc_matrix((data, self.pat.eq_indices, self.pat.eq_indptr), shape=(self.n_eq, self.n))
        return sp.vstack([Ae, self.pat.E], format="csc")
