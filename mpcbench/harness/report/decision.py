"""Report sections that lead to the deployment decision: the M sweep, the Pareto front, the
deadline ladder, the flags and what to conclude (each returns Markdown lines)."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np

from mpcbench.harness.report.context import LADDER_MS, Ctx, dash, fmt_num, mean_of, titled_table
from mpcbench.harness.select.selection import GP_CONTROLLERS, config_label, config_of


def _sweep_series(ctx: Ctx) -> dict:
    series: dict = {}
    for cfg in ctx.configs:
        c, s, m, ov = cfg[:4]
        if c not in GP_CONTROLLERS or m is None or ov != "{}" or len(cfg) > 4:
            continue
        g = [r for r in ctx.done if config_of(r) == cfg]
        per_p: dict = {}
        for r in g:
            per_p.setdefault(r.problem, []).append(r.pos_rmse)
        rm = mean_of([mean_of(v) for v in per_p.values()])
        p99 = max((r.cycle_ms_p99 for r in g if r.cycle_ms_p99 is not None), default=None)
        if rm is not None and p99 is not None:
            series.setdefault((c, s), []).append((m, rm, p99))
    return series


def section_sweep(ctx: Ctx, figures: dict) -> list[str]:
    series = _sweep_series(ctx)
    out = ["## Support-set sweep", ""]
    if not series:
        return out + ["No GP-controller cells with a support size finished in this store.", ""]
    rows = [
        [c, s, m, fmt_num(rm), fmt_num(p99, ".3f")]
        for (c, s) in sorted(series)
        for m, rm, p99 in sorted(series[(c, s)])
    ]
    figures["sweep.png"] = ("sweep", series)
    out += ["![support-set sweep](figures/sweep.png)", ""]
    out += titled_table(
        "Position RMSE (mean over problems of the seed-and-repeat mean) and p99 cycle time (max over cells) against M:",
        ["controller", "preset", "M", "pos RMSE [m]", "p99 cycle [ms]"],
        rows,
    )
    return out


def _pareto_points(ctx: Ctx):
    if ctx.clean is None:
        return [], []
    pts = []
    for c in ctx.clean.feasible:
        ctl, preset, m, ov = c.config[:4]
        pts.append(
            {
                "label": c.label,
                "controller": ctl,
                "preset": preset,
                "M": m,
                "p99": c.cycle_p99_max,
                "median": c.cycle_median_mean,
                "score": c.score,
                "rmse": mean_of(list(c.pos_rmse.values())),
            }
        )
    pts.sort(key=lambda p: (p["p99"], p["score"], p["label"]))
    front, best = [], math.inf
    for i, p in enumerate(pts):
        if p["score"] < best:
            front.append(i)
            best = p["score"]
    return pts, front


def _failed_points(ctx: Ctx, pts: list[dict]) -> list[dict]:
    """The configurations unusable whatever the deadline, for the figure: p99, their selection score over the
    fixed scales on the cells they have (None when not computable), and the failed criterion."""
    if ctx.clean is None:
        return []
    from mpcbench.harness.select import score as scoring

    out = []
    for c in ctx.clean.rejected:
        ctl, preset, m, ov = c.config[:4]
        s = scoring.score(c.cells, ctx.clean.scales, ctx.clean.rule) if ctx.clean.scales else math.nan
        out.append(
            {
                "label": c.label,
                "controller": ctl,
                "preset": preset,
                "M": m,
                "p99": c.cycle_p99_max,
                "score": s if math.isfinite(s) else None,
                "why": c.criterion,
            }
        )
    return out


def _chosen_label(ctx: Ctx) -> str | None:
    if ctx.deadline is None or ctx.clean is None:
        return None
    ch = ctx.select(ctx.deadline).choice
    return ch.label if ch is not None else None


def section_pareto(ctx: Ctx, figures: dict) -> list[str]:
    pts, front = _pareto_points(ctx)
    out = ["## Accuracy against p99 cycle time", ""]
    if not pts:
        return out + ["No MPC configuration passed every criterion other than the deadline; nothing to plot.", ""]
    chosen = _chosen_label(ctx)
    figures["pareto.png"] = (
        "pareto",
        pts,
        front,
        {
            "deadline": ctx.deadline,
            "chosen": chosen,
            "deadline_source": "this store's default" if ctx.deadline else "",
            "failed": _failed_points(ctx, pts),
        },
    )
    out += [
        "Points: every candidate configuration (pid included, oracle-mpc never) with a finished, failure-free, "
        "cross-check-clean cell on every problem x condition x seed x repeat (others are listed under Reliability "
        "and in the selection). Error = the selection score (docs/selection.md: weighted metrics over scales "
        "fixed by the problem, lower is better); p99 = the worst "
        "cell's p99 cycle time, the number `select` compares with a deadline"
        + (f"; rows of the {ctx.cores}-core budget only." if ctx.cores is not None else "."),
        "",
        "![Pareto front](figures/pareto.png)",
        "",
    ]
    out += titled_table(
        "The Pareto front (no other configuration is both faster at p99 and more accurate):",
        ["configuration", "p99 cycle [ms]", "median cycle [ms]", "score", "mean pos RMSE [m]"],
        [
            [
                pts[i]["label"],
                fmt_num(pts[i]["p99"], ".3f"),
                fmt_num(pts[i]["median"], ".3f"),
                fmt_num(pts[i]["score"]),
                fmt_num(pts[i]["rmse"]),
            ]
            for i in front
        ],
    )
    return out


def section_ladder(ctx: Ctx) -> list[str]:
    out = ["## Selection for a ladder of deadlines", ""]
    if ctx.clean is None:
        return out + ["No candidates in this store.", ""]
    ladder = sorted(set(LADDER_MS) | ({ctx.deadline} if ctx.deadline else set()), reverse=True)
    best = {}
    for c in ctx.clean.feasible:
        for p, v in c.pos_rmse.items():
            best[p] = min(best.get(p, math.inf), v)
    rows = []
    for d in ladder:
        sel = ctx.select(d)
        ch = sel.choice
        tag = f"{d:g}" + (" (default)" if ctx.deadline and d == ctx.deadline else "")
        if ch is None:
            rows.append([tag, "nothing feasible", "-", "-", "-", "-", 0, "-"])
            continue
        cost = mean_of([ch.pos_rmse[p] / best[p] for p in ch.pos_rmse if best.get(p)])
        rows.append(
            [
                tag,
                ch.label,
                fmt_num(ch.cycle_p99_max, ".3f"),
                fmt_num(ch.cycle_median_mean, ".3f"),
                fmt_num(mean_of(list(ch.pos_rmse.values()))),
                fmt_num(None if cost is None else 100 * (cost - 1), "+.1f"),
                len(sel.feasible),
                sel.runner_up.label if sel.runner_up else "-",
            ]
        )
    out += [
        "The rule of `mpcbench select` (feasible on every cell: done, zero failures, no failed cross-check, "
        "requirements met, pooled p99 cycle (its 95 % upper bound) <= deadline; the best score over fixed scales "
        "(docs/selection.md), equal scores at the rule's resolution to the lower median cycle, then the smaller "
        "M), applied at each deadline; scores compare across deadlines"
        + (
            f" to the rows measured under the {ctx.cores}-core budget (`--cores {ctx.cores}`); the store mixes "
            "core budgets."
            if ctx.cores is not None
            else "."
        ),
        "",
    ]
    out += titled_table(
        "What each deadline buys (accuracy cost: mean over problems of the RMSE relative to the most "
        "accurate configuration with no deadline):",
        [
            "deadline [ms]",
            "chosen",
            "p99 [ms]",
            "median [ms]",
            "mean pos RMSE [m]",
            "accuracy cost [%]",
            "feasible",
            "runner-up",
        ],
        rows,
    )
    return out


def section_flags(ctx: Ctx) -> list[str]:
    out = ["## Rows from other commits or core budgets", ""]
    m = ctx.store.machine or {}
    commits = Counter(r.git_commit for r in ctx.rows if r.git_commit)
    ref_commit = m.get("git_commit") or (
        sorted(commits.items(), key=lambda kv: (-kv[1], kv[0]))[0][0] if commits else None
    )
    cores = Counter(r.cores for r in ctx.rows if r.cores is not None)
    suite_cores = ((ctx.store.suite or {}).get("machine") or {}).get("cores")
    ref_cores = (
        suite_cores
        if isinstance(suite_cores, int)
        else (sorted(cores.items(), key=lambda kv: (-kv[1], kv[0]))[0][0] if cores else None)
    )
    flagged = []
    for r in ctx.rows:
        why = []
        if ref_commit and r.git_commit and r.git_commit != ref_commit:
            why.append(f"commit {r.git_commit} (store: {ref_commit})")
        if r.git_dirty:
            why.append("uncommitted changes (git_dirty)")
        if ref_cores is not None and r.cores is not None and r.cores != ref_cores:
            why.append(f"cores = {r.cores} (budget: {ref_cores})")
        if r.timed is False:
            why.append("not timed in isolation (timed = false)")
        if why:
            flagged.append(
                [
                    r.problem,
                    config_label(config_of(r)),
                    dash(r.gp_seed),
                    dash(r.noise_seed),
                    dash(r.repeat),
                    "; ".join(why),
                ]
            )
    from mpcbench.harness.store.fingerprint import mixed_fingerprint_note

    mixed = mixed_fingerprint_note(ctx.store.runs)
    if mixed:
        out += [f"**Warning:** {mixed}.", ""]
    if not flagged:
        return out + [
            f"None: every row is from commit {ref_commit or '-'} under a {ref_cores or '-'}-core budget, "
            "timed in isolation, from a clean tree.",
            "",
        ]
    return out + titled_table(
        f"Flagged rows ({len(flagged)}); compare their timings with care:",
        ["problem", "configuration", "gp seed", "noise seed", "repeat", "flag"],
        flagged,
    )


def section_head_to_head(ctx: Ctx) -> list[str]:
    """The conclusion first: each controller's best configuration under each condition, side by side."""
    import dataclasses

    from mpcbench.harness.select.selection import HEAD_TO_HEAD_HEADER, head_to_head, head_to_head_rows

    out = ["## Head to head", ""]
    if ctx.deadline is None or not ctx.done:
        return out + ["Nothing to compare: no finished cell or no deadline.", ""]
    sel = ctx.select(ctx.deadline)
    h2h = head_to_head(ctx.store, ctx.deadline, ctx.cores, dataclasses.replace(sel.rule, bootstrap=0))
    out += [
        f"Each controller's best configuration under each condition alone, by the selection rule of "
        f"`mpcbench select` at the default deadline ({ctx.deadline:g} ms; score = weighted metrics over scales "
        "fixed by the problem, lower is better; docs/selection.md). oracle-mpc knows the plant and is "
        "not a candidate.",
        "",
    ]
    out += titled_table("Head to head per condition:", HEAD_TO_HEAD_HEADER, head_to_head_rows(h2h))
    ch = sel.choice
    if ch is not None:
        conf = f"; {sel.confidence.text()}" if sel.confidence is not None else ""
        out += [
            f"Across every condition the rule picks **{ch.label}** (score {ch.score:.4f}{conf}); "
            f"{sel.baseline_text()}.",
            "",
        ]
    return out


def section_conclusion(ctx: Ctx) -> list[str]:
    out = ["## What to conclude", ""]
    pts = []
    if not ctx.done:
        pts.append("No cell of this store finished (`run_status = done`): there is nothing to conclude from it yet.")
    if ctx.deadline is not None and ctx.clean is not None:
        sel = ctx.select(ctx.deadline)
        ch = sel.choice
        if ch is not None:
            pts.append(
                f"At the default deadline ({ctx.deadline:g} ms, {ctx.deadline_source}) deploy **{ch.label}**: "
                f"p99 cycle {ch.cycle_p99_max:.3f} ms, median {ch.cycle_median_mean:.3f} ms, mean position "
                f"RMSE {mean_of(list(ch.pos_rmse.values())):.4f} m; {sel.margin()}."
            )
        else:
            pts.append(
                f"At the default deadline ({ctx.deadline:g} ms) no configuration is feasible: see the "
                "ladder and the reliability tables for the first failed criterion of each."
            )
    if ctx.clean is not None:
        fastest = None
        for d in sorted(LADDER_MS):
            s = ctx.select(d)
            if s.choice is not None:
                fastest = (d, s.choice)
                break
        if fastest:
            pts.append(
                f"The tightest deadline of the ladder that anything meets is {fastest[0]:g} ms "
                f"({fastest[1].label}, p99 {fastest[1].cycle_p99_max:.3f} ms)."
            )
        else:
            pts.append("No configuration meets even the loosest deadline of the ladder (50 ms) on every cell.")
        bad = [c for c in ctx.clean.rejected]
        if bad:
            crit = Counter(c.criterion for c in bad)
            pts.append(
                f"{len(bad)} configuration(s) are unusable whatever the deadline ("
                + ", ".join(f"{k}: {v}" for k, v in sorted(crit.items()))
                + ")."
            )
    gains = []
    for p in ctx.problems:
        nom = [
            r.pos_rmse for r in ctx.done if r.problem == p and r.controller == "nominal-mpc" and r.pos_rmse is not None
        ]
        gp = [
            r.pos_rmse for r in ctx.done if r.problem == p and r.controller in GP_CONTROLLERS and r.pos_rmse is not None
        ]
        if nom and gp:
            gains.append(1 - min(gp) / min(nom))
    if gains:
        paper = [p for p in ctx.problems if (ctx.store.problem_snapshot(p) or {}).get("paper")]
        claim = (
            "; the paper claims more than 40% on its scenarios"
            if paper and len(paper) == len(ctx.problems)
            else f"; the paper's more-than-40% claim concerns its own scenarios ({', '.join(paper)} here)"
            if paper
            else ""
        )
        pts.append(
            f"GP correction: the best GP-MPC cell's position RMSE is {100 * np.mean(gains):.0f}% below the "
            f"best nominal-MPC cell's on average over {len(gains)} problem(s) (range "
            f"{100 * min(gains):.0f}% to {100 * max(gains):.0f}%{claim})."
        )
    pts += _busy_points(ctx)
    reps = len({r.repeat for r in ctx.rows})
    pts.append(
        "Timing differences smaller than the spread between repeats are noise"
        + (" (one repeat here: the spread is unknown, so treat close timings as ties)." if reps < 2 else ".")
    )
    return out + [f"- {x}" for x in pts] + [""]


def _busy_points(ctx: Ctx) -> list[str]:
    """What the conclusion says about cells timed on a busy machine (`mpcbench.util.busy`, the one rule)."""
    from mpcbench.util import busy

    judged = [r for r in ctx.all_rows if busy.row_busy(r) is not None]
    flagged = [r for r in judged if busy.row_busy(r) is True]
    if not judged or not flagged:
        return []
    if len(flagged) == len(judged):
        return [
            f"**Every timed cell ({len(judged)}) was timed on a busy machine**: no timing in this store is "
            "trusted, and neither is any deadline verdict above; re-measure on a quiet machine "
            "(`mpcbench bench --remeasure-busy`)."
        ]
    return [
        f'{len(flagged)} of {len(judged)} timed cells were timed on a busy machine (section "Cells timed on a '
        'busy machine"): the deadline verdicts that rest on them are less trustworthy.'
    ]
