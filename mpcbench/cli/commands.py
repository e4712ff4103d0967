"""Implementations of the CLI subcommands (argument parsing lives in `mpcbench.cli.main.main`)."""
from __future__ import annotations

from pathlib import Path

from mpcbench.errors import UserError


def _table(rows: list[list], header: list[str]) -> str:
    cells = [header] + [[("-" if c is None else f"{c:.4g}" if isinstance(c, float) else str(c)) for c in r]
                        for r in rows]
    w = [max(len(r[i]) for r in cells) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w[i]) for i, c in enumerate(r)) for r in cells]
    lines.insert(1, "  ".join("-" * x for x in w))
    return "\n".join(lines)


def cmd_problems(args) -> int:
    from mpcbench.spec.catalog import index
    from mpcbench.spec.problem import load_problem
    rows = []
    for name, path in index("problems", args.problems_dir).items():
        try:
            pb = load_problem(path)
            rows.append([name, pb.vehicle.kind, f"{pb.duration:g} s", pb.description])
        except UserError as exc:
            rows.append([name, "?", "?", f"INVALID: {exc}"])
    print(_table(rows, ["id", "vehicle", "duration", "description"]))
    return 0


def cmd_solvers(args) -> int:
    from mpcbench.backends import availability
    from mpcbench.spec.catalog import all_presets
    rows = []
    for name, preset in all_presets(args.solvers_dir).items():
        ok, why = availability(preset)
        rows.append([name, preset.backend, "yes" if ok else f"no: {why}", preset.description])
    try:
        import qpsolvers
        extra = ", ".join(f"sqp-qpsolvers-{s}" for s in sorted(qpsolvers.available_solvers))
        print(_table(rows, ["preset", "backend", "available", "description"]))
        print(f"\nalso (generated, stateless qpsolvers route): {extra}")
    except ImportError:
        print(_table(rows, ["preset", "backend", "available", "description"]))
        print("\nsqp-qpsolvers-NAME presets need qpsolvers (pip install 'mpcbench[qp]')")
    return 0


def cmd_run(args) -> int:
    from mpcbench.spec.catalog import get_problem
    from mpcbench.util.plots import run_figure
    from mpcbench.util.io import write_json
    from mpcbench.control.run import run_config
    from mpcbench.control.simulate import write_steps_csv

    pb = get_problem(args.problem, args.problems_dir)
    if args.R is not None:
        if args.R < 0:
            raise UserError(f"--R: expected a number >= 0, got {args.R}")
        pb = pb.replace(R=(float(args.R),) * pb.vehicle.nu)
    if args.support_size is not None and args.support_size < 1:
        raise UserError(f"--support-size: expected an integer >= 1, got {args.support_size}")
    if args.controller != "pid" and args.controller not in ("offline-gp-mpc", "online-gp-mpc") \
            and args.support_size is not None:
        raise UserError(f"--support-size: expected only with a GP controller, got it with {args.controller}")
    if args.support_size is not None and args.support_size > pb.gp.n_samples:
        raise UserError(f"--support-size: expected at most gp.n_samples = {pb.gp.n_samples}, got {args.support_size}")
    result, log, ctl = run_config(pb, args.controller, None if args.controller == "pid" else args.solver,
                                  args.support_size, args.solvers_dir)
    out = Path(args.out)
    stem = f"{pb.id}_{args.controller}" + ("" if args.controller == "pid" else f"_{args.solver}")
    json_path = Path(args.json) if args.json else out / f"{stem}.json"
    write_json(json_path, result)
    if args.steps_csv:
        write_steps_csv(args.steps_csv, pb, log)
    png = None
    if not args.no_plot:
        out.mkdir(parents=True, exist_ok=True)
        png = out / f"{stem}.png"
        run_figure(png, pb, {args.controller: log}, f"{pb.id}: {args.controller}"
                   + ("" if args.controller == "pid" else f" ({args.solver})"))
    m, st = result["metrics"], result["solve_time_ms"]
    print(_table([[pb.id, args.controller, result["solver"] or "-", result["support_size"] or "-",
                   m["pos_rmse"], m["pos_me"], m["yaw_rmse"], m["yaw_me"]]],
                 ["problem", "controller", "solver", "M", "pos_rmse[m]", "pos_me[m]", "yaw_rmse[rad]", "yaw_me[rad]"]))
    print(f"steps {result['steps']}, failures {result['failures']}, fallbacks {result['fallbacks']}, "
          f"saturated {result['saturated_steps']}, deadline misses {100 * result['deadline_miss_rate']:.1f}%")
    print(f"step time [ms]: first {st['first']:.2f}, median {st['median']:.2f}, p95 {st['p95']:.2f}, "
          f"p99 {st['p99']:.2f}, max {st['max']:.2f}" + (
              f"; GP refit median {result['gp_refit_ms']['median']:.2f} ms" if result["gp_refit_ms"] else ""))
    print(f"wrote {json_path}" + (f", {png}" if png else "") + (f", {args.steps_csv}" if args.steps_csv else ""))
    return 0


def cmd_crosscheck(args) -> int:
    from mpcbench.studies.crosscheck import crosscheck_command
    return crosscheck_command(args)


def cmd_reproduce(args) -> int:
    from mpcbench.studies.reproduce import reproduce_command
    return reproduce_command(args)


def cmd_tune_pid(args) -> int:
    from mpcbench.control.tuning import tune_pid_command
    return tune_pid_command(args)


def _bench_axes(args) -> dict:
    """--problems/--controllers/--solvers/--support-sizes/--repeats as suite axes (validated with the suite)."""
    axes = {}
    for name in ("problems", "controllers", "solvers"):
        v = getattr(args, name)
        if v is not None:
            items = [a.strip() for a in v.split(",") if a.strip()]
            axes[name] = "all" if items == ["all"] else items
    for name in ("support_sizes", "repeats"):
        v = getattr(args, name)
        if v is None:
            continue
        flag = "--" + name.replace("_", "-")
        try:
            vals = [int(a) for a in v.split(",") if a.strip()]
        except ValueError:
            raise UserError(f"{flag}: expected comma-separated integers, got {v!r}") from None
        if name == "repeats":
            if len(vals) != 1:
                raise UserError(f"{flag}: expected one integer >= 1, got {v!r}")
            axes[name] = vals[0]
        else:
            axes[name] = vals
    return axes


def cmd_bench(args) -> int:
    import sys
    from mpcbench.harness.executors import make_executor
    from mpcbench.harness.runner import dry_run, run_bench
    from mpcbench.harness.suites import load_suite

    suite = load_suite(args.suite, args.suites_dir, args.problems_dir, args.solvers_dir, _bench_axes(args))
    if args.dry_run:
        dry_run(suite, args.out)
        return 0
    t0 = __import__("time").perf_counter()
    try:
        with make_executor(getattr(args, "executor", None) or "serial") as ex:
            res = run_bench(suite, args.out, ex, rerun=args.rerun, command=sys.argv[1:])
    except KeyboardInterrupt:
        print(f"mpcbench: interrupted; every finished cell is in {args.out}/runs.csv (at most the cell in flight was "
              f"lost); run the same command again to resume", file=sys.stderr)
        return 130
    counts = ", ".join(f"{k} {v}" for k, v in sorted(res["counts"].items())) or "nothing run"
    print(f"wrote {args.out}/runs.csv (+{res['ran']} rows), runs/ (their JSON and per-step CSV), inputs/, "
          f"machine.json" + (f", crosscheck.csv ({res['crosschecks']} crosscheck(s))" if res["crosschecks"] else ""))
    print(f"cells: {res['cells']} in the suite, {res['skipped']} already recorded; this run: {counts}"
          + (f"; crosscheck verdicts: " + ", ".join(f"{k} {v}" for k, v in sorted(res["crosscheck_counts"].items()))
             if res["crosscheck_counts"] else "") + f" ({__import__('time').perf_counter() - t0:.0f} s)")
    return 0
