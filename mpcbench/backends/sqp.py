"""Gauss-Newton SQP (to convergence) and RTI (one QP per control step) on the shared OCP.

Each iteration linearises the transcription at ``z`` (``ocp.linearization``, compiled once)
and solves, in the OCP's scaled variables,

    min 1/2 dz' H dz + grad' dz   s.t.   Jg dz = -g,   lbz - z <= dz <= ubz - z (bounded entries)

through a persistent QP adapter (`mpcbench.backends.qp`: one per registered native solver, or
any solver through the stateless ``qpsolvers`` route). ``H`` is the constant cost Hessian (the
Gauss-Newton choice: no constraint curvature).

Preset options (``[options]``):

- ``mode``: ``"sqp"`` iterates to convergence; ``"rti"`` takes exactly one full QP step per
  control step (status = that QP's status).
- ``qp_solver``: the ``NAME`` of a native adapter (`mpcbench.backends.qp.NATIVE`, built from its
  ``REGISTRY``) or any ``qpsolvers`` name; ``"auto"`` (native): ``daqp`` up to ``N = qp.AUTO_DAQP_MAX_N``, ``hpipm`` above (the measured
  crossover, `mpcbench.backends.qp`), each with its own defaults (no ``[native]``).
- ``route``: ``"native"`` (default) or ``"qpsolvers"``.
- ``max_iter`` (30): SQP iterations. ``tol`` (1e-8): convergence when the KKT/step measure
  ``max(||dz||_inf, ||g(z)||_inf)`` (scaled units: thrust / limit, velocity / limit, m, rad)
  of an iteration's QP is at most ``tol``; that final step is taken in full.
  ``acceptable_tol`` (1e-6): the QP-accuracy floor. ``inaccurate`` (usable) means the
  accuracy no longer improves: once the measure is below ``acceptable_tol`` but no longer
  contracts (> 0.5 x the previous one), or the line search finds only round-off, the step
  is taken and the solve stops (this can happen after a few iterations, long before
  ``max_iter``); running out of iterations is ``inaccurate`` below it and ``max_iter`` above. (QPs solved to 1e-6 cannot always
  give steps below 1e-8: ProxQP floored at ~2e-8 on circle-2.)
- ``stop`` (``"step"``): ``"step"`` is the step-measure rule above; ``"kkt"`` stops as acados
  does, on the KKT residuals at an iterate, evaluated after its linearisation and before its QP
  (`Sqp.residuals`, acados' ``ocp_nlp_res_compute`` definitions, inf norms in scaled units):
  stationarity ``||grad J + Jg' lam_g + E' lam_b||``, equality ``||g||``, inequality (largest
  bound violation), complementarity (largest ``|multiplier x bound margin|``) each at most
  ``tol_stat``, ``tol_eq``, ``tol_ineq``, ``tol_comp`` (1e-8 each, as the ``acados-sqp`` preset)
  -> ``optimal``; the largest residual below ``acceptable_tol`` but no longer contracting
  (> 0.5 x the previous one) -> ``inaccurate``; out of iterations: ``inaccurate`` below
  ``acceptable_tol``, ``max_iter`` above. ``iterations`` counts the QPs solved; the residuals
  at the returned iterate are ``info["kkt_residuals"]`` (the controller records them per step as
  ``kkt_stat``, ``kkt_eq``, ``kkt_ineq``, ``kkt_comp``). ``tol`` then only skips the line search
  once the step measure is below it. Not with ``mode = "rti"`` (refused at load).
- Line search (SQP only): backtracking (Armijo) on the L1 merit ``phi = J + mu ||g||_1``
  with ``mu = max(mu, merit_mu_factor * ||y_eq||_inf)`` (``y_eq`` the QP's equality
  multipliers; ``mu`` is reset each control step), sufficient decrease ``armijo`` (1e-4),
  ``backtrack`` factor (0.5), smallest step ``min_step`` (1e-4; if reached the step is taken
  and counted in ``info["ls_failures"]``). Multipliers move with the accepted step.
  ``full_step_tol`` (1e-4): when the line search fails with the measure below it, the full
  step is taken and the iteration goes on (near the solution the merit test rejects good
  Gauss-Newton steps: stalls at ~1e-6 were measured with DAQP, an exact QP solver, too).
  ``J`` along the step is its exact quadratic expansion ``J + a grad'dz + a^2 dz'H dz / 2``
  (``H`` constant), so the full step's merit costs only the linearisation the next iteration
  reuses.

- RTI splits the step as a real-time loop does (``times["prepare"]``, ``times["feedback"]``, s).
  Preparation: the linearisation at the guess whose initial state is the *prediction*, the
  previous solution's ``x_1`` (when the guess continues that solution, i.e. its ``x_1`` is that
  solution's ``x_2`` as `OCP.shift` moves it; otherwise the guess's own ``x_0``: the first step,
  after a fallback; ``info["prepared_at"]`` says which), with that state in place of the
  measurement in ``p``: nothing in it depends on ``x_k``. Feedback: the measured ``x_k``
  enters the initial-state row only, ``g_0 = (x_0 - x_k) / s_x``, linear in ``x_k``, so the
  QP's ``beq_0 = -g_0 + (x_k - x_pred) / s_x`` is exact; then the QP (for ``daqp`` its
  condensing too), the step and the solution's extraction and objective. The result's ``x_0``
  is the measurement.
- ``step`` (``"python"``): ``"c"`` runs the whole control step (the controller's shift and
  reference window, this RTI step with DAQP or HPIPM (interface "c"), the fallback) as one generated
  C library (`mpcbench.backends.cstep`, docs/cstep.md; RTI, ``compiled = true`` and hard bounds
  only); the controller calls it once per step. `solve` stays this module's Python path.
- ``compiled`` (false): evaluate the linearisation, the merit and the cost through generated
  C (`mpcbench.ocp.stages.HorizonLinearization`, cached on disk by a hash of the code); where
  nothing can be compiled the interpreted functions run and the run records why
  (``compile_info()``).

``[native]`` is passed to the QP solver over the adapter's explicit defaults.
"""

from __future__ import annotations


import numpy as np
import scipy.sparse as sp

from mpcbench.backends import qp
from mpcbench.backends.base import Backend, SolverPreset, StepSolution
from mpcbench.backends.options import Option, problems
from mpcbench.ocp.codegen import CompileInfo
from mpcbench.ocp.nlp import OCP, Iterate
from mpcbench.backends.sqp_steps import SqpSteps

C_STEP_QP = ("daqp", "hpipm")  # the QP solvers the generated C step calls through their C APIs (step = "c")
DEFAULT_OPTIONS = {
    "mode": "sqp",
    "qp_solver": "osqp",
    "route": "native",
    "max_iter": 30,
    "tol": 1e-8,
    "acceptable_tol": 1e-6,
    "line_search": True,
    "armijo": 1e-4,
    "backtrack": 0.5,
    "min_step": 1e-4,
    "merit_mu_factor": 1.1,
    "full_step_tol": 1e-4,
    "compiled": False,
    "step": "python",
    "stop": "step",
    "tol_stat": 1e-8,
    "tol_eq": 1e-8,
    "tol_ineq": 1e-8,
    "tol_comp": 1e-8,
}
OPTIONS = {
    "mode": Option("str", choices=("sqp", "rti")),
    "qp_solver": Option("str"),
    "route": Option("str", choices=qp.ROUTES),
    "max_iter": Option("int", low=1),
    "tol": Option("real", low=0.0, low_open=True),
    "acceptable_tol": Option("real", low=0.0, low_open=True),
    "line_search": Option("bool"),
    "armijo": Option("real", low=0.0, high=1.0, low_open=True, high_open=True),
    "backtrack": Option("real", low=0.0, high=1.0, low_open=True, high_open=True),
    "min_step": Option("real", low=0.0, high=1.0, low_open=True),
    "merit_mu_factor": Option("real", low=0.0, low_open=True),
    "full_step_tol": Option("real", low=0.0),
    "compiled": Option("bool"),
    "step": Option("str", choices=("python", "c")),
    "stop": Option("str", choices=("step", "kkt")),
    "tol_stat": Option("real", low=0.0, low_open=True),
    "tol_eq": Option("real", low=0.0, low_open=True),
    "tol_ineq": Option("real", low=0.0, low_open=True),
    "tol_comp": Option("real", low=0.0, low_open=True),
    # step = "c" only, not in DEFAULT_OPTIONS (unset: cstep.OPTIMIZE, no -march): the generated code's
    # optimisation level and -march=native for every piece compiled here (docs/cstep.md, "Compiler flags")
    "c_optimize": Option("str", choices=("-O1", "-O2", "-O3")),
    "march_native": Option("bool"),
}


class Sqp(SqpSteps, Backend):
    """SQP / RTI over one persistent QP adapter."""

    name = "sqp"

    OPTIONS = OPTIONS

    @classmethod
    def _route(cls, preset: SolverPreset) -> tuple[str, str]:
        opts = {**DEFAULT_OPTIONS, **preset.options}
        return opts["qp_solver"], opts["route"]

    @classmethod
    def requires(cls, preset: SolverPreset) -> tuple[tuple[str, str], ...]:
        return qp.requires(*cls._route(preset))

    @classmethod
    def available(cls, preset: SolverPreset) -> tuple[bool, str | None]:
        ok, why = qp.available(*cls._route(preset))
        if ok and preset.options.get("step") == "c":
            from mpcbench.ocp.codegen import compiler

            cc, why = compiler()
            if cc is None:
                return False, f"step = 'c' needs a C compiler: {why}"
        return ok, why

    @classmethod
    def native_schema(cls, preset: SolverPreset):
        return qp.native_schema(*cls._route(preset))

    @classmethod
    def preset_problems(cls, preset: SolverPreset) -> list[tuple[str, str, object]]:
        found = problems("options", preset.options, cls.OPTIONS)
        qp_solver, route = cls._route(preset)
        opts = {**DEFAULT_OPTIONS, **preset.options}
        if not found and opts["mode"] == "rti" and opts["stop"] == "kkt":
            found = [
                ("options.stop", "'step' with mode = 'rti' (one QP step per control step: no stopping test)", "kkt")
            ]
        if not found and opts["step"] != "c":
            for key in ("c_optimize", "march_native"):
                if key in preset.options:
                    found = [
                        (f"options.{key}", "no such key unless step = 'c' (the C step's compiler flags)", opts[key])
                    ]
                    break
        if not found and opts["step"] == "c":
            want = {"mode": "rti", "route": "native", "compiled": True}
            for key, val in want.items():
                if opts[key] != val:
                    found = [(f"options.{key}", f"{val!r} with step = 'c' (the C step is RTI)", opts[key])]
                    break
            if not found and opts["qp_solver"] not in (*C_STEP_QP, qp.AUTO):
                found = [
                    (
                        "options.qp_solver",
                        f"one of {', '.join((*C_STEP_QP, qp.AUTO))} with step = 'c' (the QP solvers the C step calls)",
                        opts["qp_solver"],
                    )
                ]
            if not found and opts["qp_solver"] == "hpipm" and preset.native.get("interface", "c") != "c":
                found = [
                    (
                        "native.interface",
                        "'c' with step = 'c' (the C step calls HPIPM's C API)",
                        preset.native["interface"],
                    )
                ]
        if not found and route == "native" and qp_solver not in qp.NATIVE and qp_solver != qp.AUTO:
            found = [
                (
                    "options.qp_solver",
                    f"one of {', '.join(qp.NATIVE)} with route = 'native' "
                    "(any qpsolvers name with route = 'qpsolvers')",
                    qp_solver,
                )
            ]
        return found or super().preset_problems(preset)

    def __init__(self, ocp: OCP, preset: SolverPreset):
        super().__init__(ocp, preset)
        self.check_options(preset)
        self.opts = {**DEFAULT_OPTIONS, **preset.options}
        if self.opts["step"] == "c":  # refused before anything is built
            from mpcbench.backends import cstep
            from mpcbench.errors import UserError

            why = cstep.unsupported(ocp)
            if why is not None:
                raise UserError(f"solver preset '{preset.name}' (step = 'c'): {why}; use step = 'python'")
        # the QP solver the C step compiles in; "auto": by N at the C step's own crossover (qp.AUTO_C_DAQP_MAX_N)
        self.c_qp = self.opts["qp_solver"]
        if self.opts["step"] == "c" and self.c_qp == qp.AUTO:
            self.c_qp = qp.auto_solver(ocp.N, c_step=True)
        self.adapter = self._make_adapter()
        self.cstep = None  # the C step (`mpcbench.backends.cstep.CStep`) with step = "c"
        self._cstep_compile = None
        if self.opts["step"] == "c":
            self._make_cstep()
        self.stateless = not self.adapter.persistent
        self.bounded = ocp.bounded
        self._lbz_b, self._ubz_b = ocp.lbz[ocp.bounded], ocp.ubz[ocp.bounded]
        self.nnz_J = len(ocp.Jg_rows)
        # ---- buffers bound once (no per-step allocation on the hot path) ----------------------------
        nz, nb, nx = ocp.nz, len(self.bounded), ocp.nx
        self._nx, self._x0s, self._sx, self._isx = nx, ocp.layout["x0"], ocp.scale_x, 1.0 / ocp.scale_x
        self._lbz, self._ubz = ocp.lbz, ocp.ubz
        self._zl, self._pp, self._beq, self._zeros = np.zeros(nz), np.zeros(ocp.n_p), np.zeros(ocp.ng), np.zeros(nz)
        self._lb, self._ub = np.zeros(nb), np.zeros(nb)
        own = getattr(self.adapter, "inputs", None)  # an adapter's own input arrays: written in place, not copied
        if own is not None:
            self._beq, self._lb, self._ub = own["beq"], own["lb"], own["ub"]
        self._beq0 = self._beq[:nx]  # the initial-state rows
        self._x1 = np.zeros(nx)  # RTI: the last solution's x_1 (scaled), the prediction of the next x_0
        self._x2 = None  # RTI: the bytes of the next guess's x_1 if it continues that solution; None: none
        self._x2_buf = np.zeros(nx)
        self._pp_x0, self._d0, self._ones = self._pp[self._x0s], np.zeros(nx), np.ones(nz)  # views / work arrays
        self._nX, self._xr = (ocp.N + 1) * nx, ocp.layout["x_ref"]
        self._d, self._ref = np.zeros(nz), np.zeros(nz)  # the cost's residual, the reference (0 for thrusts)
        self._r, self._Jw = np.zeros(nz), np.zeros(self.nnz_J)
        self._Jg_rows, self._Jg_cols = np.asarray(ocp.Jg_rows, np.intp), np.asarray(ocp.Jg_cols, np.intp)
        self.horizon = None
        self._compile = CompileInfo(False, reason="interpreted (preset option compiled = false)")
        if self.opts["compiled"]:
            from mpcbench.ocp.stages import HorizonLinearization

            horizon = HorizonLinearization(ocp)
            self._compile = horizon.info
            if horizon.available:
                self.horizon = horizon
                self._W = horizon.W  # the cost's weights per entry of z (physical)
        if own is not None and self.horizon is not None and self.opts["mode"] == "rti":
            # RTI evaluates the model once per solve, before its QP: the linearisation writes straight into
            # the QP's inputs (SQP's line search linearises after its QP, so there they are copied)
            self.horizon.bind_outputs(own["q"], own["Jv"])
        self._hdiag = np.asarray(ocp.H.diagonal(), float)  # the cost's constant Hessian (diagonal, scaled z)
        if abs(ocp.H - sp.diags(self._hdiag)).max() > 0:
            self._hdiag = None  # not diagonal: dz' H dz as a product
        self._kkt_buf = self._kkt_compile = None
        if self.horizon is not None and self.opts["stop"] == "kkt":
            self._compile_residuals()
        if self.horizon is None:
            # merit pieces in one call, from the shared expressions (interpreted CasADi VM)
            import casadi as ca

            self._merit_fn = ca.Function(
                "sqp_merit", [ocp.z_sym, ocp.p_sym], [ocp.J_expr, ca.sum1(ca.fabs(ocp.g_expr))]
            )

    def _compile_residuals(self):
        """`residuals` as one generated C function ``(grad, g, Jv, lam_g, lam_b, lb, ub) -> [stat, eq, ineq,
        comp]`` called through bound buffers (the numpy form costs a dozen array calls per iteration); kept
        as the numpy form where nothing compiles."""
        import casadi as ca

        from mpcbench.ocp.codegen import compile_functions

        ocp, nb = self.ocp, len(self.bounded)
        SX = ca.SX
        grad, g, Jv = SX.sym("grad", ocp.nz), SX.sym("g", ocp.ng), SX.sym("Jv", self.nnz_J)
        lam_g, lam_b, lb, ub = SX.sym("lam_g", ocp.ng), SX.sym("lam_b", nb), SX.sym("lb", nb), SX.sym("ub", nb)
        E = ca.DM(ca.Sparsity.triplet(nb, ocp.nz, list(range(nb)), [int(i) for i in self.bounded]), 1.0)
        r = grad + ca.mtimes(SX(ocp.Jg_sparsity, Jv).T, lam_g) + ca.mtimes(E.T, lam_b)
        out = ca.vertcat(
            ca.mmax(ca.fabs(r)),
            ca.mmax(ca.fabs(g)),
            ca.fmax(ca.fmax(0.0, ca.mmax(lb)), -ca.mmin(ub)),
            ca.mmax(ca.fabs(lam_b * ca.if_else(lam_b > 0, ub, lb))),
        )
        fn = ca.Function("sqp_kkt_res", [grad, g, Jv, lam_g, lam_b, lb, ub], [out])
        key = f"sqp-kkt-{ocp.problem.id}-N{ocp.N}-nz{ocp.nz}-nnz{self.nnz_J}-nb{nb}"
        funcs, self._kkt_compile = compile_functions(key, [fn])
        if funcs is None:
            return
        h = self.horizon
        self._kkt_in = [h.grad, h.g, h.Jv, np.zeros(ocp.ng), np.zeros(nb), self._lb, self._ub]
        self._kkt_out = np.zeros(4)
        buf, self._kkt_call = funcs["sqp_kkt_res"].buffer()
        for i, a in enumerate(self._kkt_in):
            buf.set_arg(i, memoryview(a))
        buf.set_res(0, memoryview(self._kkt_out))
        self._kkt_buf = buf

    def _make_adapter(self):
        ocp = self.ocp
        return qp.make_adapter(
            self.c_qp,
            self.opts["route"],
            ocp.H,
            ocp.Jg_rows,
            ocp.Jg_cols,
            ocp.ng,
            ocp.bounded,
            dict(self.preset.native),
            structure=ocp.qp_structure,
        )

    def compile_info(self) -> dict:
        """The model's compiled functions, and the QP adapter's own (daqp's condensing) when it has any:
        compiled only if both are, compile time summed, a miss if either missed."""
        info = self._compile.as_dict()
        own = getattr(self.adapter, "compile", None)
        if own is not None:
            info["compile_s"] += own.compile_s
            info["compiled"] = info["compiled"] and own.compiled
            if own.cache == "miss" and info["cache"] is not None:
                info["cache"] = "miss"
            info["reason"] = info["reason"] or (None if own.compiled else f"QP condensing: {own.reason}")
            info["qp_library"] = own.library
        if self._kkt_compile is not None:  # the KKT residuals' own small library
            info["compile_s"] += self._kkt_compile.compile_s
            if self._kkt_compile.cache == "miss" and info["cache"] is not None:
                info["cache"] = "miss"
        return info

    # ---- one linearisation, as plain arrays ----------------------------------------------------
    def _linearize(self, z, p):
        if self.horizon is not None:  # compiled stage functions (arrays owned by self.horizon)
            return self.horizon.linearize(z, p)
        grad, g, Jg = self.ocp.linearization(z, p)
        Jv = np.asarray(Jg.nonzeros(), float)
        if Jv.size != self.nnz_J:  # cheap guard: the output must keep the structural pattern
            raise RuntimeError(f"linearization returned {Jv.size} Jacobian nonzeros, pattern has {self.nnz_J}")
        return np.asarray(grad, float).ravel(), np.asarray(g, float).ravel(), Jv

    def _cost(self, z, p) -> float:
        """Objective ``J(z)`` (no constraint evaluation)."""
        if self.horizon is not None:
            return self.horizon.cost(z, p)
        return float(self.ocp.cost(z, p))

    def _merit(self, z, p, mu):
        """L1 merit ``J(z) + mu ||g(z, p)||_1``."""
        J, g1 = self.horizon.cost_and_defect_l1(z, p) if self.horizon is not None else self._merit_fn(z, p)
        return float(J) + mu * float(g1)

    def solve(self, p: np.ndarray, guess: Iterate) -> StepSolution:
        """One SQP (or RTI) solve from ``guess``; see the module docstring for the stopping rules."""
        if self.opts["mode"] == "rti":
            return self._solve_rti(p, guess)
        return self._solve_sqp(p, guess)

    def _make_cstep(self):
        """Build (or load from the cache) and load the C step; its model parameters start at zero (the
        controller passes the GP's before the first step)."""
        from mpcbench.backends import cstep
        from mpcbench.errors import UserError

        qp_name, hp = self.c_qp, None
        if qp_name == "hpipm":
            hp = getattr(self.adapter, "c", None) if getattr(self.adapter, "interface", None) == "c" else None
            if hp is None:
                why = getattr(self.adapter, "fallback", None) or "the adapter is not on HPIPM's C API"
                raise UserError(f"solver preset '{self.preset.name}' (step = 'c'): not compiled: {why}")
        lib, info = cstep.build(
            self.ocp,
            dict(self.preset.native),
            np.zeros(self.ocp.n_model_params),
            optimize=self.opts.get("c_optimize", cstep.OPTIMIZE),
            march=bool(self.opts.get("march_native", False)),
            hpipm=hp,
        )
        self._cstep_compile = info
        if lib is None:
            raise UserError(f"solver preset '{self.preset.name}' (step = 'c'): not compiled: {info.reason}")
        self.cstep = cstep.CStep(self.ocp, lib, qp=qp_name)

    def settings(self) -> dict:
        out = {"backend": self.name, **self.opts, "qp": self.adapter.describe(), "compile": self.compile_info()}
        if self._cstep_compile is not None:
            from mpcbench.backends.cstep import flags_record

            from mpcbench.backends.cstep import OPTIMIZE

            flags = flags_record(
                self.opts.get("c_optimize", OPTIMIZE),
                bool(self.opts.get("march_native", False)),
                self.c_qp,
            )
            out["cstep"] = {**self._cstep_compile.as_dict(), "flags": flags, "qp_solver": self.c_qp}
        return out

    def close(self) -> None:
        self.adapter.close()
        if self.cstep is not None:
            self.cstep.close()

    @staticmethod
    def versions() -> dict:
        import importlib.metadata as md

        out = {}
        for pkg in ("casadi", *(m.PIP for m in qp.NATIVE.values()), qp.qpsolvers.PIP):
            try:
                out[pkg] = md.version(pkg)
            except md.PackageNotFoundError:
                pass
        return out
