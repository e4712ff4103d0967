"""`mpcbench report STORE`: report.md and its PNG figures, regenerated from the store alone.

No problem file is read outside the store's ``inputs/`` snapshots (parsed as plain TOML, never
built into a `Problem`), no GP is fitted, no solver runs. Same store, same bytes: rows are
sorted, floats have fixed formats, the report carries no wall-clock date of its own, and
the figures are written without PNG metadata. Each section is one function returning
Markdown lines; every table has a one-line title before it.
"""
from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path

import numpy as np

from mpcbench.errors import UserError
from mpcbench.harness import schema
from mpcbench.harness.select import (problem_settings, GP_CONTROLLERS, REFERENCE_CONTROLLERS, Store, config_label, config_of,
                                     default_deadline, load_store, select)

LADDER_MS = (50.0, 25.0, 10.0, 5.0, 2.0, 1.0)
CLEAN_DEADLINE = 1e12     # [ms] "no deadline": feasibility on every other criterion
METRICS = ("pos_rmse", "pos_me", "yaw_rmse", "yaw_me")


# ---- formatting -----------------------------------------------------------------------------------
def _f(v, fmt=".4f") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return format(v, fmt)


def _table(title: str, header: list[str], rows: list[list]) -> list[str]:
    out = [title, "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c).replace("|", "\\|") for c in r) + " |" for r in rows]
    return out + [""]


def _m(v) -> str:
    return "-" if v is None else str(v)


def _ov(ov: str) -> str:
    return "" if ov in ("{}", "", None) else ov


def _cfg_sort(cfg: tuple):
    c, s, m, ov = cfg
    return (c, s, -1 if m is None else m, ov)


def _mean(v):
    v = [x for x in v if x is not None]
    return sum(v) / len(v) if v else None


def _median(v):
    v = [x for x in v if x is not None]
    return float(np.median(v)) if v else None


# ---- the data every section shares ----------------------------------------------------------------------
class Ctx:
    """The store plus what several sections need (computed once)."""

    def __init__(self, store: Store):
        self.store = store
        self.rows = sorted(store.runs, key=lambda r: tuple((v is None, v) for v in (r.get(k) for k in schema.KEY)))
        self.done = [r for r in self.rows if r.get("run_status") == "done"]
        self.problems = sorted({r["problem"] for r in self.rows})
        self.configs = sorted({config_of(r) for r in self.rows}, key=_cfg_sort)
        try:
            self.deadline, self.deadline_source = default_deadline(store)
        except UserError:     # no suite deadline and no dt: the report still renders
            self.deadline, self.deadline_source = None, "unknown (no suite deadline, no dt in the run JSONs)"
        self.dt_ms = {}
        for r in self.rows:
            if r["problem"] not in self.dt_ms:
                js = store.run_json(r) or {}
                dt = problem_settings(js).get("dt")
                if isinstance(dt, (int, float)):
                    self.dt_ms[r["problem"]] = 1e3 * dt
        budgets = sorted({r.get("cores") for r in self.rows if r.get("cores") is not None})
        suite_cores = ((store.suite or {}).get("machine") or {}).get("cores")
        # one core budget per comparison: with several in the store, the suite's (else the commonest) decides
        self.cores = None
        if len(budgets) > 1:
            common = Counter(r.get("cores") for r in self.rows if r.get("cores") is not None)
            self.cores = suite_cores if suite_cores in budgets else sorted(common.items(),
                                                                           key=lambda kv: (-kv[1], kv[0]))[0][0]
        self.clean = self.select(CLEAN_DEADLINE) if any(
            r["controller"] not in REFERENCE_CONTROLLERS for r in self.rows) else None
        self._steps: dict = {}
        self.missing_steps = 0

    def select(self, deadline_ms: float):
        """`mpcbench select`'s rule at this deadline, on the report's core budget."""
        return select(self.store, deadline_ms, self.cores)

    def cycles(self, row: dict):
        """Per-step cycle times [ms] (step_ms + gp_refit_ms) of one cell, k = 0..K-1; None without the CSV."""
        key = row.get("run_file") or schema.cell_slug(row)
        if key not in self._steps:
            p = self.store.steps_csv(row)
            arr = None
            if p.is_file():
                import csv
                with open(p, newline="", encoding="utf-8") as fh:
                    rd = csv.DictReader(fh)
                    vals = []
                    for rec in rd:
                        try:
                            s = float(rec["step_ms"])
                        except (KeyError, TypeError, ValueError):
                            vals = None
                            break
                        g = rec.get("gp_refit_ms", rec.get("refit_ms")) or ""
                        vals.append(s + (float(g) if g not in ("", "nan") else 0.0))
                arr = np.asarray(vals, float) if vals else None
            if arr is None:
                self.missing_steps += 1
            self._steps[key] = arr
        return self._steps[key]


# ---- sections ---------------------------------------------------------------------------------------------
def section_header(ctx: Ctx) -> list[str]:
    st, suite = ctx.store, ctx.store.suite or {}
    rows = ctx.rows
    versions = (st.machine or {}).get("versions") or {}
    if not versions and ctx.done:
        versions = (st.run_json(ctx.done[0]) or {}).get("versions") or {}
    started = sorted(r["started_at"] for r in rows if r.get("started_at"))
    finished = sorted(r["finished_at"] for r in rows if r.get("finished_at"))
    status = Counter(r.get("run_status") for r in rows)
    out = [f"# Benchmark report: {suite.get('id', st.path.name)}", ""]
    if suite.get("description"):
        out += [str(suite["description"]), ""]
    out += ["Regenerated by `mpcbench report` from this store alone (runs.csv, crosscheck.csv, runs/, inputs/, "
            "machine.json); no problem file outside the store is read and no GP is refitted.", ""]
    out += _table("Store summary:", ["item", "value"], [
        ["store", st.path.name], ["suite", suite.get("id", "-")],
        ["cells (last row per key)", f"{len(rows)} ({', '.join(f'{k} {v}' for k, v in sorted(status.items()))})"],
        ["problems", ", ".join(ctx.problems)],
        ["controllers", ", ".join(sorted({r['controller'] for r in rows}))],
        ["presets", ", ".join(sorted({r['solver'] for r in rows if r.get('solver')}))],
        ["support sizes M", ", ".join(str(m) for m in sorted({r['support_size'] for r in rows
                                                              if r.get('support_size') is not None}))],
        ["gp seeds / noise seeds", f"{sorted({r.get('gp_seed') for r in rows if r.get('gp_seed') is not None})} / "
                                   f"{sorted({r.get('noise_seed') for r in rows if r.get('noise_seed') is not None})}"],
        ["repeats", str(len({r.get('repeat') for r in rows}))],
        ["run ids", ", ".join(sorted({r['run_id'] for r in rows if r.get('run_id')})) or "-"],
        ["git commits", ", ".join(sorted({r['git_commit'] for r in rows if r.get('git_commit')})) or "-"],
        ["mpcbench / casadi", f"{versions.get('mpcbench', '-')} / {versions.get('casadi', '-')}"],
        ["CPU", str((st.machine or {}).get("cpu", "-"))],
        ["measured", f"{started[0] if started else '-'} to {finished[-1] if finished else '-'}"],
        ["deadline for selection", f"{_f(ctx.deadline, 'g')} ms ({ctx.deadline_source})"],
    ])
    return out


def section_settings(ctx: Ctx) -> list[str]:
    st = ctx.store
    out = ["## Settings", ""]
    prow = []
    for p in ctx.problems:
        r = next((r for r in ctx.rows if r["problem"] == p and st.run_json(r)), None)
        s = problem_settings(st.run_json(r)) if r else {}
        dist = s.get("disturbance") or {}
        noise = s.get("noise_std") or []
        R = s.get("R") or []
        gp = s.get("gp") or {}
        prow.append([p, s.get("vehicle", "-"), _f(s.get("duration"), "g"), _f(s.get("dt"), "g"),
                     _m(s.get("horizon")), dist.get("kind", "-") if isinstance(dist, dict) else "-",
                     _f(R[0], "g") if R else "-", "yes" if any(noise) else "no",
                     f"{gp.get('n_samples', '-')} / {gp.get('selection', '-')}"])
    out += _table("Problems as run (resolved settings from the run JSONs; full settings in runs/*.json):",
                  ["problem", "vehicle", "duration [s]", "dt [s]", "N", "disturbance", "R [1/N^2]", "sensor noise",
                   "GP samples / selection"], prow)
    for name in sorted({r["solver"] for r in ctx.rows if r.get("solver")}):
        snap = st.preset_snapshot(name)
        if snap is None:
            out += [f"Preset `{name}`: no snapshot in inputs/solvers/ (a generated preset or an incomplete store).",
                    ""]
            continue
        rows = [["backend", "", snap.get("backend", "-")]]
        for sec in ("options", "native"):
            for k, v in sorted((snap.get(sec) or {}).items()):
                rows.append([sec, k, json.dumps(v) if not isinstance(v, str) else v])
        out += _table(f"Preset `{name}`: {snap.get('description', '')} (every explicit option, from "
                      f"inputs/solvers/{name}.toml):", ["table", "option", "value"], rows)
    return out


def _paper(ctx: Ctx, problem: str) -> dict:
    snap = ctx.store.problem_snapshot(problem) or {}
    pp = snap.get("paper") or {}
    cols = pp.get("columns") or []
    out = {"table": pp.get("table")}
    for m in METRICS:
        vals = pp.get(m)
        if isinstance(vals, list) and len(vals) == len(cols):
            for c, v in zip(cols, vals):
                out.setdefault(c, {})[m] = v
    return out


def section_tracking(ctx: Ctx) -> list[str]:
    out = ["## Tracking per scenario", "",
           "Position in m, yaw in rad; mean over gp seeds, noise seeds and repeats of the cells that finished "
           "(`run_status = done`). The paper's numbers come from the scenario snapshot's [paper] table.", ""]
    for p in ctx.problems:
        paper = _paper(ctx, p)
        groups: dict = {}
        for r in ctx.done:
            if r["problem"] == p:
                groups.setdefault(config_of(r), []).append(r)
        rows = []
        for cfg in sorted(groups, key=_cfg_sort):
            g = groups[cfg]
            pap = paper.get(cfg[0], {})
            rows.append([cfg[0], cfg[1] or "-", _m(cfg[2]), _ov(cfg[3]) or "-", len(g)]
                        + [_f(_mean([r.get(m) for r in g])) for m in METRICS]
                        + [_f(pap.get("pos_rmse"), ".3f"), _f(pap.get("yaw_rmse"), ".3f")])
        tab = f"paper Table {paper['table']}" if paper.get("table") else "no paper numbers for this scenario"
        out += _table(f"Tracking on `{p}` ({tab}):", ["controller", "preset", "M", "overrides", "cells",
                                                      "pos RMSE", "pos ME", "yaw RMSE", "yaw ME", "paper pos RMSE",
                                                      "paper yaw RMSE"], rows)
    return out


def _timing_rows(ctx: Ctx):
    """Per configuration: pooled cycle statistics [ms] and the per-repeat spread."""
    groups: dict = {}
    for r in ctx.done:
        groups.setdefault(config_of(r), []).append(r)
    out = []
    for cfg in sorted(groups, key=_cfg_sort):
        g = groups[cfg]
        pooled, firsts, per_rep, fallback = [], [], {}, 0
        miss_dl = miss_dt = total = 0
        for r in g:
            cyc = ctx.cycles(r)
            if cyc is None or len(cyc) < 2:
                fallback += 1
                continue
            rest = cyc[1:]
            pooled.append(rest)
            firsts.append(float(cyc[0]))
            per_rep.setdefault(r.get("repeat"), []).append(rest)
            total += len(rest)
            if ctx.deadline is not None:
                miss_dl += int(np.sum(rest > ctx.deadline))
            dt = ctx.dt_ms.get(r["problem"])
            if dt is not None:
                miss_dt += int(np.sum(rest > dt))
        d = {"cfg": cfg, "cells": len(g), "from_rows": fallback}
        if pooled:
            a = np.concatenate(pooled)
            d.update(first=float(np.median(firsts)), median=float(np.median(a)), p95=float(np.percentile(a, 95)),
                     p99=float(np.percentile(a, 99)), max=float(np.max(a)),
                     miss_deadline=miss_dl / total if ctx.deadline is not None else None,
                     miss_dt=miss_dt / total if ctx.dt_ms else None)
            if len(per_rep) > 1:
                reps = [np.percentile(np.concatenate(v), 99) for _, v in sorted(per_rep.items())]
                meds = [np.median(np.concatenate(v)) for _, v in sorted(per_rep.items())]
                d["spread_p99"] = float(max(reps) - min(reps))
                d["spread_median"] = float(max(meds) - min(meds))
        else:     # no per-step tables: the rows' own summaries (not pooled)
            d.update(first=_median([r.get("solve_time_ms_first") for r in g]),
                     median=_median([r.get("cycle_ms_median") for r in g]),
                     p99=max((r["cycle_ms_p99"] for r in g if r.get("cycle_ms_p99") is not None), default=None),
                     max=max((r["cycle_ms_max"] for r in g if r.get("cycle_ms_max") is not None), default=None),
                     miss_deadline=_mean([r.get("miss_rate_at_deadline") for r in g]),
                     miss_dt=_mean([r.get("deadline_miss_rate") for r in g]))
        for k in ("setup_s", "gp_refit_ms_median", "split_linearize_ms", "split_qp_build_ms", "split_qp_solve_ms",
                  "split_nlp_solve_ms", "split_other_ms"):
            d[k] = _median([r.get(k) if r.get(k) is not None else _from_json(ctx, r, k) for r in g])
        out.append(d)
    return out


def _from_json(ctx: Ctx, row: dict, col: str):
    """A per-step median the row lacks, from the cell's run JSON (time_split_ms / gp_refit_ms) [ms]."""
    js = ctx.store.run_json(row) or {}
    if col == "gp_refit_ms_median":
        return (js.get("gp_refit_ms") or {}).get("median")
    if col.startswith("split_"):
        return ((js.get("time_split_ms") or {}).get(col[len("split_"):-len("_ms")]) or {}).get("median")
    return None


def section_timing(ctx: Ctx) -> list[str]:
    trs = _timing_rows(ctx)
    dl = _f(ctx.deadline, "g")
    rows = []
    for d in trs:
        c, s, m, ov = d["cfg"]
        rows.append([c, s or "-", _m(m), f"{d['cells']}" + ("*" if d["from_rows"] else ""), _f(d.get("first"), ".2f"), _f(d.get("median"), ".3f"), _f(d.get("p95"), ".3f"),
                     _f(d.get("p99"), ".3f"), _f(d.get("max"), ".3f"), _f(d.get("spread_median"), ".3f"),
                     _f(d.get("spread_p99"), ".3f"),
                     _f(None if d.get("miss_deadline") is None else 100 * d["miss_deadline"], ".1f"),
                     _f(None if d.get("miss_dt") is None else 100 * d["miss_dt"], ".1f"), _f(d.get("setup_s"), ".2f")])
    out = ["## Timing", "",
           "Cycle = controller step + online GP refit, the compute one control period must hold, over steps k >= 1 "
           "pooled across the repeats (and problems and seeds) of each configuration; the first step (k = 0) is "
           "the median over cells. Spread = max - min over repeats of the per-repeat median / p99. Set-up "
           "(OCP, backend, GP fit) is never inside a cycle.", ""]
    out += _table(f"Cycle time per preset and M [ms] (misses: share of pooled steps over the {dl} ms deadline "
                  "and over dt; `N*`: some cells lack per-step tables, pooled over the others, or the rows' own summaries when none has one):",
                  ["controller", "preset", "M", "cells", "first", "median", "p95", "p99", "max", "spread median",
                   "spread p99", "miss > deadline [%]", "miss > dt [%]", "set-up [s]"], rows)
    srows = []
    for d in trs:
        c, s, m, ov = d["cfg"]
        if c == "pid":
            continue
        srows.append([c, s or "-", _m(m)] + [_f(d.get(k), ".3f") for k in (
            "split_linearize_ms", "split_qp_build_ms", "split_qp_solve_ms", "split_nlp_solve_ms", "split_other_ms",
            "gp_refit_ms_median")])
    out += _table("Where a step's time goes [ms] (median over cells of each cell's per-step median; '-' where the "
                  "backend has no such phase):", ["controller", "preset", "M", "linearise", "QP build", "QP solve",
                                                   "NLP solve", "other", "GP refit"], srows)
    return out


def section_reliability(ctx: Ctx) -> list[str]:
    groups: dict = {}
    for r in ctx.rows:
        groups.setdefault(config_of(r), []).append(r)
    rows = []
    for cfg in sorted(groups, key=_cfg_sort):
        g = groups[cfg]
        st = Counter(r.get("run_status") for r in g)
        statuses: Counter = Counter()
        for r in g:
            try:
                statuses.update(json.loads(r.get("statuses") or "{}"))
            except (TypeError, json.JSONDecodeError):
                pass
        rows.append([cfg[0], cfg[1] or "-", _m(cfg[2]), _ov(cfg[3]) or "-", len(g),
                     ", ".join(f"{k} {v}" for k, v in sorted(st.items())),
                     sum(r.get("failures") or 0 for r in g), sum(r.get("fallbacks") or 0 for r in g),
                     sum(r.get("saturated_steps") or 0 for r in g),
                     ", ".join(f"{k} {v}" for k, v in sorted(statuses.items())) or "-"])
    out = ["## Reliability", ""]
    out += _table("Run statuses, failed solves (no usable solution), fallbacks (a fallback control applied), "
                  "saturated steps and solver statuses, summed over cells:",
                  ["controller", "preset", "M", "overrides", "cells", "run status", "failures", "fallbacks",
                   "saturated", "solver statuses"], rows)
    errs = [r for r in ctx.rows if r.get("run_status") != "done"]
    if errs:
        out += _table("Cells that did not finish:", ["problem", "configuration", "gp seed", "noise seed", "repeat",
                                                     "status", "error"],
                      [[r["problem"], config_label(config_of(r)), _m(r.get("gp_seed")), _m(r.get("noise_seed")),
                        _m(r.get("repeat")), r.get("run_status"), (r.get("error") or "-")[:160]] for r in errs])
    xc = sorted(ctx.store.crosschecks, key=lambda x: tuple((v is None, v) for v in
                                                           (x.get(k) for k in schema.CROSSCHECK_KEY)))
    if xc:
        verdicts = Counter(x.get("verdict") for x in xc)
        out += _table("Cross-check verdicts (same recorded steps replayed to every preset, compared with the "
                      f"reference; {', '.join(f'{k} {v}' for k, v in sorted(verdicts.items()))}):",
                      ["problem", "controller", "M", "preset", "reference", "verdict", "reason", "max |du0| [N]",
                       "max defect", "closed-loop pos RMSE [m]"],
                      [[x["problem"], x["controller"], _m(x.get("support_size")), x.get("preset"),
                        x.get("reference") or "-", x.get("verdict") or "-", (x.get("reason") or "-")[:120],
                        _f(x.get("max_du0_N"), ".2e"), _f(x.get("max_defect"), ".2e"),
                        _f(x.get("closed_loop_pos_rmse"))] for x in xc])
    else:
        out += ["No cross-check records in this store (crosscheck.csv absent or empty).", ""]
    return out


def _sweep_series(ctx: Ctx) -> dict:
    series: dict = {}
    for cfg in ctx.configs:
        c, s, m, ov = cfg
        if c not in GP_CONTROLLERS or m is None or ov != "{}":
            continue
        g = [r for r in ctx.done if config_of(r) == cfg]
        per_p: dict = {}
        for r in g:
            per_p.setdefault(r["problem"], []).append(r.get("pos_rmse"))
        rm = _mean([_mean(v) for v in per_p.values()])
        p99 = max((r["cycle_ms_p99"] for r in g if r.get("cycle_ms_p99") is not None), default=None)
        if rm is not None and p99 is not None:
            series.setdefault((c, s), []).append((m, rm, p99))
    return series


def section_sweep(ctx: Ctx, figures: dict) -> list[str]:
    series = _sweep_series(ctx)
    out = ["## Support-set sweep", ""]
    if not series:
        return out + ["No GP-controller cells with a support size finished in this store.", ""]
    rows = [[c, s, m, _f(rm), _f(p99, ".3f")] for (c, s) in sorted(series) for m, rm, p99 in sorted(series[(c, s)])]
    figures["sweep.png"] = ("sweep", series)
    out += ["![support-set sweep](figures/sweep.png)", ""]
    out += _table("Position RMSE (mean over problems of the seed-and-repeat mean) and p99 cycle time (max over "
                  "cells) against M:", ["controller", "preset", "M", "pos RMSE [m]", "p99 cycle [ms]"], rows)
    return out


def _pareto_points(ctx: Ctx):
    if ctx.clean is None:
        return [], []
    pts = []
    for c in ctx.clean.feasible:
        ctl, preset, m, ov = c.config
        pts.append({"label": c.label, "controller": ctl, "preset": preset, "M": m, "p99": c.cycle_p99_max,
                    "median": c.cycle_median_mean, "score": c.score, "rmse": _mean(list(c.pos_rmse.values()))})
    pts.sort(key=lambda p: (p["p99"], p["score"], p["label"]))
    front, best = [], math.inf
    for i, p in enumerate(pts):
        if p["score"] < best:
            front.append(i)
            best = p["score"]
    return pts, front


def section_pareto(ctx: Ctx, figures: dict) -> list[str]:
    pts, front = _pareto_points(ctx)
    out = ["## Accuracy against p99 cycle time", ""]
    if not pts:
        return out + ["No MPC configuration passed every criterion other than the deadline; nothing to plot.", ""]
    figures["pareto.png"] = ("pareto", pts, front)
    out += ["Points: every MPC configuration with a finished, failure-free, cross-check-clean cell on every "
            "problem x seed x repeat (others are listed under Reliability and in the selection). Error = mean over "
            "problems of the position RMSE relative to the best such configuration (1 = best); p99 = the worst "
            "cell's p99 cycle time, the number `select` compares with a deadline"
            + (f"; rows of the {ctx.cores}-core budget only." if ctx.cores is not None else "."), "",
            "![Pareto front](figures/pareto.png)", ""]
    out += _table("The Pareto front (no other configuration is both faster at p99 and more accurate):",
                  ["configuration", "p99 cycle [ms]", "median cycle [ms]", "relative RMSE", "mean pos RMSE [m]"],
                  [[pts[i]["label"], _f(pts[i]["p99"], ".3f"), _f(pts[i]["median"], ".3f"), _f(pts[i]["score"]),
                    _f(pts[i]["rmse"])] for i in front])
    return out


def section_ladder(ctx: Ctx) -> list[str]:
    out = ["## Selection for a ladder of deadlines", ""]
    if ctx.clean is None:
        return out + ["No MPC candidates in this store.", ""]
    ladder = sorted(set(LADDER_MS) | ({ctx.deadline} if ctx.deadline else set()), reverse=True)
    best = {}
    for c in ctx.clean.feasible:
        for p, v in c.pos_rmse.items():
            best[p] = min(best.get(p, math.inf), v)
    rows = []
    for d in ladder:
        sel = ctx.select(d)
        ch = sel.choice
        tag = f"{d:g}" + (" (default)" if ctx.deadline and d == ctx.deadline else "")
        if ch is None:
            rows.append([tag, "nothing feasible", "-", "-", "-", "-", 0, "-"])
            continue
        cost = _mean([ch.pos_rmse[p] / best[p] for p in ch.pos_rmse if best.get(p)])
        rows.append([tag, ch.label, _f(ch.cycle_p99_max, ".3f"), _f(ch.cycle_median_mean, ".3f"),
                     _f(_mean(list(ch.pos_rmse.values()))), _f(None if cost is None else 100 * (cost - 1), "+.1f"),
                     len(sel.feasible), sel.runner_up.label if sel.runner_up else "-"])
    out += ["The rule of `mpcbench select` (feasible on every cell: done, zero failures, no failed cross-check, "
            "p99 cycle <= deadline; best mean relative RMSE, ties within 1% to the lower median cycle, then the "
            "smaller M), applied at each deadline"
            + (f" to the rows measured under the {ctx.cores}-core budget (`--cores {ctx.cores}`); the store mixes "
               "core budgets." if ctx.cores is not None else "."), ""]
    out += _table("What each deadline buys (accuracy cost: mean over problems of the RMSE relative to the most "
                  "accurate configuration with no deadline):",
                  ["deadline [ms]", "chosen", "p99 [ms]", "median [ms]", "mean pos RMSE [m]", "accuracy cost [%]",
                   "feasible", "runner-up"], rows)
    return out


def section_flags(ctx: Ctx) -> list[str]:
    out = ["## Rows from other commits or core budgets", ""]
    m = ctx.store.machine or {}
    commits = Counter(r.get("git_commit") for r in ctx.rows if r.get("git_commit"))
    ref_commit = m.get("git_commit") or (sorted(commits.items(), key=lambda kv: (-kv[1], kv[0]))[0][0]
                                         if commits else None)
    cores = Counter(r.get("cores") for r in ctx.rows if r.get("cores") is not None)
    suite_cores = ((ctx.store.suite or {}).get("machine") or {}).get("cores")
    ref_cores = suite_cores if isinstance(suite_cores, int) else (
        sorted(cores.items(), key=lambda kv: (-kv[1], kv[0]))[0][0] if cores else None)
    flagged = []
    for r in ctx.rows:
        why = []
        if ref_commit and r.get("git_commit") and r["git_commit"] != ref_commit:
            why.append(f"commit {r['git_commit']} (store: {ref_commit})")
        if r.get("git_dirty"):
            why.append("uncommitted changes (git_dirty)")
        if ref_cores is not None and r.get("cores") is not None and r["cores"] != ref_cores:
            why.append(f"cores = {r['cores']} (budget: {ref_cores})")
        if r.get("timed") is False:
            why.append("not timed in isolation (timed = false)")
        if why:
            flagged.append([r["problem"], config_label(config_of(r)), _m(r.get("gp_seed")), _m(r.get("noise_seed")),
                            _m(r.get("repeat")), "; ".join(why)])
    if not flagged:
        return out + [f"None: every row is from commit {ref_commit or '-'} under a {ref_cores or '-'}-core budget, "
                      "timed in isolation, from a clean tree.", ""]
    return out + _table(f"Flagged rows ({len(flagged)}); compare their timings with care:",
                        ["problem", "configuration", "gp seed", "noise seed", "repeat", "flag"], flagged)


def _flatten(d, prefix=""):
    out = []
    for k in sorted(d):
        v = d[k]
        if isinstance(v, dict) and v:
            out += _flatten(v, f"{prefix}{k}.")
        else:
            out.append([f"{prefix}{k}", json.dumps(v) if not isinstance(v, str) else v])
    return out


def section_machine(ctx: Ctx) -> list[str]:
    m = ctx.store.machine
    out = ["## Machine", ""]
    if not m:
        return out + ["No machine.json in this store: the machine these timings come from is unknown.", ""]
    return out + _table("machine.json (CPU, affinity, thread settings, versions, git):", ["key", "value"], _flatten(m))


def section_limitations(ctx: Ctx) -> list[str]:
    lim = []
    reps = len({r.get("repeat") for r in ctx.rows})
    if reps < 2:
        lim.append("One repeat per cell: the spread between repeats, and so the timing noise, is unknown.")
    if ctx.missing_steps:
        lim.append(f"{ctx.missing_steps} cell(s) have no per-step table: their timing is the row's own summary, "
                   "not pooled.")
    if any(r.get("timed") is False for r in ctx.rows):
        lim.append("Some cells ran side by side (timed = false): their cycle times are not deadline evidence.")
    if any((r.get("solver") or "").startswith("sqp-qpsolvers-") for r in ctx.rows):
        lim.append("sqp-qpsolvers-* presets call QP solvers statelessly (set-up and factorisation every QP, "
                   "primal-only warm start); the native presets keep one solver object.")
    skipped = [x for x in ctx.store.crosschecks if x.get("verdict") in ("skipped", "reported")]
    if skipped:
        lim.append(f"{len(skipped)} cross-check record(s) carry no pass/fail verdict (skipped, or RTI's per-step "
                   "|du0| reported only): those configurations are selectable without an independent check.")
    if not ctx.store.crosschecks:
        lim.append("No cross-check ran: selection relied on solver statuses alone.")
    lim += ["Times are wall-clock per control step in Python (parameter packing and solution extraction "
            "included), measured on this machine only; never compare them with another machine's.",
            "No thermal-throttling or frequency-scaling check; a shared or virtual machine adds noise to the tail "
            "(p99, max).",
            "Deadlines are measured, not enforced: a step over the deadline is counted, never cut short.",
            "The paper reports no solve times; its tracking numbers come from its own implementation (CasADi + "
            "IPOPT), so differences of a few mm are expected."]
    return ["## Known limitations", ""] + [f"- {x}" for x in lim] + [""]


def section_timing_json(ctx: Ctx) -> list[str]:
    try:
        from mpcbench.harness.timing import timing_section
    except ImportError:
        return []
    lines = timing_section(ctx.store.path)
    return list(lines) + ([""] if lines and lines[-1] != "" else [])


def section_conclusion(ctx: Ctx) -> list[str]:
    out = ["## What to conclude", ""]
    pts = []
    if not ctx.done:
        pts.append("No cell of this store finished (`run_status = done`): there is nothing to conclude from it yet.")
    if ctx.deadline is not None and ctx.clean is not None:
        sel = ctx.select(ctx.deadline)
        ch = sel.choice
        if ch is not None:
            pts.append(f"At the default deadline ({ctx.deadline:g} ms, {ctx.deadline_source}) deploy **{ch.label}**: "
                       f"p99 cycle {ch.cycle_p99_max:.3f} ms, median {ch.cycle_median_mean:.3f} ms, mean position "
                       f"RMSE {_mean(list(ch.pos_rmse.values())):.4f} m; {sel.margin()}.")
        else:
            pts.append(f"At the default deadline ({ctx.deadline:g} ms) no configuration is feasible: see the "
                       "ladder and the reliability tables for the first failed criterion of each.")
    if ctx.clean is not None:
        fastest = None
        for d in sorted(LADDER_MS):
            s = ctx.select(d)
            if s.choice is not None:
                fastest = (d, s.choice)
                break
        if fastest:
            pts.append(f"The tightest deadline of the ladder that anything meets is {fastest[0]:g} ms "
                       f"({fastest[1].label}, p99 {fastest[1].cycle_p99_max:.3f} ms).")
        else:
            pts.append("No configuration meets even the loosest deadline of the ladder (50 ms) on every cell.")
        bad = [c for c in ctx.clean.rejected]
        if bad:
            crit = Counter(c.criterion for c in bad)
            pts.append(f"{len(bad)} MPC configuration(s) are unusable whatever the deadline ("
                       + ", ".join(f"{k}: {v}" for k, v in sorted(crit.items())) + ").")
    gains = []
    for p in ctx.problems:
        nom = [r["pos_rmse"] for r in ctx.done if r["problem"] == p and r["controller"] == "nominal-mpc"
               and r.get("pos_rmse") is not None]
        gp = [r["pos_rmse"] for r in ctx.done if r["problem"] == p and r["controller"] in GP_CONTROLLERS
              and r.get("pos_rmse") is not None]
        if nom and gp:
            gains.append(1 - min(gp) / min(nom))
    if gains:
        pts.append(f"GP correction: the best GP-MPC cell's position RMSE is {100 * np.mean(gains):.0f}% below the "
                   f"best nominal-MPC cell's on average over {len(gains)} problem(s) (range "
                   f"{100 * min(gains):.0f}% to {100 * max(gains):.0f}%; the paper claims more than 40%).")
    reps = len({r.get("repeat") for r in ctx.rows})
    pts.append("Timing differences smaller than the spread between repeats are noise"
               + (" (one repeat here: the spread is unknown, so treat close timings as ties)." if reps < 2 else "."))
    return out + [f"- {x}" for x in pts] + [""]


# ---- assembly -------------------------------------------------------------------------------------------
def build(store: Store) -> tuple[str, dict]:
    """(report.md text, {figure file: spec}); pure function of the store's files."""
    ctx = Ctx(store)
    figures: dict = {}
    parts = [section_header(ctx), section_settings(ctx), section_tracking(ctx), section_timing(ctx),
             section_reliability(ctx), section_sweep(ctx, figures), section_pareto(ctx, figures),
             section_ladder(ctx), section_flags(ctx), section_machine(ctx), section_timing_json(ctx),
             section_limitations(ctx), section_conclusion(ctx)]
    text = "\n".join(line for part in parts for line in part).rstrip("\n") + "\n"
    return text, figures


def write_report(store_dir) -> list[Path]:
    """Write report.md and figures/*.png into the store; returns the files written."""
    from mpcbench.harness import figures as F
    from mpcbench.util.io import write_text
    store = load_store(store_dir)
    text, figs = build(store)
    figdir = store.path / schema.FIGURES_DIR
    written = []
    if figs:
        figdir.mkdir(exist_ok=True)
    for name, spec in sorted(figs.items()):
        path = figdir / name
        if spec[0] == "sweep":
            F.sweep_figure(path, spec[1])
        else:
            F.pareto_figure(path, spec[1], spec[2], deadlines=LADDER_MS)
        written.append(path)
    md = store.path / schema.REPORT_MD
    write_text(md, text)
    return [md] + written


def report_command(args) -> int:
    paths = write_report(args.store)
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0
