"""The stateless route: ``qpsolvers.solve_problem`` with a new solver every call, any solver it finds.

Warm start: primal ``initvals`` only (where the solver takes it). qpsolvers reports only
found / not found, so a not-found QP (infeasible included) is ``numerical_error``. Native
options are passed through to the solver; they are checked against the solver's own
settings for the solvers mpcbench also drives natively (OSQP, ProxQP, Clarabel) and not
checked for the others.
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from mpcbench.backends.base import import_check, map_status
from mpcbench.backends.options import Option
from mpcbench.backends.qp import clarabel, osqp, proxqp
from mpcbench.backends.qp.base import QpAdapter, QpResult, exception_result, finite_status, infeasible_bounds

NAME = "qpsolvers"
IMPORT = "qpsolvers"  # import name
PIP = "qpsolvers"  # the pip install that provides it

DEFAULTS = {  # per qpsolvers solver name; anything else passes only what the preset gives
    "osqp": {"eps_abs": 1e-6, "eps_rel": 0.0, "max_iter": 10000, "polishing": True, "verbose": False},
    "proxqp": {
        "eps_abs": 1e-6,
        "eps_rel": 0.0,
        "max_iter": 10000,
        "check_duality_gap": True,
        "eps_duality_gap_abs": 1e-6,
        "eps_duality_gap_rel": 0.0,
        "verbose": False,
    },
    "clarabel": {
        "tol_feas": 1e-7,
        "tol_gap_abs": 1e-7,
        "tol_gap_rel": 0.0,
        "tol_ktratio": 1e-7,
        "max_iter": 200,
        "verbose": False,
    },
    "daqp": {"primal_tol": 1e-6, "dual_tol": 1e-6, "iter_limit": 10000},
    "highs": {"primal_feasibility_tolerance": 1e-6, "dual_feasibility_tolerance": 1e-6},
    "scs": {"eps_abs": 1e-6, "eps_rel": 0.0, "max_iters": 100000, "verbose": False},
}
# one-QP agreement (crosscheck): only solvers with tight settings known are compared; DAQP is an
# exact active-set method and needs none
TIGHT = {"osqp": osqp.Adapter.TIGHT, "proxqp": proxqp.Adapter.TIGHT, "clarabel": clarabel.Adapter.TIGHT, "daqp": {}}

STATUS = {True: "optimal", False: "numerical_error"}


def found_solvers() -> list[str]:
    """The QP solvers qpsolvers finds here (empty without qpsolvers)."""
    if not import_check(IMPORT, PIP)[0]:
        return []
    import qpsolvers

    return sorted(qpsolvers.available_solvers)


def native_schema(solver: str) -> dict[str, Option] | None:
    """What ``[native]`` may hold for ``solver`` on this route; None when not checkable here."""
    if solver == "proxqp":  # the adapter's own initial_guess / update_preconditioner are native-route only
        return {
            k: v
            for k, v in proxqp.Adapter.native_schema().items()
            if k not in ("initial_guess", "update_preconditioner")
        }
    adapter = {"osqp": osqp.Adapter, "clarabel": clarabel.Adapter}.get(solver)
    return adapter.native_schema() if adapter else None


def available(solver: str) -> tuple[bool, str | None]:
    """Whether qpsolvers is importable and finds ``solver``, else why (with the pip install)."""
    ok, why = import_check(IMPORT, PIP)
    if not ok:
        return ok, why
    import qpsolvers

    if solver not in qpsolvers.available_solvers:
        return False, (
            f"QP solver {solver!r} not found by qpsolvers (available: "
            f"{', '.join(qpsolvers.available_solvers)}); pip install 'qpsolvers[{solver}]'"
        )
    return True, None


class Adapter(QpAdapter):
    """``qpsolvers.solve_problem`` with a new solver every call; warm start = primal ``initvals``."""

    NAME, IMPORT, PIP, STATUS = NAME, IMPORT, PIP, STATUS
    DEFAULTS = {}  # per solver: the module's DEFAULTS
    persistent = False

    def __init__(self, H, rows, cols, n_eq, bounded, settings=None, solver="osqp", structure=None):
        import qpsolvers

        base = DEFAULTS.get(solver, {})
        super().__init__(H, rows, cols, n_eq, bounded, {**base, **(settings or {})}, structure)
        self.name = f"qpsolvers:{solver}"
        self.solver_name = solver
        self._qps = qpsolvers
        self.lbf, self.ubf = np.full(self.n, -np.inf), np.full(self.n, np.inf)

    def _assemble_A(self, data):
        return self._stacked_eq(data)

    def solve(self, q, Aeq_values, beq, lb, ub, warm=None):
        t0 = time.perf_counter()
        if np.any(lb > ub):
            return infeasible_bounds(lb, ub, t0, self.name)
        A = self.pat.eq_matrix(Aeq_values)
        self.lbf[self.pat.bounded], self.ubf[self.pat.bounded] = lb, ub
        q = np.asarray(q, float)
        prob = self._qps.Problem(self.H, q, None, None, A, np.asarray(beq, float), self.lbf.copy(), self.ubf.copy())
        self._last = {"P": self.H, "q": q, "Ax": A.data, "beq": beq, "lb": lb, "ub": ub}  # references (`last_qp`)
        t1 = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                sol = self._qps.solve_problem(
                    prob, solver=self.solver_name, initvals=None if warm is None else warm[0], **self.settings
                )
        except Exception as exc:
            return exception_result(exc, t1, t0)
        t2 = time.perf_counter()
        found = bool(sol.found) if sol.found is not None else False
        native = f"found={sol.found}"
        x = None if sol.x is None else np.asarray(sol.x, float)
        status = finite_status(map_status(STATUS, found, self.name), x)
        y = None
        if found and sol.y is not None:
            zb = np.zeros(self.n) if sol.z_box is None else np.asarray(sol.z_box, float)
            y = np.concatenate([np.asarray(sol.y, float), zb[self.pat.bounded]])
        iters = 0
        extras = getattr(sol, "extras", {}) or {}
        info = extras.get("info")
        if info is not None and hasattr(info, "iter"):
            iters = int(info.iter)
        return QpResult(x if found else None, y, status, iters, native, t2 - t1, t1 - t0)
