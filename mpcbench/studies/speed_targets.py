"""The speed targets, computed from a store's rows alone (the report's "Speed targets" section), paired.

Configuration: offline GP-MPC on ``lemniscate`` (M = 20), overrides none, ``duration`` (a shorter run
of the same problem) and the horizon (``N`` or ``horizon``; no override = the problem's own, N = 5).
Every ratio is **paired**: per repeat, the per-step median (k >= 1) of one cell divided by the
per-step median of the cell it is compared with, both rows of the same ``run_id`` and the same
``repeat`` (`pair_rows`, which refuses anything else); the bench runs such cells back to back
(`expand.run_order`). A target states the median of its per-repeat ratios, their range and a
distribution-free 95 % interval for that median (`median_interval`: order statistics of the
binomial, exact; at least 6 repeats). Verdict: "shown" when the interval lies on the target's side
of the limit, "missed" when it lies on the other side, "not shown" when it straddles the limit
(or too few repeats give no interval), "not measured: <why>" when rows are missing.

Presets by family (names as `solvers/`): RTI = mpcbench presets ``rti-*``, converged SQP = ``sqp-*``
with a passing cross-check; acados variants = presets named ``acados-rti*`` / ``acados-sqp*`` (the
peer), RTI variants admitted with a cross-check verdict pass or reported, SQP with pass. "Fastest" /
"best" = the lowest median over the run's repeats (mpcbench: ``solve_time_ms_median``, the whole
controller step, x_k in -> u_k out; acados: ``peer_solve_ms_median``, acados' own ``time_tot``)
among the presets of the family whose rows finished with no failed step (rows timed busy,
`mpcbench.util.busy`, are left out: they are not evidence); the chosen presets are
named in the report, and the ratios are then paired per repeat.

Targets (`TITLES`, `LIMITS`), in one run: fastest RTI whole step / best acados RTI ``time_tot``
<= 0.8 at N = 5 and <= 1.0 at N = 20 and 40; fastest converged SQP / best acados SQP ``time_tot`` <= 1.0;
whole step / C core <= 1.15 (core = ``split_linearize_ms + split_qp_build_ms + split_qp_solve_ms``,
the fastest RTI preset's own row); the fixed cost of the fastest RTI at N = 40 (the intercept of its
whole step against N, per repeat) <= 30 us; the fast path's set-up with its compile cache cold at N = 40
(``setup_s`` of the fastest RTI preset at N = 40, the row that missed the cache: one measurement,
no interval) <= 30 s; ipopt-plain (warm-started) / ipopt >= 3. `IPOPT_LADDER` breaks the ipopt-plain
/ ipopt gap into one-factor rungs, each a paired ratio (`ipopt_ladder`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from mpcbench.studies.paired import CONFIDENCE, NotMeasured, NotPaired, Paired, decide, decided_after, paired_ratio
from mpcbench.studies.paired import _time as _time
from mpcbench.studies.paired import median_interval as median_interval
from mpcbench.studies.paired import pair_rows as pair_rows
from mpcbench.studies.paired import summarize as summarize
from mpcbench.studies.speed_beside import PYTHON_DRIVEN as PYTHON_DRIVEN
from mpcbench.studies.speed_beside import Beside as Beside
from mpcbench.studies.speed_beside import StageCost as StageCost
from mpcbench.studies.speed_beside import _line, exported_beside, stage_costs
from mpcbench.studies.speed_runs import ACADOS_RTI, ACADOS_SQP, N_DEFAULT, RunView, _admit, _is_peer, _overrides
from mpcbench.studies.speed_runs import horizon_of
from mpcbench.studies.speed_runs import ALLOWED_OVERRIDES as ALLOWED_OVERRIDES
from mpcbench.studies.speed_runs import HORIZON_KEYS as HORIZON_KEYS

PROBLEM = "lemniscate"
CONTROLLER = "offline-gp-mpc"
M_AT = 20
MIN_REPEATS = 6  # the fewest repeats whose range covers the median with >= 95 %
# the targets: RTI <= 0.8x acados at N = 5, <= 1.0x at N = 20 and 40; SQP (KKT stop) <= 1.0x; whole step
# <= 1.15x its C core; the step's fixed cost (intercept of the whole step against N) <= 30 us
LIMITS = {
    "rti_N5": 0.8,
    "rti_N20": 1.0,
    "rti_N40": 1.0,
    "sqp": 1.0,
    "core": 1.15,
    "fixed": 0.030,
    "setup_N40": 30.0,
    "ipopt": 3.0,
}
UNITS = {"setup_N40": " s", "fixed": " ms"}  # every other target is a ratio ("x")
SENSE = {"ipopt": ">="}  # every other target is "<="
TITLES = {  # target id -> what is measured
    "rti_N5": "fastest RTI whole step / best acados RTI time_tot, N = 5",
    "rti_N20": "fastest RTI whole step / best acados RTI time_tot, N = 20",
    "rti_N40": "fastest RTI whole step / best acados RTI time_tot, N = 40",
    "sqp": "fastest converged SQP whole step (cross-check pass) / best acados SQP time_tot, N = 5",
    "core": "fastest RTI whole step / its C core (linearize + qp_build + qp_solve), N = 5",
    "fixed": "fixed cost of the fastest RTI at N = 40: intercept of its whole step against N (least squares per repeat)",
    "setup_N40": "fast-path set-up, compile cache cold (setup_s, GP fit included), N = 40",
    "ipopt": "ipopt-plain (warm-started) / ipopt, N = 5",
}
# The ipopt-plain -> ipopt ladder: (preset, what this rung changes from the one above, the preset keys
# it changes: options.* / native.* as the backend runs them). tests/backends/test_ipopt_ladder.py checks the keys.
IPOPT_LADDER = (
    ("ipopt-plain-cold", "start: cold (x0 held, zero thrust) every step", ()),
    ("ipopt-plain", "warm start: the shifted previous solution (primal)", ("options.warm_start",)),
    ("ipopt-plain-adaptive-mu", "mu strategy: monotone -> adaptive", ("native.mu_strategy",)),
    (
        "ipopt-interp",
        "warm start: duals too (warm_start_init_point = yes); max_iter 3000 -> 200, a cap",
        ("options.warm_start", "native.warm_start_init_point", "native.max_iter"),
    ),
    (
        "ipopt-stages",
        "derivatives: CasADi's AD of the whole-horizon NLP -> the stage-structured ones (interpreted)",
        ("options.derivatives",),
    ),
    ("ipopt", "compiled derivatives (generated C callbacks)", ("options.compiled",)),
)


@dataclass
class Target:
    """One row of the section."""

    tid: str
    name: str
    limit: str
    verdict: str = ""  # shown | missed | not shown | not measured: <why>
    measured: str = "-"
    stats: Paired | None = None
    value: float | None = None  # set-up target: the one measurement
    decided_after: int | None = None  # the repeats after which the verdict no longer changed
    run_id: str | None = None
    note: str = ""
    unit: str = "x"  # of the stats' values: "x" (a ratio) or " ms" (the fixed cost)


def _verdicts(crosschecks: list[dict]) -> dict:
    """(preset, N) -> its latest cross-check row at M = 20 (no duration override preferred)."""
    out: dict = {}
    for x in crosschecks:
        if (
            x.get("problem") != PROBLEM
            or x.get("controller") != CONTROLLER
            or x.get("support_size") != M_AT
            or (x.get("condition") or "ideal") != "ideal"
        ):
            continue
        N = horizon_of(x.get("overrides"))
        if N is None:
            continue
        k = (x.get("preset"), N)
        dur = "duration" in (_overrides(x.get("overrides")) or {})
        prev = out.get(k)
        if prev is None or prev[0] or not dur:
            out[k] = (dur, x)
    return {k: x for k, (_, x) in out.items()}


def _ms(v, fmt=".3f") -> str:
    return "-" if v is None else f"{v:{fmt}} ms"


def _judge(t: Target, stats: Paired) -> Target:
    lim, sense = LIMITS[t.tid], SENSE.get(t.tid, "<=")
    t.stats = stats
    t.verdict = decide(stats, lim, sense)
    t.decided_after = decided_after(stats.ratios, lim, sense)
    if stats.ci is None:
        t.note = (
            f"{len(stats.ratios)} paired repeat(s): too few for a {100 * CONFIDENCE:.0f} % interval "
            f"(at least {MIN_REPEATS})"
        )
    return t


def _new(tid: str) -> Target:
    sense = SENSE.get(tid, "<=")
    unit = UNITS.get(tid, "x")
    return Target(tid, TITLES[tid], f"{sense} {LIMITS[tid]:g}{unit}", unit=unit)


# ---- the targets: each a function of one run (NotMeasured when its inputs are missing) -------------------
def _rti(v: RunView, xc: dict, tid: str, N: int) -> Target:
    t = _new(tid)
    s, med = v.fastest("rti-", N, "solve_time_ms_median")
    a, amed = v.fastest(ACADOS_RTI, N, "peer_solve_ms_median", peer=True, admit=_admit(xc, N, ("pass", "reported")))
    t.measured = f"{s} {_ms(med)} / {a} time_tot {_ms(amed)} (medians over repeats)"
    return _judge(t, paired_ratio(v.done(s, N), v.done(a, N), "solve_time_ms_median", "peer_solve_ms_median"))


def t_rti_N5(v, xc):
    return _rti(v, xc, "rti_N5", 5)


def t_rti_N20(v, xc):
    return _rti(v, xc, "rti_N20", 20)


def t_rti_N40(v, xc):
    return _rti(v, xc, "rti_N40", 40)


def t_sqp(v: RunView, xc: dict) -> Target:
    t = _new("sqp")
    N = N_DEFAULT
    s, med = v.fastest("sqp-", N, "solve_time_ms_median", admit=_admit(xc, N, ("pass",)))
    a, amed = v.fastest(ACADOS_SQP, N, "peer_solve_ms_median", peer=True, admit=_admit(xc, N, ("pass",)))
    its = [
        f"{p} {np.median([r['iterations_median'] for r in v.done(p, N) if r.get('iterations_median') is not None]):.1f}"
        for p in (s, a)
        if any(r.get("iterations_median") is not None for r in v.done(p, N))
    ]
    t.measured = f"{s} {_ms(med)} / {a} time_tot {_ms(amed)}" + (
        f"; iterations (median) {', '.join(its)}" if its else ""
    )
    st: dict = {}
    for r in v.done(a, N):  # the peer's iteration limits are facts the reader sees
        try:
            for k, n in json.loads(r.get("statuses") or "{}").items():
                st[k] = st.get(k, 0) + n
        except (TypeError, json.JSONDecodeError, AttributeError):
            pass
    _judge(t, paired_ratio(v.done(s, N), v.done(a, N), "solve_time_ms_median", "peer_solve_ms_median"))
    if st and set(st) != {"optimal"}:
        t.note = (
            (t.note + "; " if t.note else "")
            + f"{a} step statuses: "
            + ", ".join(f"{k} {n}" for k, n in sorted(st.items()))
        )
    return t


def core_ms(r: dict) -> float | None:
    """The C core of a step [ms]: split_linearize_ms + split_qp_build_ms + split_qp_solve_ms (None if one is
    missing)."""
    parts = [r.get(c) for c in ("split_linearize_ms", "split_qp_build_ms", "split_qp_solve_ms")]
    return None if any(p is None for p in parts) else float(sum(parts))


def t_core(v: RunView, xc: dict) -> Target:
    t = _new("core")
    N = N_DEFAULT
    s, med = v.fastest("rti-", N, "solve_time_ms_median")
    rows = v.done(s, N)
    cores = [c for c in (core_ms(r) for r in rows) if c is not None]
    if not cores:
        raise NotMeasured(f"{s} at N = {N} in run {v.run_id} has no split_linearize/qp_build/qp_solve medians")
    t.measured = f"{s} {_ms(med)} / core {_ms(float(np.median(cores)))} (the same cells)"
    return _judge(t, paired_ratio(rows, rows, "solve_time_ms_median", fn_b=core_ms))


def t_fixed(v: RunView, xc: dict) -> Target:
    """The fixed cost of the fastest RTI preset at N = 40 (the long-horizon path): per repeat, the intercept of
    the least-squares line through its whole-step medians at the run's horizons (at least three)."""
    t = _new("fixed")
    s, _ = v.fastest("rti-", 40, "solve_time_ms_median")
    by_rep: dict = {}
    Ns = [N for N in sorted({n for _, n in v.cfg if n is not None}) if s in v.solvers(N)]
    for N in Ns:
        for r in v.done(s, N):
            by_rep.setdefault(r.get("repeat"), {})[N] = float(r["solve_time_ms_median"])
    icpts, reps, slopes = [], [], []
    for rep, byN in sorted(by_rep.items(), key=lambda kv: (kv[0] is None, kv[0])):
        if len(byN) < 3 or len(byN) < len(Ns):
            continue
        icpt, slope = _line(list(byN), list(byN.values()))
        icpts.append(icpt)
        slopes.append(slope)
        reps.append(rep)
    if not icpts:
        raise NotMeasured(f"{s} has rows at {len(Ns)} horizon(s) in run {v.run_id}: the fit needs three or more")
    t.measured = (
        f"{s} at N = {', '.join(map(str, Ns))}: fixed {1e3 * float(np.median(icpts)):.1f} us + "
        f"{1e3 * float(np.median(slopes)):.1f} us per stage (medians over repeats)"
    )
    return _judge(t, summarize(icpts, reps))


def t_setup_N40(v: RunView, xc: dict) -> Target:
    """The fast path's cold set-up at N = 40: the RTI presets share the generated model code, so the cold
    build is whichever ``rti-*`` cell at N = 40 missed the compile cache first (the slowest such row)."""
    t = _new("setup_N40")
    N = 40
    s, _ = v.fastest("rti-", N, "solve_time_ms_median")
    rti = [p for p in v.solvers(N) if p.startswith("rti-") and not _is_peer(p)]
    miss = [
        (p, r) for p in rti for r in v.rows(p, N) if r.get("compile_cache") == "miss" and r.get("setup_s") is not None
    ]
    if not miss:
        have = sorted(
            {str(r.get("compile_cache") or r.get("compile_reason") or "-") for p in rti for r in v.rows(p, N)}
        )
        raise NotMeasured(
            f"no rti-* row at N = {N} in run {v.run_id} missed the compile cache ({', '.join(have)}; "
            'bench into a fresh --out with compile_cache = "private")'
        )
    p, r = max(miss, key=lambda pr: pr[1]["setup_s"])
    t.value = float(r["setup_s"])
    t.measured = (
        f"{p}: {t.value:.2f} s (compile {r.get('compile_s') or 0.0:.2f} s; the cold build of the code the "
        f"rti-* presets share, fastest at N = {N}: {s}; one cold set-up per store)"
    )
    t.verdict = "shown" if t.value <= LIMITS["setup_N40"] else "missed"
    t.note = "a single measurement (the compile cache is cold once per store): no interval"
    return t


def t_ipopt(v: RunView, xc: dict) -> Target:
    t = _new("ipopt")
    N = N_DEFAULT
    plain, fast = v.median("ipopt-plain", N, "solve_time_ms_median"), v.median("ipopt", N, "solve_time_ms_median")
    t.measured = f"ipopt-plain {_ms(plain)} / ipopt {_ms(fast)}"
    _judge(
        t, paired_ratio(v.done("ipopt-plain", N), v.done("ipopt", N), "solve_time_ms_median", "solve_time_ms_median")
    )
    x = xc.get(("ipopt-plain", N))
    if x is not None and x.get("verdict") != "pass":
        t.note = (t.note + "; " if t.note else "") + f"ipopt-plain cross-check against ipopt: {x.get('verdict')}"
    return t


TARGETS = (
    ("rti_N5", t_rti_N5),
    ("rti_N20", t_rti_N20),
    ("rti_N40", t_rti_N40),
    ("sqp", t_sqp),
    ("core", t_core),
    ("fixed", t_fixed),
    ("setup_N40", t_setup_N40),
    ("ipopt", t_ipopt),
)


@dataclass
class Rung:
    preset: str
    what: str
    median_ms: float | None = None
    stats: Paired | None = None  # the rung above / this one, paired
    why: str = ""


@dataclass
class Ladder:
    run_id: str | None
    rungs: list = field(default_factory=list)
    total: Paired | None = None  # ipopt-plain / ipopt


def ipopt_ladder(views: list[RunView]) -> Ladder | None:
    """The `IPOPT_LADDER` at N = 5 from the latest run that has ipopt-plain and ipopt rows; None without."""
    N = N_DEFAULT
    for v in views:
        try:
            v.done("ipopt-plain", N), v.done("ipopt", N)
        except NotMeasured:
            continue
        lad = Ladder(v.run_id)
        prev = None
        for name, what, _ in IPOPT_LADDER:
            rg = Rung(name, what)
            try:
                rg.median_ms = v.median(name, N, "solve_time_ms_median")
                if prev is not None:
                    rg.stats = paired_ratio(
                        v.done(prev, N), v.done(name, N), "solve_time_ms_median", "solve_time_ms_median"
                    )
            except NotMeasured as exc:
                rg.why = str(exc)
            lad.rungs.append(rg)
            prev = name
        try:
            lad.total = paired_ratio(
                v.done("ipopt-plain", N), v.done("ipopt", N), "solve_time_ms_median", "solve_time_ms_median"
            )
        except NotMeasured:
            pass
        return lad
    return None


def relevant(rows: list[dict]) -> list[dict]:
    """The rows of the targets' configuration (offline GP-MPC on lemniscate at M = 20; overrides: duration,
    horizon)."""
    return [
        r
        for r in rows
        if r.get("problem") == PROBLEM
        and r.get("controller") == CONTROLLER
        and r.get("support_size") == M_AT
        and (r.get("condition") or "ideal") == "ideal"
        and r.get("run_id")
        and not r.get("rt_policy")
        and _overrides(r.get("overrides")) is not None
    ]


def store_speed_targets(store) -> dict | None:
    """`speed_targets` of a loaded store: every row of runs.csv (superseded ones too, as the paired repeats
    need them) and its cross-checks. The report section and the README's generated sentence both use this."""
    rows = [dict(r) for r in (store.all_runs or store.runs)]
    return speed_targets(rows, store.crosschecks)


def speed_targets(rows: list[dict], crosschecks: list[dict]) -> dict | None:
    """Every target from ``rows`` (all of runs.csv, in file order: a run's superseded rows too) and
    ``crosschecks`` (crosscheck.csv). None when no row is of the configuration.

    Returns {"runs": run ids, latest first, "run_facts": {run_id: text}, "targets": [Target] in `TARGETS`
    order (each from the latest run that gives it), "ladder": `Ladder` | None, "views": [RunView],
    "verdicts": {(preset, N): cross-check row}, "exported": [Beside] of the latest run (`exported_beside`)}."""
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
    for tid, fn in TARGETS:
        first_why, got = None, None
        for v in views:  # latest run first: the first run that gives the target
            try:
                got = fn(v, xc)
                got.run_id = v.run_id
                break
            except (NotMeasured, NotPaired) as exc:
                first_why = first_why or str(exc)
        out.append(
            got if got is not None else Target(tid, TITLES[tid], _new(tid).limit, verdict=f"not measured: {first_why}")
        )
    facts = {}
    for v in views:  # how the run's rows were timed: the targets need timed cells, several repeats
        rs = [r for g in v.cfg.values() for r in g]
        timed = sum(1 for r in rs if r.get("timed"))
        cores = sorted({r.get("cores") for r in rs if r.get("cores") is not None})
        reps = sorted({r.get("repeat") for r in rs if r.get("repeat") is not None})
        from mpcbench.util.busy import is_busy

        nbusy = sum(1 for r in rs if is_busy(r))
        facts[v.run_id] = (
            f"{'timed' if timed == len(rs) else f'{timed} of {len(rs)} rows timed'}, "
            f"{'/'.join(map(str, cores)) or '?'} core(s), {len(reps)} repeat(s)"
            + (f", duration {v.duration:g} s" if v.duration is not None else "")
            + (f"; {nbusy} row(s) timed busy left out (util.busy)" if nbusy else "")
        )
    return {
        "runs": runs,
        "run_facts": facts,
        "targets": out,
        "exported": exported_beside(views[0], xc),
        "stage_costs": stage_costs(views[0], xc),
        "ladder": ipopt_ladder(views),
        "views": views,
        "verdicts": xc,
    }
