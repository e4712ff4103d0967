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
import sys
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime, timezone

from mpcbench.harness.run import cells as cellmod
from mpcbench.harness.run import crosscheck_cell
from mpcbench.harness.plan import expand
from mpcbench.harness.records import CellOutcome
from mpcbench.harness.store import schema
from mpcbench.harness.store.fingerprint import code_fingerprint
from mpcbench.harness.store.provenance import git_state, machine_record, package_versions, provenance
from mpcbench.harness.store.writer import Store
from mpcbench.util import busy

from mpcbench.harness.run.drain import (
    _AccuracyPool,
    _Progress,
    _drain,
    _drain_jobs,
    _window,
    accuracy_workers,
)
from mpcbench.harness.run.todo import (
    plan,
    private_cache_dir,
    recorded_crosschecks,
    recorded_runs,
    stale_line,
    unavailable_presets,
)
from mpcbench.harness.run.todo import dry_run as dry_run
from mpcbench.harness.run.todo import is_recorded as is_recorded
from mpcbench.harness.run.todo import is_stale as is_stale

SETTLE_ENV = "MPCBENCH_SETTLE_S"  # the longest wait for the load average before timed cells [s] (default 90)


@dataclass(frozen=True)
class RunOptions:
    """How `run_bench` runs a suite (its keyword arguments, handed on as one record)."""

    rerun: bool = False  # run every cell again, ignoring recorded rows
    max_retries: int = 2  # resubmissions of a cell whose worker died
    progress: str | None = None
    echo: Callable = print
    command: list | None = None  # the command line, recorded in bench.json
    keep_stale: bool = False  # keep recorded rows of other code
    remeasure_busy: bool = False  # run again recorded cells flagged busy
    cell_fn: Callable | None = None  # what a worker runs per cell (default `cells.run_cell`)
    busy_retries: int | None = None  # None: $MPCBENCH_BUSY_RETRIES, else `busy.BUSY_RETRIES`


def run_bench(
    suite,
    out,
    executor,
    *,
    rerun: bool = False,
    max_retries: int = 2,
    progress: str | None = None,
    echo=print,
    command: list | None = None,
    keep_stale: bool = False,
    remeasure_busy: bool = False,
    cell_fn=None,
    busy_retries: int | None = None,
) -> dict:
    """Run a suite into the store ``out``; returns counts by status and what was written.
    ``remeasure_busy``: also run again every recorded cell whose latest row is flagged ``busy``.
    ``busy_retries``: a cell of this run flagged busy runs again up to this many times (default
    `busy.BUSY_RETRIES`; 0: never); the last attempt's row counts.
    ``cell_fn(spec)``: what each executor worker runs per cell (default `cells.run_cell`; a
    module-level function, shipped to workers by reference)."""
    aff = sorted(os.sched_getaffinity(0))
    if suite.timing and suite.cores > len(aff) and not getattr(executor, "isolates_timing", False):
        from mpcbench.errors import UserError

        raise UserError(
            f"{suite.source}: machine.cores: expected at most the {len(aff)} CPU(s) this process may use "
            f"({aff}), got {suite.cores}"
        )
    store = Store(out)
    store.lock()
    try:
        opts = RunOptions(
            rerun=rerun,
            max_retries=max_retries,
            progress=progress,
            echo=echo,
            command=command,
            keep_stale=keep_stale,
            remeasure_busy=remeasure_busy,
            cell_fn=cell_fn or cellmod.run_cell,
            busy_retries=busy_retries,
        )
        return _run_locked(suite, store, executor, opts)
    finally:
        store.unlock()


def _env_retries(default: int) -> int:
    """``MPCBENCH_BUSY_RETRIES`` (an integer >= 0; the test suite sets 0 for reproducible row counts), else
    ``default``."""
    v = os.environ.get("MPCBENCH_BUSY_RETRIES")
    if v is None or v == "":
        return default
    if not v.isdigit():
        from mpcbench.errors import UserError

        raise UserError(f"MPCBENCH_BUSY_RETRIES: expected an integer >= 0, got {v!r}")
    return int(v)


def calibration_reference(store: Store, echo=print) -> dict:
    """The store's calibration reference (the busy rule's quiet probe value): its machine.json's (kept
    across runs), else the machine profile written by `mpcbench calibrate` on a quiet machine when it
    is this machine's (said, with where it came from), else none: the probe part of the busy rule is
    then off, said in one line. Never a probe measured at the start of the bench."""
    import json
    from mpcbench.harness.run import calibrate

    path = store.dir / schema.MACHINE_JSON
    try:
        have = json.loads(path.read_text(encoding="utf-8")).get("calibration")
    except (OSError, ValueError, AttributeError):
        have = None
    if isinstance(have, dict) and isinstance(have.get("value_ms"), (int, float)) and have["value_ms"] > 0:
        return have
    user = calibrate.read_user_file()
    why = "no machine profile" if user is None else calibrate.profile_problem(user)
    if user is not None and why is None:
        echo(
            f"calibration reference {user['value_ms']:.2f} ms from the machine profile {calibrate.user_file()} "
            f"(`mpcbench calibrate` at {user.get('measured_at')}, {len(user['probes_ms'])} probes, spread "
            f"{100 * user['spread']:.1f} %)"
        )
        return dict(user, source=f"machine profile {calibrate.user_file()}")
    echo(
        f"note: no calibration reference ({why}{'' if user is None else f': {calibrate.user_file()}'}): the busy "
        "rule's probe test is off for this store (steal, CPU share, other processes and load still apply); "
        "`mpcbench calibrate` on a quiet machine writes one"
    )
    return {"value_ms": None, "source": f"none ({why})"}


def _run_locked(suite, store, executor, opts: RunOptions):
    for line in store.check_header():  # an older schema version: migrated explicitly, said on stderr
        print(f"mpcbench: {line}", file=sys.stderr, flush=True)
    versions = package_versions()
    cells, notes, checks = expand.expand(suite, versions)
    cells = expand.with_isolation(cells, _window(executor, suite.timing) > 1 and suite.timing)
    cache_dir = private_cache_dir(suite, store.dir)
    if cache_dir is not None:  # every cell and crosscheck of this bench compiles into the store's own cache
        cells = [c.replace(compile_cache_dir=cache_dir) for c in cells]
        checks = [s.replace(compile_cache_dir=cache_dir) for s in checks]
    git = git_state()
    run_id = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ") + f"-{os.getpid()}"
    fp = code_fingerprint()
    have = {} if opts.rerun else recorded_runs(store)
    todo, stale = plan(cells, have, fp, opts.keep_stale)
    if opts.remeasure_busy:  # recorded cells flagged busy run again
        queued = {id(c) for c in todo}
        todo += [c for c in cells if id(c) not in queued and (have.get(c.key) or {}).get("busy") is True]
    cc_todo, cc_stale = _plan_crosschecks(store, checks, fp, opts)
    _snapshot_inputs(store, suite, cells, opts.command, cache_dir)
    cells, todo, n_acc = _write_machine(store, suite, versions, git, executor, cells, todo, opts.echo)
    echo, keep_stale = opts.echo, opts.keep_stale
    for n in notes:
        echo(f"note: {n}")
    if stale:
        echo(stale_line([have[c.key] for c in stale], fp, keep_stale))
    if cc_stale:
        echo(stale_line([{"code_fingerprint": f} for f in cc_stale], fp, keep_stale, "recorded crosscheck(s)"))
    skipped = len(cells) - len(todo)
    echo(
        f"suite {suite.id}: {len(cells)} cells, {len(todo)} to run"
        + (f", {skipped} already recorded" if skipped else "")
        + (f"; {len(cc_todo)} crosscheck(s)" if cc_todo else "")
        + f"; store {store.dir} (run {run_id})"
        + (f"; compile cache {cache_dir} (private)" if cache_dir else ""),
        flush=True,
    )
    rec = _Recorder(store, run_id, git, fp, _Progress(len(todo) + len(cc_todo), opts.progress, echo))
    n_crosschecks = _execute(suite, executor, todo, cc_todo, n_acc, rec, opts)
    foreign, counts, cc_counts, still_busy = rec.foreign, rec.counts, rec.cc_counts, rec.still_busy
    if foreign:
        echo(
            f"note: {sum(foreign.values())} row(s) of this run were measured by other code than this bench's "
            f"({fp}): "
            + ", ".join(f"{k} ({v})" for k, v in sorted(foreign.items()))
            + "; the source changed while the bench ran, or a worker runs other code",
            flush=True,
        )
    return {
        "run_id": run_id,
        "cells": len(cells),
        "ran": sum(counts.values()),
        "skipped": skipped,
        "stale": len(stale),
        "stale_kept": len(stale) if keep_stale else 0,
        "crosschecks_stale": len(cc_stale),
        "counts": dict(counts),
        "crosscheck_counts": dict(cc_counts),
        "crosschecks": n_crosschecks,
        "still_busy": len(still_busy),
        "notes": notes,
        "store": str(store.dir),
    }


def _plan_crosschecks(store, checks: list, fp: str, opts: RunOptions) -> tuple[list, list]:
    """(cross-checks to run, fingerprints of the stale recorded ones)."""
    have_cc = {} if opts.rerun else recorded_crosschecks(store)
    cc_todo, cc_stale = [], []
    for s in checks:
        k = (s.key, s.config_hash)
        if k not in have_cc:
            cc_todo.append(s)
        elif have_cc[k] != fp:
            cc_stale.append(have_cc[k])
            if not opts.keep_stale:
                cc_todo.append(s)
    return cc_todo, cc_stale


def _snapshot_inputs(store, suite, cells: list, command, cache_dir) -> None:
    """The suite, its problems, logs, presets and conditions as read, and bench.json, into the store."""
    import hashlib
    import json

    # inputs and machine first: a row never refers to an input that is not in the store; every name
    # that becomes a file name is a plain name (`plain_name`), so no snapshot leaves inputs/
    from mpcbench.util.io import plain_name

    store.snapshot("suite.toml", suite.text)
    for name, text in suite.problem_texts.items():
        store.snapshot(f"problems/{plain_name(os.path.basename(str(suite.problem_files[name])))}", text)
    logs_seen = set()
    for c in cells:  # the logs of [gp] data, by content hash: report and select never need the originals
        for text in (c.gp_logs or {}).values():
            sha = hashlib.sha256(text.encode("utf-8")).hexdigest()
            if sha not in logs_seen:
                logs_seen.add(sha)
                store.snapshot(f"logs/{sha}.csv", text)
    for name, p in suite.presets.items():
        if p.text:  # the text the preset was parsed from, not the file read again
            store.snapshot(f"solvers/{plain_name(name)}.toml", p.text)
        else:
            store.snapshot(
                f"solvers/{plain_name(name)}.json",
                json.dumps(
                    {
                        "name": p.name,
                        "backend": p.backend,
                        "options": p.options,
                        "native": p.native,
                        "description": p.description,
                    },
                    indent=1,
                )
                + "\n",
            )
    for cid, cond in suite.conditions.items():  # the condition files as read
        if cond.text:
            store.snapshot(f"conditions/{cid}.toml", cond.text)
    store.snapshot(
        "bench.json",
        json.dumps(
            {
                "suite": suite.id,
                "source": suite.source,
                "command": command,
                "problems": suite.problems,
                "controllers": suite.controllers,
                "solvers": suite.solvers,
                "support_sizes": suite.support_sizes,
                "repeats": suite.repeats,
                "compile_cache": getattr(suite, "compile_cache", "shared"),
                "compile_cache_dir": cache_dir,
                "setup_warm": getattr(suite, "setup_warm", False),
            },
            indent=1,
        )
        + "\n",
    )


def _write_machine(store, suite, versions, git, executor, cells: list, todo: list, echo) -> tuple[list, list, int]:
    """machine.json (the calibration reference of a timed suite given to every cell): (cells, todo, the
    accuracy pool's workers)."""
    machine = machine_record(suite, versions, git)
    if suite.timing:
        machine["calibration"] = calibration_reference(store, echo)
        calib = machine["calibration"]["value_ms"]  # None: no quiet reference, the probe test is off
        by_id = {id(c): c.replace(calib_ref_ms=calib) for c in cells}
        todo = [by_id[id(c)] for c in todo]
        cells = list(by_id.values())
    describe_executor = getattr(executor, "describe", None)
    machine["executor"] = describe_executor() if callable(describe_executor) else {"executor": type(executor).__name__}
    n_acc = accuracy_workers(suite, executor)
    if n_acc > 1:
        machine["executor"]["accuracy_pool"] = {
            "workers": n_acc,
            "runs": "untimed accuracy cells and cross-checks, concurrently, several per process, before any timed cell",
        }
    store.write_machine(machine)

    return cells, todo, n_acc


class _Recorder:
    """Records each finished cell and cross-check into the store as it arrives, counting them."""

    def __init__(self, store, run_id: str, git, fp: str, prog) -> None:
        self.store, self.run_id, self.git, self.fp, self.prog = store, run_id, git, fp, prog
        self.counts: Counter = Counter()
        self.cc_counts: Counter = Counter()
        self.foreign: Counter = Counter()  # rows whose cell reported another code fingerprint
        self.attempts: Counter = Counter()  # measurements per cell key in this run
        self.still_busy: dict = {}  # cell key -> spec, for cells whose latest row of this run is flagged busy

    def on_run(self, spec, out, reason, wall, retries=()):
        out = cellmod.failed(spec, "crashed", reason) if out is None else CellOutcome.from_dict(out)
        result = dict(out.result) if isinstance(out.result, dict) else out.result
        if retries and result is not None:  # the run JSON says the cell was retried, and why
            result["harness"] = dict(result.get("harness") or {}, retries=list(retries))
        if isinstance(result, dict) and isinstance(result.get("code"), dict):  # information beside the fingerprint
            result["code"] = dict(result["code"], git_commit=self.git[0], git_dirty=self.git[1])
        self.attempts[spec.key] += 1
        extra = {}
        if self.attempts[spec.key] > 1 and out.row.get("busy_reason"):
            extra["busy_reason"] = f"{out.row['busy_reason']} (attempt {self.attempts[spec.key]})"
        row = self.store.record_run(
            out.replace(
                row=dict(out.row, **provenance("runs", run_id=self.run_id, git=self.git), **extra),
                result=result,
            )
        )
        if row.get("busy") is True and spec.timed:  # only timing evidence is re-measured
            self.still_busy[spec.key] = spec
        else:
            self.still_busy.pop(spec.key, None)
        self.counts[row["run_status"]] += 1
        if row.get("code_fingerprint") != self.fp:
            self.foreign[row.get("code_fingerprint") or "unknown"] += 1
        self.prog.done(spec, row, wall)

    def on_check(self, spec, out, reason, wall, retries=()):
        if out is None:
            out = {"rows": [], "record": {"error": reason}}
            base = {c: None for c in schema.CROSSCHECK_COLUMNS}
            base.update(provenance("crosscheck", spec))  # no code computed these rows: no fingerprint
            out["rows"] = [
                dict(base, preset=p, reference=spec.reference, verdict="error", reason=reason) for p in spec.presets
            ]
        rows = self.store.record_crosscheck(crosscheck_cell.crosscheck_slug(spec), out, self.run_id)
        for r in rows:
            self.cc_counts[r["verdict"]] += 1
        worst = next((r for r in rows if r["verdict"] in ("fail", "error")), rows[0] if rows else {})
        self.prog.done(
            spec,
            {
                "run_status": "done" if worst.get("verdict") not in ("fail", "error") else worst["verdict"],
                "verdict": "crosscheck " + ", ".join(f"{r['preset']} {r['verdict']}" for r in rows),
                "error": worst.get("reason"),
            },
            wall,
        )


def _execute(suite, executor, todo: list, cc_todo: list, n_acc: int, rec: _Recorder, opts: RunOptions) -> int:
    """Runs the cells (unavailable presets recorded without a process; split roles: untimed cells and
    cross-checks concurrently first), re-measures busy cells, then the cross-checks; returns the number of
    cross-checks run after the cells."""
    from mpcbench.util.busy import BUSY_RETRIES

    echo, max_retries, busy_retries, cell_fn = opts.echo, opts.max_retries, opts.busy_retries, opts.cell_fn
    on_run, on_check, prog, still_busy = rec.on_run, rec.on_check, rec.prog, rec.still_busy
    unavailable = unavailable_presets(suite)
    window = _window(executor, suite.timing)
    slots = max(1, int(getattr(executor, "max_in_flight", 1) or 1))
    if window < slots:
        echo(
            f"note: timed cells run one at a time although the executor has {slots} slots: each timed cell is "
            f"confined to {suite.cores} CPU(s) and the executor cannot give concurrent cells disjoint CPUs here "
            f"({len(os.sched_getaffinity(0))} CPU(s) available), so concurrent cells would distort each other's "
            "timing (timing = false in the suite runs cells concurrently)",
            flush=True,
        )
    try:
        for spec in [c for c in todo if c.preset in unavailable]:  # recorded here: no process spawned
            on_run(
                spec,
                cellmod.failed(
                    spec,
                    "unavailable",
                    f"solver preset '{spec.preset}' is unavailable: {unavailable[spec.preset]}",
                    wall_s=0.0,
                ),
                None,
                0.0,
            )
        todo = [c for c in todo if c.preset not in unavailable]
        run_fn = cell_fn or cellmod.run_cell
        if n_acc > 1:  # split roles: untimed cells and cross-checks concurrently first, then timed cells alone
            untimed = [c for c in todo if not c.timed]
            jobs = [(c, run_fn, on_run) for c in untimed] + [
                (s, crosscheck_cell.run_crosscheck, on_check) for s in cc_todo
            ]
            with _AccuracyPool(n_acc) as pool:
                assert pool is not None
                _drain_jobs(pool, jobs, pool.max_in_flight, max_retries, prog)
            todo, cc_todo = [c for c in todo if c.timed], []
            if todo:  # the load average still counts the pool's finished processes for about a minute
                waited, l0, l1 = busy.settle(max(c.cores or 1 for c in todo), float(os.environ.get(SETTLE_ENV, 90)))
                if waited >= 1:
                    echo(f"timed cells: waited {waited:.0f} s for the load average to settle ({l0:.2f} -> {l1:.2f})")
        _drain(executor, run_fn, todo, window, max_retries, on_run, prog)
        n_retry = busy_retries if busy_retries is not None else _env_retries(BUSY_RETRIES)
        for attempt in range(n_retry):  # cells flagged busy are measured again, a bounded number of times
            again = list(still_busy.values())
            if not again:
                break
            echo(
                f"re-measuring {len(again)} cell(s) flagged busy (attempt {attempt + 2} of at most {n_retry + 1}; "
                "--busy-retries 0 switches this off)",
                flush=True,
            )
            prog.total += len(again)
            if prog.bar is not None:
                prog.bar.total = prog.total
            _drain(executor, run_fn, again, window, max_retries, on_run, prog)
        if still_busy:
            echo(
                f"note: {len(still_busy)} cell(s) still busy after {n_retry + 1} attempt(s): left out of timing "
                "verdicts, feasibility and speed targets: "
                + "; ".join(
                    f"{s.problem} {s.controller} {s.preset or '-'} r{s.repeat}" for s in list(still_busy.values())[:8]
                )
                + (" ..." if len(still_busy) > 8 else ""),
                flush=True,
            )
        _drain(
            executor,
            crosscheck_cell.run_crosscheck,
            cc_todo,
            _window(executor, suite.timing),
            max_retries,
            on_check,
            prog,
        )
    finally:
        prog.close()
    return len(cc_todo)
