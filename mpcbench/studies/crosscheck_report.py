"""Rendering of crosscheck records: the terminal summary of one record and the Markdown
summary of a directory of records (``reports/crosscheck/README.md``). Reads records only."""

from __future__ import annotations

import json
from pathlib import Path

from mpcbench.util.tables import counts_text, markdown_table, text_table

REGENERATE = "python -c \"from mpcbench.studies.crosscheck_report import regenerate; regenerate('reports/crosscheck')\""


def _sci(value, spec=".2e") -> str:
    return "-" if value is None else format(value, spec)


# ---- one record, for the terminal ------------------------------------------------------------
def render_text(record: dict) -> str:
    """What `mpcbench crosscheck` prints: a header line, one row per preset (verdict, numbers,
    reason or notes), the QP agreement and the overall verdict."""
    ref_m = record["reference_metrics"]
    lines = [
        f"crosscheck {record['problem']} / {record['controller']} (M = {record['support_size'] or '-'}), "
        f"reference {record['reference']}, {record['samples']} samples; reference pos RMSE "
        f"{ref_m['pos_rmse']:.4f} m"
    ]
    rows = []
    for name, b in record["backends"].items():
        if b["verdict"] == "skipped":
            rows.append([name, "-", "skipped", "", "", "", "", "", b.get("reason", "")])
            continue
        text = b["reason"] or "; ".join(b.get("notes", [])) or counts_text(b["statuses"])
        if b["mode"] == "rti":
            cl = b["closed_loop"]
            text = (
                f"closed-loop pos RMSE {cl['pos_rmse']:.4f} vs {cl['reference_pos_rmse']:.4f} "
                f"(|du0| reported, not judged)" + (f"; {b['reason']}" if b["reason"] else "")
            )
        rows.append(
            [
                name,
                b["mode"],
                b["verdict"],
                _sci(b["max_abs_du0_N"]),
                _sci(b["max_abs_dU_N"]),
                _sci(b["rel_objective"]),
                _sci(b["max_dynamics_residual"]),
                _sci(b["max_bound_violation"]),
                text,
            ]
        )
    lines.append(
        text_table(
            [
                "backend",
                "mode",
                "verdict",
                "max|du0| N",
                "max|dU| N",
                "rel obj",
                "dyn res",
                "bound viol",
                "reason / notes",
            ],
            rows,
        )
    )
    lines.append(qp_agreement_line(record["qp_agreement"]))
    band = record["rti_band"]
    lines.append(
        f"RTI band: {band['band_m']:.4f} m above the reference (stated {band['stated_m']:.4f}, spread of "
        f"{band['converged_in_spread']} converged closed loops {band['converged_spread_m']:.4f})"
    )
    lines.append("overall: PASSED" if record["passed"] else f"overall: FAILED ({record['reason']})")
    return "\n".join(lines)


def qp_agreement_line(qa: dict) -> str:
    if qa.get("passed") is None:
        return f"QP agreement: skipped ({qa.get('reason')})"
    return (
        f"QP agreement on one QP (step {qa['step']}): max |du| {qa['max_abs_du_scaled']:.2e} (scaled), "
        f"tolerance {qa['tolerance']:.0e}: {'passed' if qa['passed'] else 'FAILED'}; "
        + ", ".join(f"{k}: {v['status']}" for k, v in qa["solvers"].items())
        + "".join(f"; left out {k}: {why}" for k, why in qa.get("dropped", {}).items())
    )


# ---- a directory of records, as Markdown --------------------------------------------------------
def load_records(directory) -> list[dict]:
    return [json.loads(f.read_text()) for f in sorted(Path(directory).glob("*.json"))]


def _case(record: dict) -> str:
    return f"{record['problem']} / {record['controller']}"


def section_header(records: list[dict], presets: list[str]) -> str:
    return "\n".join(
        [
            "# Cross-check of every backend against the IPOPT reference",
            "",
            f"Regenerate this page (and re-judge the records with the current rules) with `{REGENERATE}`.",
            "Each JSON: `mpcbench crosscheck PROBLEM --controller C --samples 20 --closed-loop --solvers "
            + ",".join(presets)
            + " --json PROBLEM_C.json` (reference `ipopt`; M = 20 for offline-gp-mpc).",
            "",
            "Verdicts: a converged backend passes when every replayed sample returns a usable solution within "
            "max |du0| <= 1e-4 x thrust range, RK4 defect <= 1e-6 and bound violation <= 1e-6 (checked on the returned "
            "trajectory, independently of the solver). An RTI backend (one QP per step) is judged one-sided on "
            "closed-loop tracking: no failed step and pos RMSE at most the reference's plus a band, the wider of "
            "5 % / 1 mm and the spread of the converged backends' closed loops.",
        ]
    )


def section_verdicts(records: list[dict], presets: list[str]) -> str:
    rows = []
    for d in records:
        cells = [d["backends"].get(p, {}).get("verdict", "-") for p in presets]
        rows.append([_case(d), "pass" if d["passed"] else "FAIL"] + cells)
    table = markdown_table(["case", "overall"] + presets, rows, title="Verdict per case and preset")
    failed = [(d, name, b) for d in records for name, b in d["backends"].items() if b.get("verdict") == "fail"]
    lines = ["## Verdicts", "", table, ""]
    if failed:
        lines += ["Reasons:", ""] + [f"- {_case(d)}, {name}: {b['reason']}" for d, name, b in failed]
    else:
        lines.append("No preset failed a check.")
    return "\n".join(lines)


def section_replay(records: list[dict], presets: list[str]) -> str:
    rows = []
    for d in records:
        cells = []
        for p in presets:
            b = d["backends"].get(p, {})
            if b.get("verdict", "skipped") == "skipped":
                cells.append("skipped")
            else:
                value = f"{b['max_abs_du0_N']:.1e}"
                cells.append(f"({value})" if b["mode"] == "rti" else value + ("" if b["passed"] else " FAIL"))
        rows.append([_case(d), f"{d['qp_agreement'].get('max_abs_du_scaled', float('nan')):.1e}"] + cells)
    return "\n".join(
        [
            "## Open-loop replay",
            "",
            markdown_table(
                ["case", "QP agreement"] + presets,
                rows,
                title="max |du0| [N] against the reference (limit 1e-4 x thrust range = 0.012 N); "
                "QP agreement: max |du| on one QP, thrust in units of its limit",
            ),
            "",
            "RTI cells in brackets: one QP per step by design; its |du0| is reported, not judged.",
        ]
    )


def _closed_loop_cells(record: dict, presets: list[str], fmt) -> list[str]:
    """One cell per preset: ``fmt(closed_loop)``, or "-" without a closed-loop run."""
    cells = []
    for p in presets:
        cl = record["backends"].get(p, {}).get("closed_loop")
        cells.append("-" if cl is None else fmt(cl))
    return cells


def section_closed_loop(records: list[dict], presets: list[str]) -> str:
    def rmse(cl):
        return f"{cl['pos_rmse']:.4f}" + (f" ({cl['failures']} failed)" if cl["failures"] else "")

    rows = [
        [_case(d), f"{d['reference_metrics']['pos_rmse']:.4f}", f"{d['rti_band']['band_m']:.4f}"]
        + _closed_loop_cells(d, presets, rmse)
        for d in records
    ]
    return "\n".join(
        [
            "## Closed loop",
            "",
            markdown_table(
                ["case", "ipopt", "RTI band"] + presets,
                rows,
                title="Closed-loop position RMSE [m] per backend (reference ipopt; RTI band [m] above it)",
            ),
            "",
            '"failed": closed-loop steps without a usable solution (the controller applied its shifted previous '
            "plan); for converged backends these are recorded, not judged (the verdict is the open-loop replay).",
        ]
    )


def _median_p99(times: dict) -> str:
    return f"{times['median']:.1f} / {times['p99']:.1f}" if times else "-"


def section_step_times(records: list[dict], presets: list[str]) -> str:
    rows = [
        [_case(d), _median_p99(d.get("reference_solve_time_ms"))]
        + _closed_loop_cells(d, presets, lambda cl: _median_p99(cl["solve_time_ms"]))
        for d in records
    ]
    return markdown_table(
        ["case", "ipopt"] + presets,
        rows,
        title="Closed-loop median / p99 step time [ms] (stored; one run each, shared machine)",
    )


def status_totals(records: list[dict], presets: list[str]) -> dict:
    """{preset: {"replay": {status: n}, "closed_loop": {status: n}, "closed_loop_failures": n}} over all cases."""
    out = {}
    for p in presets:
        tot = {"replay": {}, "closed_loop": {}, "closed_loop_failures": 0}
        for d in records:
            b = d["backends"].get(p, {})
            for s, n in b.get("statuses", {}).items():
                tot["replay"][s] = tot["replay"].get(s, 0) + n
            cl = b.get("closed_loop")
            if cl:
                tot["closed_loop_failures"] += cl["failures"]
                for s, n in cl["statuses"].items():
                    tot["closed_loop"][s] = tot["closed_loop"].get(s, 0) + n
        out[p] = tot
    return out


def section_statuses(records: list[dict], presets: list[str]) -> str:
    totals = status_totals(records, presets)
    rows = [
        [
            p,
            counts_text(dict(sorted(t["replay"].items()))),
            counts_text(dict(sorted(t["closed_loop"].items()))),
            t["closed_loop_failures"],
        ]
        for p, t in totals.items()
    ]
    return "\n".join(
        [
            "## Statuses",
            "",
            markdown_table(
                ["preset", "replayed samples", "closed-loop steps", "closed-loop failed steps"],
                rows,
                title="Solver statuses summed over all cases",
            ),
            "",
            "`inaccurate` (usable): the accuracy measure reached the acceptable tolerance but not the tight one "
            "because it stopped improving or the iterations ran out (SQP: below `acceptable_tol` = 1e-6 and no "
            "longer contracting; IPOPT: solved to acceptable level; cvxpy / QP solvers: their own "
            '"inaccurate" status). Such samples are checked like any other: the replay verdicts include them.',
        ]
    )


def section_conclusion(records: list[dict], presets: list[str]) -> str:
    n_pass = sum(d["passed"] for d in records)
    totals = status_totals(records, presets)
    replay_n = {p: sum(t["replay"].values()) for p, t in totals.items()}
    inacc = [
        f"{p} {t['replay']['inaccurate']} of {replay_n[p]}" for p, t in totals.items() if t["replay"].get("inaccurate")
    ]
    cl_fail = [
        (d, name, b["closed_loop"])
        for d in records
        for name, b in d["backends"].items()
        if b.get("closed_loop") and b["closed_loop"]["failures"]
    ]
    failed = [(d, name, b) for d in records for name, b in d["backends"].items() if b.get("verdict") == "fail"]
    lines = [f"{n_pass} of {len(records)} cases pass every check."]
    if failed:
        lines.append("Failed checks: " + "; ".join(f"{_case(d)} {name} ({b['reason']})" for d, name, b in failed) + ".")
    lines.append("Inaccurate replayed samples (usable, checked, counted): " + (", ".join(inacc) or "none") + ".")
    if cl_fail:
        lines.append(
            "Closed-loop steps without a usable solution: "
            + "; ".join(
                f"{name} {cl['failures']} in {_case(d)} (pos RMSE {cl['pos_rmse']:.4f} vs {cl['reference_pos_rmse']:.4f} m)"
                for d, name, cl in cl_fail
            )
            + "."
        )
    lines += [
        "What to conclude: every preset that passes solves the same optimal-control problem as the "
        "reference to within the stated tolerances on these cases, so a choice between them can be made "
        "on step time and robustness; "
        + (
            "the closed-loop failed steps above are where that robustness differs (a deployment should "
            "measure them on its own scenarios)."
            if cl_fail
            else "no closed-loop step failed."
        )
    ]
    return "\n\n".join(["## Conclusion"] + lines)


SECTIONS = (
    section_header,
    section_verdicts,
    section_replay,
    section_closed_loop,
    section_step_times,
    section_statuses,
    section_conclusion,
)


def render_summary(directory) -> str:
    """Markdown summary of every (judged) crosscheck JSON in ``directory``."""
    records = load_records(directory)
    if not records:
        return "no crosscheck results\n"
    presets = list(records[0]["backends"])
    return "\n\n".join(section(records, presets) for section in SECTIONS) + "\n"


def regenerate(directory) -> Path:
    """Re-judge every stored record in ``directory`` with the current rules (numbers unchanged),
    rewrite it, and write ``README.md`` from the records."""
    from mpcbench.control.crosscheck import judge
    from mpcbench.util.io import write_json, write_text

    directory = Path(directory)
    for f in sorted(directory.glob("*.json")):
        write_json(f, judge(json.loads(f.read_text())))
    path = directory / "README.md"
    write_text(path, render_summary(directory))
    return path
