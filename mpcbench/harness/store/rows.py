"""Typed rows and keys of a store's tables: `RunRow` (one row of runs.csv), `CrosscheckRow` (one row
of crosscheck.csv), and their keys `RunKey` (`schema.KEY`) and `CrosscheckKey` (`schema.CROSSCHECK_KEY`).

The reader (`store.check.read_table`, `store.reader.load_store`) turns every typed, validated and
migrated row into one of these records once; select, report and compare read attributes
(``row.pos_rmse``). The column tables of `mpcbench.harness.store.schema` (`RUN_COLUMNS`,
`CROSSCHECK_COLUMNS`, `KEY`, `CROSSCHECK_KEY`) are the one definition: the field blocks below are
generated from them by ``python tools/gen_rows.py`` (written out, so a type checker and a reader see
them; the tables' order and types, ``None`` for an empty cell, the schema's comment on each), and
``tests/harness/test_store.py::test_typed_rows_match_the_column_tables`` fails when a block is stale
(a row with a column the record lacks is also refused on read, `TypeError`).
What each column means and its unit: the comments of `schema.RUN_COLUMNS`.

A row is frozen; `replace` makes a changed copy, `as_dict` the plain column -> value dict the writer
takes. A row is also a read-only mapping (``row["x"]``, ``row.get("x")``, ``dict(row)``): a migration
aid for the callers that still read columns by name (the runner, the store maintenance, tests);
select, report and compare read attributes.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, fields, replace
from typing import Any, NamedTuple, TypeVar

from mpcbench.harness.store import schema

R = TypeVar("R", bound="_Row")


class RunKey(NamedTuple):
    """The key of a runs.csv row (`schema.KEY`, same order): the last row per key wins (`schema.latest`).
    A tuple, equal to the plain tuple of the same values."""

    # <generated: RunKey>  (python tools/gen_rows.py writes this block from the schema)
    suite: str | None
    problem: str | None
    condition: str | None  # operating condition id (conditions/<id>.toml); rows written before it: "ideal"
    controller: str | None
    solver: str | None  # preset name; empty for pid
    support_size: int | None  # M (online: offline + window); empty for non-GP controllers
    gp_seed: int | None
    noise_seed: int | None
    overrides: str | None  # canonical JSON object of problem-field overrides, "{}" when none
    rt_policy: str | None  # key: hold | shift | late | cut (real-time emulation); empty: ideal run (u_k at t_k)
    target_slowdown: float | None  # key: emulated target computer F (latency x F); empty for ideal runs
    repeat: int | None
    # </generated: RunKey>

    @classmethod
    def of(cls, columns: Mapping) -> RunKey:
        """The key of a row or of a column -> value mapping (`schema.KEY`; a missing column is a `KeyError`)."""
        return cls(*(columns[k] for k in schema.KEY))

    @classmethod
    def of_spec(cls, spec) -> RunKey:
        """The store key of a planned cell (a `records.CellSpec` or the planner's dict), typed as the reader
        returns it (empty -> None): a spec names the key's solver ``preset`` and its overrides ``overrides_json``."""
        s = spec if isinstance(spec, Mapping) else spec.to_dict()
        return cls.of(
            dict(
                s,
                condition=s.get("condition") or "ideal",
                solver=s["preset"] or None,
                overrides=s["overrides_json"],
                rt_policy=s.get("rt_policy") or None,
                target_slowdown=s.get("target_slowdown"),
            )
        )

    @property
    def cell(self) -> tuple:
        """The compared cell (`schema.CELL_KEY`): the key without suite and repeat."""
        return tuple(getattr(self, k) for k in schema.CELL_KEY)

    @property
    def pairing(self) -> tuple:
        """The cells a report pairs (`schema.PAIRING_KEY`): the key without preset and repeat."""
        return tuple(getattr(self, k) for k in schema.PAIRING_KEY)


class CrosscheckKey(NamedTuple):
    """The key of a crosscheck.csv row (`schema.CROSSCHECK_KEY`, same order)."""

    # <generated: CrosscheckKey>  (python tools/gen_rows.py writes this block from the schema)
    suite: str | None
    problem: str | None
    condition: str | None  # operating condition id; rows written before it: "ideal"
    controller: str | None
    support_size: int | None
    gp_seed: int | None
    overrides: str | None
    preset: str | None
    # </generated: CrosscheckKey>

    @classmethod
    def of(cls, columns: Mapping) -> CrosscheckKey:
        """The key of a row or of a column -> value mapping (`schema.CROSSCHECK_KEY`)."""
        return cls(*(columns[k] for k in schema.CROSSCHECK_KEY))

    @staticmethod
    def group_of_spec(spec) -> dict:
        """The group columns (`schema.CROSSCHECK_GROUP`) of a planned cross-check (a `records.CrosscheckSpec`
        or the planner's dict), named as the rows name them."""
        s = spec if isinstance(spec, Mapping) else spec.to_dict()
        cols = dict(s, condition=s.get("condition") or "ideal", overrides=s["overrides_json"])
        return {k: cols[k] for k in schema.CROSSCHECK_GROUP}

    @property
    def group(self) -> tuple:
        """The cross-check this row is one preset of (`schema.CROSSCHECK_GROUP`): the key without the preset."""
        return tuple(getattr(self, k) for k in schema.CROSSCHECK_GROUP)

    @property
    def cell(self) -> tuple:
        """The compared cross-check cell (`schema.CROSSCHECK_CELL_KEY`): the key without the suite."""
        return tuple(getattr(self, k) for k in schema.CROSSCHECK_CELL_KEY)


class _Row(Mapping):
    """The read-only mapping view and the constructors shared by `RunRow` and `CrosscheckRow`."""

    __slots__ = ()

    def __getitem__(self, name: str) -> Any:
        if name not in self._names():
            raise KeyError(name)
        return getattr(self, name)

    def __iter__(self) -> Iterator[str]:
        return iter(self._names())

    def __len__(self) -> int:
        return len(self._names())

    @classmethod
    def _names(cls) -> tuple:
        return tuple(f.name for f in fields(cls))  # type: ignore[arg-type]

    @classmethod
    def of(cls: type[R], row: Mapping) -> R:
        """The record of a typed row (a reader's dict, or a record); an unknown column is a `TypeError`."""
        if isinstance(row, cls):
            return row
        return cls(**row)

    def as_dict(self) -> dict:
        """column -> value (the writer's and the JSON's form)."""
        return {n: getattr(self, n) for n in self._names()}

    def replace(self: R, **changes) -> R:
        """A copy with ``changes`` applied."""
        return replace(self, **changes)  # type: ignore[type-var]


@dataclass(frozen=True, eq=False)
class RunRow(_Row):
    """One row of runs.csv (`schema.RUN_COLUMNS`, same order and types; None: an empty cell)."""

    # <generated: RunRow>  (python tools/gen_rows.py writes this block from the schema)
    schema_version: int | None = None
    suite: str | None = None
    problem: str | None = None
    controller: str | None = None
    solver: str | None = None  # preset name; empty for pid
    support_size: int | None = None  # M (online: offline + window); empty for non-GP controllers
    gp_seed: int | None = None
    noise_seed: int | None = None
    overrides: str | None = None  # canonical JSON object of problem-field overrides, "{}" when none
    repeat: int | None = None
    run_id: str | None = None  # one per `bench` invocation
    run_status: str | None = None  # done | error | crashed | unavailable
    error: str | None = None
    steps: int | None = None
    failures: int | None = None
    fallbacks: int | None = None
    saturated_steps: int | None = None
    pos_rmse: float | None = None
    pos_me: float | None = None
    yaw_rmse: float | None = None
    yaw_me: float | None = None
    solve_time_ms_first: float | None = None
    solve_time_ms_median: float | None = None
    solve_time_ms_p95: float | None = None
    solve_time_ms_p99: float | None = None
    solve_time_ms_max: float | None = None
    gp_refit_ms_median: float | None = None
    gp_refit_ms_max: float | None = None
    cycle_ms_median: float | None = None
    cycle_ms_p99: float | None = None
    cycle_ms_max: float | None = None  # step + refit, k >= 1
    deadline_miss_rate: float | None = None  # step + refit > dt
    deadline_ms: float | None = None
    miss_rate_at_deadline: float | None = None
    split_linearize_ms: float | None = None
    split_qp_build_ms: float | None = None
    split_qp_solve_ms: float | None = None
    split_nlp_solve_ms: float | None = None
    split_other_ms: float | None = None  # per-step medians inside the backend
    statuses: str | None = None  # canonical JSON {status: count}
    iterations_median: float | None = None
    setup_s: float | None = None
    timed: bool | None = None  # run in a fresh spawned child confined to `cores` CPUs
    cores: int | None = None
    affinity: str | None = None
    threads: str | None = None
    config_hash: str | None = None
    problem_hash: str | None = None
    preset_hash: str | None = None
    git_commit: str | None = None
    git_dirty: bool | None = None
    host: str | None = None
    worker: str | None = None
    started_at: str | None = None
    finished_at: str | None = None
    wall_s: float | None = None
    cpu_s: float | None = None  # CPU time (user + sys) of the cell's process; wall_s >> cpu_s: contended
    run_file: str | None = None  # runs/<slug>.json, relative to the store
    compiled: bool | None = None  # hot path = generated C from a shared library (Backend.compile_info); empty for pid
    compile_cache: str | None = None  # hit | miss | empty (not compiled)
    compile_s: float | None = None  # code generation + C compiler time inside setup_s [s] (0 on a hit)
    compile_reason: str | None = None  # why not compiled (MPCBENCH_COMPILE=never, no C compiler, no compiled path)
    compile_cache_dir: str | None = None  # the compile cache the cell used (the suite's private one or the shared one)
    setup_warm_s: float | None = None  # a second set-up of the same controller after the run, cache warm [s]
    split_prepare_ms: float | None = None
    split_feedback_ms: float | None = None  # RTI: preparation / feedback (x_k known -> u_k)
    feedback_ms_p99: float | None = None  # p99 over k >= 1 of the feedback phase
    peer_solve_ms_median: float | None = None  # acados peer: median of acados' own time_tot
    # acados peer: median of the worker-side whole step (time_tot + Python), pipe not counted
    peer_step_ms_median: float | None = None
    peer_step_ms_p99: float | None = None
    # hash of mpcbench/**/*.py that measured the row (`fingerprint`); empty: unknown
    code_fingerprint: str | None = None
    rt_policy: str | None = None  # key: hold | shift | late | cut (real-time emulation); empty: ideal run (u_k at t_k)
    target_slowdown: float | None = None  # key: emulated target computer F (latency x F); empty for ideal runs
    rt_latency: str | None = None  # measured | replay:<run file>; empty for ideal runs
    timing_dependent: bool | None = None  # the trajectory depends on this machine's timing (real-time rows)
    latency_ms_p99: float | None = None  # real-time rows: p99 of the emulated latency (GP update + step, x F) [ms]
    cut_steps: int | None = None  # policy cut: solves stopped by the time limit
    misses: int | None = None  # control periods whose input was not ready by deadline_ms (ideal rows: measured)
    miss_streak_max: int | None = None  # longest run of consecutive misses [steps]
    failure_streak_max: int | None = None  # longest run of consecutive failed or fallback steps [steps]
    # steps from a streak's start until pos error < pre-streak mean + 1 cm; empty: never
    recovery_steps_max: int | None = None
    load_avg: float | None = None  # 1-minute load average at the cell's start
    cpu_steal: float | None = None  # share of CPU time stolen by the hypervisor during the cell (/proc/stat)
    # calibration probe (`mpcbench calibrate`'s workload, min of 3) before the cell [ms]
    calib_before_ms: float | None = None
    calib_after_ms: float | None = None  # the same after the cell [ms]
    calib_ref_ms: float | None = None  # the store's reference value (machine.json calibration) [ms]
    busy: bool | None = None  # outside the quiet band (util.busy BUSY_*): timing not trusted
    busy_reason: str | None = None  # which band was exceeded, by how much
    condition: str | None = None  # operating condition id (conditions/<id>.toml); rows written before it: "ideal"
    # RMS over steps and thrusters of the applied thrust [N] (control effort); old rows: empty
    thrust_rms_N: float | None = None
    gp_model_sha256: str | None = None  # model checksum: SHA-256 of hyperparameters, support set and alpha
    gp_data_sha256: str | None = None  # SHA-256 of the training samples (same data -> the fit must be the same)
    gp_hyper: str | None = None  # canonical JSON {lengthscales, sf2, sn2} per output (output units)
    gp_lml: float | None = None  # log marginal likelihood summed over the outputs [nats]
    gp_fit_warnings: str | None = None  # the fit's warnings joined by "; " (empty: none)
    gp_fit_cache: str | None = None  # hit | miss | off | pinned: where the fit came from
    role: str | None = None  # accuracy | timing | both: which evidence the row is (`accuracy_rows`, `timing_rows`)
    # </generated: RunRow>

    @property
    def key(self) -> RunKey:
        """The row's store key (`schema.KEY`)."""
        return RunKey.of(self)


@dataclass(frozen=True, eq=False)
class CrosscheckRow(_Row):
    """One row of crosscheck.csv (`schema.CROSSCHECK_COLUMNS`, same order and types; None: an empty cell)."""

    # <generated: CrosscheckRow>  (python tools/gen_rows.py writes this block from the schema)
    schema_version: int | None = None
    suite: str | None = None
    problem: str | None = None
    controller: str | None = None
    support_size: int | None = None
    gp_seed: int | None = None
    overrides: str | None = None
    preset: str | None = None
    reference: str | None = None
    verdict: str | None = None  # pass | fail | skipped | reference | reported (RTI per-step |du0|, no verdict)
    reason: str | None = None  # why it failed or was skipped
    max_du0_N: float | None = None
    max_defect: float | None = None
    max_bound_violation: float | None = None
    closed_loop_pos_rmse: float | None = None
    reference_pos_rmse: float | None = None
    config_hash: str | None = None
    run_id: str | None = None
    record_file: str | None = None
    code_fingerprint: str | None = None  # hash of mpcbench/**/*.py that computed the verdict; empty: unknown
    condition: str | None = None  # operating condition id; rows written before it: "ideal"
    # </generated: CrosscheckRow>

    @property
    def key(self) -> CrosscheckKey:
        """The row's key (`schema.CROSSCHECK_KEY`)."""
        return CrosscheckKey.of(self)


ROW_TYPES: dict[str, type[_Row]] = {"runs": RunRow, "crosscheck": CrosscheckRow}
