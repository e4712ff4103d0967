"""deployment.toml: the chosen configuration of a selection written as plain data beside its store
(`mpcbench select`); `mpcbench.harness.select.deploy` reads it back into a controller."""

from __future__ import annotations

import json
from pathlib import Path

from mpcbench.errors import UserError
from mpcbench.harness.store import schema
from mpcbench.harness.select.selection import GP_CONTROLLERS, Selection, select
from mpcbench.harness.store.reader import Store, load_store, problem_settings


DEPLOYMENT_VERSION = 3  # 3: + [provenance], [selection], [conditions.*], [[values]]; configuration overrides only
# override paths (after the suite's aliases) that describe the scenario, not the deployed configuration: they stay
# out of deployment.toml (`run --config` runs the problem file's own scenario); everything else (horizon, dt,
# weights.*, limits.*, gp.*, ...) configures the controller and is kept
SCENARIO_OVERRIDES = ("duration", "reference", "disturbance", "sensor", "sim", "plant", "initial_state", "vehicle")


def split_overrides(ov: dict) -> tuple[dict, dict]:
    """(configuration overrides, scenario overrides) of a row's overrides (`SCENARIO_OVERRIDES`)."""
    from mpcbench.harness.plan.suites import OVERRIDE_ALIASES

    conf, scen = {}, {}
    for k, v in ov.items():
        head = OVERRIDE_ALIASES.get(k, k).split(".")[0]
        (scen if head in SCENARIO_OVERRIDES else conf)[k] = v
    return conf, scen


def judged_alone(store: Store, sel: Selection) -> dict:
    """What lets the deployment be judged and reproduced without its store: the code fingerprint and package
    versions that measured it, the conditions it was chosen under (their definitions), the rule (weights, scales,
    requirements) and the store's values per problem and condition (mean over seeds and repeats)."""
    from mpcbench.control.metric_registry import BY_NAME
    from mpcbench.harness.store.fingerprint import code_fingerprint
    from mpcbench.spec.strict import parse_toml

    ch = sel.choice
    rows = list(ch.cells.values())
    conds = sorted({k[1] for k in ch.cells})
    defs = {}
    for cid in conds:
        f = store.path / schema.INPUTS_DIR / "conditions" / f"{cid}.toml"
        defs[cid] = (
            parse_toml(f.read_text(encoding="utf-8"), str(f)) if f.is_file() else {"id": cid, "note": "no snapshot"}
        )
    prov = {
        "code_fingerprints": sorted({r.code_fingerprint for r in rows if r.code_fingerprint}) or ["unknown"],
        "selected_by_code": code_fingerprint(),
        "versions": {str(k): str(v) for k, v in sorted(((store.machine or {}).get("versions") or {}).items())},
        "store": str(store.path),
    }
    rule = sel.rule
    selection = {
        "weights": dict(rule.weights),
        "aggregate": rule.aggregate,
        "normalise": rule.normalise,
        "resolution": rule.resolution,
        "scales": {
            p: {m: {"value": s, "unit": BY_NAME[m].unit, "source": src} for m, (s, src) in v.items()}
            for p, v in sorted(sel.scales.items())
        },
        "requirements": [
            {k: e[k] for k in ("metric", "bound", "unit", "source", "worst", "where", "broken", "cells")}
            for e in ch.requirements
        ],
        "confidence": sel.confidence.text() if sel.confidence else "-",
    }
    values = []
    metrics = [m for m in ch.metrics]
    for p, cond in sorted({(k[0], k[1]) for k in ch.cells}):
        cell_rows = [r for k, r in ch.cells.items() if k[0] == p and k[1] == cond]
        ent = {"problem": p, "condition": cond, "cells": len(cell_rows)}
        ent["gp_seeds"] = sorted({r.gp_seed for r in cell_rows if r.gp_seed is not None})
        ent["noise_seeds"] = sorted({r.noise_seed for r in cell_rows if r.noise_seed is not None})
        for m in metrics:
            vs = [BY_NAME[m].value(r) for r in cell_rows]
            vs = [v for v in vs if v is not None]
            if vs:
                ent[m] = sum(vs) / len(vs)
        values.append(ent)
    return {"provenance": prov, "selection": selection, "conditions": defs, "values": values}


def deployment_doc(store: Store, sel: Selection) -> dict:
    """The deployment.toml content (plain data) for the selection's choice."""
    ch = sel.choice
    c, s, m, ov = ch.config[:4]
    if c == "pid":
        return pid_deployment_doc(store, sel)
    preset = _chosen_preset(store, s)
    rows = [ch.cells[k] for k in sorted(ch.cells, key=lambda k: tuple((v is None, v) for v in k))]
    gp_cfg, gp_seeds = {}, sorted({r.gp_seed for r in rows if r.gp_seed is not None})
    for r in rows:
        js = store.run_json(r)
        g = problem_settings(js).get("gp")
        if g:
            gp_cfg = {k: v for k, v in g.items() if v is not None}
            break
    if c in GP_CONTROLLERS and not gp_cfg:
        raise UserError(
            f"{store.path}: {schema.RUNS_DIR}/: expected the run JSON (settings.problem.gp) of the chosen "
            f"{c} configuration, got none readable: no GP deployment can be written without its GP "
            "settings"
        )
    if gp_seeds and c in GP_CONTROLLERS:
        gp_cfg["seed"] = gp_seeds[0]
    pin = gp_model_pin(store, rows, gp_cfg.get("seed"), len(gp_seeds)) if c in GP_CONTROLLERS else None
    problems = _problem_entries(store, rows)
    evidence = _evidence(store, sel, rows, gp_seeds)
    doc = {"schema_version": DEPLOYMENT_VERSION, "controller": c, "solver": s}
    if m is not None:
        doc["support_size"] = m
    conf_ov, scen_ov = split_overrides(json.loads(ov))
    doc["overrides"] = conf_ov
    if scen_ov:
        evidence["scenario_overrides"] = json.dumps(scen_ov, sort_keys=True)  # measured with, not deployed
    doc["preset"] = preset
    doc["gp"] = gp_cfg
    doc["problems"] = problems
    doc["evidence"] = {k: v for k, v in evidence.items() if v is not None}
    doc.update(judged_alone(store, sel))
    if pin is not None:
        doc["gp_model"], doc[_PIN_RECORD] = pin
    return doc


def _chosen_preset(store: Store, s: str) -> dict:
    """The chosen preset as the store snapshotted it (a generated ``sqp-qpsolvers-*`` rebuilt from its name)."""
    preset = store.preset_snapshot(s)
    if preset is None:
        if s.startswith("sqp-qpsolvers-"):
            from mpcbench.backends.presets import get_preset

            p = get_preset(s)
            preset = {
                "name": p.name,
                "backend": p.backend,
                "description": p.description,
                "options": dict(p.options),
                "native": dict(p.native),
            }
        else:
            raise UserError(
                f"{store.path}: {schema.INPUTS_DIR}/solvers/{s}.toml: expected the preset snapshot of "
                f"the chosen configuration, got no such file"
            )
    return preset


def _problem_entries(store: Store, rows: list) -> list[dict]:
    """One entry per problem of the choice's rows: its id, its problem hashes, its snapshot's sha256."""
    problems = []
    for p in sorted({r.problem for r in rows}):
        hs = sorted({r.problem_hash for r in rows if r.problem == p and r.problem_hash})
        ent = {"id": p, "problem_hash": ",".join(hs) or "unknown"}  # per-condition values: [[values]]
        snap = store.path / schema.INPUTS_DIR / "problems" / f"{p}.toml"
        if snap.is_file():
            import hashlib

            ent["snapshot_sha256"] = hashlib.sha256(snap.read_bytes()).hexdigest()
        problems.append(ent)
    return problems


def _evidence(store: Store, sel: Selection, rows: list, gp_seeds: list) -> dict:
    """The deployment's [evidence]: the deadline, score, timing, runner-up, provenance, busy cells and, for
    a choice on real-time rows, the emulated target."""
    ch = sel.choice
    ru = sel.runner_up
    evidence = {
        "deadline_ms": sel.deadline_ms,
        "deadline_source": sel.deadline_source,
        "cores": sorted({r.cores for r in rows if r.cores is not None}),
        "score": ch.score,
        "cycle_ms_p99_max": ch.cycle_p99_max,
        "cycle_ms_median_mean": ch.cycle_median_mean,
        "repeats": ch.repeats,
        "cells": len(rows),
        "gp_seeds": gp_seeds,
        "noise_seeds": sorted({r.noise_seed for r in rows if r.noise_seed is not None}),
        "runner_up": ru.label if ru else "none",
        "runner_up_score": ru.score if ru else None,
        "runner_up_cycle_ms_p99_max": ru.cycle_p99_max if ru else None,
        "margin": sel.margin(),
        "feasible": len(sel.feasible),
        "candidates": len(sel.candidates),
        "run_ids": sorted({r.run_id for r in rows if r.run_id}),
        "git_commits": sorted({r.git_commit for r in rows if r.git_commit}),
        "config_hashes": sorted({r.config_hash for r in rows if r.config_hash}),
        "cpu": str((store.machine or {}).get("cpu", "unknown")),
    }
    if ch.spread_p99 is not None:
        evidence["repeat_spread_p99_ms"] = ch.spread_p99
    evidence.update(selection_evidence(sel))
    if store.damage:  # chosen from a store read with --accept-damaged: the file says so
        evidence["store_damage"] = store.damage[0]
    evidence["busy_cells"] = ch.busy_cells
    evidence["runner_up_busy_cells"] = ru.busy_cells if ru else 0
    if sel.busy_warning:
        evidence["busy_warning"] = sel.busy_warning
    if sel.target_slowdown is not None:  # chosen on real-time rows: an emulated target, never a measurement
        evidence["realtime"] = {
            "policy": ch.config[4],
            "target_slowdown": sel.target_slowdown,
            "emulated": True,
            "miss_streak_max": ch.miss_streak_max,
            "failure_streak_max": ch.failure_streak_max,
        }
    return evidence


def selection_evidence(sel: Selection) -> dict:
    """What the rule and its confidence say about the choice: the rule, the bootstrap, the conditions,
    the pooled cycle-time tail, effort, and the margin over the best baseline (or that a baseline won)."""
    ch, bb = sel.choice, sel.best_baseline
    ev = {
        "rule": sel.rule.as_dict(),
        "conditions": sorted({k[1] for k in ch.cells}),
        "score_interval": list(ch.interval) if ch.interval else None,
        "win_rate": sel.win_rate,
        "bootstrap_resamples": sel.resamples,
        "statistically_tied": [c.label for c in sel.tied],
        "baseline": sel.baseline_text(),
        "best_baseline": bb.label if bb else None,
        "best_baseline_score": bb.score if bb else None,
        "margin_over_best_baseline": (
            (bb.score - ch.score if sel.rule.normalise != "best" else bb.score / ch.score - 1)
            if bb and ch.score
            else None
        ),  # fixed scales: the score difference [score units]; "best": the relative margin
        "thrust_rms_N": ch.effort.get("thrust_rms_N"),
        "saturated_share": ch.effort.get("saturated_share"),
    }
    if ch.pooled and ch.pooled.get("n"):
        ev.update(
            pooled_cycle_ms_p99=ch.pooled["p99"],
            pooled_cycle_ms_p999=ch.pooled["p999"],
            pooled_cycle_samples=ch.pooled["n"],
        )
    return {k: v for k, v in ev.items() if v is not None}


def pid_deployment_doc(store: Store, sel: Selection) -> dict:
    """deployment.toml for a PID choice: no solver, the gains it ran with per problem id ([pid] is tuned per
    problem, never per condition), from the run JSONs (settings.controller), else the problem snapshots."""
    ch = sel.choice
    c, s, m, ov = ch.config[:4]
    rows = [ch.cells[k] for k in sorted(ch.cells, key=lambda k: tuple((v is None, v) for v in k))]
    problems = []
    for p in sorted({r.problem for r in rows}):
        gains = None
        for r in rows:
            ctl = ((store.run_json(r) or {}).get("settings") or {}).get("controller") or {}
            if r.problem == p and all(k in ctl for k in ("kp", "kv", "ki")):
                gains = {k: [float(v) for v in ctl[k]] for k in ("kp", "kv", "ki")}
                break
        if gains is None:
            snap = store.problem_snapshot(p) or {}
            if isinstance(snap.get("pid"), dict):
                gains = {k: [float(v) for v in snap["pid"][k]] for k in ("kp", "kv", "ki") if k in snap["pid"]}
        if not gains or len(gains) != 3:
            raise UserError(
                f"{store.path}: the chosen pid's gains on {p}: expected settings.controller kp/kv/ki in "
                f"its run JSON or a [pid] table in {schema.INPUTS_DIR}/problems/{p}.toml, got neither"
            )
        hs = sorted({r.problem_hash for r in rows if r.problem == p and r.problem_hash})
        problems.append({"id": p, "problem_hash": ",".join(hs) or "unknown", "pid": gains})
    ru = sel.runner_up
    evidence = {
        "deadline_ms": sel.deadline_ms,
        "deadline_source": sel.deadline_source,
        "cores": sorted({r.cores for r in rows if r.cores is not None}),
        "score": ch.score,
        "cycle_ms_p99_max": ch.cycle_p99_max,
        "cycle_ms_median_mean": ch.cycle_median_mean,
        "repeats": ch.repeats,
        "cells": len(rows),
        "noise_seeds": sorted({r.noise_seed for r in rows if r.noise_seed is not None}),
        "runner_up": ru.label if ru else "none",
        "runner_up_score": ru.score if ru else None,
        "margin": sel.margin(),
        "feasible": len(sel.feasible),
        "candidates": len(sel.candidates),
        "run_ids": sorted({r.run_id for r in rows if r.run_id}),
        "git_commits": sorted({r.git_commit for r in rows if r.git_commit}),
        "config_hashes": sorted({r.config_hash for r in rows if r.config_hash}),
        "cpu": str((store.machine or {}).get("cpu", "unknown")),
    }
    evidence.update(selection_evidence(sel))
    conf_ov, scen_ov = split_overrides(json.loads(ov))
    if scen_ov:
        evidence["scenario_overrides"] = json.dumps(scen_ov, sort_keys=True)
    return {
        "schema_version": DEPLOYMENT_VERSION,
        "controller": "pid",
        "overrides": conf_ov,
        "problems": problems,
        "evidence": {k: v for k, v in evidence.items() if v is not None},
        **judged_alone(store, sel),
    }


def head_to_head_record(store: Store, sel: Selection) -> dict:
    """condition -> [{controller, best configuration, feasible, score, metrics}] (`select.head_to_head`)."""
    import dataclasses

    from mpcbench.harness.select.selection import head_to_head

    h2h = head_to_head(store, sel.deadline_ms, sel.cores, dataclasses.replace(sel.rule, bootstrap=0))
    sel.head_to_head = h2h
    return {
        cond: [
            {
                "controller": ctl,
                "config": c.label,
                "feasible": c.feasible,
                "criterion": c.criterion or None,
                "score": c.score,
                **{m: v.get(cond) for m, v in c.metrics.items()},
                "cycle_ms_p99_max": c.cycle_p99_max,
            }
            for ctl, c in entries
        ]
        for cond, entries in h2h.items()
    }


GP_MODEL_FILE = "gp_model.json"  # the pinned GP model, beside deployment.toml (`gp_record` format)
_PIN_RECORD = "_gp_model_record"  # the doc's in-memory model record, written as GP_MODEL_FILE


def gp_model_pin(store: Store, rows: list, seed, n_seeds: int):
    """([gp_model] table, model record) for the chosen configuration's cells at GP seed ``seed``: the model
    the first of them recorded (its run JSON's ``gp_model``). A store whose runs recorded no model (written
    before models were recorded) gives ``refit = true``, saying why."""
    at_seed = [r for r in rows if seed is None or r.gp_seed == seed]
    rec, src = None, None
    for r in at_seed:
        g = (store.run_json(r) or {}).get("gp_model")
        if g and "training" in g:
            rec, src = g, r.run_file
            break
    if rec is None:
        return {
            "refit": True,
            "note": "the store's runs record no fitted GP model: the GP is fitted from [gp] "
            "when the deployment is loaded",
        }, None
    table = {"file": GP_MODEL_FILE, "sha256": "", "seed": seed, "model_sha256": rec["sha256"], "refit": False}
    shas = sorted({r.gp_model_sha256 for r in at_seed if r.gp_model_sha256})
    notes = []
    if n_seeds > 1:
        notes.append(f"the store has {n_seeds} GP seeds; this is the model of seed {seed}")
    if len(shas) > 1:
        notes.append(f"the cells at seed {seed} used {len(shas)} different models; this is the one of {src}")
    if notes:
        table["note"] = "; ".join(notes)
    return table, rec


def _write_gp_model(path: Path, doc: dict) -> None:
    """The doc's pinned model as GP_MODEL_FILE beside ``path``, its SHA-256 into ``doc["gp_model"]``; a
    deployment without one removes a stale GP_MODEL_FILE there."""
    from mpcbench.model import gp_record

    rec = doc.pop(_PIN_RECORD, None)
    side = Path(path).parent / GP_MODEL_FILE
    if rec is None:
        if side.is_file():
            side.unlink()
        return
    doc["gp_model"]["sha256"] = gp_record.write_model_file(side, rec)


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

    _write_gp_model(path, doc)
    text = (
        "# The deployable configuration chosen by `mpcbench select` from the store beside this file.\n"
        "# Run it: mpcbench run PROBLEM --config deployment.toml; in Python: mpcbench.load_controller(...)\n"
        + tomlkit.dumps(_toml_clean(doc))
    )
    write_text(path, text)


FAILED_SELECTION = "selection-failed.txt"  # beside deployment.toml: why the last attempt chose nothing


def nothing_feasible_cause(sel: Selection) -> str:
    """Why nothing was chosen, in one clause: the --cores filter when it removed every candidate."""
    if not sel.candidates and sel.excluded:
        budgets = sorted({e.rsplit("cores = ", 1)[-1] for e in sel.excluded})
        return (
            f"--cores {sel.cores} excluded every row ({len(sel.excluded)} row(s), measured with cores = "
            f"{', '.join(budgets)}): no candidate is left"
        )
    if not sel.candidates:
        return "the store holds no candidate (oracle-mpc is never selected: it knows the plant)"
    return f"nothing feasible at deadline {sel.deadline_ms:g} ms among {len(sel.candidates)} candidate(s)"


def select_deployment(
    store_dir,
    deadline_ms: float | None = None,
    cores: int | None = None,
    accept_damaged: bool = False,
    target_slowdown: float | None = None,
    require_quiet: bool = False,
    replace: bool = False,
) -> tuple[Selection, dict]:
    """Select from the store at store_dir and write its deployment.toml (an existing one that would change only
    with ``replace``: else a `UserError`, nothing written; "unchanged" in the record when the file already
    held these bytes). When nothing is feasible the
    last good deployment.toml is kept (removed only with ``replace``) and the failed attempt's reasons
    go to selection-failed.txt beside it; a successful selection removes that file. Returns the
    selection and its record: `Selection.as_dict()` plus "deployment" (the file written, or None) and,
    when nothing is feasible, "message" (what happened to the files). ``require_quiet``: when the
    choice or the runner-up rests on busy cells, nothing is written (an existing deployment.toml is left
    as it is) and "message" says why."""
    from mpcbench.harness.select.selection import render_text
    from mpcbench.util.io import write_text

    store = load_store(store_dir, accept_damaged=accept_damaged)
    if cores is not None and cores < 1:
        raise UserError(f"--cores: expected an integer >= 1, got {cores}")
    sel = select(store, deadline_ms, cores, target_slowdown=target_slowdown)
    target = store.path / schema.DEPLOYMENT_TOML
    failed = store.path / FAILED_SELECTION
    out = sel.as_dict()
    out["head_to_head"] = head_to_head_record(store, sel)
    if store.damage:
        out["damage"] = store.damage_warning()
    if require_quiet and sel.choice is not None and sel.busy_warning:
        out["deployment"] = None
        out["message"] = f"--require-quiet: refused, {sel.busy_warning[len('WARNING: ') :]}; no deployment.toml written"
        return sel, out
    if sel.choice is None:
        cause = nothing_feasible_cause(sel)
        write_text(
            failed,
            f"# the last `mpcbench select` on this store chose nothing: {cause}\n" + "\n".join(render_text(sel)) + "\n",
        )
        kept = target.is_file() and not replace
        removed = target.is_file() and replace
        if removed:
            target.unlink()
            _write_gp_model(target, {})  # and its pinned model beside it (a kept deployment keeps its model)
        out["deployment"] = None
        out["failed_attempt"] = str(failed)
        out["message"] = (
            f"{cause}: no deployment.toml written; reasons in {failed}"
            + (f"; kept the last good {target} (--replace removes it)" if kept else "")
            + (f"; removed {target} (--replace)" if removed else "")
        )
        return sel, out
    from mpcbench.util.io import inside

    inside(target, store.path, f"{store.path}: {schema.DEPLOYMENT_TOML}")
    from mpcbench.harness.select.deployment_write import write_or_refuse

    out["unchanged"] = write_or_refuse(target, deployment_doc(store, sel), replace, write_deployment, GP_MODEL_FILE)
    if failed.is_file():
        failed.unlink()
    out["deployment"] = str(target)
    side = target.parent / GP_MODEL_FILE
    out["gp_model_file"] = str(side) if side.is_file() else None  # the pinned GP model written beside it
    return sel, out
