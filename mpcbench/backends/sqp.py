"""Gauss-Newton SQP (to convergence) and RTI (one QP per control step) on the shared OCP.

Each iteration linearises the transcription at ``z`` (``ocp.linearization``, compiled once)
and solves, in the OCP's scaled variables,

    min 1/2 dz' H dz + grad' dz   s.t.   Jg dz = -g,   lbz - z <= dz <= ubz - z (bounded entries)

through a persistent QP adapter (`qp_adapters`: OSQP / ProxQP / Clarabel natively, or any
solver through the stateless ``qpsolvers`` route). ``H`` is the constant cost Hessian (the
Gauss-Newton choice: no constraint curvature).

Preset options (``[options]``):

- ``mode``: ``"sqp"`` iterates to convergence; ``"rti"`` takes exactly one full QP step per
  control step (status = that QP's status).
- ``qp_solver``: ``"osqp" | "proxqp" | "clarabel"`` (native) or any ``qpsolvers`` name.
- ``route``: ``"native"`` (default) or ``"qpsolvers"``.
- ``max_iter`` (30): SQP iterations. ``tol`` (1e-8): convergence when the KKT/step measure
  ``max(||dz||_inf, ||g(z)||_inf)`` (scaled units: thrust / limit, velocity / limit, m, rad)
  of an iteration's QP is at most ``tol``; that final step is taken in full.
  ``acceptable_tol`` (1e-6): the QP-accuracy floor. Once the measure is below it but no
  longer contracts (> 0.5 x the previous one), or the line search finds only round-off, the
  step is taken and the solve stops as ``inaccurate`` (usable); running out of iterations
  is ``inaccurate`` below it and ``max_iter`` above. (QPs solved to 1e-6 cannot always
  give steps below 1e-8: ProxQP floored at ~2e-8 on circle-2.)
- Line search (SQP only): backtracking (Armijo) on the L1 merit ``phi = J + mu ||g||_1``
  with ``mu = max(mu, merit_mu_factor * ||y_eq||_inf)`` (``y_eq`` the QP's equality
  multipliers; ``mu`` is reset each control step), sufficient decrease ``armijo`` (1e-4),
  ``backtrack`` factor (0.5), smallest step ``min_step`` (1e-4; if reached the step is taken
  and counted in ``info["ls_failures"]``). Multipliers move with the accepted step.
  ``full_step_tol`` (1e-4): when the line search fails with the measure below it, the full
  step is taken and the iteration goes on (near the solution the merit test rejects good
  Gauss-Newton steps: stalls at ~1e-6 were measured with DAQP, an exact QP solver, too).

``[native]`` is passed to the QP solver over the adapter's explicit defaults.
"""
from __future__ import annotations

import time

import numpy as np

from mpcbench.backends.base import Backend, SolverPreset, StepSolution
from mpcbench.backends.qp_adapters import NATIVE_ADAPTERS, make_adapter
from mpcbench.ocp import OCP, Iterate

DEFAULT_OPTIONS = {
    "mode": "sqp", "qp_solver": "osqp", "route": "native", "max_iter": 30, "tol": 1e-8, "acceptable_tol": 1e-6,
    "line_search": True, "armijo": 1e-4, "backtrack": 0.5, "min_step": 1e-4, "merit_mu_factor": 1.1,
    "full_step_tol": 1e-4,
}
_USABLE = ("optimal", "inaccurate")


class Sqp(Backend):
    """SQP / RTI over one persistent QP adapter."""

    name = "sqp"

    @classmethod
    def available(cls, preset: SolverPreset):
        opts = {**DEFAULT_OPTIONS, **preset.options}
        qp, route = opts["qp_solver"], opts["route"]
        if route == "qpsolvers":
            try:
                import qpsolvers
            except ImportError:
                return False, "qpsolvers is not installed (pip install qpsolvers)"
            if qp not in qpsolvers.available_solvers:
                return False, (f"QP solver {qp!r} not found by qpsolvers (available: "
                               f"{', '.join(qpsolvers.available_solvers)}); pip install 'qpsolvers[{qp}]'")
            return True, None
        if route != "native":
            return False, f"route must be 'native' or 'qpsolvers', got {route!r}"
        if qp not in NATIVE_ADAPTERS:
            return False, f"no native adapter for {qp!r} (native: {sorted(NATIVE_ADAPTERS)}); use route = \"qpsolvers\""
        module = {"osqp": "osqp", "proxqp": "proxsuite", "clarabel": "clarabel"}[qp]
        try:
            __import__(module)
        except ImportError:
            return False, f"{module} is not installed (pip install {module})"
        return True, None

    def __init__(self, ocp: OCP, preset: SolverPreset):
        super().__init__(ocp, preset)
        unknown = sorted(set(preset.options) - set(DEFAULT_OPTIONS))
        if unknown:
            raise ValueError(f"preset {preset.name!r}: unknown sqp option(s) {unknown}; known: {sorted(DEFAULT_OPTIONS)}")
        self.opts = {**DEFAULT_OPTIONS, **preset.options}
        if self.opts["mode"] not in ("sqp", "rti"):
            raise ValueError(f"preset {preset.name!r}: mode must be 'sqp' or 'rti', got {self.opts['mode']!r}")
        self.adapter = self._make_adapter()
        self.stateless = not self.adapter.persistent
        self.b = ocp.bounded
        self.nnz_J = len(ocp.Jg_rows)
        # merit pieces in one call, from the shared expressions (compiled once, nothing re-derived)
        import casadi as ca
        self._merit_fn = ca.Function("sqp_merit", [ocp.z_sym, ocp.p_sym],
                                     [ocp.J_expr, ca.sum1(ca.fabs(ocp.g_expr))])

    def _make_adapter(self):
        ocp = self.ocp
        return make_adapter(self.opts["qp_solver"], self.opts["route"], ocp.H, ocp.Jg_rows, ocp.Jg_cols,
                            ocp.ng, ocp.bounded, dict(self.preset.native))

    # ---- one linearisation, as plain arrays ----------------------------------------------------
    def _linearize(self, z, p):
        grad, g, Jg = self.ocp.linearization(z, p)
        Jv = np.asarray(Jg.nonzeros(), float)
        if Jv.size != self.nnz_J:   # cheap guard: the output must keep the structural pattern
            raise RuntimeError(f"linearization returned {Jv.size} Jacobian nonzeros, pattern has {self.nnz_J}")
        return np.asarray(grad, float).ravel(), np.asarray(g, float).ravel(), Jv

    def _merit(self, z, p, mu):
        J, g1 = self._merit_fn(z, p)
        return float(J) + mu * float(g1)

    def solve(self, p: np.ndarray, guess: Iterate) -> StepSolution:
        t_start = time.perf_counter()
        ocp, o, b = self.ocp, self.opts, self.b
        times = {"linearize": 0.0, "qp_build": 0.0, "qp_solve": 0.0, "other": 0.0}
        z = np.clip(np.asarray(guess.z, float), ocp.lbz, ocp.ubz)
        lam_g = np.zeros(ocp.ng) if guess.lam_g is None else np.asarray(guess.lam_g, float).copy()
        lam_b = np.zeros(len(b)) if guess.lam_z is None else np.asarray(guess.lam_z, float)[b].copy()
        rti = o["mode"] == "rti"
        max_iter = 1 if rti else int(o["max_iter"])
        mu, qp_iters, ls_fail, status, native, kkt, it = 0.0, 0, 0, "max_iter", "", np.inf, 0
        kkt_prev = np.inf
        zeros = np.zeros(ocp.nz)
        for it in range(1, max_iter + 1):
            t0 = time.perf_counter()
            grad, g, Jv = self._linearize(z, p)
            times["linearize"] += time.perf_counter() - t0
            lb, ub = ocp.lbz[b] - z[b], ocp.ubz[b] - z[b]
            r = self.adapter.solve(grad, Jv, -g, lb, ub, warm=(zeros, np.concatenate([lam_g, lam_b])))
            times["qp_build"] += r.build_s
            times["qp_solve"] += r.solve_s
            qp_iters += r.iterations
            native = r.native_status
            if r.status not in _USABLE or r.x is None:
                status = r.status
                break
            dz = r.x
            y_eq, y_b = (r.y[: ocp.ng], r.y[ocp.ng:]) if r.y is not None else (lam_g, lam_b)
            kkt = max(float(np.max(np.abs(dz))), float(np.max(np.abs(g))))
            if rti:
                z, lam_g, lam_b, status = z + dz, y_eq, y_b, r.status
                break
            alpha, floor = 1.0, False
            if kkt <= o["acceptable_tol"] and kkt > 0.5 * kkt_prev:
                floor = True   # no longer contracting: at the QP's accuracy floor, take the step and stop
            elif o["line_search"] and kkt > o["tol"]:
                tl = time.perf_counter()
                mu = max(mu, o["merit_mu_factor"] * float(np.max(np.abs(y_eq), initial=0.0)))
                g1 = float(np.sum(np.abs(g)))
                phi0 = float(self._merit_fn(z, p)[0]) + mu * g1
                D = float(grad @ dz) - mu * g1
                while True:
                    if self._merit(z + alpha * dz, p, mu) <= phi0 + o["armijo"] * alpha * D:
                        break
                    if alpha * o["backtrack"] < o["min_step"]:
                        ls_fail += 1
                        if kkt <= o["acceptable_tol"]:   # merit differences are round-off here
                            alpha, floor = 1.0, True
                        elif kkt <= o["full_step_tol"]:
                            # local region: the L1 merit rejects the full Gauss-Newton step (Maratos-like,
                            # measured on lemniscate-const / circle-2 / l-shape: stalls at |dz| ~ 1e-6 with an
                            # exact QP solver too); take the full step and keep iterating to tol
                            alpha = 1.0
                        break
                    alpha *= o["backtrack"]
                times["other"] += time.perf_counter() - tl
            z = z + alpha * dz
            lam_g = lam_g + alpha * (y_eq - lam_g)
            lam_b = lam_b + alpha * (y_b - lam_b)
            kkt_prev = kkt
            if kkt <= o["tol"]:
                status = r.status
                break
            if floor:
                status = "inaccurate"
                break
        else:
            status = "inaccurate" if kkt <= o["acceptable_tol"] else "max_iter"
        info = {"qp_iterations": qp_iters, "kkt": kkt, "ls_failures": ls_fail, "mu": mu}
        t_end = time.perf_counter()
        if status not in _USABLE or not np.all(np.isfinite(z)):
            status = status if status not in _USABLE else "numerical_error"
            times["other"] += (t_end - t_start) - sum(times.values())
            return StepSolution(status, None, None, None, iterations=it, times=times, native_status=native, info=info)
        z = np.clip(z, ocp.lbz, ocp.ubz)   # removes the QP's own bound tolerance only (<= eps)
        lam_z = np.zeros(ocp.nz)
        lam_z[b] = lam_b
        X, U = ocp.split(z)
        obj = float(ocp.cost(z, p))
        times["other"] += (time.perf_counter() - t_start) - sum(times.values())
        return StepSolution(status, Iterate(z, lam_g, lam_z), X, U, iterations=it, objective=obj, times=times,
                            native_status=native, info=info)

    def settings(self) -> dict:
        return {"backend": self.name, **self.opts, "qp": self.adapter.describe()}

    @staticmethod
    def versions() -> dict:
        import importlib.metadata as md
        out = {}
        for pkg in ("casadi", "osqp", "proxsuite", "clarabel", "qpsolvers"):
            try:
                out[pkg] = md.version(pkg)
            except md.PackageNotFoundError:
                pass
        return out
