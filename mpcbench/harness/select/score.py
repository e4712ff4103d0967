"""The selection score and its confidence (docs/selection.md), computed from runs.csv rows alone.

Score of a candidate (lower is better), with metric weights ``w_m`` over ``pos_rmse``,
``yaw_rmse``, ``pos_me``, ``yaw_me`` (default: all four, weight 1):

1. per accuracy sample s = (problem, condition, gp_seed, noise_seed, repeat) and metric m, the
   row's value ``m_c(s)``, divided by ``best_m(problem, condition)``: the smallest, over the
   feasible candidates, of their mean of ``m`` over that problem and condition's samples;
2. ``n_c(s) = sum_m w_m m_c(s) / best_m / sum_m w_m``;
3. aggregated over repeats and seeds, then over conditions (``mean`` or ``worst`` = max at both
   levels), then the mean over problems.

Confidence: a paired, seeded bootstrap. Each resample draws, per (problem, condition), GP seeds
and noise seeds with replacement (independently; the samples are their product) (the accuracy's sources of variation; accuracy does not change
between timing repeats) and, per cell, repeats with replacement (for the cycle time); every
candidate is scored on the same draw with the normalisers fixed at the full-data values. A
candidate's 95 % interval is the 2.5-97.5 percentile range of its resampled scores; candidates
whose interval overlaps the best one's (or whose score is within `TIE` of it) are statistically
tied, and the tie rule (lower mean median cycle time, then smaller M) picks among them. The win
rate is the share of resamples in which the same rule, applied to the resampled scores
(within `TIE`) and cycle times, picks the chosen candidate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


# the rule's vocabulary, re-exported: `select.selection` reads it as ``score.*``
from mpcbench.harness.plan.rule import AGGREGATES as AGGREGATES
from mpcbench.harness.plan.rule import DEFAULT_BOOTSTRAP as DEFAULT_BOOTSTRAP
from mpcbench.harness.plan.rule import INTERVAL, TIE, Rule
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
    """(problem, condition) -> {metric: best (smallest) candidate mean}. ``samples``: candidate ->
    {(problem, condition, gp_seed, noise_seed, repeat): row}."""
    best: dict = {}
    for cells in samples.values():
        per: dict = {}
        for (p, cond, *_), r in cells.items():
            for m, _w in rule.weights:
                if r.get(m) is not None:
                    per.setdefault((p, cond, m), []).append(r[m])
        for (p, cond, m), v in per.items():
            mean = sum(v) / len(v)
            cur = best.setdefault((p, cond), {})
            cur[m] = min(cur.get(m, math.inf), mean)
    return best


def sample_score(row: dict, norm: dict, rule: Rule) -> float | None:
    """n_c(s): the weighted mean of the row's metrics over their normalisers."""
    tot = sum(w for _, w in rule.weights)
    acc = 0.0
    for m, w in rule.weights:
        if row.get(m) is None or m not in norm:
            return None
        acc += w * _ratio(row[m], norm[m])
    return acc / tot


def score(cells: dict, norm: dict, rule: Rule) -> float:
    """The candidate's score over its cells {(p, cond, g, n, rep): row} (a non-GP candidate's carry gp_seed None)."""
    by: dict = {}
    for (p, cond, g, n, rep), r in cells.items():
        by.setdefault((p, cond), {}).setdefault((g, n), []).append(r)
    per_problem: dict = {}
    for (p, cond), seeds in sorted(by.items(), key=lambda kv: str(kv[0])):
        nm = norm.get((p, cond), {})
        keys = list(seeds)
        vals = []
        for k in keys:
            rows = seeds.get(k)
            if not rows:
                continue
            vals.append(_agg([sample_score(r, nm, rule) for r in rows], rule.aggregate))
        per_problem.setdefault(p, []).append(_agg(vals, rule.aggregate))
    if not per_problem:
        return math.nan
    return sum(_agg(v, rule.aggregate) for v in per_problem.values()) / len(per_problem)


# ---- ranking and the bootstrap ----------------------------------------------------------------------
@dataclass
class Scored:
    """What the ranking needs of a feasible candidate (`select.Candidate` carries one of these)."""

    key: object  # anything hashable naming the candidate
    cells: dict  # (p, cond, g, n, rep) -> row
    M: int | None
    sort_key: tuple
    score: float = math.nan
    cycle: float | None = None  # mean of cycle_ms_median over cells [ms]
    interval: tuple | None = None  # bootstrap percentile interval of the score
    cycle_interval: tuple | None = None
    boot: list = field(default_factory=list)


def cycle_mean(cells: dict, draw_rep: dict | None = None) -> float | None:
    """Mean over cells of cycle_ms_median; ``draw_rep``: (p, cond, g, n) -> repeats drawn with replacement."""
    groups: dict = {}
    for (p, cond, g, n, rep), r in cells.items():
        groups.setdefault((p, cond, g, n), {})[rep] = r
    vals = []
    for k, reps in groups.items():
        picks = list(reps)
        if draw_rep is not None:
            idx = draw_rep.get(k)
            if idx is not None:
                order = sorted(reps)
                picks = [order[i % len(order)] for i in idx]
        vals += [reps[i]["cycle_ms_median"] for i in picks if reps[i].get("cycle_ms_median") is not None]
    return sum(vals) / len(vals) if vals else None


def tie_order(c: Scored) -> tuple:
    return (c.cycle if c.cycle is not None else math.inf, -1 if c.M is None else c.M, c.score, c.sort_key)


def overlaps(a: tuple | None, b: tuple | None) -> bool:
    return a is not None and b is not None and a[0] <= b[1] and b[0] <= a[1]


def rank(cands: list[Scored]) -> list[Scored]:
    """Repeatedly: the best score among the rest, the candidates tied with it (score within `TIE`, or
    bootstrap intervals overlapping), the tie rule among them."""
    out, rest = [], list(cands)
    while rest:
        best = min(rest, key=lambda c: (c.score, c.sort_key))
        tied = [c for c in rest if c.score <= best.score * (1 + TIE) or overlaps(c.interval, best.interval)]
        tied.sort(key=tie_order)
        out.append(tied[0])
        rest.remove(tied[0])
    return out


def tied_with(chosen: Scored, cands: list[Scored]) -> list[Scored]:
    """The candidates statistically tied with the chosen one (the group the tie rule picked it from)."""
    return [
        c
        for c in cands
        if c is not chosen and (c.score <= chosen.score * (1 + TIE) or overlaps(c.interval, chosen.interval))
    ]


def _groups(cands: list[Scored]) -> tuple[dict, dict]:
    """(p, cond) -> (sorted GP seeds (or [None]), sorted noise seeds); (p, cond, g, n) -> sorted repeats."""
    gps: dict = {}
    noises: dict = {}
    reps: dict = {}
    for c in cands:
        for p, cond, g, n, rep in c.cells:
            if g is not None:
                gps.setdefault((p, cond), set()).add(g)
            noises.setdefault((p, cond), set()).add(n)
            reps.setdefault((p, cond, g, n), set()).add(rep)
    key = lambda v: (v is None, v)  # noqa: E731
    groups = {k: (sorted(gps.get(k, {None}), key=key), sorted(noises[k], key=key)) for k in sorted(noises, key=str)}
    return groups, {k: sorted(v, key=key) for k, v in reps.items()}


def _matrix(c: Scored, k: tuple, gl: list, nl: list, norm: dict, rule: Rule) -> np.ndarray:
    """(G, N): the candidate's repeat-aggregated n_c per (GP seed, noise seed) of group k (nan where absent)."""
    p, cond = k
    out = np.full((len(gl), len(nl)), np.nan)
    by: dict = {}
    for (pp, cc, g, n, rep), r in c.cells.items():
        if (pp, cc) == k:
            by.setdefault((g, n), []).append(r)
    for i, g in enumerate(gl):
        for j, n in enumerate(nl):
            rows = by.get((g, n)) or by.get((None, n))
            if rows:
                v = _agg([sample_score(r, norm.get(k, {}), rule) for r in rows], rule.aggregate)
                out[i, j] = v
    return out


def bootstrap(cands: list[Scored], norm: dict, rule: Rule) -> dict:
    """Fill each candidate's ``boot``, ``interval`` and ``cycle_interval``; returns {"resamples", "wins":
    key -> share of resamples it is picked}. Deterministic for a given rule (seeded); every candidate is
    resampled with the same draw (GP seeds and noise seeds per (problem, condition), repeats per cell)."""
    B = rule.bootstrap
    if B <= 0 or not cands:
        return {"resamples": 0, "wins": {}}
    rng = np.random.default_rng(rule.bootstrap_seed)
    groups, reps = _groups(cands)
    draws = {
        k: (rng.integers(0, len(gl), (B, len(gl))), rng.integers(0, len(nl), (B, len(nl))))
        for k, (gl, nl) in groups.items()
    }
    rdraws = {k: rng.integers(0, len(v), (B, len(v))) for k, v in sorted(reps.items(), key=lambda kv: str(kv[0]))}
    worst = rule.aggregate == "worst"
    S = np.zeros((len(cands), B))
    C = np.zeros((len(cands), B))
    for ci, c in enumerate(cands):
        per_problem: dict = {}
        for k, (gl, nl) in groups.items():
            if not any((pp, cc) == k for (pp, cc, *_rest) in c.cells):
                continue
            V = _matrix(c, k, gl, nl, norm, rule)
            gi, ni = draws[k]
            W = V[gi[:, :, None], ni[:, None, :]]  # (B, G, N) drawn samples
            v = W.max(axis=(1, 2)) if worst else W.mean(axis=(1, 2))
            per_problem.setdefault(k[0], []).append(v)
        if not per_problem:
            S[ci] = np.nan
        else:
            S[ci] = np.mean([np.max(v, axis=0) if worst else np.mean(v, axis=0) for v in per_problem.values()], axis=0)
        tot, cnt = np.zeros(B), 0
        cyc: dict = {}
        for (p, cond, g, n, rep), r in c.cells.items():
            cyc.setdefault((p, cond, g, n), {})[rep] = r.get("cycle_ms_median")
        for k, by_rep in cyc.items():
            order = reps[k]
            vals = np.array([by_rep.get(rp) if by_rep.get(rp) is not None else np.nan for rp in order], float)
            if np.isnan(vals).all():
                continue
            tot = tot + vals[rdraws[k]].sum(axis=1)
            cnt += len(order)
        C[ci] = tot / cnt if cnt else np.nan
    wins: dict = {}
    for b in range(B):  # the rule's winner in each resample: best score, ties within TIE by the tie order
        sc = S[:, b]
        best = np.nanmin(sc) if np.isfinite(sc).any() else np.nan
        tied = [i for i in range(len(cands)) if sc[i] <= best * (1 + TIE)]
        if not tied:
            continue
        w = min(
            tied,
            key=lambda i: (
                C[i, b] if np.isfinite(C[i, b]) else math.inf,
                -1 if cands[i].M is None else cands[i].M,
                sc[i],
                cands[i].sort_key,
            ),
        )
        wins[cands[w].key] = wins.get(cands[w].key, 0) + 1
    for ci, c in enumerate(cands):
        c.boot = [float(v) for v in S[ci]]
        c.interval = tuple(float(v) for v in np.percentile(S[ci], INTERVAL)) if np.isfinite(S[ci]).all() else None
        c.cycle_interval = tuple(float(v) for v in np.percentile(C[ci], INTERVAL)) if np.isfinite(C[ci]).all() else None
    return {"resamples": B, "wins": {k: v / B for k, v in wins.items()}}


# ---- beside the score: effort, saturation, pooled tail of the cycle time --------------------------------
def effort(cells: dict) -> dict:
    """Mean RMS thrust [N] and the share of saturated steps over the candidate's rows (None when absent)."""
    rows = list(cells.values())
    th = [r["thrust_rms_N"] for r in rows if r.get("thrust_rms_N") is not None]
    st = sum(r.get("steps") or 0 for r in rows)
    sat = sum(r.get("saturated_steps") or 0 for r in rows)
    return {"thrust_rms_N": sum(th) / len(th) if th else None, "saturated_share": sat / st if st else None}


def pooled_cycle(store, rows: list[dict]) -> dict:
    """p99 and p99.9 of the cycle time (step + GP refit, steps k >= 1) pooled over every row's per-step
    file, with the sample count; rows without a per-step file are counted as missing."""
    import csv

    vals, missing = [], 0
    for r in rows:
        path = store.steps_csv(r)
        if not path.is_file():
            missing += 1
            continue
        with open(path, newline="", encoding="utf-8") as fh:
            for i, rec in enumerate(csv.DictReader(fh)):
                if i == 0 or rec.get("step_ms") in (None, ""):
                    continue
                refit = rec.get("gp_refit_ms") or ""
                vals.append(float(rec["step_ms"]) + (float(refit) if refit else 0.0))
    if not vals:
        return {"n": 0, "p99": None, "p999": None, "missing_files": missing}
    a = np.asarray(vals)
    return {
        "n": int(a.size),
        "p99": float(np.percentile(a, 99)),
        "p999": float(np.percentile(a, 99.9)),
        "missing_files": missing,
    }
