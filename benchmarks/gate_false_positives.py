"""The regression gate's measured error rates: an A/A study (false alarms on unchanged code) and a power
study (a synthetic slowdown of one cell injected into real rows), from stores already benched.

    python benchmarks/gate_false_positives.py --store reports/speed --bench S1 --bench S2 \
        --splits 300 --out reports/gate

Evidence, all real rows of the stores given:

- ``--store DIR`` (a store with many repeats, e.g. the committed ``reports/speed``, 10 repeats): each
  split draws two disjoint random sets of ``k`` repeats per cell, A and B (``k`` = the gate suite's
  repeats, and more to show the trend);
- ``--bench DIR`` (at least two benches of the gate suite ``benchmarks/gate.toml`` taken at different
  times, by the same code): each split draws two different benches and, per cell, ``k`` of each
  bench's repeats (unpaired, as a stored baseline is compared);
- ``--session A_DIR,B_DIR`` (the two stores of one interleaved `compare --rerun` session of
  unchanged code): each split draws ``k`` of the session's rounds and swaps A and B within each
  drawn round at random (under unchanged code the two sides of a round are exchangeable), judged
  paired.

Each split is judged by the gate's own function (`verdicts.compare_cells`) under each rule of
``--rules`` (gated metrics and variance method of `verdicts.Thresholds`, the rest at its defaults), once
with the busy rule (rows flagged busy left out, the default) and once with ``include_busy``; a split
"fails" when any (cell, metric) comes out ``slower``. The share of failing splits is the gate's
family-wise false-alarm rate on unchanged code. For the power study the B side of each split gets one
random cell's timing columns multiplied by 1.1, 1.3 and 1.5; "detected" is that cell called slower (on
any gated metric). ``--family-size N`` judges N random cells of the store per split (the gate suite's
family is 6 cells; a store of 33 cells has a 5.5x larger Holm family).

``--project STORE``: what repeats a 90 % power needs, from the store's measured per-cell spreads (the sd
of log per-repeat medians of quiet rows): for each cell the power of the one-sided paired t against
``max_slowdown`` at the first Holm level alpha / cells (noncentral t), averaged over the cells. A
projection from measured spreads (normal logs, independent rounds), not a measurement.

Writes ``aa.json`` (every number) and ``aa.md`` (the tables the docs quote) into ``--out`` (refused
when they exist unless ``--replace``); nothing else. ``--keep FILE``: the results of an earlier aa.json
are carried over unchanged (their rule named), before the new ones.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

FACTORS = (1.1, 1.3, 1.5)
OLD_RULE = "median+p99, per-cell"  # the rule of results carried over without one (the defaults before 2026-12-22)


def parse_rule(text: str) -> tuple[tuple, str]:
    """``median+p99:moderated`` -> (("median", "p99"), "moderated"); the variance defaults to per-cell."""
    from mpcbench.harness.report import verdicts as V

    metrics, _, variance = text.partition(":")
    ms = tuple(m for m in metrics.split("+") if m)
    variance = variance or "per-cell"
    if not ms or any(m not in V.TIMING_METRICS for m in ms) or variance not in V.VARIANCES:
        raise SystemExit(
            f"gate_false_positives: --rules: expected METRIC[+METRIC][:VARIANCE] with metrics of "
            f"{', '.join(V.TIMING_METRICS)} and a variance of {', '.join(V.VARIANCES)}, got {text!r}"
        )
    return ms, variance


def rule_name(rule: tuple[tuple, str]) -> str:
    return "+".join(rule[0]) + ", " + rule[1]


_BUSY: dict = {}


def _memo_busy(row: dict) -> bool:
    """`verdicts.is_busy` of a row, computed once per (run_id, run_file) (the busy flag depends on the
    row's load columns only, which a split never changes)."""
    from mpcbench.util import busy

    key = (row.get("run_id"), row.get("run_file"), row.get("repeat"))
    if key not in _BUSY:
        _BUSY[key] = busy.is_busy(row)
    return _BUSY[key]


@dataclass
class _Store:
    """What `verdicts.compare_cells` reads of a store."""

    runs: list
    machine: dict = field(default_factory=dict)
    crosschecks: list = field(default_factory=list)


def _cells(store) -> dict:
    """{cell: {repeat: row}} of a store's finished timed rows."""
    from mpcbench.harness.report import verdicts as V

    out: dict = {}
    for r in store.runs:
        if r.get("run_status") == "done":
            out.setdefault(V.cell_of(r), {})[r.get("repeat")] = r
    return out


def _draw(
    cells_a: dict, cells_b: dict, k: int, rng, same: bool, paired: bool = False, family: int = 0
) -> tuple[list, list]:
    """Rows of A and B for one split: per cell ``k`` repeats each (disjoint when ``same``); ``paired``:
    the same ``k`` rounds of both sides, A and B swapped at random per round; ``family``: only that many
    random cells (0: all)."""
    ra, rb = [], []
    if family:
        keep = sorted(set(cells_a) & set(cells_b), key=str)
        keep = [keep[i] for i in rng.permutation(len(keep))[:family]]
        cells_a = {c: cells_a[c] for c in keep}
        cells_b = {c: cells_b[c] for c in keep}
    if paired:
        rounds = sorted(set.intersection(*[set(c) for c in list(cells_a.values()) + list(cells_b.values())]), key=str)
        if len(rounds) < k:
            return [], []
        pick = [rounds[i] for i in rng.permutation(len(rounds))[:k]]
        swap = {r: bool(rng.integers(2)) for r in pick}
        for cell in sorted(set(cells_a) & set(cells_b), key=str):
            for r in pick:
                x, y = (cells_b, cells_a) if swap[r] else (cells_a, cells_b)
                ra.append(x[cell][r])
                rb.append(y[cell][r])
        return ra, rb
    for cell in sorted(set(cells_a) & set(cells_b), key=str):
        reps_a, reps_b = sorted(cells_a[cell]), sorted(cells_b[cell])
        if same:
            if len(reps_a) < 2 * k:
                continue
            pick = rng.permutation(reps_a)[: 2 * k]
            ia, ib = pick[:k], pick[k:]
        else:
            if min(len(reps_a), len(reps_b)) < k:
                continue
            ia, ib = rng.permutation(reps_a)[:k], rng.permutation(reps_b)[:k]
        ra += [cells_a[cell][i] for i in ia]
        rb += [cells_b[cell][i] for i in ib]
    return ra, rb


def _judge(
    ra: list, rb: list, machine: dict, paired: bool, include_busy: bool, rule: tuple = (("median",), "per-cell")
) -> tuple[bool, int, list]:
    """(any slower, timing verdicts decided, the cells called slower) by the gate's own function."""
    from mpcbench.harness.report import verdicts as V

    th = V.Thresholds(include_busy=include_busy, timing_metrics=rule[0], variance=rule[1])
    res = V.compare_cells(_Store(ra, machine), _Store(rb, machine), th, paired=paired)
    slower = sorted({c.cell for c in res["cells"] for v in c.verdicts if v.verdict == "slower"}, key=str)
    decided = sum(1 for c in res["cells"] for v in c.verdicts if v.metric in th.timing_metrics and v.p is not None)
    return bool(slower), decided, slower


def _slow(rows: list, cell, factor: float) -> list:
    from mpcbench.harness.report import verdicts as V

    out = []
    for r in rows:
        if V.cell_of(r) == cell:  # a row is a frozen record (`store.rows.RunRow`): a changed copy
            r = r.replace(**{col: r[col] * factor for col in V.TIMING_METRICS.values() if r.get(col) is not None})
        out.append(r)
    return out


def study(
    pairs: list,
    k: int,
    splits: int,
    rng,
    same: bool,
    machine: dict,
    paired: bool = False,
    rules: tuple = ((("median",), "per-cell"),),
    family: int = 0,
) -> list[dict]:
    """A/A and power over ``splits`` random splits of (A store, B store) pairs drawn from ``pairs``, with
    the busy rule (default) and with busy rows judged too, under each rule (the same splits); one result
    each."""
    from mpcbench.harness.report import verdicts as V

    modes = {
        (inc, rule): {"fails": 0, "decided": [], "power": {f: 0 for f in FACTORS}}
        for rule in rules
        for inc in (False, True)
    }
    tried, seen = 0, set()
    for _ in range(splits):
        ca, cb = pairs[int(rng.integers(len(pairs)))]
        ra, rb = _draw(ca, cb, k, rng, same, paired, family)
        if not ra:
            break
        tried += 1
        seen.add(frozenset((V.cell_of(r), r.get("repeat"), r.get("run_id")) for r in ra))
        cells = sorted({V.cell_of(r) for r in rb}, key=str)
        target = cells[int(rng.integers(len(cells)))]
        slowed = {fac: _slow(rb, target, fac) for fac in FACTORS}
        for (inc, rule), m in modes.items():
            f, n, _ = _judge(ra, rb, machine, paired, inc, rule)
            m["fails"] += f
            m["decided"].append(n)
            for fac in FACTORS:
                _, _, slow = _judge(ra, slowed[fac], machine, paired, inc, rule)
                m["power"][fac] += target in slow
    return [
        {
            "rule": rule_name(rule),
            "family_cells": family or None,
            "repeats_per_side": k,
            "paired": paired,
            "busy_rows": "judged (include_busy)" if inc else "left out (default)",
            "splits": tried,
            "distinct_a_sides": len(seen),
            "false_alarms": m["fails"],
            "false_alarm_rate": m["fails"] / tried if tried else None,
            "timing_verdicts_decided_median": float(np.median(m["decided"])) if m["decided"] else None,
            "power": {f"{f:g}": (m["power"][f] / tried if tried else None) for f in FACTORS},
        }
        for (inc, rule), m in modes.items()
    ]


def projection(store, rounds: list[int], factor: float, th, family: int) -> dict:
    """Projected power of the paired one-sided t (``th``'s threshold, Holm's first level alpha / family) to
    detect ``factor`` on one cell after ``n`` rounds, averaged over the store's cells, from each cell's sd of
    log per-repeat medians over its quiet rows (busy ones left out); see the module docstring."""
    from scipy import stats

    from mpcbench.harness.report import verdicts as V

    sds, sds99 = [], []
    for rows in V.group_cells([r for r in store.runs if r.get("run_status") == "done"]).values():
        quiet = [r for r in rows if r.get("cycle_ms_median") and r.get("cycle_ms_p99") and not _memo_busy(r)]
        if len(quiet) >= 3:
            sds.append(float(np.log([r["cycle_ms_median"] for r in quiet]).std(ddof=1)))
            sds99.append(float(np.log([r["cycle_ms_p99"] for r in quiet]).std(ddof=1)))
    margin = float(np.log(factor / th.max_slowdown))
    out = {}
    for n in rounds:
        q = float(stats.t.ppf(1 - th.alpha / family, n - 1))
        pw = [float(stats.nct.sf(q, n - 1, margin / (s * np.sqrt(2.0 / n)))) for s in sds]
        out[str(n)] = float(np.mean(pw))
    return {
        "cells": len(sds),
        "sd_log_median": {"median": float(np.median(sds)), "q75": float(np.percentile(sds, 75)), "max": max(sds)},
        "sd_log_p99": {"median": float(np.median(sds99)), "q75": float(np.percentile(sds99, 75)), "max": max(sds99)},
        "factor": factor,
        "family_cells": family,
        "power_by_rounds": out,
    }


def main(argv=None) -> int:
    from mpcbench.harness.store.reader import load_store

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", action="append", default=[], help="a store with many repeats (split within it)")
    ap.add_argument("--bench", action="append", default=[], help="a bench of the gate suite (two or more)")
    ap.add_argument("--session", action="append", default=[], help="A_DIR,B_DIR of an interleaved session")
    ap.add_argument("--bench-k", default="3", help="repeats per side for the --bench study (comma-separated)")
    ap.add_argument("--session-k", default="4,6", help="rounds per split for the --session study")
    ap.add_argument("--splits", type=int, default=300, help="random splits per study (at least 200)")
    ap.add_argument("--k", default="3,5", help="repeats per side for the --store study (comma-separated)")
    ap.add_argument("--seed", type=int, default=20261222)
    ap.add_argument("--out", required=True, help="directory for aa.json and aa.md")
    ap.add_argument("--replace", action="store_true", help="overwrite an existing aa.json / aa.md")
    ap.add_argument("--note", default="", help="a sentence about the machine, written into aa.md")
    ap.add_argument(
        "--rules",
        default="median,median+p99,median:moderated",
        help="comma-separated rules METRIC[+METRIC][:per-cell|moderated], each judged on the same splits",
    )
    ap.add_argument("--family-size", default="0", help="cells judged per --store split (comma-separated; 0: all)")
    ap.add_argument("--keep", help="an earlier aa.json whose results are carried over unchanged")
    ap.add_argument("--project", help="a store whose quiet spreads give the projected power by rounds")
    ap.add_argument("--project-family", type=int, default=6, help="cells in the projected family (the gate suite: 6)")
    a = ap.parse_args(argv)
    rules = tuple(parse_rule(t) for t in a.rules.split(",") if t)
    kept: list = []
    if a.keep:
        try:
            old = json.loads(Path(a.keep).read_text(encoding="utf-8"))
            kept = [dict(r, rule=r.get("rule") or OLD_RULE, made_at=old["made_at"]) for r in old["results"]]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            print(f"gate_false_positives: --keep {a.keep}: expected an aa.json with results ({exc})", file=sys.stderr)
            return 2
    out = Path(a.out)
    if not a.replace and any((out / n).exists() for n in ("aa.json", "aa.md")):
        print(f"gate_false_positives: {out}: aa.json / aa.md exist (--replace overwrites them)", file=sys.stderr)
        return 2
    if a.bench and len(a.bench) < 2:
        print("gate_false_positives: --bench: expected at least two benches, got one", file=sys.stderr)
        return 2
    from mpcbench.harness.report import verdicts as V

    V.is_busy = _memo_busy  # the same rule, computed once per row (see _memo_busy)
    rng = np.random.default_rng(a.seed)
    results: list = []
    for path in a.store:
        s = load_store(path)
        c = _cells(s)
        for fam in (int(x) for x in a.family_size.split(",")):
            for k in (int(x) for x in a.k.split(",")):
                for r in study([(c, c)], k, a.splits, rng, True, s.machine or {}, rules=rules, family=fam):
                    kind = "within one store (disjoint repeats)" + (f", {fam} random cells per split" if fam else "")
                    results.append(dict(r, source=str(path), kind=kind))
                    print(json.dumps(results[-1]), flush=True)
    if a.bench:
        stores = [load_store(p) for p in a.bench]
        cs = [_cells(s) for s in stores]
        pairs = [(cs[i], cs[j]) for i in range(len(cs)) for j in range(len(cs)) if i != j]
        for r in (
            r
            for k in (int(x) for x in str(a.bench_k).split(","))
            for r in study(pairs, k, a.splits, rng, False, stores[0].machine or {}, rules=rules)
        ):
            results.append(
                dict(
                    r,
                    source=", ".join(map(str, a.bench)),
                    kind="across benches taken at different times (unpaired)",
                    benched_at=[min(str(x.get("started_at")) for x in s.runs) for s in stores],
                )
            )
            print(json.dumps(results[-1]), flush=True)
    for sess in a.session:
        pa, pb = sess.split(",")
        sa, sb = load_store(pa), load_store(pb)
        for k in (int(x) for x in a.session_k.split(",")):
            for r in study(
                [(_cells(sa), _cells(sb))], k, a.splits, rng, False, sa.machine or {}, paired=True, rules=rules
            ):
                results.append(
                    dict(r, source=sess, kind="one interleaved session, rounds drawn, sides swapped (paired)")
                )
                print(json.dumps(results[-1]), flush=True)
    proj = None
    if a.project:
        proj = dict(
            projection(load_store(a.project), [3, 4, 6, 8, 10, 15, 20, 30], 1.3, V.Thresholds(), a.project_family),
            source=a.project,
        )
        print(json.dumps(proj), flush=True)
    results = kept + results
    out.mkdir(parents=True, exist_ok=True)
    doc = {
        "made_by": "benchmarks/gate_false_positives.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "made_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "note": a.note,
        "rule": "verdicts.Thresholds() defaults: one-sided bound vs max_slowdown 1.1, Holm at alpha 0.05; each "
        "result's `rule` names its gated metrics and variance method (the default now: "
        + rule_name((V.Thresholds().timing_metrics, V.Thresholds().variance))
        + ")",
        "results": results,
        "projection": proj,
    }
    (out / "aa.json").write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    lines = [
        "# Regression gate: measured false-alarm rate and power",
        "",
        f"Made by `{doc['made_by']}` at {doc['made_at']}. {a.note}".rstrip(),
        "",
        "A split fails when any (cell, metric) is called `slower` by the gate's own verdict function at its "
        "defaults. Power: one random cell of B slowed by the factor on every timing column; detected = that "
        "cell called slower. Rule: the gated metrics and the variance method (per-cell: Welch unpaired, paired t "
        "per round; moderated: empirical-Bayes variances over the family's cells); rows of an earlier run carry "
        f"its date. {doc['rule']}.",
        "",
        "| evidence | source | rule | repeats per side | busy rows | splits (distinct A sides) | timing verdicts "
        "decided (median) | false alarms | rate | detected 1.1x | 1.3x | 1.5x |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        pw = r["power"]
        rule = r.get("rule", OLD_RULE) + (f" (run of {r['made_at']})" if r.get("made_at") else "")
        lines.append(
            f"| {r['kind']} | `{r['source']}` | {rule} | {r['repeats_per_side']} | {r['busy_rows']} | {r['splits']} "
            f"({r['distinct_a_sides']}) | {r['timing_verdicts_decided_median']:g} "
            + f"| {r['false_alarms']} | {100 * (r['false_alarm_rate'] or 0):.1f} % | "
            + " | ".join(f"{100 * (pw[f'{f:g}'] or 0):.0f} %" for f in FACTORS)
            + " |"
        )
    if proj:
        ns = list(proj["power_by_rounds"])
        sd = proj["sd_log_median"]
        lines += [
            "",
            f"## Projection: rounds a {proj['factor']:g}x slowdown of one cell needs",
            "",
            f"From `{proj['source']}`: the sd of log per-repeat medians of each of its {proj['cells']} cells over its "
            f"quiet rows (median {sd['median']:.3f}, q75 {sd['q75']:.3f}, max {sd['max']:.3f}; of the p99: median "
            f"{proj['sd_log_p99']['median']:.3f}, q75 {proj['sd_log_p99']['q75']:.3f}); the one-sided "
            f"paired t against the threshold at Holm's first level alpha / {proj['family_cells']} "
            f"({proj['family_cells']} cells, the gate suite's family), noncentral t, averaged over the cells. A "
            "projection from measured spreads (normal logs, independent rounds, no drift), not a measurement.",
            "",
            "| rounds | " + " | ".join(ns) + " |",
            "|---|" + "---|" * len(ns),
            "| projected power | " + " | ".join(f"{100 * proj['power_by_rounds'][n]:.0f} %" for n in ns) + " |",
        ]
    (out / "aa.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(f"wrote {out / 'aa.json'}, {out / 'aa.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
