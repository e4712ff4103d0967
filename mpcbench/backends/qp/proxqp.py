"""ProxQP (proxsuite 0.8, sparse), native and persistent: ``init`` once, ``update`` each solve.

Warm start: primal and duals (``initial_guess = "warm_start"``). Native options are the
attributes of ProxQP's own ``Settings`` (read from the installed solver, `native_schema`),
plus two of the adapter's: ``update_preconditioner`` and ``initial_guess`` (below).
"""

from __future__ import annotations

import time
from functools import lru_cache

import numpy as np

from mpcbench.backends.base import map_status
from mpcbench.backends.options import Option, from_settings
from mpcbench.backends.qp.base import QpAdapter, QpResult, exception_result, finite_status, infeasible_bounds

NAME = "proxqp"

# ProxQP stops at absolute residuals <= eps_abs, so its step leaves |Aeq x - beq| ~ eps_abs: fine for
# RTI, but a converged SQP needs it below |g| near the solution (sqp-proxqp.toml: 1e-10, see there).
DEFAULTS = {
    "eps_abs": 1e-6,
    "eps_rel": 0.0,
    "max_iter": 10000,
    "max_iter_in": 1500,
    "check_duality_gap": True,
    "eps_duality_gap_abs": 1e-6,
    "eps_duality_gap_rel": 0.0,
    # ProxQP's own 1e-4 certificates: at 1e-8 an infeasible QP ran 1.2 s to max_iter instead of
    # being declared infeasible in 9 iterations (0.5 ms)
    "eps_primal_inf": 1e-4,
    "eps_dual_inf": 1e-4,
    "verbose": False,
    "compute_timings": False,
    # "first": equilibrate on the first real QP's values, then keep (true: every update, 0.3 ms each)
    "update_preconditioner": "first",
    "initial_guess": "warm_start",
}
TIGHT = {"eps_abs": 1e-10, "eps_rel": 0.0, "eps_duality_gap_abs": 1e-10, "check_duality_gap": True}

# adapter's initial_guess -> proxsuite.proxqp.InitialGuess member. "warm_start": the caller's
# (x, y, z) from `solve(warm=...)`; the others ignore it.
INITIAL_GUESS = {
    "warm_start": "WARM_START",
    "equality_constrained": "EQUALITY_CONSTRAINED_INITIAL_GUESS",
    "none": "NO_INITIAL_GUESS",
    "previous_result": "WARM_START_WITH_PREVIOUS_RESULT",
}
UPDATE_PRECONDITIONER = ("first", True, False)

STATUS = {
    "PROXQP_SOLVED": "optimal",
    "PROXQP_MAX_ITER_REACHED": "max_iter",
    "PROXQP_PRIMAL_INFEASIBLE": "infeasible",
    "PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE": "infeasible",
    "PROXQP_DUAL_INFEASIBLE": "numerical_error",
    "PROXQP_NOT_RUN": "numerical_error",
}


@lru_cache(maxsize=None)
def _native_schema() -> dict[str, Option]:
    """ProxQP's ``Settings`` attributes, with the adapter's ``initial_guess``/``update_preconditioner``."""
    import proxsuite

    schema = from_settings(proxsuite.proxqp.sparse.QP(1, 0, 0).settings)
    schema["initial_guess"] = Option("str", choices=tuple(INITIAL_GUESS))
    schema["update_preconditioner"] = Option("any", choices=UPDATE_PRECONDITIONER)
    return schema


class Adapter(QpAdapter):
    """ProxQP 0.8 sparse: ``init`` once with an all-nonzero placeholder of the structural pattern,
    then ``update(g, A, b, l, u)`` with matrices in exactly that pattern each solve."""

    NAME, IMPORT, PIP = NAME, "proxsuite", "proxsuite"
    DEFAULTS, TIGHT, STATUS = DEFAULTS, TIGHT, STATUS

    @classmethod
    def native_schema(cls) -> dict[str, Option]:
        return _native_schema()

    def __init__(self, H, rows, cols, n_eq, bounded, settings=None, structure=None):
        import proxsuite

        super().__init__(H, rows, cols, n_eq, bounded, {**DEFAULTS, **(settings or {})}, structure)
        settings = dict(self.settings)
        up = settings.pop("update_preconditioner")
        if up not in UPDATE_PRECONDITIONER:
            raise ValueError(f"proxqp update_preconditioner must be 'first', true or false, got {up!r}")
        self.update_preconditioner, self._first = up, True
        guess = settings.pop("initial_guess")
        if guess not in INITIAL_GUESS:
            raise ValueError(f"proxqp initial_guess must be one of {sorted(INITIAL_GUESS)}, got {guess!r}")
        self.initial_guess = guess
        self.qp = proxsuite.proxqp.sparse.QP(self.n, n_eq, self.nb)
        for key, value in settings.items():
            setattr(self.qp.settings, key, value)
        self._ig = getattr(proxsuite.proxqp.InitialGuess, INITIAL_GUESS[guess])
        self.qp.settings.initial_guess = self._ig
        A0 = self.pat.eq_matrix(np.ones(self.pat.nnz_eq))
        self.A = A0.copy()
        self.C = self.pat.E.tocsc()
        t0 = time.perf_counter()
        self.qp.init(self.H, np.zeros(self.n), A0, np.zeros(n_eq), self.C, -np.ones(self.nb), np.ones(self.nb))
        self.setup_s = time.perf_counter() - t0

    def _assemble_A(self, data):
        return self._stacked_eq(data)

    def solve(self, q, Aeq_values, beq, lb, ub, warm=None):
        t0 = time.perf_counter()
        if np.any(lb > ub):
            return infeasible_bounds(lb, ub, t0, NAME)
        A = self.A  # the set-up pattern, values written in place (no scipy.sparse construction per solve)
        np.take(Aeq_values, self.pat.perm_eq, out=A.data)
        q = np.asarray(q, float)
        beq, lb, ub = (np.ascontiguousarray(v, dtype=float) for v in (beq, lb, ub))
        upd = self._first if self.update_preconditioner == "first" else self.update_preconditioner
        self._first = False
        self.qp.update(g=q, A=A, b=beq, l=lb, u=ub, update_preconditioner=bool(upd))
        self._last = {"P": self.H, "q": q, "Ax": A.data, "beq": beq, "lb": lb, "ub": ub}  # references (`last_qp`)
        use_warm = self.initial_guess == "warm_start"
        if use_warm:
            if warm is None:
                x0, y0, z0 = np.zeros(self.n), np.zeros(self.n_eq), np.zeros(self.nb)
            else:
                x0, y0, z0 = warm[0], warm[1][: self.n_eq], warm[1][self.n_eq :]
        t1 = time.perf_counter()
        try:
            if use_warm:
                self.qp.solve(x0, y0, z0)  # (sets settings.initial_guess = WARM_START itself)
            else:
                self.qp.settings.initial_guess = self._ig
                self.qp.solve()
        except Exception as exc:
            return exception_result(exc, t1, t0)
        t2 = time.perf_counter()
        res = self.qp.results
        native = res.info.status.name
        x = np.array(res.x, copy=True)
        y = np.concatenate([np.asarray(res.y), np.asarray(res.z)])
        status = finite_status(map_status(STATUS, native, NAME), x, y)
        return QpResult(
            x,
            y,
            status,
            int(res.info.iter),
            native,
            t2 - t1,
            t1 - t0,
            {"pri_res": float(res.info.pri_res), "dua_res": float(res.info.dua_res)},
        )
