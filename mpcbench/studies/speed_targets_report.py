"""The "Speed targets" report section (`speed_targets.speed_targets` rendered), registered with the harness
report, which never imports studies."""

from __future__ import annotations

import numpy as np

from mpcbench.harness.plan.suites import PRIVATE_CACHE_DIR
from mpcbench.harness.report import registry
from mpcbench.harness.report.context import dash, fmt_num, ov_text, titled_table
from mpcbench.harness.report.timing import compiled_text
from mpcbench.studies.speed_targets import (
    ACADOS_RTI,
    ACADOS_SQP,
    CONFIDENCE,
    CONTROLLER,
    M_AT,
    MIN_REPEATS,
    N_DEFAULT,
    PROBLEM,
    core_ms,
    store_speed_targets,
)


def _ms_text(v) -> str:
    return "-" if v is None else f"{v:.3f} ms"


def _paired_cells(st, unit: str = "x") -> list[str]:
    """median, range, 95 % interval, repeats of a `speed_targets.Paired` (dashes for None); ``unit``: "x" (a
    ratio, 2 decimals) or " ms" (shown in us)."""
    if st is None:
        return ["-", "-", "-", "-"]
    if unit == " ms":
        f, u = (lambda v: f"{1e3 * v:.1f}"), " us"
    else:
        f, u = (lambda v: f"{v:.2f}"), unit
    ci = f"{f(st.ci[0])}-{f(st.ci[1])}{u}" if st.ci else f"none (range covers {100 * st.coverage:.0f} %)"
    return [f"{f(st.median)}{u}", f"{f(st.lo)}-{f(st.hi)}{u}", ci, str(len(st.ratios))]


def section_speed_targets(ctx) -> list[str]:
    """The speed targets (`speed_targets.speed_targets`, paired per repeat) from runs.csv (every row,
    superseded ones too) and the latest cross-checks, the ipopt-plain -> ipopt ladder and the times
    behind them; nothing when the store has no offline-gp-mpc row on lemniscate at M = 20."""
    res = store_speed_targets(ctx.store)
    if res is None:
        return []
    out = _intro(res)
    out += _targets_table(res)
    if res["ladder"] is not None:
        out += _ladder_table(res["ladder"])
    out += _times_table(res)
    out += _stage_cost_table(res)
    out += _exported_table(res)
    groups = _config_groups(ctx)
    out += _compiled_table(groups)
    out += _fit_note(ctx, groups)
    out += _cache_dirs_note(ctx)
    return out


def _intro(res) -> list[str]:
    """The section's heading, what every ratio means and the runs it reads."""
    out = [
        "## Speed targets",
        "",
        f"`{CONTROLLER}` on `{PROBLEM}`, M = {M_AT}, N = {N_DEFAULT} unless the target says otherwise. "
        "Every ratio is paired: per repeat, the per-step median (k >= 1) of one cell over that of the cell it is "
        "compared with, both of the same run and repeat (the bench runs them back to back, the preset order "
        "rotated each repeat); the table gives the median of these per-repeat ratios, their range and a "
        f"distribution-free {100 * CONFIDENCE:.0f} % interval for that median (order statistics; at least "
        f"{MIN_REPEATS} repeats). **shown**: the interval lies within the limit; **missed**: it lies beyond "
        "it; **not shown**: it straddles the limit, or too few repeats. mpcbench times are the whole "
        "controller step (x_k in, u_k out: `solve_time_ms_median`); **acados times are its own `time_tot`** "
        "(`peer_solve_ms_median`) unless a column says otherwise. Fastest RTI = the fastest `rti-*` preset "
        "with no failed step; fastest converged SQP = the fastest `sqp-*` preset whose cross-check passes; best "
        f"acados variant = the fastest `{ACADOS_RTI}*` / `{ACADOS_SQP}*` preset with no failed step and a "
        "cross-check pass (RTI: or reported); fastest and best by the median over the run's repeats, named "
        "in the table. Each target comes from one run (the latest whose rows give it).",
        "",
    ]
    out.append(
        "Runs with rows of this configuration (latest first): "
        + ", ".join(f"{rid} ({res['run_facts'][rid]})" for rid in res["runs"])
        + "."
    )
    out.append("")
    return out


def _targets_table(res) -> list[str]:
    """One line per target: the paired ratio, its interval, the limit and the verdict; then the notes."""
    out: list[str] = []
    trs = []
    for t in res["targets"]:
        if t.stats is not None:
            cells = _paired_cells(t.stats, t.unit)
            dec = (f"after {t.decided_after}" if t.decided_after else "not decided") + f" of {len(t.stats.ratios)}"
        else:
            cells = [f"{t.value:.2f} s" if t.value is not None else "-", "-", "-", "1" if t.value is not None else "-"]
            dec = "-"
        gap = f"{t.stats.gap_s:.0f}" if t.stats is not None and t.stats.gap_s is not None else "-"
        trs.append([t.name, t.measured] + cells + [dec, gap, t.limit, t.verdict, t.run_id or "-"])
    out += titled_table(
        "Targets (per-repeat paired ratios; decided = the repeats after which the verdict no "
        "longer changed; gap = the largest time between the start of paired cells, in s):",
        [
            "target",
            "measured",
            "median ratio",
            "range",
            "95 % interval",
            "repeats",
            "decided",
            "gap [s]",
            "limit",
            "verdict",
            "run",
        ],
        trs,
    )
    notes = [f"- {t.name}: {t.note}" for t in res["targets"] if t.note]
    if notes:
        out += notes + [""]
    return out


def _stage_cost_table(res) -> list[str]:
    """Per-stage and fixed cost of every RTI preset and admitted acados RTI variant (`speed_targets.stage_costs`)."""
    costs = res.get("stage_costs") or []
    if not costs:
        return []
    rows = [
        [
            c.preset,
            ", ".join(f"{N}: {m:.3f}" for N, m in zip(c.horizons, c.medians_ms)),
            f"{1e3 * c.per_stage_ms:.1f}",
            f"{1e3 * c.fixed_ms:.1f}",
        ]
        for c in sorted(costs, key=lambda c: c.per_stage_ms)
    ]
    return titled_table(
        f"Cost per stage and fixed cost (run {res['runs'][0]}; the least-squares line time = fixed + per stage x N "
        "through the medians over the repeats at each horizon; mpcbench: the whole step, acados: its own time_tot; "
        "a negative fixed cost means the time grows faster than linearly in N, as the dense condensing does):",
        ["preset", "median at N [ms]", "per stage [us]", "fixed [us]"],
        rows,
    )


def _ladder_table(lad) -> list[str]:
    """The ipopt-plain -> ipopt ladder, one factor per rung, and the product of its rungs."""
    out: list[str] = []
    lr = []
    for g in lad.rungs:
        lr.append([g.preset, g.what, _ms_text(g.median_ms)] + _paired_cells(g.stats) + [g.why or "-"])
    out += titled_table(
        f"From ipopt-plain to ipopt, one factor per rung (N = {N_DEFAULT}, run {lad.run_id}; "
        "ratio = the rung above / this rung, paired per repeat; whole step medians over the "
        "repeats):",
        ["preset", "changes", "whole step", "ratio (median)", "range", "95 % interval", "repeats", "not measured"],
        lr,
    )
    if lad.total is not None:
        c = _paired_cells(lad.total)
        out += [
            f"ipopt-plain / ipopt (the product of the rungs from ipopt-plain down): median {c[0]}, range "
            f"{c[1]}, interval {c[2]}, {c[3]} repeats.",
            "",
        ]
    return out


def _times_table(res) -> list[str]:
    """The times behind the targets, each acados time labelled."""
    out: list[str] = []
    # the times behind the targets, each acados time labelled
    tr = []
    for v in res["views"][:1]:
        for (solver, N), g in sorted(v.cfg.items(), key=lambda kv: (kv[0][1] or 0, kv[0][0])):
            d = [r for r in g if r.get("run_status") == "done"]
            peer = solver.startswith("acados-")

            def med(col, d=d):
                vals = [r[col] for r in d if r.get(col) is not None]
                return _ms_text(float(np.median(vals)) if vals else None)

            xc = (res["verdicts"].get((solver, N)) or {}).get("verdict") or "-"
            tr.append(
                [
                    solver,
                    N,
                    f"{len(d)}/{len(g)}",
                    "-" if peer else med("solve_time_ms_median"),
                    med("peer_solve_ms_median") if peer else "-",
                    med("peer_step_ms_median") if peer else "-",
                    med("solve_time_ms_median") if peer else "-",
                    "-"
                    if peer
                    else _ms_text(
                        float(np.median([c for c in map(core_ms, d) if c is not None]))
                        if any(core_ms(r) is not None for r in d)
                        else None
                    ),
                    xc,
                ]
            )
        if tr:
            out += titled_table(
                f"Times behind the targets (run {v.run_id}; medians over the repeats of the per-step "
                "medians): whole step = mpcbench's controller step; acados time_tot = acados' own "
                "solve time; acados worker step = time_tot plus setting and getting through its "
                "Python interface in the worker; acados pipe-inclusive = the controller step in the "
                "cell, pipe, pickling and residuals included (never compared with a whole step):",
                [
                    "preset",
                    "N",
                    "done",
                    "whole step",
                    "acados time_tot",
                    "acados worker step",
                    "acados pipe-inclusive",
                    "C core",
                    "cross-check",
                ],
                tr,
            )
    return out


def _exported_table(res) -> list[str]:
    """The exported libraries (`speed_targets.exported_beside`) beside the Python-driven step and acados."""
    rows = []
    for b in res.get("exported") or []:
        xc = (res["verdicts"].get((b.preset, b.N)) or {}).get("verdict") or "-"
        rows.append(
            [b.preset, b.N, b.done, _ms_text(b.step_ms), b.other, b.what, _ms_text(b.other_ms)]
            + (_paired_cells(b.stats) if b.stats is not None else [f"- ({b.why})" if b.why else "-", "-", "-", "-"])
            + [xc]
        )
    if not rows:
        return []
    return titled_table(
        f'The exported library (`mpcbench export`, a preset `backend = "exported"`: the deployed C controller '
        f"driven through ctypes, x_k in, u_k out) beside the Python-driven steps and acados' own time_tot (run "
        f"{res['runs'][0]}; ratio = exported / compared, paired per repeat; cross-check = the exported preset's, "
        "against its Python twin and the reference; not a target):",
        ["exported preset", "N", "done", "whole step", "compared with", "compared time", "its median", "ratio"]
        + ["range", "95 % interval", "repeats", "cross-check"],
        rows,
    )


def _config_groups(ctx) -> dict:
    """The done rows of the configuration by (solver, M, overrides)."""
    groups: dict = {}
    for r in ctx.done:
        if (
            r["problem"] == PROBLEM
            and r["controller"] == CONTROLLER
            and r.get("solver")
            and (r.get("condition") or "ideal") == "ideal"
        ):
            groups.setdefault((r["solver"], r.get("support_size") or 0, r.get("overrides") or "{}"), []).append(r)
    return groups


def _compiled_table(groups: dict) -> list[str]:
    """The compiled hot path per key: compiled, cache, compile and set-up times."""
    out: list[str] = []
    crow = []
    for (solver, M, ov), g in sorted(groups.items()):
        caches = sorted({r.get("compile_cache") for r in g if r.get("compile_cache")})
        crow.append(
            [
                solver,
                dash(M),
                ov_text(ov) or "-",
                len(g),
                compiled_text(g),
                ", ".join(caches) or "-",
                fmt_num(
                    max(
                        (r["compile_s"] for r in g if r.get("compiled") and r.get("compile_s") is not None),
                        default=None,
                    ),
                    ".2f",
                ),
                fmt_num(max((r["setup_s"] for r in g if r.get("setup_s") is not None), default=None), ".2f"),
                fmt_num(max((r["setup_warm_s"] for r in g if r.get("setup_warm_s") is not None), default=None), ".2f"),
                "; ".join(sorted({r["compile_reason"] for r in g if r.get("compile_reason")}))[:120] or "-",
            ]
        )
    if any(r.get("compiled") is not None for g in groups.values() for r in g):
        out += titled_table(
            f"Compiled hot path of `{CONTROLLER}` on `{PROBLEM}` (last row per key; cache: hit | "
            "miss in the compile cache; compile, set-up and warm set-up: max over the cells, in s):",
            [
                "preset",
                "M",
                "overrides",
                "cells",
                "compiled",
                "cache",
                "compile [s]",
                "set-up [s]",
                "warm set-up [s]",
                "why not compiled",
            ],
            crow,
        )
    return out


def _fit_note(ctx, groups: dict) -> list[str]:
    """How long the GP hyperparameter fit inside ``setup_s`` took (run JSONs)."""
    out: list[str] = []
    fits = []
    for g in groups.values():
        for r in g:
            v = ((((ctx.store.run_json(r) or {}).get("settings") or {}).get("controller") or {}).get("gp") or {}).get(
                "hyper_fit_s"
            )
            if isinstance(v, (int, float)):
                fits.append(float(v))
    if fits:
        out += [
            f"GP hyperparameter fit inside `setup_s` (run JSONs, settings.controller.gp.hyper_fit_s): median "
            f"{float(np.median(fits)):.2f} s, max {max(fits):.2f} s over {len(fits)} cell(s); `setup_warm_s` "
            "reuses the fit of its process, so it measures the OCP, the backend and loading the compiled code.",
            "",
        ]
    return out


def _cache_dirs_note(ctx) -> list[str]:
    """The compile cache directories of the rows."""
    out: list[str] = []
    dirs = sorted({r.get("compile_cache_dir") for r in ctx.done if r.get("compile_cache_dir")})
    if dirs:
        out += [
            'Compile cache directory of these rows (a suite with compile_cache = "private" uses STORE/'
            f"{PRIVATE_CACHE_DIR}, as it was when the bench ran): " + "; ".join(f"`{d}`" for d in dirs) + ".",
            "",
        ]
    return out


registry.register("timing", section_speed_targets)
