"""The report's real-time emulation section (accuracy under emulation, RMSE against slowdown, the slowdown ladder)
and the busy cells."""

from __future__ import annotations

import math

from mpcbench.harness.report.context import (
    Ctx,
    dash,
    fmt_num,
    mean_of,
    titled_table,
)
from mpcbench.harness.select.selection import config_label, config_of


# ---- real-time emulation and load ------------------------------------------------------------------------
def _family(ctx: Ctx, solver: str | None) -> str:
    """pid | ipopt | sqp | rti | cvxpy | acados: the backend family of a preset (from its snapshot)."""
    if not solver:
        return "pid"
    snap = ctx.store.preset_snapshot(solver) or {}
    if snap.get("backend") == "acados":
        return "acados"
    from mpcbench.harness.plan.estimates import family

    try:
        return family({"backend": snap.get("backend", "ipopt"), "options": snap.get("options", {})})
    except (KeyError, TypeError):
        return "ipopt"


def section_realtime(ctx: Ctx, figures: dict) -> list[str]:
    """Accuracy under real-time emulation beside the ideal run, RMSE against slowdown, the slowdown ladder."""
    rt = [r for r in ctx.rt_rows if r.run_status == "done"]
    if not ctx.rt_rows:
        return []
    out = [
        "## Real-time emulation (emulated targets, not measurements of them)",
        "",
        "Each real-time row runs the closed loop with the latency acting on the plant: the GP update and the "
        "step, measured on this machine and multiplied by the target slowdown F, delay u_k within the period; a "
        "latency over the deadline is a miss handled by the row's overrun policy (docs/realtime.md). These rows "
        "depend on this machine's timing (`timing_dependent`); their accuracy is not reproducible to the bit "
        'except by `latency = "replay:<run file>"`.',
        "",
    ]
    ideal: dict = {}
    for r in ctx.done:
        ideal.setdefault(config_of(r), []).append(r.pos_rmse)
    groups: dict = {}
    for r in rt:
        groups.setdefault((config_of(r)[:4], r.rt_policy, r.target_slowdown), []).append(r)
    out += _accuracy_table(ideal, groups)
    out += _slowdown_figure(ctx, figures, ideal, groups)
    out += _slowdown_ladder(ctx, rt)
    return out


def _accuracy_table(ideal: dict, groups: dict) -> list[str]:
    """Accuracy under emulation next to the ideal run, per configuration, policy and slowdown."""
    rows = []
    for cfg, pol, F in sorted(groups, key=lambda k: (config_label(k[0]), k[1], k[2] or 0)):
        g = groups[(cfg, pol, F)]
        rm, base = mean_of([r.pos_rmse for r in g]), mean_of(ideal.get(cfg, []))
        change = None if rm is None or not base else 100 * (rm / base - 1)
        rec = [r.recovery_steps_max for r in g]
        rows.append(
            [
                config_label(cfg),
                pol,
                f"{F:g}",
                fmt_num(base),
                fmt_num(rm),
                fmt_num(change, "+.1f"),
                sum(r.misses or 0 for r in g),
                max((r.miss_streak_max or 0 for r in g), default=0),
                max((r.failure_streak_max or 0 for r in g), default=0),
                "never" if any(v is None for v in rec) else max(rec, default=0),
                fmt_num(max((r.latency_ms_p99 for r in g if r.latency_ms_p99 is not None), default=None), ".2f"),
            ]
        )
    return titled_table(
        "Accuracy under emulation next to the ideal run (pos RMSE: mean over cells [m]; misses: "
        "periods without a fresh input by the deadline, summed over cells; streaks and recovery "
        "[steps]: max over cells; latency p99: emulated [ms], max over cells):",
        [
            "configuration",
            "policy",
            "F",
            "ideal pos RMSE",
            "emulated pos RMSE",
            "change [%]",
            "misses",
            "miss streak",
            "failure streak",
            "recovery",
            "latency p99 [ms]",
        ],
        rows,
    )


def _slowdown_figure(ctx: Ctx, figures: dict, ideal: dict, groups: dict) -> list[str]:
    """RMSE against slowdown: the best configuration of each backend family (lowest mean RMSE at the smallest
    F), as the figure `realtime_slowdown.png` (added to ``figures``)."""
    out: list[str] = []
    by_fam: dict = {}
    for (cfg, pol, F), g in groups.items():
        by_fam.setdefault((_family(ctx, cfg[1]), pol), {}).setdefault(cfg, {})[F] = mean_of([r.pos_rmse for r in g])
    series = {}
    for (fam, pol), cfgs in sorted(by_fam.items()):

        def at_min(c):
            pts = cfgs[c]
            f0 = min(pts)
            return (math.inf if pts[f0] is None else pts[f0], config_label(c))

        best = min(cfgs, key=at_min)
        pts = [(F, v) for F, v in cfgs[best].items() if v is not None]
        base = mean_of(ideal.get(best, []))
        if base is not None:
            pts.append((0, base))
        series[f"{fam}: {config_label(best)} ({pol})"] = pts
    if series:
        figures["realtime_slowdown.png"] = ("slowdown", series)
        out += [
            "![position RMSE against target slowdown](figures/realtime_slowdown.png)",
            "",
            "Position RMSE against the emulated target slowdown for the best configuration of each backend "
            "family and policy (dotted: the same configuration's ideal run).",
            "",
        ]
    return out


def _slowdown_ladder(ctx: Ctx, rt: list) -> list[str]:
    """The ladder over slowdowns: `select --target-slowdown F` on the real-time rows of each F."""
    ladder = []
    for F in sorted({r.target_slowdown for r in rt if r.target_slowdown}):
        from mpcbench.harness.select.selection import select

        try:
            sel = select(ctx.store, ctx.deadline, ctx.cores, target_slowdown=F)
        except Exception as exc:  # a report renders whatever the store holds
            ladder.append([f"{F:g}", f"not computed: {exc}", "-", "-", "-", "-"])
            continue
        ch = sel.choice
        if ch is None:
            ladder.append([f"{F:g}", "nothing feasible", "-", "-", 0, "-"])
            continue
        ladder.append(
            [
                f"{F:g}",
                ch.label,
                fmt_num(mean_of(list(ch.pos_rmse.values()))),
                dash(ch.miss_streak_max),
                len(sel.feasible),
                sel.runner_up.label if sel.runner_up else "-",
            ]
        )
    return titled_table(
        f"The selection on the real-time rows of each target slowdown (`mpcbench select "
        f"--target-slowdown F`, deadline {fmt_num(ctx.deadline, 'g')} ms acting in the closed loop; "
        f"the deadline ladder above uses the ideal rows):",
        ["F", "chosen (configuration / policy)", "mean pos RMSE [m]", "longest miss streak", "feasible", "runner-up"],
        ladder,
    )


def section_busy(ctx: Ctx) -> list[str]:
    """The timed cells flagged busy (`mpcbench.util.busy`'s rule on their columns)."""
    from mpcbench.util import busy

    rows = [r for r in ctx.all_rows if busy.row_busy(r) is True]
    measured = [r for r in ctx.all_rows if busy.row_busy(r) is not None]
    if not measured:
        return []
    out = [
        "## Cells timed on a busy machine",
        "",
        f"{len(rows)} of {len(measured)} timed cell(s) ran outside the quiet band (calibration probe over "
        f"{busy.BUSY_CALIB_RATIO:g}x the store's quiet reference, CPU steal over {100 * busy.BUSY_STEAL:g}%, a CPU "
        f"share under {busy.BUSY_CPU_SHARE:g} of a CPU, or a 1-minute load average over the other cores plus "
        f"{1 + busy.BUSY_LOAD_MARGIN:g}): their times are not trusted; `mpcbench bench --remeasure-busy` measures them "
        "again.",
        "",
    ]
    if rows:
        out += titled_table(
            "Flagged cells:",
            ["problem", "configuration", "policy", "F", "repeat", "why"],
            [
                [
                    r.problem,
                    config_label(config_of(r)[:4]),
                    r.rt_policy or "ideal",
                    dash(r.target_slowdown),
                    r.repeat,
                    r.busy_reason or "-",
                ]
                for r in rows
            ],
        )
    return out
