"""The speed targets, computed from a store's rows alone (the report's "Speed targets" section).

Configuration: offline GP-MPC on ``lemniscate`` as shipped (overrides none, or ``duration`` only),
median per step over k >= 1 (``solve_time_ms_median``: the whole controller step, x_k in -> u_k
out). Every ratio comes from one ``run_id``: for each target the latest run whose rows give it
(run ids start with the UTC time of the bench, so they sort in time order); a target no run
gives says ``not measured: <why>`` from the latest run that has rows of the configuration.
Cross-check verdicts are the store's latest (``crosscheck.csv``), at M = 20.

Presets by family (names as `solvers/`): RTI = mpcbench presets named ``rti-*``, converged SQP =
``sqp-*``; the acados peer is ``acados-rti`` / ``acados-sqp``, compared on its own per-step
medians (``peer_solve_ms_median`` = acados' ``time_tot``, ``peer_step_ms_median`` = the worker's
whole step from Python; the pipe never counted). "Fastest" = lowest ``solve_time_ms_median``
at M = 20 among the presets of that family whose row finished with no failed step (and, for
SQP, whose cross-check passes).

Targets (`LIMITS`): fastest RTI / acados-rti ``time_tot`` <= 1.5; fastest RTI / acados-rti whole
step < 1; fastest RTI p99 / median <= 2; fastest converged SQP / acados-sqp ``time_tot`` <= 1.5 and
its cross-check passes; ipopt-plain / ipopt >= 3 with ipopt-plain agreeing with ipopt in the
cross-check; least-squares slope of the fastest RTI preset's median over M in {10, 20, 40, 80}
<= 10 us per support point; set-up (``setup_s``, GP fit included) <= 30 s on every row whose
compile cache missed, ``setup_warm_s`` <= 2 s on every compiled row.
"""
from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from mpcbench.harness.plan.suites import PRIVATE_CACHE_DIR
from mpcbench.harness.report import registry
from mpcbench.harness.report.context import dash, fmt_num, ov_text, titled_table
from mpcbench.harness.report.sections import compiled_text
from mpcbench.harness.store import schema

PROBLEM = "lemniscate"
CONTROLLER = "offline-gp-mpc"
M_AT = 20
SIZES = (10, 20, 40, 80)
ALLOWED_OVERRIDES = frozenset({"duration"})   # a shorter run of the same problem is still the problem
ACADOS_RTI, ACADOS_SQP = "acados-rti", "acados-sqp"
LIMITS = {"rti_solve": 1.5, "rti_step": 1.0, "rti_tail": 2.0, "sqp": 1.5, "ipopt": 3.0, "slope_us": 10.0,
          "setup_cold_s": 30.0, "setup_warm_s": 2.0}
TITLES = {   # target id -> (what is measured, the target)
    "rti_solve": ("fastest RTI whole step / acados-rti `solve()` (acados' time_tot)", f"<= {LIMITS['rti_solve']:g}"),
    "rti_step": ("fastest RTI whole step / acados-rti whole step from Python (worker side, pipe not counted)", "< 1"),
    "rti_tail": ("fastest RTI p99 / its own median", f"<= {LIMITS['rti_tail']:g}"),
    "sqp": ("fastest converged SQP (cross-check pass) / acados-sqp (acados' time_tot)", f"<= {LIMITS['sqp']:g}"),
    "sqp_check": ("fastest converged SQP agrees with ipopt (cross-check)", "pass"),
    "ipopt": ("ipopt-plain / ipopt", f">= {LIMITS['ipopt']:g}"),
    "ipopt_check": ("ipopt-plain agrees with ipopt, the cross-check's reference", "pass"),
    "slope": ("fastest RTI median step vs M: least-squares slope", f"<= {LIMITS['slope_us']:g} us per support point"),
    "setup_cold": ("set-up with compilation (compile cache miss), max over rows", f"<= {LIMITS['setup_cold_s']:g} s"),
    "setup_warm": ("second set-up, compile cache warm (setup_warm_s), max over compiled rows",
                   f"<= {LIMITS['setup_warm_s']:g} s"),
}


@dataclass
class Target:
    """One row of the section: what is measured, the ratio, the target, met / missed / not measured."""

    name: str
    target: str
    verdict: str = ""            # "met" | "missed" | "not measured: <why>"
    measured: str = "-"
    ratio: float | None = None
    ratio_text: str = "-"
    run_id: str | None = None
    note: str = ""


class NotMeasured(Exception):
    """A target's inputs are missing in a run (the message says which and why)."""


def _is_peer(solver: str) -> bool:
    return solver.startswith("acados-")


def _allowed(ov) -> bool:
    try:
        d = json.loads(ov or "{}")
    except (TypeError, json.JSONDecodeError):
        return False
    return isinstance(d, dict) and set(d) <= ALLOWED_OVERRIDES


class RunView:
    """The rows of one run_id for the configuration: (solver, M) -> rows (the last row per key, overrides
    "{}" preferred over a duration-only override)."""

    def __init__(self, run_id: str, rows: list[dict]):
        self.run_id = run_id
        groups: dict = {}
        for r in schema.latest(rows):
            groups.setdefault((r.get("solver") or "", r.get("support_size")), []).append(r)
        self.cfg = {}
        for k, g in groups.items():
            plain = [r for r in g if (r.get("overrides") or "{}") == "{}"]
            self.cfg[k] = plain or g
        self.overrides = sorted({r.get("overrides") or "{}" for g in self.cfg.values() for r in g} - {"{}"})

    def rows(self, solver: str, M: int) -> list[dict]:
        return self.cfg.get((solver, M), [])

    def done(self, solver: str, M: int) -> list[dict]:
        """The finished rows of (solver, M); NotMeasured saying why there are none."""
        g = self.rows(solver, M)
        if not g:
            raise NotMeasured(f"no {solver} row at M = {M} in run {self.run_id}")
        d = [r for r in g if r.get("run_status") == "done"]
        if not d:
            r = g[-1]
            raise NotMeasured(f"{solver} at M = {M} is {r.get('run_status')} in run {self.run_id}"
                              + (f" ({(r.get('error') or '')[:160]})" if r.get("error") else ""))
        return d

    def value(self, solver: str, M: int, col: str) -> float:
        """Median over the finished rows of (solver, M) of ``col``; NotMeasured when absent."""
        vals = [r.get(col) for r in self.done(solver, M) if r.get(col) is not None]
        if not vals:
            raise NotMeasured(f"{solver} at M = {M} in run {self.run_id} has no {col}")
        return float(np.median(vals))

    def solvers(self) -> list[str]:
        return sorted({s for s, _ in self.cfg if s})

    def clean(self, solver: str, M: int) -> bool:
        """Finished with a median and not one failed step."""
        try:
            d = self.done(solver, M)
        except NotMeasured:
            return False
        return all((r.get("failures") or 0) == 0 and r.get("solve_time_ms_median") is not None for r in d)

    def fastest(self, prefix: str, M: int = M_AT, admit=None) -> tuple[str, float]:
        """(preset, median [ms]) of the fastest clean mpcbench preset named ``prefix*`` at M (ties: name)."""
        fam = [s for s in self.solvers() if s.startswith(prefix) and not _is_peer(s)]
        if not fam:
            raise NotMeasured(f"no {prefix}* preset in run {self.run_id}")
        ok = [s for s in fam if self.clean(s, M) and (admit is None or admit(s))]
        if not ok:
            why = []
            for s in fam:
                try:
                    d = self.done(s, M)
                    f = sum(r.get("failures") or 0 for r in d)
                    why.append(f"{s}: {f} failed step(s)" if f else f"{s}: not admitted" if admit else f"{s}: no median")
                except NotMeasured as exc:
                    why.append(str(exc))
            raise NotMeasured(f"no {prefix}* preset at M = {M} usable in run {self.run_id} ({'; '.join(why)})")
        best = min(ok, key=lambda s: (self.value(s, M, "solve_time_ms_median"), s))
        return best, self.value(best, M, "solve_time_ms_median")


def _verdicts(crosschecks: list[dict], M: int = M_AT) -> dict:
    """preset -> its latest cross-check row on the configuration at M (overrides "{}" preferred)."""
    out: dict = {}
    for x in crosschecks:
        if x.get("problem") != PROBLEM or x.get("controller") != CONTROLLER or x.get("support_size") != M \
                or not _allowed(x.get("overrides")) or (x.get("condition") or "ideal") != "ideal":
            continue
        prev = out.get(x.get("preset"))
        if prev is None or (prev.get("overrides") or "{}") != "{}" or (x.get("overrides") or "{}") == "{}":
            out[x.get("preset")] = x
    return out


def _ms(v, fmt=".3f") -> str:
    return "-" if v is None else f"{v:{fmt}} ms"


def _judge(t: Target, ratio: float, ok: bool, fmt: str = ".2f", unit: str = "x") -> Target:
    t.ratio, t.ratio_text = ratio, f"{ratio:{fmt}}{unit}"
    t.verdict = "met" if ok else "missed"
    return t


# ---- the targets: each a function of one run (NotMeasured when its inputs are missing) -------------------
def t_rti_solve(v: RunView, xc: dict) -> Target:
    t = Target(*TITLES["rti_solve"])
    s, med = v.fastest("rti-")
    peer = v.value(ACADOS_RTI, M_AT, "peer_solve_ms_median")
    t.measured = f"{s} {_ms(med)} / acados-rti {_ms(peer)}"
    return _judge(t, med / peer, med / peer <= LIMITS["rti_solve"])


def t_rti_step(v: RunView, xc: dict) -> Target:
    t = Target(*TITLES["rti_step"])
    s, med = v.fastest("rti-")
    peer = v.value(ACADOS_RTI, M_AT, "peer_step_ms_median")
    t.measured = f"{s} {_ms(med)} / acados-rti {_ms(peer)}"
    return _judge(t, med / peer, med / peer < LIMITS["rti_step"])


def t_rti_tail(v: RunView, xc: dict) -> Target:
    t = Target(*TITLES["rti_tail"])
    s, med = v.fastest("rti-")
    p99 = v.value(s, M_AT, "solve_time_ms_p99")
    t.measured = f"{s} p99 {_ms(p99)} / median {_ms(med)}"
    fb = [r.get("split_feedback_ms") for r in v.done(s, M_AT) if r.get("split_feedback_ms") is not None]
    if fb:
        fbp = [r.get("feedback_ms_p99") for r in v.done(s, M_AT) if r.get("feedback_ms_p99") is not None]
        t.note = f"{s} feedback phase (x_k known -> u_k): median {_ms(float(np.median(fb)))}" + (
            f", p99 {_ms(float(np.median(fbp)))}" if fbp else "")
    return _judge(t, p99 / med, p99 / med <= LIMITS["rti_tail"])


def _sqp_passing(xc: dict):
    return lambda s: (xc.get(s) or {}).get("verdict") == "pass"


def t_sqp(v: RunView, xc: dict) -> Target:
    t = Target(*TITLES["sqp"])
    if not any(p.startswith("sqp-") for p in xc):
        raise NotMeasured(f"no cross-check of an sqp-* preset at M = {M_AT} in this store")
    s, med = v.fastest("sqp-", admit=_sqp_passing(xc))
    peer = v.value(ACADOS_SQP, M_AT, "peer_solve_ms_median")
    t.measured = f"{s} {_ms(med)} / acados-sqp {_ms(peer)}"
    st: dict = {}
    for r in v.done(ACADOS_SQP, M_AT):   # the peer's iteration limits are facts the reader sees
        try:
            for k, n in json.loads(r.get("statuses") or "{}").items():
                st[k] = st.get(k, 0) + n
        except (TypeError, json.JSONDecodeError, AttributeError):
            pass
    if st and set(st) != {"optimal"}:
        t.note = "acados-sqp step statuses: " + ", ".join(f"{k} {n}" for k, n in sorted(st.items()))
    return _judge(t, med / peer, med / peer <= LIMITS["sqp"])


def t_sqp_check(xc: dict) -> Target:
    t = Target(*TITLES["sqp_check"])
    rows = {p: x for p, x in xc.items() if p.startswith("sqp-")}
    if not rows:
        raise NotMeasured(f"no cross-check of an sqp-* preset at M = {M_AT} in this store")
    passing = sorted(p for p, x in rows.items() if x.get("verdict") == "pass")
    t.measured = ", ".join(f"{p} {x.get('verdict')}" for p, x in sorted(rows.items()))
    t.run_id = ", ".join(sorted({rows[p].get("run_id") or "-" for p in rows}))
    t.verdict = "met" if passing else "missed"
    if not passing:
        t.note = "; ".join(f"{p}: {(x.get('reason') or '')[:120]}" for p, x in sorted(rows.items()))
    t.ratio_text = "-"
    return t


def t_ipopt(v: RunView, xc: dict) -> Target:
    t = Target(*TITLES["ipopt"])
    plain = v.value("ipopt-plain", M_AT, "solve_time_ms_median")
    fast = v.value("ipopt", M_AT, "solve_time_ms_median")
    t.measured = f"ipopt-plain {_ms(plain)} / ipopt {_ms(fast)}"
    return _judge(t, plain / fast, plain / fast >= LIMITS["ipopt"])


def t_ipopt_check(xc: dict) -> Target:
    t = Target(*TITLES["ipopt_check"])
    x = xc.get("ipopt-plain")
    if x is None:
        raise NotMeasured(f"no cross-check of ipopt-plain at M = {M_AT} in this store")
    if (x.get("reference") or "") != "ipopt":
        raise NotMeasured(f"ipopt-plain was cross-checked against {x.get('reference')!r}, not ipopt")
    t.measured, t.run_id = f"ipopt-plain {x.get('verdict')}", x.get("run_id")
    t.verdict = "met" if x.get("verdict") == "pass" else "missed"
    if x.get("reason"):
        t.note = f"ipopt-plain: {x['reason'][:160]}"
    return t


def fit_line(M, ms) -> tuple[float, float]:
    """Least-squares (intercept [ms], slope [ms per support point]) of ``ms`` against ``M``."""
    A = np.column_stack([np.ones(len(M)), np.asarray(M, float)])
    (a, b), *_ = np.linalg.lstsq(A, np.asarray(ms, float), rcond=None)
    return float(a), float(b)


def t_slope(v: RunView, xc: dict) -> Target:
    t = Target(*TITLES["slope"])
    s, _ = v.fastest("rti-")
    ms = [v.value(s, M, "solve_time_ms_median") for M in SIZES]
    a, b = fit_line(SIZES, ms)
    t.measured = (f"{s}: {a:.3f} ms + {1e3 * b:.2f} us x M (M = {', '.join(map(str, SIZES))}: "
                  f"{', '.join(f'{x:.3f}' for x in ms)} ms)")
    return _judge(t, 1e3 * b, 1e3 * b <= LIMITS["slope_us"], ".2f", " us/point")


def _mpcbench_rows(v: RunView) -> list[dict]:
    return [r for (s, _), g in sorted(v.cfg.items(), key=lambda kv: (kv[0][0], kv[0][1] or 0)) if s and not _is_peer(s)
            for r in g if r.get("run_status") == "done"]


def t_setup_cold(v: RunView, xc: dict) -> Target:
    t = Target(*TITLES["setup_cold"])
    rows = _mpcbench_rows(v)
    miss = [r for r in rows if r.get("compile_cache") == "miss" and r.get("setup_s") is not None]
    if not miss:
        comp = [r for r in rows if r.get("compiled")]
        if comp:
            raise NotMeasured(f"no row of run {v.run_id} missed the compile cache ({len(comp)} compiled row(s), all "
                              "hits: the cache was warm; bench into a fresh --out with compile_cache = \"private\")")
        reasons = sorted({r.get("compile_reason") or "no compile columns: rows from before them" for r in rows})
        raise NotMeasured(f"no compiled row in run {v.run_id} ({'; '.join(reasons)[:200]})")
    worst = max(miss, key=lambda r: (r["setup_s"], r.get("solver") or ""))
    t.measured = (f"{worst['setup_s']:.2f} s ({worst.get('solver')} M = {worst.get('support_size')}, compile "
                  f"{worst.get('compile_s') or 0.0:.2f} s; {len(miss)} row(s) missed)")
    return _judge(t, worst["setup_s"], worst["setup_s"] <= LIMITS["setup_cold_s"], ".2f", " s")


def t_setup_warm(v: RunView, xc: dict) -> Target:
    t = Target(*TITLES["setup_warm"])
    rows = [r for r in _mpcbench_rows(v) if r.get("compiled") and r.get("setup_warm_s") is not None]
    if not rows:
        have = [r for r in _mpcbench_rows(v) if r.get("setup_warm_s") is not None]
        raise NotMeasured(f"no compiled row with setup_warm_s in run {v.run_id}" + (
            f" ({len(have)} interpreted row(s) have one)" if have else
            " (no row has one: the suite's setup_warm was false, or the rows are from before the column)"))
    worst = max(rows, key=lambda r: (r["setup_warm_s"], r.get("solver") or ""))
    t.measured = f"{worst['setup_warm_s']:.2f} s ({worst.get('solver')} M = {worst.get('support_size')}; {len(rows)} row(s))"
    warm = [r.get("solver") for r in rows if r.get("compile_cache") == "hit"]
    if warm:
        t.note = f"{len(warm)} of these rows found the cache warm at their first set-up too"
    return _judge(t, worst["setup_warm_s"], worst["setup_warm_s"] <= LIMITS["setup_warm_s"], ".2f", " s")


def relevant(rows: list[dict]) -> list[dict]:
    """The rows of the targets' configuration (offline GP-MPC on lemniscate, no override but duration)."""
    return [r for r in rows if r.get("problem") == PROBLEM and r.get("controller") == CONTROLLER
            and (r.get("condition") or "ideal") == "ideal" and r.get("run_id") and _allowed(r.get("overrides"))]


def speed_targets(rows: list[dict], crosschecks: list[dict]) -> dict | None:
    """Every speed target from ``rows`` (all of runs.csv, in file order: a run's superseded rows too)
    and ``crosschecks`` (crosscheck.csv, the last row per key). None when no row is of the configuration.

    Returns {"runs": run ids, latest first, "targets": [Target] in the order of `TITLES`, "fastest_rti":
    {run_id: preset}, "overrides": overrides of the rows used}."""
    rel = relevant(rows)
    if not rel:
        return None
    by_run: dict = {}
    for r in rel:
        by_run.setdefault(r["run_id"], []).append(r)
    runs = sorted(by_run, reverse=True)
    views = [RunView(rid, by_run[rid]) for rid in runs]
    xc = _verdicts(crosschecks)
    out = []
    for tid, fn, per_run in TARGETS:
        if not per_run:
            try:
                out.append(fn(xc))
            except NotMeasured as exc:
                out.append(Target(*TITLES[tid], verdict=f"not measured: {exc}"))
            continue
        first_why, got = None, None
        for v in views:      # latest run first: the first run that gives the target
            try:
                got = fn(v, xc)
                got.run_id = v.run_id
                break
            except NotMeasured as exc:
                first_why = first_why or str(exc)
        out.append(got if got is not None else Target(*TITLES[tid], verdict=f"not measured: {first_why}"))
    fastest = {}
    for v in views:
        try:
            fastest[v.run_id] = v.fastest("rti-")[0]
        except NotMeasured:
            pass
    facts = {}
    for v in views:   # how the run's rows were timed: the targets need timed cells on 2 cores
        rs = [r for g in v.cfg.values() for r in g]
        timed = sum(1 for r in rs if r.get("timed"))
        cores = sorted({r.get("cores") for r in rs if r.get("cores") is not None})
        facts[v.run_id] = (f"{'timed' if timed == len(rs) else f'{timed} of {len(rs)} rows timed'}, "
                           f"{'/'.join(map(str, cores)) or '?'} core(s)")
    return {"runs": runs, "run_facts": facts, "targets": out, "fastest_rti": fastest,
            "overrides": sorted({o for v in views for o in v.overrides})}



# (id, function, per run): per-run targets take (RunView, verdicts); the cross-check ones take the verdicts
TARGETS = (("rti_solve", t_rti_solve, True), ("rti_step", t_rti_step, True), ("rti_tail", t_rti_tail, True),
           ("sqp", t_sqp, True), ("sqp_check", t_sqp_check, False), ("ipopt", t_ipopt, True),
           ("ipopt_check", t_ipopt_check, False), ("slope", t_slope, True), ("setup_cold", t_setup_cold, True),
           ("setup_warm", t_setup_warm, True))


# ---- the report section (registered with the harness report, which never imports studies) ----------
def section_speed_targets(ctx) -> list[str]:
    """The speed targets (`speed_targets`) from runs.csv (every row, superseded ones too) and
    the latest cross-checks; nothing when the store has no offline-gp-mpc row on lemniscate."""
    rows = [dict(r) for r in (ctx.store.all_runs or ctx.store.runs)]
    res = speed_targets(rows, ctx.store.crosschecks)
    if res is None:
        return []
    out = ["## Speed targets", "",
           f"The speed targets on `{CONTROLLER}` / `{PROBLEM}` (M = {M_AT} unless the target says otherwise): "
           "median per step over k >= 1 of the whole controller step (x_k in, u_k out: `solve_time_ms_median`); "
           "acados by its worker-side times (`peer_solve_ms_median` = acados' own time_tot, `peer_step_ms_median` = "
           "its whole step from Python; the pipe is not counted). Each ratio comes from one run (column run: the "
           "latest run whose rows give it); a target without its rows says why it is not measured. RTI = mpcbench "
           "presets named rti-*, SQP = sqp-*; fastest = lowest median among those that finished with no failed step "
           "(SQP: and a passing cross-check). Cross-check verdicts: the store's latest, at M = "
           f"{M_AT}. Set-up (`setup_s`) includes the GP hyperparameter fit; `setup_warm_s` is a second set-up in "
           "the same process after the run (GP fit reused, compile cache warm).", ""]
    out.append("Runs with rows of this configuration (latest first): " + ", ".join(
        f"{rid} ({res['run_facts'][rid]})" for rid in res["runs"]) + ".")
    if res["fastest_rti"]:
        out.append(f"Fastest RTI preset at M = {M_AT}: " + "; ".join(f"run {k}: {v}" for k, v in
                                                                   sorted(res["fastest_rti"].items(), reverse=True)) + ".")
    if res["overrides"]:
        out.append("Rows with overrides " + ", ".join(res["overrides"]) + " (a shorter run of the same problem) are "
                   "used where a run has no row without overrides.")
    out.append("")
    trs = []
    for t in res["targets"]:
        trs.append([t.name, t.measured, t.ratio_text, t.target, t.verdict, t.run_id or "-"])
    out += titled_table("Targets (met / missed / not measured):", ["target", "measured", "ratio", "target", "verdict",
                                                                    "run"], trs)
    notes = [f"- {t.name}: {t.note}" for t in res["targets"] if t.note]
    if notes:
        out += notes + [""]
    groups: dict = {}
    for r in ctx.done:
        if r["problem"] == PROBLEM and r["controller"] == CONTROLLER and r.get("solver") \
                and (r.get("condition") or "ideal") == "ideal":
            groups.setdefault((r["solver"], r.get("support_size") or 0, r.get("overrides") or "{}"), []).append(r)
    crow = []
    for (solver, M, ov), g in sorted(groups.items()):
        caches = sorted({r.get("compile_cache") for r in g if r.get("compile_cache")})
        crow.append([solver, dash(M), ov_text(ov) or "-", len(g), compiled_text(g), ", ".join(caches) or "-",
                     fmt_num(max((r["compile_s"] for r in g if r.get("compiled") and r.get("compile_s") is not None),
                                 default=None), ".2f"),
                     fmt_num(max((r["setup_s"] for r in g if r.get("setup_s") is not None), default=None), ".2f"),
                     fmt_num(max((r["setup_warm_s"] for r in g if r.get("setup_warm_s") is not None), default=None),
                             ".2f"),
                     "; ".join(sorted({r["compile_reason"] for r in g if r.get("compile_reason")}))[:120] or "-"])
    if any(r.get("compiled") is not None for g in groups.values() for r in g):
        out += titled_table(f"Compiled hot path of `{CONTROLLER}` on `{PROBLEM}` (last row per key; cache: hit | "
                            "miss in the compile cache; compile, set-up and warm set-up: max over the cells, in s):",
                            ["preset", "M", "overrides", "cells", "compiled", "cache", "compile [s]", "set-up [s]",
                             "warm set-up [s]", "why not compiled"], crow)
    fits = []
    for g in groups.values():
        for r in g:
            v = ((((ctx.store.run_json(r) or {}).get("settings") or {}).get("controller") or {}).get("gp") or {}) \
                .get("hyper_fit_s")
            if isinstance(v, (int, float)):
                fits.append(float(v))
    if fits:
        out += [f"GP hyperparameter fit inside `setup_s` (run JSONs, settings.controller.gp.hyper_fit_s): median "
                f"{float(np.median(fits)):.2f} s, max {max(fits):.2f} s over {len(fits)} cell(s); `setup_warm_s` "
                "reuses the fit of its process, so it measures the OCP, the backend and loading the compiled code.", ""]
    dirs = sorted({r.get("compile_cache_dir") for r in ctx.done if r.get("compile_cache_dir")})
    if dirs:
        out += ["Compile cache directory of these rows (a suite with compile_cache = \"private\" uses STORE/"
                f"{PRIVATE_CACHE_DIR}, as it was when the bench ran): " + "; ".join(f"`{d}`" for d in dirs) + ".", ""]
    return out


registry.register("timing", section_speed_targets)
