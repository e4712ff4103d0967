"""Clarabel 0.11 (interior point), native and persistent: built once, ``update(q, A, b)`` each solve.

No warm start (an interior point starts from its own central point). ``A = [Aeq; E; -E]``,
cones ``[Zero(n_eq), Nonneg(nb), Nonneg(nb)]`` (no infinities). Native options are the
attributes of Clarabel's own ``DefaultSettings`` (read from the installed solver, `native_schema`).
"""

from __future__ import annotations

import time
import warnings
from functools import lru_cache

import numpy as np
import scipy.sparse as sp

from mpcbench.backends.base import map_status
from mpcbench.backends.options import Option, from_settings
from mpcbench.backends.qp.base import QpAdapter, QpResult, exception_result, finite_status, infeasible_bounds

NAME = "clarabel"

# 1e-7, not 1e-6: an interior point's gap of 1e-6 left u 1.1e-5 (scaled) from the exact QP
# solution on a saturated circle-2 first step; 1e-7 gives 1.1e-7 for one more iteration.
DEFAULTS = {
    "tol_feas": 1e-7,
    "tol_gap_abs": 1e-7,
    "tol_gap_rel": 0.0,
    "tol_infeas_abs": 1e-8,
    "tol_infeas_rel": 1e-8,
    "tol_ktratio": 1e-7,
    "max_iter": 200,
    "time_limit": float("inf"),
    "presolve_enable": False,
    "input_sparse_dropzeros": False,
    "equilibrate_enable": True,
    "verbose": False,
}
TIGHT = {"tol_feas": 1e-10, "tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_ktratio": 1e-8}

STATUS = {
    "Solved": "optimal",
    "AlmostSolved": "inaccurate",
    "PrimalInfeasible": "infeasible",
    "AlmostPrimalInfeasible": "infeasible",
    "DualInfeasible": "numerical_error",
    "AlmostDualInfeasible": "numerical_error",
    "MaxIterations": "max_iter",
    "MaxTime": "time_limit",
    "NumericalError": "numerical_error",
    "InsufficientProgress": "inaccurate",
    "CallbackTerminated": "exception",
    "Unsolved": "numerical_error",
}


@lru_cache(maxsize=None)
def _native_schema() -> dict[str, Option]:
    """Clarabel's ``DefaultSettings`` attributes."""
    import clarabel

    return from_settings(clarabel.DefaultSettings())


class Adapter(QpAdapter):
    """Clarabel 0.11: built once with presolve and zero-dropping off, then ``update(q, A, b)``;
    if the installed version refuses data updates it rebuilds and says so in ``describe()``."""

    NAME, IMPORT, PIP = NAME, "clarabel", "clarabel"
    DEFAULTS, TIGHT, STATUS = DEFAULTS, TIGHT, STATUS

    @classmethod
    def native_schema(cls) -> dict[str, Option]:
        return _native_schema()

    def __init__(self, H, rows, cols, n_eq, bounded, settings=None, structure=None):
        import clarabel

        super().__init__(H, rows, cols, n_eq, bounded, {**DEFAULTS, **(settings or {})}, structure)
        self._cl = clarabel
        nb, n = self.nb, self.n
        bounded = self.pat.bounded
        rows, cols = np.asarray(rows, int), np.asarray(cols, int)
        r = np.concatenate([rows, n_eq + np.arange(nb), n_eq + nb + np.arange(nb)])
        c = np.concatenate([cols, bounded, bounded])
        labels = np.arange(1, len(r) + 1, dtype=float)
        A = sp.csc_matrix((labels, (r, c)), shape=(n_eq + 2 * nb, n))
        A.sort_indices()
        self.perm = A.data.astype(int) - 1
        self.indices, self.indptr, self.shape = A.indices.copy(), A.indptr.copy(), A.shape
        self.full = np.concatenate([np.ones(len(rows)), np.ones(nb), -np.ones(nb)])
        self.nnz_eq = len(rows)
        self.P = sp.triu(self.H, format="csc")
        self.cones = [clarabel.ZeroConeT(n_eq), clarabel.NonnegativeConeT(nb), clarabel.NonnegativeConeT(nb)]
        cl_settings = clarabel.DefaultSettings()
        for key, value in self.settings.items():
            setattr(cl_settings, key, value)
        self.cl_settings = cl_settings
        self.b = np.zeros(n_eq + 2 * nb)
        t0 = time.perf_counter()
        self.solver = clarabel.DefaultSolver(
            self.P,
            np.zeros(n),
            self._A(self.full[self.perm]),
            np.concatenate([np.zeros(n_eq), np.ones(2 * nb)]),
            self.cones,
            cl_settings,
        )
        self.setup_s = time.perf_counter() - t0
        self.update_path = "update" if self.solver.is_data_update_allowed() else "rebuild"
        if self.update_path == "rebuild":
            warnings.warn(
                "clarabel: data updates not allowed with these settings; rebuilding every solve", stacklevel=2
            )

    def _A(self, data):
        return sp.csc_matrix((data, self.indices, self.indptr), shape=self.shape)

    def describe(self):
        return {**super().describe(), "update_path": self.update_path}

    def _assemble_A(self, data):
        return self._A(data)

    def solve(self, q, Aeq_values, beq, lb, ub, warm=None):
        t0 = time.perf_counter()
        if np.any(lb > ub):
            return infeasible_bounds(lb, ub, t0, NAME)
        n_eq, nb = self.n_eq, self.nb
        self.full[: self.nnz_eq] = Aeq_values
        Ax = self.full[self.perm]
        self.b[:n_eq] = beq
        self.b[n_eq : n_eq + nb] = ub
        self.b[n_eq + nb :] = -np.asarray(lb)
        q = np.asarray(q, float)
        if self.update_path == "update":
            self.solver.update(q=q, A=Ax, b=self.b)
        else:
            self.solver = self._cl.DefaultSolver(self.P, q, self._A(Ax), self.b, self.cones, self.cl_settings)
        self._last = {"P": self.P, "q": q, "Ax": Ax, "b": self.b, "cones": (n_eq, nb, nb)}  # references (`last_qp`)
        t1 = time.perf_counter()
        try:
            sol = self.solver.solve()
        except Exception as exc:
            return exception_result(exc, t1, t0)
        t2 = time.perf_counter()
        native = str(sol.status)
        x = np.asarray(sol.x, float)
        z = np.asarray(sol.z, float)
        y = np.concatenate([z[:n_eq], z[n_eq : n_eq + nb] - z[n_eq + nb :]]) if len(z) else None
        status = finite_status(map_status(STATUS, native, NAME), x, y)
        return QpResult(
            x, y, status, int(sol.iterations), native, t2 - t1, t1 - t0, {"solver_s": float(sol.solve_time)}
        )
