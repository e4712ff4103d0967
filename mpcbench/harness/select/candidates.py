"""A configuration's evidence from the store's rows: its key and label (`config_of`, `config_label`), its cells, and
the `Candidate` built from its rows (`_summarise`)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field

from mpcbench.control.metric_registry import METRICS as REGISTRY
from mpcbench.harness.select import score as scoring
from mpcbench.harness.store import schema
from mpcbench.harness.store.rows import RunRow


# ---- candidates ------------------------------------------------------------------------------------
def config_of(row: RunRow) -> tuple:
    """(controller, solver, support_size, overrides): what a deployment names; a real-time row adds
    its overrun policy (a fifth element)."""
    cfg = (row.controller, row.solver or "", row.support_size, row.overrides or "{}")
    return cfg + (row.rt_policy,) if row.rt_policy else cfg


def config_label(cfg: tuple) -> str:
    c, s, m, ov = cfg[:4]
    text = f"{c} / {s or '-'} / M={m if m is not None else '-'}"
    return text + ("" if ov == "{}" else f" / {ov}") + (f" / policy {cfg[4]}" if len(cfg) > 4 else "")


def _cell(row: RunRow, gp: bool) -> tuple:
    return (
        row.problem,
        row.condition or "ideal",
        row.gp_seed if gp else None,
        row.noise_seed,
        row.repeat,
    )


def _cell_label(cell: tuple) -> str:
    p, cond, g, n, r = cell
    return f"{p} [{cond}] (gp_seed {'*' if g is None else g}, noise_seed {n}, repeat {r})"


@dataclass
class Candidate:
    config: tuple
    cells: dict  # cell -> row
    feasible: bool = False
    reason: str = ""  # first failed criterion (with where and by how much)
    criterion: str = ""
    score: float | None = None
    pos_rmse: dict = field(default_factory=dict)  # problem -> seed-and-repeat mean [m]
    metrics: dict = field(default_factory=dict)  # metric -> {condition: mean over problems, seeds, repeats}
    interval: tuple | None = None  # "best" rule: bootstrap 95 % interval of the score
    diff: float | None = None  # score - the pick's score
    diff_interval: tuple | None = None  # 95 % paired interval of that difference
    diff_method: str = ""
    requirements: list = field(default_factory=list)  # [{metric, bound, unit, source, worst, where, broken}]
    effort: dict = field(default_factory=dict)  # thrust_rms_N, saturated_share
    pooled: dict | None = None  # pooled cycle-time tail over the per-step files
    cycle_p99_max: float | None = None  # [ms] max over cells
    cycle_median_mean: float | None = None  # [ms] mean over cells
    spread_median: float | None = None  # [ms] max over (problem, seeds) of the range over repeats
    spread_p99: float | None = None
    repeats: int = 0
    busy_cells: int = 0  # cells flagged busy (timed on a loaded machine)
    miss_streak_max: int | None = None  # max over cells [steps]
    failure_streak_max: int | None = None

    @property
    def label(self) -> str:
        return config_label(self.config)

    @property
    def M(self):
        return self.config[2]

    def as_dict(self) -> dict:
        c, s, m, ov = self.config[:4]
        extra = {"rt_policy": self.config[4]} if len(self.config) > 4 else {}
        return {
            "controller": c,
            "solver": s,
            "support_size": m,
            "overrides": json.loads(ov),
            **extra,
            "busy_cells": self.busy_cells,
            "miss_streak_max": self.miss_streak_max,
            "failure_streak_max": self.failure_streak_max,
            "feasible": self.feasible,
            "criterion": self.criterion or None,
            "reason": self.reason or None,
            "score": self.score,
            "score_interval": list(self.interval) if self.interval else None,
            "score_difference_to_pick": self.diff,
            "score_difference_interval": list(self.diff_interval) if self.diff_interval else None,
            "score_difference_method": self.diff_method or None,
            "requirements": self.requirements,
            "pos_rmse": dict(sorted(self.pos_rmse.items())),
            "metrics": {m: dict(sorted(v.items())) for m, v in self.metrics.items()},
            **{k: v for k, v in self.effort.items()},
            "pooled_cycle_ms": self.pooled,
            "cycle_ms_p99_max": self.cycle_p99_max,
            "cycle_ms_median_mean": self.cycle_median_mean,
            "repeat_spread_ms": {"median": self.spread_median, "p99": self.spread_p99},
            "repeats": self.repeats,
            "cells": len(self.cells),
        }


def _summarise(c: Candidate) -> None:
    rows = list(c.cells.values())
    per_p: dict = {}
    for r in rows:
        if r.pos_rmse is not None:
            per_p.setdefault(r.problem, []).append(r.pos_rmse)
    c.pos_rmse = {p: sum(v) / len(v) for p, v in per_p.items()}
    for met in REGISTRY:
        if not (met.score or met.require):
            continue
        per_c: dict = {}
        for r in rows:
            v = met.value(r)
            if v is not None:
                per_c.setdefault(r.condition or "ideal", []).append(v)
        if per_c:
            c.metrics[met.name] = {k: sum(v) / len(v) for k, v in per_c.items()}
    c.effort = scoring.effort(c.cells)
    trows = schema.timing_rows(rows) or rows  # timing from the timed rows (the deadline check's definition)
    p99 = [r.cycle_ms_p99 for r in trows if r.cycle_ms_p99 is not None]
    med = [r.cycle_ms_median for r in trows if r.cycle_ms_median is not None]
    c.cycle_p99_max = max(p99) if p99 else None
    from mpcbench.util.busy import is_busy

    c.busy_cells = sum(1 for r in rows if is_busy(r))  # the one busy rule (util.busy)
    ms = [r.miss_streak_max for r in rows if r.miss_streak_max is not None]
    fs = [r.failure_streak_max for r in rows if r.failure_streak_max is not None]
    c.miss_streak_max = max(ms) if ms else None
    c.failure_streak_max = max(fs) if fs else None
    c.cycle_median_mean = sum(med) / len(med) if med else None
    groups: dict = {}
    for (p, cond, g, n, rep), r in c.cells.items():
        groups.setdefault((p, cond, g, n), []).append(r)
    c.repeats = max((len(v) for v in groups.values()), default=0)
    sm, sp = [], []
    for v in groups.values():
        v = schema.timing_rows(v) or v
        if len(v) > 1:
            a = [r.cycle_ms_median for r in v if r.cycle_ms_median is not None]
            b = [r.cycle_ms_p99 for r in v if r.cycle_ms_p99 is not None]
            if a:
                sm.append(max(a) - min(a))
            if b:
                sp.append(max(b) - min(b))
    c.spread_median = max(sm) if sm else None
    c.spread_p99 = max(sp) if sp else None
