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
generated to C and cached like the model's (`mpcbench.ocp.codegen`; interpreted, and recorded in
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
from mpcbench.ocp.codegen import compile_functions

NAME = "daqp"

DEFAULTS = {  # every setting explicit (DAQP 0.11's own defaults, except eps_prox: the condensed H is PD)
    "primal_tol": 1e-6,
    "dual_tol": 1e-12,
    "zero_tol": 1e-11,
    "pivot_tol": 1e-8,
    "progress_tol": 1e-14,
    "cycle_tol": 10,
    "iter_limit": 10000,
    "eps_prox": 0.0,
    "eta_prox": -1.0,
    "sing_tol": 3.7e-11,
    "refactor_tol": 1e-9,
    "time_limit": 0,
}
TIGHT = {"primal_tol": 1e-12}
# the straight-line SX condensing (compiled) up to this horizon; above it the numpy stage loop. The SX code
# grows about as N^3: at N = 5 1.0 MB of C, 24 s cold set-up and 0.32 ms per RTI step against the loop's
# 2.3 s and 0.48 ms (offline GP-MPC, M = 20, a busy 2-core machine); N = 10 took 223 s and 1.9 GB to build,
# N = 20 did not build. docs/presets.md, "Long horizons".
SX_MAX_N = 5
STATUS = {
    1: "optimal",
    2: "inaccurate",
    -1: "infeasible",
    -2: "numerical_error",
    -3: "numerical_error",
    -4: "max_iter",
    -5: "numerical_error",
    -6: "numerical_error",
    -7: "time_limit",
}
NAMES = {
    1: "EXIT_OPTIMAL",
    2: "EXIT_SOFT_OPTIMAL",
    -1: "EXIT_INFEASIBLE",
    -2: "EXIT_CYCLE",
    -3: "EXIT_UNBOUNDED",
    -4: "EXIT_ITERLIMIT",
    -5: "EXIT_NONCONVEX",
    -6: "EXIT_OVERDETERMINED_INITIAL",
    -7: "EXIT_TIMELIMIT",
}
_NOT_SETTINGS = {
    "H",
    "f",
    "A",
    "bupper",
    "blower",
    "sense",
    "break_points",
    "is_avi",
    "primal_start",
    "dual_start",
    "eq_reduction",
    "presolve",
    "fval_bound",
    "rho_soft",
    "w_soft",
    "rel_subopt",
    "abs_subopt",
}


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
    warm_starts = False  # cold active set every solve

    @classmethod
    def native_schema(cls) -> dict[str, Option]:
        return _native_schema()

    def __init__(self, H, rows, cols, n_eq, bounded, settings=None, structure=None):
        super().__init__(H, rows, cols, n_eq, bounded, {**DEFAULTS, **(settings or {})}, structure)
        import daqp

        self._solve = daqp.solve
        if structure is None:
            raise ValueError("daqp (condensed) needs the OCP's stage structure (N, nx, nu)")
        N, nx, nu = (int(v) for v in structure[:3])
        soft = tuple(int(i) for i in structure[3]) if len(structure) > 3 else ()
        self.N, self.nx, self.nu, self.nX = N, nx, nu, (N + 1) * nx
        self.ns = ns = N * len(soft)  # soft velocity bounds: [v, s+, s-] after u, rows x_vel - v - s+ + s-
        no = self.nX + N * nu
        if self.n != no + 3 * ns or n_eq != self.nX + ns:
            raise ValueError("daqp (condensed): the QP is not the OCP's multiple-shooting QP")
        Hd = self.H.diagonal()
        if abs(self.H - sp.diags(Hd)).max() > 0:
            raise ValueError("daqp (condensed) needs a diagonal cost Hessian")
        self.hx, self.hu, self.hs = Hd[: self.nX], Hd[self.nX : no], Hd[no + ns :]
        b = self.pat.bounded
        if ns:
            # v is eliminated (v = x_vel - s+ + s- - rhs): its cost must be zero, its box becomes the rows
            if np.any(Hd[no : no + ns] != 0):
                raise ValueError("daqp (condensed): the soft bounds' v block must carry no cost")
            self.bx = np.asarray([k * nx + i for k in range(1, N + 1) for i in soft], int)
            self.bu = b[(b >= self.nX) & (b < no)] - self.nX
            if not np.array_equal(b, np.concatenate([self.bu + self.nX, np.arange(no, no + 3 * ns)])):
                raise ValueError("daqp (condensed): with soft bounds only thrusts, v and the slacks may be bounded")
        else:
            self.bx = b[b < self.nX]
            self.bu = b[b >= self.nX] - self.nX
        self.nbx = len(self.bx)
        self.opts = dict(self.settings)
        nbu, nb = N * nu + 2 * ns, self.nbx + len(self.bu) + 2 * ns  # nbu: condensed variables
        self.condensing = "sx" if N <= SX_MAX_N else "stage-loop"
        if self.condensing == "stage-loop":
            self._setup_loop(rows, cols, nbu, nb)
        else:
            self._setup_sx(rows, cols, nbu, nb)
        b = self._bind
        b.setdefault("A_c", np.zeros((self.nbx, nbu)))  # row-major: DAQP's wrapper converts otherwise
        self._solved = False
        self._info = {"condensed_n": nbu, "condensed_m": self.nbx}  # the same every solve (read only)
        # the arrays `solve` reads its values from: a caller may write into them and pass them back (no copies)
        self.inputs = {k: b[k] for k in ("Jv", "q", "beq", "lb", "ub")}
        self._ones_x, self._ones_y = np.ones(self.n), np.ones(n_eq + nb)

    def _setup_sx(self, rows, cols, nbu, nb):
        """The compiled SX condensing and recovery (N <= `SX_MAX_N`), bound to preallocated buffers."""
        N, nx, nu, n_eq = self.N, self.nx, self.nu, self.n_eq
        condense, recover = self._condensing_functions(rows, cols)
        # straight-line SX code (about 1 MB of C with the GP's pattern): -O1 builds it in ~7 s, -O2 took 35 s
        funcs, self.compile = compile_functions(
            f"daqp-condense-N{N}-nx{nx}-nu{nu}-{len(rows)}", [condense, recover], optimize="-O1"
        )
        if funcs is not None:
            condense, recover = funcs["daqp_condense"], funcs["daqp_recover"]
        # row-major numpy views of CasADi's column-major dense outputs: store transposes where needed
        self._bind = b = {
            "Jv": np.zeros(len(rows)),
            "q": np.zeros(self.n),
            "beq": np.zeros(n_eq),
            "lb": np.zeros(nb),
            "ub": np.zeros(nb),
            "Hc": np.zeros((nbu, nbu)),
            "fc": np.zeros(nbu),
            "A_cm": np.zeros(self.nbx * nbu),
            "bupper": np.zeros(nbu + self.nbx),
            "blower": np.zeros(nbu + self.nbx),
            "G_cm": np.zeros(self.nX * N * nu),
            "c": np.zeros(self.nX),
            "du": np.zeros(nbu),
            "lam": np.zeros(nbu + self.nbx),
            "x": np.zeros(self.n),
            "y": np.zeros(n_eq + nb),
        }
        b["A"] = b["A_cm"].reshape(nbu, self.nbx).T  # a view: (nbx, nbu) of CasADi's column-major data
        buf, self._condense = condense.buffer()
        for i, k in enumerate(("Jv", "q", "beq", "lb", "ub")):
            buf.set_arg(i, memoryview(b[k]))
        for i, k in enumerate(("Hc", "fc", "A_cm", "bupper", "blower", "G_cm", "c")):
            buf.set_res(i, memoryview(b[k].reshape(-1)))  # Hc symmetric: layout irrelevant
        self._cbuf = buf
        rbuf, self._recover = recover.buffer()
        for i, k in enumerate(("Jv", "q", "G_cm", "c", "du", "lam", "beq")):
            rbuf.set_arg(i, memoryview(b[k]))
        rbuf.set_res(0, memoryview(b["x"]))
        rbuf.set_res(1, memoryview(b["y"]))
        self._rbuf = rbuf

    def _setup_loop(self, rows, cols, nbu, nb):
        """The stage-loop condensing: the same condensed QP and recovery as `_condensing_functions`, in numpy
        over the stage matrices (``D_k``, ``Fx_k``, ``Fu_k`` scattered from the Jacobian's nonzeros), so
        nothing is generated or compiled and set-up does not grow with ``N``."""
        N, nx, nu, nX, ns = self.N, self.nx, self.nu, self.nX, self.ns
        rows, cols = np.asarray(rows, int), np.asarray(cols, int)
        no = nX + N * nu
        dyn = rows < nX  # the soft rows (after nX) are constant: x_vel - v - s+ + s-
        r, c = rows[dyn], cols[dyn]
        k_row = r // nx  # block 0: initial state; block k+1: defect of stage k
        is_x = c < nX
        self._D_sel = np.flatnonzero(dyn)[is_x & (c == r)]
        self._D_idx = r[is_x & (c == r)]
        fx = is_x & (c != r)
        if np.any(c[fx] // nx != k_row[fx] - 1):
            raise ValueError("daqp (condensed): a state entry of Aeq outside the stage blocks")
        self._Fx_sel = np.flatnonzero(dyn)[fx]
        self._Fx_idx = np.ravel_multi_index((k_row[fx] - 1, r[fx] % nx, c[fx] % nx), (N, nx, nx))
        fu = ~is_x & (c < no)
        if np.any((c[fu] - nX) // nu != k_row[fu] - 1):
            raise ValueError("daqp (condensed): a thrust entry of Aeq outside the stage blocks")
        self._Fu_sel = np.flatnonzero(dyn)[fu]
        self._Fu_idx = np.ravel_multi_index((k_row[fu] - 1, r[fu] % nx, (c[fu] - nX) % nu), (N, nx, nu))
        self.compile = None  # nothing generated
        b = self._bind = {
            "Jv": np.zeros(len(rows)),
            "q": np.zeros(self.n),
            "beq": np.zeros(self.n_eq),
            "lb": np.zeros(nb),
            "ub": np.zeros(nb),
            "Hc": np.zeros((nbu, nbu)),
            "fc": np.zeros(nbu),
            "A": np.zeros((self.nbx, nbu)),
            "bupper": np.full(nbu + self.nbx, 1e30),
            "blower": np.full(nbu + self.nbx, -1e30),
            "G": np.zeros((nX, N * nu)),
            "c": np.zeros(nX),
            "x": np.zeros(self.n),
            "y": np.zeros(self.n_eq + nb),
            "D": np.zeros(nX),
            "Fx": np.zeros((N, nx, nx)),
            "Fu": np.zeros((N, nx, nu)),
            "du": np.zeros(nbu),
            "lam": np.zeros(nbu + self.nbx),
        }
        if ns:
            b["A"][:, N * nu : N * nu + ns] = -np.eye(ns)
            b["A"][:, N * nu + ns :] = np.eye(ns)
            b["Hc"][N * nu :, N * nu :] = np.diag(self.hs)
        self._hd = np.diag(self.hu)
        self._condense, self._recover = self._loop_condense, self._loop_recover
        self._solved = False

    def _loop_condense(self):
        b, N, nx, nu, nX, ns = self._bind, self.N, self.nx, self.nu, self.nX, self.ns
        Jv, beq, G, c, D, Fx, Fu = b["Jv"], b["beq"], b["G"], b["c"], b["D"], b["Fx"], b["Fu"]
        D[self._D_idx] = Jv[self._D_sel]
        Fx.reshape(-1)[self._Fx_idx] = Jv[self._Fx_sel]
        Fu.reshape(-1)[self._Fu_idx] = Jv[self._Fu_sel]
        nU = N * nu
        c[:nx] = beq[:nx] / D[:nx]
        G[:nx] = 0.0
        for k in range(N):  # dx_{k+1} = -(Fx_k dx_k + Fu_k du_k - beq_{k+1}) / D_{k+1}
            lo, hi, d = (k + 1) * nx, (k + 2) * nx, D[(k + 1) * nx : (k + 2) * nx, None]
            np.matmul(Fx[k], G[k * nx : lo, : k * nu], out=G[lo:hi, : k * nu])
            G[lo:hi, : k * nu] /= -d
            G[lo:hi, k * nu : (k + 1) * nu] = -Fu[k] / d
            G[lo:hi, (k + 1) * nu :] = 0.0
            c[lo:hi] = (beq[lo:hi] - Fx[k] @ c[k * nx : lo]) / d[:, 0]
        q, hx = b["q"], self.hx
        hG = hx[:, None] * G
        b["Hc"][:nU, :nU] = G.T @ hG + self._hd
        b["fc"][:nU] = G.T @ (hx * c + q[:nX]) + q[nX : nX + nU]
        lb, ub, bx = b["lb"], b["ub"], self.bx
        b["A"][:, :nU] = G[bx]
        nbu = nU + 2 * ns
        bu = self.bu
        if ns:
            vb = len(bu)
            b["fc"][nU:] = q[nX + nU + ns :]
            b["bupper"][bu], b["blower"][bu] = ub[:vb], lb[:vb]
            b["bupper"][nU:nbu], b["blower"][nU:nbu] = ub[vb + ns :], lb[vb + ns :]
            shift = beq[nX:] - c[bx]
            b["bupper"][nbu:], b["blower"][nbu:] = ub[vb : vb + ns] + shift, lb[vb : vb + ns] + shift
        else:
            nbx = self.nbx
            b["bupper"][bu], b["blower"][bu] = ub[nbx:], lb[nbx:]
            b["bupper"][nbu:], b["blower"][nbu:] = ub[:nbx] - c[bx], lb[:nbx] - c[bx]

    def _loop_recover(self):
        b, N, nx, nu, nX, ns = self._bind, self.N, self.nx, self.nu, self.nX, self.ns
        nU = N * nu
        nbu = nU + 2 * ns
        du, lam, bx, bu = b["du"], b["lam"], self.bx, self.bu
        x, y = b["x"], b["y"]
        dx = x[:nX]
        np.matmul(b["G"], du[:nU], out=dx)
        dx += b["c"]
        x[nX : nX + nU] = du[:nU]
        lam_x = lam[nbu:]
        rx = self.hx * dx + b["q"][:nX]
        rx[bx] += lam_x
        D, Fx = b["D"], b["Fx"]
        yk = -rx[N * nx :] / D[N * nx :]
        y[N * nx : nX] = yk
        for k in range(N - 1, -1, -1):  # y_k = -(r_k + Fx_k' y_{k+1}) / D_k
            yk = -(rx[k * nx : (k + 1) * nx] + Fx[k].T @ yk) / D[k * nx : (k + 1) * nx]
            y[k * nx : (k + 1) * nx] = yk
        if ns:
            x[nX + nU : nX + nU + ns] = dx[bx] - du[nU : nU + ns] + du[nU + ns :] - b["beq"][nX:]
            x[nX + nU + ns :] = du[nU:]
            nb_u = len(bu)
            y[nX : nX + ns] = lam_x
            o = nX + ns
            y[o : o + nb_u] = lam[bu]
            y[o + nb_u : o + nb_u + ns] = lam_x
            y[o + nb_u + ns :] = lam[nU:nbu]
        else:
            y[nX : nX + self.nbx] = lam_x
            y[nX + self.nbx :] = lam[bu]

    def _condensing_functions(self, rows, cols):
        """CasADi ``condense(Jv, q, beq, lb, ub) -> (Hc, fc, A, bupper, blower, G, c)`` and
        ``recover(Jv, q, G, c, du, lam) -> (dz, y)``, on the fixed pattern (dense blocks)."""
        import casadi as ca

        Sym = ca.SX  # straight-line code: 11 us per condensing here, against 37 us for the MX matrix code
        N, nx, nu, nX, n, ns = self.N, self.nx, self.nu, self.nX, self.n, self.ns
        no = nX + N * nu
        pattern = ca.Sparsity.triplet(self.n_eq, n, [int(r) for r in rows], [int(c) for c in cols])
        # CasADi's nonzero order of the triplet pattern is column-major, as the values arrive
        assert np.array_equal(np.asarray(pattern.get_triplet()[0]), np.asarray(rows))
        Jv = Sym.sym("Jv", pattern.nnz())
        J = Sym(pattern, Jv)
        q, beq = Sym.sym("q", n), Sym.sym("beq", self.n_eq)
        nb = len(self.pat.bounded)
        lb, ub = Sym.sym("lb", nb), Sym.sym("ub", nb)
        blk = lambda r, c0, c1: ca.densify(J[r * nx : (r + 1) * nx, c0:c1])  # noqa: E731
        D = [ca.diag(blk(k, k * nx, (k + 1) * nx)) for k in range(N + 1)]
        Fx = [blk(k + 1, k * nx, (k + 1) * nx) for k in range(N)]
        Fu = [blk(k + 1, nX + k * nu, nX + (k + 1) * nu) for k in range(N)]
        nb_u = len(self.bu)  # bounded thrusts; with soft bounds lb/ub are [thrusts, v, s+, s-]
        G_rows, c_rows = [Sym.zeros(nx, N * nu)], [beq[:nx] / D[0]]
        for k in range(N):
            Gk = -ca.mtimes(Fx[k], G_rows[k])
            Gk = ca.horzcat(Gk[:, : k * nu], Gk[:, k * nu : (k + 1) * nu] - Fu[k], Gk[:, (k + 1) * nu :])
            G_rows.append(Gk / ca.repmat(D[k + 1], 1, N * nu))
            c_rows.append((beq[(k + 1) * nx : (k + 2) * nx] - ca.mtimes(Fx[k], c_rows[k])) / D[k + 1])
        G, c = ca.vertcat(*G_rows), ca.vertcat(*c_rows)
        hx, hu = ca.DM(self.hx), ca.DM(self.hu)
        Hc = ca.mtimes(G.T, ca.repmat(hx, 1, N * nu) * G) + ca.diag(hu)
        fc = ca.mtimes(G.T, hx * c + q[:nX]) + q[nX:no]
        bx, bu = [int(i) for i in self.bx], [int(i) for i in self.bu]
        A = G[bx, :]
        nu_all = N * nu
        up_list, lo_list = [Sym(1e30)] * nu_all, [Sym(-1e30)] * nu_all  # unbounded thrusts (none in the OCP)
        if ns:  # condensed variables [du, ds+, ds-]; rows dv + rhs = G du + c - ds+ + ds- over v's box
            for j, i in enumerate(bu):
                up_list[i], lo_list[i] = ub[j], lb[j]
            Hc = ca.diagcat(Hc, ca.diag(ca.DM(self.hs)))
            fc = ca.vertcat(fc, q[no + ns :])
            A = ca.horzcat(A, -ca.DM.eye(ns), ca.DM.eye(ns))
            shift = beq[nX:] - c[bx]
            vb = nb_u
            bupper = ca.vertcat(*up_list, ub[vb + ns :], ub[vb : vb + ns] + shift)
            blower = ca.vertcat(*lo_list, lb[vb + ns :], lb[vb : vb + ns] + shift)
        else:
            for j, i in enumerate(bu):
                up_list[i], lo_list[i] = ub[self.nbx + j], lb[self.nbx + j]
            bupper = ca.vertcat(*up_list, ub[: self.nbx] - c[bx])
            blower = ca.vertcat(*lo_list, lb[: self.nbx] - c[bx])
        nbu = nu_all + 2 * ns
        condense = ca.Function(
            "daqp_condense",
            [Jv, q, beq, lb, ub],
            [ca.densify(Hc), ca.densify(fc), ca.densify(A), bupper, blower, ca.densify(G), ca.densify(c)],
        )
        # recovery: dz, then y_eq by the backward recursion of stationarity in the states
        Gs, cs = Sym.sym("G", nX, nu_all), Sym.sym("c", nX)
        du, lam = Sym.sym("du", nbu), Sym.sym("lam", nbu + self.nbx)
        dx = ca.mtimes(Gs, du[:nu_all]) + cs
        lam_x = lam[nbu:]  # the rows' multipliers: state bounds (hard) or v's box = the soft rows' (soft)
        rx = hx * dx + q[:nX]
        yb_x = Sym.zeros(nX)
        for j, i in enumerate(bx):
            yb_x[i] = lam_x[j]
        rx = rx + yb_x
        ys = [None] * (N + 1)
        for k in range(N, -1, -1):
            rhs = rx[k * nx : (k + 1) * nx]
            if k < N:
                rhs = rhs + ca.mtimes(Fx[k].T, ys[k + 1])
            ys[k] = -rhs / D[k]
        if ns:  # v from its row; y of the soft rows = v's box multiplier (stationarity in v, zero cost)
            dv = dx[bx] - du[nu_all : nu_all + ns] + du[nu_all + ns :] - beq[nX:]
            y_b = ca.vertcat(*[lam[i] for i in bu], lam_x, lam[nu_all:nbu])
            dz, y = ca.vertcat(dx, du[:nu_all], dv, du[nu_all:]), ca.vertcat(*ys, lam_x, y_b)
        else:
            dz, y = ca.vertcat(dx, du), ca.vertcat(*ys, ca.vertcat(lam_x, *[lam[i] for i in bu]))
        recover = ca.Function("daqp_recover", [Jv, q, Gs, cs, du, lam, beq], [dz, y])
        return condense, recover

    def solve(self, q, Aeq_values, beq, lb, ub, warm=None):
        """``build_s`` is the condensing call, ``solve_s`` DAQP's call and the recovery (the compiled calls
        and the solver, as timed around them); the copies into the bound buffers are neither."""
        if (lb > ub).any():
            return infeasible_bounds(lb, ub, perf_counter(), NAME)
        b = self._bind
        for key, val in (("Jv", Aeq_values), ("q", q), ("beq", beq), ("lb", lb), ("ub", ub)):
            if val is not b[key]:  # a caller writing into `inputs` itself needs no copy
                np.copyto(b[key], val)
        self._solved = True
        t0 = perf_counter()
        self._condense()
        t1 = perf_counter()
        np.copyto(b["A_c"], b["A"])  # one copy here is cheaper than the conversion inside daqp.solve (measured)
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
        return QpResult(
            x,
            y,
            status,
            int(info["iterations"]),
            NAMES.get(flag) or str(flag),
            (t2 - t1b) + (t3 - t2b),
            t1 - t0,
            self._info,
        )

    def last_qp(self) -> dict:
        """The last QP, from the bound input buffers (they hold it until the next solve: no copies per step)."""
        if not self._solved:
            return {}
        b = self._bind
        return {
            "P": self.H,
            "q": b["q"].copy(),
            "A": self._stacked_eq(b["Jv"][self.pat.perm_eq]),
            "l": np.concatenate([b["beq"], b["lb"]]),
            "u": np.concatenate([b["beq"], b["ub"]]),
        }

    def describe(self) -> dict:
        if self.compile is None:
            return {
                **super().describe(),
                "condensing": {
                    "kind": "stage-loop",
                    "compiled": False,
                    "reason": f"numpy over the stages (N > {SX_MAX_N})",
                },
            }
        return {**super().describe(), "condensing": {"kind": "sx", **self.compile.as_dict()}}
