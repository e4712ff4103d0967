"""``mpcbench compare STORE_A [STORE_B]``: two stores side by side as a regression gate."""

from __future__ import annotations

from mpcbench.cli.commands.stores import default_store
from mpcbench.cli.parsing import damaged, force
from mpcbench.errors import UserError


def add_parser(sub) -> None:
    """The command's arguments on ``sub`` (the CLI's subparsers)."""
    p = sub.add_parser(
        "compare",
        help="two stores side by side as a regression gate: exit 1 when B (after) has a "
        "regression against A (before), 0 when not, 2 for bad input; see docs/compare.md",
    )
    p.add_argument("store_a", help="the baseline store (before); with --rerun: a new directory for it")
    p.add_argument(
        "store_b",
        nargs="?",
        default=None,
        help="the store to check (after; default: the one store under ./out/); with --rerun: a new directory",
    )
    p.add_argument(
        "--rerun",
        default=None,
        metavar="BASELINE_CHECKOUT",
        help="bench the baseline checkout and this code side by side first, repeats interleaved (alternating "
        "per round, rotating order), into STORE_A and STORE_B, then compare them paired",
    )
    p.add_argument("--suite", default=None, help="with --rerun: the suite benched (default: benchmarks/gate.toml)")
    p.add_argument("--repeats", type=int, default=None, help="with --rerun: interleaved rounds (default: the suite's)")
    p.add_argument(
        "--bench-args",
        default="",
        metavar="ARGS",
        help='with --rerun: extra `mpcbench bench` flags for both sides, e.g. "--busy-retries 0"',
    )
    p.add_argument(
        "--change-bench-args",
        default="",
        metavar="ARGS",
        help='with --rerun: extra `mpcbench bench` flags for the change side only, e.g. "--solvers-dir DIR"',
    )
    _verdict_args(p)
    _output_args(p)
    force(p)
    damaged(p)


def _verdict_args(p) -> None:
    """What fails the gate: the categories, the timing tests' thresholds and level, the accuracy tolerances,
    and what may pass undecided."""
    p.add_argument(
        "--fail-on",
        default=None,
        metavar="CATS",
        help="comma-separated regression categories that fail the gate: slower, less-accurate, "
        "new-failures, fallbacks, crosscheck, missing-cells, undecided; none: never fail "
        "(default: slower,less-accurate,new-failures,fallbacks,crosscheck,undecided)",
    )
    p.add_argument(
        "--max-slowdown",
        type=float,
        default=1.10,
        help="'slower' when the one-sided lower confidence bound of B/A is above this, family-wise "
        "(below its inverse: 'faster')",
    )
    p.add_argument(
        "--alpha", type=float, default=0.05, help="family-wise level of the timing tests (Holm over cells x metrics)"
    )
    p.add_argument("--min-repeats", type=int, default=2, help="finished repeats per side for a timing verdict (>= 2)")
    p.add_argument(
        "--timing-metrics",
        default="median",
        help="timing columns gated: median (cycle_ms_median; default), p99 (cycle_ms_p99: the p99 of 40-200 "
        "steps is close to a maximum, too noisy to gate on; reports/gate/aa.md)",
    )
    p.add_argument(
        "--variance",
        choices=("moderated", "per-cell"),
        default="moderated",
        help="each cell's variance of log per-repeat values: moderated (shrunk to the family's, Smyth's empirical "
        "Bayes; default) or per-cell (Welch unpaired, paired t; power of both: reports/gate/aa.md)",
    )
    p.add_argument(
        "--max-rmse-increase",
        type=float,
        default=0.0005,
        help="absolute tolerance of the position RMSE increase [m] (plus --rmse-rel x A)",
    )
    p.add_argument(
        "--max-yaw-rmse-increase",
        type=float,
        default=0.002,
        help="absolute tolerance of the yaw RMSE increase [rad] (plus --rmse-rel x A)",
    )
    p.add_argument("--rmse-rel", type=float, default=0.05, help="relative tolerance of both RMSEs (fraction of A)")
    p.add_argument(
        "--include-busy",
        action="store_true",
        help="judge the timing of rows flagged busy too (mpcbench.util.busy's rule; default: left out, "
        "so the cell is not decidable)",
    )
    p.add_argument("--require-same-cells", action="store_true", help="a cell in only one store is a regression")
    p.add_argument(
        "--allow-undecided",
        action="store_true",
        help="pass when no timing verdict could be decided (one repeat, busy rows, another machine) or the "
        "stores share no cell; default: category undecided, exit 1",
    )
    p.add_argument(
        "--allow-missing-cells",
        action="store_true",
        help="pass when cells of A are missing in B (listed); default: category undecided, exit 1",
    )
    p.add_argument(
        "--allow-machine-change",
        action="store_true",
        help="give timing verdicts across different machines (CPU model, core budget, thread settings), "
        "marked; default: skipped with one line",
    )


def _output_args(p) -> None:
    """Where the comparison goes besides the terminal: JSON, Markdown, a figure."""
    p.add_argument(
        "--json",
        nargs="?",
        const="-",
        default=None,
        metavar="FILE",
        help="the comparison as JSON into FILE (no FILE: on stdout instead of the text)",
    )
    p.add_argument(
        "--markdown",
        nargs="?",
        const="-",
        default=None,
        metavar="FILE",
        help="a Markdown summary for a pull-request comment into FILE (no FILE: on stdout)",
    )
    p.add_argument("--figure", default=None, metavar="PNG", help="per-cell median ratios with intervals into PNG")


def _rerun_interleaved(args) -> None:
    """`compare --rerun BASELINE_CHECKOUT A B`: bench both codes interleaved into A and B (new directories)."""
    import shlex
    import sys
    from pathlib import Path

    from mpcbench.harness.plan.suites import load_suite
    from mpcbench.harness.run.interleave import bench_interleaved

    if args.store_b is None:
        raise UserError("--rerun: expected two new store directories STORE_A STORE_B, got one")
    suite = args.suite or str(Path(__file__).resolve().parents[2] / "benchmarks" / "gate.toml")
    repeats = args.repeats or load_suite(suite).repeats
    bench_interleaved(
        suite,
        args.rerun,
        args.store_a,
        args.store_b,
        repeats,
        bench_args_b=tuple(shlex.split(args.change_bench_args)),
        bench_args=tuple(shlex.split(args.bench_args)),
        echo=lambda m: print(m, file=sys.stderr, flush=True),
    )


def cmd_compare(args) -> int:
    """Exit 1 when a regression in the --fail-on categories is found, 0 when not (2: bad input, raised as
    `UserError`). An internal error also exits 1, with a one-line message and no traceback."""
    import json
    import sys

    from mpcbench.harness.report import compare as C
    from mpcbench.harness.report.verdicts import Thresholds

    th = Thresholds(
        max_slowdown=args.max_slowdown,
        alpha=args.alpha,
        min_repeats=args.min_repeats,
        include_busy=args.include_busy,
        max_rmse_increase=args.max_rmse_increase,
        max_yaw_rmse_increase=args.max_yaw_rmse_increase,
        rmse_rel=args.rmse_rel,
        timing_metrics=tuple(m.strip() for m in args.timing_metrics.split(",") if m.strip()),
        variance=args.variance,
    )
    fail_on = C.parse_fail_on(args.fail_on)
    if args.json == "-" and args.markdown == "-":
        raise UserError("--json, --markdown: expected at most one of them on stdout, got both without a FILE")
    from mpcbench.cli.paths import check_output

    for flag, f in (("--json", args.json), ("--markdown", args.markdown), ("--figure", args.figure)):
        if f not in (None, "-"):
            check_output(f, flag, force=args.force)

    if args.rerun:
        _rerun_interleaved(args)
    args.store_b = default_store(args.store_b)
    try:
        res = C.compare(
            args.store_a,
            args.store_b,
            th,
            fail_on=fail_on,
            require_same_cells=args.require_same_cells,
            allow_machine_change=args.allow_machine_change,
            accept_damaged=args.accept_damaged,
            allow_undecided=args.allow_undecided,
            allow_missing_cells=args.allow_missing_cells,
        )
        written = C.write_outputs(res, args.store_a, args.store_b, args.json, args.markdown, args.figure)
        if args.json == "-":
            text = json.dumps(C.as_json(res, args.store_a, args.store_b), indent=1, sort_keys=True, default=str) + "\n"
        elif args.markdown == "-":
            text = C.render_markdown(res, args.store_a, args.store_b)
        else:
            text = "\n".join(C.render(res, args.store_a, args.store_b)) + "\n"
    except UserError:
        raise
    except Exception as exc:  # an internal error: exit 1 like a regression, but say it is not one
        print(
            f"mpcbench: internal error in compare (not a regression verdict): {type(exc).__name__}: {exc}",
            file=sys.stderr,
        )
        return 1
    print(text, end="")
    if written:
        print(
            "wrote " + ", ".join(written), file=sys.stderr if args.json == "-" or args.markdown == "-" else sys.stdout
        )
    return 1 if res["failed"] else 0
