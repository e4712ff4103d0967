"""The requirements a candidate is held to: its requirement table (every bound against the worst cell), one
requirement's line (`requirement_text`), and the first criterion a candidate fails (`_first_failure`)."""

from __future__ import annotations

import math

from mpcbench.control.metric_registry import BY_NAME
from mpcbench.harness.select.candidates import _cell, _cell_label
from mpcbench.harness.store import schema
from mpcbench.spec.names import GP_CONTROLLERS


def requirement_text(e: dict) -> str:
    """One requirement's line: the bound, and the worst cell (with by how much it is over)."""
    u = "" if e["unit"] == "1" else e["unit"]  # a share: no unit
    head = f"{e['metric']} <= {e['bound']:.4g}{' ' + u if u else ''} ({e['source']})"
    if e["worst"] is None:
        return f"{head}: not recorded on {e['where']}"
    if not e["broken"]:
        return f"{head}: met (worst {e['worst']:.4g}{' ' + u if u else ''} on {e['where']})"
    pct = f", {100 * e['over'] / e['bound']:.0f} % over" if e["bound"] > 0 else ""
    return (
        f"{head}: {e['worst']:.4g}{' ' + u if u else ''} on {e['where']}, {e['over']:.4g}{' ' + u if u else ''} over{pct} "
        f"({e['broken']} of {e['cells']} cells)"
    )


def _evidence(v) -> bool:
    """A timing value that can stand as deadline evidence: a finite number >= 0 [ms]."""
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0


def _requirement_table(cells: dict, reqs: dict) -> list[dict]:
    """Per requirement (in registry order): the bound, the worst cell's value and where, how many cells
    break it (a cell whose value is not recorded breaks it)."""
    order = list(BY_NAME)
    out: dict = {}
    for cell in sorted(cells, key=lambda k: tuple((v is None, v) for v in k)):
        r = cells[cell]
        for m, bound, src in reqs.get(cell[0], []):
            v = BY_NAME[m].value(r)
            e = out.setdefault(
                m,
                {"metric": m, "unit": BY_NAME[m].unit, "bound": bound, "source": src, "worst": None, "where": None,
                 "broken": 0, "cells": 0, "_rank": None},
            )  # fmt: skip
            e["cells"] += 1
            bad = v is None or v > bound
            e["broken"] += bad
            over = math.inf if v is None else v - bound
            if e["_rank"] is None or over > e["_rank"]:
                e.update(worst=v, where=_cell_label(_cell(r, True)), _rank=over, bound=bound, source=src)
    for e in out.values():  # how far the worst cell is over the bound (None: not recorded); JSON-safe
        r = e.pop("_rank")
        e["over"] = None if r is None or math.isinf(r) else r
    return [out[m] for m in sorted(out, key=order.index)]


def _first_failure(
    cfg,
    cells: dict,
    need: list,
    xci: dict,
    deadline: float,
    unreadable: int = 0,
    limits: dict | None = None,
    pooled: dict | None = None,
    requirements: list | None = None,
) -> tuple[str, str]:
    """(criterion, reason) of the first failed criterion, '' when feasible. Criteria in the order of the rule."""
    n = len(need)
    missing = [c for c in need if c not in cells]
    if missing:
        return "missing cell", (
            f"not measured on {_cell_label(missing[0])}"
            + (f" (and {len(missing) - 1} more of {n} cells)" if len(missing) > 1 else "")
            + (f", or in one of the {unreadable} damaged row(s) whose key is unreadable" if unreadable else "")
        )
    rows = [cells[c] for c in need]
    bad = [r for r in rows if r.run_status != "done"]
    if bad:
        r = bad[0]
        err = f": {r.error}" if r.error else ""
        return "run_status", (
            f"run_status {r.run_status} on {_cell_label(_cell(r, True))}{err}"
            + (f" ({len(bad)} of {n} cells)" if len(bad) > 1 else "")
        )
    bad = [r for r in rows if (r.failures or 0) > 0 or r.failures is None]
    if bad:
        r = bad[0]
        return "failures", (
            f"{r.failures} failed solve(s) on {_cell_label(_cell(r, True))}"
            + (f" ({len(bad)} of {n} cells have failures)" if len(bad) > 1 else "")
        )
    c, s, m, ov = cfg[:4]
    for r in rows:
        for x in xci.get((r.problem, r.condition or "ideal", c, m, ov, s), []):
            if x.gp_seed not in (None, r.gp_seed) and c in GP_CONTROLLERS:
                continue
            if x.verdict in ("fail", "damaged"):
                return "cross-check", (
                    f"cross-check failed on {r.problem} against {x.reference or '?'}: "
                    f"{x.reason or 'no reason recorded'}"
                )
    realtime = len(cfg) > 4  # the latency acts in the closed loop: this machine's p99 is not the criterion
    pc = pooled or {}
    if not realtime and pc.get("n") and not pc.get("missing_files"):
        up = pc.get("p99_upper")
        val, which = (
            (up, "the 95 % order-statistic upper bound of the pooled p99")
            if up is not None
            else (pc["p99"], "the pooled p99 (too few steps for a 95 % bound)")
        )
        if val > deadline:
            return "deadline", (
                f"{which} {val:.3f} ms > deadline {deadline:g} ms (pooled p99 {pc['p99']:.3f} ms over "
                f"{pc['n']} steps of {n} cells)"
            )
    trows = schema.timing_rows(rows) or rows  # deadline evidence: the timed rows (role timing or both)
    bad = (
        []
        if realtime or (pc.get("n") and not pc.get("missing_files"))
        else [r for r in trows if not _evidence(r.cycle_ms_p99) or r.cycle_ms_p99 > deadline]
    )
    if bad:
        r = max(bad, key=lambda r: math.inf if not _evidence(r.cycle_ms_p99) else r.cycle_ms_p99)
        if r.cycle_ms_p99 is None:
            return "deadline", f"no cycle_ms_p99 recorded on {_cell_label(_cell(r, True))}"
        if not _evidence(r.cycle_ms_p99):
            return "deadline", (
                f"cycle_ms_p99 {r.cycle_ms_p99!r} on {_cell_label(_cell(r, True))} is not a finite "
                "time >= 0: no deadline evidence"
            )
        return "deadline", (
            f"cycle_ms_p99 {r.cycle_ms_p99:.3f} ms > deadline {deadline:g} ms on "
            f"{_cell_label(_cell(r, True))} ({len(bad)} of {len(trows)} timed cells over)"
        )
    broken = [e for e in (requirements or []) if e["broken"]]
    if broken:
        return "requirement", requirement_text(broken[0])
    for key, col, what in (
        ("max_miss_streak", "miss_streak_max", "miss"),
        ("max_failure_streak", "failure_streak_max", "failure"),
    ):
        lim = (limits or {}).get(key)
        if lim is None:
            continue
        over = [r for r in rows if getattr(r, col) is None or getattr(r, col) > lim]
        if over:
            r = max(over, key=lambda r: math.inf if getattr(r, col) is None else getattr(r, col))
            return "streak", (
                f"{what} streak {getattr(r, col) if getattr(r, col) is not None else 'not recorded'} > "
                f"[select] {key} = {lim} on {_cell_label(_cell(r, True))} ({len(over)} of {n} cells)"
            )
    return "", ""
