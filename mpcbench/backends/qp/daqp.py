"""DAQP (dual active set, dense) on the *condensed* QP: the states eliminated by the stage structure.

The multiple-shooting QP's equalities are ``D_0 dx_0 = -g_0`` and
``Fx_k dx_k + Fu_k du_k + D_{k+1} dx_{k+1} = -g_{k+1}`` (``D`` diagonal: the OCP's scaled
identity blocks), so ``dx = G du + c`` exactly. With the constant diagonal cost Hessian
``H = diag(h_x, h_u)`` the condensed QP in the ``N nu`` thrust steps is

    min 1/2 du' (G' diag(h_x) G + diag(h_u)) du + (G' (h_x c + q_x) + q_u)' du
    s.t. lb_u <= du <= ub_u (simple bounds),  lb_x - c_b <= G_b du <= ub_x - c_b (bounded states)

solved by DAQP (exact active set, cold start each solve; ``primal_tol`` its feasibility
tolerance). The full ``dz`` and every multiplier are recovered: bound multipliers are DAQP's
(same constraints, OSQP's sign convention: > 0 at an upper bound), the equality multipliers
``y_eq`` by the backward recursion of the full QP's stationarity in the states. The
condensing and the recovery are two CasADi Functions on the fixed pattern (dense blocks),
generated to C and cached like the model's (`mpcbench.codegen`; interpreted, and recorded in
``describe()``, where nothing compiles), called through bound buffers.
The adapter needs the stage structure ``(N, nx, nu)`` (``structure=``) and a diagonal ``H``.
"""
from __future__ import annotations

import inspect
import math
from time import perf_counter
from functools import lru_cache

import numpy as np
import scipy.sparse as sp

from mpcbench.backends.base import USABLE, map_status
from mpcbench.backends.options import Option
from mpcbench.backends.qp.base import QpAdapter, QpResult, exception_result, infeasible_bounds
from mpcbench.codegen import compile_functions

NAME = "daqp"

DEFAULTS = {   # every setting explicit (DAQP 0.11's own defaults, except eps_prox: the condensed H is PD)
    "primal_tol": 1e-6, "dual_tol": 1e-12, "zero_tol": 1e-11, "pivot_tol": 1e-8, "progress_tol": 1e-14,
    "cycle_tol": 10, "iter_limit": 10000, "eps_prox": 0.0, "eta_prox": -1.0, "sing_tol": 3.7e-11,
    "refactor_tol": 1e-9, "time_limit": 0,
}
TIGHT = {"primal_tol": 1e-12}
STATUS = {1: "optimal", 2: "inaccurate", -1: "infeasible", -2: "numerical_error", -3: "numerical_error",
          -4: "max_iter", -5: "numerical_error", -6: "numerical_error", -7: "time_limit"}
NAMES = {1: "EXIT_OPTIMAL", 2: "EXIT_SOFT_OPTIMAL", -1: "EXIT_INFEASIBLE", -2: "EXIT_CYCLE", -3: "EXIT_UNBOUNDED",
         -4: "EXIT_ITERLIMIT", -5: "EXIT_NONCONVEX", -6: "EXIT_OVERDETERMINED_INITIAL", -7: "EXIT_TIMELIMIT"}
_NOT_SETTINGS = {"H", "f", "A", "bupper", "blower", "sense", "break_points", "is_avi", "primal_start", "dual_start",
                 "eq_reduction", "presolve", "fval_bound", "rho_soft", "w_soft", "rel_subopt", "abs_subopt"}


@lru_cache(maxsize=None)
def _native_schema() -> dict[str, Option]:
    """DAQP's numeric settings, read from the installed ``daqp.solve`` signature."""
    import daqp
    schema = {}
    for name, par in inspect.signature(daqp.solve).parameters.items():
        if name in _NOT_SETTINGS or par.default is inspect.Parameter.empty:
            continue
        schema[name] = Option("int" if isinstance(par.default, int) else "real")
    return schema


class Adapter(QpAdapter):
    """Condensed dense QP by DAQP; see the module docstring."""

    NAME, IMPORT, PIP = NAME, "daqp", "daqp"
    DEFAULTS, TIGHT, STATUS = DEFAULTS, TIGHT, STATUS
    needs_structure = True
    warm_starts = False   # cold active set every solve

    @classmethod
    def native_schema(cls) -> dict[str, Option]:
        return _native_schema()

    def __init__(self, H, rows, cols, n_eq, bounded, settings=None, structure=None):
        super().__init__(H, rows, cols, n_eq, bounded, {**DEFAULTS, **(settings or {})}, structure)
        import daqp
        self._solve = daqp.solve
        if structure is None:
            raise ValueError("daqp (condensed) needs the OCP's stage structure (N, nx, nu)")
        N, nx, nu = (int(v) for v in structure)
        self.N, self.nx, self.nu, self.nX = N, nx, nu, (N + 1) * nx
        if self.n != self.nX + N * nu or n_eq != self.nX:
            raise ValueError("daqp (condensed): the QP is not the OCP's multiple-shooting QP")
        Hd = self.H.diagonal()
        if abs(self.H - sp.diags(Hd)).max() > 0:
            raise ValueError("daqp (condensed) needs a diagonal cost Hessian")
        self.hx, self.hu = Hd[:self.nX], Hd[self.nX:]
        b = self.pat.bounded
        self.bx = b[b < self.nX]
        self.bu = b[b >= self.nX] - self.nX
        self.nbx = len(self.bx)
        self.opts = dict(self.settings)
        condense, recover = self._condensing_functions(rows, cols)
        # straight-line SX code (about 1 MB of C with the GP's pattern): -O1 builds it in ~7 s, -O2 took 35 s
        funcs, self.compile = compile_functions(f"daqp-condense-N{N}-nx{nx}-nu{nu}-{len(rows)}", [condense, recover],
                                                optimize="-O1")
        if funcs is not None:
            condense, recover = funcs["daqp_condense"], funcs["daqp_recover"]
        nbu, nb = N * nu, self.nbx + len(self.bu)
        # row-major numpy views of CasADi's column-major dense outputs: store transposes where needed
        self._bind = b = {"Jv": np.zeros(len(rows)), "q": np.zeros(self.n), "beq": np.zeros(n_eq), "lb": np.zeros(nb),
                          "ub": np.zeros(nb), "Hc": np.zeros((nbu, nbu)), "fc": np.zeros(nbu),
                          "A_cm": np.zeros(self.nbx * nbu), "bupper": np.zeros(nbu + self.nbx),
                          "blower": np.zeros(nbu + self.nbx), "G_cm": np.zeros(self.nX * nbu), "c": np.zeros(self.nX),
                          "du": np.zeros(nbu), "lam": np.zeros(nbu + self.nbx), "x": np.zeros(self.n),
                          "y": np.zeros(n_eq + nb)}
        b["A"] = b["A_cm"].reshape(nbu, self.nbx).T       # a view: (nbx, nbu) of CasADi's column-major data
        b["A_c"] = np.zeros((self.nbx, nbu))               # the same, row-major: DAQP's wrapper converts otherwise
        buf, self._condense = condense.buffer()
        for i, k in enumerate(("Jv", "q", "beq", "lb", "ub")):
            buf.set_arg(i, memoryview(b[k]))
        for i, k in enumerate(("Hc", "fc", "A_cm", "bupper", "blower", "G_cm", "c")):
            buf.set_res(i, memoryview(b[k].reshape(-1)))   # Hc symmetric: layout irrelevant
        self._cbuf = buf
        rbuf, self._recover = recover.buffer()
        for i, k in enumerate(("Jv", "q", "G_cm", "c", "du", "lam")):
            rbuf.set_arg(i, memoryview(b[k]))
        rbuf.set_res(0, memoryview(b["x"]))
        rbuf.set_res(1, memoryview(b["y"]))
        self._rbuf = rbuf
        self._solved = False
        self._info = {"condensed_n": N * nu, "condensed_m": self.nbx}   # the same every solve (read only)
        # the arrays `solve` reads its values from: a caller may write into them and pass them back (no copies)
        self.inputs = {k: b[k] for k in ("Jv", "q", "beq", "lb", "ub")}
        self._ones_x, self._ones_y = np.ones(self.n), np.ones(n_eq + nb)

    def _condensing_functions(self, rows, cols):
        """CasADi ``condense(Jv, q, beq, lb, ub) -> (Hc, fc, A, bupper, blower, G, c)`` and
        ``recover(Jv, q, G, c, du, lam) -> (dz, y)``, on the fixed pattern (dense blocks)."""
        import casadi as ca
        Sym = ca.SX   # straight-line code: 11 us per condensing here, against 37 us for the MX matrix code
        N, nx, nu, nX, n = self.N, self.nx, self.nu, self.nX, self.n
        pattern = ca.Sparsity.triplet(self.n_eq, n, [int(r) for r in rows], [int(c) for c in cols])
        # CasADi's nonzero order of the triplet pattern is column-major, as the values arrive
        assert np.array_equal(np.asarray(pattern.get_triplet()[0]), np.asarray(rows))
        Jv = Sym.sym("Jv", pattern.nnz())
        J = Sym(pattern, Jv)
        q, beq = Sym.sym("q", n), Sym.sym("beq", self.n_eq)
        nb = self.nbx + len(self.bu)
        lb, ub = Sym.sym("lb", nb), Sym.sym("ub", nb)
        blk = lambda r, c0, c1: ca.densify(J[r * nx:(r + 1) * nx, c0:c1])   # noqa: E731
        D = [ca.diag(blk(k, k * nx, (k + 1) * nx)) for k in range(N + 1)]
        Fx = [blk(k + 1, k * nx, (k + 1) * nx) for k in range(N)]
        Fu = [blk(k + 1, nX + k * nu, nX + (k + 1) * nu) for k in range(N)]
        G_rows, c_rows = [Sym.zeros(nx, N * nu)], [beq[:nx] / D[0]]
        for k in range(N):
            Gk = -ca.mtimes(Fx[k], G_rows[k])
            Gk = ca.horzcat(Gk[:, :k * nu], Gk[:, k * nu:(k + 1) * nu] - Fu[k], Gk[:, (k + 1) * nu:])
            G_rows.append(Gk / ca.repmat(D[k + 1], 1, N * nu))
            c_rows.append((beq[(k + 1) * nx:(k + 2) * nx] - ca.mtimes(Fx[k], c_rows[k])) / D[k + 1])
        G, c = ca.vertcat(*G_rows), ca.vertcat(*c_rows)
        hx, hu = ca.DM(self.hx), ca.DM(self.hu)
        Hc = ca.mtimes(G.T, ca.repmat(hx, 1, N * nu) * G) + ca.diag(hu)
        fc = ca.mtimes(G.T, hx * c + q[:nX]) + q[nX:]
        bx, bu = [int(i) for i in self.bx], [int(i) for i in self.bu]
        A = G[bx, :]
        nbu = N * nu
        up_list, lo_list = [Sym(1e30)] * nbu, [Sym(-1e30)] * nbu   # unbounded thrusts (none in the OCP)
        for j, i in enumerate(bu):
            up_list[i], lo_list[i] = ub[self.nbx + j], lb[self.nbx + j]
        bupper = ca.vertcat(*up_list, ub[:self.nbx] - c[bx])
        blower = ca.vertcat(*lo_list, lb[:self.nbx] - c[bx])
        condense = ca.Function("daqp_condense", [Jv, q, beq, lb, ub],
                               [ca.densify(Hc), ca.densify(fc), ca.densify(A), bupper, blower, ca.densify(G),
                                ca.densify(c)])
        # recovery: dz, then y_eq by the backward recursion of stationarity in the states
        Gs, cs = Sym.sym("G", nX, nbu), Sym.sym("c", nX)
        du, lam = Sym.sym("du", nbu), Sym.sym("lam", nbu + self.nbx)
        dx = ca.mtimes(Gs, du) + cs
        lam_x = lam[nbu:]
        rx = hx * dx + q[:nX]
        yb_x = Sym.zeros(nX)
        for j, i in enumerate(bx):
            yb_x[i] = lam_x[j]
        rx = rx + yb_x
        ys = [None] * (N + 1)
        for k in range(N, -1, -1):
            rhs = rx[k * nx:(k + 1) * nx]
            if k < N:
                rhs = rhs + ca.mtimes(Fx[k].T, ys[k + 1])
            ys[k] = -rhs / D[k]
        y_b = ca.vertcat(lam_x, *[lam[i] for i in bu])
        recover = ca.Function("daqp_recover", [Jv, q, Gs, cs, du, lam],
                              [ca.vertcat(dx, du), ca.vertcat(*ys, y_b)])
        return condense, recover

    def solve(self, q, Aeq_values, beq, lb, ub, warm=None):
        """``build_s`` is the condensing call, ``solve_s`` DAQP's call and the recovery (the compiled calls
        and the solver, as timed around them); the copies into the bound buffers are neither."""
        if (lb > ub).any():
            return infeasible_bounds(lb, ub, perf_counter(), NAME)
        b = self._bind
        for key, val in (("Jv", Aeq_values), ("q", q), ("beq", beq), ("lb", lb), ("ub", ub)):
            if val is not b[key]:   # a caller writing into `inputs` itself needs no copy
                np.copyto(b[key], val)
        self._solved = True
        t0 = perf_counter()
        self._condense()
        t1 = perf_counter()
        np.copyto(b["A_c"], b["A"])   # one copy here is cheaper than the conversion inside daqp.solve (measured)
        t1b = perf_counter()
        try:
            du, _, flag, info = self._solve(b["Hc"], b["fc"], b["A_c"], b["bupper"], b["blower"], **self.opts)
        except Exception as exc:
            return exception_result(exc, t1b, t0)
        t2 = perf_counter()
        np.copyto(b["du"], du)
        np.copyto(b["lam"], info["lam"])
        t2b = perf_counter()
        self._recover()
        t3 = perf_counter()
        x, y = b["x"].copy(), b["y"].copy()
        status = STATUS.get(flag)
        if status is None:
            status = map_status(STATUS, int(flag), NAME)
        # sums (as dot products with ones): finite only if every entry is
        if status in USABLE and not math.isfinite(x.dot(self._ones_x) + y.dot(self._ones_y)):
            status = "numerical_error"
        return QpResult(x, y, status, int(info["iterations"]), NAMES.get(flag) or str(flag), (t2 - t1b) + (t3 - t2b),
                        t1 - t0, self._info)

    def last_qp(self) -> dict:
        """The last QP, from the bound input buffers (they hold it until the next solve: no copies per step)."""
        if not self._solved:
            return {}
        b = self._bind
        return {"P": self.H, "q": b["q"].copy(), "A": self._stacked_eq(b["Jv"][self.pat.perm_eq]),
                "l": np.concatenate([b["beq"], b["lb"]]), "u": np.concatenate([b["beq"], b["ub"]])}

    def describe(self) -> dict:
        return {**super().describe(), "condensing": self.compile.as_dict()}
