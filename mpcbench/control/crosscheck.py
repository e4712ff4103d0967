"""`mpcbench crosscheck`: one problem, every backend, the same answer (or a loud report).

1. The reference preset (``ipopt``, tight tolerance; it must be a converged preset, never
   RTI) runs the closed loop; K steps evenly spaced over the run are recorded with their
   parameter vectors ``p`` and the reference solution.
2. Open-loop replay: those K parameter vectors, in order, go to every other backend built
   on the *same* `OCP` object. Each backend warm-starts from its own previous solution
   (shifted, as the controller does), never from the reference's.
3. Each returned solution is checked independently of its solver (`OCP.residuals`: RK4
   defects and bound violations recomputed from the returned trajectory) and compared with
   the reference: max |du0|, max |dU| [N], relative objective difference, statuses.
4. One recorded QP (the linearisation at the first sample) is solved by every QP solver
   and the solutions compared with each other.
5. RTI backends (one QP per step, not converged by design) are judged on closed-loop
   tracking instead, one-sided: not worse than the reference by more than a band (the
   stated tolerance or the spread of the converged backends' closed loops, whichever is
   wider). Their per-step |du0| is reported without a verdict.

`crosscheck` returns a plain record; `judge` (re)computes every verdict and its reason from
the record's numbers alone, so stored records can be re-judged; `crosscheck_rows` gives one
row per preset in the store's ``crosscheck.csv`` columns (`mpcbench.harness.store.schema`).
"""

from __future__ import annotations

from mpcbench.spec.names import GP_CONTROLLERS

from dataclasses import dataclass

import numpy as np

from mpcbench.backends import availability, make_backend
from mpcbench.backends.base import USABLE
from mpcbench.backends.presets import all_preset_names, get_preset
from mpcbench.control.controllers import MpcController
from mpcbench.errors import UserError
from mpcbench.ocp.nlp import Iterate
from mpcbench.spec.problem import Problem
from mpcbench.control.simulate import simulate, summarize


@dataclass(frozen=True)
class CrossTolerance:
    """Agreement tolerances (named settings; defaults documented in docs/crosscheck.md)."""

    du0_rel_range: float = 1e-4  # converged backends: |du0| <= this * thrust range (2 * limit) [N]
    qp_du_scaled: float = 1e-6  # QP solvers on one QP: |du| <= this, thrust in units of its limit
    rti_rmse_rel: float = 0.05  # RTI closed loop: pos RMSE at most 5 % ...
    rti_rmse_abs: float = 1e-3  # ... or 1 mm above the reference [m] (or the converged spread, if wider)
    dynamics: float = 1e-6  # max RK4 defect of a returned solution [state units]
    bounds: float = 1e-6  # max bound violation [N, m/s]


def is_rti(preset) -> bool:
    return preset.options.get("mode") == "rti"


class RecordingBackend:
    """A backend that passes every solve through and keeps ``(p, solution)`` at the chosen steps
    (counted from 0 in call order) whose solution is usable."""

    def __init__(self, backend, steps: set[int]):
        self.inner, self.steps, self.taken, self.calls = backend, steps, {}, 0

    def solve(self, p, guess):
        step = self.calls
        self.calls += 1
        sol = self.inner.solve(p, guess)
        if step in self.steps and sol.usable:  # a step the reference could not solve is not a sample
            self.taken[step] = (p.copy(), sol)
        return sol

    def __getattr__(self, name):  # settings(), timing split, ...: the wrapped backend's
        return getattr(self.inner, name)


def record_reference(problem: Problem, controller: str, support_size, ref_preset, samples: int):
    """Closed-loop reference run; returns (controller, result, list of (k, p, solution))."""
    ctl = MpcController(problem, controller, ref_preset, support_size)
    n_steps = problem.steps
    steps = set(np.linspace(0, n_steps - 1, min(samples, n_steps)).round().astype(int).tolist())
    recorder = RecordingBackend(ctl.backend, steps)
    ctl.backend = recorder
    log = simulate(problem, ctl)
    ctl.backend = recorder.inner
    res = summarize(problem, ctl, log, ctl.setup_s)
    return ctl, res, [(k, *recorder.taken[k]) for k in sorted(recorder.taken)]


def replay(ctl: MpcController, preset, recorded) -> dict:
    """Open-loop replay of the recorded parameter vectors to one backend."""
    ocp = ctl.ocp
    backend = make_backend(ocp, preset)
    rng_thrust = 2 * ctl.problem.thrust_limit
    prev = None
    du0, dU, drel, dyn, bnd, statuses = [], [], [], [], [], {}
    for k, p, ref in recorded:
        x0 = p[ocp.layout["x0"]]
        guess = ocp.shift(prev, x0) if prev is not None else Iterate(ocp.initial_guess(x0))
        try:
            sol = backend.solve(p, guess)
        except Exception:  # an exception is a recorded status, not a crash
            statuses["exception"] = statuses.get("exception", 0) + 1
            du0.append(np.inf)  # no solution: counted in failed_samples
            continue
        statuses[sol.status] = statuses.get(sol.status, 0) + 1
        if not sol.usable:
            du0.append(np.inf)
            continue
        prev = sol.iterate
        du0.append(float(np.max(np.abs(sol.U[0] - ref.U[0]))))
        dU.append(float(np.max(np.abs(sol.U - ref.U))))
        resid = ocp.residuals(sol.iterate.z, p)
        dyn.append(resid["dynamics"])
        bnd.append(resid["bounds"])
        j_ref = ocp.residuals(ref.iterate.z, p)["objective"]
        drel.append(abs(resid["objective"] - j_ref) / max(abs(j_ref), 1e-12))
    arr = np.asarray([d for d in du0 if np.isfinite(d)])  # over the samples that returned a usable solution
    return {
        "max_abs_du0_N": float(np.max(arr)) if len(arr) else None,
        "median_abs_du0_N": float(np.median(arr)) if len(arr) else None,
        "failed_samples": int(len(du0) - len(arr)),
        "max_abs_dU_N": max(dU) if dU else None,
        "rel_objective": max(drel) if drel else None,
        "max_dynamics_residual": max(dyn) if dyn else None,
        "max_bound_violation": max(bnd) if bnd else None,
        "statuses": statuses,
        "du0_limit_N": None,
        "thrust_range_N": rng_thrust,
    }


def qp_agreement(ctl: MpcController, recorded, tol: CrossTolerance) -> dict:
    """Solve the QP linearised at the first recorded sample's reference solution with every QP solver."""
    try:
        from mpcbench.backends.qp import agreement_solvers, make_adapter
        import qpsolvers  # noqa: F401
    except ImportError as exc:
        return {"passed": None, "reason": f"{exc} (pip install 'mpcbench[qp]')"}
    ocp = ctl.ocp
    k, p, ref = recorded[0]
    x0 = p[ocp.layout["x0"]]
    z = ocp.initial_guess(x0)  # a cold linearisation point: the hardest QP of the run
    grad, g, Jg = ocp.linearization(z, p)
    q, beq, Jv = np.asarray(grad).ravel(), -np.asarray(g).ravel(), np.asarray(Jg.nonzeros()).ravel()
    b = ocp.bounded
    lb, ub = ocp.lbz[b] - z[b], ocp.ubz[b] - z[b]
    sols, info = {}, {}
    routes, dropped = agreement_solvers()  # (label, solver, route, tight settings); left out: label -> why
    for name, solver, route, tight in routes:
        try:
            ad = make_adapter(
                solver, route, ocp.H, ocp.Jg_rows, ocp.Jg_cols, ocp.ng, b, tight, structure=ocp.qp_structure
            )
            r = ad.solve(q, Jv, beq, lb, ub)
        except Exception as exc:
            info[name] = {"status": "exception", "reason": str(exc)[:200]}
            continue
        info[name] = {"status": r.status, "iterations": r.iterations}
        if r.x is not None and r.status in USABLE:
            sols[name] = np.asarray(r.x)
    nU = (ocp.N + 1) * ocp.nx
    names = sorted(sols)
    worst = 0.0
    pairs = {}
    for i, a in enumerate(names):
        for bname in names[i + 1 :]:
            d = float(np.max(np.abs(sols[a][nU:] - sols[bname][nU:])))
            pairs[f"{a} vs {bname}"] = d
            worst = max(worst, d)
    out = {
        "step": k,
        "linearised_at": "cold start (x0 held, zero thrust)",
        "settings": {name: tight for name, _, _, tight in routes},
        "solvers": info,
        "dropped": dropped,
        "max_abs_du_scaled": worst,
        "pairs": pairs,
        "tolerance": tol.qp_du_scaled,
        "passed": bool(worst <= tol.qp_du_scaled) if len(names) >= 2 else None,
    }
    if len(names) < 2:
        out["reason"] = f"fewer than two QP solvers returned a solution ({names}); nothing to compare"
    return out


def crosscheck(
    problem: Problem,
    controller: str = "offline-gp-mpc",
    support_size: int | None = 20,
    samples: int = 20,
    reference: str = "ipopt",
    presets: list[str] | None = None,
    tol: CrossTolerance = CrossTolerance(),
    solvers_dir=None,
    closed_loop: bool = False,
) -> dict:
    """Cross-check every preset against ``reference``; ``closed_loop`` also runs each converged
    backend in closed loop (RTI presets always are) and records its tracking and step times.

    Returns the record: per preset its numbers, ``verdict`` (pass | fail | skipped) and
    ``reason``; ``passed`` overall. Raises `UserError` for an RTI reference.
    """
    ref_preset = get_preset(reference, solvers_dir)
    if is_rti(ref_preset):
        raise UserError(
            f"--reference {reference}: expected a converged preset (RTI takes one QP per step; it is "
            f'judged against a reference and cannot be one), got mode = "rti"'
        )
    if controller not in GP_CONTROLLERS:
        support_size = None
    ctl, ref_res, recorded = record_reference(problem, controller, support_size, ref_preset, samples)
    names = presets or all_preset_names(solvers_dir)
    lim = tol.du0_rel_range * 2 * problem.thrust_limit
    out = {
        "problem": problem.id,
        "controller": controller,
        "support_size": ctl.support_size,
        "gp_seed": problem.gp.seed if ctl.model == "gp" else None,
        "reference": reference,
        "samples": len(recorded),
        "sample_steps": [k for k, _, _ in recorded],
        "tolerances": tol.__dict__,
        "reference_metrics": ref_res["metrics"],
        "reference_solve_time_ms": ref_res["solve_time_ms"],
        "reference_failures": ref_res["failures"],
        "backends": {},
    }
    for name in names:
        if name == reference:
            continue
        preset = get_preset(name, solvers_dir)
        ok, why = availability(preset)
        if not ok:
            out["backends"][name] = {"passed": None, "reason": why}
            continue
        if preset.backend == "exported":  # a whole controller: its closed loop, beside its Python twin's
            try:
                out["backends"][name] = exported_entry(problem, controller, support_size, preset, ref_res)
            except UserError as exc:  # exported for another configuration: skipped, saying which
                out["backends"][name] = {"passed": None, "reason": str(exc)}
            continue
        entry = replay(ctl, preset, recorded)
        entry["du0_limit_N"] = lim
        entry["mode"] = "rti" if is_rti(preset) else "converged"
        if is_rti(preset) or closed_loop:
            cl = MpcController(problem, controller, preset, support_size, ocp=ctl.ocp)
            res = summarize(problem, cl, simulate(problem, cl), 0.0)
            entry["closed_loop"] = {
                "pos_rmse": res["metrics"]["pos_rmse"],
                "reference_pos_rmse": ref_res["metrics"]["pos_rmse"],
                "yaw_rmse": res["metrics"]["yaw_rmse"],
                "reference_yaw_rmse": ref_res["metrics"]["yaw_rmse"],
                "failures": res["failures"],
                "statuses": res["statuses"],
                "solve_time_ms": res["solve_time_ms"],
            }
        out["backends"][name] = entry
    out["qp_agreement"] = qp_agreement(ctl, recorded, tol)
    return judge(out, tol)


def python_twin(problem: Problem, controller: str, preset, support_size=None) -> MpcController:
    """The Python controller of the deployment an exported project (``preset``: ``backend = "exported"``) was
    written from: the deployment's preset and its pinned GP model (the file's bytes checked against the
    SHA-256 the export recorded), both read from the project's export.json, on ``problem``."""
    from mpcbench.backends.base import SolverPreset
    from mpcbench.backends.exported import MANIFEST, project_dir, read_manifest
    from mpcbench.control.controllers import gp_output_names
    from mpcbench.model import gp_record

    d = project_dir(preset)
    man, bad = read_manifest(d)
    if bad:
        raise UserError(f"{preset.source}: {bad[0]}: expected {bad[1]}, got {bad[2]}")
    assert man is not None
    p = man["preset"]
    twin_preset = SolverPreset(
        p["name"], p["backend"], p.get("description", ""), p["options"], p["native"], f"{d / MANIFEST}: preset"
    )
    pm = None
    if man.get("gp_model_file"):
        veh = problem.vehicle
        f = man["gp_model_file"]
        pm = gp_record.load_pinned(
            f["path"], f["sha256"], n_in=len(veh.gp_input_names), n_out=len(gp_output_names(veh))
        )
    return MpcController(problem, controller, twin_preset, support_size, gp_model=pm)


def exported_entry(problem: Problem, controller: str, support_size, preset, ref_res: dict) -> dict:
    """The cross-check of an exported controller: its closed loop through ctypes (judged as an RTI preset's,
    against the reference) and the closed loop of its Python twin (`python_twin`) on the same problem, whose
    position RMSE it must equal within `exported.TOLERANCE_M` (online GP-MPC: reported, not judged; its loop
    amplifies the rounding of alpha's refit, docs/export.md)."""
    from mpcbench.control.exported import TOLERANCE_M, ExportedController

    ctl = ExportedController.from_preset(problem, controller, preset, support_size)
    try:
        log = simulate(problem, ctl)
        res = summarize(problem, ctl, log, 0.0)
    finally:
        ctl.close()
    twin = python_twin(problem, controller, preset, support_size)
    try:
        tlog = simulate(problem, twin)
        tres = summarize(problem, twin, tlog, 0.0)
    finally:
        twin.backend.close()
    diff = abs(res["metrics"]["pos_rmse"] - tres["metrics"]["pos_rmse"])
    return {
        "mode": "exported",
        "statuses": res["statuses"],
        "failed_samples": 0,
        "closed_loop": {
            "pos_rmse": res["metrics"]["pos_rmse"],
            "reference_pos_rmse": ref_res["metrics"]["pos_rmse"],
            "yaw_rmse": res["metrics"]["yaw_rmse"],
            "reference_yaw_rmse": ref_res["metrics"]["yaw_rmse"],
            "failures": res["failures"],
            "statuses": res["statuses"],
            "solve_time_ms": res["solve_time_ms"],
        },
        "twin": {
            "preset": twin.preset.name,
            "pos_rmse": tres["metrics"]["pos_rmse"],
            "pos_rmse_diff_m": diff,
            "max_du_N": float(np.max(np.abs(log.U - tlog.U))),
            "tolerance_m": None if controller == "online-gp-mpc" else TOLERANCE_M,
            "solve_time_ms": tres["solve_time_ms"],
        },
    }


def _judge_exported(b: dict, band: dict) -> list[str]:
    """An exported controller: the RTI rule on its closed loop, and its twin's position RMSE (where bounded)."""
    fails = _judge_rti(b, band)
    tw = b["twin"]
    if tw["tolerance_m"] is not None and not tw["pos_rmse_diff_m"] <= tw["tolerance_m"]:
        fails.append(
            f"closed-loop pos RMSE {b['closed_loop']['pos_rmse']:.9g} m differs from its Python twin's "
            f"({tw['preset']}, {tw['pos_rmse']:.9g} m) by {tw['pos_rmse_diff_m']:.2e} m > {tw['tolerance_m']:.0e} m"
        )
    return fails


def rti_band(record: dict, tol: CrossTolerance) -> dict:
    """The one-sided RTI band [m]: the stated tolerance, or the spread of the converged backends'
    closed-loop pos RMSE (reference included; closed loops with a failed step left out), whichever
    is wider."""
    r_ref = record["reference_metrics"]["pos_rmse"]
    conv = [r_ref] + [
        b["closed_loop"]["pos_rmse"]
        for b in record["backends"].values()
        if b.get("mode") == "converged" and b.get("closed_loop") and not b["closed_loop"]["failures"]
    ]
    stated = max(tol.rti_rmse_rel * r_ref, tol.rti_rmse_abs)
    spread = max(conv) - min(conv)
    return {
        "band_m": max(stated, spread),
        "stated_m": stated,
        "converged_spread_m": spread,
        "converged_in_spread": len(conv),
    }


def _judge_converged(b: dict, tol: CrossTolerance) -> list[str]:
    fails = []
    if b["failed_samples"]:
        fails.append(
            f"{b['failed_samples']} replayed sample(s) without a usable solution "
            f"(statuses {', '.join(f'{k} {v}' for k, v in b['statuses'].items())})"
        )
    du0 = b["max_abs_du0_N"]
    if du0 is None:
        fails.append("no usable solution on any sample")
    elif du0 > b["du0_limit_N"]:
        fails.append(f"max |du0| {du0:.2e} N > limit {b['du0_limit_N']:.2e} N")
    for key, limit, what in (
        ("max_dynamics_residual", tol.dynamics, "RK4 defect"),
        ("max_bound_violation", tol.bounds, "bound violation"),
    ):
        if b[key] is not None and b[key] > limit:
            fails.append(f"{what} {b[key]:.2e} > {limit:.0e}")
    return fails


def _judge_rti(b: dict, band: dict) -> list[str]:
    cl = b.get("closed_loop")
    if cl is None:
        return ["no closed-loop run (RTI is judged on closed-loop tracking)"]
    fails = []
    if cl["failures"]:
        fails.append(f"{cl['failures']} closed-loop step(s) without a usable solution")
    limit = cl["reference_pos_rmse"] + band["band_m"]
    if cl["pos_rmse"] > limit:
        fails.append(
            f"closed-loop pos RMSE {cl['pos_rmse']:.4f} m > reference {cl['reference_pos_rmse']:.4f} m "
            f"+ band {band['band_m']:.4f} m (stated {band['stated_m']:.4f}, converged spread "
            f"{band['converged_spread_m']:.4f})"
        )
    return fails


def _notes(b: dict) -> list[str]:
    """Facts a reader should see that are not part of the verdict."""
    notes = []
    if b["statuses"].get("inaccurate"):
        notes.append(f"{b['statuses']['inaccurate']} of {sum(b['statuses'].values())} replayed samples inaccurate")
    tw = b.get("twin")
    if tw:
        notes.append(
            f"Python twin {tw['preset']}: pos RMSE {tw['pos_rmse']:.9g} m, |diff| {tw['pos_rmse_diff_m']:.1e} m, "
            f"max |du| {tw['max_du_N']:.1e} N"
            + ("" if tw["tolerance_m"] is not None else " (online GP-MPC: not judged, docs/export.md)")
        )
    cl = b.get("closed_loop")
    if cl and b["mode"] == "converged" and cl["failures"]:
        notes.append(
            f"closed loop: {cl['failures']} step(s) without a usable solution "
            f"({', '.join(f'{k} {v}' for k, v in cl['statuses'].items() if k not in USABLE)}), "
            f"pos RMSE {cl['pos_rmse']:.4f} vs {cl['reference_pos_rmse']:.4f} m (not judged)"
        )
    return notes


def judge(record: dict, tol: CrossTolerance | None = None) -> dict:
    """Set every backend's ``verdict``, ``reason``, ``notes`` and the record's ``passed`` from the
    record's numbers (tolerances from the record unless given); returns the record."""
    tol = tol or CrossTolerance(**record["tolerances"])
    record["tolerances"] = dict(tol.__dict__)
    band = rti_band(record, tol)
    record["rti_band"] = band
    failed = []
    for name, b in record["backends"].items():
        if b.get("mode") is None:  # unavailable: skipped, its reason is the install hint
            b.update(verdict="skipped", passed=None)
            continue
        if b["mode"] == "exported":
            fails = _judge_exported(b, band)
        else:
            fails = _judge_rti(b, band) if b["mode"] == "rti" else _judge_converged(b, tol)
        b.update(verdict="fail" if fails else "pass", passed=not fails, reason="; ".join(fails), notes=_notes(b))
        if fails:
            failed.append(f"{name}: {b['reason']}")
    qa = record["qp_agreement"]
    if qa.get("passed") is False:
        qa["reason"] = f"max |du| {qa['max_abs_du_scaled']:.2e} (scaled) > tolerance {qa['tolerance']:.0e}"
        failed.append(f"QP agreement: {qa['reason']}")
    compared = [b for b in record["backends"].values() if b["passed"] is not None]
    if not compared:
        failed.append("no backend was available to compare")
    record["passed"] = not failed
    record["reason"] = "; ".join(failed)
    return record


def crosscheck_rows(record: dict) -> list[dict]:
    """One row per preset (the reference first) with the `CROSSCHECK_COLUMNS` fields a record
    knows: problem, controller, support_size, gp_seed, preset, reference, verdict, reason,
    max_du0_N, max_defect, max_bound_violation, closed_loop_pos_rmse, reference_pos_rmse."""
    r_ref = record["reference_metrics"]["pos_rmse"]
    base = {
        "problem": record["problem"],
        "controller": record["controller"],
        "support_size": record["support_size"],
        "gp_seed": record.get("gp_seed"),
        "reference": record["reference"],
        "reference_pos_rmse": r_ref,
    }
    rows = [
        {
            **base,
            "preset": record["reference"],
            "verdict": "reference",
            "reason": "",
            "max_du0_N": None,
            "max_defect": None,
            "max_bound_violation": None,
            "closed_loop_pos_rmse": r_ref,
        }
    ]
    for name, b in record["backends"].items():
        cl = b.get("closed_loop")
        rows.append(
            {
                **base,
                "preset": name,
                "verdict": b["verdict"],
                "reason": b.get("reason", ""),
                "max_du0_N": b.get("max_abs_du0_N"),
                "max_defect": b.get("max_dynamics_residual"),
                "max_bound_violation": b.get("max_bound_violation"),
                "closed_loop_pos_rmse": cl["pos_rmse"] if cl else None,
            }
        )
    return rows
