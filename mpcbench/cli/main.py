"""Command line: ``mpcbench problems | solvers | run | crosscheck | reproduce | tune-pid | bench``.

User mistakes print one line (``FILE: KEY: expected ..., got ...``) and exit 2; internal
errors exit 1. Thread counts default to 1 per process (set before numpy loads).
"""
from __future__ import annotations

import argparse
import os
import sys

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

CONTROLLER_NAMES = ("pid", "nominal-mpc", "offline-gp-mpc", "online-gp-mpc", "oracle-mpc")


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="mpcbench", description="GP-MPC for AUV tracking: run, cross-check, reproduce.")
    sub = ap.add_subparsers(dest="command", required=True)

    def dirs(p):
        p.add_argument("--problems-dir", action="append", default=[], help="extra directory of problem files")
        p.add_argument("--solvers-dir", action="append", default=[], help="extra directory of solver presets")

    p = sub.add_parser("problems", help="list problems with one-line descriptions")
    dirs(p)
    p = sub.add_parser("solvers", help="list solver presets with availability")
    dirs(p)

    p = sub.add_parser("run", help="closed-loop run of one controller on one problem")
    p.add_argument("problem", help="problem id or path to a .toml file")
    p.add_argument("--controller", choices=CONTROLLER_NAMES, default="nominal-mpc")
    p.add_argument("--solver", default="ipopt", help="solver preset (see `mpcbench solvers`)")
    p.add_argument("--support-size", type=int, default=None, help="GP support size M (online: offline + window)")
    p.add_argument("--R", type=float, default=None, help="override the input weight R (scalar) [1/N^2]")
    p.add_argument("--out", default="out", help="directory for the JSON result and the PNG figure")
    p.add_argument("--json", default=None, help="write the run result here (default OUT/PROBLEM_CONTROLLER.json)")
    p.add_argument("--steps-csv", default=None, help="write the per-step table here")
    p.add_argument("--no-plot", action="store_true")
    dirs(p)

    p = sub.add_parser("crosscheck", help="replay recorded steps to every backend and compare with the reference")
    p.add_argument("problem")
    p.add_argument("--controller", choices=CONTROLLER_NAMES[1:], default="offline-gp-mpc")
    p.add_argument("--support-size", type=int, default=20)
    p.add_argument("--samples", type=int, default=20)
    p.add_argument("--reference", default="ipopt")
    p.add_argument("--solvers", default=None, help="comma-separated presets (default: all)")
    p.add_argument("--json", default=None)
    p.add_argument("--closed-loop", action="store_true",
                   help="also run every converged backend in closed loop and record its tracking and step times")
    dirs(p)

    p = sub.add_parser("reproduce", help="reproduce the paper's tables into a Markdown report")
    p.add_argument("--out", default="reports/paper")
    p.add_argument("--solver", default="ipopt")
    p.add_argument("--problems", default=None, help="comma-separated subset of problem ids")
    p.add_argument("--no-pool", action="store_true", help="skip the pool scenarios")
    p.add_argument("--render-only", action="store_true", help="regenerate report and figures from OUT/runs only")
    dirs(p)

    p = sub.add_parser("tune-pid", help="tune the cascade PID gains on a problem; prints a TOML snippet")
    p.add_argument("problem")
    p.add_argument("--maxiter", type=int, default=300, help="optimiser iterations (Nelder-Mead)")
    p.add_argument("--write", action="store_true", help="write the gains into the problem file (keeps comments)")
    dirs(p)

    p = sub.add_parser("bench", help="run a benchmark suite into a resumable store (runs.csv + records)")
    p.add_argument("--suite", default="quick", help="suite name (see suites/) or path to a .toml file")
    p.add_argument("--out", default="reports/latest", help="store directory (resumed if it exists)")
    p.add_argument("--problems", default=None, help="comma-separated problems (replaces the suite's)")
    p.add_argument("--controllers", default=None, help="comma-separated controllers (replaces the suite's)")
    p.add_argument("--solvers", default=None, help='comma-separated presets or "all" (replaces the suite\'s)')
    p.add_argument("--support-sizes", default=None, help="comma-separated GP support sizes M (replaces the suite's)")
    p.add_argument("--repeats", default=None, help="timing repeats per cell (replaces the suite's)")
    p.add_argument("--dry-run", action="store_true", help="list the cells with an estimated duration; write nothing")
    p.add_argument("--rerun", action="store_true", help="run every cell again, ignoring recorded ones")
    p.add_argument("--suites-dir", action="append", default=[], help="extra directory of suite files")
    dirs(p)
    return ap


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    from mpcbench.errors import UserError
    try:
        return _dispatch(args)
    except UserError as exc:
        print(f"mpcbench: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("mpcbench: interrupted", file=sys.stderr)
        return 130


def _dispatch(args) -> int:
    from mpcbench.cli import commands
    return getattr(commands, "cmd_" + args.command.replace("-", "_"))(args)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
