"""`mpcbench reproduce`: the paper's tables (2-11) reproduced, ours beside the paper's.

Every run is stored as a plain record (``runs/PROBLEM_CONTROLLER.json``, spec section 12,
and ``runs/PROBLEM_CONTROLLER.csv``, the per-step table); `render_report` regenerates the
Markdown report and the figures from those files alone.
"""
from __future__ import annotations

import csv
import json
import time
from pathlib import Path

import numpy as np


PAPER_SCENARIOS = ["circle-1", "circle-2", "l-shape", "lemniscate", "lemniscate-const", "lemniscate-tv",
                   "lemniscate-tv-offset"]
POOL_SCENARIOS = ["pool-circle", "pool-figure"]
UNDISTURBED = ["circle-1", "circle-2", "l-shape", "lemniscate"]
DISTURBED = ["lemniscate-const", "lemniscate-tv", "lemniscate-tv-offset"]
CONTROLLERS = ["pid", "nominal-mpc", "offline-gp-mpc", "online-gp-mpc", "oracle-mpc"]
POOL_CONTROLLERS = ["pid", "nominal-mpc", "offline-gp-mpc", "oracle-mpc"]
CLAIM_REDUCTION = 0.40   # the paper's headline: GP-MPC >= 40 % lower RMSE than nominal MPC
METRICS = ["pos_rmse", "pos_me", "yaw_rmse", "yaw_me"]


def _run_all(out: Path, solver: str, problems: list[str], solvers_dir, problems_dir):
    from mpcbench.spec.catalog import get_problem
    from mpcbench.util.io import write_json
    from mpcbench.control.run import run_config
    from mpcbench.control.simulate import write_steps_csv
    runs = out / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    for name in problems:
        pb = get_problem(name, problems_dir)
        ctls = POOL_CONTROLLERS if pb.vehicle.kind == "surface" else CONTROLLERS
        for c in ctls:
            t0 = time.perf_counter()
            res, log, _ = run_config(pb, c, None if c == "pid" else solver, None, solvers_dir)
            write_steps_csv(runs / f"{name}_{c}.csv", pb, log)
            write_json(runs / f"{name}_{c}.json", res)
            m = res["metrics"]
            print(f"{name:22s} {c:15s} pos_rmse {m['pos_rmse']:.4f} m  yaw_rmse {m['yaw_rmse']:.4f} rad  "
                  f"failures {res['failures']}  ({time.perf_counter() - t0:.1f} s)", flush=True)


def _gp_fit_section(problem_name: str, problems_dir) -> tuple[list[str], dict]:
    """Hyperparameters and held-out error per output for M = 20 and all samples."""
    from mpcbench.model import gp
    from mpcbench.spec.catalog import get_problem
    from mpcbench.model.residual import fit_residual_model, residual_targets, sampling_box
    pb = get_problem(problem_name, problems_dir)
    rm = fit_residual_model(pb)
    lo, hi = sampling_box(pb)
    Xt = gp.lhs_box(lo, hi, 1000, seed=pb.gp.seed + 1000)   # held-out test set, independent seed
    Yt = residual_targets(pb.vehicle, Xt)
    names_in = pb.vehicle.gp_input_names
    names_out = [f"d{n}" for n in pb.vehicle.state_names[pb.vehicle.npos + 1:]]
    lines = [f"Training: {pb.gp.n_samples} LHS samples of |nu| <= limits, |F| <= {pb.thrust_limit:g} N, seed "
             f"{pb.gp.seed}; hyperparameters by maximum marginal likelihood (L-BFGS-B, {pb.gp.restarts} restarts) in "
             f"{rm.fit_seconds:.2f} s. Held-out: 1000 fresh LHS points (seed {pb.gp.seed + 1000}).", "",
             "| output | " + " | ".join(f"l[{n}]" for n in names_in) + " | sf2 | sn2 | parameters at a bound |",
             "|---" * (len(names_in) + 4) + "|"]
    for j, o in enumerate(names_out):
        ls = " | ".join(f"{v:.3g}" for v in rm.hyper.lengthscales[j])
        lines.append(f"| {o} | {ls} | {rm.hyper.sf2[j]:.3g} | {rm.hyper.sn2[j]:.2g} | "
                     f"{', '.join(rm.report.at_bound[j]) or '-'} |")
    lines += ["", "Held-out RMSE per output [m/s^2, rad/s^2] (std of the target for scale):", "",
              "| support | " + " | ".join(names_out) + " |", "|---" * (len(names_out) + 1) + "|"]
    lines.append("| target std | " + " | ".join(f"{s:.3g}" for s in Yt.std(axis=0)) + " |")
    held = {}
    sel = []
    for M in sorted({pb.gp.support_size, pb.gp.online_offline}):
        _, _, info = rm.support(M, pb.gp.selection)
        how = "exact" if info["exact"] else f"not reachable exactly: {info['dropped']} point(s) dropped"
        dmin = "-" if info["d_min"] is None else f"{info['d_min']:.4f}"
        sel.append(f"M = {M}: rule {info['rule']}, d_min = {dmin}, {how}")
    for M in (20, pb.gp.n_samples):
        Xs, Ys, info = rm.support(M, pb.gp.selection)
        pred = gp.predict_mean(Xt, Xs, gp.fit_alpha(Xs, Ys, rm.hyper), rm.hyper)
        err = np.sqrt(np.mean((pred - Yt) ** 2, axis=0))
        held[M] = err.tolist()
        lines.append(f"| M = {M} | " + " | ".join(f"{e:.3g}" for e in err) + " |")
    lines += ["", "Support selection (min-max normalised inputs): " + "; ".join(sel) + "."]
    return lines, held


def _load_runs(out: Path) -> dict:
    recs = {}
    for f in sorted((out / "runs").glob("*.json")):
        r = json.loads(f.read_text())
        recs[(r["problem"], r["controller"])] = r
    return recs


def _load_log(out: Path, problem, controller: str):
    from mpcbench.control.simulate import RunLog
    veh = problem.vehicle
    rows = list(csv.DictReader(open(out / "runs" / f"{problem.id}_{controller}.csv", encoding="utf-8")))
    t = np.array([float(r["t"]) for r in rows])
    X = np.array([[float(r[n]) for n in veh.state_names] for r in rows])
    Xr = np.array([[float(r[n + "_ref"]) for n in veh.state_names] for r in rows])
    U = np.array([[float(r[n]) for n in veh.input_names] for r in rows])
    X = np.vstack([X, X[-1:]])
    return RunLog(t, X, Xr, U, np.zeros(len(t)), np.full(len(t), np.nan), [])


def _pct(ours: float, base: float) -> str:
    if base == 0:
        return ""
    return f" ({100 * (ours - base) / base:+.0f}%)"


def render_report(out: Path, problems_dir=None) -> Path:
    """Regenerate ``report.md`` and ``figures/`` from ``runs/`` alone (plus the problem files)."""
    from mpcbench.spec.catalog import get_problem
    from mpcbench.util.plots import bar_chart, run_figure
    from mpcbench.util.io import write_text
    recs = _load_runs(out)
    figs = out / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    any_rec = next(iter(recs.values()))
    L = ["# Reproduction of Wang et al. (Drones 2026), GP-MPC for AUV trajectory tracking", "",
         "Generated by `mpcbench reproduce` from the records in `runs/` (regenerate the text and figures with "
         "`mpcbench reproduce --render-only`). Spec: `docs/spec_gp_mpc_auv.md`; R = 1e-6 (spec section 6), "
         f"solver preset `{any_rec['solver'] if any_rec['solver'] else 'ipopt'}`.", "",
         f"Machine: {any_rec['machine']['cpu']}, {any_rec['machine']['cores']} cores, affinity "
         f"{any_rec['machine']['affinity']}, threads "
         + ", ".join(f"{k}={v if v is not None else 'unset'}" for k, v in any_rec['machine']['threads'].items())
         + "; versions " + ", ".join(f"{k} {v}" for k, v in any_rec["versions"].items()) + ".", "",
         "Position in m, yaw in rad; each cell is *ours / paper*; in brackets our change against our nominal MPC. "
         "`oracle-mpc` (the exact disturbance-free plant as model) bounds what a learned model can reach; the paper "
         "has no such column.", ""]
    verdicts = []
    solver_name = None
    for name in [p for p in PAPER_SCENARIOS if (p, "nominal-mpc") in recs]:
        pb = get_problem(name, problems_dir)
        paper = pb.paper
        cols = paper.get("columns", [])
        L += [f"## Table {paper.get('table', '?')}: {name}", "", f"{pb.description}.", "",
              "| controller | " + " | ".join(METRICS) + " | failures | saturated steps | median / p99 step [ms] |",
              "|---" * (len(METRICS) + 4) + "|"]
        nom = recs[(name, "nominal-mpc")]["metrics"]
        for c in CONTROLLERS:
            r = recs.get((name, c))
            if r is None:
                continue
            solver_name = solver_name or r["solver"]
            cells = []
            for m in METRICS:
                ours = r["metrics"][m]
                pv = paper.get("metrics", {}).get(m, [None] * len(cols))
                pap = pv[cols.index(c)] if c in cols else None
                rel = "" if c == "nominal-mpc" else _pct(ours, nom[m])
                cells.append(f"{ours:.3f} / {'-' if pap is None else f'{pap:.3f}'}{rel}")
            st = r["solve_time_ms"]
            L.append(f"| {c} | " + " | ".join(cells) + f" | {r['failures']} | {r['saturated_steps']} | {st['median']:.1f} / {st['p99']:.1f} |")
        L.append("")
        run_figure(figs / f"{name}.png", pb, {c: _load_log(out, pb, c) for c in CONTROLLERS if (name, c) in recs},
                   f"{name}: ours, all controllers")
        L += [f"![{name}](figures/{name}.png)", ""]
        off, onl = recs.get((name, "offline-gp-mpc")), recs.get((name, "online-gp-mpc"))
        if name in UNDISTURBED and off:
            for m in ("pos_rmse", "yaw_rmse"):
                red = 1 - off["metrics"][m] / nom[m]
                verdicts.append((f"{name}: offline GP-MPC {m} >= 40% below nominal MPC", red >= CLAIM_REDUCTION,
                                 f"{100 * red:.0f}% lower ({off['metrics'][m]:.4f} vs {nom[m]:.4f})"))
        if name in DISTURBED and off and onl:
            for m in ("pos_rmse", "yaw_rmse"):
                ok = onl["metrics"][m] < off["metrics"][m]
                ch = 100 * (1 - onl["metrics"][m] / off["metrics"][m])
                orc = recs.get((name, "oracle-mpc"))
                ctx = f"; oracle-mpc {orc['metrics'][m]:.4f}" if orc else ""
                verdicts.append((f"{name}: online GP-MPC {m} below offline GP-MPC", ok,
                                 f"{onl['metrics'][m]:.4f} vs {off['metrics'][m]:.4f} "
                                 f"({abs(ch):.0f}% {'lower' if ch >= 0 else 'higher'}{ctx})"))
    # Table 8: online over offline under disturbance
    rows8 = [(n, recs.get((n, "offline-gp-mpc")), recs.get((n, "online-gp-mpc"))) for n in DISTURBED]
    rows8 = [r for r in rows8 if r[1] and r[2]]
    if rows8:
        L += ["## Table 8: online over offline GP-MPC under disturbance", "",
              "| case | metric | offline (ours / paper) | online (ours / paper) | improvement ours / paper |",
              "|---|---|---|---|---|"]
        groups, series = [], {"position RMSE": [], "yaw RMSE": []}
        for n, off, onl in rows8:
            pb = get_problem(n, problems_dir)
            pm, cols = pb.paper.get("metrics", {}), pb.paper.get("columns", [])
            for m, label in (("pos_rmse", "position RMSE"), ("yaw_rmse", "yaw RMSE")):
                po, pn = (pm[m][cols.index("offline-gp-mpc")], pm[m][cols.index("online-gp-mpc")]) if m in pm \
                    else (None, None)
                ours_imp = 100 * (1 - onl["metrics"][m] / off["metrics"][m])
                pap_imp = "-" if po is None else f"{100 * (1 - pn / po):.1f}%"
                L.append(f"| {n} | {label} | {off['metrics'][m]:.3f} / {po} | {onl['metrics'][m]:.3f} / {pn} | "
                         f"{ours_imp:.1f}% / {pap_imp} |")
                series[label].append(onl["metrics"][m] / off["metrics"][m])
            groups.append(n)
        L += ["", "Diagnostic (not a verdict): the same runs after the start-up transient, t >= 2 s, and the share "
              "of the squared position error that falls in the first second (every reference starts at full speed "
              "from rest, so the first second is thrust-saturated and dominates the RMSE of the offset case).", "",
              "| case | controller | pos RMSE t >= 2 s | yaw RMSE t >= 2 s | first-second share of sum e_pos^2 |",
              "|---|---|---|---|---|"]
        from mpcbench.control.metrics import tracking_errors
        for n, _, _ in rows8:
            pb = get_problem(n, problems_dir)
            for c in ("offline-gp-mpc", "online-gp-mpc", "oracle-mpc"):
                if (n, c) not in recs:
                    continue
                lg = _load_log(out, pb, c)
                ep, ey = tracking_errors(lg.X[:-1], lg.Xref, pb.vehicle.npos, pb.vehicle.yaw_idx)
                late, early = lg.t >= 2.0, lg.t < 1.0
                L.append(f"| {n} | {c} | {np.sqrt(np.mean(ep[late] ** 2)):.4f} | {np.sqrt(np.mean(ey[late] ** 2)):.4f} "
                         f"| {np.sum(ep[early] ** 2) / np.sum(ep ** 2):.2f} |")
        bar_chart(figs / "online_vs_offline.png", groups, series, "online / offline RMSE",
                  "Online GP-MPC RMSE normalised by offline GP-MPC (< 1: online better)")
        L += ["", "![online vs offline](figures/online_vs_offline.png)", ""]
    # pool tables
    for name in [p for p in POOL_SCENARIOS if (p, "nominal-mpc") in recs]:
        pb = get_problem(name, problems_dir)
        paper = pb.paper
        cols = paper.get("columns", [])
        L += [f"## Table {paper.get('table', '?')}: {name} (a physical experiment in the paper: compare loosely)", "",
              f"{pb.description}. Simulated surface vehicle: Table 1 coefficients scaled by 12.5/7.3 [choice]; "
              "R = 1e-3 as the paper gives it for the pool.", "",
              "| controller | X RMSE | X ME | Y RMSE | Y ME | yaw RMSE | yaw ME | failures | saturated steps (of all) |",
              "|---" * 9 + "|"]
        for c in POOL_CONTROLLERS:
            r = recs.get((name, c))
            if r is None:
                continue
            am = r["axis_metrics"]
            cells = []
            for ours_k, pap_k in (("x_rmse", "x_rmse"), ("x_me", "x_me"), ("y_rmse", "y_rmse"), ("y_me", "y_me"),
                                  ("psi_rmse", "yaw_rmse"), ("psi_me", "yaw_me")):
                pv = paper.get("metrics", {}).get(pap_k)
                pap = pv[cols.index(c)] if (pv and c in cols) else None
                cells.append(f"{am[ours_k]:.3f} / {'-' if pap is None else f'{pap:.3f}'}")
            L.append(f"| {c} | " + " | ".join(cells) + f" | {r['failures']} | {r['saturated_steps']} / {r['steps']} |")
        orc = recs.get((name, "oracle-mpc"))
        if orc and orc["saturated_steps"] > orc["steps"] / 2:
            L += ["", f"Even `oracle-mpc` saturates a thruster on {orc['saturated_steps']} of {orc['steps']} steps: "
                  "with the scaled Table 1 damping and |F| <= 15 N the simulated vehicle cannot follow this "
                  "reference's position *and* yaw together, so each controller trades one for the other (the MPCs "
                  "weight yaw like position, Q = 10; the PID gives up yaw). These numbers measure the thrust limit "
                  "more than the model. The paper's vehicle must have had less damping or more thrust; its "
                  "coefficients are not given."]
        run_figure(figs / f"{name}.png", pb, {c: _load_log(out, pb, c) for c in POOL_CONTROLLERS if (name, c) in recs},
                   f"{name}: ours")
        L += ["", f"![{name}](figures/{name}.png)", ""]
    # verdicts
    L += ["## Verdicts on the paper's claims (judged on RMSE; ME reported, not judged)", ""]
    for text, ok, detail in verdicts:
        L.append(f"- **{'PASS' if ok else 'FAIL'}** {text}: {detail}")
    n_pass = sum(ok for _, ok, _ in verdicts)
    L += ["", f"{n_pass} of {len(verdicts)} claims hold in this reproduction.", ""]
    # PID, as measured
    L += ["### PID, as measured", "",
          "Our PID is the cascade of spec section 7a with per-scenario gains tuned by `mpcbench tune-pid` "
          "(stored in each problem file). The paper's \"GP-MPC beats PID\" claim depends on the PID:", ""]
    for name in [p for p in PAPER_SCENARIOS if (p, "pid") in recs and (p, "offline-gp-mpc") in recs]:
        pid, off = recs[(name, "pid")]["metrics"], recs[(name, "offline-gp-mpc")]["metrics"]
        onl = recs.get((name, "online-gp-mpc"), {}).get("metrics", off)
        best = {m: min(off[m], onl[m]) for m in ("pos_rmse", "yaw_rmse")}
        L.append(f"- {name}: PID pos RMSE {pid['pos_rmse']:.4f} vs best GP-MPC {best['pos_rmse']:.4f} "
                 f"({'GP-MPC better' if best['pos_rmse'] < pid['pos_rmse'] else 'PID better'}); yaw RMSE "
                 f"{pid['yaw_rmse']:.4f} vs {best['yaw_rmse']:.4f} "
                 f"({'GP-MPC better' if best['yaw_rmse'] < pid['yaw_rmse'] else 'PID better'})")
    L.append("")
    gp_lines, _ = _gp_fit_section("lemniscate", problems_dir)
    L += ["## GP residual model (AUV)", ""] + gp_lines + [""]
    # timing
    L += ["## Solve time per step (IPOPT, this machine; measured in one run, not a benchmark)", "",
          "| controller | median [ms] over scenarios | worst p99 [ms] | worst max [ms] | GP refit median [ms] |",
          "|---|---|---|---|---|"]
    for c in CONTROLLERS:
        rs = [r for (p, cc), r in recs.items() if cc == c and p in PAPER_SCENARIOS and c != "pid"]
        if not rs:
            continue
        med = np.median([r["solve_time_ms"]["median"] for r in rs])
        refit = [r["gp_refit_ms"]["median"] for r in rs if r.get("gp_refit_ms")]
        L.append(f"| {c} | {med:.2f} | {max(r['solve_time_ms']['p99'] for r in rs):.2f} | "
                 f"{max(r['solve_time_ms']['max'] for r in rs):.2f} | {f'{np.median(refit):.2f}' if refit else '-'} |")
    L.append("")
    path = out / "report.md"
    write_text(path, "\n".join(L))
    return path


def reproduce_command(args) -> int:
    out = Path(args.out)
    problems = args.problems.split(",") if args.problems else PAPER_SCENARIOS + ([] if args.no_pool else POOL_SCENARIOS)
    if not getattr(args, "render_only", False):
        _run_all(out, args.solver, problems, args.solvers_dir, args.problems_dir)
    path = render_report(out, args.problems_dir)
    print(f"wrote {path}")
    return 0


def render_runs_table(directory, title: str = "Run results") -> str:
    """Markdown table of every run-result JSON in ``directory`` (spec section 12 records), one row each.

    Regenerates e.g. ``reports/backends-lemniscate-m20/README.md`` from its records.
    """
    files = sorted(Path(directory).glob("*.json"))
    runs = [json.loads(f.read_text()) for f in files]
    L = [f"# {title}", "",
         "Regenerate with `python -c \"from mpcbench.studies.reproduce import render_runs_table; "
         f"print(render_runs_table('{directory}', '{title}'), end='')\" > {directory}/README.md`. "
         "Each JSON was written by `mpcbench run PROBLEM --controller C [--support-size M] --solver PRESET "
         "--no-plot --json PRESET.json`, one run after another on an otherwise idle machine. Step time = controller "
         "step from x_k in to u_k out, steps k >= 1 (`first` is step 0); split = per-step medians inside the backend "
         "(linearize, qp_build, qp_solve, nlp_solve, other). Single runs on a shared machine: compare within the table.",
         "", "| problem | controller | M | preset | median ms | p95 | p99 | max | first | failures | statuses | "
         "pos RMSE m | yaw RMSE rad | split medians ms |", "|---" * 14 + "|"]
    for d in runs:
        t, m = d["solve_time_ms"], d["metrics"]
        sp = ", ".join(f"{k} {v['median']:.2f}" for k, v in d.get("time_split_ms", {}).items())
        L.append(f"| {d['problem']} | {d['controller']} | {d['support_size'] or '-'} | {d['solver'] or '-'} | "
                 f"{t['median']:.2f} | {t['p95']:.2f} | {t['p99']:.2f} | {t['max']:.2f} | {t['first']:.1f} | "
                 f"{d['failures']} | {d['statuses']} | {m['pos_rmse']:.5f} | {m['yaw_rmse']:.5f} | {sp} |")
    if runs:
        mc = runs[-1]["machine"]
        L += ["", f"Machine: {mc['cpu']}, {mc['cores']} cores, affinity {mc['affinity']}, threads {mc['threads']}."]
    return "\n".join(L) + "\n"
