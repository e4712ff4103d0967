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
    from mpcbench.spec.catalog import announce_shadowing, entries
    from mpcbench.spec.problem import load_problem
    found = entries("problems", args.problems_dir)
    announce_shadowing("problems", found)
    rows = []
    for name, e in found.items():
        origin = e.origin + (" (replaces shipped)" if any(o == "shipped" for o, _ in e.shadows) else "")
        try:
            pb = load_problem(e.path)
            rows.append([name, pb.vehicle.kind, f"{pb.duration:g} s", origin, pb.description])
        except UserError as exc:
            rows.append([name, "?", "?", origin, f"INVALID: {exc}"])
    print(_table(rows, ["id", "vehicle", "duration", "from", "description"]))
    return 0


def cmd_solvers(args) -> int:
    from mpcbench.backends import availability
    from mpcbench.spec.catalog import all_presets, entries
    rows = []
    found = entries("solvers", args.solvers_dir)   # where each preset comes from (issue 10 point 2)
    for name, preset in all_presets(args.solvers_dir).items():
        ok, why = availability(preset)
        e = found[name]
        origin = e.origin + (" (replaces shipped)" if any(o == "shipped" for o, _ in e.shadows) else "")
        rows.append([name, preset.backend, "yes" if ok else f"no: {why}", origin, preset.description])
    try:
        import qpsolvers
        extra = ", ".join(f"sqp-qpsolvers-{s}" for s in sorted(qpsolvers.available_solvers))
        print(_table(rows, ["preset", "backend", "available", "from", "description"]))
        print(f"\nalso (generated, stateless qpsolvers route): {extra}")
    except ImportError:
        print(_table(rows, ["preset", "backend", "available", "from", "description"]))
        print("\nsqp-qpsolvers-NAME presets need qpsolvers (pip install 'mpcbench[qp]')")
    return 0


def cmd_run(args) -> int:
    from mpcbench.spec.catalog import get_problem
    from mpcbench.util.plots import run_figure
    from mpcbench.util.io import write_json
    from mpcbench.control.run import run_config
    from mpcbench.control.simulate import write_steps_csv

    from mpcbench.control.controllers import check_support_size
    from mpcbench.spec.catalog import get_preset
    from mpcbench.util.io import check_writable

    # every input is checked before anything runs or is written
    pb = get_problem(args.problem, args.problems_dir)
    if args.controller == "pid" and args.solver is not None:
        raise UserError(f"--solver: expected only with an MPC controller (pid uses no solver), got {args.solver}")
    solver = None if args.controller == "pid" else (args.solver or "ipopt")
    if args.R is not None:
        if not args.R >= 0 or args.R == float("inf"):
            raise UserError(f"--R: expected a finite number >= 0, got {args.R}")
        pb = pb.replace(R=(float(args.R),) * pb.vehicle.nu)
    if args.support_size is not None:
        check_support_size(pb, args.controller, args.support_size)
    if solver is not None:
        get_preset(solver, args.solvers_dir)
    out = Path(args.out)
    stem = f"{pb.id}_{args.controller}" + ("" if solver is None else f"_{solver}")
    json_path = Path(args.json) if args.json else out / f"{stem}.json"
    if not args.json or not args.no_plot:
        check_writable(out, "--out", directory=True)
    check_writable(json_path, "--json" if args.json else "--out")
    if args.steps_csv:
        check_writable(args.steps_csv, "--steps-csv")
    result, log, ctl = run_config(pb, args.controller, solver, args.support_size, args.solvers_dir)
    write_json(json_path, result)
    if args.steps_csv:
        write_steps_csv(args.steps_csv, pb, log)
    png = None
    if not args.no_plot:
        out.mkdir(parents=True, exist_ok=True)
        png = out / f"{stem}.png"
        run_figure(png, pb, {args.controller: log}, f"{pb.id}: {args.controller}"
                   + ("" if solver is None else f" ({solver})"))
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
    import sys

    from mpcbench.control.tuning import YAW_WEIGHT, gains_toml, pid_target, tune_pid, write_pid
    from mpcbench.spec.catalog import is_shipped, resolve
    from mpcbench.spec.problem import load_problem
    from mpcbench.util.io import check_writable

    if args.maxiter < 1:
        raise UserError(f"--maxiter: expected an integer >= 1, got {args.maxiter}")
    source = resolve("problems", args.problem, args.problems_dir)
    pb = load_problem(source)
    target = None
    if args.write is not None:   # where, checked before the (long) tuning
        target = pid_target(source, args.write)
        check_writable(target, "--write")
    gains, before, after = tune_pid(pb, args.maxiter)
    print(f"# {pb.id}: objective pos_rmse + {YAW_WEIGHT} * yaw_rmse: {before:.6g} -> {after:.6g}")
    print(gains_toml(gains))
    if target is None:
        return 0
    if not after < before and not args.force:
        print(f"mpcbench: not written: the objective did not improve ({before:.6g} -> {after:.6g}); "
              f"--force writes anyway", file=sys.stderr)
        return 1
    shadowing = is_shipped("problems", source) and Path(target).resolve().parent == (Path.cwd() / "problems").resolve()
    write_pid(source, target, gains)
    print(f"# wrote {target}: {source} with the tuned [pid] table"
          + (f" (it replaces the shipped {pb.id!r} for runs from this directory)" if shadowing else ""))
    return 0
