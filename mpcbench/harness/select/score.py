"""The selection score and its confidence (docs/selection.md), computed from runs.csv rows alone.

Score of a candidate (lower is better), with metric weights ``w_m`` (default: the four tracking
metrics, weight 1) and per-problem scales ``s_m(p)`` fixed before any candidate runs
(`mpcbench.harness.select.scales`):

1. per accuracy sample s = (problem, condition, gp_seed, noise_seed, repeat), the sample score
   ``n_c(s) = sum_m w_m m_c(s) / s_m(p)`` (a weighted sum in scale units);
2. aggregated over repeats and seeds, then over conditions (``mean`` or ``worst`` = max at both
   levels), then the mean over problems.

A candidate's score depends on its own rows only, so removing or adding any other candidate never
changes it, and scores at different deadlines compare. The ranking is a total order: the score at
the rule's ``resolution`` (rounded to a multiple of it), then the lower mean median cycle time, then
the smaller M, then the configuration's name. ``normalise = "best"`` keeps the previous rule (each
metric over the best feasible candidate's mean, ties within 1 % or overlapping intervals): it depends
on the candidate set.

Confidence: the (GP seed, noise seed) pairs of the store are resampled jointly, the same draw for every
candidate and every condition (a condition with a single value on an axis uses that value). For each
candidate, the 95 % interval of its score difference to the pick (`scipy.stats.bootstrap`, paired,
BCa, percentile when BCa is degenerate); the win rate is the share of resamples in which the rule
picks the pick. One seed pair: not measurable.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np

from mpcbench.control.metric_registry import BY_NAME

# the rule's vocabulary, re-exported: `select.selection` reads it as ``score.*``
from mpcbench.harness.plan.rule import AGGREGATES as AGGREGATES
from mpcbench.harness.plan.rule import CONFIDENCE, TIE, Rule
from mpcbench.harness.plan.rule import RULE_KEYS as RULE_KEYS
from mpcbench.harness.plan.rule import DEFAULT_BOOTSTRAP as DEFAULT_BOOTSTRAP
from mpcbench.harness.plan.rule import INTERVAL as INTERVAL
from mpcbench.harness.plan.rule import MAX_BOOTSTRAP as MAX_BOOTSTRAP
from mpcbench.harness.plan.rule import METRICS as METRICS
from mpcbench.harness.plan.rule import parse_select_rule as parse_select_rule


def _agg(values, how: str) -> float:
    v = [x for x in values if x is not None]
    if not v:
        return math.nan
    return max(v) if how == "worst" else sum(v) / len(v)


def _ratio(a: float, b: float) -> float:
    if b <= 0:
        return 1.0 if a <= 0 else math.inf
    return a / b


def normalisers(samples: dict, rule: Rule) -> dict:
    """``normalise = "best"`` only: (problem, condition) -> {metric: best (smallest) candidate mean}.
    ``samples``: candidate -> {(problem, condition, gp_seed, noise_seed, repeat): row}."""
    best: dict = {}
    for cells in samples.values():
        per: dict = {}
        for (p, cond, *_), r in cells.items():
            for m, _w in rule.weights:
                v = BY_NAME[m].value(r)
                if v is not None:
                    per.setdefault((p, cond, m), []).append(v)
        for (p, cond, m), v in per.items():
            mean = sum(v) / len(v)
            cur = best.setdefault((p, cond), {})
            cur[m] = min(cur.get(m, math.inf), mean)
    return best


def denominators(norm: dict, rule: Rule, p, cond) -> dict:
    """metric -> what it is divided by on (problem, condition): the problem's scale, or the best mean."""
    if rule.normalise == "best":
        return norm.get((p, cond), {})
    return {m: s for m, (s, _src) in norm.get(p, {}).items()}


def sample_score(row: dict, denom: dict, rule: Rule) -> float | None:
    """n_c(s): the weighted sum of the row's metrics over their scales (``best``: the weighted mean of
    the ratios to the best candidate's)."""
    acc = 0.0
    for m, w in rule.weights:
        v = BY_NAME[m].value(row)
        if v is None or m not in denom:
            return None
        acc += w * _ratio(v, denom[m])
    return acc / sum(w for _, w in rule.weights) if rule.normalise == "best" else acc


def contributions(row: dict, denom: dict, rule: Rule) -> dict:
    """metric -> w_m m(s) / s_m: each term of the row's sample score (None where absent)."""
    out = {}
    for m, w in rule.weights:
        v = BY_NAME[m].value(row)
        out[m] = None if v is None or m not in denom else w * _ratio(v, denom[m])
    return out


def score(cells: dict, norm: dict, rule: Rule) -> float:
    """The candidate's score over its cells {(p, cond, g, n, rep): row} (a non-GP candidate's carry gp_seed None)."""
    by: dict = {}
    for (p, cond, g, n, rep), r in cells.items():
        by.setdefault((p, cond), {}).setdefault((g, n), []).append(r)
    per_problem: dict = {}
    for (p, cond), seeds in sorted(by.items(), key=lambda kv: str(kv[0])):
        d = denominators(norm, rule, p, cond)
        vals = [_agg([sample_score(r, d, rule) for r in rows], rule.aggregate) for rows in seeds.values() if rows]
        per_problem.setdefault(p, []).append(_agg(vals, rule.aggregate))
    if not per_problem:
        return math.nan
    return sum(_agg(v, rule.aggregate) for v in per_problem.values()) / len(per_problem)


# ---- ranking ----------------------------------------------------------------------------------------
@dataclass
class Scored:
    """What the ranking needs of a feasible candidate (`select.Candidate` carries one of these)."""

    key: object  # anything hashable naming the candidate
    cells: dict  # (p, cond, g, n, rep) -> row
    M: int | None
    sort_key: tuple
    score: float = math.nan
    cycle: float | None = None  # mean of cycle_ms_median over cells [ms]
    interval: tuple | None = None  # "best" rule: bootstrap percentile interval of the score
    diff: float | None = None  # score - the pick's score
    diff_interval: tuple | None = None  # 95 % paired interval of that difference
    diff_method: str = ""
    boot: list = field(default_factory=list)


def tie_order(c: Scored) -> tuple:
    return (c.cycle if c.cycle is not None else math.inf, -1 if c.M is None else c.M, c.score, c.sort_key)


def rounded(v: float, res: float) -> float:
    """The score at the rule's resolution (a multiple of ``res``; ``res`` 0: the score itself)."""
    if not math.isfinite(v) or res <= 0:
        return v
    return float(round(v / res))


def order_key(c: Scored, rule: Rule) -> tuple:
    """The fixed-scale rule's total order: score at the resolution, median cycle time, M, name."""
    return (rounded(c.score, rule.resolution),) + tie_order(c)


def overlaps(a: tuple | None, b: tuple | None) -> bool:
    return a is not None and b is not None and a[0] <= b[1] and b[0] <= a[1]


def rank(cands: list[Scored], rule: Rule | None = None) -> list[Scored]:
    """Fixed scales: sorted by `order_key` (a total order: the pick never depends on the others).
    ``normalise = "best"``: repeatedly the best score, the candidates tied with it (within `TIE` or
    bootstrap intervals overlapping), the tie rule among them."""
    rule = rule or Rule()
    if rule.normalise != "best":
        return sorted(cands, key=lambda c: order_key(c, rule))
    out, rest = [], list(cands)
    while rest:
        best = min(rest, key=lambda c: (c.score, c.sort_key))
        tied = [c for c in rest if c.score <= best.score * (1 + TIE) or overlaps(c.interval, best.interval)]
        tied.sort(key=tie_order)
        out.append(tied[0])
        rest.remove(tied[0])
    return out


def tied_with(chosen: Scored, cands: list[Scored], rule: Rule | None = None) -> list[Scored]:
    """The candidates statistically tied with the chosen one: their paired difference interval contains 0
    (``best``: within `TIE` or intervals overlapping)."""
    rule = rule or Rule()
    if rule.normalise != "best":
        return [
            c
            for c in cands
            if c is not chosen
            and (
                (c.diff_interval is not None and c.diff_interval[0] <= 0 <= c.diff_interval[1])
                or rounded(c.score, rule.resolution) == rounded(chosen.score, rule.resolution)
            )
        ]
    return [
        c
        for c in cands
        if c is not chosen and (c.score <= chosen.score * (1 + TIE) or overlaps(c.interval, chosen.interval))
    ]


# ---- the seed pairs and the paired bootstrap ---------------------------------------------------------
def seed_axes(cands: list[Scored]) -> tuple[list, list]:
    """The store's GP seeds (over GP candidates; [None] when none) and noise seeds, sorted."""
    key = lambda v: (v is None, v)  # noqa: E731
    gps = sorted({g for c in cands for (_p, _c, g, _n, _r) in c.cells if g is not None}, key=key) or [None]
    ns = sorted({n for c in cands for (_p, _c, _g, n, _r) in c.cells}, key=key) or [None]
    return gps, ns


def _matrix(c: Scored, groups: list, pairs: list, norm: dict, rule: Rule) -> np.ndarray:
    """(K, S): the candidate's repeat-aggregated sample score per (problem, condition) group and seed pair;
    an axis on which the group has a single value maps every drawn seed to it; nan where absent."""
    by: dict = {}
    for (p, cond, g, n, _rep), r in c.cells.items():
        by.setdefault((p, cond), {}).setdefault((g, n), []).append(r)
    out = np.full((len(groups), len(pairs)), np.nan)
    for k, (p, cond) in enumerate(groups):
        have = by.get((p, cond), {})
        if not have:
            continue
        gs, ns = {g for g, _ in have}, {n for _, n in have}
        d = denominators(norm, rule, p, cond)
        vals = {gn: _agg([sample_score(r, d, rule) for r in rows], rule.aggregate) for gn, rows in have.items()}
        for j, (g, n) in enumerate(pairs):
            gg = g if g in gs else (next(iter(gs)) if len(gs) == 1 else object())
            nn = n if n in ns else (next(iter(ns)) if len(ns) == 1 else object())
            v = vals.get((gg, nn))
            if v is not None:
                out[k, j] = v
    return out


def _score_of(X: np.ndarray, problems: list, idx: np.ndarray, worst: bool) -> np.ndarray:
    """The score over the drawn seed pairs ``idx`` (any leading shape, pairs on the last axis)."""
    W = X[:, idx]  # (K, ..., S')
    v = W.max(axis=-1) if worst else W.mean(axis=-1)  # (K, ...)
    per: dict = {}
    for k, p in enumerate(problems):
        per.setdefault(p, []).append(v[k])
    tot = [np.max(vs, axis=0) if worst else np.mean(vs, axis=0) for vs in per.values()]
    return np.mean(tot, axis=0)


@dataclass
class Confidence:
    """What the paired bootstrap says about the pick."""

    gp_seeds: int
    noise_seeds: int
    pairs: int
    resamples: int = 0
    win_rate: float | None = None
    method: str = ""  # BCa | percentile (stated per candidate in Scored.diff_method)

    @property
    def measurable(self) -> bool:
        return self.pairs > 1 and self.resamples > 0

    def text(self) -> str:
        g = f"{self.gp_seeds} GP seed{'s' if self.gp_seeds != 1 else ''}"
        n = f"{self.noise_seeds} noise seed{'s' if self.noise_seeds != 1 else ''}"
        if self.pairs <= 1:
            return f"confidence: not measurable ({g}, {n})"
        if not self.resamples:
            return f"confidence: not computed ([select] bootstrap = 0; {g}, {n})"
        return (
            f"confidence: the rule picks it in {100 * (self.win_rate or 0.0):.0f} % of {self.resamples} paired "
            f"resamples of the {self.pairs} (GP seed, noise seed) pairs ({g}, {n})"
        )


def paired_confidence(cands: list[Scored], pick: Scored, norm: dict, rule: Rule) -> Confidence:
    """Fill each candidate's ``diff`` / ``diff_interval`` (score - the pick's, 95 % paired interval) and
    return the win rate; deterministic under ``rule.bootstrap_seed``."""
    from scipy import stats

    gps, ns = seed_axes(cands)
    pairs = [(g, n) for g in gps for n in ns]
    conf = Confidence(len([g for g in gps if g is not None]) or 1, len(ns), len(pairs))
    for c in cands:
        c.diff = c.score - pick.score
        c.diff_interval, c.diff_method = None, ""
    if len(pairs) <= 1 or rule.bootstrap <= 0:
        return conf
    groups = sorted({(p, cond) for c in cands for (p, cond, *_r) in c.cells}, key=str)
    problems = [p for p, _ in groups]
    worst = rule.aggregate == "worst"
    X = {id(c): _matrix(c, groups, pairs, norm, rule) for c in cands}
    XL = X[id(pick)]
    idx = np.arange(len(pairs))
    for c in cands:
        if c is pick:
            c.diff_interval, c.diff_method = (0.0, 0.0), "the pick"
            continue
        Xc = X[id(c)]

        def stat(a, b, axis=-1, Xc=Xc):
            return _score_of(Xc, problems, np.asarray(a, int), worst) - _score_of(
                XL, problems, np.asarray(b, int), worst
            )

        per_pair = _score_of(Xc, problems, idx[:, None], worst) - _score_of(XL, problems, idx[:, None], worst)
        if np.all(np.isfinite(per_pair)) and np.ptp(per_pair) == 0:  # the same difference on every pair
            c.diff_interval, c.diff_method = (float(c.diff), float(c.diff)), "constant over seed pairs"
            continue
        for method in ("BCa", "percentile"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = stats.bootstrap(
                    (idx, idx),
                    stat,
                    paired=True,
                    vectorized=True,
                    n_resamples=rule.bootstrap,
                    confidence_level=CONFIDENCE,
                    method=method,
                    random_state=np.random.default_rng(rule.bootstrap_seed),
                )
            lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
            if math.isfinite(lo) and math.isfinite(hi):
                c.diff_interval, c.diff_method = (lo, hi), method
                break
    # the win rate: the rule applied to every candidate's score on the same draws
    rng = np.random.default_rng(rule.bootstrap_seed)
    draws = rng.integers(0, len(pairs), (rule.bootstrap, len(pairs)))
    S = np.array([_score_of(X[id(c)], problems, draws, worst) for c in cands])  # (C, B)
    static = sorted(range(len(cands)), key=lambda i: tie_order(cands[i]))
    pos = np.empty(len(cands))
    pos[static] = np.arange(len(cands))
    R = np.where(np.isfinite(S), S, np.inf)
    if rule.resolution > 0:
        R = np.where(np.isfinite(R), np.round(R / rule.resolution), np.inf)
    order = np.lexsort((np.broadcast_to(pos[:, None], R.shape), R), axis=0)
    winners = order[0]
    conf.resamples = rule.bootstrap
    conf.win_rate = float(np.mean(winners == cands.index(pick)))
    conf.method = "paired bootstrap over (GP seed, noise seed) pairs"
    return conf


def bootstrap(cands: list[Scored], norm: dict, rule: Rule) -> dict:
    """``normalise = "best"`` only (the previous rule): fill each candidate's ``interval`` (percentile
    interval of its resampled score, seed pairs drawn jointly); returns {"resamples", "wins"}."""
    B = rule.bootstrap
    if B <= 0 or not cands:
        return {"resamples": 0, "wins": {}}
    gps, ns = seed_axes(cands)
    pairs = [(g, n) for g in gps for n in ns]
    groups = sorted({(p, cond) for c in cands for (p, cond, *_r) in c.cells}, key=str)
    problems = [p for p, _ in groups]
    worst = rule.aggregate == "worst"
    draws = np.random.default_rng(rule.bootstrap_seed).integers(0, len(pairs), (B, len(pairs)))
    S = np.array([_score_of(_matrix(c, groups, pairs, norm, rule), problems, draws, worst) for c in cands])
    wins: dict = {}
    for b in range(B):
        sc = S[:, b]
        best = np.nanmin(sc) if np.isfinite(sc).any() else np.nan
        tied = [i for i in range(len(cands)) if sc[i] <= best * (1 + TIE)]
        if tied:
            w = min(tied, key=lambda i: tie_order(cands[i]))
            wins[cands[w].key] = wins.get(cands[w].key, 0) + 1
    for ci, c in enumerate(cands):
        c.boot = [float(v) for v in S[ci]]
        c.interval = tuple(float(v) for v in np.percentile(S[ci], INTERVAL)) if np.isfinite(S[ci]).all() else None
    return {"resamples": B, "wins": {k: v / B for k, v in wins.items()}}


# ---- beside the score: effort, saturation, pooled tail of the cycle time --------------------------------
def effort(cells: dict) -> dict:
    """Mean RMS thrust [N] and the share of saturated steps over the candidate's rows (None when absent)."""
    rows = list(cells.values())
    th = [r.thrust_rms_N for r in rows if r.thrust_rms_N is not None]
    st = sum(r.steps or 0 for r in rows)
    sat = sum(r.saturated_steps or 0 for r in rows)
    return {"thrust_rms_N": sum(th) / len(th) if th else None, "saturated_share": sat / st if st else None}


def p99_upper_bound(a: np.ndarray, q: float = 0.99, level: float = CONFIDENCE) -> float | None:
    """Distribution-free upper confidence bound of the q-quantile: the smallest order statistic X_(k) with
    P(Binomial(n, q) <= k - 1) >= level (None when n is too small: n < log(1 - level) / log(q), 299 for p99)."""
    from scipy import stats

    n = int(a.size)
    if n == 0:
        return None
    k = int(stats.binom.ppf(level, n, q)) + 1  # smallest k with cdf(k - 1) >= level
    while k > 1 and stats.binom.cdf(k - 2, n, q) >= level:
        k -= 1
    if k > n:
        return None
    return float(np.sort(a)[k - 1])


def step_cycles(store, row) -> list | None:
    """The per-step cycle times (step + GP refit, steps k >= 1) [ms] of one row, None without a per-step file
    (cached on the store)."""
    import csv

    cache = store.__dict__.setdefault("_step_cycles", {})
    path = store.steps_csv(row)
    if path in cache:
        return cache[path]
    vals: list | None = None
    if path.is_file():
        vals = []
        with open(path, newline="", encoding="utf-8") as fh:
            for i, rec in enumerate(csv.DictReader(fh)):
                if i == 0 or rec.get("step_ms") in (None, ""):
                    continue
                refit = rec.get("gp_refit_ms") or ""
                vals.append(float(rec["step_ms"]) + (float(refit) if refit else 0.0))
    cache[path] = vals
    return vals


def pooled_cycle(store, rows: list[dict]) -> dict:
    """p99 and p99.9 of the cycle time (step + GP refit, steps k >= 1) pooled over every timed row's per-step
    file (every row when none is timed), the p99's 95 % order-statistic upper bound, and the sample count; rows
    without a per-step file are counted as missing, rows not timed beside timed ones are left out."""
    timed = [r for r in rows if r.timed is not False]
    untimed = len(rows) - len(timed)
    vals, missing = [], 0
    for r in timed or rows:  # accuracy-only rows (timed = false) are no timing evidence beside timed ones
        v = step_cycles(store, r)
        if v is None:
            missing += 1
            continue
        vals += v
    base = {"missing_files": missing, "untimed_rows": untimed if timed else 0}
    if not vals:
        return {"n": 0, "p99": None, "p999": None, "p99_upper": None, **base}
    a = np.asarray(vals)
    return {
        "n": int(a.size),
        "p99": float(np.percentile(a, 99)),
        "p999": float(np.percentile(a, 99.9)),
        "p99_upper": p99_upper_bound(a),
        **base,
    }
