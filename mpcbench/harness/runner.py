"""The runner: suite -> cells -> executor -> store, resumable.

`run_bench` expands a suite into cells, skips those already recorded with the same config
hash (status done or unavailable), submits the rest through an executor
(``executor.submit(run_cell, spec)``), and stores each result as it arrives (only this,
the client process, writes the store). A future that raises (its worker died) is resubmitted
up to ``max_retries`` times (the reasons go into the run's JSON, ``harness.retries``), then
stored as ``crashed`` with the reason. Timed cells are
never in flight together unless the executor declares ``isolates_timing = True``.
"""
from __future__ import annotations

import os
import socket
import sys
import time
from collections import Counter, deque
from concurrent.futures import FIRST_COMPLETED, wait
from datetime import datetime, timezone
from pathlib import Path

from mpcbench.harness import cells as cellmod
from mpcbench.harness import crosscheck_cell, expand
from mpcbench.harness import schema
from mpcbench.harness.fingerprint import code_fingerprint, code_record
from mpcbench.harness.store import Store, git_state

# ---- dry-run estimates -------------------------------------------------------------------------------
# Rough per-step controller cost [ms] on this project's 2-core Xeon (from reports/paper and a
# since-removed hand-assembled table of every backend on lemniscate, M = 20; single runs): nominal/oracle model, and the GP model's cost
# growing linearly with M (value at M = 20). An estimate for planning, not a measurement.
STEP_MS_NOMINAL = {"pid": 0.05, "ipopt": 2.5, "sqp": 2.0, "rti": 0.6, "cvxpy": 10.0}
STEP_MS_GP20 = {"ipopt": 8.0, "sqp": 6.0, "rti": 1.5, "cvxpy": 16.0}
# Refinements of the ipopt row (reports/speed, release 0.1.0, M = 20): IPOPT with interpreted derivatives
# (compiled = false, 16-18 ms cold-started) and the acados peer (about 1.4 ms per step through its pipe,
# plus starting its worker).
STEP_MS_NOMINAL.update({"ipopt-interp": 6.0, "acados": 1.0})
STEP_MS_GP20.update({"ipopt-interp": 17.0, "acados": 1.5})
REFIT_MS = 0.5            # online GP refit per step
PLANT_MS = 0.5            # plant integration, noise and records per step (outside the timed region)
CHILD_S = 1.3             # spawning a fresh child and importing numpy, CasADi and the solver packages
GP_FIT_S = 2.0            # GP hyperparameter fit and the GP terms of the OCP (every GP cell's set-up)
BUILD_S = {"pid": 0.0, "ipopt": 0.3, "sqp": 0.3, "rti": 0.3, "cvxpy": 1.5, "ipopt-interp": 0.3, "acados": 1.0}
PROBE_S = 0.15            # a timed cell's load probe: the calibration workload 4 times before and after
RT_PLANT_MS = 0.5         # real-time cells: the plant integrated in two segments when an input changes mid-period


def family(preset) -> str:
    """pid | ipopt | sqp | rti | cvxpy (the estimate table's rows)."""
    if preset is None:
        return "pid"
    d = preset if isinstance(preset, dict) else {"backend": preset.backend, "options": preset.options}
    if d["backend"] == "sqp":
        return "rti" if d.get("options", {}).get("mode") == "rti" else "sqp"
    return d["backend"] if d["backend"] in STEP_MS_NOMINAL else "ipopt"


def _spec_family(spec) -> str:
    """The estimate table's row of a cell: `family`, refined to ipopt-interp (IPOPT, compiled = false)
    and acados (the peer)."""
    if not spec.get("preset"):
        return "pid"
    if spec.get("preset_dict") is not None:
        d = spec["preset_dict"]
    else:
        import tomllib
        d = tomllib.loads(spec["preset_text"])
    if d.get("backend") == "acados":
        return "acados"
    if d.get("backend") == "ipopt" and not d.get("options", {}).get("compiled", False):
        return "ipopt-interp"
    return family(d)


def _horizon_factor(spec) -> float:
    """Per-step cost relative to N = 5 under a horizon override (``N`` or ``horizon``): linear in N."""
    ov = spec.get("overrides") or {}
    n = ov.get("N", ov.get("horizon"))
    return float(n) / 5.0 if isinstance(n, (int, float)) and not isinstance(n, bool) and n > 0 else 1.0


def step_ms(controller: str, fam: str, M) -> float:
    if controller == "pid":
        return STEP_MS_NOMINAL["pid"]
    if controller in ("offline-gp-mpc", "online-gp-mpc"):
        nom, g20 = STEP_MS_NOMINAL[fam], STEP_MS_GP20[fam]
        return nom + (g20 - nom) * (M or 20) / 20 + (REFIT_MS if controller == "online-gp-mpc" else 0.0)
    return STEP_MS_NOMINAL[fam]


def estimate_s(spec: dict) -> float:
    """Estimated wall time of one cell [s] (see the table above)."""
    fam = _spec_family(spec)
    per = step_ms(spec["controller"], fam, spec["support_size"]) * _horizon_factor(spec)
    s = spec["steps"] * (per + PLANT_MS) / 1e3
    s += per / 1e3   # warm-up solve
    s += BUILD_S[fam] + (GP_FIT_S if spec["controller"] in ("offline-gp-mpc", "online-gp-mpc") else 0.0)
    if spec.get("setup_warm"):
        s += BUILD_S[fam]     # the second set-up after the run (GP fit reused in the process)
    if spec.get("rt_policy"):
        s += spec["steps"] * RT_PLANT_MS / 1e3
    return s + (CHILD_S + PROBE_S if spec["timed"] else 0.0)


def estimate_crosscheck_s(spec: dict, cells: list[dict]) -> float:
    """Reference closed loop + replays + closed loops of the RTI presets (from the cells' estimates)."""
    same = [c for c in cells if c["problem"] == spec["problem"] and c["controller"] == spec["controller"]
            and c.get("condition") == spec.get("condition")
            and c["support_size"] == spec["support_size"] and c["gp_seed"] == spec["gp_seed"] and c["repeat"] == 0
            and c["overrides_json"] == spec["overrides_json"] and not c.get("rt_policy")]
    steps = same[0]["steps"] if same else 200
    gp = spec["controller"] in ("offline-gp-mpc", "online-gp-mpc")
    s = steps * (step_ms(spec["controller"], "ipopt", spec["support_size"]) + PLANT_MS) / 1e3 + (GP_FIT_S if gp else 0)
    for c in same:
        fam = _spec_family(c)
        per = step_ms(spec["controller"], fam, spec["support_size"]) / 1e3
        s += BUILD_S[fam] + spec["samples"] * per + (steps * (per + PLANT_MS / 1e3) if fam == "rti" else 0.0)
    return s + 1.0   # the one-QP agreement check


def _fmt_s(s: float) -> str:
    return f"{s:.0f} s" if s < 120 else f"{s / 60:.1f} min" if s < 7200 else f"{s / 3600:.1f} h"


def describe(spec: dict) -> str:
    parts = [spec["problem"]]
    if (spec.get("condition") or "ideal") != "ideal":
        parts.append(f"[{spec['condition']}]")
    parts.append(spec["controller"])
    if spec.get("preset"):
        parts.append(spec["preset"])
    if spec.get("support_size") is not None:
        parts.append(f"M={spec['support_size']}")
    parts.append(f"g{spec['gp_seed']} n{spec['noise_seed']}")
    if spec.get("overrides_json", "{}") != "{}":
        parts.append(spec["overrides_json"])
    if spec.get("rt_policy"):
        parts.append(f"rt {spec['rt_policy']} x{spec['target_slowdown']:g}")
    if "repeat" in spec:
        parts.append(f"r{spec['repeat']}")
    return " ".join(parts)


# ---- resume ------------------------------------------------------------------------------------------
def recorded_runs(store: Store) -> dict:
    return {tuple(r.get(k) for k in schema.KEY): r for r in schema.latest(store.rows())}


def is_recorded(row: dict | None, spec: dict) -> bool:
    """Skip a cell whose latest row has the same config hash and status done or unavailable."""
    return row is not None and row.get("config_hash") == spec["config_hash"] and \
        row.get("run_status") in ("done", "unavailable")


def is_stale(row: dict, fingerprint: str) -> bool:
    """A recorded row measured by other code: its code fingerprint differs from ``fingerprint`` (the
    running code's); a row without one (written before stores recorded it) counts as different."""
    return row.get("code_fingerprint") != fingerprint


def recorded_crosschecks(store: Store) -> dict:
    """{(crosscheck group key, config hash): code fingerprint of its last non-error row}."""
    out: dict = {}
    group = schema.CROSSCHECK_KEY[:-1]
    for r in store.crosscheck_rows():
        if r.get("verdict") != "error":
            out[(tuple(r.get(k) for k in group), r.get("config_hash"))] = r.get("code_fingerprint")
    return out


def plan(cells: list[dict], have: dict, fingerprint: str, keep_stale: bool) -> tuple[list[dict], list[dict]]:
    """(cells to run, recorded cells measured by other code). A cell runs when it is not recorded
    (`is_recorded`) or, unless ``keep_stale``, when its recorded row is stale (`is_stale`)."""
    todo, stale = [], []
    for c in cells:
        row = have.get(tuple(c["key"]))
        if not is_recorded(row, c):
            todo.append(c)
        elif row is not None and is_stale(row, fingerprint):
            stale.append(c)
            if not keep_stale:
                todo.append(c)
    return todo, stale


def stale_line(stale_rows: list[dict], fingerprint: str, keep_stale: bool, what: str = "recorded row(s)") -> str:
    """One line saying how many recorded rows other code measured and what happens to them."""
    from collections import Counter
    fps = Counter(r.get("code_fingerprint") or "unknown" for r in stale_rows)
    fp_text = ", ".join(f"{k} ({v})" for k, v in sorted(fps.items()))
    head = f"{len(stale_rows)} {what} measured by other code (fingerprint {fp_text}; running code {fingerprint})"
    if keep_stale:
        return head + ": kept (--keep-stale); the store mixes code fingerprints"
    return head + ": rerunning them (--keep-stale keeps them)"


# ---- dry run -----------------------------------------------------------------------------------------
def unavailable_presets(suite) -> dict:
    """{preset name: why} for the suite's presets that cannot run here (their cells are recorded
    ``unavailable`` by the client itself, without spawning a process)."""
    from mpcbench.backends import availability
    out = {}
    for name, p in suite.presets.items():
        ok, why = availability(p)
        if not ok:
            out[name] = why or "unavailable"
    return out


def dry_run(suite, out, echo=print, keep_stale: bool = False) -> dict:
    """List every cell with its estimated duration; writes nothing."""
    cells, notes, checks = expand.expand(suite)
    store = Store(out)
    have = recorded_runs(store) if (store.dir / schema.RUNS_CSV).is_file() else {}
    fp = code_fingerprint()
    todo, stale = plan(cells, have, fp, keep_stale)
    run_ids = {id(c) for c in todo}
    stale_ids = {id(c) for c in stale}
    unavailable = unavailable_presets(suite)
    for name, why in sorted(unavailable.items()):
        n = sum(1 for c in cells if c.get("preset") == name)
        echo(f"  note: {name} is unavailable here ({why}): its {n} cell(s) would be recorded `unavailable` "
             "without running")
    total, skip = 0.0, 0
    echo(f"suite {suite.id}: {len(cells)} cells ({suite.repeats} repeat(s)), "
         f"{'timed' if suite.timing else 'untimed'}, {suite.cores} core(s) per timed cell"
         + (f", private compile cache {private_cache_dir(suite, out)}" if private_cache_dir(suite, out) else ""))
    for i, c in enumerate(cells, 1):
        rec = id(c) not in run_ids
        na = c.get("preset") in unavailable
        est = 0.0 if na else estimate_s(c)
        if rec:
            skip += 1
        else:
            total += est
        echo(f"  [{i}/{len(cells)}] {describe(c)}  ~{est:.1f} s" + ("  (recorded: would skip)" if rec else "")
             + ("  (recorded by other code: would rerun)" if not rec and id(c) in stale_ids else "")
             + ("  (recorded by other code: kept, --keep-stale)" if rec and id(c) in stale_ids else "")
             + ("  (unavailable: recorded without running)" if na and not rec else ""))
    if stale:
        echo("  " + stale_line([have[tuple(c["key"])] for c in stale], fp, keep_stale).replace("rerunning them",
                                                                                               "would rerun them"))
    cc_total = sum(estimate_crosscheck_s(s, cells) for s in checks)
    for s in checks:
        echo(f"  crosscheck {describe(s)} presets {','.join(s['presets'])}  ~{estimate_crosscheck_s(s, cells):.0f} s")
    for n in notes:
        echo(f"  note: {n}")
    echo(f"estimated {_fmt_s(total + cc_total)} for {len(cells) - skip} cell(s) to run"
         + (f" and {len(checks)} crosscheck(s)" if checks else "") + (f"; {skip} already recorded" if skip else "")
         + " (estimate from a table of measured per-step costs, see the README; nothing written)")
    return {"cells": len(cells), "to_run": len(cells) - skip, "estimate_s": total + cc_total, "notes": notes,
            "stale": len(stale)}


# ---- the sweep ---------------------------------------------------------------------------------------
class _Progress:
    """tqdm bar with ETA on a terminal, one plain line per cell otherwise."""

    def __init__(self, total: int, mode: str | None = None, echo=print):
        self.total, self.n, self.echo = total, 0, echo
        mode = mode or ("bar" if sys.stderr.isatty() else "lines")
        self.bar = None
        if mode == "bar":
            try:
                from tqdm import tqdm
                self.bar = tqdm(total=total, unit="cell", dynamic_ncols=True, file=sys.stderr)
            except ImportError:
                self.bar = None

    def start(self, spec):
        if self.bar is not None:
            self.bar.set_postfix_str(describe(spec)[:60])

    def done(self, spec, row, wall):
        self.n += 1
        st = row.get("run_status")
        if st == "done" and row.get("pos_rmse") is not None:
            what = f"pos RMSE {row['pos_rmse']:.4f} m, p99 cycle {row['cycle_ms_p99']:.2f} ms"
        elif st == "done":
            what = f"{row.get('verdict', 'done')}"
        else:
            what = f"{st}: {row.get('error') or row.get('reason') or ''}"
        if self.bar is not None:
            self.bar.update(1)
            if st not in ("done", "pass", "reference"):
                self.bar.write(f"{describe(spec)}: {what}")
        else:
            self.echo(f"[{self.n}/{self.total}] {describe(spec)}: {what} ({wall:.1f} s)", flush=True)

    def retry(self, spec, what):
        msg = f"{describe(spec)}: {what}"
        if self.bar is not None:
            self.bar.write(msg)
        else:
            self.echo(msg, flush=True)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def _window(executor, timed: bool) -> int:
    if timed and not getattr(executor, "isolates_timing", False):
        return 1
    return max(1, int(getattr(executor, "max_in_flight", 1) or 1))


def _drain(executor, fn, specs: list[dict], window: int, max_retries: int, on_result, progress):
    """Submit ``fn(spec)`` for every spec keeping at most ``window`` in flight; ``on_result(spec, out,
    reason, wall, retries)`` as each arrives; a future that raises is resubmitted, then given to
    ``on_result`` as None + reason. ``retries``: why each earlier attempt of that cell failed."""
    pending = deque((s, []) for s in specs)
    inflight: dict = {}
    try:
        while pending or inflight:
            while pending and len(inflight) < window:
                spec, errs = pending.popleft()
                progress.start(spec)
                inflight[executor.submit(fn, spec)] = (spec, errs, time.perf_counter())
            done, _ = wait(list(inflight), return_when=FIRST_COMPLETED)
            for fut in done:
                spec, errs, t0 = inflight.pop(fut)
                exc = fut.exception()
                if exc is None:
                    on_result(spec, fut.result(), None, time.perf_counter() - t0, errs)
                    continue
                why = f"{type(exc).__name__}: {exc}"
                if len(errs) < max_retries:
                    progress.retry(spec, f"{why}; retrying ({len(errs) + 1}/{max_retries})")
                    pending.appendleft((spec, errs + [why]))
                else:
                    on_result(spec, None, f"the worker failed {len(errs) + 1} time(s): {why}",
                              time.perf_counter() - t0, errs + [why])
    except BaseException:
        for f in inflight:
            f.cancel()
        raise


def run_bench(suite, out, executor, *, rerun: bool = False, max_retries: int = 2, progress: str | None = None,
              echo=print, command: list | None = None, keep_stale: bool = False,
              remeasure_busy: bool = False) -> dict:
    """Run a suite into the store ``out``; returns counts by status and what was written.
    ``remeasure_busy``: also run again every recorded cell whose latest row is flagged ``busy``."""
    aff = sorted(os.sched_getaffinity(0))
    if suite.timing and suite.cores > len(aff) and not getattr(executor, "isolates_timing", False):
        from mpcbench.errors import UserError
        raise UserError(f"{suite.source}: machine.cores: expected at most the {len(aff)} CPU(s) this process may use "
                        f"({aff}), got {suite.cores}")
    store = Store(out)
    store.lock()
    try:
        return _run_locked(suite, store, executor, rerun, max_retries, progress, echo, command, keep_stale,
                           remeasure_busy)
    finally:
        store.unlock()


def machine_record(suite, versions: dict, git: tuple) -> dict:
    from mpcbench.util.machine import cpu_name
    aff = sorted(os.sched_getaffinity(0))
    return {"cpu": cpu_name(), "cores": os.cpu_count(), "affinity": aff, "host": socket.gethostname(),
            "timed_cell_cpus": aff[: suite.cores], "suite_cores": suite.cores,
            "threads": {v: os.environ.get(v) for v in cellmod.THREAD_VARS + ("OMP_DYNAMIC",)},
            "thread_policy": "timed cells: spawned child, sched_setaffinity before numpy loads, "
                             "OMP/OPENBLAS/MKL_NUM_THREADS = 1, checked with threadpoolctl (row column threads)",
            "python": sys.version.split()[0], "platform": __import__("platform").platform(),
            "versions": versions, "git_commit": git[0], "git_dirty": git[1], "code": code_record(git)}


def private_cache_dir(suite, out) -> str | None:
    """STORE/compile-cache (absolute) for a suite with ``compile_cache = "private"``, else None (shared)."""
    from mpcbench.harness.suites import PRIVATE_CACHE_DIR
    if getattr(suite, "compile_cache", "shared") != "private":
        return None
    return str((Path(out) / PRIVATE_CACHE_DIR).resolve())


def calibration_reference(store: Store, echo=print) -> dict:
    """The store's calibration reference: its machine.json's (kept across runs), else the user's file
    (`mpcbench calibrate`), else measured now (the minimum of 11 timings; on a busy machine it is
    itself inflated, which the ``source`` says)."""
    import json
    from mpcbench.util import calibrate
    path = store.dir / schema.MACHINE_JSON
    try:
        have = json.loads(path.read_text(encoding="utf-8")).get("calibration")
    except (OSError, ValueError, AttributeError):
        have = None
    if isinstance(have, dict) and isinstance(have.get("value_ms"), (int, float)) and have["value_ms"] > 0:
        return have
    user = calibrate.read_user_file()
    if user is not None:
        return dict(user, source=f"user file {calibrate.user_file()}")
    rec = calibrate.measure(11)
    echo(f"calibration reference {rec['value_ms']:.2f} ms measured now (no machine.json or user file value; "
         f"`mpcbench calibrate` on a quiet machine stores a better one)")
    return dict(rec, source="measured at the start of this bench")


def _run_locked(suite, store, executor, rerun, max_retries, progress, echo, command, keep_stale=False,
                remeasure_busy=False):
    import hashlib
    import json
    for line in store.check_header():      # an older schema version: migrated explicitly, said on stderr
        print(f"mpcbench: {line}", file=sys.stderr, flush=True)
    versions = cellmod.package_versions()
    cells, notes, checks = expand.expand(suite, versions)
    expand.with_isolation(cells, _window(executor, suite.timing) > 1 and suite.timing)
    cache_dir = private_cache_dir(suite, store.dir)
    if cache_dir is not None:   # every cell and crosscheck of this bench compiles into the store's own cache
        for spec in cells + checks:
            spec["compile_cache_dir"] = cache_dir
    git = git_state()
    run_id = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ") + f"-{os.getpid()}"
    fp = code_fingerprint()
    have = {} if rerun else recorded_runs(store)
    todo, stale = plan(cells, have, fp, keep_stale)
    if remeasure_busy:   # recorded cells flagged busy run again
        queued = {id(c) for c in todo}
        todo += [c for c in cells if id(c) not in queued and (have.get(tuple(c["key"])) or {}).get("busy") is True]
    have_cc = {} if rerun else recorded_crosschecks(store)
    cc_todo, cc_stale = [], []
    for s in checks:
        k = (tuple(s["key"]), s["config_hash"])
        if k not in have_cc:
            cc_todo.append(s)
        elif have_cc[k] != fp:
            cc_stale.append(have_cc[k])
            if not keep_stale:
                cc_todo.append(s)

    # inputs and machine first: a row never refers to an input that is not in the store; every name
    # that becomes a file name is a plain name (`plain_name`), so no snapshot leaves inputs/
    from mpcbench.util.io import plain_name
    store.snapshot("suite.toml", suite.text)
    for name, text in suite.problem_texts.items():
        store.snapshot(f"problems/{plain_name(os.path.basename(str(suite.problem_files[name])))}", text)
    logs_seen = set()
    for c in cells:   # the logs of [gp] data, by content hash: report and select never need the originals
        for text in (c.get("gp_logs") or {}).values():
            sha = hashlib.sha256(text.encode("utf-8")).hexdigest()
            if sha not in logs_seen:
                logs_seen.add(sha)
                store.snapshot(f"logs/{sha}.csv", text)
    for name, p in suite.presets.items():
        src = p.source
        if src and os.path.isfile(src):
            with open(src, encoding="utf-8") as fh:
                store.snapshot(f"solvers/{plain_name(name)}.toml", fh.read())
        else:
            store.snapshot(f"solvers/{plain_name(name)}.json", json.dumps({"name": p.name, "backend": p.backend,
                                                               "options": p.options, "native": p.native,
                                                               "description": p.description}, indent=1) + "\n")
    for cid, cond in suite.conditions.items():   # the condition files as read
        if cond.text:
            store.snapshot(f"conditions/{cid}.toml", cond.text)
    store.snapshot("bench.json", json.dumps({"suite": suite.id, "source": suite.source, "command": command,
                                             "problems": suite.problems, "controllers": suite.controllers,
                                             "solvers": suite.solvers, "support_sizes": suite.support_sizes,
                                             "repeats": suite.repeats,
                                             "compile_cache": getattr(suite, "compile_cache", "shared"),
                                             "compile_cache_dir": cache_dir,
                                             "setup_warm": getattr(suite, "setup_warm", False)}, indent=1) + "\n")
    machine = machine_record(suite, versions, git)
    if suite.timing:
        machine["calibration"] = calibration_reference(store, echo)
        for spec in cells:
            spec["calib_ref_ms"] = machine["calibration"]["value_ms"]
    describe_executor = getattr(executor, "describe", None)
    machine["executor"] = describe_executor() if callable(describe_executor) else {"executor": type(executor).__name__}
    store.write_machine(machine)

    for n in notes:
        echo(f"note: {n}")
    if stale:
        echo(stale_line([have[tuple(c["key"])] for c in stale], fp, keep_stale))
    if cc_stale:
        echo(stale_line([{"code_fingerprint": f} for f in cc_stale], fp, keep_stale, "recorded crosscheck(s)"))
    skipped = len(cells) - len(todo)
    echo(f"suite {suite.id}: {len(cells)} cells, {len(todo)} to run" + (f", {skipped} already recorded" if skipped
                                                                         else "")
         + (f"; {len(cc_todo)} crosscheck(s)" if cc_todo else "") + f"; store {store.dir} (run {run_id})"
         + (f"; compile cache {cache_dir} (private)" if cache_dir else ""), flush=True)
    counts: Counter = Counter()
    cc_counts: Counter = Counter()
    foreign: Counter = Counter()   # rows whose cell reported another code fingerprint
    prog = _Progress(len(todo) + len(cc_todo), progress, echo)

    def on_run(spec, out, reason, wall, retries=()):
        if out is None:
            out = cellmod.failed(spec, "crashed", reason)
        if retries and isinstance(out.get("result"), dict):   # the run JSON says the cell was retried, and why
            out["result"].setdefault("harness", {})["retries"] = list(retries)
        out["row"].update(run_id=run_id, git_commit=git[0], git_dirty=git[1])
        if isinstance(out.get("result"), dict) and isinstance(out["result"].get("code"), dict):
            out["result"]["code"].update(git_commit=git[0], git_dirty=git[1])   # information beside the fingerprint
        row = store.record_run(out)
        counts[row["run_status"]] += 1
        if row.get("code_fingerprint") != fp:
            foreign[row.get("code_fingerprint") or "unknown"] += 1
        prog.done(spec, row, wall)

    def on_check(spec, out, reason, wall, retries=()):
        if out is None:
            out = {"rows": [], "record": {"error": reason}}
            base = {c: None for c in schema.CROSSCHECK_COLUMNS}
            out["rows"] = [dict(base, schema_version=schema.SCHEMA_VERSION, suite=spec["suite"],
                                problem=spec["problem"], condition=spec.get("condition") or "ideal",
                                controller=spec["controller"],
                                support_size=spec["support_size"], gp_seed=spec["gp_seed"],
                                overrides=spec["overrides_json"], preset=p, reference=spec["reference"],
                                verdict="error", reason=reason, config_hash=spec["config_hash"])
                           for p in spec["presets"]]
        rows = store.record_crosscheck(crosscheck_cell.crosscheck_slug(spec), out, run_id)
        for r in rows:
            cc_counts[r["verdict"]] += 1
        worst = next((r for r in rows if r["verdict"] in ("fail", "error")), rows[0] if rows else {})
        prog.done(spec, {"run_status": "done" if worst.get("verdict") not in ("fail", "error") else worst["verdict"],
                         "verdict": "crosscheck " + ", ".join(f"{r['preset']} {r['verdict']}" for r in rows),
                         "error": worst.get("reason")}, wall)

    unavailable = unavailable_presets(suite)
    window = _window(executor, suite.timing)
    slots = max(1, int(getattr(executor, "max_in_flight", 1) or 1))
    if window < slots:
        echo(f"note: timed cells run one at a time although the executor has {slots} slots: each timed cell is "
             f"confined to {suite.cores} CPU(s) and the executor cannot give concurrent cells disjoint CPUs here "
             f"({len(os.sched_getaffinity(0))} CPU(s) available), so concurrent cells would distort each other's "
             "timing (timing = false in the suite runs cells concurrently)", flush=True)
    try:
        for spec in [c for c in todo if c.get("preset") in unavailable]:   # recorded here: no process spawned
            on_run(spec, cellmod.failed(spec, "unavailable", f"solver preset '{spec['preset']}' is unavailable: "
                                        f"{unavailable[spec['preset']]}", wall_s=0.0), None, 0.0)
        todo = [c for c in todo if c.get("preset") not in unavailable]
        _drain(executor, cellmod.run_cell, todo, window, max_retries, on_run, prog)
        _drain(executor, crosscheck_cell.run_crosscheck, cc_todo, _window(executor, suite.timing), max_retries, on_check, prog)
    finally:
        prog.close()
    if foreign:
        echo(f"note: {sum(foreign.values())} row(s) of this run were measured by other code than this bench's "
             f"({fp}): " + ", ".join(f"{k} ({v})" for k, v in sorted(foreign.items()))
             + "; the source changed while the bench ran, or a worker runs other code", flush=True)
    return {"run_id": run_id, "cells": len(cells), "ran": sum(counts.values()), "skipped": skipped,
            "stale": len(stale), "stale_kept": len(stale) if keep_stale else 0, "crosschecks_stale": len(cc_stale),
            "counts": dict(counts), "crosscheck_counts": dict(cc_counts), "crosschecks": len(cc_todo),
            "notes": notes, "store": str(store.dir)}
