"""Prototype: the same Gauss-Newton SQP / RTI as `sqp.Sqp`, its QP written once in cvxpy.

The QP (scaled variables, see `mpcbench.ocp.nlp`) is one DPP-parametrised ``cp.Problem``
built at set-up (``enforce_dpp=True``): parameters are the gradient, ``g``, the bounds and
``Jg`` as a *sparse* parameter in CasADi's structural pattern (``Parameter(sparsity=...)``,
cvxpy >= 1.6), so only values change and cvxpy reuses its cached parameter-to-data map (no
recompilation; a test proves it). The cost Hessian is constant and diagonal in scaled
variables, so ``1/2 dz' H dz = 1/2 sum_squares(sqrt(diag H) * dz)`` (design notes: not
``quad_form``, which recompiled every solve in cvxpy 1.9.3). Every solver option is passed
explicitly as a solve keyword (cvxpy otherwise sets OSQP's eps to 1e-5).

Options: ``qp_solver`` ("OSQP" | "CLARABEL"), ``mode`` ("sqp" | "rti"), and the SQP
options of `sqp.Sqp` (same loop, same line search). ``route`` is fixed to "cvxpy".
``[native]`` is passed as solve keywords to the QP solver and checked against that solver's
own settings (`mpcbench.backends.qp.osqp.native_schema`, `...clarabel.native_schema`).
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from mpcbench.backends.base import USABLE, SolverPreset, imports_available, map_status
from mpcbench.backends.options import Option
from mpcbench.backends.qp import NATIVE as QP_ADAPTERS
from mpcbench.backends.qp.base import QpAdapter, QpResult, exception_result, finite_status, infeasible_bounds
from mpcbench.backends.sqp import DEFAULT_OPTIONS as SQP_OPTIONS
from mpcbench.backends.sqp import OPTIONS as SQP_SCHEMA
from mpcbench.backends.sqp import Sqp


CVXPY_STATUS = {
    "optimal": "optimal",
    "optimal_inaccurate": "inaccurate",
    "infeasible": "infeasible",
    "infeasible_inaccurate": "infeasible",
    "unbounded": "numerical_error",
    "unbounded_inaccurate": "numerical_error",
    "user_limit": "max_iter",
    "infeasible_or_unbounded": "infeasible",
    "solver_error": "numerical_error",
}
NATIVE_DEFAULTS = {
    "OSQP": {
        "eps_abs": 1e-6,
        "eps_rel": 0.0,
        "eps_prim_inf": 1e-7,
        "eps_dual_inf": 1e-7,
        "max_iter": 10000,
        "polishing": True,
        "polish_refine_iter": 3,
        "check_dualgap": True,
        "scaling": 10,
        "adaptive_rho": True,
        "rho": 0.1,
        "sigma": 1e-6,
        "alpha": 1.6,
        "verbose": False,
    },
    "CLARABEL": {
        "tol_feas": 1e-7,
        "tol_gap_abs": 1e-7,
        "tol_gap_rel": 0.0,
        "tol_ktratio": 1e-7,
        "tol_infeas_abs": 1e-8,
        "tol_infeas_rel": 1e-8,
        "max_iter": 200,
        "verbose": False,
    },
}


class CvxpyAdapter(QpAdapter):
    """The linearised QP as one DPP ``cp.Problem``; values in, ``prob.solve(warm_start=True)``."""

    NAME, IMPORT, PIP, STATUS = "cvxpy", "cvxpy", "cvxpy", CVXPY_STATUS
    persistent = True

    def __init__(self, H, rows, cols, n_eq, bounded, settings=None, solver="OSQP", structure=None):
        import cvxpy as cp  # imported here: cvxpy takes seconds to import, and only this backend needs it
        import scipy.sparse as sp

        if solver not in NATIVE_DEFAULTS:
            raise ValueError(f"cvxpy qp_solver must be one of {sorted(NATIVE_DEFAULTS)}, got {solver!r}")
        super().__init__(H, rows, cols, n_eq, bounded, {**NATIVE_DEFAULTS[solver], **(settings or {})}, structure)
        self.name, self.solver = f"cvxpy:{solver}", solver
        Hd = self.H.toarray()
        if np.count_nonzero(Hd - np.diag(np.diag(Hd))) or np.any(np.diag(Hd) < 0):
            raise ValueError("cvxpy backend expects a diagonal PSD cost Hessian in scaled variables")
        self.rows, self.cols = np.asarray(rows, int), np.asarray(cols, int)
        self._sp, self._cp = sp, cp
        n, nb = self.n, self.nb
        self.dz = cp.Variable(n, name="dz")
        self.q = cp.Parameter(n, name="grad")
        self.beq = cp.Parameter(n_eq, name="minus_g")
        self.lb, self.ub = cp.Parameter(nb, name="lb"), cp.Parameter(nb, name="ub")
        self.Jg = cp.Parameter((n_eq, n), name="Jg", sparsity=(self.rows, self.cols))
        sqrt_h = np.sqrt(np.diag(Hd))
        obj = 0.5 * cp.sum_squares(cp.multiply(sqrt_h, self.dz)) + self.q @ self.dz
        idx = np.asarray(bounded, int)
        self.cons = [self.Jg @ self.dz == self.beq, self.dz[idx] >= self.lb, self.dz[idx] <= self.ub]
        self.prob = cp.Problem(cp.Minimize(obj), self.cons)
        if not self.prob.is_dpp():
            raise RuntimeError("cvxpy QP is not DPP: it would recompile every solve")
        self.compilations = 0

    def _assemble_A(self, data):
        Ae = self._sp.csc_matrix((data, (self.rows, self.cols)), shape=(self.n_eq, self.n))
        return self._sp.vstack([Ae, self.pat.E], format="csc")

    def solve(self, q, Aeq_values, beq, lb, ub, warm=None):
        t0 = time.perf_counter()
        if np.any(lb > ub):
            return infeasible_bounds(lb, ub, t0, self.name)
        self.q.value = np.asarray(q, float)
        self.beq.value = np.asarray(beq, float)
        self.lb.value, self.ub.value = np.asarray(lb, float), np.asarray(ub, float)
        Av = np.asarray(Aeq_values, float)
        self.Jg.value_sparse = self._sp.coo_array((Av, (self.rows, self.cols)), shape=(self.n_eq, self.n))
        self._last = {"P": self.H, "q": self.q.value, "Ax": Av, "beq": beq, "lb": lb, "ub": ub}  # references
        t1 = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                self.prob.solve(solver=self.solver, warm_start=True, **self.settings)
        except self._cp.error.SolverError as exc:
            return QpResult(
                None, None, "numerical_error", 0, f"SolverError: {exc}"[:200], time.perf_counter() - t1, t1 - t0
            )
        except Exception as exc:
            return exception_result(exc, t1, t0)
        t2 = time.perf_counter()
        native = str(self.prob.status)
        status = map_status(CVXPY_STATUS, native, self.name)
        x = None if self.dz.value is None else np.array(self.dz.value, float)
        y = None
        if status in USABLE:
            # cvxpy's equality dual has OSQP's sign (checked against OSQP on a saturated QP)
            y_eq = np.asarray(self.cons[0].dual_value, float)
            y_b = np.asarray(self.cons[2].dual_value, float) - np.asarray(self.cons[1].dual_value, float)
            y = np.concatenate([y_eq, y_b])
            status = finite_status(status, x)
        stats = self.prob.solver_stats
        return QpResult(
            x,
            y,
            status,
            int(stats.num_iters or 0),
            native,
            t2 - t1,
            t1 - t0,
            {"compilation_s": self.prob.compilation_time, "solver_s": stats.solve_time},
        )


class CvxpyQp(Sqp):
    """SQP / RTI whose QP is the cvxpy prototype (`CvxpyAdapter`)."""

    name = "cvxpy"

    OPTIONS = {
        **SQP_SCHEMA,
        "qp_solver": Option("str", choices=tuple(NATIVE_DEFAULTS)),
        "route": Option("str", choices=("cvxpy",)),
    }

    @classmethod
    def _qp_solver(cls, preset: SolverPreset) -> str:
        return {**SQP_OPTIONS, "qp_solver": "OSQP", **preset.options}["qp_solver"]

    @classmethod
    def requires(cls, preset: SolverPreset) -> tuple[tuple[str, str], ...]:
        return (("cvxpy", "'mpcbench[cvxpy]'"),)

    @classmethod
    def available(cls, preset: SolverPreset) -> tuple[bool, str | None]:
        ok, why = imports_available(cls.requires(preset))
        if not ok:
            return ok, why
        import cvxpy

        qp = cls._qp_solver(preset)
        if qp not in NATIVE_DEFAULTS:
            return False, f"cvxpy qp_solver must be one of {sorted(NATIVE_DEFAULTS)}, got {qp!r}"
        if qp not in cvxpy.installed_solvers():
            return False, f"cvxpy does not find {qp} (installed: {cvxpy.installed_solvers()}); pip install {qp.lower()}"
        return True, None

    @classmethod
    def preset_problems(cls, preset: SolverPreset) -> list[tuple[str, str, object]]:
        return super(Sqp, cls).preset_problems(preset)  # the Backend rule: no native/qpsolvers routes here

    @classmethod
    def native_schema(cls, preset: SolverPreset):
        adapter = QP_ADAPTERS.get(cls._qp_solver(preset).lower())
        if adapter is None or not cls.available(preset)[0]:
            return None
        return adapter.native_schema()

    def __init__(self, ocp, preset: SolverPreset):
        opts = {"qp_solver": "OSQP", **preset.options}
        if opts.get("route", "cvxpy") != "cvxpy":
            raise ValueError(f"preset {preset.name!r}: the cvxpy backend has route 'cvxpy' only")
        opts["route"] = "cvxpy"
        preset = SolverPreset(preset.name, preset.backend, preset.description, opts, preset.native, preset.source)
        super().__init__(ocp, preset)

    def _make_adapter(self):
        ocp = self.ocp
        return CvxpyAdapter(
            ocp.H,
            ocp.Jg_rows,
            ocp.Jg_cols,
            ocp.ng,
            ocp.bounded,
            dict(self.preset.native),
            solver=self.opts["qp_solver"],
        )

    @staticmethod
    def versions() -> dict:
        import cvxpy

        return {**Sqp.versions(), "cvxpy": cvxpy.__version__}
