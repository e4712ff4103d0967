"""Typed rows and keys of a store's tables: `RunRow` (one row of runs.csv), `CrosscheckRow` (one row
of crosscheck.csv), and their keys `RunKey` (`schema.KEY`) and `CrosscheckKey` (`schema.CROSSCHECK_KEY`).

The reader (`store.check.read_table`, `store.reader.load_store`) turns every typed, validated and
migrated row into one of these records once; select, report and compare read attributes
(``row.pos_rmse``). The column tables of `mpcbench.harness.store.schema` (`RUN_COLUMNS`,
`CROSSCHECK_COLUMNS`) are the contract: the fields below are written out (so a type checker and a
reader see them) in the tables' order, with the tables' types, ``None`` for an empty cell, and
``tests/harness/test_store.py::test_typed_rows_match_the_column_tables`` fails when a column is added to one
and not the other (a row with a column the record lacks is also refused on read, `TypeError`).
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

    suite: str | None
    problem: str | None
    condition: str | None
    controller: str | None
    solver: str | None  # preset name; None for pid
    support_size: int | None  # M; None for non-GP controllers
    gp_seed: int | None
    noise_seed: int | None
    overrides: str | None  # canonical JSON, "{}" when none
    rt_policy: str | None  # None: the ideal run
    target_slowdown: float | None
    repeat: int | None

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

    suite: str | None
    problem: str | None
    condition: str | None
    controller: str | None
    support_size: int | None
    gp_seed: int | None
    overrides: str | None
    preset: str | None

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

    schema_version: int | None = None
    suite: str | None = None
    problem: str | None = None
    controller: str | None = None
    solver: str | None = None
    support_size: int | None = None
    gp_seed: int | None = None
    noise_seed: int | None = None
    overrides: str | None = None
    repeat: int | None = None
    run_id: str | None = None
    run_status: str | None = None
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
    cycle_ms_max: float | None = None
    deadline_miss_rate: float | None = None
    deadline_ms: float | None = None
    miss_rate_at_deadline: float | None = None
    split_linearize_ms: float | None = None
    split_qp_build_ms: float | None = None
    split_qp_solve_ms: float | None = None
    split_nlp_solve_ms: float | None = None
    split_other_ms: float | None = None
    statuses: str | None = None
    iterations_median: float | None = None
    setup_s: float | None = None
    timed: bool | None = None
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
    cpu_s: float | None = None
    run_file: str | None = None
    compiled: bool | None = None
    compile_cache: str | None = None
    compile_s: float | None = None
    compile_reason: str | None = None
    compile_cache_dir: str | None = None
    setup_warm_s: float | None = None
    split_prepare_ms: float | None = None
    split_feedback_ms: float | None = None
    feedback_ms_p99: float | None = None
    peer_solve_ms_median: float | None = None
    peer_step_ms_median: float | None = None
    peer_step_ms_p99: float | None = None
    code_fingerprint: str | None = None
    rt_policy: str | None = None
    target_slowdown: float | None = None
    rt_latency: str | None = None
    timing_dependent: bool | None = None
    latency_ms_p99: float | None = None
    cut_steps: int | None = None
    misses: int | None = None
    miss_streak_max: int | None = None
    failure_streak_max: int | None = None
    recovery_steps_max: int | None = None
    load_avg: float | None = None
    cpu_steal: float | None = None
    calib_before_ms: float | None = None
    calib_after_ms: float | None = None
    calib_ref_ms: float | None = None
    busy: bool | None = None
    busy_reason: str | None = None
    condition: str | None = None
    thrust_rms_N: float | None = None
    gp_model_sha256: str | None = None
    gp_data_sha256: str | None = None
    gp_hyper: str | None = None
    gp_lml: float | None = None
    gp_fit_warnings: str | None = None
    gp_fit_cache: str | None = None
    role: str | None = None

    @property
    def key(self) -> RunKey:
        """The row's store key (`schema.KEY`)."""
        return RunKey.of(self)


@dataclass(frozen=True, eq=False)
class CrosscheckRow(_Row):
    """One row of crosscheck.csv (`schema.CROSSCHECK_COLUMNS`, same order and types; None: an empty cell)."""

    schema_version: int | None = None
    suite: str | None = None
    problem: str | None = None
    controller: str | None = None
    support_size: int | None = None
    gp_seed: int | None = None
    overrides: str | None = None
    preset: str | None = None
    reference: str | None = None
    verdict: str | None = None
    reason: str | None = None
    max_du0_N: float | None = None
    max_defect: float | None = None
    max_bound_violation: float | None = None
    closed_loop_pos_rmse: float | None = None
    reference_pos_rmse: float | None = None
    config_hash: str | None = None
    run_id: str | None = None
    record_file: str | None = None
    code_fingerprint: str | None = None
    condition: str | None = None

    @property
    def key(self) -> CrosscheckKey:
        """The row's key (`schema.CROSSCHECK_KEY`)."""
        return CrosscheckKey.of(self)


ROW_TYPES: dict[str, type[_Row]] = {"runs": RunRow, "crosscheck": CrosscheckRow}
