"""The store's contract: file layout, the columns of ``runs.csv`` and ``crosscheck.csv``.

Every report, selection and comparison is computed from these files alone. Readers use
`read_table` (typed values) and `latest` (the last row per key wins). Times in ms, RMSE in
m (position) and rad (yaw), set-up in s.
"""
from __future__ import annotations

import csv
import hashlib
import json
from pathlib import Path

SCHEMA_VERSION = 1

# ---- file layout inside a store directory (``--out``) -------------------------------------------
RUNS_CSV = "runs.csv"                 # one row per finished cell (append-only; last row per key wins)
CROSSCHECK_CSV = "crosscheck.csv"     # one row per (problem, controller, M, gp_seed, overrides, preset)
RUNS_DIR = "runs"                     # runs/<slug>.json (spec section 12 result) and runs/<slug>.csv (per step)
CROSSCHECK_DIR = "crosscheck"         # crosscheck/<slug>.json (full crosscheck record)
INPUTS_DIR = "inputs"                 # inputs/problems/<id>.toml, inputs/solvers/<name>.toml, inputs/suite.toml
MACHINE_JSON = "machine.json"         # CPU model, cores, affinity, thread settings, versions, git commit + dirty
LOCK = ".lock"                        # held by a running `bench`
REPORT_MD = "report.md"
FIGURES_DIR = "figures"
DEPLOYMENT_TOML = "deployment.toml"
TIMING_JSON = "timing.json"           # pytest-benchmark --benchmark-json output, rendered when present

KEY = ("suite", "problem", "controller", "solver", "support_size", "gp_seed", "noise_seed", "overrides", "repeat")

# column -> type ("str", "int", "float", "bool"); empty cell = None
RUN_COLUMNS: dict[str, str] = {
    "schema_version": "int",
    "suite": "str", "problem": "str", "controller": "str",
    "solver": "str",              # preset name; empty for pid
    "support_size": "int",        # M (online: offline + window); empty for non-GP controllers
    "gp_seed": "int", "noise_seed": "int",
    "overrides": "str",           # canonical JSON object of problem-field overrides, "{}" when none
    "repeat": "int",
    "run_id": "str",              # one per `bench` invocation
    "run_status": "str",          # done | error | crashed | unavailable
    "error": "str",
    "steps": "int", "failures": "int", "fallbacks": "int", "saturated_steps": "int",
    "pos_rmse": "float", "pos_me": "float", "yaw_rmse": "float", "yaw_me": "float",
    "solve_time_ms_first": "float", "solve_time_ms_median": "float", "solve_time_ms_p95": "float",
    "solve_time_ms_p99": "float", "solve_time_ms_max": "float",
    "gp_refit_ms_median": "float", "gp_refit_ms_max": "float",
    "cycle_ms_median": "float", "cycle_ms_p99": "float", "cycle_ms_max": "float",   # step + refit, k >= 1
    "deadline_miss_rate": "float",   # step + refit > dt
    "deadline_ms": "float", "miss_rate_at_deadline": "float",
    "split_linearize_ms": "float", "split_qp_build_ms": "float", "split_qp_solve_ms": "float",
    "split_nlp_solve_ms": "float", "split_other_ms": "float",     # per-step medians inside the backend
    "statuses": "str",               # canonical JSON {status: count}
    "iterations_median": "float",
    "setup_s": "float",
    "timed": "bool",                 # run in a fresh spawned child confined to `cores` CPUs
    "cores": "int", "affinity": "str", "threads": "str",
    "config_hash": "str", "problem_hash": "str", "preset_hash": "str",
    "git_commit": "str", "git_dirty": "bool",
    "host": "str", "worker": "str",
    "started_at": "str", "finished_at": "str", "wall_s": "float",
    "cpu_s": "float",                # CPU time (user + sys) of the cell's process; wall_s >> cpu_s: contended
    "run_file": "str",               # runs/<slug>.json, relative to the store
    # ---- appended (still schema v1; a store written before these has none of them: readers get None) ----
    "compiled": "bool",              # hot path = generated C from a shared library (Backend.compile_info); empty for pid
    "compile_cache": "str",          # hit | miss | empty (not compiled)
    "compile_s": "float",            # code generation + C compiler time inside setup_s [s] (0 on a hit)
    "compile_reason": "str",         # why not compiled (MPCBENCH_COMPILE=never, no C compiler, no compiled path)
    "compile_cache_dir": "str",      # the compile cache the cell used (the suite's private one or the shared one)
    "setup_warm_s": "float",         # a second set-up of the same controller after the run, cache warm [s]
    "split_prepare_ms": "float", "split_feedback_ms": "float",   # RTI: preparation / feedback (x_k known -> u_k)
    "feedback_ms_p99": "float",      # p99 over k >= 1 of the feedback phase
    "peer_solve_ms_median": "float",  # acados peer: median of acados' own time_tot
    "peer_step_ms_median": "float",   # acados peer: median of the worker-side whole step (time_tot + Python), pipe not counted
    "peer_step_ms_p99": "float",
    # ---- v3: gp model (the fitted GP a cell used, `model.gp_record.summary`; empty for non-GP controllers
    # and in rows written before these columns) ----
    "gp_model_sha256": "str",        # model checksum: SHA-256 of hyperparameters, support set and alpha
    "gp_data_sha256": "str",         # SHA-256 of the training samples (same data -> the fit must be the same)
    "gp_hyper": "str",               # canonical JSON {lengthscales, sf2, sn2} per output (output units)
    "gp_lml": "float",               # log marginal likelihood summed over the outputs [nats]
    "gp_fit_warnings": "str",        # the fit's warnings joined by "; " (empty: none)
    "gp_fit_cache": "str",           # hit | miss | off | pinned: where the fit came from
}
# the columns appended to RUN_COLUMNS after stores were first written (`store.Store.check_header` adds them)
APPENDED_RUN_COLUMNS = ("compiled", "compile_cache", "compile_s", "compile_reason", "compile_cache_dir", "setup_warm_s",
                        "split_prepare_ms", "split_feedback_ms", "feedback_ms_p99", "peer_solve_ms_median",
                        "peer_step_ms_median", "peer_step_ms_p99", "gp_model_sha256", "gp_data_sha256", "gp_hyper",
                        "gp_lml", "gp_fit_warnings", "gp_fit_cache")

CROSSCHECK_COLUMNS: dict[str, str] = {
    "schema_version": "int", "suite": "str", "problem": "str", "controller": "str", "support_size": "int",
    "gp_seed": "int", "overrides": "str", "preset": "str", "reference": "str",
    "verdict": "str",                # pass | fail | skipped | reference | reported (RTI per-step |du0|, no verdict)
    "reason": "str",                 # why it failed or was skipped
    "max_du0_N": "float", "max_defect": "float", "max_bound_violation": "float",
    "closed_loop_pos_rmse": "float", "reference_pos_rmse": "float",
    "config_hash": "str", "run_id": "str", "record_file": "str",
}
CROSSCHECK_KEY = ("suite", "problem", "controller", "support_size", "gp_seed", "overrides", "preset")


def canonical_json(obj) -> str:
    """Deterministic JSON (sorted keys, no spaces) for hashing and for CSV cells."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)


def short_hash(obj, n: int = 12) -> str:
    return hashlib.sha256(canonical_json(obj).encode()).hexdigest()[:n]


def cell_slug(row: dict) -> str:
    """File stem of a cell's records, from its key: readable and unique."""
    ov = row.get("overrides") or "{}"
    parts = [row["problem"], row["controller"], row.get("solver") or "none",
             f"M{row['support_size']}" if row.get("support_size") not in (None, "") else "M-",
             f"g{row.get('gp_seed', 0)}", f"n{row.get('noise_seed', 0)}",
             "o" + (short_hash(json.loads(ov), 8) if ov != "{}" else "-"), f"r{row.get('repeat', 0)}"]
    return "__".join(str(p) for p in parts)


def _convert(value: str, kind: str):
    if value == "" or value is None:
        return None
    if kind == "int":
        return int(float(value))
    if kind == "float":
        return float(value)
    if kind == "bool":
        return value.strip().lower() in ("1", "true", "yes")
    return value


def format_value(value) -> str:
    """A value as written into a CSV cell (None -> empty, floats with full precision)."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if value == value else ""
    return str(value)


def read_table(path, columns: dict[str, str]) -> list[dict]:
    """Rows of a store CSV with typed values; unknown columns kept as strings; a torn last line is skipped."""
    path = Path(path)
    if not path.is_file():
        return []
    with open(path, newline="", encoding="utf-8") as fh:
        text = fh.read()
    if text and not text.endswith("\n"):      # a torn final line (killed mid-write): ignore it
        text = text[: text.rfind("\n") + 1]
    rows = []
    reader = csv.DictReader(text.splitlines())
    for raw in reader:
        if None in raw or any(v is None for v in raw.values()):
            continue
        rows.append({k: _convert(v, columns.get(k, "str")) for k, v in raw.items()})
    return rows


def latest(rows: list[dict], key=KEY) -> list[dict]:
    """The last row per key (a re-run supersedes), in first-seen key order."""
    out: dict[tuple, dict] = {}
    for r in rows:
        out[tuple(r.get(k) for k in key)] = r
    return list(out.values())
