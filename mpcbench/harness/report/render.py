"""`mpcbench report STORE`: report.md and its PNG figures, regenerated from the store alone.

No problem file is read outside the store's ``inputs/`` snapshots (parsed as plain TOML, never
built into a `Problem`), no GP is fitted, no solver runs. Same store, same bytes: rows are
sorted, floats have fixed formats, the report carries no wall-clock date of its own, and
the figures are written without PNG metadata. Each section is one function returning
Markdown lines (`report_sections`: what the store holds; `report_decision`: what to deploy;
`report_context`: the data they share); every table has a one-line title before it.

A damaged store is refused (exit 2) unless read with ``accept_damaged``; the report then opens with
the damage warning. A store without a single row is refused too: report.md and figures/ already in
the store are left as they are and the refusal says they describe an earlier runs.csv. Figures of an
earlier report that this one does not draw (`REPORT_FIGURES`) are removed, so no figure of the report
is stale; every file written resolves inside the store.
"""

from __future__ import annotations

from pathlib import Path

from mpcbench.harness.report import registry
from mpcbench.harness.report.context import LADDER_MS, Ctx
from mpcbench.harness.report.decision import (
    section_conclusion,
    section_flags,
    section_head_to_head,
    section_ladder,
    section_pareto,
    section_sweep,
)
from mpcbench.harness.report.gp import section_gp_model
from mpcbench.harness.report.pick import section_pick
from mpcbench.harness.report.realtime import section_busy, section_realtime
from mpcbench.harness.report.sections import (
    section_header,
    section_limitations,
    section_machine,
    section_reliability,
    section_settings,
    section_tracking,
)
from mpcbench.harness.report.timing import section_timing, section_timing_json
from mpcbench.harness.store import schema
from mpcbench.harness.store.reader import Store, load_store

# the figures `build` can draw (report_decision): the only files of figures/ a report removes when it no
# longer draws them (other writers, such as `reproduce`, keep their own figures there)
REPORT_FIGURES = ("sweep.png", "pareto.png")


def build(store: Store) -> tuple[str, dict]:
    """(report.md text, {figure file: spec}); pure function of the store's files."""
    ctx = Ctx(store)
    figures: dict = {}
    sections = [
        ("header", section_header),
        ("head_to_head", section_head_to_head),
        ("pick", section_pick),
        ("settings", section_settings),
        ("tracking", section_tracking),
        ("timing", section_timing),
        ("reliability", section_reliability),
        ("gp_model", section_gp_model),
        ("sweep", lambda c: section_sweep(c, figures)),
        ("pareto", lambda c: section_pareto(c, figures)),
        ("ladder", section_ladder),
        ("realtime", lambda c: section_realtime(c, figures)),
        ("flags", section_flags),
        ("busy", section_busy),
        ("machine", section_machine),
        ("timing_json", section_timing_json),
        ("limitations", section_limitations),
        ("conclusion", section_conclusion),
    ]
    parts = []
    for name, section in sections:
        parts.append(section(ctx))
        parts += [extra(ctx) for extra in registry.contributed(name)]
    warning = store.damage_warning()
    if warning:
        parts.insert(1, ["> " + line.replace("WARNING: ", "**WARNING**: ", 1) + "  " for line in warning] + [""])
    text = "\n".join(line for part in parts for line in part).rstrip("\n") + "\n"
    return text, figures


def write_report(store_dir, accept_damaged: bool = False, removed: list | None = None) -> list[Path]:
    """Write report.md and figures/*.png into the store; returns the files written (``removed``, when
    given, receives the stale figures deleted)."""
    from mpcbench.errors import UserError
    from mpcbench.harness.report import figures as F
    from mpcbench.util.io import inside, plain_name, write_text

    store = load_store(store_dir, accept_damaged=accept_damaged)
    if not store.all_runs:
        old = [p for p in (store.path / schema.REPORT_MD, store.path / schema.FIGURES_DIR) if p.exists()]
        raise UserError(
            f"{store.path / schema.RUNS_CSV}: expected at least one row, got none: no report written"
            + (
                f"; {' and '.join(str(p) for p in old)} already there describe an earlier runs.csv, not this one"
                if old
                else ""
            )
        )
    text, figs = build(store)
    inside(schema.FIGURES_DIR, store.path, f"{store.path}: {schema.FIGURES_DIR}")
    figdir = store.path / schema.FIGURES_DIR
    written = []
    if figs:
        figdir.mkdir(exist_ok=True)
    colours = F.preset_colours({r.solver or "" for r in store.runs})  # one colour per preset, every figure
    for name, spec in sorted(figs.items()):
        path = figdir / plain_name(name)
        inside(path, figdir, f"{store.path}: {schema.FIGURES_DIR}/{name}")
        if spec[0] == "sweep":
            F.sweep_figure(path, spec[1], colours)
        elif spec[0] == "slowdown":
            F.slowdown_figure(path, spec[1])
        else:
            F.pareto_figure(
                path, spec[1], spec[2], deadlines=LADDER_MS, colours=colours, **(spec[3] if len(spec) > 3 else {})
            )
        written.append(path)
    if figdir.is_dir():  # figures of an earlier report that this one does not draw
        for old in (figdir / n for n in REPORT_FIGURES):
            if old not in written and old.is_file() and not old.is_symlink():
                old.unlink()
                if removed is not None:
                    removed.append(old)
    md = store.path / schema.REPORT_MD
    inside(md, store.path, f"{store.path}: {schema.REPORT_MD}")
    write_text(md, text)
    return [md] + written
