"""Gauss-Newton SQP (to convergence) and RTI (one QP per control step) on the shared OCP.

Each iteration linearises the transcription at ``z`` (``ocp.linearization``, compiled once)
and solves, in the OCP's scaled variables,

    min 1/2 dz' H dz + grad' dz   s.t.   Jg dz = -g,   lbz - z <= dz <= ubz - z (bounded entries)

through a persistent QP adapter (`mpcbench.backends.qp`: OSQP / ProxQP / Clarabel natively, or
any solver through the stateless ``qpsolvers`` route). ``H`` is the constant cost Hessian (the
Gauss-Newton choice: no constraint curvature).

Preset options (``[options]``):

- ``mode``: ``"sqp"`` iterates to convergence; ``"rti"`` takes exactly one full QP step per
  control step (status = that QP's status).
- ``qp_solver``: ``"osqp" | "proxqp" | "clarabel"`` (native) or any ``qpsolvers`` name.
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
- Line search (SQP only): backtracking (Armijo) on the L1 merit ``phi = J + mu ||g||_1``
  with ``mu = max(mu, merit_mu_factor * ||y_eq||_inf)`` (``y_eq`` the QP's equality
  multipliers; ``mu`` is reset each control step), sufficient decrease ``armijo`` (1e-4),
  ``backtrack`` factor (0.5), smallest step ``min_step`` (1e-4; if reached the step is taken
  and counted in ``info["ls_failures"]``). Multipliers move with the accepted step.
  ``full_step_tol`` (1e-4): when the line search fails with the measure below it, the full
  step is taken and the iteration goes on (near the solution the merit test rejects good
  Gauss-Newton steps: stalls at ~1e-6 were measured with DAQP, an exact QP solver, too).

- RTI reports its split (``times["prepare"]``, ``times["feedback"]``, s): the feedback phase
  is the QP (its data complete: ``x_k`` enters only the initial-state row ``g_0``), the
  solution's extraction and the objective; the preparation is everything before it (the
  linearisation at the shifted guess), which a split deployment runs before ``x_k`` arrives.
- ``compiled`` (false): evaluate the linearisation, the merit and the cost through generated
  C (`mpcbench.ocp.stages.HorizonLinearization`, cached on disk by a hash of the code); where
  nothing can be compiled the interpreted functions run and the run records why
  (``compile_info()``).

``[native]`` is passed to the QP solver over the adapter's explicit defaults.
"""
from __future__ import annotations

import time

import numpy as np

from mpcbench.backends import qp
from mpcbench.backends.base import USABLE, Backend, SolverPreset, StepSolution
from mpcbench.backends.options import Option, problems
from mpcbench.ocp.codegen import CompileInfo
from mpcbench.ocp.nlp import OCP, Iterate

DEFAULT_OPTIONS = {
    "mode": "sqp", "qp_solver": "osqp", "route": "native", "max_iter": 30, "tol": 1e-8, "acceptable_tol": 1e-6,
    "line_search": True, "armijo": 1e-4, "backtrack": 0.5, "min_step": 1e-4, "merit_mu_factor": 1.1,
    "full_step_tol": 1e-4, "compiled": False,
}
OPTIONS = {
    "mode": Option("str", choices=("sqp", "rti")), "qp_solver": Option("str"),
    "route": Option("str", choices=qp.ROUTES), "max_iter": Option("int", low=1),
    "tol": Option("real", low=0.0, low_open=True), "acceptable_tol": Option("real", low=0.0, low_open=True),
    "line_search": Option("bool"), "armijo": Option("real", low=0.0, high=1.0, low_open=True, high_open=True),
    "backtrack": Option("real", low=0.0, high=1.0, low_open=True, high_open=True),
    "min_step": Option("real", low=0.0, high=1.0, low_open=True), "merit_mu_factor": Option("real", low=0.0, low_open=True),
    "full_step_tol": Option("real", low=0.0), "compiled": Option("bool"),
}


class Sqp(Backend):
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
        return qp.available(*cls._route(preset))

    @classmethod
    def native_schema(cls, preset: SolverPreset):
        return qp.native_schema(*cls._route(preset))

    @classmethod
    def preset_problems(cls, preset: SolverPreset) -> list[tuple[str, str, object]]:
        found = problems("options", preset.options, cls.OPTIONS)
        qp_solver, route = cls._route(preset)
        if not found and route == "native" and qp_solver not in qp.NATIVE:
            found = [("options.qp_solver", f"one of {', '.join(qp.NATIVE)} with route = 'native' "
                      "(any qpsolvers name with route = 'qpsolvers')", qp_solver)]
        return found or super().preset_problems(preset)

    def __init__(self, ocp: OCP, preset: SolverPreset):
        super().__init__(ocp, preset)
        self.check_options(preset)
        self.opts = {**DEFAULT_OPTIONS, **preset.options}
        self.adapter = self._make_adapter()
        self.stateless = not self.adapter.persistent
        self.bounded = ocp.bounded
        self._lbz_b, self._ubz_b = ocp.lbz[ocp.bounded], ocp.ubz[ocp.bounded]
        self.nnz_J = len(ocp.Jg_rows)
        self.horizon = None
        self._compile = CompileInfo(False, reason="interpreted (preset option compiled = false)")
        if self.opts["compiled"]:
            from mpcbench.ocp.stages import HorizonLinearization
            horizon = HorizonLinearization(ocp)
            self._compile = horizon.info
            if horizon.available:
                self.horizon = horizon
        if self.horizon is None:
            # merit pieces in one call, from the shared expressions (interpreted CasADi VM)
            import casadi as ca
            self._merit_fn = ca.Function("sqp_merit", [ocp.z_sym, ocp.p_sym],
                                         [ocp.J_expr, ca.sum1(ca.fabs(ocp.g_expr))])

    def _make_adapter(self):
        ocp = self.ocp
        return qp.make_adapter(self.opts["qp_solver"], self.opts["route"], ocp.H, ocp.Jg_rows, ocp.Jg_cols,
                               ocp.ng, ocp.bounded, dict(self.preset.native), structure=ocp.qp_structure)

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
        return info

    # ---- one linearisation, as plain arrays ----------------------------------------------------
    def _linearize(self, z, p):
        if self.horizon is not None:   # compiled stage functions (arrays owned by self.horizon)
            return self.horizon.linearize(z, p)
        grad, g, Jg = self.ocp.linearization(z, p)
        Jv = np.asarray(Jg.nonzeros(), float)
        if Jv.size != self.nnz_J:   # cheap guard: the output must keep the structural pattern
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
        t_start = time.perf_counter()
        ocp, opts, bounded = self.ocp, self.opts, self.bounded
        times = {"linearize": 0.0, "qp_build": 0.0, "qp_solve": 0.0, "other": 0.0}
        if self.horizon is not None:
            self.horizon.forget()   # p may have changed in place since the last solve
        z = np.clip(np.asarray(guess.z, float), ocp.lbz, ocp.ubz)
        lam_g = np.zeros(ocp.ng) if guess.lam_g is None else np.asarray(guess.lam_g, float).copy()
        lam_b = np.zeros(len(bounded)) if guess.lam_z is None else np.asarray(guess.lam_z, float)[bounded].copy()
        rti = opts["mode"] == "rti"
        max_iter = 1 if rti else int(opts["max_iter"])
        mu, qp_iters, ls_fail, status, native, kkt, iteration = 0.0, 0, 0, "max_iter", "", np.inf, 0
        kkt_prev = np.inf
        zeros = np.zeros(ocp.nz)
        for iteration in range(1, max_iter + 1):
            t0 = time.perf_counter()
            grad, g, Jv = self._linearize(z, p)
            t_feedback = time.perf_counter()
            times["linearize"] += t_feedback - t0
            zb = z[bounded]
            warm = (zeros, np.concatenate([lam_g, lam_b])) if self.adapter.warm_starts else None
            res = self.adapter.solve(grad, Jv, -g, self._lbz_b - zb, self._ubz_b - zb, warm=warm)
            times["qp_build"] += res.build_s
            times["qp_solve"] += res.solve_s
            qp_iters += res.iterations
            native = res.native_status
            if res.status not in USABLE or res.x is None:
                status = res.status
                break
            dz = res.x
            y_eq, y_b = (res.y[: ocp.ng], res.y[ocp.ng:]) if res.y is not None else (lam_g, lam_b)
            kkt = max(float(np.max(np.abs(dz))), float(np.max(np.abs(g))))
            if rti:
                z, lam_g, lam_b, status = z + dz, y_eq, y_b, res.status
                break
            alpha, floor = 1.0, False
            if kkt <= opts["acceptable_tol"] and kkt > 0.5 * kkt_prev:
                floor = True   # no longer contracting: at the QP's accuracy floor, take the step and stop
            elif opts["line_search"] and kkt > opts["tol"]:
                t_ls = time.perf_counter()
                mu = max(mu, opts["merit_mu_factor"] * float(np.max(np.abs(y_eq), initial=0.0)))
                g1 = float(np.sum(np.abs(g)))
                phi0 = self._cost(z, p) + mu * g1   # g is this iteration's: no constraint evaluation
                slope = float(grad @ dz) - mu * g1   # directional derivative of the merit
                t_lin_ls = 0.0
                while True:
                    z_try = z + alpha * dz
                    if alpha == 1.0 and self.horizon is not None:
                        # the full step's merit from its linearisation: kept, so an accepted step (the usual
                        # case) starts the next iteration without evaluating the model again
                        t_a = time.perf_counter()
                        _, g_try, _ = self.horizon.linearize(z_try, p)
                        phi = self.horizon.cost(z_try, p) + mu * float(np.abs(g_try).sum())
                        t_lin_ls += time.perf_counter() - t_a
                    else:
                        phi = self._merit(z_try, p, mu)
                    if phi <= phi0 + opts["armijo"] * alpha * slope:
                        break
                    if alpha * opts["backtrack"] < opts["min_step"]:
                        ls_fail += 1
                        if kkt <= opts["acceptable_tol"]:   # merit differences are round-off here
                            alpha, floor = 1.0, True
                        elif kkt <= opts["full_step_tol"]:
                            # local region: the L1 merit rejects the full Gauss-Newton step (Maratos-like,
                            # measured on lemniscate-const / circle-2 / l-shape: stalls at |dz| ~ 1e-6 with an
                            # exact QP solver too); take the full step and keep iterating to tol
                            alpha = 1.0
                        break
                    alpha *= opts["backtrack"]
                times["linearize"] += t_lin_ls
                times["other"] += time.perf_counter() - t_ls - t_lin_ls
            z = z + alpha * dz
            lam_g = lam_g + alpha * (y_eq - lam_g)
            lam_b = lam_b + alpha * (y_b - lam_b)
            kkt_prev = kkt
            if kkt <= opts["tol"]:
                status = res.status
                break
            if floor:
                status = "inaccurate"
                break
        else:
            status = "inaccurate" if kkt <= opts["acceptable_tol"] else "max_iter"
        info = {"qp_iterations": qp_iters, "kkt": kkt, "ls_failures": ls_fail, "mu": mu}
        t_end = time.perf_counter()
        if status not in USABLE or not np.all(np.isfinite(z)):
            status = status if status not in USABLE else "numerical_error"
            times["other"] += (t_end - t_start) - sum(times.values())
            return StepSolution(status, None, None, None, iterations=iteration, times=times, native_status=native,
                                info=info)
        z = np.clip(z, ocp.lbz, ocp.ubz)   # removes the QP's own bound tolerance only (<= eps)
        lam_z = np.zeros(ocp.nz)
        lam_z[bounded] = lam_b
        X, U = ocp.split(z)
        obj = self._cost(z, p)
        t_done = time.perf_counter()
        times["other"] += (t_done - t_start) - sum(times.values())
        if rti:   # the split a deployment runs: preparation before x_k arrives, feedback once it is known
            times["feedback"] = t_done - t_feedback
            times["prepare"] = t_feedback - t_start
        return StepSolution(status, Iterate(z, lam_g, lam_z), X, U, iterations=iteration, objective=obj,
                            times=times, native_status=native, info=info)

    def settings(self) -> dict:
        return {"backend": self.name, **self.opts, "qp": self.adapter.describe(), "compile": self.compile_info()}

    def close(self) -> None:
        self.adapter.close()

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
