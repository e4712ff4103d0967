"""`mpcbench compare STORE_A STORE_B`: two stores side by side (A before a change, B after) as a
regression gate.

Per cell (the key without suite and repeat): timing verdicts with significance, accuracy verdicts
with a tolerance, status changes, cross-check changes (the rules and the test are in
`mpcbench.harness.report.verdicts`); the selection each store makes at its deadline and along the
deadline ladder; the code fingerprints each store's rows were measured by. Outputs: text lines
(`render`), Markdown for a pull-request comment (`render_markdown`), JSON (`as_json`) and a figure
of per-cell ratios with intervals (`figure`). Exit status of the command: 1 when a regression in
the ``fail_on`` categories is found, 0 otherwise, 2 for bad input.
"""

from __future__ import annotations

import json
import math
from collections import Counter


from mpcbench.errors import UserError
from mpcbench.harness.report import verdicts as V
from mpcbench.harness.store.reader import load_store
from mpcbench.harness.report.compare_text import CELL, _cell_parts, render_markdown
from mpcbench.harness.report.compare_text import cell_label as cell_label
from mpcbench.harness.report.compare_text import regression_label as regression_label
from mpcbench.harness.report.compare_text import render as render
from mpcbench.harness.report.compare_text import xc_label as xc_label


def parse_fail_on(text: str | None) -> tuple:
    """``--fail-on a,b``: categories of `verdicts.CATEGORIES` (``none``: report only, never fail)."""
    if text is None:
        return V.DEFAULT_FAIL_ON
    items = tuple(t.strip() for t in text.split(",") if t.strip())
    if items == ("none",):
        return ()
    bad = [t for t in items if t not in V.CATEGORIES]
    if bad or not items:
        raise UserError(
            f"--fail-on: expected a comma-separated subset of {', '.join(V.CATEGORIES)} (or none), got {text!r}"
        )
    return items


def check_thresholds(th: V.Thresholds) -> None:
    for name, v, ok in (
        ("--max-slowdown", th.max_slowdown, th.max_slowdown >= 1.0),
        ("--alpha", th.alpha, 0.0 < th.alpha < 1.0),
        ("--max-rmse-increase", th.max_rmse_increase, th.max_rmse_increase >= 0.0),
        ("--max-yaw-rmse-increase", th.max_yaw_rmse_increase, th.max_yaw_rmse_increase >= 0.0),
        ("--rmse-rel", th.rmse_rel, th.rmse_rel >= 0.0),
        ("--min-repeats", th.min_repeats, th.min_repeats >= 2),
    ):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and ok):
            want = {
                "--max-slowdown": "a ratio >= 1",
                "--alpha": "a level in (0, 1)",
                "--min-repeats": "an integer >= 2",
            }.get(name, "a number >= 0")
            raise UserError(f"{name}: expected {want}, got {v}")
    bad = [m for m in th.timing_metrics if m not in V.TIMING_METRICS]
    if bad:
        raise UserError(f"--timing-metrics: expected a subset of {', '.join(V.TIMING_METRICS)}, got {', '.join(bad)}")


def _selections(store) -> dict:
    """The selection at the store's own deadline and at each deadline of the report's ladder."""
    from mpcbench.harness.report.context import LADDER_MS
    from mpcbench.harness.select.selection import default_deadline, select

    out: dict = {"own": None, "ladder": {}}
    try:
        d, src = default_deadline(store)
        sel = select(store, d)
        out["own"] = {"deadline_ms": d, "source": src, "choice": sel.choice.label if sel.choice else None}
    except UserError as exc:
        out["own"] = {"deadline_ms": None, "source": str(exc), "choice": None}
    for d in LADDER_MS:
        sel = select(store, d)
        out["ladder"][d] = sel.choice.label if sel.choice else None
    return out


def _code(store) -> dict:
    fps = Counter(r.code_fingerprint or "unknown" for r in store.runs)
    commits = sorted({r.git_commit for r in store.runs if r.git_commit})
    dirty = any(r.git_dirty for r in store.runs)
    return {"fingerprints": dict(sorted(fps.items())), "commits": commits, "dirty": dirty}


def paired_session(path_a, path_b) -> dict | None:
    """The interleaved session both stores come from (A its baseline side, B its change side), or None
    (two stores benched apart: unpaired)."""
    from mpcbench.harness.run.interleave import read_session

    sa, sb = read_session(path_a), read_session(path_b)
    if sa and sb and sa["session"] == sb["session"] and sa.get("side") == "A" and sb.get("side") == "B":
        return sa
    return None


def compare(
    path_a,
    path_b,
    thresholds: V.Thresholds | None = None,
    *,
    fail_on: tuple = V.DEFAULT_FAIL_ON,
    require_same_cells: bool = False,
    allow_machine_change: bool = False,
    accept_damaged: bool = False,
    allow_undecided: bool = False,
    allow_missing_cells: bool = False,
) -> dict:
    """Everything `compare` says about two stores (see the module docstring)."""
    th = thresholds or V.Thresholds()
    check_thresholds(th)
    A, B = load_store(path_a, accept_damaged=accept_damaged), load_store(path_b, accept_damaged=accept_damaged)
    paired = paired_session(path_a, path_b)
    res = V.compare_cells(A, B, th, allow_machine_change, paired=paired is not None)
    res["session"] = paired
    res.update(
        a=A,
        b=B,
        thresholds=th,
        fail_on=tuple(fail_on),
        require_same_cells=require_same_cells,
        allow_undecided=allow_undecided,
        allow_missing_cells=allow_missing_cells,
        code={"A": _code(A), "B": _code(B)},
        selection={"A": _selections(A), "B": _selections(B)},
    )
    res["regressions"] = V.regressions(
        res,
        tuple(fail_on),
        require_same_cells,
        th,
        allow_undecided=allow_undecided,
        allow_missing_cells=allow_missing_cells,
    )
    res["judged"] = V.timing_judged(res, th)
    res["failed"] = any(r["gates"] for r in res["regressions"])
    return res


# ---- JSON ----------------------------------------------------------------------------------------------
def as_json(res: dict, name_a: str, name_b: str) -> dict:
    th = res["thresholds"]
    cells = []
    for c in res["cells"]:
        cells.append(
            {
                "cell": dict(zip(CELL, c.cell)),
                "fingerprints": {"A": list(c.fingerprints[0]), "B": list(c.fingerprints[1])},
                "verdicts": [V.verdict_dict(v) for v in c.verdicts],
                "status": [V.verdict_dict(v) for v in c.status],
            }
        )
    return {
        "a": name_a,
        "b": name_b,
        "failed": res["failed"],
        "exit_code": 1 if res["failed"] else 0,
        "fail_on": list(res["fail_on"]),
        "require_same_cells": res["require_same_cells"],
        "allow_undecided": res.get("allow_undecided", False),
        "allow_missing_cells": res.get("allow_missing_cells", False),
        "timing_judged": dict(zip(("cells_all_metrics", "cells_some_metric", "cells_compared"), res["judged"])),
        "family": V.FAMILY,
        "paired": res.get("session"),
        "thresholds": {k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(th).items()},
        "test": V.TEST_NAME,
        "machine_differences": res["machine_differences"],
        "machine_skipped": res["machine_skipped"],
        "code": res["code"],
        "regressions": [
            dict(
                r,
                cell=None
                if r["cell"] is None
                else dict(zip(V.XC_CELL if r["category"] == "crosscheck" else CELL, r["cell"])),
            )
            for r in res["regressions"]
        ],
        "cells": cells,
        "crosscheck": [dict(x, cell=dict(zip(V.XC_CELL, x["cell"]))) for x in res["crosscheck"]],
        "only_a": [dict(zip(CELL, k)) for k in res["only_a"]],
        "only_b": [dict(zip(CELL, k)) for k in res["only_b"]],
        "selection": {
            s: {
                "own": res["selection"][s]["own"],
                "ladder": {f"{d:g}": v for d, v in res["selection"][s]["ladder"].items()},
            }
            for s in ("A", "B")
        },
    }


# ---- figure --------------------------------------------------------------------------------------------
COLOURS = {
    "slower": "tab:red",
    "faster": "tab:green",
    "same": "tab:blue",
    "noise": "tab:orange",
    "not decidable": "tab:gray",
    "failed": "black",  # new failures in B (drawn as a large X at its ratio, or at 1 without one)
}


def short_label(k: tuple) -> str:
    """A compact cell label for figures: problem / controller / preset / M / g<gp_seed> n<noise_seed> / overrides."""
    p, c, s, m, g, n, ov, rt = _cell_parts(k)
    return " / ".join([p, c, s, f"M={m}", f"g{g} n{n}"] + ([ov] if ov else []) + ([rt] if rt else []))


def figure(res: dict, path, metric: str = "median") -> None:
    """Per-cell ratio B / A of ``metric`` with its interval (log axis), the threshold band shaded."""
    from matplotlib.ticker import FormatStrFormatter, LogLocator, NullFormatter

    from mpcbench.harness.report.figures import plt, save

    th = res["thresholds"]
    items = [(short_label(c.cell), c.get(metric), c.failed) for c in res["cells"]]
    items = [(lab, v, f) for lab, v, f in items if f or (v is not None and v.ratio)]
    h = 1.6 + 0.3 * max(1, len(items))
    width = max((len(lab) for lab, _, _ in items), default=10)
    fig, ax = plt.subplots(figsize=(10, h))
    fig.subplots_adjust(left=min(0.6, 0.03 + 0.0055 * width), right=0.86, bottom=0.85 / h, top=1 - 0.35 / h)
    ax.axvspan(1 / th.max_slowdown, th.max_slowdown, color="0.92", zorder=0)
    ax.axvline(1.0, color="0.5", lw=0.8)
    for i, (lab, v, failed) in enumerate(items):
        if failed:  # new failures in B: a failure, whatever its time says
            x = v.ratio if v is not None and v.ratio else 1.0
            ax.plot([x], [i], "X", color=COLOURS["failed"], ms=10)
            continue
        assert v is not None and v.ratio is not None
        col = COLOURS.get(v.verdict, "k")
        if v.lo is not None:
            ax.errorbar([v.ratio], [i], xerr=[[v.ratio - v.lo], [v.hi - v.ratio]], fmt="o", color=col, capsize=3)
        else:
            ax.plot([v.ratio], [i], "x", color=col)
    ax.set_yticks(range(len(items)))
    ax.set_yticklabels([lab for lab, _, _ in items], fontsize=7)
    ax.set_ylim(-0.7, len(items) - 0.3)
    ax.invert_yaxis()
    ax.set_xscale("log")
    ax.xaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    ax.xaxis.set_major_formatter(FormatStrFormatter("%g"))
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.tick_params(axis="x", which="both", labelsize=7)
    ax.set_xlabel(
        f"cycle_ms_{metric}: B / A, ratio of geometric means over repeats, one-sided {1 - th.alpha:.0%} bounds\n"
        f"grey band: 1/{th.max_slowdown:g} to {th.max_slowdown:g}; x: not decidable; black X: new failures in B",
        fontsize=7,
    )
    handles = [
        plt.Line2D([], [], marker="X" if k == "failed" else "o", ls="", color=c, label=k) for k, c in COLOURS.items()
    ]
    ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    ax.set_title(f"compare: {'FAIL' if res['failed'] else 'pass'}", fontsize=9)
    save(fig, path)


def write_outputs(
    res: dict, name_a: str, name_b: str, json_path: str | None, md_path: str | None, fig_path: str | None
) -> list[str]:
    """--json/--markdown/--figure FILE outputs ("-" for stdout is handled by the caller); the files written."""
    from pathlib import Path

    from mpcbench.util.io import write_text

    written = []
    if json_path and json_path != "-":
        write_text(
            Path(json_path), json.dumps(as_json(res, name_a, name_b), indent=1, sort_keys=True, default=str) + "\n"
        )
        written.append(json_path)
    if md_path and md_path != "-":
        write_text(Path(md_path), render_markdown(res, name_a, name_b))
        written.append(md_path)
    if fig_path:
        figure(res, Path(fig_path))
        written.append(fig_path)
    return written
