"""Command line: ``mpcbench problems | solvers | run | crosscheck | reproduce | tune-pid | bench``.

User mistakes print one line (``FILE: KEY: expected ..., got ...``) and exit 2; internal
errors exit 1. Thread counts default to 1 per process (set before numpy loads).
"""
from __future__ import annotations

import argparse
import functools
import sys

from mpcbench.util.machine import limit_threads

limit_threads()

from mpcbench.cli.executor_args import add_executor_args  # noqa: E402
from mpcbench.control.names import CONTROLLER_NAMES  # noqa: E402  (no casadi: --help stays fast)


class _Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows ``(default: X)`` for options with a real default; options without one say it in their help."""

    def _get_help_string(self, action):
        if action.default is None or action.default is False or action.default == []:
            return action.help
        return super()._get_help_string(action)


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="mpcbench", description="GP-MPC for AUV tracking: run, cross-check, reproduce.",
                                 formatter_class=_Formatter)
    # every command's --help shows the defaults
    sub = ap.add_subparsers(dest="command", required=True,
                            parser_class=functools.partial(argparse.ArgumentParser, formatter_class=_Formatter))

    def dirs(p):
        p.add_argument("--problems-dir", action="append", default=[], help="extra directory of problem files")
        p.add_argument("--solvers-dir", action="append", default=[], help="extra directory of solver presets")

    p = sub.add_parser("problems", help="list problems with one-line descriptions")
    dirs(p)
    p = sub.add_parser("solvers", help="list solver presets with availability")
    dirs(p)

    p = sub.add_parser("run", help="closed-loop run of one controller on one problem")
    p.add_argument("problem", help="problem id or path to a .toml file")
    p.add_argument("--controller", choices=CONTROLLER_NAMES, default=None, help="controller (default: nominal-mpc)")
    p.add_argument("--solver", default=None,
                   help="solver preset of the MPC controllers (see `mpcbench solvers`; default ipopt); "
                        "refused with pid")
    p.add_argument("--support-size", type=int, default=None,
                   help="GP support size M, GP controllers only (online: offline points + window, > window); "
                        "default: the problem's gp.support_size (offline) or online_offline + online_window")
    p.add_argument("--R", type=float, default=None,
                   help="override the input weight R (scalar) [1/N^2]; default: the problem's weights.R")
    p.add_argument("--config", default=None, metavar="DEPLOYMENT_TOML",
                   help="run the configuration `mpcbench select` wrote (not with --controller/--solver/--support-size/--R)")
    p.add_argument("--out", default="out", help="directory for the JSON result and the PNG figure")
    p.add_argument("--json", default=None,
                   help="write the run result here (default OUT/PROBLEM_CONTROLLER_SOLVER.json, "
                        "OUT/PROBLEM_pid.json for pid)")
    p.add_argument("--steps-csv", default=None, help="write the per-step table (CSV) here (default: not written)")
    p.add_argument("--no-plot", action="store_true", help="do not write the PNG figure")
    dirs(p)

    p = sub.add_parser("crosscheck", help="replay recorded steps to every backend and compare with the reference")
    p.add_argument("problem", help="problem id or path to a .toml file")
    p.add_argument("--controller", choices=CONTROLLER_NAMES[1:], default="offline-gp-mpc", help="MPC controller")
    p.add_argument("--support-size", type=int, default=20, help="GP support size M (GP controllers)")
    p.add_argument("--samples", type=int, default=20, help="recorded steps replayed to every backend")
    p.add_argument("--reference", default="ipopt", help="the preset every backend is compared with")
    p.add_argument("--solvers", default=None, help="comma-separated presets (default: all, the generated sqp-qpsolvers-* included)")
    p.add_argument("--json", default=None, help="write the cross-check record here (default: not written)")
    p.add_argument("--closed-loop", action="store_true",
                   help="also run every converged backend in closed loop and record its tracking and step times")
    dirs(p)

    p = sub.add_parser("reproduce", help="reproduce the paper's tables into a Markdown report")
    p.add_argument("--out", default="reports/paper",
                   help="store directory (runs.csv, runs/, inputs/, machine.json as `bench` writes them, facts.json) "
                        "and report")
    p.add_argument("--solver", default=None,
                   help="solver preset of every MPC run (default: the paper-tables suite's, ipopt)")
    p.add_argument("--problems", default=None,
                   help="comma-separated problem ids (default: the paper-tables suite's nine scenarios)")
    p.add_argument("--no-pool", action="store_true", help="skip the pool scenarios")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--resume", action="store_true",
                      help="skip runs already recorded in OUT with the same config hash (default: rerun every run)")
    mode.add_argument("--render-only", action="store_true",
                      help="regenerate report and figures from OUT's runs.csv, runs/ and facts.json only")
    dirs(p)

    p = sub.add_parser("tune-pid", help="tune the cascade PID gains on a problem; prints a TOML snippet")
    p.add_argument("problem", help="problem id or path to a .toml file")
    p.add_argument("--maxiter", type=int, default=300, help="optimiser iterations (Nelder-Mead)")
    p.add_argument("--write", nargs="?", const="", default=None, metavar="PATH",
                   help="write the problem with the tuned [pid] table (comments kept) to PATH; without PATH: "
                        "back into your own problem file, or for a shipped problem a copy in ./problems/ID.toml "
                        "(never into the installed package)")
    p.add_argument("--force", action="store_true",
                   help="with --write: write even when the gains do not improve the objective")
    dirs(p)
    _harness_parsers(sub)

    p = sub.add_parser("peers", help="optional peer solvers in their own venv (acados): install, list")
    psub = p.add_subparsers(dest="peers_command", required=True)
    q = psub.add_parser("install", help="build the peer's venv under the user's cache directory (idempotent)")
    q.add_argument("peer", help="peer name (acados)")
    q.add_argument("--force", action="store_true", help="rebuild the venv even if installed")
    q.add_argument("--python", default=None, help="interpreter to build the venv from (default: this one)")
    psub.add_parser("list", help="list peers, where they are installed and their versions")

    p = sub.add_parser("bench", help="run a benchmark suite into a resumable store (runs.csv + records)")
    p.add_argument("--suite", default="quick", help="suite name (see suites/) or path to a .toml file")
    p.add_argument("--out", default=None,
                   help="store directory, resumed if it exists (default: out/SUITE, outside the committed reports/)")
    p.add_argument("--append-foreign", action="store_true",
                   help="allow adding rows to a store measured on another machine or another code version "
                        "(refused otherwise: its timings would be mixed with this machine's)")
    p.add_argument("--problems", default=None, help="comma-separated problems (replaces the suite's)")
    p.add_argument("--controllers", default=None, help="comma-separated controllers (replaces the suite's)")
    p.add_argument("--solvers", default=None, help='comma-separated presets or "all" (replaces the suite\'s)')
    p.add_argument("--support-sizes", default=None, help="comma-separated GP support sizes M (replaces the suite's)")
    p.add_argument("--repeats", default=None, help="timing repeats per cell (replaces the suite's)")
    p.add_argument("--dry-run", action="store_true", help="list the cells with an estimated duration; write nothing")
    p.add_argument("--rerun", action="store_true", help="run every cell again, ignoring recorded ones")
    p.add_argument("--suites-dir", action="append", default=[], help="extra directory of suite files")
    dirs(p)
    add_executor_args(p)
    return ap


def _harness_parsers(sub) -> None:
    """report, select, compare: read a store written by `mpcbench bench`."""
    default_store = "store directory (default: the one store under ./out/ that `mpcbench bench` wrote)"
    p = sub.add_parser("report", help="regenerate report.md and its figures from a store alone")
    p.add_argument("store", nargs="?", default=None, help=default_store)
    p = sub.add_parser("select", help="choose the deployable configuration from a store; writes deployment.toml")
    p.add_argument("store", nargs="?", default=None, help=default_store)
    p.add_argument("--replace", action="store_true",
                   help="when nothing is feasible, remove the existing deployment.toml (default: keep the last good "
                        "one and write the failed attempt's reasons to selection-failed.txt beside it)")
    p.add_argument("--deadline-ms", type=float, default=None,
                   help="p99 cycle-time budget [ms] (default: the suite's [select] deadline_ms, else dt / 2)")
    p.add_argument("--cores", type=int, default=None, help="only rows measured under this core budget")
    p.add_argument("--json", action="store_true", help="print the selection as JSON")
    p = sub.add_parser("compare", help="two stores side by side: cycle-time ratios and RMSE changes per cell")
    p.add_argument("store_a")
    p.add_argument("store_b", nargs="?", default=None, help=default_store)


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
