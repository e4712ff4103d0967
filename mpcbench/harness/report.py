"""`mpcbench report STORE`: report.md and its PNG figures, regenerated from the store alone.

No problem file is read outside the store's ``inputs/`` snapshots (parsed as plain TOML, never
built into a `Problem`), no GP is fitted, no solver runs. Same store, same bytes: rows are
sorted, floats have fixed formats, the report carries no wall-clock date of its own, and
the figures are written without PNG metadata. Each section is one function returning
Markdown lines (`report_sections`: what the store holds; `report_decision`: what to deploy;
`report_context`: the data they share); every table has a one-line title before it.
"""
from __future__ import annotations

from pathlib import Path

from mpcbench.harness import schema
from mpcbench.harness.report_context import LADDER_MS, Ctx
from mpcbench.harness.report_decision import section_conclusion, section_flags, section_ladder, section_pareto, section_sweep
from mpcbench.harness.report_sections import (section_header, section_limitations, section_machine, section_reliability,
                                              section_settings, section_speed_targets, section_timing,
                                              section_timing_json, section_tracking)
from mpcbench.harness.store_reader import Store, load_store


def build(store: Store) -> tuple[str, dict]:
    """(report.md text, {figure file: spec}); pure function of the store's files."""
    ctx = Ctx(store)
    figures: dict = {}
    parts = [section_header(ctx), section_settings(ctx), section_tracking(ctx), section_timing(ctx),
             section_speed_targets(ctx), section_reliability(ctx), section_sweep(ctx, figures), section_pareto(ctx, figures),
             section_ladder(ctx), section_flags(ctx), section_machine(ctx), section_timing_json(ctx),
             section_limitations(ctx), section_conclusion(ctx)]
    text = "\n".join(line for part in parts for line in part).rstrip("\n") + "\n"
    return text, figures


def write_report(store_dir) -> list[Path]:
    """Write report.md and figures/*.png into the store; returns the files written."""
    from mpcbench.harness import figures as F
    from mpcbench.util.io import write_text
    store = load_store(store_dir)
    text, figs = build(store)
    figdir = store.path / schema.FIGURES_DIR
    written = []
    if figs:
        figdir.mkdir(exist_ok=True)
    for name, spec in sorted(figs.items()):
        path = figdir / name
        if spec[0] == "sweep":
            F.sweep_figure(path, spec[1])
        else:
            F.pareto_figure(path, spec[1], spec[2], deadlines=LADDER_MS, **(spec[3] if len(spec) > 3 else {}))
        written.append(path)
    md = store.path / schema.REPORT_MD
    write_text(md, text)
    return [md] + written
