"""The result sentences of README's "Headline results" and of docs/deployment.md, generated from committed stores.

Each function returns the text of one ``<!-- generated:NAME -->`` block (`tools/docs_tables.py` owns the
block mechanism and registers these); every number in it is computed here from the files under
``reports/`` (through the same readers `mpcbench report` and `mpcbench select` use), never typed:

    python tools/docs_tables.py            # rewrite every generated block (after regenerating a store)
    python tools/docs_tables.py --check    # exit 1 naming the blocks whose sentences disagree with their stores

Sources: ``reports/{latest,speed,realtime,paper}/machine.json`` (where each store was measured), ``reports/paper`` (the claims), ``reports/logs/results.json``, ``reports/scale/scale_harness.json``; ``reports/latest`` (the pick at the default deadline and at 1 ms, the seeds and repeats behind it,
PID against GP-MPC), ``reports/realtime`` (latency acting on the vehicle, the pick per target slowdown),
``reports/gp-kernels/lemniscate.json`` (the GP fit across OpenBLAS kernels), ``reports/speed`` (the
paired speed targets) and ``reports/crosscheck`` (the cross-check verdicts).
"""

from __future__ import annotations

import json
import math
import sys
import types
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LATEST = ROOT / "reports" / "latest"
REALTIME = ROOT / "reports" / "realtime"
KERNELS = ROOT / "reports" / "gp-kernels" / "lemniscate.json"
CROSSCHECK = ROOT / "reports" / "crosscheck"
FAST_DEADLINE_MS = 1.0  # the README's second deadline (`select --deadline-ms 1`)


# ---- reading -------------------------------------------------------------------------------------------
# stores and selections read once per process, also when this file is loaded again (tests load it by path)
_CACHE = sys.modules.setdefault("_mpcbench_claims_cache", types.ModuleType("_mpcbench_claims_cache"))
_STORES: dict = _CACHE.__dict__.setdefault("stores", {})


def _store(path: Path):
    from mpcbench.harness.store.reader import load_store

    if path not in _STORES:
        _STORES[path] = load_store(path, warn=lambda line: None)
    return _STORES[path]


def _select(path: Path, deadline_ms=None, target_slowdown=None) -> dict:
    """`mpcbench select`'s answer on a committed store, as its JSON (nothing written)."""
    from mpcbench.harness.select.selection import select

    key = (path, deadline_ms, target_slowdown)
    if key not in _STORES:
        _STORES[key] = select(_store(path), deadline_ms, target_slowdown=target_slowdown).as_dict()
    return _STORES[key]


def _label(c: dict | None) -> str:
    if not c:
        return "nothing"
    m = "-" if c.get("support_size") is None else c["support_size"]
    return f"`{c['controller']}` / `{c.get('solver') or '-'}` / M = {m}"


def _g(v, fmt=".3g") -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)


def _ms(v) -> str:
    """A time [ms] with 2 significant digits below 10 ms, else one decimal."""
    return "-" if v is None else f"{v:.2g}" if v < 10 else f"{v:.1f}"


def _p99(c: dict) -> float | None:
    return c.get("cycle_ms_p99_max") if c.get("cycle_ms_p99_max") is not None else c.get("cycle_ms_p99")


# ---- reports/latest --------------------------------------------------------------------------------
def seeds_and_repeats(path: Path = LATEST) -> dict:
    """GP seeds of the GP rows, noise seeds under a noisy condition, timed repeats per configuration."""
    from mpcbench.spec.names import GP_CONTROLLERS
    from mpcbench.harness.store import schema

    rows = [r for r in _store(path).runs if r.get("run_status") == "done" and not r.get("rt_policy")]
    acc, tim = schema.accuracy_rows(rows), schema.timing_rows(rows)
    gp = {r["gp_seed"] for r in acc if r["controller"] in GP_CONTROLLERS}
    noise = {r["noise_seed"] for r in acc if (r.get("condition") or "ideal") != "ideal"} or {
        r["noise_seed"] for r in acc
    }
    reps: dict = {}
    for r in tim:
        cfg = (r["problem"], r.get("condition"), r["controller"], r.get("solver"), r.get("support_size"))
        reps.setdefault(cfg, set()).add(r["repeat"])
    n_rep = sorted({len(v) for v in reps.values()})
    return {"gp_seeds": sorted(gp), "noise_seeds": sorted(noise), "repeats": n_rep}


def _confidence(sel: dict, sr: dict) -> str:
    g, n = len(sr["gp_seeds"]), len(sr["noise_seeds"])
    if g <= 1 and n <= 1:
        return f"confidence: not measurable ({g} GP seed, {n} noise seed)"
    if sel.get("win_rate") is None:
        return "confidence: not computed by this selection"
    return f"the choice wins {100 * sel['win_rate']:.0f} % of {sel.get('resamples') or '?'} bootstrap resamples"


def _pick_clause(sel: dict) -> str:
    ch, ru = sel.get("choice"), sel.get("runner_up")
    if not ch:
        return "nothing is feasible"
    s = f"{_label(ch)} (cycle p99 {_ms(_p99(ch))} ms; score {_g(ch.get('score'))}"
    if ru:
        s += f" against {_g(ru.get('score'))} for the runner-up {_label(ru)}, p99 {_ms(_p99(ru))} ms"
        tied = sel.get("statistically_tied") or []
        if any(ru["controller"] in t and (ru.get("solver") or "-") in t for t in tied):
            s += ", statistically tied"
    return s + ")"


def headline_pick() -> str:
    """The pick at the suite's deadline and at 1 ms, with the seeds and repeats behind it."""
    main = _select(LATEST)
    fast = _select(LATEST, FAST_DEADLINE_MS)
    sr = seeds_and_repeats()
    reps = "/".join(map(str, sr["repeats"])) or "0"
    g, n = len(sr["gp_seeds"]), len(sr["noise_seeds"])
    return (
        f"  at the default {main['deadline_ms']:g} ms deadline `select` chooses {_pick_clause(main)}; "
        f"at `--deadline-ms {FAST_DEADLINE_MS:g}` {_pick_clause(fast)}.\n"
        f"  Behind it: {_n(g, 'GP seed')} ({', '.join(map(str, sr['gp_seeds'])) or '-'}), "
        f"{_n(n, 'noise seed')} ({', '.join(map(str, sr['noise_seeds']))}) and {reps} timed "
        f"repeat{'' if reps == '1' else 's'} per configuration; {_confidence(main, sr)}."
    )


def _n(k: int, what: str) -> str:
    return f"{k} {what}" + ("" if k == 1 else "s")


def _means_by_config(rows) -> dict:
    """{(controller, solver, M): mean pos RMSE over problems and seeds} of accuracy rows."""
    out: dict = {}
    for r in rows:
        out.setdefault((r["controller"], r.get("solver") or "-", r.get("support_size")), []).append(r["pos_rmse"])
    return {k: sum(v) / len(v) for k, v in out.items()}


def headline_pid() -> str:
    """PID against the GP-MPCs, per condition (mean position RMSE over problems and seeds)."""
    from mpcbench.spec.names import GP_CONTROLLERS
    from mpcbench.harness.store import schema

    rows = [
        r
        for r in schema.accuracy_rows(_store(LATEST).runs)
        if r.get("run_status") == "done" and not r.get("rt_policy") and r.get("pos_rmse") is not None
    ]
    parts = []
    for cond, words in (("ideal", "with a perfectly measured vehicle (`ideal`)"), ("sensor-noise", None)):
        means = _means_by_config([r for r in rows if (r.get("condition") or "ideal") == cond])
        if not means or ("pid", "-", None) not in means:
            continue
        order = sorted(means, key=means.get)
        pid = means[("pid", "-", None)]
        gp = min((k for k in means if k[0] in GP_CONTROLLERS), key=means.get, default=None)
        rank = order.index(("pid", "-", None)) + 1
        where = "the best" if rank == 1 else "the worst" if rank == len(order) else f"number {rank}"
        text = (words or "with motion-capture grade sensor noise (`sensor-noise`)") + (
            f" the tuned PID is {where} of {len(order)} configurations (position RMSE {pid:.3g} m"
        )
        if gp is not None:
            text += f", against {means[gp]:.3g} m for the best GP-MPC, `{gp[0]}` / `{gp[1]}` / M = {gp[2]})"
        parts.append(text + ")" * (gp is None))
    main = _select(LATEST)
    bb, ch = main.get("best_baseline"), main.get("choice")
    tail = ""
    if ch and bb and ch.get("score") is not None and bb.get("score") is not None:
        kind = "a GP-MPC" if ch["controller"] in GP_CONTROLLERS else "a baseline"
        tail = (
            f" Across both conditions the pick is {kind} (score {_g(ch['score'])} against {_g(bb['score'])} "
            f"for the best baseline, {_label(bb)}; lower is better, the rule is docs/selection.md)."
        )
    return "  " + "; ".join(parts) + "." + tail


# ---- reports/realtime ------------------------------------------------------------------------------
def _rt_changes():
    """{(controller, solver, M, policy, F): (ideal mean pos RMSE, emulated mean, misses per run, streak, steps)}."""
    rows = [r for r in _store(REALTIME).runs if r.get("run_status") == "done"]
    ideal: dict = {}
    for r in rows:
        if not r.get("rt_policy"):
            ideal.setdefault((r["controller"], r.get("solver") or "-", r.get("support_size")), []).append(r)
    out: dict = {}
    for r in rows:
        if r.get("rt_policy"):
            k = (r["controller"], r.get("solver") or "-", r.get("support_size"), r["rt_policy"], r["target_slowdown"])
            out.setdefault(k, []).append(r)
    res = {}
    for k, g in out.items():
        base = ideal.get(k[:3], [])
        if not base:
            continue
        i = sum(r["pos_rmse"] for r in base) / len(base)
        e = sum(r["pos_rmse"] for r in g) / len(g)
        res[k] = (i, e, [r.get("misses") or 0 for r in g], max(r.get("miss_streak_max") or 0 for r in g), g[0]["steps"])
    return res


def headline_realtime() -> str:
    """The latency's cost on the RTI presets at F = 1, IPOPT's misses on slower targets, the pick per F."""
    ch = _rt_changes()
    rti = {k: 100 * (v[1] / v[0] - 1) for k, v in ch.items() if k[1].startswith("rti-") and k[4] == 1.0}
    lo, hi = min(rti.values()), max(rti.values())
    worst = max(rti, key=rti.get)
    by_ctl = {}
    for k, v in rti.items():
        by_ctl.setdefault(k[0], []).append(v)
    ctl_text = ", ".join(f"`{c}` {min(v):+.1f} to {max(v):+.1f} %" for c, v in sorted(by_ctl.items()))
    text = (
        f"on this machine (F = 1) the emulated latency changes the position RMSE of the RTI presets by "
        f"{lo:+.1f} to {hi:+.1f} % ({ctl_text}; the most: `{worst[0]}` / `{worst[1]}`, policy {worst[3]})"
    )
    ip = []
    for F in sorted({k[4] for k in ch if k[4] != 1.0}):
        cells = [(k, v) for k, v in ch.items() if k[1] == "ipopt" and k[4] == F]
        if not cells:
            continue
        misses = [m for _, v in cells for m in v[2]]
        steps = cells[0][1][4]
        full = sum(1 for m in misses if m >= steps)
        ip.append(
            f"at F = {F:g} IPOPT misses {min(misses)} to {max(misses)} of the {steps} periods of a run "
            f"({full} of {len(misses)} runs miss every period)"
        )
    if ip:
        text += "; on targets emulated slower, " + "; ".join(ip)
    picks = []
    for F in sorted({k[4] for k in ch}):
        sel = _select(REALTIME, None, F)
        c = sel.get("choice")
        p = f"{_label(c)}" + (f", policy {c['rt_policy']}" if c and c.get("rt_policy") else "")
        picks.append(f"{p} at F = {F:g}")
    return "  " + text + ". `select --target-slowdown F` picks " + "; ".join(picks) + "."


# ---- reports/gp-kernels, reports/crosscheck -----------------------------------------------------------
def headline_gp() -> str:
    """The GP fit across OpenBLAS kernels, from the committed output of `benchmarks/gp_fit_blas_kernels.py
    --closed-loop --json reports/gp-kernels/lemniscate.json`; without that file, no number."""
    if not KERNELS.is_file():
        return (
            "  `deployment.toml` pins the benchmarked GP model, and `run --config` uses it without refitting "
            "(`tests/harness/test_deploy_gp_model.py` checks the store's RMSE is reproduced); the fit's spread across "
            "OpenBLAS kernels is measured by `benchmarks/gp_fit_blas_kernels.py` (no committed run: "
            "`--closed-loop --json reports/gp-kernels/lemniscate.json` writes one, and this sentence then states it)."
        )
    d = json.loads(KERNELS.read_text(encoding="utf-8"))
    ok = [k for k, v in d["kernels"].items() if "error" not in v and k != "default"]
    text = (
        f"  the GP fit's hyperparameters agree to {d['spread_hyper_rel']:.1e} relative across the {len(ok)} "
        f"OpenBLAS kernels this CPU runs and its default (`{d['problem']}`"
    )
    if d.get("spread_pos_rmse_rel") is not None:
        text += f"; offline GP-MPC's closed-loop position RMSE to {d['spread_pos_rmse_rel']:.1e} relative"
    return (
        text + "; `reports/gp-kernels/lemniscate.json`, from `benchmarks/gp_fit_blas_kernels.py`); `deployment.toml` "
        "pins the benchmarked model, and `run --config` uses it without refitting (`tests/harness/test_deploy_gp_model.py` "
        "checks the store's RMSE is reproduced)."
    )


def headline_crosscheck() -> str:
    recs = [json.loads(p.read_text(encoding="utf-8")) for p in sorted(CROSSCHECK.glob("*.json"))]
    verdicts = [(r["problem"], r["controller"], n, b.get("verdict")) for r in recs for n, b in r["backends"].items()]
    judged = [v for v in verdicts if v[3] in ("pass", "fail")]
    fails = [v for v in judged if v[3] == "fail"]
    presets = {v[2] for v in verdicts}
    problems = {v[0] for v in verdicts}
    text = (
        f"  {len(judged) - len(fails)} of {len(judged)} cross-check verdicts pass over {len(presets)} presets and "
        f"{len(problems)} scenarios"
    )
    if fails:
        text += "; failing: " + ", ".join(f"`{n}` on `{p}` / `{c}`" for p, c, n, _ in fails)
    return text + "."


SPEED = ROOT / "reports" / "speed"


def headline_speed() -> str:
    """The speed targets of reports/speed (`mpcbench.studies.speed_targets`, what its report renders)."""
    from mpcbench.studies.speed_targets import store_speed_targets

    res = store_speed_targets(_store(SPEED))
    t = {x.tid: x for x in (res or {}).get("targets", [])}

    def ratio(tid: str) -> str:
        x = t.get(tid)
        if x is None or x.stats is None:
            return f"not measured ({x.verdict if x else 'no such target'})"
        ci = x.stats.ci
        within = f"95 % interval {ci[0]:.2f}-{ci[1]:.2f}" if ci else f"range {x.stats.lo:.2f}-{x.stats.hi:.2f}"
        return f"{x.stats.median:.2f}x ({within}: {x.limit} {x.verdict})"

    reps = sorted({len(v) for v in ([x.stats.repeats for x in t.values() if x.stats] or [[]])})
    setup = t.get("setup_N40")
    setup_text = (
        f"{setup.value:.1f} s (target {setup.limit}: {setup.verdict})"
        if setup is not None and setup.value is not None
        else "not measured"
    )
    fx = t.get("fixed")
    fixed_text = (
        f"{1e3 * fx.stats.median:.1f} us (95 % interval "
        + (f"{1e3 * fx.stats.ci[0]:.1f}-{1e3 * fx.stats.ci[1]:.1f} us" if fx.stats.ci else "none")
        + f": {fx.limit} {fx.verdict})"
        if fx is not None and fx.stats is not None
        else f"not measured ({fx.verdict if fx else 'no such target'})"
    )
    return (
        f"  ({'/'.join(map(str, reps))} paired repeats) the fastest mpcbench RTI step is {ratio('rti_N5')} acados RTI "
        f"at N = 5, {ratio('rti_N20')} at N = 20 and {ratio('rti_N40')} at N = 40; converged SQP with the KKT stop "
        f"is {ratio('sqp')} acados SQP; `ipopt-plain` warm-started is {ratio('ipopt')} `ipopt`. The fast path "
        f"sets up cold at N = 40 in {setup_text}; the fastest RTI step at N = 5 is {ratio('core')} its compiled core; "
        f"the fixed cost of the fastest RTI step at N = 40 is {fixed_text}."
    )


PAPER = ROOT / "reports" / "paper"
LOGS = ROOT / "reports" / "logs" / "results.json"
SCALE = ROOT / "reports" / "scale" / "scale_harness.json"
BENCH_STORES = ("latest", "speed", "realtime", "paper")  # stores with machine.json and runs.csv


def _run_dates(path: Path) -> str:
    """The UTC dates of a store's run ids (``YYYYMMDDTHHMMSSZ-pid``), as ``2026-12-18`` or a range."""
    days = sorted({f"{r['run_id'][:4]}-{r['run_id'][4:6]}-{r['run_id'][6:8]}" for r in _store(path).all_runs or []})
    return "no run" if not days else days[0] if len(days) == 1 else f"{days[0]} to {days[-1]}"


def headline_provenance() -> str:
    """Where each committed store's numbers come from: machine, mpcbench version, commit, code fingerprint."""
    parts = []
    for name in BENCH_STORES:
        m = json.loads((ROOT / "reports" / name / "machine.json").read_text(encoding="utf-8"))
        code = m.get("code") or {}
        parts.append(
            f"`reports/{name}` on {_run_dates(ROOT / 'reports' / name)} ({m.get('cpu')}, {m.get('cores')} cores; "
            f"mpcbench {m['versions'].get('mpcbench')}, commit {(m.get('git_commit') or '?')[:7]}"
            + (" with local changes" if m.get("git_dirty") else "")
            + f", code fingerprint {code.get('fingerprint', '?')})"
        )
    sc = json.loads(SCALE.read_text(encoding="utf-8"))
    parts.append(
        f"`reports/scale` on {sc['started'][:10]} ({sc['machine']['cpu']}, {sc['machine']['cores']} cores; mpcbench "
        f"{sc['machine']['versions'].get('mpcbench')}, commit {sc['machine']['git_commit'][:7]})"
    )
    return (
        "  Measured: "
        + "; ".join(parts)
        + ". `reports/crosscheck` and `reports/logs` record no version (their records predate it); "
        "`mpcbench report STORE` names the code fingerprint a store was measured with."
    )


def headline_paper() -> str:
    """reports/paper: judged claims, the offline GP against the exact model, the gain over PID."""
    from mpcbench.studies import paper_analysis, paper_claims
    from mpcbench.studies.reproduce import load_study

    study = load_study(PAPER)
    claims = paper_claims.all_claims(study)
    ratios = paper_analysis.oracle_ratios(study)
    n_fail, n_pid = paper_analysis.pid_claim_failures(claims)
    pid = "is reproduced" if not n_fail else f"is not reproduced against a tuned PID on {n_fail} of {n_pid} scenarios"
    gap = (
        f"the offline GP brings nominal MPC to {min(ratios):.2f}-{max(ratios):.2f}x the exact model's position RMSE "
        "on the undisturbed scenarios; "
        if ratios
        else ""
    )
    return f"  {sum(c['holds'] for c in claims)} of {len(claims)} judged claims hold; {gap}the paper's > 40 % gain over PID {pid}."


def headline_logs() -> str:
    """reports/logs: position RMSE of log-trained (and simulator-trained) offline GP-MPC against nominal MPC."""
    d = json.loads(LOGS.read_text(encoding="utf-8"))
    probs = sorted(d["problems"].items(), key=lambda kv: ("the same scenario" not in kv[1]["recorded_on"], kv[0]))
    log = ", ".join(
        f"{100 * v['reduction_log_vs_nominal']:.0f} % on `{k}`"
        + (" (where the logs were recorded)" if "the same scenario" in v["recorded_on"] else "")
        for k, v in probs
    )
    sim = ", ".join(f"{100 * v['reduction_sim_vs_nominal']:.0f} %" for _, v in probs)
    return (
        f"  offline GP-MPC trained from noisy closed-loop logs (PID and nominal MPC, motion-capture noise; solver "
        f"`{d['solver']}`) cuts position RMSE against nominal MPC by {log}; trained on the simulator instead: {sim}."
    )


def headline_scale() -> str:
    """reports/scale: cells per executor."""
    sc = json.loads(SCALE.read_text(encoding="utf-8"))
    ex = sorted({(r["executor"], r["workers"]) for r in sc["results"]})
    sizes = sorted(sc["sizes"])
    done = sum(r["statuses"].get("done", 0) for r in sc["results"])
    total = sum(r["cells"] for r in sc["results"])
    return (
        f"  {sizes[0]:,} to {sizes[-1]:,} cells through each executor ("
        + ", ".join(f"{k} with {w} worker{'s' if w > 1 else ''}" for k, w in ex)
        + f"); {done:,} of {total:,} cells finished `done`; its README projects the throughput of a larger cluster from these."
    )


def deployment_picks() -> str:
    """docs/deployment.md: the committed reference run's picks."""
    main = _select(LATEST)
    fast = _select(LATEST, FAST_DEADLINE_MS)
    return (
        f"In the committed reference run (`reports/latest/`) the choice is {_pick_clause(main)} at the default "
        f"{main['deadline_ms']:g} ms and {_pick_clause(fast)} at `--deadline-ms {FAST_DEADLINE_MS:g}`. `select` "
        "writes `deployment.toml` for the deadline it was given; the committed one is the default's (the README's "
        "main command)."
    )


def _min_s(seconds: float) -> str:
    m, sec = divmod(int(round(seconds)), 60)
    return f"{m} min {sec:02d} s" if m else f"{sec} s"


def quickstart_time() -> str:
    """The Quick start's main command timed from a fresh clone (reports/latest/quickstart.json, written by
    `tools/regenerate_latest.sh`), with what the bench of that store ran (its runs.csv and crosscheck.csv)."""
    from datetime import datetime

    from mpcbench.harness.store import schema

    q = json.loads((LATEST / "quickstart.json").read_text(encoding="utf-8"))
    store = _store(LATEST)
    rows = [r for r in store.runs if r.get("run_status") == "done"]
    acc = [r for r in rows if r.get("role") == "accuracy"]
    timed = schema.timing_rows(rows)
    t = [datetime.fromisoformat(r[k]) for r in rows for k in ("started_at", "finished_at") if r.get(k)]
    span = (max(t) - min(t)).total_seconds() if t else 0.0
    cache = (
        "an empty compile cache"
        if q["compile_cache_files_before"] == 0
        else (f"a compile cache holding {q['compile_cache_files_before']} artefacts")
    )
    return (
        f"Measured from a fresh clone (`tools/regenerate_latest.sh`; `reports/latest/quickstart.json`) on "
        f"{q['cpu']}, {q['cores']} cores, 1-minute load average {q['load_avg_1min_before']:.2f} before it, "
        f"install and {cache} included: **{_min_s(q['wall_s'])}** ({q['started_at'][:10]}: "
        f"{len(acc)} untimed accuracy cells, {len({c.key.group for c in store.crosschecks or []})} cross-checks and {len(timed)} "
        f"timed cells, first cell start to last cell end {_min_s(span)}; several times longer while other "
        f"jobs share the cores; [docs/suites.md](docs/suites.md) has the sizing):"
    )


BLOCKS = {
    "quickstart-time": quickstart_time,
    "headline-pick": headline_pick,
    "headline-pid": headline_pid,
    "headline-realtime": headline_realtime,
    "headline-gp": headline_gp,
    "headline-crosscheck": headline_crosscheck,
    "headline-speed": headline_speed,
    "deployment-picks": deployment_picks,
    "headline-provenance": headline_provenance,
    "headline-paper": headline_paper,
    "headline-logs": headline_logs,
    "headline-scale": headline_scale,
}
FILES = {
    "README.md": (
        "quickstart-time",
        "headline-pick",
        "headline-pid",
        "headline-realtime",
        "headline-gp",
        "headline-speed",
        "headline-crosscheck",
        "headline-provenance",
        "headline-paper",
        "headline-logs",
        "headline-scale",
    ),
    "docs/deployment.md": ("deployment-picks",),
}
