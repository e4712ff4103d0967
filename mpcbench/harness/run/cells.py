"""Cells: one closed-loop run (problem x controller x preset x M x seeds x overrides x repeat).

A cell spec is a `records.CellSpec` (it carries the problem and preset *content*, so a cell
runs anywhere without the files); across an executor it travels as ``CellSpec.to_dict()``.
`run_cell(spec)` is module-level and never raises for a user or solver error; it returns a
`records.CellOutcome` as plain values (``to_dict()``: ``{"row", "result", "steps_csv"}``). Timed cells run in a
fresh child started with multiprocessing's ``spawn`` context (never fork after CasADi or BLAS
is loaded), confined to the first ``cores`` CPUs of the caller's affinity before numpy loads,
with OMP/OpenBLAS/MKL at one thread (checked with threadpoolctl).

The spec's fields, with their units, are documented in `mpcbench.harness.records.CellSpec`.

This module imports nothing heavy at top level: a spawned child imports it first, and must be
able to set its affinity and thread variables before numpy is loaded.
"""

from __future__ import annotations

from mpcbench.spec.names import GP_CONTROLLERS

import os
import signal
import sys
import time
import traceback
from datetime import datetime, timezone

from mpcbench.ocp.codegen import ENV_CACHE
from mpcbench.harness.records import CellOutcome, CellSpec
from mpcbench.harness.store import schema
from mpcbench.harness.store.fingerprint import code_fingerprint, code_record
from mpcbench.harness.store.provenance import provenance
from mpcbench.util.machine import THREAD_COUNT_VARS
from mpcbench.harness.run.cell_row import _gp_model_columns, run_row, steps_csv_text
from mpcbench.harness.run.cell_row import _peer_times as _peer_times
from mpcbench.harness.run.cell_row import PEER_TIMES_MEANING as PEER_TIMES_MEANING
from mpcbench.harness.run.cell_row import SPLITS as SPLITS
from mpcbench.harness.run.cell_facts import _compile_record, _record_settings, _task_affinities, _threads


# ---- the record a cell's hash covers, and the reset after the warm-up ------------------------------
def _reset(controller) -> None:
    """Back to the state right after construction: the controller's own ``reset()`` (previous
    iterate, online window, and a new backend on the same OCP, so hidden solver state such as
    OSQP's adapted rho or CVXPY's warm start is gone too)."""
    controller.reset()


# ---- building the pieces of a cell from its spec -------------------------------------------------
def cell_problem(spec):
    """The problem of a cell: its file text, overrides and seeds applied, strictly parsed."""
    import tomllib
    from mpcbench.harness.plan.suites import problem_table
    from mpcbench.spec.problem import parse_problem

    data = problem_table(
        tomllib.loads(spec.problem_text), spec.overrides, spec.gp_seed, spec.noise_seed, condition=cell_condition(spec)
    )
    return parse_problem(data, spec.problem_file or spec.problem, logs=spec.gp_logs)


def cell_condition(spec):
    """The cell's operating condition, rebuilt from the tables the spec carries (None: ideal)."""
    from mpcbench.spec.conditions import CONDITION_TABLES, Condition

    rec = spec.condition_record or {}
    if not rec:
        return None
    return Condition(
        spec.condition or "?",
        "",
        "<cell>",
        **{k: rec.get(k) for k in CONDITION_TABLES},
        sets=tuple(k for k in CONDITION_TABLES if rec.get(k) is not None),
    )


def preset_from_spec(spec):
    """The cell's SolverPreset: `SolverPreset.from_text` on the preset file's text the cell carries (the
    same parser and checks as the suite's load, so a text it refuses is refused here with the same
    message), or `SolverPreset.from_table` on a generated preset's fields; None without a preset."""
    from mpcbench.backends.base import SolverPreset

    if spec.preset_dict is not None:
        d = {k: v for k, v in spec.preset_dict.items() if k != "source"}
        return SolverPreset.from_table(d, spec.preset_file or "<suite>", source=spec.preset_dict.get("source"))
    if spec.preset_text is not None:
        return SolverPreset.from_text(spec.preset_text, spec.preset_file or f"{spec.preset}.toml")
    return None


# ---- the compile cache a cell uses ---------------------------------------------------------------------
class compile_env:
    """Context: ``MPCBENCH_COMPILE_CACHE`` = the spec's ``compile_cache_dir`` while a cell runs (restored
    after, so an untimed cell in the bench process leaves the environment as it found it)."""

    VAR = ENV_CACHE  # MPCBENCH_COMPILE_CACHE

    def __init__(self, spec: dict):
        self.dir = spec.compile_cache_dir

    def __enter__(self):
        self.before = os.environ.get(self.VAR)
        if self.dir:
            os.environ[self.VAR] = str(self.dir)
        return self

    def __exit__(self, *exc):
        if self.dir:
            if self.before is None:
                os.environ.pop(self.VAR, None)
            else:
                os.environ[self.VAR] = self.before


def _close_backend(ctl) -> None:
    close = getattr(getattr(ctl, "backend", None), "close", None)
    if callable(close):
        try:
            close()
        except Exception:
            pass


# ---- the cell function ---------------------------------------------------------------------------
def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


def base_row(spec: CellSpec) -> dict:
    """A row with the key, the provenance (`store.provenance.provenance`), the cell's facts and every other
    column empty."""
    row = {c: None for c in schema.RUN_COLUMNS}
    row.update(provenance("runs", spec, fingerprint=code_fingerprint()))
    row.update(
        rt_latency=spec.rt_latency,
        timing_dependent=bool(spec.rt_policy),
        timed=bool(spec.timed),
        role=spec.role or ("both" if spec.timed or spec.rt_policy else "accuracy"),
        cores=spec.cores,
        deadline_ms=spec.deadline_ms,
    )
    return row


def failed(
    spec: CellSpec | dict, status: str, message: str, started: str | None = None, wall_s: float | None = None
) -> CellOutcome:
    """The outcome of a cell that did not finish: a row with its status and message, no records."""
    spec = CellSpec.from_dict(spec)
    row = base_row(spec)
    row.update(run_status=status, error=message[:500], started_at=started or _now(), finished_at=_now(), wall_s=wall_s)
    return CellOutcome(
        row=row, result={"cell": _cell_info(spec), "run_status": status, "error": message, "code": code_record()}
    )


def _cell_info(spec: CellSpec) -> dict:
    out = {
        k: getattr(spec, k)
        for k in (
            "suite",
            "problem",
            "condition",
            "controller",
            "preset",
            "support_size",
            "gp_seed",
            "noise_seed",
            "overrides",
            "repeat",
            "timed",
            "role",
            "cores",
            "deadline_ms",
            "config_hash",
        )
    }
    out.update({k: getattr(spec, k) for k in ("rt_policy", "target_slowdown", "rt_latency", "steps", "run_order")})
    return out


def run_cell(spec: dict, body=None) -> dict:
    """Run one cell (``spec``: a `CellSpec` as plain values); returns its `CellOutcome` as plain values.
    Timed cells run in a fresh spawned child.

    ``body(spec, in_child, numpy_before)`` is what runs the cell inside that process (default
    `execute`); it must be a module-level function (a spawned child receives it by reference).
    Tests pass bodies that crash or misreport the machine's load (``tests/faults.py``)."""
    body = body or execute
    cell = CellSpec.from_dict(spec)
    code_fingerprint()  # hashed now, before the cell imports the rest of the package (cached per process)
    if cell.timed:
        return _run_in_child(cell, body).to_dict()
    return CellOutcome.from_dict(body(cell, in_child=False)).to_dict()


def _cpus(cores: int) -> list[int] | None:
    aff = sorted(os.sched_getaffinity(0))
    return aff[:cores] if len(aff) >= cores else None


def _run_in_child(spec: CellSpec, body) -> CellOutcome:
    import multiprocessing as mp

    started, t0 = _now(), time.perf_counter()
    cpus = _cpus(spec.cores)
    if cpus is None:
        return failed(
            spec,
            "error",
            f"the cell needs {spec.cores} CPUs, this process may use "
            f"{len(os.sched_getaffinity(0))} ({sorted(os.sched_getaffinity(0))})",
            started,
        )
    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(
        target=_child_main, args=(spec, cpus, child, body), name=f"mpcbench-cell-{spec.problem}", daemon=False
    )
    proc.start()
    child.close()
    out = None
    try:
        while True:
            if parent.poll(0.1):
                try:
                    out = parent.recv()
                except EOFError:
                    out = None
                break
            if not proc.is_alive():
                if parent.poll(0.05):
                    try:
                        out = parent.recv()
                    except EOFError:
                        out = None
                break
        proc.join()
    except BaseException:  # Ctrl-C or the caller going away: never leave the child running
        if proc.is_alive():
            proc.kill()
        proc.join()
        raise
    finally:
        parent.close()
    wall = time.perf_counter() - t0
    code = proc.exitcode
    if out is not None:
        return CellOutcome.from_dict(out)
    if code is not None and code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        return failed(spec, "crashed", f"killed by {name}", started, wall)
    return failed(spec, "crashed", f"the cell's process exited with code {code} without a result", started, wall)


def _child_main(spec: CellSpec, cpus: list[int], conn, body) -> None:
    """Entry of the spawned child: confine, pin threads, then import numpy and run."""
    code_fingerprint()  # the source this child is about to import, hashed before it does
    try:  # die with the parent (a SIGKILLed bench must not leave cells running)
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except Exception:
        pass
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle: it kills this child
    numpy_before = "numpy" in sys.modules
    os.sched_setaffinity(0, cpus)
    for v in THREAD_COUNT_VARS:
        os.environ[v] = "1"
    out = body(spec, in_child=True, numpy_before=numpy_before)
    conn.send(CellOutcome.from_dict(out).to_dict())
    conn.close()


def execute(spec: CellSpec | dict, in_child: bool, numpy_before: bool | None = None) -> CellOutcome:
    """Run the cell in this process: set up, warm up, the closed loop, the row and the run JSON."""
    spec = CellSpec.from_dict(spec)
    started, t_wall = _now(), time.perf_counter()
    try:
        with compile_env(spec):
            return _execute_inner(spec, in_child, numpy_before, started, t_wall)
    except Exception as exc:  # a cell error is a recorded fact, never the end of the sweep
        tb = traceback.format_exc(limit=3).strip().splitlines()[-1]
        return failed(
            spec,
            "error",
            f"{type(exc).__name__}: {exc}" + ("" if str(exc) in tb else f" ({tb})"),
            started,
            time.perf_counter() - t_wall,
        )


def _cpu_s() -> float:
    """CPU time (user + sys) of this whole process so far [s] (a timed child: imports included)."""
    import resource

    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


def _execute_inner(spec: CellSpec, in_child, numpy_before, started, t_wall) -> CellOutcome:
    import numpy as np

    cpu0 = time.process_time()

    from mpcbench.backends import availability
    from mpcbench.control.controllers import make_controller
    from mpcbench.control.simulate import simulate, summarize

    problem = cell_problem(spec)
    preset = preset_from_spec(spec) if spec.controller != "pid" else None
    rt, preset = _realtime_spec(spec, preset)
    if preset is not None:
        ok, why = availability(preset)
        if not ok:
            return failed(
                spec,
                "unavailable",
                f"solver preset '{preset.name}' is unavailable: {why}",
                started,
                time.perf_counter() - t_wall,
            )
    threads, thread_problem = _threads(numpy_before if in_child else None)

    t0 = time.perf_counter()
    ctl = make_controller(
        problem, spec.controller, preset, spec.support_size if spec.controller in GP_CONTROLLERS else None
    )
    setup_s = time.perf_counter() - t0
    compile_rec = _compile_record(ctl)  # now: reset() below builds a new backend, which would find the cache warm
    # one untimed warm-up solve (first-call costs: JIT, allocations, solver set-up), then back to the
    # state right after construction, so the closed loop below is `mpcbench run`'s trajectory
    from mpcbench.harness.run import calibrate
    from mpcbench.util import busy

    load0 = busy.reading(calibrate.probe_ms) if spec.timed else None
    t1 = time.perf_counter()
    ctl.step(0, 0.0, np.asarray(problem.initial_state, float))
    warmup_s = time.perf_counter() - t1
    t2 = time.perf_counter()
    _reset(ctl)
    reset_s = time.perf_counter() - t2

    log = simulate(problem, ctl, realtime=rt)
    load = (
        busy.busy_verdict(load0, busy.reading(calibrate.probe_ms), spec.calib_ref_ms, cores=spec.cores)
        if load0 is not None
        else {}
    )
    result = summarize(problem, ctl, log, setup_s, deadline_s=spec.deadline_ms / 1e3)
    if rt is not None:
        from mpcbench.control.realtime import trace_record

        result["realtime"] = trace_record(rt, log.realtime, log.records, _cell_info(spec))
    if load:
        result["load"] = load
    setup_warm_s, compile_warm = _setup_warm(spec, problem, preset)
    cache_dir, peer = _record_settings(spec, ctl, preset, result, log, compile_rec, setup_warm_s, compile_warm)
    affinity = _task_affinities()
    threads_after, thread_problem_after = _threads(numpy_before if in_child else None)
    result["harness"] = {
        "cell": _cell_info(spec),
        "warmup_s": warmup_s,
        "reset_s": reset_s,
        "timed": bool(spec.timed),
        "in_child": in_child,
        "affinity": affinity,
        "threads": threads_after,
        "thread_problem": thread_problem or thread_problem_after,
        "timing_region": "controller.step only (x_k in -> u_k out); plant, noise and "
        "records outside; GP refit timed separately",
    }

    row = base_row(spec)
    row.update(
        run_status="done",
        error=thread_problem or thread_problem_after,
        setup_s=setup_s,
        affinity=schema.canonical_json(affinity),
        threads=schema.canonical_json(threads_after),
        started_at=started,
    )
    run_row(row, spec, result, log, rt, load, setup_warm_s, peer)
    row.update(
        finished_at=_now(),
        wall_s=time.perf_counter() - t_wall,
        cpu_s=_cpu_s() if in_child else time.process_time() - cpu0,
    )
    if preset is not None:
        row.update(
            compiled=bool(compile_rec.get("compiled")),
            compile_cache=compile_rec.get("cache"),
            compile_s=compile_rec.get("compile_s"),
            compile_reason=compile_rec.get("reason"),
            compile_cache_dir=cache_dir,
        )
    row.update(_gp_model_columns(result))
    return CellOutcome(row=row, result=result, steps_csv=steps_csv_text(problem, log))


def _setup_warm(spec: CellSpec, problem, preset):
    """(set-up time [s] of the same controller built again in this process, its compile record); (None, None)
    unless the suite asks for it (``setup_warm``) and the controller has a preset."""
    from mpcbench.control.controllers import make_controller

    setup_warm_s, compile_warm = None, None
    if spec.setup_warm and preset is not None:
        # the same controller built again in this process, cache warm (the GP fit of the same problem is
        # reused from this process's cache, as are compiled libraries from the compile cache)
        t3 = time.perf_counter()
        ctl2 = make_controller(
            problem, spec.controller, preset, spec.support_size if spec.controller in GP_CONTROLLERS else None
        )
        setup_warm_s = time.perf_counter() - t3
        compile_warm = _compile_record(ctl2)
        _close_backend(ctl2)
        del ctl2
    return setup_warm_s, compile_warm


def _realtime_spec(spec: CellSpec, preset):
    """(the cell's real-time emulation or None, the preset: with ``cut``, each solve stopped at the target's
    deadline)."""
    rt = None
    if spec.rt_policy:
        from mpcbench.control.realtime import RealtimeSpec, cut_preset

        rt = RealtimeSpec(
            spec.rt_policy,
            float(spec.target_slowdown),
            spec.deadline_ms / 1e3,
            spec.rt_latency or "measured",
            spec.rt_trace,
        )
        if rt.policy == "cut" and preset is not None:  # each solve stopped at the target's deadline
            preset = cut_preset(preset, rt.deadline_s / rt.target_slowdown)
    return rt, preset
