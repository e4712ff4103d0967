"""OSQP 1.x, native and persistent: ``setup`` once with the structural pattern, ``update`` each solve.

Warm start: primal and dual (``warm_start(x, y)``). Native options are OSQP's own
``OSQPSettings`` fields (read from the installed solver, `native_schema`).
"""

from __future__ import annotations

import time
from functools import lru_cache

import numpy as np
import scipy.sparse as sp

from mpcbench.backends.base import map_status
from mpcbench.backends.options import Option, from_settings
from mpcbench.backends.qp.base import QpAdapter, QpResult, exception_result, finite_status, infeasible_bounds

NAME = "osqp"

DEFAULTS = {  # every tolerance explicit, scaled units
    "eps_abs": 1e-6,
    "eps_rel": 0.0,
    "eps_prim_inf": 1e-7,
    "eps_dual_inf": 1e-7,
    "max_iter": 10000,
    "polishing": True,
    "polish_refine_iter": 3,
    "check_termination": 25,
    "check_dualgap": True,
    "scaling": 10,
    "adaptive_rho": True,
    "rho": 0.1,
    "sigma": 1e-6,
    "alpha": 1.6,
    "warm_starting": True,
    "time_limit": 0.0,
    "verbose": False,
}
# one-QP agreement (crosscheck): the solvers are compared, not their default tolerances
TIGHT = {"eps_abs": 1e-10, "eps_rel": 0.0, "polishing": True, "max_iter": 100000}

STATUS = {
    "solved": "optimal",
    "solved inaccurate": "inaccurate",
    "primal infeasible": "infeasible",
    "primal infeasible inaccurate": "infeasible",
    "dual infeasible": "numerical_error",
    "dual infeasible inaccurate": "numerical_error",
    "maximum iterations reached": "max_iter",
    "run time limit reached": "time_limit",
    "problem non convex": "numerical_error",
    "interrupted": "exception",
    "unsolved": "numerical_error",
}


@lru_cache(maxsize=None)
def _native_schema() -> dict[str, Option]:
    """OSQP's settings fields (its switches are 0/1 integers, so true/false are accepted too)."""
    import osqp

    solver = osqp.OSQP()
    settings = solver.ext.OSQPSettings()
    solver.ext.osqp_set_default_settings(settings)
    return from_settings(settings, int_flags=True)


class Adapter(QpAdapter):
    """OSQP 1.x: ``setup`` once with the structural pattern, ``update(q, l, u, Ax)`` each solve."""

    NAME, IMPORT, PIP = NAME, "osqp", "osqp"  # registry name, import name, the pip install that provides it
    DEFAULTS, TIGHT, STATUS = DEFAULTS, TIGHT, STATUS

    @classmethod
    def native_schema(cls) -> dict[str, Option]:
        return _native_schema()

    def __init__(self, H, rows, cols, n_eq, bounded, settings=None, structure=None):
        import osqp

        super().__init__(H, rows, cols, n_eq, bounded, {**DEFAULTS, **(settings or {})}, structure)
        if self.settings.get("time_limit", 0.0) in (0, 0.0, None):
            self.settings["time_limit"] = 1e10  # OSQP's "no limit"
        self.P = sp.triu(self.H, format="csc")
        m = n_eq + self.nb
        data0 = self.pat.data(np.ones(self.pat.nnz_eq))  # ones: structure only, values come per solve
        A0 = self.pat.matrix(data0)
        self.solver = osqp.OSQP()
        t0 = time.perf_counter()
        self.solver.setup(self.P, np.zeros(self.n), A0, -np.ones(m), np.ones(m), **self.settings)
        self.setup_s = time.perf_counter() - t0
        self.l, self.u = np.zeros(m), np.zeros(m)

    def solve(self, q, Aeq_values, beq, lb, ub, warm=None):
        t0 = time.perf_counter()
        if np.any(lb > ub):
            return infeasible_bounds(lb, ub, t0, NAME)
        Ax = self.pat.data(Aeq_values)
        n_eq = self.n_eq
        self.l[:n_eq] = beq
        self.u[:n_eq] = beq
        self.l[n_eq:], self.u[n_eq:] = lb, ub
        q = np.asarray(q, float)
        self.solver.update(q=q, l=self.l, u=self.u, Ax=Ax)
        if warm is not None:
            self.solver.warm_start(x=warm[0], y=warm[1])
        else:
            self.solver.warm_start(x=np.zeros(self.n), y=np.zeros(n_eq + self.nb))
        self._last = {"P": self.P, "q": q, "Ax": Ax, "l": self.l, "u": self.u}  # references (`last_qp`)
        t1 = time.perf_counter()
        try:
            res = self.solver.solve(raise_error=False)
        except Exception as exc:  # never let a solver exception escape
            return exception_result(exc, t1, t0)
        t2 = time.perf_counter()
        native = res.info.status
        x, y = np.array(res.x, copy=True), np.array(res.y, copy=True)
        status = finite_status(map_status(STATUS, native, NAME), x, y)
        return QpResult(
            x,
            y,
            status,
            int(res.info.iter),
            native,
            t2 - t1,
            t1 - t0,
            {"polish": int(res.info.status_polish), "solver_s": float(res.info.run_time)},
        )
