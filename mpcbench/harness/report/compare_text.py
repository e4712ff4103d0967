"""The comparison as text: the terminal report (`render`) and the Markdown summary for a pull request
(`render_markdown`), with the cell and regression labels they share."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np

from mpcbench.harness.report import verdicts as V

CELL = V.CELL


# ---- text ----------------------------------------------------------------------------------------------
def _g(v, fmt):
    return "-" if v is None else format(v, fmt)


def _cell_parts(k: tuple) -> tuple:
    """(problem [condition], controller, preset, M, gp_seed, noise_seed, overrides or None, real-time text or None)
    of a `CELL` key, '-' for an empty field; an ideal condition is not named."""
    d = dict(zip(CELL, k))
    cond, pol = d.get("condition"), d.get("rt_policy")

    def dash(v):
        return "-" if v is None else v

    return (
        d["problem"] if cond in (None, "ideal") else f"{d['problem']} [{cond}]",
        d["controller"],
        d["solver"] or "-",
        dash(d["support_size"]),
        dash(d["gp_seed"]),
        dash(d["noise_seed"]),
        None if d["overrides"] in ("{}", None) else d["overrides"],
        f"rt {pol} x{d['target_slowdown']:g}" if pol else None,
    )


def cell_label(k: tuple) -> str:
    p, c, s, m, g, n, ov, rt = _cell_parts(k)
    return (
        f"{p} | {c} | {s} | M={m} | gp_seed {g} | noise_seed {n}"
        + (f" | {ov}" if ov else "")
        + (f" | {rt}" if rt else "")
    )


def regression_label(r: dict) -> str:
    if r["cell"] is None:
        return "the comparison"
    return xc_label(r["cell"]) if r["category"] == "crosscheck" else cell_label(r["cell"])


def xc_label(k: tuple) -> str:
    p, cond, c, m, g, ov, preset = k
    p = p if cond in (None, "ideal") else f"{p} [{cond}]"
    return f"{p} | {c} | {preset} | M={'-' if m is None else m} | gp_seed {'-' if g is None else g}" + (
        "" if ov in ("{}", None) else f" | {ov}"
    )


def _timing_text(v: V.Verdict | None) -> str:
    if v is None:
        return "-"
    r = _g(v.ratio, ".3f")
    if v.lo is not None:
        r += f" [{v.lo:.2f}, {v.hi:.2f}]"
    return f"{r} {v.verdict}"


def _acc_text(v: V.Verdict | None) -> str:
    if v is None or v.change is None:
        return "-" if v is None else v.verdict
    return f"{v.change:+.4f} {v.verdict}"


def _status_text(c: V.CellResult) -> str:
    parts = []
    for v in c.status:
        if v.metric == "run_status":
            parts.append(f"{v.verdict} ({v.why})")
        else:
            parts.append(f"{v.metric} {v.a:g} -> {v.b:g}")
    return "; ".join(parts) or "-"


def _headline(res: dict) -> list[str]:
    th = res["thresholds"]
    gating = [r for r in res["regressions"] if r["gates"]]
    if gating:
        cats = Counter(r["category"] for r in gating)
        head = (
            f"gate: FAIL: {len(gating)} regression(s) (" + ", ".join(f"{k} {v}" for k, v in sorted(cats.items())) + ")"
        )
    else:
        head = "gate: pass: no regression"
    other = [r for r in res["regressions"] if not r["gates"]]
    if other:
        head += f"; {len(other)} more not gated (not in --fail-on)"
    nd = sum(
        1 for c in res["cells"] for v in c.verdicts if v.metric in th.timing_metrics and v.verdict == "not decidable"
    )
    nz = sum(1 for c in res["cells"] for v in c.verdicts if v.verdict == "noise")
    full, some, total = res.get("judged") or V.timing_judged(res, th)
    tail = [f"timing judged in {full} of {total} cell(s)" + (f", in part in {some - full} more" if some > full else "")]
    if nd:
        tail.append(f"{nd} timing verdict(s) not decidable")
    if nz:
        tail.append(f"{nz} noise")
    out = [
        head + " (" + ", ".join(tail) + ")",
        f"fail on: {', '.join(res['fail_on']) or 'nothing (--fail-on none)'}"
        + (", missing-cells (--require-same-cells)" if res["require_same_cells"] else ""),
    ]
    if total and some == 0 and th.timing_metrics:
        out.append(
            "timing was not gated: no timing verdict could be decided; compared on accuracy and status only"
            + (" (--allow-undecided)" if res.get("allow_undecided") else " (undecided: --allow-undecided accepts it)")
        )
    if res["only_a"] and res.get("allow_missing_cells"):
        out.append(f"{len(res['only_a'])} cell(s) of A missing in B: not judged (--allow-missing-cells)")
    return out


def _rules(res: dict) -> list[str]:
    th = res["thresholds"]
    pairing = (
        f"paired: the rounds of interleaved session {res['session']['session']} (log ratio per round)"
        if res.get("session")
        else "unpaired: two stores benched apart (drift between them is not in the interval; `compare --rerun` "
        "pairs them)"
    )
    pairing += (
        "; each cell's log variance moderated over the family's cells (Smyth's empirical Bayes, --variance)"
        if th.variance == "moderated"
        else ("; per-cell variances" + ("" if res.get("session") else ", Welch's unequal variances"))
    )
    return [
        (
            f"timing ({', '.join('cycle_ms_' + m for m in th.timing_metrics)}, per repeat), {pairing}: slower when the "
            f"one-sided lower confidence bound of B/A exceeds {th.max_slowdown:g} (faster: the upper bound below "
            f"1/{th.max_slowdown:g}), t on log per-repeat values, Holm's step-down over every (cell, metric) "
            f"at family-wise alpha = {th.alpha:g}; same when both one-sided {1 - th.alpha:.0%} bounds lie within "
            f"the band; at least {th.min_repeats} finished repeats per side; rows flagged busy (util.busy: probe, "
            "steal, CPU share, other processes, load)"
            + (" are judged too (--include-busy)" if th.include_busy else "")
            + " and rows with timed = false are left out"
        ),
        (
            f"accuracy (mean over repeats): less-accurate when B - A > abs + {th.rmse_rel:g} x A "
            f"(abs: pos_rmse {th.max_rmse_increase:g} m, yaw_rmse {th.max_yaw_rmse_increase:g} rad)"
        ),
        (
            "status: done -> error/crashed/unavailable, more failures or fallbacks per repeat, cross-check "
            "pass -> fail/error are regressions"
        ),
    ]


def render(res: dict, name_a: str, name_b: str) -> list[str]:
    th = res["thresholds"]
    out = [f"A = {name_a}, B = {name_b}"] + _headline(res) + [""]
    out += ["rules:"] + [f"  {r}" for r in _rules(res)] + [""]
    out += _machine_lines(res) + _code_lines(res) + [""]
    hdr = (
        ["cell"]
        + [f"{m} B/A [interval] verdict" for m in th.timing_metrics]
        + ["pos RMSE B-A [m]", "yaw RMSE B-A [rad]", "repeats A/B", "status"]
    )
    rows = []
    for c in res["cells"]:
        t = c.get(th.timing_metrics[0]) if th.timing_metrics else None
        rows.append(
            [cell_label(c.cell)]
            + [_timing_text(c.get(m)) for m in th.timing_metrics]
            + [
                _acc_text(c.get("pos_rmse")),
                _acc_text(c.get("yaw_rmse")),
                f"{t.n[0]}/{t.n[1]}" if t else "-",
                _status_text(c),
            ]
        )
    from mpcbench.util.tables import text_table

    out += [f"Per cell ({len(res['cells'])} in both stores; ratio < 1: B faster):", text_table(hdr, rows)]
    why = [
        (c.cell, v)
        for c in res["cells"]
        for v in c.verdicts
        if v.verdict == "not decidable" and v.why and not res["machine_skipped"]
    ]
    if why:
        reasons = Counter(v.why for _, v in why)
        out += ["", "not decidable: " + "; ".join(f"{n} x {w}" for w, n in reasons.most_common())]
    out += _geomean_lines(res)
    if res["crosscheck"]:
        out += ["", "cross-check changes (A -> B):"]
        out += [
            f"  {xc_label(x_['cell'])}: {x_['a'] or 'absent'} -> {x_['b'] or 'absent'}"
            + (" REGRESSION" if x_["regression"] else "")
            + (f" ({x_['reason'][:100]})" if x_["reason"] else "")
            for x_ in res["crosscheck"]
        ]
    if res.get("crosscheck_one_side"):
        out += [
            "",
            (
                f"cross-checks in one store only (not compared): A {res['crosscheck_one_side'][0]}, "
                f"B {res['crosscheck_one_side'][1]}"
            ),
        ]
    out += _selection_lines(res)
    for tag, cells in (("only in A", res["only_a"]), ("only in B", res["only_b"])):
        if cells:
            out += [
                "",
                f"{tag} ({len(cells)} cells)"
                + (
                    ": a regression (--require-same-cells)"
                    if res["require_same_cells"]
                    else (
                        ": undecided (--allow-missing-cells accepts it)"
                        if tag == "only in A" and not res.get("allow_missing_cells")
                        else ":"
                    )
                ),
            ]
            out += [f"- {cell_label(k)}" for k in cells]
    if res["regressions"]:
        out += ["", "regressions:"]
        out += [
            f"  {r['category']}{'' if r['gates'] else ' (not gated)'}: {regression_label(r)}: {r['metric']} "
            f"{r['verdict']}"
            for r in res["regressions"]
        ]
    return out


def _machine_lines(res: dict) -> list[str]:
    d = res["machine_differences"]
    if not d:
        return ["machine: same CPU model, core budget and thread settings in both stores"]
    if res["machine_skipped"]:
        return [
            (
                f"machine: different ({'; '.join(d)}): timing verdicts skipped (--allow-machine-change compares "
                "them); accuracy and status verdicts still apply"
            )
        ]
    return [
        (f"machine: different ({'; '.join(d)}): timing verdicts compared anyway and marked (--allow-machine-change)")
    ]


def _code_lines(res: dict) -> list[str]:
    out = []
    for side in ("A", "B"):
        c = res["code"][side]
        fps = ", ".join(f"{k} ({v} rows)" for k, v in c["fingerprints"].items()) or "-"
        out.append(
            f"code {side}: fingerprint {fps}; commits {', '.join(c['commits']) or '-'}"
            + ("; uncommitted changes (git_dirty)" if c["dirty"] else "")
        )
        if len(c["fingerprints"]) > 1:
            out.append(f"warning: store {side} mixes rows measured by {len(c['fingerprints'])} code fingerprints")
    fa, fb = set(res["code"]["A"]["fingerprints"]), set(res["code"]["B"]["fingerprints"])
    if fa == fb and len(fa) == 1 and "unknown" not in fa:
        out.append("code: the same fingerprint on both sides (differences are the machine's or noise)")
    return out


def _geomean_lines(res: dict) -> list[str]:
    """Geometric mean of the median ratio, overall and per (fingerprint A, fingerprint B) pair."""
    groups: dict = {}
    for c in res["cells"]:
        v = c.get("median")
        if v is not None and v.ratio:
            groups.setdefault((", ".join(c.fingerprints[0]), ", ".join(c.fingerprints[1])), []).append(v.ratio)
    allr = [r for g in groups.values() for r in g]
    if not allr:
        return []
    out = ["", f"geometric mean of median B/A over {len(allr)} cells: {math.exp(np.mean(np.log(allr))):.3f}"]
    if len(groups) > 1:
        out += [
            f"  code {fa} -> {fb}: {math.exp(np.mean(np.log(g))):.3f} over {len(g)} cells"
            for (fa, fb), g in sorted(groups.items())
        ]
    return out


def _selection_lines(res: dict) -> list[str]:
    sa, sb = res["selection"]["A"], res["selection"]["B"]
    out = ["", "selection (`mpcbench select`'s rule on each store):"]
    oa, ob = sa["own"], sb["own"]
    same_deadline = oa["deadline_ms"] == ob["deadline_ms"]

    def own(o):
        if o["deadline_ms"] is None:
            return f"no deadline of its own ({o['source']})"
        return f"{o['deadline_ms']:g} ms -> {o['choice'] or 'nothing feasible'}"

    out.append(
        f"  at its deadline: A {own(oa)}; B {own(ob)}" + ("" if same_deadline else " (the stores' deadlines differ)")
    )
    if oa["choice"] != ob["choice"]:
        out.append(f"  the selection changes: {oa['choice'] or 'nothing'} -> {ob['choice'] or 'nothing'}")
    for d in sa["ladder"]:
        a, b = sa["ladder"][d], sb["ladder"][d]
        out.append(
            f"  {d:g} ms: {a or 'nothing feasible'}" + ("" if a == b else f" -> {b or 'nothing feasible'}  (changes)")
        )
    return out


# ---- Markdown ------------------------------------------------------------------------------------------
def _md(label: str) -> str:
    """A cell label inside a Markdown table cell (no column separators)."""
    return label.replace(" | ", " / ")


def render_markdown(res: dict, name_a: str, name_b: str) -> str:
    """A pull-request comment: the verdict first, then the cells that matter, then everything."""
    th = res["thresholds"]
    head = _headline(res)
    out = [
        f"### mpcbench compare: {'**FAIL**' if res['failed'] else 'pass'}",
        "",
        f"A = `{name_a}`, B = `{name_b}`",
        "",
        head[0].replace("gate: ", "") + " ",
        head[1],
        "",
    ]
    out += [f"- {r}" for r in _rules(res)] + [""]
    out += [f"- {ln}" for ln in _machine_lines(res) + _code_lines(res)] + [""]
    if res["regressions"]:
        out += ["| regression | cell | metric | verdict | gates |", "|---|---|---|---|---|"]
        out += [
            f"| {r['category']} | {_md(regression_label(r))} | {r['metric']} | {r['verdict']} | "
            f"{'yes' if r['gates'] else 'no'} |"
            for r in res["regressions"]
        ]
        out.append("")
    out += [
        "<details><summary>every cell</summary>",
        "",
        "| cell | "
        + " | ".join(f"{m} B/A [interval] verdict" for m in th.timing_metrics)
        + " | pos RMSE B-A [m] | repeats A/B | status |",
        "|" + "---|" * (len(th.timing_metrics) + 4),
    ]
    for c in res["cells"]:
        t = c.get(th.timing_metrics[0]) if th.timing_metrics else None
        out.append(
            f"| {_md(cell_label(c.cell))} | "
            + " | ".join(_timing_text(c.get(m)) for m in th.timing_metrics)
            + f" | {_acc_text(c.get('pos_rmse'))} | {f'{t.n[0]}/{t.n[1]}' if t else '-'} | {_status_text(c)} |"
        )
    out += ["", "</details>", ""]
    sel = _selection_lines(res)
    out += [sel[1], ""] + ["- " + ln.strip() for ln in sel[2:]]
    for tag, cells in (("only in A", res["only_a"]), ("only in B", res["only_b"])):
        if cells:
            out += ["", f"{tag}: " + "; ".join(_md(cell_label(k)) for k in cells)]
    return "\n".join(out) + "\n"
