"""The store's contract: file layout, the columns of ``runs.csv`` and ``crosscheck.csv``.

Every report, selection and comparison is computed from these files alone. Readers use
`mpcbench.harness.store.check.read_table` (typed, validated and migrated rows) and `latest` (the
last row per key wins). Times in ms, RMSE in m (position) and rad (yaw), set-up in s.

Schema versions: the header of a CSV says which version wrote it (`RUN_COLUMNS_BY_VERSION`,
`CROSSCHECK_COLUMNS_BY_VERSION`); a store of an older version is migrated one step at a time
(`MIGRATIONS`), a newer one is refused. Every float column holds a finite value >= 0 (times, RMSE,
rates, counts) unless it is listed in `SIGNED_FLOAT_COLUMNS`.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Mapping
from typing import TypeVar

_M = TypeVar("_M", bound=Mapping)

SCHEMA_VERSION = 4  # the version this code writes (rows carry it in schema_version)

# ---- file layout inside a store directory (``--out``) -------------------------------------------
RUNS_CSV = "runs.csv"  # one row per finished cell (append-only; last row per key wins)
CROSSCHECK_CSV = "crosscheck.csv"  # one row per (problem, controller, M, gp_seed, overrides, preset)
RUNS_DIR = "runs"  # runs/<slug>.json (spec section 12 result) and runs/<slug>.csv (per step)
CROSSCHECK_DIR = "crosscheck"  # crosscheck/<slug>.json (full crosscheck record)
INPUTS_DIR = "inputs"  # inputs/problems/<id>.toml, inputs/solvers/<name>.toml, inputs/suite.toml
MACHINE_JSON = "machine.json"  # CPU model, cores, affinity, thread settings, versions, git commit + dirty
LOCK = ".lock"  # held by a running `bench`
REPORT_MD = "report.md"
FIGURES_DIR = "figures"
DEPLOYMENT_TOML = "deployment.toml"
TIMING_JSON = "timing.json"  # pytest-benchmark --benchmark-json output, rendered when present

# the store key of a runs.csv row: the last row per key wins (`latest`); `rows.RunKey` is its record.
# Every other key of a run is this one less some fields, derived below, never written again.
KEY = (
    "suite",
    "problem",
    "condition",
    "controller",
    "solver",
    "support_size",
    "gp_seed",
    "noise_seed",
    "overrides",
    "rt_policy",
    "target_slowdown",
    "repeat",
)
# a compared cell (`report.verdicts`, `mpcbench compare`): the key without the suite (stores of two suites
# compare) and the repeat (the repeats of a cell are its samples)
CELL_KEY = tuple(k for k in KEY if k not in ("suite", "repeat"))
# the cells a report pairs (`plan.expand.pairing_key`): the key without the preset and the repeat
PAIRING_KEY = tuple(k for k in KEY if k not in ("solver", "repeat"))

# column -> type ("str", "int", "float", "bool"); empty cell = None
RUN_COLUMNS: dict[str, str] = {
    "schema_version": "int",
    "suite": "str",
    "problem": "str",
    "controller": "str",
    "solver": "str",  # preset name; empty for pid
    "support_size": "int",  # M (online: offline + window); empty for non-GP controllers
    "gp_seed": "int",
    "noise_seed": "int",
    "overrides": "str",  # canonical JSON object of problem-field overrides, "{}" when none
    "repeat": "int",
    "run_id": "str",  # one per `bench` invocation
    "run_status": "str",  # done | error | crashed | unavailable
    "error": "str",
    "steps": "int",
    "failures": "int",
    "fallbacks": "int",
    "saturated_steps": "int",
    "pos_rmse": "float",
    "pos_me": "float",
    "yaw_rmse": "float",
    "yaw_me": "float",
    "solve_time_ms_first": "float",
    "solve_time_ms_median": "float",
    "solve_time_ms_p95": "float",
    "solve_time_ms_p99": "float",
    "solve_time_ms_max": "float",
    "gp_refit_ms_median": "float",
    "gp_refit_ms_max": "float",
    "cycle_ms_median": "float",
    "cycle_ms_p99": "float",
    "cycle_ms_max": "float",  # step + refit, k >= 1
    "deadline_miss_rate": "float",  # step + refit > dt
    "deadline_ms": "float",
    "miss_rate_at_deadline": "float",
    "split_linearize_ms": "float",
    "split_qp_build_ms": "float",
    "split_qp_solve_ms": "float",
    "split_nlp_solve_ms": "float",
    "split_other_ms": "float",  # per-step medians inside the backend
    "statuses": "str",  # canonical JSON {status: count}
    "iterations_median": "float",
    "setup_s": "float",
    "timed": "bool",  # run in a fresh spawned child confined to `cores` CPUs
    "cores": "int",
    "affinity": "str",
    "threads": "str",
    "config_hash": "str",
    "problem_hash": "str",
    "preset_hash": "str",
    "git_commit": "str",
    "git_dirty": "bool",
    "host": "str",
    "worker": "str",
    "started_at": "str",
    "finished_at": "str",
    "wall_s": "float",
    "cpu_s": "float",  # CPU time (user + sys) of the cell's process; wall_s >> cpu_s: contended
    "run_file": "str",  # runs/<slug>.json, relative to the store
    # ---- v2: compile, split and peer columns (a v1 row reads them as None) ----
    "compiled": "bool",  # hot path = generated C from a shared library (Backend.compile_info); empty for pid
    "compile_cache": "str",  # hit | miss | empty (not compiled)
    "compile_s": "float",  # code generation + C compiler time inside setup_s [s] (0 on a hit)
    "compile_reason": "str",  # why not compiled (MPCBENCH_COMPILE=never, no C compiler, no compiled path)
    "compile_cache_dir": "str",  # the compile cache the cell used (the suite's private one or the shared one)
    "setup_warm_s": "float",  # a second set-up of the same controller after the run, cache warm [s]
    "split_prepare_ms": "float",
    "split_feedback_ms": "float",  # RTI: preparation / feedback (x_k known -> u_k)
    "feedback_ms_p99": "float",  # p99 over k >= 1 of the feedback phase
    "peer_solve_ms_median": "float",  # acados peer: median of acados' own time_tot
    "peer_step_ms_median": "float",  # acados peer: median of the worker-side whole step (time_tot + Python), pipe not counted
    "peer_step_ms_p99": "float",
    # ---- v3: code fingerprint ----
    "code_fingerprint": "str",  # hash of mpcbench/**/*.py that measured the row (`fingerprint`); empty: unknown
    # ---- v3: realtime (a row written before these reads them as None: an ideal, unflagged run) ----
    "rt_policy": "str",  # key: hold | shift | late | cut (real-time emulation); empty: ideal run (u_k at t_k)
    "target_slowdown": "float",  # key: emulated target computer F (latency x F); empty for ideal runs
    "rt_latency": "str",  # measured | replay:<run file>; empty for ideal runs
    "timing_dependent": "bool",  # the trajectory depends on this machine's timing (real-time rows)
    "latency_ms_p99": "float",  # real-time rows: p99 of the emulated latency (GP update + step, x F) [ms]
    "cut_steps": "int",  # policy cut: solves stopped by the time limit
    "misses": "int",  # control periods whose input was not ready by deadline_ms (ideal rows: measured)
    "miss_streak_max": "int",  # longest run of consecutive misses [steps]
    "failure_streak_max": "int",  # longest run of consecutive failed or fallback steps [steps]
    "recovery_steps_max": "int",  # steps from a streak's start until pos error < pre-streak mean + 1 cm; empty: never
    # ---- v3: load (timed cells; empty for untimed cells and old rows) ----
    "load_avg": "float",  # 1-minute load average at the cell's start
    "cpu_steal": "float",  # share of CPU time stolen by the hypervisor during the cell (/proc/stat)
    "calib_before_ms": "float",  # calibration probe (`mpcbench calibrate`'s workload, min of 3) before the cell [ms]
    "calib_after_ms": "float",  # the same after the cell [ms]
    "calib_ref_ms": "float",  # the store's reference value (machine.json calibration) [ms]
    "busy": "bool",  # outside the quiet band (util.busy BUSY_*): timing not trusted
    "busy_reason": "str",  # which band was exceeded, by how much
    # ---- v3: conditions ----
    "condition": "str",  # operating condition id (conditions/<id>.toml); rows written before it: "ideal"
    "thrust_rms_N": "float",  # RMS over steps and thrusters of the applied thrust [N] (control effort); old rows: empty
    # ---- v3: gp model (the fitted GP a cell used, `model.gp_record.summary`; empty for non-GP controllers
    # and in rows written before these columns) ----
    "gp_model_sha256": "str",  # model checksum: SHA-256 of hyperparameters, support set and alpha
    "gp_data_sha256": "str",  # SHA-256 of the training samples (same data -> the fit must be the same)
    "gp_hyper": "str",  # canonical JSON {lengthscales, sf2, sn2} per output (output units)
    "gp_lml": "float",  # log marginal likelihood summed over the outputs [nats]
    "gp_fit_warnings": "str",  # the fit's warnings joined by "; " (empty: none)
    "gp_fit_cache": "str",  # hit | miss | off | pinned: where the fit came from
    # ---- v4: measurement role (`ROLES`; a row written before v4 reads as both if timed, else accuracy) ----
    "role": "str",  # accuracy | timing | both: which evidence the row is (`accuracy_rows`, `timing_rows`)
}

CROSSCHECK_COLUMNS: dict[str, str] = {
    "schema_version": "int",
    "suite": "str",
    "problem": "str",
    "controller": "str",
    "support_size": "int",
    "gp_seed": "int",
    "overrides": "str",
    "preset": "str",
    "reference": "str",
    "verdict": "str",  # pass | fail | skipped | reference | reported (RTI per-step |du0|, no verdict)
    "reason": "str",  # why it failed or was skipped
    "max_du0_N": "float",
    "max_defect": "float",
    "max_bound_violation": "float",
    "closed_loop_pos_rmse": "float",
    "reference_pos_rmse": "float",
    "config_hash": "str",
    "run_id": "str",
    "record_file": "str",
    # ---- v3: code fingerprint ----
    "code_fingerprint": "str",  # hash of mpcbench/**/*.py that computed the verdict; empty: unknown
    # ---- v3: conditions ----
    "condition": "str",  # operating condition id; rows written before it: "ideal"
}


# ---- schema versions: each version's columns, stated once (a version's list is a prefix of the next one's) ----
def _upto(columns, last: str) -> tuple:
    names = list(columns)
    return tuple(names[: names.index(last) + 1])


RUN_COLUMNS_BY_VERSION: dict[int, tuple] = {
    1: _upto(RUN_COLUMNS, "run_file"),  # the harness's first header
    2: _upto(RUN_COLUMNS, "peer_step_ms_p99"),  # + compile, split and peer columns
    3: _upto(RUN_COLUMNS, "gp_fit_cache"),  # + condition, real-time, fingerprint, load, GP model columns
    4: tuple(RUN_COLUMNS),  # + role
}
CROSSCHECK_COLUMNS_BY_VERSION: dict[int, tuple] = {
    1: _upto(CROSSCHECK_COLUMNS, "record_file"),
    2: _upto(CROSSCHECK_COLUMNS, "record_file"),
    3: tuple(CROSSCHECK_COLUMNS),
    4: tuple(CROSSCHECK_COLUMNS),  # unchanged
}
# the columns added to runs.csv by version 2 (a v1 store reads them as None)
APPENDED_RUN_COLUMNS = RUN_COLUMNS_BY_VERSION[2][len(RUN_COLUMNS_BY_VERSION[1]) :]

# v3 column -> the value a row written before version 3 reads as (one line per column; unlisted: None)
V3_RUN_DEFAULTS: dict[str, object] = {
    "condition": "ideal",  # every row before v3 ran under ideal conditions
    "code_fingerprint": None,  # not recorded before v3
}
V3_CROSSCHECK_DEFAULTS: dict[str, object] = {
    "condition": "ideal",
}
V4_ROLE_DEFAULT_TEXT = "'both' (timed rows) or 'accuracy' (untimed rows)"  # what `_v3_to_v4` writes
SIGNED_FLOAT_COLUMNS: frozenset = frozenset({"gp_lml"})  # float columns that may be negative (a log-likelihood)
RATE_COLUMNS = ("deadline_miss_rate", "miss_rate_at_deadline")  # fractions in [0, 1]


def _add_columns(row: dict, columns, defaults: dict) -> dict:
    for c in columns:
        if c not in row:
            row[c] = defaults.get(c)
    return row


def _v1_to_v2(row: dict, table: str) -> dict:
    """v1 -> v2: runs.csv gains the compile, split and peer columns (None: not measured then)."""
    if table == "runs":
        return _add_columns(row, RUN_COLUMNS_BY_VERSION[2][len(RUN_COLUMNS_BY_VERSION[1]) :], {})
    return _add_columns(row, CROSSCHECK_COLUMNS_BY_VERSION[2], {})


def _v2_to_v3(row: dict, table: str) -> dict:
    """v2 -> v3: this round's columns, at their documented old-row defaults (`V3_RUN_DEFAULTS`)."""
    if table == "runs":
        return _add_columns(row, RUN_COLUMNS_BY_VERSION[3][len(RUN_COLUMNS_BY_VERSION[2]) :], V3_RUN_DEFAULTS)
    return _add_columns(
        row, CROSSCHECK_COLUMNS_BY_VERSION[3][len(CROSSCHECK_COLUMNS_BY_VERSION[2]) :], V3_CROSSCHECK_DEFAULTS
    )


def _v3_to_v4(row: dict, table: str) -> dict:
    """v3 -> v4: runs.csv gains ``role``. A row written before v4 was measured once for both purposes
    when it was timed (``both``: a timed cell's closed loop is also its accuracy), else ``accuracy``."""
    if table == "runs":
        for c in RUN_COLUMNS_BY_VERSION[4][len(RUN_COLUMNS_BY_VERSION[3]) :]:
            row.setdefault(c, None)
        if row.get("role") is None:
            row["role"] = "both" if row.get("timed") or row.get("rt_policy") else "accuracy"
    return row


# version v -> the function that takes a row (typed dict) of version v to version v + 1
MIGRATIONS = {1: _v1_to_v2, 2: _v2_to_v3, 3: _v3_to_v4}


def migrate_row(row: dict, version: int, table: str = "runs") -> dict:
    """A typed row of ``version`` brought to `SCHEMA_VERSION` one step at a time (``table``: runs | crosscheck)."""
    for v in range(version, SCHEMA_VERSION):
        row = MIGRATIONS[v](row, table)
    return row


def migration_text(version: int, table: str = "runs") -> str:
    """What migrating a ``table`` of ``version`` to `SCHEMA_VERSION` adds, one clause per step."""
    by = RUN_COLUMNS_BY_VERSION if table == "runs" else CROSSCHECK_COLUMNS_BY_VERSION
    defaults = V3_RUN_DEFAULTS if table == "runs" else V3_CROSSCHECK_DEFAULTS
    steps = []
    for v in range(version, SCHEMA_VERSION):
        added = by[v + 1][len(by[v]) :]
        what = (
            ", ".join(
                f"{c} = {defaults[c]!r}"
                if v + 1 == 3 and defaults.get(c) is not None
                else f"{c} = {V4_ROLE_DEFAULT_TEXT}"
                if v + 1 == 4 and c == "role"
                else c
                for c in added
            )
            or "no column"
        )
        steps.append(f"v{v} -> v{v + 1} adds {what}" + (" (empty unless a default is shown)" if added else ""))
    return "; ".join(steps)


# ---- measurement roles (v4) ------------------------------------------------------------------------
# A closed loop's accuracy is deterministic given its seeds (no isolation needed); its timing needs
# isolation and repeats. `role` says which evidence a row is:
#   accuracy: an untimed closed loop (any seed pair, repeat 0; run concurrently): read its tracking
#             metrics, never its times;
#   timing:   a timed repeat (alone, confined to `cores` CPUs) whose accuracy duplicates another row:
#             read its times (its tracking metrics equal the accuracy row's and are not counted again);
#   both:     a timed row that is also the accuracy evidence of its seed pair (repeat 0 of the timed
#             seed pair, every timed row of a suite with roles = "joint", every real-time row: the
#             latency acts on the vehicle, so its trajectory is a timing measurement).
ROLES = ("accuracy", "timing", "both")
ACCURACY_ROLES = ("accuracy", "both")
TIMING_ROLES = ("timing", "both")


def role_of(row: dict) -> str:
    """The row's role; a row without one (a hand-made or pre-v4 row not migrated) is ``both`` if timed
    (or real-time), else ``accuracy`` (what `_v3_to_v4` writes)."""
    r = row.get("role")
    if r in ROLES:
        return r
    return "both" if row.get("timed") or row.get("rt_policy") else "accuracy"


def accuracy_rows(rows: list[dict]) -> list[dict]:
    """The rows whose tracking metrics are accuracy evidence (role accuracy or both): one per
    (configuration, condition, gp_seed, noise_seed) in a split store; in a joint store every repeat
    (the repeats of one seed pair have the same trajectory unless real-time)."""
    return [r for r in rows if role_of(r) in ACCURACY_ROLES]


def timing_rows(rows: list[dict]) -> list[dict]:
    """The rows whose times are deadline evidence (role timing or both, and timed: measured alone in a
    confined process); pooled per configuration over their repeats."""
    return [r for r in rows if role_of(r) in TIMING_ROLES and r.get("timed") is not False]


CROSSCHECK_KEY = ("suite", "problem", "condition", "controller", "support_size", "gp_seed", "overrides", "preset")
# one cross-check (`records.CrosscheckSpec.key`): every preset of it shares the key without the preset
CROSSCHECK_GROUP = tuple(k for k in CROSSCHECK_KEY if k != "preset")
# a compared cross-check cell: the key without the suite
CROSSCHECK_CELL_KEY = tuple(k for k in CROSSCHECK_KEY if k != "suite")


def canonical_json(obj) -> str:
    """Deterministic JSON (sorted keys, no spaces) for hashing and for CSV cells."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)


def short_hash(obj, n: int = 12) -> str:
    return hashlib.sha256(canonical_json(obj).encode()).hexdigest()[:n]


def cell_slug(row: dict) -> str:
    """File stem of a cell's records, from its key: readable and unique; every part a plain name
    (`util.io.plain_name`), so the stem never leaves runs/."""
    from mpcbench.util.io import plain_name

    ov = row.get("overrides") or "{}"
    parts = [
        plain_name(row["problem"]),
        plain_name(row.get("condition") or "ideal"),
        plain_name(row["controller"]),
        plain_name(row.get("solver") or "none"),
        f"M{row['support_size']}" if row.get("support_size") not in (None, "") else "M-",
        f"g{row.get('gp_seed', 0)}",
        f"n{row.get('noise_seed', 0)}",
        "o" + (short_hash(json.loads(ov), 8) if ov != "{}" else "-"),
    ]
    if row.get("rt_policy"):  # real-time rows only: an ideal row's slug is unchanged
        parts.append(f"rt{row['rt_policy']}-x{float(row.get('target_slowdown') or 1):g}")
    parts.append(f"r{row.get('repeat', 0)}")
    return "__".join(str(p) for p in parts)


def format_value(value) -> str:
    """A value as written into a CSV cell (None -> empty, floats with full precision)."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if value == value else ""
    return str(value)


def latest(rows: Iterable[_M], key=KEY) -> list[_M]:
    """The last row per key (a re-run supersedes), in first-seen key order."""
    out: dict[tuple, _M] = {}
    for r in rows:
        out[tuple(r.get(k) for k in key)] = r
    return list(out.values())
