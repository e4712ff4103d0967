"""The report's timing sections: cycle times per preset and M, where a step's time goes, the timing.json pointer."""

from __future__ import annotations

import numpy as np

from mpcbench.harness.report.context import (
    Ctx,
    by_config,
    dash,
    fmt_num,
    mean_of,
    median_of,
    titled_table,
)
from mpcbench.harness.store import schema


def _timing_rows(ctx: Ctx):
    """Per configuration: pooled cycle statistics [ms] and the per-repeat spread, over its timing rows
    (`schema.timing_rows`: role timing or both); a store without any (untimed) uses every row."""
    out = []
    for cfg, g in by_config(schema.timing_rows(ctx.done) or ctx.done):
        pooled, firsts, per_rep, fallback = [], [], {}, 0
        miss_dl = miss_dt = total = 0
        for r in g:
            cyc = ctx.cycles(r)
            if cyc is None or len(cyc) < 2:
                fallback += 1
                continue
            rest = cyc[1:]
            pooled.append(rest)
            firsts.append(float(cyc[0]))
            per_rep.setdefault(r.repeat, []).append(rest)
            total += len(rest)
            if ctx.deadline is not None:
                miss_dl += int(np.sum(rest > ctx.deadline))
            dt = ctx.dt_ms.get(r.problem)
            if dt is not None:
                miss_dt += int(np.sum(rest > dt))
        d = {"cfg": cfg, "cells": len(g), "from_rows": fallback}
        if pooled:
            a = np.concatenate(pooled)
            d.update(
                first=float(np.median(firsts)),
                median=float(np.median(a)),
                p95=float(np.percentile(a, 95)),
                p99=float(np.percentile(a, 99)),
                max=float(np.max(a)),
                miss_deadline=miss_dl / total if ctx.deadline is not None else None,
                miss_dt=miss_dt / total if ctx.dt_ms else None,
            )
            if len(per_rep) > 1:
                reps = [np.percentile(np.concatenate(v), 99) for _, v in sorted(per_rep.items())]
                meds = [np.median(np.concatenate(v)) for _, v in sorted(per_rep.items())]
                d["spread_p99"] = float(max(reps) - min(reps))
                d["spread_median"] = float(max(meds) - min(meds))
        else:  # no per-step tables: the rows' own summaries (not pooled)
            d.update(
                first=median_of([r.solve_time_ms_first for r in g]),
                median=median_of([r.cycle_ms_median for r in g]),
                p99=max((r.cycle_ms_p99 for r in g if r.cycle_ms_p99 is not None), default=None),
                max=max((r.cycle_ms_max for r in g if r.cycle_ms_max is not None), default=None),
                miss_deadline=mean_of([r.miss_rate_at_deadline for r in g]),
                miss_dt=mean_of([r.deadline_miss_rate for r in g]),
            )
        for k in (
            "setup_s",
            "gp_refit_ms_median",
            "split_linearize_ms",
            "split_qp_build_ms",
            "split_qp_solve_ms",
            "split_nlp_solve_ms",
            "split_other_ms",
            "split_prepare_ms",
            "split_feedback_ms",
        ):
            d[k] = median_of([getattr(r, k) if getattr(r, k) is not None else _from_json(ctx, r, k) for r in g])
        d["feedback_ms_p99"] = median_of([r.feedback_ms_p99 for r in g])
        d["peer_solve_ms"] = median_of([r.peer_solve_ms_median for r in g])  # acados: its own time_tot
        d["peer_step_ms"] = median_of([r.peer_step_ms_median for r in g])  # acados: worker-side step
        d["compiled"] = compiled_text(g)
        out.append(d)
    return out


def compiled_text(rows) -> str:
    """The `compiled` column of a configuration's rows: yes | no | "k of n" | "-" (pid, or a store from before it)."""
    vals = [r.compiled for r in rows if r.compiled is not None]
    if not vals:
        return "-"
    n = sum(1 for v in vals if v)
    return "yes" if n == len(vals) else "no" if n == 0 else f"{n} of {len(vals)}"


def _from_json(ctx: Ctx, row: dict, col: str):
    """A per-step median the row lacks, from the cell's run JSON (time_split_ms / gp_refit_ms) [ms]."""
    js = ctx.store.run_json(row) or {}
    if col == "gp_refit_ms_median":
        return (js.get("gp_refit_ms") or {}).get("median")
    if col.startswith("split_"):
        return ((js.get("time_split_ms") or {}).get(col[len("split_") : -len("_ms")]) or {}).get("median")
    return None


def section_timing(ctx: Ctx) -> list[str]:
    trs = _timing_rows(ctx)
    return _cycle_table(ctx, trs) + _split_table(trs)


def _cycle_table(ctx: Ctx, trs: list[dict]) -> list[str]:
    """The section's heading and the cycle time per preset and M (a peer's pipe-inclusive times noted)."""
    dl = fmt_num(ctx.deadline, "g")
    rows, peer_notes = [], []
    for d in trs:
        c, s, m, ov = d["cfg"]
        if d.get("peer_solve_ms") is not None:  # a peer (acados): its step includes the pipe to its worker
            peer_notes.append(
                f"`{s}` at M = {dash(m)}: acados time_tot {fmt_num(d['peer_solve_ms'], '.3f')} ms, "
                f"worker-side whole step {fmt_num(d.get('peer_step_ms'), '.3f')} ms"
            )
            s = f"{s} (pipe incl.)"
        rows.append(
            [
                c,
                s or "-",
                dash(m),
                f"{d['cells']}" + ("*" if d["from_rows"] else ""),
                fmt_num(d.get("first"), ".2f"),
                fmt_num(d.get("median"), ".3f"),
                fmt_num(d.get("p95"), ".3f"),
                fmt_num(d.get("p99"), ".3f"),
                fmt_num(d.get("max"), ".3f"),
                fmt_num(d.get("spread_median"), ".3f"),
                fmt_num(d.get("spread_p99"), ".3f"),
                fmt_num(None if d.get("miss_deadline") is None else 100 * d["miss_deadline"], ".1f"),
                fmt_num(None if d.get("miss_dt") is None else 100 * d["miss_dt"], ".1f"),
                fmt_num(d.get("setup_s"), ".2f"),
                d["compiled"],
            ]
        )
    out = [
        "## Timing",
        "",
        "Cycle = controller step + online GP refit, the compute one control period must hold, over steps k >= 1 "
        "pooled across the repeats (and problems and seeds) of each configuration; the first step (k = 0) is "
        "the median over cells. Spread = max - min over repeats of the per-repeat median / p99. Set-up "
        "(OCP, backend, GP fit) is never inside a cycle.",
        "",
    ]
    out += titled_table(
        f"Cycle time per preset and M [ms] (misses: share of pooled steps over the {dl} ms deadline "
        "and over dt; `N*`: some cells lack per-step tables, pooled over the others, or the rows' own summaries when none has one):",
        [
            "controller",
            "preset",
            "M",
            "cells",
            "first",
            "median",
            "p95",
            "p99",
            "max",
            "spread median",
            "spread p99",
            "miss > deadline [%]",
            "miss > dt [%]",
            "set-up [s]",
            "compiled",
        ],
        rows,
    )
    if peer_notes:
        out += [
            "Presets marked `(pipe incl.)` run in a peer process: their cycle is the round trip over the pipe "
            "(pickling, the worker's bookkeeping, the operating system's wake-ups), not a step a user of that "
            "solver pays; their own medians over cells: " + "; ".join(peer_notes) + ".",
            "",
        ]
    return out


def _split_table(trs: list[dict]) -> list[str]:
    """Where a step's time goes, per phase (RTI's preparation / feedback when a row has them)."""
    out: list[str] = []
    srows = []
    phases = any(d.get("split_feedback_ms") is not None for d in trs)  # RTI's preparation / feedback split
    for d in trs:
        c, s, m, ov = d["cfg"]
        if c == "pid":
            continue
        srows.append(
            [c, s or "-", dash(m)]
            + [
                fmt_num(d.get(k), ".3f")
                for k in (
                    "split_linearize_ms",
                    "split_qp_build_ms",
                    "split_qp_solve_ms",
                    "split_nlp_solve_ms",
                    "split_other_ms",
                )
                + (("split_prepare_ms", "split_feedback_ms", "feedback_ms_p99") if phases else ())
                + ("gp_refit_ms_median",)
            ]
        )
    out += titled_table(
        "Where a step's time goes [ms] (median over cells of each cell's per-step median; '-' where the "
        "backend has no such phase"
        + (
            "; prepare / feedback: RTI's preparation before x_k and the feedback "
            "from x_k to u_k, what the vehicle waits for"
            if phases
            else ""
        )
        + "):",
        ["controller", "preset", "M", "linearise", "QP build", "QP solve", "NLP solve", "other"]
        + (["prepare", "feedback", "feedback p99"] if phases else [])
        + ["GP refit"],
        srows,
    )
    return out


def section_timing_json(ctx: Ctx) -> list[str]:
    try:
        from mpcbench.harness.run.timing import timing_section
    except ImportError:
        return []
    lines = timing_section(ctx.store.path)
    return list(lines) + ([""] if lines and lines[-1] != "" else [])
