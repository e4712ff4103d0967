"""`mpcbench crosscheck`: one problem, every backend, the same answer (or a loud report).

1. The reference preset (``ipopt``, tight tolerance) runs the closed loop; K steps evenly
   spaced over the run are recorded with their parameter vectors ``p`` and the reference
   solution.
2. Open-loop replay: those K parameter vectors, in order, go to every other backend built
   on the *same* `OCP` object. Each backend warm-starts from its own previous solution
   (shifted, as the controller does), never from the reference's.
3. Each returned solution is checked independently of its solver (`OCP.residuals`: RK4
   defects and bound violations recomputed from the returned trajectory) and compared with
   the reference: max |du0|, max |dU| [N], relative objective difference, statuses.
4. One recorded QP (the linearisation at the first sample) is solved by every QP solver
   and the solutions compared with each other.
5. RTI backends (one QP per step, not converged by design) are compared on closed-loop
   tracking instead; their per-step |du0| distribution is reported without pass/fail.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpcbench.backends import availability, make_backend
from mpcbench.backends.base import USABLE
from mpcbench.spec.catalog import all_preset_names, get_preset
from mpcbench.control.controllers import MpcController
from mpcbench.errors import UserError
from mpcbench.ocp import Iterate
from mpcbench.spec.problem import Problem
from mpcbench.control.simulate import simulate, summarize


@dataclass(frozen=True)
class CrossTolerance:
    """Agreement tolerances (named settings; defaults documented in the README)."""

    du0_rel_range: float = 1e-4     # converged backends: |du0| <= this * thrust range (2 * limit) [N]
    qp_du_scaled: float = 1e-6      # QP solvers on one QP: |du| <= this, thrust in units of its limit
    rti_rmse_rel: float = 0.05      # RTI closed loop: pos RMSE within 5 % ...
    rti_rmse_abs: float = 1e-3      # ... or 1 mm of the reference [m]
    dynamics: float = 1e-6          # max RK4 defect of a returned solution [state units]
    bounds: float = 1e-6            # max bound violation [N, m/s]


def is_rti(preset) -> bool:
    return preset.options.get("mode") == "rti"


def record_reference(problem: Problem, controller: str, support_size, ref_preset, samples: int):
    """Closed-loop reference run; returns (controller, result, list of (k, p, Iterate, solution))."""
    ctl = MpcController(problem, controller, ref_preset, support_size)
    taken = {}
    K = problem.steps
    idx = set(np.linspace(0, K - 1, min(samples, K)).round().astype(int).tolist())
    orig = ctl.backend.solve
    state = {"k": 0}

    def spy(p, guess):
        try:
            sol = orig(p, guess)
            if state["k"] in idx and sol.usable:   # a step the reference could not solve is not a sample
                taken[state["k"]] = (p.copy(), sol)
            return sol
        finally:
            state["k"] += 1

    ctl.backend.solve = spy
    log = simulate(problem, ctl)
    ctl.backend.solve = orig
    res = summarize(problem, ctl, log, ctl.setup_s)
    return ctl, res, [(k, *taken[k]) for k in sorted(taken)]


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
        except Exception:   # an exception is a recorded status, not a crash
            statuses["exception"] = statuses.get("exception", 0) + 1
            du0.append(np.inf)   # no solution: counted in failed_samples
            continue
        statuses[sol.status] = statuses.get(sol.status, 0) + 1
        if not sol.usable:
            du0.append(np.inf)
            continue
        prev = sol.iterate
        du0.append(float(np.max(np.abs(sol.U[0] - ref.U[0]))))
        dU.append(float(np.max(np.abs(sol.U - ref.U))))
        r = ocp.residuals(sol.iterate.z, p)
        dyn.append(r["dynamics"])
        bnd.append(r["bounds"])
        jr = ocp.residuals(ref.iterate.z, p)["objective"]
        drel.append(abs(r["objective"] - jr) / max(abs(jr), 1e-12))
    arr = np.asarray([d for d in du0 if np.isfinite(d)])   # over the samples that returned a usable solution
    return {"max_abs_du0_N": float(np.max(arr)) if len(arr) else None,
            "median_abs_du0_N": float(np.median(arr)) if len(arr) else None,
            "failed_samples": int(len(du0) - len(arr)),
            "max_abs_dU_N": max(dU) if dU else None, "rel_objective": max(drel) if drel else None,
            "max_dynamics_residual": max(dyn) if dyn else None, "max_bound_violation": max(bnd) if bnd else None,
            "statuses": statuses, "du0_limit_N": None, "thrust_range_N": rng_thrust}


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
    z = ocp.initial_guess(x0)            # a cold linearisation point: the hardest QP of the run
    grad, g, Jg = ocp.linearization(z, p)
    q, beq, Jv = np.asarray(grad).ravel(), -np.asarray(g).ravel(), np.asarray(Jg.nonzeros()).ravel()
    b = ocp.bounded
    lb, ub = ocp.lbz[b] - z[b], ocp.ubz[b] - z[b]
    sols, info = {}, {}
    routes, dropped = agreement_solvers()   # (label, solver, route, tight settings); left out: label -> why
    for name, solver, route, tight in routes:
        try:
            ad = make_adapter(solver, route, ocp.H, ocp.Jg_rows, ocp.Jg_cols, ocp.ng, b, tight)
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
        for bname in names[i + 1:]:
            d = float(np.max(np.abs(sols[a][nU:] - sols[bname][nU:])))
            pairs[f"{a} vs {bname}"] = d
            worst = max(worst, d)
    out = {"step": k, "linearised_at": "cold start (x0 held, zero thrust)",
           "settings": {name: tight for name, _, _, tight in routes}, "solvers": info, "dropped": dropped,
           "max_abs_du_scaled": worst, "pairs": pairs, "tolerance": tol.qp_du_scaled,
           "passed": bool(worst <= tol.qp_du_scaled) if len(names) >= 2 else None}
    if len(names) < 2:
        out["reason"] = f"fewer than two QP solvers returned a solution ({names}); nothing to compare"
    return out


def crosscheck(problem: Problem, controller: str = "offline-gp-mpc", support_size: int | None = 20,
               samples: int = 20, reference: str = "ipopt", presets: list[str] | None = None,
               tol: CrossTolerance = CrossTolerance(), solvers_dir=None, closed_loop: bool = False) -> dict:
    """Cross-check every preset against ``reference``; ``closed_loop`` also runs each converged
    backend in closed loop (RTI presets always are) and records its tracking and step times."""
    if controller not in ("offline-gp-mpc", "online-gp-mpc"):
        support_size = None
    ref_preset = get_preset(reference, solvers_dir)
    ctl, ref_res, recorded = record_reference(problem, controller, support_size, ref_preset, samples)
    names = presets or all_preset_names(solvers_dir)
    lim = tol.du0_rel_range * 2 * problem.thrust_limit
    out = {"problem": problem.id, "controller": controller, "support_size": ctl.support_size,
           "reference": reference, "samples": len(recorded), "sample_steps": [k for k, _, _ in recorded],
           "tolerances": tol.__dict__, "reference_metrics": ref_res["metrics"],
           "reference_solve_time_ms": ref_res["solve_time_ms"], "backends": {}}
    for name in names:
        if name == reference:
            continue
        preset = get_preset(name, solvers_dir)
        ok, why = availability(preset)
        if not ok:
            out["backends"][name] = {"passed": None, "reason": why}
            continue
        entry = replay(ctl, preset, recorded)
        entry["du0_limit_N"] = lim
        failed_status = entry["failed_samples"]
        if is_rti(preset) or closed_loop:
            cl = MpcController(problem, controller, preset, support_size, ocp=ctl.ocp)
            res = summarize(problem, cl, simulate(problem, cl), 0.0)
            r_ref, r = ref_res["metrics"]["pos_rmse"], res["metrics"]["pos_rmse"]
            entry["closed_loop"] = {"pos_rmse": r, "reference_pos_rmse": r_ref, "yaw_rmse": res["metrics"]["yaw_rmse"],
                                    "reference_yaw_rmse": ref_res["metrics"]["yaw_rmse"], "failures": res["failures"],
                                    "statuses": res["statuses"], "solve_time_ms": res["solve_time_ms"]}
        if is_rti(preset):
            entry["mode"] = "rti"
            entry["passed"] = bool(res["failures"] == 0 and abs(r - r_ref) <= max(tol.rti_rmse_rel * r_ref,
                                                                                      tol.rti_rmse_abs))
        else:
            entry["mode"] = "converged"
            entry["passed"] = bool(failed_status == 0 and entry["max_abs_du0_N"] is not None
                                   and entry["max_abs_du0_N"] <= lim
                                   and entry["max_dynamics_residual"] <= tol.dynamics
                                   and entry["max_bound_violation"] <= tol.bounds)
        out["backends"][name] = entry
    out["qp_agreement"] = qp_agreement(ctl, recorded, tol)
    compared = [b for b in out["backends"].values() if b["passed"] is not None]
    out["passed"] = bool(compared and all(b["passed"] for b in compared)
                         and out["qp_agreement"].get("passed") is not False)
    return out


def _fmt(v, spec=".2e"):
    return "-" if v is None else format(v, spec)


def crosscheck_command(args) -> int:
    from mpcbench.spec.catalog import get_problem
    from mpcbench.util.io import write_json
    pb = get_problem(args.problem, args.problems_dir)
    if args.samples < 1:
        raise UserError(f"--samples: expected an integer >= 1, got {args.samples}")
    if args.support_size is not None and args.support_size < 1:
        raise UserError(f"--support-size: expected an integer >= 1, got {args.support_size}")
    presets = args.solvers.split(",") if args.solvers else None
    res = crosscheck(pb, args.controller, args.support_size, args.samples, args.reference, presets,
                     solvers_dir=args.solvers_dir, closed_loop=args.closed_loop)
    print(f"crosscheck {pb.id} / {args.controller} (M = {res['support_size'] or '-'}), reference {args.reference}, "
          f"{res['samples']} samples; reference pos RMSE {res['reference_metrics']['pos_rmse']:.4f} m")
    hdr = f"{'backend':24s} {'mode':9s} {'passed':7s} {'max|du0| N':>11s} {'max|dU| N':>10s} {'rel obj':>9s} " \
          f"{'dyn res':>9s} {'bound viol':>10s}  statuses / note"
    print(hdr)
    print("-" * len(hdr))
    for name, b in res["backends"].items():
        if b["passed"] is None:
            print(f"{name:24s} {'-':9s} {'skipped':7s} {'':>11s} {'':>10s} {'':>9s} {'':>9s} {'':>10s}  {b['reason']}")
            continue
        note = ", ".join(f"{k}={v}" for k, v in b["statuses"].items())
        if b["failed_samples"]:
            note += f"; {b['failed_samples']} sample(s) without a usable solution"
        if b.get("closed_loop") and b["mode"] == "converged":
            cl = b["closed_loop"]
            note += f"; closed loop: pos RMSE {cl['pos_rmse']:.4f} vs {cl['reference_pos_rmse']:.4f}"
        elif b.get("closed_loop"):
            cl = b["closed_loop"]
            note += (f"; judged on closed-loop pos RMSE {cl['pos_rmse']:.4f} vs {cl['reference_pos_rmse']:.4f} "
                     "(one QP per step: its du0 is reported, not judged)")
        print(f"{name:24s} {b['mode']:9s} {str(b['passed']):7s} {_fmt(b['max_abs_du0_N']):>11s} "
              f"{_fmt(b['max_abs_dU_N']):>10s} {_fmt(b['rel_objective']):>9s} {_fmt(b['max_dynamics_residual']):>9s} "
              f"{_fmt(b['max_bound_violation']):>10s}  {note}")
    qa = res["qp_agreement"]
    if qa.get("passed") is None:
        print(f"QP agreement: skipped ({qa.get('reason')})")
    else:
        print(f"QP agreement on one QP (step {qa['step']}): max |du| {qa['max_abs_du_scaled']:.2e} (scaled), "
              f"tolerance {qa['tolerance']:.0e}: {'passed' if qa['passed'] else 'FAILED'}; "
              + ", ".join(f"{k}: {v['status']}" for k, v in qa["solvers"].items())
              + "".join(f"; left out {k}: {why}" for k, why in qa.get("dropped", {}).items()))
    print(f"overall: {'PASSED' if res['passed'] else 'FAILED'}")
    if args.json:
        write_json(args.json, res)
        print(f"wrote {args.json}")
    return 0 if res["passed"] else 1


def render_summary(directory) -> str:
    """Markdown summary of every crosscheck JSON in ``directory`` (regenerates reports/crosscheck/README.md)."""
    import json
    from pathlib import Path
    files = sorted(Path(directory).glob("*.json"))
    runs = [json.loads(f.read_text()) for f in files]
    if not runs:
        return "no crosscheck results\n"
    presets = list(runs[0]["backends"])
    L = ["# Cross-check of every backend against the IPOPT reference", "",
         "Regenerate with `python -c \"from mpcbench.studies.crosscheck import render_summary; "
         "print(render_summary('reports/crosscheck'), end='')\" > reports/crosscheck/README.md`.",
         "Each JSON: `mpcbench crosscheck PROBLEM --controller C --samples 20 --closed-loop --solvers "
         + ",".join(presets) + " --json PROBLEM_C.json` (reference `ipopt`; M = 20 for offline-gp-mpc).", "",
         "## Open-loop replay: max |du0| [N] against the reference (converged backends; limit 1e-4 x thrust range "
         "= 0.012 N), and the QP agreement (max |du|, thrust in units of its limit)", "",
         "| case | passed | QP agreement | " + " | ".join(presets) + " |", "|---" * (len(presets) + 3) + "|"]
    for d in runs:
        cells = []
        for p in presets:
            b = d["backends"].get(p, {"passed": None})
            if b["passed"] is None:
                cells.append("skipped")
            elif b["mode"] == "rti":
                cells.append(f"({b['max_abs_du0_N']:.1e})" + ("" if b["passed"] else " FAIL"))
            else:
                cells.append(f"{b['max_abs_du0_N']:.1e}" + ("" if b["passed"] else " FAIL"))
        L.append(f"| {d['problem']} / {d['controller']} | {d['passed']} | "
                 f"{d['qp_agreement'].get('max_abs_du_scaled', float('nan')):.1e} | " + " | ".join(cells) + " |")
    L += ["", "RTI cells in brackets: one QP per step by design; its |du0| is reported, not judged (RTI is judged on "
          "closed-loop tracking below).", "",
          "## Closed loop: position RMSE [m] of each backend (reference `ipopt` first)", "",
          "| case | ipopt | " + " | ".join(presets) + " |", "|---" * (len(presets) + 2) + "|"]
    for d in runs:
        cells = []
        for p in presets:
            cl = d["backends"].get(p, {}).get("closed_loop")
            cells.append("-" if cl is None else f"{cl['pos_rmse']:.4f}" + (f" ({cl['failures']} fail)" if cl["failures"]
                                                                             else ""))
        L.append(f"| {d['problem']} / {d['controller']} | {d['reference_metrics']['pos_rmse']:.4f} | "
                 + " | ".join(cells) + " |")
    L += ["", "## Closed loop: median / p99 step time [ms] (one run each, this machine)", "",
          "| case | ipopt | " + " | ".join(presets) + " |", "|---" * (len(presets) + 2) + "|"]
    for d in runs:
        cells = []
        for p in presets:
            cl = d["backends"].get(p, {}).get("closed_loop")
            cells.append("-" if cl is None else f"{cl['solve_time_ms']['median']:.1f} / {cl['solve_time_ms']['p99']:.1f}")
        rt = d.get("reference_solve_time_ms") or {}
        ref = f"{rt['median']:.1f} / {rt['p99']:.1f}" if rt else "-"
        L.append(f"| {d['problem']} / {d['controller']} | {ref} | " + " | ".join(cells) + " |")
    n_pass = sum(d["passed"] for d in runs)
    L += ["", f"{n_pass} of {len(runs)} cases passed.", "", "## Statuses over all replayed samples", ""]
    for p in presets:
        tot: dict = {}
        for d in runs:
            for s, n in d["backends"].get(p, {}).get("statuses", {}).items():
                tot[s] = tot.get(s, 0) + n
        L.append(f"- {p}: " + ", ".join(f"{s} {n}" for s, n in sorted(tot.items())))
    return "\n".join(L) + "\n"
