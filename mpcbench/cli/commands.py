"""Implementations of the CLI subcommands (argument parsing lives in `mpcbench.cli.main.main`)."""
from __future__ import annotations

from pathlib import Path

from mpcbench.errors import UserError
from mpcbench.util.tables import text_table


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
    print(text_table(["id", "vehicle", "duration", "from", "description"], rows))
    return 0


def cmd_solvers(args) -> int:
    from mpcbench.backends import availability
    from mpcbench.backends.base import INACCURATE_RULE
    from mpcbench.backends.presets import all_preset_names, generated_names, get_preset
    from mpcbench.spec.catalog import entries
    found = entries("solvers", args.solvers_dir)   # where each preset comes from (issue 10 point 2)
    rows = []
    for name in all_preset_names(args.solvers_dir, include_generated=False):
        e = found[name]
        origin = e.origin + (" (replaces shipped)" if any(o == "shipped" for o, _ in e.shadows) else "")
        try:
            preset = get_preset(name, args.solvers_dir)
        except UserError as exc:
            rows.append([name, "?", "no: INVALID", origin, str(exc)])
            continue
        ok, why = availability(preset)
        rows.append([name, preset.backend, "yes" if ok else f"no: {why}", origin, preset.description])
    print(text_table(["preset", "backend", "available", "from", "description"], rows))
    generated = generated_names()
    if generated:
        print(f"\nalso (generated, stateless qpsolvers route): {', '.join(generated)}")
    else:
        print("\nsqp-qpsolvers-NAME presets need qpsolvers (pip install 'mpcbench[qp]')")
    print(f"\nnote: {INACCURATE_RULE}")
    return 0


def cmd_run(args) -> int:
    from mpcbench.control.controllers import check_support_size
    from mpcbench.control.run import run_config
    from mpcbench.spec.catalog import get_preset, get_problem

    if args.config is not None:
        return _run_deployment(args)
    args.controller = args.controller or "nominal-mpc"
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
    paths = _output_paths(args, pb, args.controller, solver)
    result, log, ctl = run_config(pb, args.controller, solver, args.support_size, args.solvers_dir)
    return _run_outputs(args, pb, result, log, args.controller, solver, paths)


def _output_paths(args, pb, controller: str, solver: str | None):
    """(out dir, json path, stem), checked writable before anything runs."""
    from mpcbench.util.io import check_writable
    out = Path(args.out)
    stem = f"{pb.id}_{controller}" + ("" if solver is None else f"_{solver}")
    json_path = Path(args.json) if args.json else out / f"{stem}.json"
    if not args.json or not args.no_plot:
        check_writable(out, "--out", directory=True)
    check_writable(json_path, "--json" if args.json else "--out")
    if args.steps_csv:
        check_writable(args.steps_csv, "--steps-csv")
    return out, json_path, stem


def _run_outputs(args, pb, result, log, controller: str, solver: str | None, paths) -> int:
    """Write the run's JSON / steps CSV / figure and print its summary (shared by `run` and `run --config`)."""
    from mpcbench.control.simulate import write_steps_csv
    from mpcbench.util.io import write_json
    from mpcbench.util.plots import run_figure
    out, json_path, stem = paths
    write_json(json_path, result)
    if args.steps_csv:
        write_steps_csv(args.steps_csv, pb, log)
    png = None
    if not args.no_plot:
        out.mkdir(parents=True, exist_ok=True)
        png = out / f"{stem}.png"
        run_figure(png, pb, {controller: log}, f"{pb.id}: {controller}" + ("" if solver is None else f" ({solver})"))
    m, st = result["metrics"], result["solve_time_ms"]
    print(text_table(["problem", "controller", "solver", "M", "pos_rmse[m]", "pos_me[m]", "yaw_rmse[rad]", "yaw_me[rad]"],
                     [[pb.id, controller, result["solver"] or "-", result["support_size"] or "-",
                       m["pos_rmse"], m["pos_me"], m["yaw_rmse"], m["yaw_me"]]]))
    print(f"steps {result['steps']}, failures {result['failures']}, fallbacks {result['fallbacks']}, "
          f"saturated {result['saturated_steps']}, deadline misses {100 * result['deadline_miss_rate']:.1f}%")
    print(f"step time [ms]: first {st['first']:.2f}, median {st['median']:.2f}, p95 {st['p95']:.2f}, "
          f"p99 {st['p99']:.2f}, max {st['max']:.2f}" + (
              f"; GP refit median {result['gp_refit_ms']['median']:.2f} ms" if result["gp_refit_ms"] else ""))
    print(f"wrote {json_path}" + (f", {png}" if png else "") + (f", {args.steps_csv}" if args.steps_csv else ""))
    return 0


def cmd_crosscheck(args) -> int:
    from mpcbench.spec.catalog import get_problem
    from mpcbench.studies.crosscheck import crosscheck
    from mpcbench.studies.crosscheck_report import render_text
    from mpcbench.util.io import write_json
    if args.samples < 1:
        raise UserError(f"--samples: expected an integer >= 1, got {args.samples}")
    if args.support_size is not None and args.support_size < 1:
        raise UserError(f"--support-size: expected an integer >= 1, got {args.support_size}")
    pb = get_problem(args.problem, args.problems_dir)
    presets = args.solvers.split(",") if args.solvers else None
    record = crosscheck(pb, args.controller, args.support_size, args.samples, args.reference, presets,
                        solvers_dir=args.solvers_dir, closed_loop=args.closed_loop)
    print(render_text(record))
    if args.json:
        write_json(args.json, record)
        print(f"wrote {args.json}")
    return 0 if record["passed"] else 1


def cmd_reproduce(args) -> int:
    """The `paper-tables` suite into the bench store ``--out`` (resumed with ``--resume``), facts.json,
    then report.md and figures/ from the store; ``--render-only`` reads the store only."""
    import sys
    from mpcbench.studies.reproduce import render_report, run_study, study_suite
    out = Path(args.out)
    if args.render_only:
        path = render_report(out)
        print(f"wrote {path} and {out / 'figures'}/ (from {out}/runs.csv, runs/ and facts.json only)")
        return 0
    problems = [a.strip() for a in args.problems.split(",") if a.strip()] if args.problems else None
    suite = study_suite(problems, args.solver, args.no_pool, args.problems_dir, args.solvers_dir)
    try:
        res = run_study(out, suite, resume=args.resume, solvers_dir=args.solvers_dir, command=sys.argv[1:])
    except KeyboardInterrupt:
        print(f"mpcbench: interrupted; every finished run is in {out}/runs.csv; run the same command with "
              f"--resume to continue", file=sys.stderr)
        return 130
    path = render_report(out)
    counts = ", ".join(f"{k} {v}" for k, v in sorted(res["counts"].items())) or "nothing run"
    print(f"wrote {out}/runs.csv (+{res['ran']} rows), runs/, inputs/, machine.json, facts.json, {path}, "
          f"{out / 'figures'}/")
    print(f"runs: {res['cells']} in the suite, {res['skipped']} already recorded; this run: {counts}")
    bad = {k: v for k, v in res["counts"].items() if k != "done"}
    if bad:
        print(f"mpcbench: {sum(bad.values())} run(s) did not finish ({', '.join(f'{k} {v}' for k, v in bad.items())}); "
              f"the report leaves them out (see run_status and error in {out}/runs.csv)", file=sys.stderr)
        return 1
    return 0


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


def _run_deployment(args) -> int:
    """`run PROBLEM --config deployment.toml`: the deployed configuration, nothing else mixed in."""
    from mpcbench.deploy import load_deployment, run_deployment
    from mpcbench.spec.catalog import get_problem
    clash = [f for f, v in (("--controller", args.controller), ("--solver", args.solver),
                            ("--support-size", args.support_size), ("--R", args.R)) if v is not None]
    if clash:
        raise UserError(f"--config: expected alone (the deployment names the configuration), got it with "
                        f"{', '.join(clash)}")
    dep = load_deployment(args.config)
    pb = get_problem(args.problem, args.problems_dir)
    if dep.problems and pb.id not in dep.problems:
        print(f"note: {pb.id} is not among the problems this deployment was chosen on "
              f"({', '.join(dep.problems)})")
    paths = _output_paths(args, pb, dep.controller, dep.solver)
    result, log, ctl, pb = run_deployment(dep, pb)
    return _run_outputs(args, pb, result, log, dep.controller, dep.solver, paths)


# ---- where report / select / compare look by default, and whose store bench may append to ---------
DEFAULT_OUT = "out"   # bench writes out/SUITE by default (never the committed reports/)


def default_store(given) -> str:
    """``given``, else the one store (a directory with runs.csv) under ./out/; UserError otherwise."""
    if given is not None:
        return given
    root = Path(DEFAULT_OUT)
    found = sorted(str(d) for d in root.iterdir() if (d / "runs.csv").is_file()) if root.is_dir() else []
    if len(found) == 1:
        return found[0]
    if not found:
        raise UserError(f"store: expected a store directory, got none given and no store under ./{DEFAULT_OUT}/ "
                        "(run `mpcbench bench` first, or name the store, e.g. reports/latest)")
    raise UserError(f"store: expected one store, got none given and {len(found)} under ./{DEFAULT_OUT}/ "
                    f"({', '.join(found)}): name one")


def foreign_store(out) -> str | None:
    """Why the store at ``out`` was measured elsewhere (another host/CPU, another code version), or None."""
    import json

    from mpcbench.harness.store import git_state
    from mpcbench.util.machine import cpu_name
    mj = Path(out) / "machine.json"
    if not mj.is_file():
        return None
    try:
        m = json.loads(mj.read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return f"its {mj} is unreadable"
    if not isinstance(m, dict):
        return f"its {mj} is not a JSON object"
    import socket
    why = []
    for k, here in (("host", socket.gethostname()), ("cpu", cpu_name())):
        if m.get(k) not in (None, here):
            why.append(f"{k} {m.get(k)!r} (here: {here!r})")
    commit = git_state()[0]
    if m.get("git_commit") and commit and m["git_commit"] != commit:
        why.append(f"code commit {str(m['git_commit'])[:12]} (here: {commit[:12]})")
    return "; ".join(why) or None


def cmd_report(args) -> int:
    from mpcbench.harness.report import write_report
    args.store = default_store(args.store)
    paths = write_report(args.store)
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0


def cmd_select(args) -> int:
    """Exit 0 with deployment.toml written, 1 when nothing is feasible (no file)."""
    import json

    from mpcbench.harness.deployment_toml import select_deployment
    from mpcbench.harness.select import render_text
    sel, out = select_deployment(default_store(args.store), args.deadline_ms, args.cores, replace=args.replace)
    if args.json:
        print(json.dumps(out, indent=2, sort_keys=True))
    elif out["deployment"] is None:
        print("\n".join(render_text(sel)))
        print(f"mpcbench: {out['message']}")
    else:
        print("\n".join(render_text(sel) + [f"wrote {out['deployment']}"]))
    return 0 if out["deployment"] is not None else 1


def cmd_compare(args) -> int:
    from mpcbench.harness.compare import compare, render
    b = default_store(args.store_b)
    print("\n".join(render(compare(args.store_a, b), args.store_a, b)))
    return 0


def cmd_peers(args) -> int:
    """`mpcbench peers install NAME` | `mpcbench peers list`."""
    import sys
    from mpcbench import peers
    if args.peers_command == "list":
        rows = []
        for name in peers.PEERS:
            ok, why, rec = peers.status(name)
            v = rec.get("versions", {})
            rows.append([name, "yes" if ok else "no", why if ok else f"{why}",
                         ", ".join(f"{k} {val}" for k, val in v.items()) or "-"])
        print(text_table(["peer", "installed", "where", "versions"], rows))
        print(f"peers directory: {peers.peers_dir()} (override with MPCBENCH_PEERS_DIR)")
        return 0
    if args.peer not in peers.PEERS:
        raise UserError(f"peers install: expected one of {', '.join(peers.PEERS)}, got {args.peer!r}")
    try:
        res = peers.install(args.peer, force=args.force, python=args.python)
    except RuntimeError as exc:
        print(f"mpcbench: error: {exc}", file=sys.stderr)
        return 1
    v = ", ".join(f"{k} {val}" for k, val in res["versions"].items())
    if res["skipped"]:
        print(f"{args.peer}: already installed in {res['where']} ({v}); nothing written (--force rebuilds)")
    else:
        print(f"{args.peer}: installed in {res['seconds']:.0f} s ({v})")
        print("wrote " + ", ".join(res["written"]))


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
    from mpcbench.cli.executor_args import executor_from_args
    from mpcbench.harness.runner import dry_run, run_bench
    from mpcbench.harness.suites import load_suite

    from mpcbench.harness.suite_checks import check_suite
    axes = _bench_axes(args)
    suite = load_suite(args.suite, args.suites_dir, args.problems_dir, args.solvers_dir, axes)
    check_suite(suite, axes, args.executor, remote=args.executor == "dask" and bool(args.scheduler or
                                                                                   args.scheduler_file))
    if args.out is None:
        args.out = str(Path(DEFAULT_OUT) / suite.id)
    if not args.dry_run and not args.append_foreign:
        why = foreign_store(args.out)
        if why:
            raise UserError(f"{args.out}: expected a store measured here with this code, got one measured with "
                            f"{why}: pass --append-foreign to add this machine's rows to it, or use another --out")
    if args.dry_run:
        dry_run(suite, args.out)
        return 0
    t0 = __import__("time").perf_counter()
    try:
        with executor_from_args(args, cores=suite.cores) as ex:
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
