"""Whole controller step against its compiled core, per step (not collected by pytest: run it by path).

    python benchmarks/step_glue.py [--presets rti-daqp,sqp-daqp] [--problem lemniscate]
                                   [--controller offline-gp-mpc] [-M 20] [--steps 200] [--profile]

For each preset it runs one closed loop (`mpcbench.control.simulate.simulate`, as ``mpcbench
run`` does; an untimed warm-up loop first) and reports, per step k >= 1, the whole step
(``controller.step``: x_k in, u_k out, as `simulate` times it) against the core: the summed
durations of the compiled calls and the QP solve as the backend times them around those calls
(``t_linearize + t_qp_build + t_qp_solve`` of the step record). The loop runs ``--repeats``
times (bit for bit the same steps). Printed: median and p95 of the ratio whole / core over
every step and repeat (both measured in the same step); the same of the per-step ratio of the
minima over the repeats (``ratio_min_*``: each step's least-disturbed whole step over its
least-disturbed core, robust to a busy machine); the medians of whole, core and glue [ms].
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


def _core_ms(rec) -> float:
    return (rec.get("t_linearize", 0.0) + rec.get("t_qp_build", 0.0) + rec.get("t_qp_solve", 0.0)) * 1e3


def measure(problem, controller: str, preset: str, M: int | None, repeats: int = 3, profile: bool = False) -> dict:
    from mpcbench.backends.presets import get_preset
    from mpcbench.control.controllers import make_controller
    from mpcbench.control.simulate import simulate

    ctl = make_controller(problem, controller, get_preset(preset), support_size=M)
    simulate(problem, ctl)  # warm-up: compile cache, allocations, branch history
    wholes, cores = [], []
    for _ in range(repeats):  # the loop repeats bit for bit after a reset (tests check it)
        ctl.reset()
        log = simulate(problem, ctl)
        wholes.append(np.asarray(log.step_s[1:]) * 1e3)
        cores.append(np.array([_core_ms(r) for r in log.records[1:]]))
    whole, core = np.array(wholes), np.array(cores)
    ratio = whole / core  # per step and repeat, measured in the same step
    ratio_min = whole.min(axis=0) / core.min(axis=0)  # per step: the least-disturbed repeat of each
    out = {
        "preset": preset,
        "steps": whole.shape[1],
        "repeats": repeats,
        "compiled": ctl.backend.compile_info().get("compiled"),
        "ratio_median": float(np.median(ratio)),
        "ratio_p95": float(np.percentile(ratio, 95)),
        "ratio_min_median": float(np.median(ratio_min)),
        "ratio_min_p95": float(np.percentile(ratio_min, 95)),
        "whole_ms_median": float(np.median(whole)),
        "core_ms_median": float(np.median(core)),
        "glue_ms_median": float(np.median(whole - core)),
        "whole_min_ms_median": float(np.median(whole.min(axis=0))),
        "core_min_ms_median": float(np.median(core.min(axis=0))),
        "statuses": {s: sum(r["status"] == s for r in log.records) for s in {r["status"] for r in log.records}},
    }
    recs = log.records[1:]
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
    ap.add_argument("--repeats", type=int, default=3, help="closed loops per preset (after one warm-up loop)")
    ap.add_argument("--profile", action="store_true")
    args = ap.parse_args(argv)
    from mpcbench.spec.catalog import get_problem

    problem = get_problem(args.problem)
    if args.steps:
        problem = problem.replace(duration=args.steps * problem.dt)
    M = args.M if args.controller in ("offline-gp-mpc", "online-gp-mpc") else None
    for preset in args.presets.split(","):
        print(json.dumps(measure(problem, args.controller, preset, M, args.repeats, args.profile)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
