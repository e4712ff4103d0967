"""Suite -> cell specs: every run cell (problem x controller x preset x M x seeds x overrides x repeat)
and every crosscheck spec, with the records and hashes that identify them in the store.

The cell spec fields are listed in `mpcbench.harness.run.cells`; `expand` is what `mpcbench bench`
runs before anything is executed (nothing here runs a controller).
"""

from __future__ import annotations

from mpcbench.harness.records import CellSpec, CrosscheckSpec
from mpcbench.harness.store import schema
from mpcbench.harness.store.provenance import package_versions
from mpcbench.harness.store.rows import CrosscheckKey, RunKey


# ---- the record a cell's hash covers ---------------------------------------------------------------
def _problem_record(problem) -> dict:
    """The parsed problem as run (`spec.problem.problem_record`: every parsed value, defaults filled
    in), without the words and the paper's numbers, which do not change the simulation."""
    from mpcbench.spec.problem import problem_record

    rec = problem_record(problem)
    rec.pop("description", None)
    rec.pop("paper", None)
    return rec


def preset_record(preset) -> dict | None:
    """The preset as its cells' hash covers it; an exported controller's (``backend = "exported"``) also the
    SHA-256 of its project's manifest, which holds every file's: exporting again reruns its cells."""
    if preset is None:
        return None
    rec = {"name": preset.name, "backend": preset.backend, "options": preset.options, "native": preset.native}
    if preset.backend == "exported":
        from mpcbench.backends.exported import manifest_sha256

        rec["export_sha256"] = manifest_sha256(preset)
    return rec


# How a cell is measured changes what its row means (timing in isolation or not, the core budget,
# a cold private compile cache, a second set-up, timed cells run concurrently on disjoint CPUs):
# a value other than the default enters the config hash, so changing it reruns the cell. Defaults
# stay out, so hashes of rows measured with the defaults are unchanged.
MEASUREMENT_DEFAULTS = {
    "timed": True,
    "cores": 1,
    "compile_cache": "shared",
    "setup_warm": False,
    "isolation": "one-at-a-time",
}


def measurement_fields(spec: dict) -> dict:
    """The measurement settings of ``spec`` that differ from `MEASUREMENT_DEFAULTS`."""
    return {k: spec[k] for k, d in MEASUREMENT_DEFAULTS.items() if k in spec and spec[k] != d}


def config_hash(problem_rec: dict, preset_rec: dict | None, spec: dict, versions: dict) -> str:
    rec = {
        "problem": problem_rec,
        "preset": preset_rec,
        "controller": spec["controller"],
        "support_size": spec["support_size"],
        "gp_seed": spec["gp_seed"],
        "noise_seed": spec["noise_seed"],
        "overrides": spec["overrides"],
        "versions": versions,
    }
    if spec.get("rt_policy"):  # real-time cells only: an ideal cell's hash is unchanged
        rec["realtime"] = {
            "policy": spec["rt_policy"],
            "target_slowdown": spec["target_slowdown"],
            "latency": spec["rt_latency"],
            "trace": spec.get("rt_trace"),
            "deadline_ms": spec["deadline_ms"],
        }
    rec.update(measurement_fields(spec))
    return schema.short_hash(rec)


def with_isolation(cells: list[CellSpec], concurrent: bool) -> list[CellSpec]:
    """The cells, with timed cells that an executor runs concurrently (on disjoint CPUs) marked in their
    config hash."""
    if not concurrent:
        return list(cells)
    return [
        c.replace(
            isolation="concurrent", config_hash=schema.short_hash({"config": c.config_hash, "isolation": "concurrent"})
        )
        if c.timed and c.isolation != "concurrent"
        else c
        for c in cells
    ]


def spec_key(spec: dict) -> RunKey:
    """The store key of a cell (`schema.KEY`), typed as the reader returns it (empty -> None): a spec names
    the key's solver ``preset`` and its overrides ``overrides_json``."""
    return RunKey.of_spec(spec)


def realtime_variants(suite) -> list[tuple]:
    """(rt_policy, target_slowdown) of every cell of one configuration: (None, None) is the ideal run."""
    rt = getattr(suite, "realtime", None)
    if not rt:
        return [(None, None)]
    return ([(None, None)] if rt["ideal"] else []) + [(p, f) for p in rt["policy"] for f in rt["target_slowdown"]]


# ---- suite -> cell specs ---------------------------------------------------------------------------
def default_support_size(problem, controller: str) -> int:
    """The problem's own M for a GP controller (`SupportPlan.default_M`)."""
    from mpcbench.spec.support import SupportPlan

    return SupportPlan.default_M(problem.gp, controller)


def _excluded(suite, cell: dict) -> bool:
    """Whether an ``exclude`` entry matches the cell: every key, each a value or a list of values (any of
    them); a key naming an ``[overrides]`` axis matches that axis' value of the cell."""
    from mpcbench.harness.plan.overrides import EXCLUDE_KEYS

    def one(k, v):
        if k == "problem":
            return cell["problem"] == v or cell["problem_name"] == v
        if k == "solver":
            return cell["preset"] == v
        if k not in EXCLUDE_KEYS:
            return k in cell["overrides"] and cell["overrides"][k] == v
        return cell.get(k) == v

    # a list is one value of a list-valued override axis, or a list of values
    return any(
        all(any(one(k, x) for x in ([v] + v if isinstance(v, list) else [v])) for k, v in e.items())
        for e in suite.exclude
    )


def expand(suite, versions: dict | None = None) -> tuple[list[CellSpec], list[str], list[CrosscheckSpec]]:
    """(run cells in run order, notes on combinations left out and why, crosscheck specs).

    pid once per problem x seeds x overrides x repeat; nominal and oracle once per preset;
    GP controllers per preset x M (online only for M > its window). Run order: `run_order`
    (repeat-major, the presets of one compared configuration adjacent and rotated each repeat).
    """
    from mpcbench.spec.names import GP_CONTROLLERS, MPC_CONTROLLERS
    from mpcbench.harness.plan.overrides import problem_table
    from mpcbench.spec.conditions import has_noise
    from mpcbench.spec.problem import parse_problem

    versions = versions or package_versions()
    presets = _preset_infos(suite)
    configs, notes, checks = [], [], []
    for pname in suite.problems:
        pdata, ptext, pfile = suite.problem_data[pname], suite.problem_texts[pname], str(suite.problem_files[pname])
        for cond, combo in _condition_combos(suite):
            ov_json = schema.canonical_json(combo)
            base = parse_problem(problem_table(pdata, combo, condition=cond), pfile)
            gp_seeds = suite.gp_seeds if suite.gp_seeds is not None else [base.gp.seed]
            noise_seeds = suite.noise_seeds if suite.noise_seeds is not None else [base.noise_seed]
            if not has_noise(base):  # exact measurements: the noise seed changes nothing, one is run
                noise_seeds = noise_seeds[:1]
            split = suite.timing and getattr(suite, "roles", "joint") == "split"
            for gs in gp_seeds:
                crosscheck_cfg = {}
                for ns in noise_seeds:
                    # split: the first seed pair is timed (`repeats` times), every other pair is one untimed
                    # accuracy cell; joint: every cell is timed (or not) `repeats` times
                    timed_pair = (gs, ns) == (gp_seeds[0], noise_seeds[0])
                    measure = (
                        {"timed": suite.timing, "repeats": suite.repeats, "repeats_split": split}
                        if not split or timed_pair
                        else {"timed": False, "repeats": 1, "repeats_split": False}
                    )
                    pb = parse_problem(problem_table(pdata, combo, gs, ns, condition=cond), pfile)
                    prec = _problem_record(pb)
                    deadline = suite.deadline_ms if suite.deadline_ms is not None else 1e3 * pb.dt / 2
                    for ctl in suite.controllers:
                        if ctl not in GP_CONTROLLERS and gs != gp_seeds[0]:
                            continue  # the GP seed changes nothing without a GP: measured at the first one
                        entries = _entries(suite, pb, ctl, notes)
                        for preset, M in entries:
                            if not _exported_fits(suite, preset, pb, ctl, M, gs, combo, notes):
                                continue
                            pr = presets[preset] if preset else None
                            cell = {
                                "suite": suite.id,
                                "problem": pb.id,
                                "condition": cond.id,
                                "condition_record": cond.record,
                                "problem_name": pname,
                                "problem_file": pfile,
                                "problem_text": ptext,
                                "controller": ctl,
                                "preset": preset or "",
                                "preset_text": pr["preset_text"] if pr else None,
                                "preset_dict": pr["preset_dict"] if pr else None,
                                "preset_file": pr["preset_file"] if pr else None,
                                "support_size": M,
                                "gp_seed": gs,
                                "noise_seed": ns,
                                "overrides": combo,
                                "overrides_json": ov_json,
                                "timed": measure["timed"],
                                "repeats": measure["repeats"],
                                "repeats_split": measure["repeats_split"],
                                "cores": suite.cores,
                                "deadline_ms": float(deadline),
                                "problem_hash": schema.short_hash(prec),
                                "preset_hash": pr["hash"] if pr else None,
                                "steps": pb.steps,
                                "compile_cache": suite.compile_cache,
                                "setup_warm": bool(suite.setup_warm) and ctl != "pid",
                            }
                            if pb.gp.data:  # the logs' content travels with the cell (workers get no paths)
                                cell["gp_logs"] = {lg.name: lg.text for lg in pb.gp.data}
                            if _excluded(suite, cell):
                                continue
                            configs += _variants(suite, cell, prec, pr, versions)
                            if suite.crosscheck and ctl in MPC_CONTROLLERS and (not split or gs == gp_seeds[0]):
                                crosscheck_cfg.setdefault(
                                    (ctl, M), {"problem": pb, "prec": prec, "cell": cell, "presets": []}
                                )
                                if preset not in crosscheck_cfg[(ctl, M)]["presets"]:
                                    crosscheck_cfg[(ctl, M)]["presets"].append(preset)
                for (ctl, M), cc in crosscheck_cfg.items():
                    checks.append(_crosscheck_spec(suite, cc, ctl, M, presets, versions))
    return run_order(configs, suite.repeats), sorted(set(notes)), checks


def _preset_infos(suite) -> dict:
    """Each preset of the suite as a cell carries it: the text it was read from (`SolverPreset.text`; the
    fields of a generated one), its record and that record's hash."""
    presets = {}
    for name, p in suite.presets.items():
        if p.backend == "exported":  # its project's path made absolute: the cell's preset text is read elsewhere
            presets[name] = {"preset_text": _exported_text(p), "preset_dict": None, "preset_file": p.source}
        elif p.text:
            presets[name] = {"preset_text": p.text, "preset_dict": None, "preset_file": p.source}
        else:
            presets[name] = {
                "preset_text": None,
                "preset_file": p.source,
                "preset_dict": {
                    "name": p.name,
                    "backend": p.backend,
                    "description": p.description,
                    "options": p.options,
                    "native": p.native,
                    "source": p.source,
                },
            }
        presets[name]["record"] = preset_record(p)
        presets[name]["hash"] = schema.short_hash(presets[name]["record"])
    return presets


def _exported_text(p) -> str:
    """An exported controller's preset file, its ``options.project`` absolute (`backends.exported.project_dir`)."""
    import tomlkit

    from mpcbench.backends.exported import project_dir

    doc = {"name": p.name, "backend": p.backend, "description": p.description}
    doc["options"] = dict(p.options, project=str(project_dir(p)))
    return tomlkit.dumps(doc)


def _exported_fits(suite, preset: str, pb, ctl: str, M, gp_seed, combo: dict, notes: list) -> bool:
    """Whether an exported controller's preset runs in this cell: only for the controller, problem, M, GP seed,
    horizon and overrides it was exported with (they are compiled into the library; a ``duration`` override,
    the length of the run, is not); a cell left out is said in ``notes``. True for every other preset."""
    p = suite.presets.get(preset) if preset else None
    if p is None or p.backend != "exported":
        return True
    from mpcbench.backends.exported import project_dir, read_manifest

    man, _ = read_manifest(project_dir(p))  # validated when the preset was loaded
    man = man or {}
    cell = {"controller": ctl, "problem": pb.id, "support_size": M, "horizon": pb.horizon}
    if man.get("gp_seed") is not None:
        cell["gp_seed"] = gp_seed
    ov = {k: v for k, v in combo.items() if k not in ("duration", "N", "horizon")}
    cell["overrides"] = ov
    want = dict(man, overrides={k: v for k, v in (man.get("overrides") or {}).items() if k != "duration"})
    for k, v in cell.items():
        if want.get(k) != v:
            notes.append(
                f"{pb.id}: {ctl} / {preset} left out at {k} = {v!r}: its project {project_dir(p)} was exported "
                f"with {k} = {want.get(k)!r} (the configuration is compiled in)"
            )
            return False
    return True


def _entries(suite, pb, ctl: str, notes: list) -> list[tuple]:
    """(preset, M) of one controller on one problem: pid once, nominal / oracle per preset, a GP controller
    per preset x support size M (a left-out M said in ``notes``)."""
    from mpcbench.spec.names import GP_CONTROLLERS

    if ctl == "pid":
        entries = [(None, None)]
    elif ctl not in GP_CONTROLLERS:
        entries = [(s, None) for s in suite.solvers]
    else:
        from mpcbench.spec.support import SupportPlan

        entries = []
        for M in suite.support_sizes or [default_support_size(pb, ctl)]:
            found = SupportPlan.problem(pb.gp, ctl, M)  # what M means and may be: one definition
            if found is not None:
                notes.append(f"{pb.id}: {ctl} M = {M} left out: expected {found[0]}")
                continue
            entries += [(s, M) for s in suite.solvers]
    return entries


def _variants(suite, cell: dict, prec: dict, pr: dict | None, versions: dict) -> list[dict]:
    """The cell once per real-time variant of the suite (the ideal run, and each policy x slowdown of a timed
    cell), each with its config hash."""
    out = []
    for pol, slow in realtime_variants(suite):
        if pol and not cell["timed"]:
            continue  # real-time rows keep their latency measured: timed seed pair only
        variant = dict(
            cell,
            rt_policy=pol,
            target_slowdown=slow,
            rt_latency=suite.realtime["latency"] if pol else None,
            rt_trace=None,
        )
        if pol and suite.realtime.get("replay") is not None:
            from mpcbench.control.realtime import match_replay

            variant["rt_trace"] = match_replay(suite.realtime["replay"], variant, f"{suite.source}: realtime.latency")
        variant["config_hash"] = config_hash(prec, pr["record"] if pr else None, variant, versions)
        out.append(variant)
    return out


def cell_role(cell: dict, repeat: int) -> str:
    """`schema.ROLES` of one cell: real-time and joint timed cells are both; in a split suite the timed
    seed pair's repeat 0 is both (its closed loop is that pair's accuracy too), its other repeats timing;
    untimed cells accuracy."""
    if cell.get("rt_policy"):
        return "both"
    if not cell.get("timed"):
        return "accuracy"
    if cell.get("repeats_split"):
        return "both" if repeat == 0 else "timing"
    return "both"


def pairing_key(spec: dict) -> tuple:
    """The store key of a cell without its preset and repeat: cells sharing it are the ones a report
    compares (the same problem, condition, controller, M, seeds, overrides and real-time variant)."""
    return spec_key(dict(spec, repeat=None)).pairing


def run_order(configs: list[dict], repeats: int) -> list[CellSpec]:
    """Cells in run order, paired: repeat-major (every configuration's repeat r before any repeat r + 1);
    inside a repeat the configurations sharing a `pairing_key` run back to back, their presets
    rotated by r places (repeat r starts with the group's r-th preset, modulo its size), so the cells a
    ratio compares run minutes-close and no preset always runs first. Each cell gets ``repeat``, its
    ``key`` and ``run_order`` (its 0-based position in this list)."""
    groups: dict = {}
    for c in configs:
        groups.setdefault(pairing_key(c), []).append(c)
    cells = []
    for r in range(max([repeats] + [c.get("repeats", repeats) for c in configs])):
        for g in groups.values():
            g = [c for c in g if r < c.get("repeats", repeats)]
            if not g:
                continue
            k = r % len(g)
            for c in g[k:] + g[:k]:
                cell = dict(c, repeat=r, run_order=len(cells))
                cell.pop("repeats", None)
                cell.pop("repeats_split", None)
                cell["role"] = cell_role(c, r)
                cell["key"] = spec_key(cell)
                cells.append(CellSpec.from_dict(cell))
    return cells


def _condition_combos(suite) -> list:
    """(condition, overrides) pairs: every condition of the suite (default: ideal) x every override combination."""
    import itertools

    from mpcbench.harness.plan.overrides import override_combinations
    from mpcbench.spec.conditions import Condition

    conds = list(suite.conditions.values()) or [Condition("ideal", "", "<default>")]
    return list(itertools.product(conds, override_combinations(suite.overrides)))


def _crosscheck_spec(suite, cc, ctl, M, presets, versions) -> CrosscheckSpec:
    from mpcbench.backends.presets import get_preset

    cell = cc["cell"]
    names = list(cc["presets"])
    texts = {}
    for n in sorted(set(names) | {"ipopt"}):
        if n in presets:
            texts[n] = {"preset_text": presets[n]["preset_text"], "preset_dict": presets[n]["preset_dict"]}
        else:  # the reference preset, when the suite does not list it
            texts[n] = {"preset_text": get_preset(n).text, "preset_dict": None}
    recs = {n: presets[n]["record"] if n in presets else None for n in sorted(texts)}
    spec = {
        "suite": suite.id,
        "problem": cell["problem"],
        "condition": cell["condition"],
        "condition_record": cell["condition_record"],
        "problem_file": cell["problem_file"],
        "problem_text": cell["problem_text"],
        "controller": ctl,
        "support_size": M,
        "gp_seed": cell["gp_seed"],
        "noise_seed": cell["noise_seed"],
        "overrides": cell["overrides"],
        "overrides_json": cell["overrides_json"],
        "presets": names,
        "preset_texts": texts,
        "reference": "ipopt",
        "samples": suite.crosscheck_samples,
        "timed": False,
        "compile_cache": suite.compile_cache,
    }
    if cell.get("gp_logs"):
        spec["gp_logs"] = cell["gp_logs"]
    spec["config_hash"] = schema.short_hash(
        {
            "problem": cc["prec"],
            "controller": ctl,
            "support_size": M,
            "gp_seed": cell["gp_seed"],
            "noise_seed": cell["noise_seed"],
            "overrides": cell["overrides"],
            "presets": recs,
            "reference": "ipopt",
            "samples": suite.crosscheck_samples,
            "versions": versions,
        }
    )
    group = CrosscheckKey.group_of_spec(dict(cell, suite=suite.id, controller=ctl, support_size=M))
    spec["key"] = tuple(group.values())  # `schema.CROSSCHECK_GROUP`: every preset of the cross-check shares it
    return CrosscheckSpec.from_dict(spec)
