"""Whole controller step against its compiled core, per step (not collected by pytest: run it by path).

    python benchmarks/step_glue.py [--presets rti-daqp,sqp-daqp] [--problem lemniscate]
                                   [--controller offline-gp-mpc] [-M 20] [--steps 200] [--profile]

For each preset it runs one closed loop (`mpcbench.control.simulate.simulate`, as ``mpcbench
run`` does; an untimed warm-up loop first) and reports, per step k >= 1, the whole step
(``controller.step``: x_k in, u_k out, as `simulate` times it) against the core: the summed
durations of the compiled calls and the QP solve as the backend times them around those calls
(``t_linearize + t_qp_build + t_qp_solve`` of the step record). Printed: median and p95 of
the per-step ratio whole / core, the medians of both, and of the glue (whole - core) [ms].
``--profile`` adds a cProfile of a second loop (top functions by own time). Timing on a
shared machine is contended: compare ratios measured in one run, not across runs.
"""
from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import sys

import numpy as np


def measure(problem, controller: str, preset: str, M: int | None, profile: bool = False) -> dict:
    from mpcbench.backends.presets import get_preset
    from mpcbench.control.controllers import make_controller
    from mpcbench.control.simulate import simulate
    ctl = make_controller(problem, controller, get_preset(preset), support_size=M)
    simulate(problem, ctl)          # warm-up: compile cache, allocations, branch history
    ctl.reset()
    log = simulate(problem, ctl)
    recs = log.records[1:]
    whole = np.asarray(log.step_s[1:]) * 1e3
    core = np.array([(r.get("t_linearize", 0.0) + r.get("t_qp_build", 0.0) + r.get("t_qp_solve", 0.0)) * 1e3
                     for r in recs])
    ratio = whole / core
    out = {"preset": preset, "steps": len(whole), "compiled": ctl.backend.compile_info().get("compiled"),
           "ratio_median": float(np.median(ratio)), "ratio_p95": float(np.percentile(ratio, 95)),
           "whole_ms_median": float(np.median(whole)), "core_ms_median": float(np.median(core)),
           "glue_ms_median": float(np.median(whole - core)),
           "statuses": {s: sum(r["status"] == s for r in log.records) for s in {r["status"] for r in log.records}}}
    for key in ("t_prepare", "t_feedback"):
        vals = [r[key] for r in recs if key in r]
        if vals:
            out[key[2:] + "_ms_median"] = float(np.median(vals) * 1e3)
    if profile:
        ctl.reset()
        pr = cProfile.Profile()
        pr.enable()
        simulate(problem, ctl)
        pr.disable()
        pstats.Stats(pr, stream=sys.stderr).sort_stats("tottime").print_stats(25)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default="rti-daqp,sqp-daqp")
    ap.add_argument("--problem", default="lemniscate")
    ap.add_argument("--controller", default="offline-gp-mpc")
    ap.add_argument("-M", type=int, default=20)
    ap.add_argument("--steps", type=int, default=None, help="closed-loop steps (default: the problem's)")
    ap.add_argument("--profile", action="store_true")
    args = ap.parse_args(argv)
    from mpcbench.spec.catalog import get_problem
    problem = get_problem(args.problem)
    if args.steps:
        problem = problem.replace(duration=args.steps * problem.dt)
    M = args.M if args.controller in ("offline-gp-mpc", "online-gp-mpc") else None
    for preset in args.presets.split(","):
        print(json.dumps(measure(problem, args.controller, preset, M, args.profile)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
