"""What a bench still has to run: the store's recorded rows, which cells are recorded or stale (another code
fingerprint), unavailable presets, and the dry run that lists them."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

from mpcbench.harness.plan import expand
from mpcbench.harness.plan.estimates import estimate_crosscheck_s, estimate_s
from mpcbench.harness.records import CellSpec
from mpcbench.harness.run.drain import (
    accuracy_workers,
    describe,
)
from mpcbench.harness.store import schema
from mpcbench.harness.store.fingerprint import code_fingerprint
from mpcbench.harness.store.rows import RunKey, RunRow
from mpcbench.harness.store.writer import Store


def _fmt_s(s: float) -> str:
    return f"{s:.0f} s" if s < 120 else f"{s / 60:.1f} min" if s < 7200 else f"{s / 3600:.1f} h"


# ---- resume ------------------------------------------------------------------------------------------
def recorded_runs(store: Store) -> dict[RunKey, RunRow]:
    """{store key (`rows.RunKey`): the latest row of that key}."""
    return {r.key: r for r in schema.latest(store.rows())}


def is_recorded(row: RunRow | None, spec: CellSpec) -> bool:
    """Skip a cell whose latest row has the same config hash and status done or unavailable."""
    return row is not None and row.config_hash == spec.config_hash and row.run_status in ("done", "unavailable")


def is_stale(row: RunRow, fingerprint: str) -> bool:
    """A recorded row measured by other code: its code fingerprint differs from ``fingerprint`` (the
    running code's); a row without one (written before stores recorded it) counts as different."""
    return row.code_fingerprint != fingerprint


def recorded_crosschecks(store: Store) -> dict:
    """{(crosscheck group key, config hash): code fingerprint of its last non-error row}."""
    out: dict = {}
    for r in store.crosscheck_rows():
        if r.verdict != "error":
            out[(r.key.group, r.config_hash)] = r.code_fingerprint
    return out


def plan(
    cells: list[CellSpec], have: dict, fingerprint: str, keep_stale: bool
) -> tuple[list[CellSpec], list[CellSpec]]:
    """(cells to run, recorded cells measured by other code). A cell runs when it is not recorded
    (`is_recorded`) or, unless ``keep_stale``, when its recorded row is stale (`is_stale`)."""
    todo, stale = [], []
    for c in cells:
        row = have.get(c.key)
        if not is_recorded(row, c):
            todo.append(c)
        elif row is not None and is_stale(row, fingerprint):
            stale.append(c)
            if not keep_stale:
                todo.append(c)
    return todo, stale


def stale_line(stale_rows: list[dict], fingerprint: str, keep_stale: bool, what: str = "recorded row(s)") -> str:
    """One line saying how many recorded rows other code measured and what happens to them."""
    from collections import Counter

    fps = Counter(r.get("code_fingerprint") or "unknown" for r in stale_rows)
    fp_text = ", ".join(f"{k} ({v})" for k, v in sorted(fps.items()))
    head = f"{len(stale_rows)} {what} measured by other code (fingerprint {fp_text}; running code {fingerprint})"
    if keep_stale:
        return head + ": kept (--keep-stale); the store mixes code fingerprints"
    return head + ": rerunning them (--keep-stale keeps them)"


# ---- dry run -----------------------------------------------------------------------------------------
def unavailable_presets(suite) -> dict:
    """{preset name: why} for the suite's presets that cannot run here (their cells are recorded
    ``unavailable`` by the client itself, without spawning a process)."""
    from mpcbench.backends import availability

    out = {}
    for name, p in suite.presets.items():
        ok, why = availability(p)
        if not ok:
            out[name] = why or "unavailable"
    return out


def dry_run(suite, out, echo=print, keep_stale: bool = False) -> dict:
    """List every cell with its estimated duration; writes nothing."""
    cells, notes, checks = expand.expand(suite)
    store = Store(out)
    have = recorded_runs(store) if (store.dir / schema.RUNS_CSV).is_file() else {}
    fp = code_fingerprint()
    todo, stale = plan(cells, have, fp, keep_stale)
    run_ids = {id(c) for c in todo}
    stale_ids = {id(c) for c in stale}
    unavailable = unavailable_presets(suite)
    for name, why in sorted(unavailable.items()):
        n = sum(1 for c in cells if c.preset == name)
        echo(
            f"  note: {name} is unavailable here ({why}): its {n} cell(s) would be recorded `unavailable` "
            "without running"
        )
    total, skip = 0.0, 0
    n_acc = accuracy_workers(suite, None)
    roles = Counter(c.role for c in cells)
    echo(
        f"suite {suite.id}: {len(cells)} cells ({suite.repeats} repeat(s)), "
        f"{'timed' if suite.timing else 'untimed'}, {suite.cores} core(s) per timed cell"
        + (f", private compile cache {private_cache_dir(suite, out)}" if private_cache_dir(suite, out) else "")
        + "; roles "
        + ", ".join(f"{k} {roles[k]}" for k in schema.ROLES if roles[k])
        + (
            f" (split: untimed cells and cross-checks on {n_acc} processes, then timed cells alone)"
            if n_acc > 1
            else ""
        )
    )
    untimed_total = 0.0
    for i, c in enumerate(cells, 1):
        rec = id(c) not in run_ids
        na = c.preset in unavailable
        est = 0.0 if na else estimate_s(c)
        if rec:
            skip += 1
        elif n_acc > 1 and not c.timed:
            untimed_total += est
        else:
            total += est
        echo(
            f"  [{i}/{len(cells)}] {describe(c)}  ~{est:.1f} s"
            + ("  (recorded: would skip)" if rec else "")
            + ("  (recorded by other code: would rerun)" if not rec and id(c) in stale_ids else "")
            + ("  (recorded by other code: kept, --keep-stale)" if rec and id(c) in stale_ids else "")
            + ("  (unavailable: recorded without running)" if na and not rec else "")
        )
    if stale:
        echo(
            "  "
            + stale_line([have[c.key] for c in stale], fp, keep_stale).replace("rerunning them", "would rerun them")
        )
    cc_total = sum(estimate_crosscheck_s(s, cells) for s in checks)
    if n_acc > 1:  # the accuracy pool runs untimed cells and cross-checks n_acc at a time
        total += (untimed_total + cc_total) / n_acc
        cc_total = 0.0
    for s in checks:
        echo(f"  crosscheck {describe(s)} presets {','.join(s.presets)}  ~{estimate_crosscheck_s(s, cells):.0f} s")
    for n in notes:
        echo(f"  note: {n}")
    echo(
        f"estimated {_fmt_s(total + cc_total)} for {len(cells) - skip} cell(s) to run"
        + (f" and {len(checks)} crosscheck(s)" if checks else "")
        + (f"; {skip} already recorded" if skip else "")
        + " (estimate from a table of per-step costs, mpcbench.harness.plan.estimates; nothing written)"
    )
    return {
        "cells": len(cells),
        "to_run": len(cells) - skip,
        "estimate_s": total + cc_total,
        "notes": notes,
        "stale": len(stale),
    }


def private_cache_dir(suite, out) -> str | None:
    """STORE/compile-cache (absolute) for a suite with ``compile_cache = "private"``, else None (shared)."""
    from mpcbench.harness.plan.suites import PRIVATE_CACHE_DIR

    if getattr(suite, "compile_cache", "shared") != "private":
        return None
    return str((Path(out) / PRIVATE_CACHE_DIR).resolve())
