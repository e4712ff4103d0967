"""Persistent QP adapters for the SQP backend: one class per QP solver, one tiny interface.

Every adapter solves the linearised QP of the shared OCP in its *scaled* variables::

    min 1/2 x' H x + q' x   s.t.   Aeq x = beq,   lb <= x[bounded] <= ub

``H`` (csc, constant) and the structural pattern of ``Aeq`` (``rows``, ``cols`` in CasADi's
column-major nonzero order) are fixed at set-up; each `solve` passes new *values* only:
``Aeq_values`` in that same order, ``q``, ``beq``, ``lb``, ``ub`` (lengths ``n_bounded``,
finite). The persistent adapters (OSQP, ProxQP, Clarabel) set their solver up once and
update values in exactly the set-up pattern; the permutation from CasADi's order to each
solver's storage order is computed once (`_Pattern`). The ``qpsolvers`` route is stateless:
it builds a new solver every call (kept as the broad route, reported separately).

Dual convention for every adapter (OSQP's): ``H x + q + Aeq' y_eq + E' y_b = 0`` with
``y_b > 0`` at an active upper bound and ``< 0`` at an active lower bound; ``QpResult.y`` is
``[y_eq, y_b]``. Native statuses map to the common ones (`base.STATUSES`) through each
module-level ``*_STATUS`` table; an unknown one is ``numerical_error`` with a warning.

For tests, every adapter keeps copies of the arrays it last handed its solver;
``assembled()`` turns them into matrices (``P``, ``q``, ``A``, ``l``, ``u`` or Clarabel's ``b``),
built lazily so the hot path pays only for the copies.
"""
from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from mpcbench.backends.base import map_status

# ---- defaults: every tolerance explicit, scaled units --------------------------------------------
OSQP_DEFAULTS = {
    "eps_abs": 1e-6, "eps_rel": 0.0, "eps_prim_inf": 1e-7, "eps_dual_inf": 1e-7, "max_iter": 10000,
    "polishing": True, "polish_refine_iter": 3, "check_termination": 25, "check_dualgap": True,
    "scaling": 10, "adaptive_rho": True, "rho": 0.1, "sigma": 1e-6, "alpha": 1.6, "warm_starting": True,
    "time_limit": 0.0, "verbose": False,
}
# ProxQP stops at absolute residuals <= eps_abs, so its step leaves |Aeq x - beq| ~ eps_abs: fine for
# RTI, but a converged SQP needs it below |g| near the solution (sqp-proxqp.toml: 1e-10, see there).
PROXQP_DEFAULTS = {
    "eps_abs": 1e-6, "eps_rel": 0.0, "max_iter": 10000, "max_iter_in": 1500, "check_duality_gap": True,
    "eps_duality_gap_abs": 1e-6, "eps_duality_gap_rel": 0.0,
    # ProxQP's own 1e-4 certificates: at 1e-8 an infeasible QP ran 1.2 s to max_iter instead of
    # being declared infeasible in 9 iterations (0.5 ms)
    "eps_primal_inf": 1e-4, "eps_dual_inf": 1e-4, "verbose": False, "compute_timings": False,
    # "first": equilibrate on the first real QP's values, then keep (true: every update, 0.3 ms each)
    "update_preconditioner": "first",
    "initial_guess": "warm_start",
}
# adapter's initial_guess -> proxsuite.proxqp.InitialGuess member. "warm_start": the caller's
# (x, y, z) from `solve(warm=...)`; the others ignore it.
PROXQP_INITIAL_GUESS = {
    "warm_start": "WARM_START", "equality_constrained": "EQUALITY_CONSTRAINED_INITIAL_GUESS",
    "none": "NO_INITIAL_GUESS", "previous_result": "WARM_START_WITH_PREVIOUS_RESULT",
}
# Clarabel at 1e-7, not 1e-6: an interior point's gap of 1e-6 left u 1.1e-5 (scaled) from the
# exact QP solution on a saturated circle-2 first step; 1e-7 gives 1.1e-7 for one more iteration.
CLARABEL_DEFAULTS = {
    "tol_feas": 1e-7, "tol_gap_abs": 1e-7, "tol_gap_rel": 0.0, "tol_infeas_abs": 1e-8, "tol_infeas_rel": 1e-8,
    "tol_ktratio": 1e-7, "max_iter": 200, "time_limit": float("inf"), "presolve_enable": False,
    "input_sparse_dropzeros": False, "equilibrate_enable": True, "verbose": False,
}
QPSOLVERS_DEFAULTS = {   # per qpsolvers solver name; anything else passes only what the preset gives
    "osqp": {"eps_abs": 1e-6, "eps_rel": 0.0, "max_iter": 10000, "polishing": True, "verbose": False},
    "proxqp": {"eps_abs": 1e-6, "eps_rel": 0.0, "max_iter": 10000, "check_duality_gap": True,
               "eps_duality_gap_abs": 1e-6, "eps_duality_gap_rel": 0.0, "verbose": False},
    "clarabel": {"tol_feas": 1e-7, "tol_gap_abs": 1e-7, "tol_gap_rel": 0.0, "tol_ktratio": 1e-7, "max_iter": 200,
                 "verbose": False},
    "daqp": {"primal_tol": 1e-6, "dual_tol": 1e-6, "iter_limit": 10000},
    "highs": {"primal_feasibility_tolerance": 1e-6, "dual_feasibility_tolerance": 1e-6},
    "scs": {"eps_abs": 1e-6, "eps_rel": 0.0, "max_iters": 100000, "verbose": False},
}

# ---- native status tables ------------------------------------------------------------------------
OSQP_STATUS = {
    "solved": "optimal", "solved inaccurate": "inaccurate", "primal infeasible": "infeasible",
    "primal infeasible inaccurate": "infeasible", "dual infeasible": "numerical_error",
    "dual infeasible inaccurate": "numerical_error", "maximum iterations reached": "max_iter",
    "run time limit reached": "time_limit", "problem non convex": "numerical_error",
    "interrupted": "exception", "unsolved": "numerical_error",
}
PROXQP_STATUS = {
    "PROXQP_SOLVED": "optimal", "PROXQP_MAX_ITER_REACHED": "max_iter", "PROXQP_PRIMAL_INFEASIBLE": "infeasible",
    "PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE": "infeasible", "PROXQP_DUAL_INFEASIBLE": "numerical_error",
    "PROXQP_NOT_RUN": "numerical_error",
}
CLARABEL_STATUS = {
    "Solved": "optimal", "AlmostSolved": "inaccurate", "PrimalInfeasible": "infeasible",
    "AlmostPrimalInfeasible": "infeasible", "DualInfeasible": "numerical_error",
    "AlmostDualInfeasible": "numerical_error", "MaxIterations": "max_iter", "MaxTime": "time_limit",
    "NumericalError": "numerical_error", "InsufficientProgress": "inaccurate",
    "CallbackTerminated": "exception", "Unsolved": "numerical_error",
}
QPSOLVERS_STATUS = {True: "optimal", False: "numerical_error"}   # qpsolvers only says found / not found:
# a not-found QP (infeasible included) is the documented failure status numerical_error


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


class _Pattern:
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
        self.full[: self.nnz_eq] = Aeq_values
        return self.full[self.perm]

    def matrix(self, data):
        return sp.csc_matrix((data, self.indices, self.indptr), shape=self.shape)

    def eq_matrix(self, Aeq_values):
        return sp.csc_matrix((np.asarray(Aeq_values, float)[self.perm_eq], self.eq_indices, self.eq_indptr),
                             shape=(self.n_eq, self.n))


def _infeasible_bounds(lb, ub, t0, name):
    bad = np.flatnonzero(np.asarray(lb) > np.asarray(ub))
    return QpResult(None, None, "infeasible", 0, f"{name}: lb > ub at {len(bad)} bound(s), not passed to the solver",
                    0.0, time.perf_counter() - t0)


class QpAdapter:
    """Interface: set up once in ``__init__``, then `solve` with new values each call."""

    name = ""
    persistent = True

    def __init__(self, H, rows, cols, n_eq, bounded, settings: dict | None = None):
        self.H = sp.csc_matrix(H)
        self.n = self.H.shape[0]
        self.pat = _Pattern(self.n, rows, cols, n_eq, bounded)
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
        raise NotImplementedError

    def describe(self) -> dict:
        return {"qp_solver": self.name, "persistent": self.persistent, "native": dict(self.settings)}


# ---- OSQP -------------------------------------------------------------------------------------------
class OsqpAdapter(QpAdapter):
    """OSQP 1.x: ``setup`` once with the structural pattern, ``update(q, l, u, Ax)`` each solve."""

    name = "osqp"

    def __init__(self, H, rows, cols, n_eq, bounded, settings=None):
        import osqp
        super().__init__(H, rows, cols, n_eq, bounded, {**OSQP_DEFAULTS, **(settings or {})})
        if self.settings.get("time_limit", 0.0) in (0, 0.0, None):
            self.settings["time_limit"] = 1e10          # OSQP's "no limit"
        self.P = sp.triu(self.H, format="csc")
        m = n_eq + self.nb
        data0 = self.pat.data(np.ones(self.pat.nnz_eq))   # ones: structure only, values come per solve
        A0 = self.pat.matrix(data0)
        self.solver = osqp.OSQP()
        t0 = time.perf_counter()
        self.solver.setup(self.P, np.zeros(self.n), A0, -np.ones(m), np.ones(m), **self.settings)
        self.setup_s = time.perf_counter() - t0
        self.l, self.u = np.zeros(m), np.zeros(m)

    def solve(self, q, Aeq_values, beq, lb, ub, warm=None):
        t0 = time.perf_counter()
        if np.any(lb > ub):
            return _infeasible_bounds(lb, ub, t0, "osqp")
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
        self.last = {"P": self.P, "q": q.copy(), "Ax": Ax.copy(), "l": self.l.copy(), "u": self.u.copy()}
        t1 = time.perf_counter()
        try:
            r = self.solver.solve(raise_error=False)
        except Exception as exc:   # never let a solver exception escape
            return QpResult(None, None, "exception", 0, f"{type(exc).__name__}: {exc}"[:200],
                            time.perf_counter() - t1, t1 - t0)
        t2 = time.perf_counter()
        native = r.info.status
        status = map_status(OSQP_STATUS, native, "osqp")
        x, y = np.array(r.x, copy=True), np.array(r.y, copy=True)
        if status in ("optimal", "inaccurate") and not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            status = "numerical_error"
        return QpResult(x, y, status, int(r.info.iter), native, t2 - t1, t1 - t0,
                        {"polish": int(r.info.status_polish), "solver_s": float(r.info.run_time)})


# ---- ProxQP -----------------------------------------------------------------------------------------
class ProxqpAdapter(QpAdapter):
    """ProxQP 0.8 sparse: ``init`` once with an all-nonzero placeholder of the structural pattern,
    then ``update(g, A, b, l, u)`` with matrices in exactly that pattern each solve."""

    name = "proxqp"

    def __init__(self, H, rows, cols, n_eq, bounded, settings=None):
        import proxsuite
        super().__init__(H, rows, cols, n_eq, bounded, {**PROXQP_DEFAULTS, **(settings or {})})
        self._px = proxsuite.proxqp
        s = dict(self.settings)
        up = s.pop("update_preconditioner")
        if up not in ("first", True, False):
            raise ValueError(f"proxqp update_preconditioner must be 'first', true or false, got {up!r}")
        self.update_preconditioner, self._first = up, True
        ig = s.pop("initial_guess")
        if ig not in PROXQP_INITIAL_GUESS:
            raise ValueError(f"proxqp initial_guess must be one of {sorted(PROXQP_INITIAL_GUESS)}, got {ig!r}")
        self.initial_guess = ig
        self.qp = proxsuite.proxqp.sparse.QP(self.n, n_eq, self.nb)
        for k, v in s.items():
            setattr(self.qp.settings, k, v)
        self._ig = getattr(proxsuite.proxqp.InitialGuess, PROXQP_INITIAL_GUESS[ig])
        self.qp.settings.initial_guess = self._ig
        A0 = self.pat.eq_matrix(np.ones(self.pat.nnz_eq))
        self.C = self.pat.E.tocsc()
        t0 = time.perf_counter()
        self.qp.init(self.H, np.zeros(self.n), A0, np.zeros(n_eq), self.C, -np.ones(self.nb), np.ones(self.nb))
        self.setup_s = time.perf_counter() - t0

    def _assemble_A(self, data):
        Ae = sp.csc_matrix((data, self.pat.eq_indices, self.pat.eq_indptr), shape=(self.n_eq, self.n))
        return sp.vstack([Ae, self.C], format="csc")

    def solve(self, q, Aeq_values, beq, lb, ub, warm=None):
        t0 = time.perf_counter()
        if np.any(lb > ub):
            return _infeasible_bounds(lb, ub, t0, "proxqp")
        A = self.pat.eq_matrix(Aeq_values)
        q = np.asarray(q, float)
        beq, lb, ub = (np.ascontiguousarray(v, dtype=float) for v in (beq, lb, ub))
        upd = self._first if self.update_preconditioner == "first" else self.update_preconditioner
        self._first = False
        self.qp.update(g=q, A=A, b=beq, l=lb, u=ub, update_preconditioner=bool(upd))
        self.last = {"P": self.H, "q": q.copy(), "Ax": A.data.copy(), "l": np.concatenate([beq, lb]),
                     "u": np.concatenate([beq, ub])}
        use_warm = self.initial_guess == "warm_start"
        if use_warm:
            if warm is None:
                x0, y0, z0 = np.zeros(self.n), np.zeros(self.n_eq), np.zeros(self.nb)
            else:
                x0, y0, z0 = warm[0], warm[1][: self.n_eq], warm[1][self.n_eq:]
        t1 = time.perf_counter()
        try:
            if use_warm:
                self.qp.solve(x0, y0, z0)   # (sets settings.initial_guess = WARM_START itself)
            else:
                self.qp.settings.initial_guess = self._ig
                self.qp.solve()
        except Exception as exc:
            return QpResult(None, None, "exception", 0, f"{type(exc).__name__}: {exc}"[:200],
                            time.perf_counter() - t1, t1 - t0)
        t2 = time.perf_counter()
        res = self.qp.results
        native = res.info.status.name
        status = map_status(PROXQP_STATUS, native, "proxqp")
        x = np.array(res.x, copy=True)
        y = np.concatenate([np.asarray(res.y), np.asarray(res.z)])
        if status in ("optimal", "inaccurate") and not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            status = "numerical_error"
        return QpResult(x, y, status, int(res.info.iter), native, t2 - t1, t1 - t0,
                        {"pri_res": float(res.info.pri_res), "dua_res": float(res.info.dua_res)})


# ---- Clarabel ---------------------------------------------------------------------------------------
class ClarabelAdapter(QpAdapter):
    """Clarabel 0.11: ``A = [Aeq; E; -E]``, cones ``[Zero(n_eq), Nonneg(nb), Nonneg(nb)]`` (no
    infinities). Built once with presolve and zero-dropping off, then ``update(q, A, b)``;
    if the installed version refuses data updates it rebuilds and says so in ``describe()``."""

    name = "clarabel"

    def __init__(self, H, rows, cols, n_eq, bounded, settings=None):
        import clarabel
        super().__init__(H, rows, cols, n_eq, bounded, {**CLARABEL_DEFAULTS, **(settings or {})})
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
        st = clarabel.DefaultSettings()
        for k, v in self.settings.items():
            setattr(st, k, v)
        self.cl_settings = st
        self.b = np.zeros(n_eq + 2 * nb)
        t0 = time.perf_counter()
        self.solver = clarabel.DefaultSolver(self.P, np.zeros(n), self._A(self.full[self.perm]),
                                             np.concatenate([np.zeros(n_eq), np.ones(2 * nb)]), self.cones, st)
        self.setup_s = time.perf_counter() - t0
        self.update_path = "update" if self.solver.is_data_update_allowed() else "rebuild"
        if self.update_path == "rebuild":
            warnings.warn("clarabel: data updates not allowed with these settings; rebuilding every solve",
                          stacklevel=2)

    def _A(self, data):
        return sp.csc_matrix((data, self.indices, self.indptr), shape=self.shape)

    def describe(self):
        return {**super().describe(), "update_path": self.update_path}

    def _assemble_A(self, data):
        return self._A(data)

    def solve(self, q, Aeq_values, beq, lb, ub, warm=None):
        t0 = time.perf_counter()
        if np.any(lb > ub):
            return _infeasible_bounds(lb, ub, t0, "clarabel")
        n_eq, nb = self.n_eq, self.nb
        self.full[: self.nnz_eq] = Aeq_values
        Ax = self.full[self.perm]
        self.b[:n_eq] = beq
        self.b[n_eq:n_eq + nb] = ub
        self.b[n_eq + nb:] = -np.asarray(lb)
        q = np.asarray(q, float)
        if self.update_path == "update":
            self.solver.update(q=q, A=Ax, b=self.b)
        else:
            self.solver = self._cl.DefaultSolver(self.P, q, self._A(Ax), self.b, self.cones, self.cl_settings)
        self.last = {"P": self.P, "q": q.copy(), "Ax": Ax.copy(), "b": self.b.copy(), "cones": (n_eq, nb, nb)}
        t1 = time.perf_counter()
        try:
            sol = self.solver.solve()
        except Exception as exc:
            return QpResult(None, None, "exception", 0, f"{type(exc).__name__}: {exc}"[:200],
                            time.perf_counter() - t1, t1 - t0)
        t2 = time.perf_counter()
        native = str(sol.status)
        status = map_status(CLARABEL_STATUS, native, "clarabel")
        x = np.asarray(sol.x, float)
        zz = np.asarray(sol.z, float)
        y = np.concatenate([zz[:n_eq], zz[n_eq:n_eq + nb] - zz[n_eq + nb:]]) if len(zz) else None
        if status in ("optimal", "inaccurate") and not (np.all(np.isfinite(x)) and y is not None
                                                        and np.all(np.isfinite(y))):
            status = "numerical_error"
        return QpResult(x, y, status, int(sol.iterations), native, t2 - t1, t1 - t0,
                        {"solver_s": float(sol.solve_time)})


# ---- qpsolvers (stateless) --------------------------------------------------------------------------
class QpsolversAdapter(QpAdapter):
    """``qpsolvers.solve_problem`` with a new solver every call; warm start = primal ``initvals``."""

    persistent = False

    def __init__(self, H, rows, cols, n_eq, bounded, settings=None, solver="osqp"):
        import qpsolvers
        base = QPSOLVERS_DEFAULTS.get(solver, {})
        super().__init__(H, rows, cols, n_eq, bounded, {**base, **(settings or {})})
        self.name = f"qpsolvers:{solver}"
        self.solver_name = solver
        self._qps = qpsolvers
        self.lbf, self.ubf = np.full(self.n, -np.inf), np.full(self.n, np.inf)

    def _assemble_A(self, data):
        Ae = sp.csc_matrix((data, self.pat.eq_indices, self.pat.eq_indptr), shape=(self.n_eq, self.n))
        return sp.vstack([Ae, self.pat.E], format="csc")

    def solve(self, q, Aeq_values, beq, lb, ub, warm=None):
        t0 = time.perf_counter()
        if np.any(lb > ub):
            return _infeasible_bounds(lb, ub, t0, self.name)
        A = self.pat.eq_matrix(Aeq_values)
        self.lbf[self.pat.bounded], self.ubf[self.pat.bounded] = lb, ub
        q = np.asarray(q, float)
        prob = self._qps.Problem(self.H, q, None, None, A, np.asarray(beq, float), self.lbf.copy(), self.ubf.copy())
        self.last = {"P": self.H, "q": q.copy(), "Ax": A.data.copy(), "l": np.concatenate([beq, lb]),
                     "u": np.concatenate([beq, ub])}
        t1 = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                sol = self._qps.solve_problem(prob, solver=self.solver_name,
                                              initvals=None if warm is None else warm[0], **self.settings)
        except Exception as exc:
            return QpResult(None, None, "exception", 0, f"{type(exc).__name__}: {exc}"[:200],
                            time.perf_counter() - t1, t1 - t0)
        t2 = time.perf_counter()
        found = bool(sol.found) if sol.found is not None else False
        status = map_status(QPSOLVERS_STATUS, found, self.name)
        native = f"found={sol.found}"
        x = None if sol.x is None else np.asarray(sol.x, float)
        y = None
        if found and sol.y is not None:
            zb = np.zeros(self.n) if sol.z_box is None else np.asarray(sol.z_box, float)
            y = np.concatenate([np.asarray(sol.y, float), zb[self.pat.bounded]])
        if found and (x is None or not np.all(np.isfinite(x))):
            status = "numerical_error"
        iters = 0
        extras = getattr(sol, "extras", {}) or {}
        info = extras.get("info")
        if info is not None and hasattr(info, "iter"):
            iters = int(info.iter)
        return QpResult(x if found else None, y, status, iters, native, t2 - t1, t1 - t0)


NATIVE_ADAPTERS = {"osqp": OsqpAdapter, "proxqp": ProxqpAdapter, "clarabel": ClarabelAdapter}


def make_adapter(qp_solver: str, route: str, H, rows, cols, n_eq, bounded, settings=None) -> QpAdapter:
    """Adapter for ``qp_solver`` through ``route`` ("native" | "qpsolvers")."""
    if route == "native":
        if qp_solver not in NATIVE_ADAPTERS:
            raise ValueError(f"no native adapter for {qp_solver!r} (native: {sorted(NATIVE_ADAPTERS)}; "
                             f"use route = \"qpsolvers\" for others)")
        return NATIVE_ADAPTERS[qp_solver](H, rows, cols, n_eq, bounded, settings)
    if route == "qpsolvers":
        return QpsolversAdapter(H, rows, cols, n_eq, bounded, settings, solver=qp_solver)
    raise ValueError(f"route must be 'native' or 'qpsolvers', got {route!r}")
