"""Verdicts of `mpcbench compare`: per cell and metric, is B (after) different from A (before), and is
the difference a regression?

A cell is the store key without suite and repeat (`CELL`); its repeats are the samples.

Timing (``cycle_ms_median`` of each repeat [ms], gated by default; ``cycle_ms_p99`` when asked: the p99 of
80-200 steps is close to a maximum, its per-repeat spread is 2.4x the median's and gating it beside the median
detects less, measured in reports/gate/aa.md): the per-step samples of one run are autocorrelated (warm
starts, caches, the machine's state), so they are not evidence on their own; the unit is the repeat. On the logarithms of the per-repeat values, Welch's
two-sample statistic gives the ratio of geometric means B / A and its standard error with
Welch-Satterthwaite degrees of freedom. The gate's question is "slower by more than the threshold",
so each (cell, metric) carries two one-sided hypotheses about the ratio rho with the threshold T
(``max_slowdown``):

- slower: H0 rho <= T against rho > T, p = P(t_df > (log ratio - log T) / se);
- faster: H0 rho >= 1 / T against rho < 1 / T (mirror image).

The family is every decided (cell, metric) of the comparison, one family per direction, controlled
by Holm's step-down method at level ``alpha`` (family-wise error, valid under any dependence
between the tests: the median and p99 of one cell, and cells benched in one run, are correlated).
With ``variance = "moderated"`` (the default; ``per-cell``: Welch / paired t of each cell alone) each
cell's variance of the log values (pooled over both sides, or of the paired log ratios) is shrunk to
a prior fitted to the family's cells of that metric (Smyth's empirical Bayes, limma's moderated t):
more degrees of freedom when the cells' variances are alike, the cell's own when they are not.
Verdicts:

- ``slower``: the Holm-adjusted slower p < alpha, i.e. the one-sided lower confidence bound of the
  ratio at the hypothesis' Holm level exceeds T (``lo_family``);
- ``faster``: the same for the upper bound below 1 / T;
- ``same``: the one-sided (1 - alpha) bounds ``lo``, ``hi`` both lie inside [1 / T, T]
  (equivalence: two one-sided tests);
- ``noise``: neither (the ratio may be beyond the band but the repeats do not show it beyond doubt);
- ``untimed (accuracy role)``: rows with timed = false (accuracy cells, no timing by design);
- ``not decidable``: fewer than ``min_repeats`` (2) finished repeats on a side, fewer than that left
  once the rows timed on a busy machine are left out
  (`mpcbench.util.busy`, the one rule bench, select and report use; paired: their rounds go;
  ``include_busy`` keeps them), or the stores come from different machines
  (skipped unless allowed; then the verdict is marked).

Accuracy (``pos_rmse`` [m], ``yaw_rmse`` [rad], mean over finished repeats): closed-loop runs are
deterministic given the seeds (repeats vary only timing), so there is no significance test; a
tolerance test as in ``numpy.isclose``: ``less-accurate`` when B - A > abs_tol + rel_tol * |A|,
``more-accurate`` when A - B exceeds the same, else ``same``.

Status: ``run_status`` done -> anything else on some repeat, more solver failures or fallbacks per repeat,
and a cross-check pass -> fail/error or a new fail (`crosscheck_changes`) are regressions of their own.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from mpcbench.control.metric_registry import COMPARED
from mpcbench.harness.store import schema
from mpcbench.harness.store.rows import RunRow
from mpcbench.harness.report.gate_stats import (
    _gmean,
    fit_prior_variance,
    holm,
    log_ratio_stats,
    moderated_variance,
    one_sided_bound,
    one_sided_p,
    paired_log_stats,
    pooled_log_stats,
)
from mpcbench.harness.report.gate_stats import welch_log as welch_log
from mpcbench.harness.report.crosscheck_changes import cell_of, crosscheck_one_side, crosscheck_verdicts, sort_key
from mpcbench.harness.report.gate_machine import machine_differences, machine_signature
from mpcbench.harness.report.gate_machine import CALIBRATION_RATIO as CALIBRATION_RATIO

CELL = schema.CELL_KEY  # the store key without suite and repeat (`rows.RunKey.cell`)
XC_CELL = schema.CROSSCHECK_CELL_KEY  # the cross-check key without the suite (`rows.CrosscheckKey.cell`)
TIMING_METRICS = {"median": "cycle_ms_median", "p99": "cycle_ms_p99"}
ACCURACY_METRICS = dict(COMPARED)  # metric -> unit (`control.metric_registry`)
UNTIMED = "untimed (accuracy role)"  # the timing verdict of a cell with timed = false: no timing by design
CATEGORIES = ("slower", "less-accurate", "new-failures", "fallbacks", "crosscheck", "missing-cells", "undecided")
DEFAULT_FAIL_ON = ("slower", "less-accurate", "new-failures", "fallbacks", "crosscheck", "undecided")
TEST_NAME = (
    "one-sided t-tests on log per-repeat values against the threshold (slower: ratio > max_slowdown; "
    "faster: ratio < 1 / max_slowdown), Holm's step-down over every (cell, metric) of each direction; "
    "variance: moderated (each cell's log variance shrunk to the family's, Smyth 2004) or per-cell (Welch "
    "unpaired, paired t); bounds: one-sided t bounds of the ratio of geometric means"
)
VARIANCES = ("per-cell", "moderated")  # moderated: each cell's log variance shrunk to the family's (Smyth 2004)
FAMILY = "holm"  # the multiplicity control of the timing family (docs/compare.md says why)


@dataclass
class Thresholds:
    max_slowdown: float = 1.10  # B / A beyond which a significant slowdown is a regression
    alpha: float = 0.05  # significance level of the timing test
    min_repeats: int = 2  # finished repeats per side needed for a timing verdict
    include_busy: bool = False  # judge rows flagged busy (`mpcbench.util.busy`) too
    max_rmse_increase: float = 0.0005  # absolute tolerance of pos_rmse [m]
    max_yaw_rmse_increase: float = 0.002  # absolute tolerance of yaw_rmse [rad]
    rmse_rel: float = 0.05  # relative tolerance of both RMSEs (fraction of A)
    timing_metrics: tuple = ("median",)  # gated; p99 only when asked (its power: reports/gate/aa.md)
    variance: str = "moderated"  # moderated: empirical Bayes over the family (VARIANCES); per-cell: Welch / paired t

    def abs_tol(self, metric: str) -> float:
        return self.max_rmse_increase if metric == "pos_rmse" else self.max_yaw_rmse_increase


@dataclass
class Verdict:
    metric: str
    verdict: str  # faster | slower | same | noise | not decidable | less-accurate | ...
    a: float | None = None
    b: float | None = None
    ratio: float | None = None  # timing: B / A (geometric means); accuracy: None
    lo: float | None = None  # timing: interval of the ratio
    hi: float | None = None
    p: float | None = None  # timing: the Holm-adjusted p of the direction of the ratio (slower if > 1)
    p_slower: float | None = None  # timing: one-sided p of H0 ratio <= max_slowdown (unadjusted)
    p_faster: float | None = None  # timing: one-sided p of H0 ratio >= 1 / max_slowdown (unadjusted)
    lo_family: float | None = None  # timing: lower bound at the hypothesis' Holm level (slower iff > threshold)
    hi_family: float | None = None  # timing: upper bound at the hypothesis' Holm level (faster iff < 1 / threshold)
    df: float | None = None  # timing: Welch-Satterthwaite degrees of freedom
    se: float | None = None  # timing: standard error of the log ratio
    s2: float | None = None  # timing (variance moderated): the cell's own variance of the log values
    s2_df: float | None = None  # its degrees of freedom (na + nb - 2, or rounds - 1 paired)
    s2_factor: float | None = None  # se^2 = variance x this (1/na + 1/nb, or 1/rounds paired)
    paired: bool = False  # timing: from the rounds of one interleaved session (else two unpaired stores)
    change: float | None = None  # accuracy: B - A
    n: tuple = (0, 0)
    why: str = ""  # not decidable / marks
    regression: str | None = None  # the category when this is a regression


@dataclass
class CellResult:
    cell: tuple
    verdicts: list[Verdict] = field(default_factory=list)
    status: list[Verdict] = field(default_factory=list)
    fingerprints: tuple = ((), ())

    def get(self, metric: str) -> Verdict | None:
        return next((v for v in self.verdicts if v.metric == metric), None)

    @property
    def regressions(self) -> list[Verdict]:
        return [v for v in self.verdicts + self.status if v.regression]

    @property
    def failed(self) -> bool:
        """B has new failures in this cell (errors, crashes, more failed steps): its timing is not a speed-up."""
        return any(v.regression == "new-failures" for v in self.status)


def group_cells(rows: list[RunRow]) -> dict:
    out: dict = {}
    for r in rows:
        out.setdefault(cell_of(r), []).append(r)
    return out


def is_busy(row: RunRow) -> bool:
    """The row was timed on a busy machine (`mpcbench.util.busy.is_busy`, the one rule)."""
    from mpcbench.util import busy

    return busy.is_busy(row)


def timing_verdict(
    metric: str,
    ra: list[RunRow],
    rb: list[RunRow],
    th: Thresholds,
    machine_skip: str | None,
    machine_mark: str | None,
    paired: bool = False,
) -> Verdict:
    """The statistics of one (cell, metric) and its family-free verdict: ``not decidable`` with the
    reason, else ``same`` / ``noise`` with the unadjusted one-sided p of each direction filled in;
    `judge_family` turns the members of the family into ``slower`` / ``faster``."""
    col = TIMING_METRICS[metric]
    if any(r.timed is False for r in ra + rb):  # an accuracy cell: no timing by design
        return Verdict(metric, UNTIMED, why="timed = false: an accuracy cell, not timed by design")
    left_out = ""
    if not th.include_busy:  # rows timed on a busy machine are not evidence (paired: their rounds go)
        busy_a = [r for r in ra if is_busy(r)]
        busy_b = [r for r in rb if is_busy(r)]
        if busy_a or busy_b:
            gone = {r.repeat for r in busy_a + busy_b} if paired else set()
            ra = [r for r in ra if not is_busy(r) and r.repeat not in gone]
            rb = [r for r in rb if not is_busy(r) and r.repeat not in gone]
            left_out = f"busy rows left out: {len(busy_a)} in A, {len(busy_b)} in B (util.busy)"
    a = [getattr(r, col) for r in ra if getattr(r, col) is not None and getattr(r, col) > 0]
    b = [getattr(r, col) for r in rb if getattr(r, col) is not None and getattr(r, col) > 0]
    v = Verdict(metric, "not decidable", a=_gmean(a), b=_gmean(b), n=(len(a), len(b)), why=left_out)
    if v.a is not None and v.b is not None:
        v.ratio = v.b / v.a
    if machine_skip:
        v.why = machine_skip
        return v
    if min(len(a), len(b)) < th.min_repeats:
        v.why = (
            (f"measured on a busy machine: {left_out}; " if left_out else "")
            + f"{min(len(a), len(b))} finished repeat(s) on a side (at least {th.min_repeats} needed)"
            + ("; --include-busy judges them" if left_out else "")
        )
        return v
    if paired:  # rounds of one interleaved session: the rows of a round share the machine's state
        ia = {r.repeat: getattr(r, col) for r in ra if getattr(r, col) is not None and getattr(r, col) > 0}
        ib = {r.repeat: getattr(r, col) for r in rb if getattr(r, col) is not None and getattr(r, col) > 0}
        pairs = [(ia[k], ib[k]) for k in sorted(set(ia) & set(ib), key=str)]
        if len(pairs) < th.min_repeats:
            v.why = f"{len(pairs)} paired round(s) (at least {th.min_repeats} needed)"
            return v
        d, v.se, v.df = paired_log_stats(pairs)
        v.n, v.paired = (len(pairs), len(pairs)), True
        if th.variance == "moderated":
            v.s2, v.s2_df, v.s2_factor = (
                v.se**2 * len(pairs),
                v.df if math.isfinite(v.df) else len(pairs) - 1.0,
                1.0 / len(pairs),
            )
    elif th.variance == "moderated":  # equal variances on the log scale (a slowdown is a factor)
        d, v.s2, v.s2_df, v.s2_factor = pooled_log_stats(a, b)
        v.se, v.df = math.sqrt(v.s2 * v.s2_factor), v.s2_df
    else:
        d, v.se, v.df = log_ratio_stats(a, b)
    v.ratio = math.exp(d)
    _one_sided(v, d, th)
    if machine_mark:
        v.why = (v.why + "; " if v.why else "") + machine_mark
    return v


def _one_sided(v: Verdict, d: float, th: Thresholds) -> None:
    """The (1 - alpha) one-sided bounds, the unadjusted one-sided p of each direction and the family-free
    verdict (``same`` / ``noise``) of log ratio ``d`` with ``v.se`` and ``v.df``."""
    assert v.se is not None and v.df is not None
    lt = math.log(th.max_slowdown)
    v.lo = one_sided_bound(d, v.se, v.df, th.alpha, "lower")
    v.hi = one_sided_bound(d, v.se, v.df, th.alpha, "upper")
    v.p_slower = one_sided_p(d, v.se, v.df, lt, "slower")
    v.p_faster = one_sided_p(d, v.se, v.df, -lt, "faster")
    v.verdict = "same" if 1 / th.max_slowdown < v.lo and v.hi < th.max_slowdown else "noise"


def moderate(verdicts: list[Verdict], th: Thresholds) -> None:
    """Per timing metric, each decided cell's log variance shrunk to the family's (`fit_prior_variance`,
    `moderated_variance`): se, df, bounds and one-sided p recomputed; says the prior in ``why``. A family
    of fewer than 3 cells keeps its own variances. Changes the verdicts in place."""
    for metric in {v.metric for v in verdicts}:
        fam = [v for v in verdicts if v.metric == metric and v.s2 is not None and v.ratio]
        d0, s02 = fit_prior_variance([float(v.s2 or 0.0) for v in fam], [float(v.s2_df or 0.0) for v in fam])
        if d0 <= 0:
            continue
        total = sum(float(v.s2_df or 0.0) for v in fam)
        for v in fam:
            post, v.df = moderated_variance(float(v.s2 or 0.0), float(v.s2_df or 0.0), d0, s02, total)
            v.se = math.sqrt(post * float(v.s2_factor or 0.0))
            _one_sided(v, math.log(float(v.ratio or 1.0)), th)
            note = f"variance moderated over {len(fam)} cells (prior df {d0:.3g}, prior sd {math.sqrt(s02):.3g})"
            v.why = note + ("; " + v.why if v.why else "")


def judge_family(verdicts: list[Verdict], th: Thresholds) -> None:
    """Holm's step-down over every decided timing verdict, one family per direction, at ``th.alpha``:
    ``slower`` (a regression) / ``faster`` where the adjusted p is below alpha; sets ``p`` (the adjusted
    p of the ratio's direction), ``lo_family`` / ``hi_family`` (the bounds at each hypothesis' Holm
    level) and says the family in ``why``. Changes the verdicts in place."""
    if th.variance == "moderated":
        moderate(verdicts, th)
    fam = [v for v in verdicts if v.p_slower is not None and v.p_faster is not None]
    if not fam:
        return
    m = len(fam)
    adj_s, div_s = holm([float(v.p_slower or 0.0) for v in fam])
    adj_f, div_f = holm([float(v.p_faster or 0.0) for v in fam])
    for v, ps, ds, pf, dff in zip(fam, adj_s, div_s, adj_f, div_f):
        assert v.ratio is not None and v.se is not None and v.df is not None
        d = math.log(v.ratio)
        v.lo_family = one_sided_bound(d, v.se, v.df, th.alpha / ds, "lower")
        v.hi_family = one_sided_bound(d, v.se, v.df, th.alpha / dff, "upper")
        v.p = ps if v.ratio >= 1.0 else pf
        note = ""
        if ps < th.alpha:
            v.verdict, v.regression = "slower", "slower"
            note = (
                f"lower bound {v.lo_family:.3f} > {th.max_slowdown:g} at Holm level {th.alpha:g}/{ds} ({m} hypotheses)"
            )
        elif pf < th.alpha:
            v.verdict = "faster"
            note = (
                f"upper bound {v.hi_family:.3f} < 1/{th.max_slowdown:g} at Holm level {th.alpha:g}/{dff} "
                f"({m} hypotheses)"
            )
        elif v.verdict == "noise" and v.ratio > th.max_slowdown:
            note = f"ratio above {th.max_slowdown:g} but lower bound {v.lo_family:.3f} not (Holm, {m} hypotheses)"
        if note:
            v.why = note + ("; " + v.why if v.why else "")


def accuracy_verdict(metric: str, ra: list[RunRow], rb: list[RunRow], th: Thresholds) -> Verdict:
    a = [getattr(r, metric) for r in ra if getattr(r, metric) is not None]
    b = [getattr(r, metric) for r in rb if getattr(r, metric) is not None]
    v = Verdict(metric, "not decidable", n=(len(a), len(b)))
    if not a or not b:
        v.why = "no finished repeat on a side"
        return v
    v.a, v.b = float(np.mean(a)), float(np.mean(b))
    v.change = v.b - v.a
    tol = th.abs_tol(metric) + th.rmse_rel * abs(v.a)
    if v.change > tol:
        v.verdict, v.regression = "less-accurate", "less-accurate"
    elif -v.change > tol:
        v.verdict = "more-accurate"
    else:
        v.verdict = "same"
    v.why = f"tolerance {tol:.3g} {ACCURACY_METRICS[metric]}"
    return v


def _per_repeat(rows: list[RunRow], col: str) -> float | None:
    v = [getattr(r, col) for r in rows if r.run_status == "done" and getattr(r, col) is not None]
    return float(np.mean(v)) if v else None


def status_verdicts(ra: list[RunRow], rb: list[RunRow]) -> list[Verdict]:
    """run_status, failures and fallbacks of the cell (A -> B); regressions carry their category."""
    out = []
    sa = sorted({r.run_status or "?" for r in ra})
    bad_b = [r for r in rb if r.run_status != "done"]
    if all(r.run_status == "done" for r in ra) and bad_b:
        what = sorted({r.run_status or "?" for r in bad_b})
        err = next((r.error for r in bad_b if r.error), "")
        out.append(
            Verdict(
                "run_status",
                "done -> " + "/".join(what),
                n=(len(ra), len(rb)),
                why=f"{len(bad_b)} of {len(rb)} repeat(s)" + (f": {err[:120]}" if err else ""),
                regression="new-failures",
            )
        )
    elif any(r.run_status != "done" for r in ra) and not bad_b and rb:
        out.append(Verdict("run_status", "/".join(sa) + " -> done", n=(len(ra), len(rb))))
    for col, cat in (("failures", "new-failures"), ("fallbacks", "fallbacks")):
        a, b = _per_repeat(ra, col), _per_repeat(rb, col)
        if a is None or b is None or a == b:
            continue
        out.append(
            Verdict(
                col,
                "more" if b > a else "fewer",
                a=a,
                b=b,
                change=b - a,
                n=(len(ra), len(rb)),
                why="per finished repeat",
                regression=cat if b > a else None,
            )
        )
    return out


# ---- everything ------------------------------------------------------------------------------------------
def compare_cells(A, B, th: Thresholds, allow_machine_change: bool = False, paired: bool = False) -> dict:
    """Verdicts for every cell in both stores, cross-check changes, cells in one store only."""
    ga = group_cells(A.runs)
    gb = group_cells(B.runs)
    diffs = machine_differences(machine_signature(A), machine_signature(B))
    skip = mark = None
    if diffs and not allow_machine_change:
        skip = "different machines (--allow-machine-change compares them)"
    elif diffs:
        mark = "across machines (--allow-machine-change)"
    cells = []
    for k in sorted(set(ga) & set(gb), key=sort_key):
        ra, rb = ga[k], gb[k]
        da = [r for r in ra if r.run_status == "done"]
        db = [r for r in rb if r.run_status == "done"]
        c = CellResult(
            k,
            fingerprints=(
                tuple(sorted({r.code_fingerprint or "unknown" for r in ra})),
                tuple(sorted({r.code_fingerprint or "unknown" for r in rb})),
            ),
        )
        c.verdicts = [timing_verdict(m, da, db, th, skip, mark, paired) for m in th.timing_metrics]
        c.verdicts += [accuracy_verdict(m, da, db, th) for m in ACCURACY_METRICS]
        c.status = status_verdicts(ra, rb)
        cells.append(c)
    judge_family([v for c in cells for v in c.verdicts if v.metric in TIMING_METRICS], th)
    return {
        "cells": cells,
        "crosscheck": crosscheck_verdicts(A.crosschecks, B.crosschecks),
        "crosscheck_one_side": crosscheck_one_side(A.crosschecks, B.crosschecks),
        "only_a": sorted(set(ga) - set(gb), key=sort_key),
        "only_b": sorted(set(gb) - set(ga), key=sort_key),
        "machine_differences": diffs,
        "machine_skipped": bool(skip),
        "machine_marked": bool(mark),
        "paired": paired,
    }


def timing_judged(res: dict, th: Thresholds) -> tuple[int, int, int]:
    """(cells with every timing metric decided, cells with some timing metric decided, cells compared)."""
    full = some = 0
    for c in res["cells"]:
        dec = [v.p is not None for v in c.verdicts if v.metric in th.timing_metrics]
        full += bool(dec) and all(dec)
        some += any(dec)
    return full, some, len(res["cells"])


def undecided(res: dict, th: Thresholds) -> list[dict]:
    """What the comparison could not judge (category ``undecided``): no cell in both stores, cells of A
    missing in B (one entry each), no timing verdict decided at all (with the commonest reason)."""
    out = []
    if not res["cells"]:
        out.append({"cell": None, "metric": "cells", "verdict": "no cell in both stores", "kind": "cells"})
    for k in res["only_a"]:
        out.append({"cell": k, "metric": "cell", "verdict": "only in A (missing in B)", "kind": "missing"})
    if res["cells"] and th.timing_metrics and timing_judged(res, th)[1] == 0:
        why = [v.why for c in res["cells"] for v in c.verdicts if v.metric in th.timing_metrics and v.why]
        top = max(dict.fromkeys(why), key=why.count) if why else "no timing column"  # a tie: the first seen
        out.append(
            {"cell": None, "metric": "timing", "verdict": f"no timing verdict decided ({top})", "kind": "timing"}
        )
    return out


def regressions(
    res: dict,
    fail_on: tuple,
    require_same_cells: bool,
    th: Thresholds | None = None,
    allow_undecided: bool = False,
    allow_missing_cells: bool = False,
) -> list[dict]:
    """Every regression found, with its category; only those in ``fail_on`` (plus missing cells with
    ``require_same_cells``) fail the gate (``gates`` says which). ``undecided`` entries gate whenever
    ``fail_on`` is not empty, unless allowed: ``allow_missing_cells`` for cells of A missing in B,
    ``allow_undecided`` for the rest."""
    out = []
    for c in res["cells"]:
        for v in c.regressions:
            out.append(
                {
                    "category": v.regression,
                    "cell": c.cell,
                    "metric": v.metric,
                    "verdict": v.verdict,
                    "gates": v.regression in fail_on,
                }
            )
    for x in res["crosscheck"]:
        if x["regression"]:
            out.append(
                {
                    "category": "crosscheck",
                    "cell": x["cell"],
                    "metric": "crosscheck",
                    "verdict": f"{x['a'] or 'absent'} -> {x['b']}",
                    "gates": "crosscheck" in fail_on,
                }
            )
    for u in undecided(res, th or Thresholds()):
        if u["kind"] == "missing" and require_same_cells:
            continue  # reported as missing-cells below
        allowed = allow_missing_cells if u["kind"] == "missing" else allow_undecided
        out.append(
            {
                "category": "undecided",
                "cell": u["cell"],
                "metric": u["metric"],
                "verdict": u["verdict"] + (" (allowed)" if allowed else ""),
                "gates": bool(fail_on) and not allowed,  # any gate (not --fail-on none) fails what it cannot judge
            }
        )
    if require_same_cells:
        for side, cells in (("A", res["only_a"]), ("B", res["only_b"])):
            for k in cells:
                out.append(
                    {
                        "category": "missing-cells",
                        "cell": k,
                        "metric": "cell",
                        "verdict": f"only in {side}",
                        "gates": True,
                    }
                )
    return out


def verdict_dict(v: Verdict) -> dict:
    d = asdict(v)
    d["n"] = list(v.n)
    if v.df is not None and not math.isfinite(v.df):
        d["df"] = None  # exact (zero spread on both sides): strict JSON has no infinity
    return d
