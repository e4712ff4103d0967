"""deployment.toml: the chosen configuration of a selection written as plain data beside its store
(`mpcbench select`); `mpcbench.deploy` reads it back into a controller."""
from __future__ import annotations

import json
from pathlib import Path

from mpcbench.errors import UserError
from mpcbench.harness import schema
from mpcbench.harness.select import GP_CONTROLLERS, Selection, select
from mpcbench.harness.store_reader import Store, load_store, problem_settings


def deployment_doc(store: Store, sel: Selection) -> dict:
    """The deployment.toml content (plain data) for the selection's choice."""
    ch = sel.choice
    c, s, m, ov = ch.config
    preset = store.preset_snapshot(s)
    if preset is None:
        if s.startswith("sqp-qpsolvers-"):
            from mpcbench.spec.catalog import get_preset
            p = get_preset(s)
            preset = {"name": p.name, "backend": p.backend, "description": p.description,
                      "options": dict(p.options), "native": dict(p.native)}
        else:
            raise UserError(f"{store.path}: {schema.INPUTS_DIR}/solvers/{s}.toml: expected the preset snapshot of "
                            f"the chosen configuration, got no such file")
    rows = [ch.cells[k] for k in sorted(ch.cells, key=lambda k: tuple((v is None, v) for v in k))]
    gp_cfg, gp_seeds = {}, sorted({r.get("gp_seed") for r in rows if r.get("gp_seed") is not None})
    for r in rows:
        js = store.run_json(r)
        g = problem_settings(js).get("gp")
        if g:
            gp_cfg = {k: v for k, v in g.items() if v is not None}
            break
    if gp_seeds and c in GP_CONTROLLERS:
        gp_cfg["seed"] = gp_seeds[0]
    problems = []
    for p in sorted({r["problem"] for r in rows}):
        hs = sorted({r.get("problem_hash") for r in rows if r["problem"] == p and r.get("problem_hash")})
        ent = {"id": p, "problem_hash": ",".join(hs) or "unknown", "pos_rmse": ch.pos_rmse.get(p)}
        snap = store.path / schema.INPUTS_DIR / "problems" / f"{p}.toml"
        if snap.is_file():
            import hashlib
            ent["snapshot_sha256"] = hashlib.sha256(snap.read_bytes()).hexdigest()
        problems.append(ent)
    ru = sel.runner_up
    evidence = {
        "deadline_ms": sel.deadline_ms, "deadline_source": sel.deadline_source,
        "cores": sorted({r.get("cores") for r in rows if r.get("cores") is not None}),
        "score": ch.score, "cycle_ms_p99_max": ch.cycle_p99_max, "cycle_ms_median_mean": ch.cycle_median_mean,
        "repeats": ch.repeats, "cells": len(rows), "gp_seeds": gp_seeds,
        "noise_seeds": sorted({r.get("noise_seed") for r in rows if r.get("noise_seed") is not None}),
        "runner_up": ru.label if ru else "none", "runner_up_score": ru.score if ru else None,
        "runner_up_cycle_ms_p99_max": ru.cycle_p99_max if ru else None,
        "margin": sel.margin(), "feasible": len(sel.feasible), "candidates": len(sel.candidates),
        "run_ids": sorted({r.get("run_id") for r in rows if r.get("run_id")}),
        "git_commits": sorted({r.get("git_commit") for r in rows if r.get("git_commit")}),
        "config_hashes": sorted({r.get("config_hash") for r in rows if r.get("config_hash")}),
        "cpu": str((store.machine or {}).get("cpu", "unknown")),
    }
    if ch.spread_p99 is not None:
        evidence["repeat_spread_p99_ms"] = ch.spread_p99
    doc = {"schema_version": 1, "controller": c, "solver": s}
    if m is not None:
        doc["support_size"] = m
    doc["overrides"] = json.loads(ov)
    doc["preset"] = preset
    doc["gp"] = gp_cfg
    doc["problems"] = problems
    doc["evidence"] = {k: v for k, v in evidence.items() if v is not None}
    return doc


def _toml_clean(obj):
    if isinstance(obj, dict):
        return {str(k): _toml_clean(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, (list, tuple)):
        return [_toml_clean(v) for v in obj if v is not None]
    return obj


def write_deployment(path: Path, doc: dict) -> None:
    """deployment.toml, atomically."""
    import tomlkit

    from mpcbench.util.io import write_text
    text = ("# The deployable configuration chosen by `mpcbench select` from the store beside this file.\n"
            "# Run it: mpcbench run PROBLEM --config deployment.toml; in Python: mpcbench.load_controller(...)\n"
            + tomlkit.dumps(_toml_clean(doc)))
    write_text(path, text)


FAILED_SELECTION = "selection-failed.txt"   # beside deployment.toml: why the last attempt chose nothing


def nothing_feasible_cause(sel: Selection) -> str:
    """Why nothing was chosen, in one clause: the --cores filter when it removed every candidate."""
    if not sel.candidates and sel.excluded:
        budgets = sorted({e.rsplit("cores = ", 1)[-1] for e in sel.excluded})
        return (f"--cores {sel.cores} excluded every MPC row ({len(sel.excluded)} row(s), measured with cores = "
                f"{', '.join(budgets)}): no candidate is left")
    if not sel.candidates:
        return "the store holds no MPC candidate (pid and oracle-mpc are never selected)"
    return f"nothing feasible at deadline {sel.deadline_ms:g} ms among {len(sel.candidates)} candidate(s)"


def select_deployment(store_dir, deadline_ms: float | None = None, cores: int | None = None,
                      replace: bool = False) -> tuple[Selection, dict]:
    """Select from the store at store_dir and write its deployment.toml. When nothing is feasible the
    last good deployment.toml is kept (removed only with ``replace``) and the failed attempt's reasons
    go to selection-failed.txt beside it; a successful selection removes that file. Returns the
    selection and its record: `Selection.as_dict()` plus "deployment" (the file written, or None) and,
    when nothing is feasible, "message" (what happened to the files)."""
    from mpcbench.harness.select import render_text
    from mpcbench.util.io import write_text
    store = load_store(store_dir)
    if cores is not None and cores < 1:
        raise UserError(f"--cores: expected an integer >= 1, got {cores}")
    sel = select(store, deadline_ms, cores)
    target = store.path / schema.DEPLOYMENT_TOML
    failed = store.path / FAILED_SELECTION
    out = sel.as_dict()
    if sel.choice is None:
        cause = nothing_feasible_cause(sel)
        write_text(failed, f"# the last `mpcbench select` on this store chose nothing: {cause}\n"
                   + "\n".join(render_text(sel)) + "\n")
        kept = target.is_file() and not replace
        removed = target.is_file() and replace
        if removed:
            target.unlink()
        out["deployment"] = None
        out["failed_attempt"] = str(failed)
        out["message"] = (f"{cause}: no deployment.toml written; reasons in {failed}"
                          + (f"; kept the last good {target} (--replace removes it)" if kept else "")
                          + (f"; removed {target} (--replace)" if removed else ""))
        return sel, out
    write_deployment(target, deployment_doc(store, sel))
    if failed.is_file():
        failed.unlink()
    out["deployment"] = str(target)
    return sel, out
