"""The deployable configuration, computed from a store alone (the rule: docs/selection.md).

Candidates are every deployable configuration (controller x preset x M x overrides), `pid`
included; `oracle-mpc` is a reference row and never selected (it knows the plant). A candidate
is feasible when, on every (problem, condition, gp_seed, noise_seed, repeat) cell of the store,
``run_status = done``, zero failures, no failed cross-check, the cycle time's p99 pooled over every
step of every timed repeat (its 95 % order-statistic upper bound when there are enough steps) <=
deadline [ms], and every requirement (``[select.require]``, else the defaults of
`mpcbench.harness.select.scales`) holds on every cell; a missing cell disqualifies. The score
(`mpcbench.harness.select.score`: weighted tracking metrics over fixed scales, aggregated over
conditions, seeds and repeats) ranks the feasible ones in a total order (score at the rule's
resolution, then the lower mean ``cycle_ms_median``, then the smaller M).

Non-GP candidates (pid, nominal-mpc) do not depend on the GP seed: their cells are matched on
(problem, condition, noise_seed, repeat), whatever gp_seed the row carries.

By default only ideal rows (no real-time emulation) are candidates. With ``target_slowdown``
F the candidates are the real-time rows emulating a computer F times slower, the overrun
policy part of the configuration; their latency already acts in the closed loop, so the
``deadline`` criterion (p99 of this machine's cycle) does not apply to them and their
accuracy carries the misses' cost. ``[select] max_miss_streak`` / ``max_failure_streak``
(steps) reject a candidate with a longer streak on any cell ("streak"). Cells flagged
``busy`` (timed on a loaded machine) are counted per candidate; the output says so
prominently when the choice or the runner-up rests on any.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from mpcbench.errors import UserError
from mpcbench.harness.select import score as scoring
from mpcbench.harness.select import scales as scalemod
from mpcbench.harness.select.score import Rule
from mpcbench.control.metric_registry import BY_NAME
from mpcbench.harness.select.text import (  # noqa: F401  (re-exported: `select.selection` is the stage's entry)
    HEAD_TO_HEAD_HEADER,
    diff_text,
    effort_text,
    head_to_head_rows,
    margin_text,
    render_head_to_head,
    requirement_text,
    rule_text,
    tail_text,
)
from mpcbench.harness.store.reader import Store
from mpcbench.spec.names import BASELINES, GP_CONTROLLERS, REFERENCE_CONTROLLERS  # noqa: F401  (re-used by report)
from mpcbench.harness.select.candidates import Candidate, _cell, _cell_label, _summarise, config_label, config_of
from mpcbench.harness.select.limits import _xc_index, default_deadline, default_rule, streak_limits
from mpcbench.harness.select.requirements import _first_failure, _requirement_table

CRITERIA = ("missing cell", "run_status", "failures", "cross-check", "deadline", "requirement", "streak")


@dataclass
class Selection:
    deadline_ms: float
    deadline_source: str
    cores: int | None
    candidates: list[Candidate]  # ranked: feasible by rank, then rejected (sorted by label)
    excluded: list[str]  # rows dropped by --cores, as "label on cell: cores N"
    grid: list[tuple]
    notes: list[str] = field(default_factory=list)
    rule: Rule = field(default_factory=Rule)
    rule_source: str = "the default rule"
    win_rate: float | None = None  # share of bootstrap resamples the choice wins
    resamples: int = 0
    tied: list = field(default_factory=list)  # candidates statistically tied with the choice
    head_to_head: dict = field(default_factory=dict)  # filled by deployment_toml.select_deployment
    scales: dict = field(default_factory=dict)  # problem -> {metric: (scale, source)} (fixed scales)
    confidence: scoring.Confidence | None = None

    @property
    def best_baseline(self) -> Candidate | None:
        """The best-ranked feasible baseline (pid, nominal-mpc) other than the choice."""
        return next((c for c in self.feasible if c.config[0] in BASELINES and c is not self.choice), None)

    def baseline_text(self) -> str:
        """Whether a baseline won, or the choice's margin over the best baseline."""
        ch, bb = self.choice, self.best_baseline
        if ch is None:
            return "nothing feasible"
        if ch.config[0] in BASELINES:
            return (
                f"a baseline wins: {ch.label} (controller without a learned model) is the best feasible "
                "configuration under this rule"
            )
        if bb is None:
            return "no baseline (pid, nominal-mpc) is feasible to compare with"
        if self.rule.normalise != "best":
            return (
                f"margin over the best baseline {bb.label}: score {ch.score:.4f} vs {bb.score:.4f} "
                f"(difference {diff_text(bb)})"
            )
        return (
            f"margin over the best baseline {bb.label}: score {ch.score:.4f} vs {bb.score:.4f} "
            f"({100 * (bb.score / ch.score - 1):.1f}% higher)"
        )

    target_slowdown: float | None = None  # None: ideal rows; F: real-time rows emulating a computer F x slower
    streak_limits: dict = field(default_factory=dict)

    @property
    def busy_warning(self) -> str | None:
        """The prominent line when the choice or the runner-up rests on cells flagged busy."""
        parts = [
            f"{what} {c.label} rests on {c.busy_cells} of {len(c.cells)} cell(s) flagged busy"
            for what, c in (("the choice", self.choice), ("the runner-up", self.runner_up))
            if c is not None and c.busy_cells
        ]
        if not parts:
            return None
        return (
            "WARNING: " + "; ".join(parts) + " (timed on a loaded machine: see busy_reason in runs.csv; "
            "`mpcbench bench --remeasure-busy` measures them again)"
        )

    @property
    def feasible(self) -> list[Candidate]:
        return [c for c in self.candidates if c.feasible]

    @property
    def rejected(self) -> list[Candidate]:
        return [c for c in self.candidates if not c.feasible]

    @property
    def choice(self) -> Candidate | None:
        f = self.feasible
        return f[0] if f else None

    @property
    def runner_up(self) -> Candidate | None:
        f = self.feasible
        return f[1] if len(f) > 1 else None

    def margin(self) -> str:
        return margin_text(self.choice, self.runner_up, self.deadline_ms, self.runner_up in self.tied, self.rule)

    def as_dict(self) -> dict:
        ch, ru = self.choice, self.runner_up
        bb = self.best_baseline
        return {
            "deadline_ms": self.deadline_ms,
            "deadline_source": self.deadline_source,
            "cores": self.cores,
            "target_slowdown": self.target_slowdown,
            "emulated": self.target_slowdown is not None,
            "streak_limits": self.streak_limits,
            "busy_warning": self.busy_warning,
            "rule": self.rule.as_dict(),
            "rule_source": self.rule_source,
            "scales": {
                p: {m: {"scale": s, "unit": BY_NAME[m].unit, "source": src} for m, (s, src) in v.items()}
                for p, v in sorted(self.scales.items())
            },
            "confidence": self.confidence.text() if self.confidence else None,
            "choice": ch.as_dict() if ch else None,
            "runner_up": ru.as_dict() if ru else None,
            "margin": self.margin() if ch else None,
            "baseline": self.baseline_text(),
            "best_baseline": bb.as_dict() if bb else None,
            "win_rate": self.win_rate,
            "resamples": self.resamples,
            "statistically_tied": [c.label for c in self.tied],
            "feasible": [c.as_dict() for c in self.feasible],
            "rejected": [{"config": c.label, "criterion": c.criterion, "reason": c.reason} for c in self.rejected],
            "excluded": self.excluded,
            "notes": self.notes,
            "grid": [_cell_label(c) for c in self.grid],
        }


def render_text(sel: Selection) -> list[str]:
    """The selection as the lines `mpcbench select` prints (choice, confidence, margin, rejected)."""
    cores = f"cores = {sel.cores}" if sel.cores is not None else "all core budgets"
    conds = sorted({c[1] for c in sel.grid})
    lines = [
        f"deadline {sel.deadline_ms:g} ms ({sel.deadline_source}); {cores}; "
        f"{len(sel.candidates)} candidate(s) on {len(sel.grid)} cell(s) each "
        f"(problem x condition x gp_seed x noise_seed x repeat; conditions: {', '.join(conds) or '-'})"
        + (f"; EMULATED target {sel.target_slowdown:g}x slower" if sel.target_slowdown is not None else ""),
        "rule:      " + rule_text(sel.rule) + f" ({sel.rule_source}; docs/selection.md)",
    ]
    if sel.busy_warning:
        lines.append(sel.busy_warning)
    lines += [f"note: {n}" for n in sel.notes]
    ch, ru = sel.choice, sel.runner_up

    def desc(c: Candidate) -> str:
        rm = ", ".join(f"{p} {v:.4f} m" for p, v in sorted(c.pos_rmse.items()))
        med = "-" if c.cycle_median_mean is None else f"{c.cycle_median_mean:.3f}"
        iv = "" if c.interval is None else f" [95% {c.interval[0]:.4f}, {c.interval[1]:.4f}]"
        if c is not ch and c.diff is not None:
            iv += f" (difference to the pick {diff_text(c)})"
        return (
            f"{c.label}: score {c.score:.4f}{iv}, cycle p99 {c.cycle_p99_max:.3f} ms (max over cells), median "
            f"{med} ms; pos RMSE {rm}; " + effort_text(c)
        )

    if ch is not None:
        lines.append("chosen:    " + desc(ch))
        if sel.confidence is not None:
            lines.append(
                sel.confidence.text()
                + (
                    f"; tied with {len(sel.tied)} (equal at the resolution, or a difference interval containing 0): "
                    + ", ".join(c.label for c in sel.tied)
                    if sel.tied
                    else ("; no candidate statistically tied" if sel.confidence.measurable else "")
                )
            )
        elif sel.win_rate is not None:
            lines.append(
                f"confidence: wins {100 * sel.win_rate:.0f} % of {sel.resamples} bootstrap resamples"
                + (
                    f"; statistically tied with {len(sel.tied)}: " + ", ".join(c.label for c in sel.tied)
                    if sel.tied
                    else "; no candidate statistically tied"
                )
            )
        if ch.pooled and ch.pooled.get("n"):
            lines.append("tail:      " + tail_text(ch, len(ch.config) > 4))
        lines.append("baseline:  " + sel.baseline_text())
        lines.append("runner-up: " + (desc(ru) if ru else "none"))
        if sel.scales:
            lines.append(
                "scales:    "
                + "; ".join(
                    f"{p}: " + ", ".join(f"{m} {s:.4g} {BY_NAME[m].unit}" for m, (s, _src) in v.items())
                    for p, v in sorted(sel.scales.items())
                )
            )
        lines.append("margin:    " + sel.margin())
        for c in sel.feasible[2:]:
            lines.append("feasible:  " + desc(c))
    if sel.rejected:
        lines.append(f"rejected ({len(sel.rejected)}):")
        lines += [f"  {c.label}: {c.criterion}: {c.reason}" for c in sel.rejected]
    if sel.excluded:
        lines.append(f"excluded by --cores {sel.cores} ({len(sel.excluded)} rows):")
        lines += [f"  {e}" for e in sel.excluded]
    return lines


def select(
    store: Store,
    deadline_ms: float | None = None,
    cores: int | None = None,
    rule: Rule | None = None,
    rows: list | None = None,
    target_slowdown: float | None = None,
) -> Selection:
    """Apply the rule to every candidate of the store (or of ``rows``, a subset of its rows); see the
    module docstring. ``rule`` None: the store's suite's [select] keys, else the default."""
    deadline_ms, source, rule, rule_source = _deadline_and_rule(store, deadline_ms, rule)
    src = store.runs if rows is None else rows
    target_slowdown, pool = _row_pool(store, src, target_slowdown)
    limits = streak_limits(store)
    from mpcbench.backends.exported import PREFIX as EXPORTED

    # an exported library's rows (docs/export.md) measure a deployment's own artefact beside its presets: never
    # a candidate (its preset carries no pinned model; select among the presets, export the pick)
    exported = sorted({r.get("solver") for r in pool if (r.get("solver") or "").startswith(EXPORTED)})
    pool = [r for r in pool if not (r.get("solver") or "").startswith(EXPORTED)]
    excluded, kept = [], []
    for r in pool:
        if cores is not None and r.cores != cores:
            excluded.append(
                f"{config_label(config_of(r))} on {_cell_label(_cell(r, True))}: measured with cores = {r.cores}"
            )
        else:
            kept.append(r)
    notes = _pool_notes(store, kept)
    if exported:
        notes.append(
            f"not candidates: {', '.join(exported)} (exported libraries, benchmarked beside the presets; a "
            "deployment is chosen among the presets and exported, docs/export.md)"
        )
    grid = sorted({_cell(r, True) for r in kept}, key=lambda c: tuple((v is None, v) for v in c))
    grid_ng = sorted(
        {(p, cond, None, n, rep) for p, cond, _, n, rep in grid}, key=lambda c: tuple((v is None, v) for v in c)
    )
    cands, facts, problems = _candidates(store, kept, grid, grid_ng, rule, deadline_ms, limits, target_slowdown, notes)
    feas = [c for c in cands if c.feasible]
    norm, scored, boot, order, by_id, ranked, conf = _rank(store, feas, rule, facts, problems, notes)
    rejected = sorted((c for c in cands if not c.feasible), key=lambda c: config_sort_key(c.config))
    if target_slowdown is not None:
        notes.append(
            f"real-time rows emulating a computer {target_slowdown:g}x slower than this one (an emulated "
            "target, not a measurement of one): the deadline acts in the closed loop, so candidates are "
            "judged on accuracy under their overrun policy, not on this machine's p99"
        )
    sel = Selection(
        float(deadline_ms),
        source,
        cores,
        ranked + rejected,
        sorted(excluded),
        grid,
        notes,
        rule,
        rule_source,
        target_slowdown=target_slowdown,
        streak_limits=limits,
        scales=norm if rule.normalise != "best" else {},
        confidence=conf,
    )
    if ranked:
        ch = scored[id(ranked[0])]
        sel.tied = [by_id[o.key] for o in scoring.tied_with(ch, order, rule)]
        if boot is not None and boot["resamples"]:
            sel.win_rate, sel.resamples = boot["wins"].get(ch.key, 0.0), boot["resamples"]
        elif conf is not None and conf.measurable:
            sel.win_rate, sel.resamples = conf.win_rate, conf.resamples
    return sel


def _deadline_and_rule(store: Store, deadline_ms, rule) -> tuple:
    """(deadline [ms], where it comes from, rule, where it comes from): the given ones, else the store's suite's."""
    if deadline_ms is None:
        deadline_ms, source = default_deadline(store)
    else:
        if not (isinstance(deadline_ms, (int, float)) and deadline_ms > 0 and math.isfinite(deadline_ms)):
            raise UserError(f"--deadline-ms: expected a number > 0, got {deadline_ms}")
        source = "--deadline-ms"
    rule_source = "given"
    if rule is None:
        rule, rule_source = default_rule(store)
    return deadline_ms, source, rule, rule_source


def _row_pool(store: Store, src: list, target_slowdown) -> tuple:
    """(target slowdown checked, the rows judged): the real-time rows of that slowdown, else the ideal rows."""
    if target_slowdown is not None:
        from mpcbench.control.realtime import check_slowdown

        target_slowdown = check_slowdown(target_slowdown, "--target-slowdown")
        have = sorted({r.target_slowdown for r in store.runs if r.rt_policy and r.target_slowdown})
        if target_slowdown not in have:
            raise UserError(
                f"--target-slowdown: expected one of the store's emulated slowdowns "
                f"({', '.join(f'{v:g}' for v in have) or 'none: the store has no real-time rows'}), "
                f"got {target_slowdown:g}"
            )
        pool = [r for r in src if r.rt_policy and r.target_slowdown == target_slowdown]
    else:
        pool = [r for r in src if not r.rt_policy]
    return target_slowdown, pool


def _pool_notes(store: Store, kept: list) -> list:
    """What the selection says about the rows it judges: damage, mixed core budgets and code, untimed rows."""
    notes = list(store.damage_warning())  # a selection from a damaged store repeats the warning
    budgets = sorted({r.cores for r in kept}, key=lambda v: (v is None, v))
    if len(budgets) > 1:
        notes.append(
            f"rows measured under different core budgets {budgets} are mixed: pass --cores N to compare like with like"
        )
    from mpcbench.harness.store.fingerprint import mixed_fingerprint_note

    mixed = mixed_fingerprint_note(store.runs)
    if mixed:
        notes.append(mixed)
    if any(r.timed is False for r in kept):
        notes.append(
            "some rows were not timed in isolation (timed = false): their cycle times are not deadline evidence"
        )
    return notes


def _candidates(store: Store, kept, grid, grid_ng, rule, deadline_ms, limits, target_slowdown, notes) -> tuple:
    """(every candidate judged against the requirements, the problems' facts, the problems)."""
    by_cfg: dict = {}
    for r in kept:
        if r.controller in REFERENCE_CONTROLLERS:
            continue
        gp = r.controller in GP_CONTROLLERS
        by_cfg.setdefault(config_of(r), {})[_cell(r, gp)] = r
    xci = _xc_index(store)
    realtime = target_slowdown is not None
    problems = sorted({c[0] for c in grid})
    facts = {p: scalemod.problem_facts(store, p) for p in problems}
    reqs = {p: scalemod.requirements_for(rule, facts[p], realtime) for p in problems}
    for p in problems:
        if facts[p].source.startswith("no readable"):
            notes.append(f"{p}: {facts[p].source} (scales and default requirements derive from it)")
    cands = []
    for cfg, cells in by_cfg.items():
        c = Candidate(cfg, cells)
        need = grid if cfg[0] in GP_CONTROLLERS else grid_ng
        c.pooled = scoring.pooled_cycle(store, list(cells.values()))
        c.requirements = _requirement_table(cells, reqs)
        c.criterion, c.reason = _first_failure(
            cfg, cells, need, xci, deadline_ms, store.unkeyed_damage, limits, c.pooled, c.requirements
        )
        c.feasible = not c.criterion
        _summarise(c)
        cands.append(c)
    return cands, facts, problems


def _rank(store: Store, feas: list, rule, facts: dict, problems: list, notes: list) -> tuple:
    """The feasible candidates scored and ranked: (scales, scored, bootstrap, order, by id, ranked, paired
    confidence)."""
    if rule.normalise == "best":
        norm = scoring.normalisers({id(c): c.cells for c in feas}, rule)
        notes.append(
            'normalise = "best": each metric over the best feasible candidate\'s, so the pick depends on which '
            "other candidates ran (docs/selection.md)"
        )
    else:
        norm = {p: scalemod.scales_for(rule, facts[p]) for p in problems}
    scored = {}
    for c in feas:
        c.score = scoring.score(c.cells, norm, rule)
        scored[id(c)] = scoring.Scored(id(c), c.cells, c.M, config_sort_key(c.config), c.score, c.cycle_median_mean)
    boot = scoring.bootstrap(list(scored.values()), norm, rule) if rule.normalise == "best" else None
    for c in feas:
        c.interval = scored[id(c)].interval
    order = scoring.rank(list(scored.values()), rule)
    by_id = {id(c): c for c in feas}
    ranked = [by_id[o.key] for o in order]
    conf = None
    if order and rule.normalise != "best":
        conf = scoring.paired_confidence(list(scored.values()), order[0], norm, rule)
        for o in order:
            c = by_id[o.key]
            c.diff, c.diff_interval, c.diff_method = o.diff, o.diff_interval, o.diff_method
    return norm, scored, boot, order, by_id, ranked, conf


def head_to_head(
    store: Store, deadline_ms: float | None = None, cores: int | None = None, rule: Rule | None = None
) -> dict:
    """condition -> [(controller, its best candidate under that condition alone), ...]: the selection
    rule applied to each condition's rows; per controller its best-ranked configuration (feasible first;
    an infeasible one only when the controller has no feasible configuration there)."""
    out = {}
    conds = sorted({r.condition or "ideal" for r in store.runs}, key=lambda c: (c != "ideal", c))
    for cond in conds:
        rows = [r for r in store.runs if (r.condition or "ideal") == cond]
        sel = select(store, deadline_ms, cores, rule, rows=rows)
        best: dict = {}
        for c in sel.candidates:
            best.setdefault(c.config[0], c)
        out[cond] = sorted(
            best.items(),
            key=lambda kv: (not kv[1].feasible, kv[1].score if kv[1].score is not None else math.inf, kv[0]),
        )
    return out


def config_sort_key(cfg: tuple):
    """Sort key of a configuration (controller, solver, M with None first, overrides)."""
    c, s, m, ov = cfg[:4]
    return (c, s, -1 if m is None else m, ov) + tuple(cfg[4:])
