"""The exported library in the closed loop, beside the Python controller of the same deployment:
the same simulator drives both, the trajectories are compared (position RMSE, every thrust) and the step
times (x_k in, u_k out, as `mpcbench run` measures them) are reported side by side.

The bound on the position RMSE difference is `TOLERANCE_M` (the loops agree to rounding), except for the
online GP: its closed loop amplifies rounding in alpha (two Python refits of the same posterior already end
up thrusts apart, docs/export.md), so its bound is `online_tolerance_m`: one resolution step of the
selection's score in pos_rmse (a difference that cannot move the pick), and the spread between the two
Python refits is measured beside it."""

from __future__ import annotations

from pathlib import Path

from mpcbench.control.exported import TOLERANCE_M as TOLERANCE_M  # [m], controllers without an online model


def online_tolerance_m(problem) -> tuple[float, str]:
    """(bound [m], why) for the online GP's closed loop on ``problem``: the selection's resolution times its
    default position scale (`scales.POS_SCALE_FRACTION` of the reference extent), in metres."""
    import numpy as np

    from mpcbench.harness.plan.rule import RESOLUTION
    from mpcbench.harness.select.scales import POS_SCALE_FRACTION

    X = problem.reference.at(np.arange(problem.steps) * problem.dt)
    pos = X[:, : problem.vehicle.npos]
    extent = float(np.linalg.norm(pos.max(axis=0) - pos.min(axis=0)))
    tol = RESOLUTION * POS_SCALE_FRACTION * extent
    return tol, (
        f"the selection's resolution {RESOLUTION:g} x the position scale ({100 * POS_SCALE_FRACTION:g} % of the "
        f"reference extent {extent:.3f} m) = {tol:.3g} m: the online GP's loop amplifies rounding"
    )


def closed_loop_check(project, deployment, problem=None, problems_dir=None) -> dict:
    """Run the deployment on ``problem`` twice, through Python (`run_deployment`, what `run --config` runs)
    and through the exported ``libmpcb.so`` by ctypes (`ExportedController`); ``problem`` defaults to the
    export's. Returns the metrics of both, their differences and the step-time summaries [ms]."""
    import json

    import numpy as np

    from mpcbench.control.exported import ExportedController
    from mpcbench.control.metrics import time_summary_ms, tracking_metrics
    from mpcbench.control.simulate import simulate
    from mpcbench.export.build import build
    from mpcbench.export.project import MANIFEST
    from mpcbench.harness.select.deploy import deployed_problem, load_deployment, run_deployment
    from mpcbench.spec.catalog import get_problem

    project = Path(project)
    man = json.loads((project / MANIFEST).read_text())
    br = build(project, ("shared",))
    if not br.ok:
        raise RuntimeError(f"make -C {project} shared failed:\n{br.output}")
    dep = load_deployment(deployment)
    pb0 = get_problem(str(problem or man["problem"]), problems_dir)
    py_res, py_log, py_ctl, pb = run_deployment(dep, pb0)
    ctl = ExportedController(project, deployed_problem(dep, pb0), name=dep.controller)
    c_log = simulate(pb, ctl)
    ctl.close()
    veh = pb.vehicle
    K = len(c_log.t)
    c_metrics = tracking_metrics(c_log.X[:K], c_log.Xref, veh.npos, veh.yaw_idx)
    out = {
        "problem": pb.id,
        "steps": K,
        "python": {"metrics": py_res["metrics"], "step_ms": py_res["solve_time_ms"]},
        "exported": {"metrics": c_metrics, "step_ms": time_summary_ms(c_log.step_s), "library": ctl.description},
        "pos_rmse_diff_m": abs(c_metrics["pos_rmse"] - py_res["metrics"]["pos_rmse"]),
        "max_du_N": float(np.max(np.abs(c_log.U - py_log.U))),
        "max_dx": float(np.max(np.abs(c_log.X - py_log.X))),
        "tolerance_m": TOLERANCE_M,
        "tolerance": "the loops agree to rounding",
    }
    if ctl.window:  # the online GP: its window update's time, and the two Python refits' own spread
        fin = c_log.refit_s[np.isfinite(c_log.refit_s)]
        out["exported"]["observe_ms"] = time_summary_ms(fin) if len(fin) else None
        out["python"]["observe_ms"] = py_res["gp_refit_ms"]
        out["tolerance_m"], out["tolerance"] = online_tolerance_m(pb)
        out["python_refits"] = python_refits_spread(dep, py_ctl, pb, py_log)
    out["ok"] = out["pos_rmse_diff_m"] <= out["tolerance_m"]
    return out


def python_refits_spread(dep, py_ctl, pb, py_log) -> dict:
    """The online GP's closed loop run again in Python with the other refit of the same posterior
    (``online_refit = "full"`` against the deployment's ``cholesky-update``): how far two Python
    implementations of the same controller drift apart, the reference for the C loop's difference."""
    import numpy as np

    from mpcbench.control.controllers import MpcController
    from mpcbench.control.metrics import tracking_metrics
    from mpcbench.control.simulate import simulate
    from mpcbench.harness.select.deploy import pinned_gp_model

    other = "full" if py_ctl.online_refit != "full" else "cholesky-update"
    pm = pinned_gp_model(dep, pb)[0]  # the export carries a pinned model (checked before it was written)
    ctl = MpcController(
        pb, py_ctl.name, py_ctl.preset, py_ctl.support_size, ocp=py_ctl.ocp, online_refit=other, gp_model=pm
    )
    log = simulate(pb, ctl)
    veh = pb.vehicle
    m = tracking_metrics(log.X[: len(log.t)], log.Xref, veh.npos, veh.yaw_idx)
    a = tracking_metrics(py_log.X[: len(py_log.t)], py_log.Xref, veh.npos, veh.yaw_idx)
    return {
        "online_refit": other,
        "pos_rmse_m": m["pos_rmse"],
        "pos_rmse_diff_m": abs(m["pos_rmse"] - a["pos_rmse"]),
        "max_du_N": float(np.max(np.abs(log.U - py_log.U))),
    }
