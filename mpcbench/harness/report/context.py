"""The data every report section shares: `Ctx` (the store plus what several sections need, computed
once), the deadline ladder and the Markdown formatting helpers."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np

from mpcbench.control.metric_registry import TRACKING
from mpcbench.errors import UserError
from mpcbench.harness.store import schema
from mpcbench.harness.select.selection import (
    REFERENCE_CONTROLLERS,
    config_of,
    config_sort_key,
    default_deadline,
    select,
)
from mpcbench.harness.store.reader import Store, problem_settings


LADDER_MS = (50.0, 25.0, 10.0, 5.0, 2.0, 1.0)
CLEAN_DEADLINE = 1e12  # [ms] "no deadline": feasibility on every other criterion
METRICS = TRACKING  # the paper's four tracking metrics (`control.metric_registry`)


# ---- formatting -----------------------------------------------------------------------------------
def fmt_num(v, fmt=".4f") -> str:
    """v formatted with fmt; "-" for None, nan and inf."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return format(v, fmt)


def titled_table(title: str, header: list[str], rows: list[list]) -> list[str]:
    """A Markdown table under its one-line title (so diffs anchor); cells are str()-ed, "|" escaped."""
    out = [title, "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c).replace("|", "\\|") for c in r) + " |" for r in rows]
    return out + [""]


def dash(v) -> str:
    """str(v), "-" for None."""
    return "-" if v is None else str(v)


def ov_text(ov: str) -> str:
    """An overrides JSON for a table cell ("" for none)."""
    return "" if ov in ("{}", "", None) else ov


def by_config(rows) -> list[tuple[tuple, list[dict]]]:
    """[(configuration, its rows)] in configuration order (`config_sort_key`), rows in their order."""
    groups: dict = {}
    for r in rows:
        groups.setdefault(config_of(r), []).append(r)
    return [(cfg, groups[cfg]) for cfg in sorted(groups, key=config_sort_key)]


def mean_of(v):
    """Mean of the non-None values (None when there are none)."""
    v = [x for x in v if x is not None]
    return sum(v) / len(v) if v else None


def median_of(v):
    """Median of the non-None values (None when there are none)."""
    v = [x for x in v if x is not None]
    return float(np.median(v)) if v else None


# ---- the data every section shares ----------------------------------------------------------------------
class Ctx:
    """The store plus what several sections need (computed once)."""

    def __init__(self, store: Store):
        self.store = store
        ordered = sorted(store.runs, key=lambda r: tuple((v is None, v) for v in r.key))
        self.rows = [r for r in ordered if not r.rt_policy]  # ideal runs: every section but real-time
        self.rt_rows = [r for r in ordered if r.rt_policy]  # real-time emulation rows
        self.all_rows = ordered
        self.done = [r for r in self.rows if r.run_status == "done"]
        self.problems = sorted({r.problem for r in self.rows})
        self.configs = sorted({config_of(r) for r in self.rows}, key=config_sort_key)
        try:
            self.deadline, self.deadline_source = default_deadline(store)
        except UserError:  # no suite deadline and no dt: the report still renders
            self.deadline, self.deadline_source = None, "unknown (no suite deadline, no dt in the run JSONs)"
        self.dt_ms = {}
        for r in self.rows:
            if r.problem not in self.dt_ms:
                js = store.run_json(r) or {}
                dt = problem_settings(js).get("dt")
                if isinstance(dt, (int, float)):
                    self.dt_ms[r.problem] = 1e3 * dt
        budgets = sorted({r.cores for r in self.rows if r.cores is not None})
        suite_cores = ((store.suite or {}).get("machine") or {}).get("cores")
        # one core budget per comparison: with several in the store, the suite's (else the commonest) decides
        self.cores = None
        if len(budgets) > 1:
            common = Counter(r.cores for r in self.rows if r.cores is not None)
            self.cores = (
                suite_cores if suite_cores in budgets else sorted(common.items(), key=lambda kv: (-kv[1], kv[0]))[0][0]
            )
        self.clean = (
            self.select(CLEAN_DEADLINE) if any(r.controller not in REFERENCE_CONTROLLERS for r in self.rows) else None
        )
        self._steps: dict = {}
        self.missing_steps = 0

    def select(self, deadline_ms: float):
        """`mpcbench select`'s rule at this deadline, on the report's core budget (computed once per deadline)."""
        memo = self.__dict__.setdefault("_selections", {})
        if deadline_ms not in memo:
            memo[deadline_ms] = select(self.store, deadline_ms, self.cores)
        return memo[deadline_ms]

    def cycles(self, row: dict):
        """Per-step cycle times [ms] (step_ms + gp_refit_ms) of one cell, k = 0..K-1; None without the CSV."""
        key = row.run_file or schema.cell_slug(row)
        if key not in self._steps:
            p = self.store.steps_csv(row)
            arr = None
            if p.is_file():
                import csv

                with open(p, newline="", encoding="utf-8") as fh:
                    rd = csv.DictReader(fh)
                    vals = []
                    for rec in rd:
                        try:
                            s = float(rec["step_ms"])
                        except (KeyError, TypeError, ValueError):
                            vals = None
                            break
                        g = rec.get("gp_refit_ms", rec.get("refit_ms")) or ""
                        vals.append(s + (float(g) if g not in ("", "nan") else 0.0))
                arr = np.asarray(vals, float) if vals else None
            if arr is None:
                self.missing_steps += 1
            self._steps[key] = arr
        return self._steps[key]
