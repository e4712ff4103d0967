"""Suite -> cell specs: every run cell (problem x condition x overrides x seeds x controller x M x preset x
real-time variant x repeat) and every crosscheck spec, with the records and hashes that identify them in the store.

The axes and their filters are declared once in `plan.axes` (`AXES`) and walked once; each point of their
product is made a `records.CellSpec` directly (`_cell`), once per real-time variant, each with its config hash;
`run_order` adds the repeats. `expand` is what `mpcbench bench` runs before anything is executed (nothing here
runs a controller).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from mpcbench.harness.plan.axes import Plan, Point, walk
from mpcbench.harness.records import CellSpec, CrosscheckSpec
from mpcbench.harness.store import schema
from mpcbench.harness.store.provenance import package_versions
from mpcbench.harness.store.rows import CrosscheckKey, RunKey


# ---- the record a cell's hash covers ---------------------------------------------------------------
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


def measurement_fields(spec: Mapping) -> dict:
    """The measurement settings of ``spec`` that differ from `MEASUREMENT_DEFAULTS`."""
    return {k: spec[k] for k, d in MEASUREMENT_DEFAULTS.items() if k in spec and spec[k] != d}


def config_hash(problem_rec: dict, preset_rec: dict | None, spec: CellSpec | Mapping, versions: dict) -> str:
    """The hash of what a cell measures: its problem and preset records, controller, M, seeds, overrides, the
    package versions, a real-time cell's emulation and the measurement settings other than the defaults."""
    spec = spec.to_dict() if isinstance(spec, CellSpec) else spec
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


def spec_key(spec: CellSpec | Mapping) -> RunKey:
    """The store key of a cell (`schema.KEY`), typed as the reader returns it (empty -> None): a spec names
    the key's solver ``preset`` and its overrides ``overrides_json``."""
    return RunKey.of_spec(spec)


def realtime_variants(suite) -> list[tuple]:
    """(rt_policy, target_slowdown) of every cell of one configuration: (None, None) is the ideal run."""
    rt = getattr(suite, "realtime", None)
    if not rt:
        return [(None, None)]
    return ([(None, None)] if rt["ideal"] else []) + [(p, f) for p in rt["policy"] for f in rt["target_slowdown"]]


# ---- suite -> cell specs: the declared axes -------------------------------------------------------
def default_support_size(problem, controller: str) -> int:
    """The problem's own M for a GP controller (`SupportPlan.default_M`)."""
    from mpcbench.spec.support import SupportPlan

    return SupportPlan.default_M(problem.gp, controller)


@dataclass(frozen=True)
class _Preset:
    """A suite's preset as its cells carry it: the text it was read from (`SolverPreset.text`), or a generated
    preset's ``fields``; its file, its record (`preset_record`) and that record's hash."""

    text: str | None
    fields: dict | None
    file: str | None
    record: dict | None
    hash: str


def expand(suite, versions: dict | None = None) -> tuple[list[CellSpec], list[str], list[CrosscheckSpec]]:
    """(run cells in run order, notes on combinations left out and why, crosscheck specs).

    The cells are the product of `axes.AXES` (pid once per problem x seeds x overrides x repeat; nominal and
    oracle once per preset; GP controllers per preset x M, online only for M > its window), each real-time
    variant of it, and the repeats. Run order: `run_order` (repeat-major, the presets of one compared
    configuration adjacent and rotated each repeat). A cross-check per (problem, condition x overrides, GP
    seed, MPC controller, M) block, in the order its first cell appears.
    """
    from mpcbench.spec.names import MPC_CONTROLLERS

    versions = versions or package_versions()
    split = bool(suite.timing) and getattr(suite, "roles", "joint") == "split"
    plan, presets = Plan(suite, split, []), _preset_infos(suite)
    planned: list[tuple[CellSpec, int, bool]] = []
    crosschecks: dict[tuple, tuple[CellSpec, dict, list]] = {}
    for p in walk(plan):
        cell = _cell(plan, presets, p)
        planned += [(c, p.repeats, p.repeats_split) for c in _realtime_cells(plan, presets, cell, p, versions)]
        if suite.crosscheck and p.controller in MPC_CONTROLLERS and (not split or p.gp_seed == p.gp_seeds[0]):
            _, _, names = crosschecks.setdefault((p.block, p.controller, p.support_size), (cell, p.problem_rec, []))
            if p.preset not in names:
                names.append(p.preset)
    checks = [
        _crosscheck_spec(suite, cell, prec, names, presets, versions) for cell, prec, names in crosschecks.values()
    ]
    return run_order(planned, suite.repeats), sorted(set(plan.notes)), checks


def _cell(plan: Plan, presets: dict, p: Point) -> CellSpec:
    """The run cell of one point of the product (its ideal run; `_realtime_cells` adds the hash and variants)."""
    s, pb = plan.suite, p.problem
    pr = presets[p.preset] if p.preset else None
    return CellSpec(
        suite=s.id,
        problem=pb.id,
        condition=p.condition.id,
        condition_record=p.condition.record,
        problem_name=p.problem_name,
        problem_file=str(s.problem_files[p.problem_name]),
        problem_text=s.problem_texts[p.problem_name],
        controller=p.controller,
        preset=p.preset or "",
        preset_text=pr.text if pr else None,
        preset_dict=pr.fields if pr else None,
        preset_file=pr.file if pr else None,
        support_size=p.support_size,
        gp_seed=p.gp_seed,
        noise_seed=p.noise_seed,
        overrides=p.overrides,
        overrides_json=p.overrides_json,
        timed=p.timed,
        cores=s.cores,
        deadline_ms=float(s.deadline_ms if s.deadline_ms is not None else 1e3 * pb.dt / 2),
        problem_hash=schema.short_hash(p.problem_rec),
        preset_hash=pr.hash if pr else None,
        steps=pb.steps,
        compile_cache=s.compile_cache,
        setup_warm=bool(s.setup_warm) and p.controller != "pid",
        # the logs' content travels with the cell (workers get no paths)
        gp_logs={lg.name: lg.text for lg in pb.gp.data} if pb.gp.data else None,
        config_hash="",
    )


def _preset_infos(suite) -> dict[str, _Preset]:
    """Each preset of the suite as a cell carries it (`_Preset`), by name."""
    presets = {}
    for name, p in suite.presets.items():
        fields = None
        if p.backend == "exported":  # its project's path made absolute: the cell's preset text is read elsewhere
            text = _exported_text(p)
        elif p.text:
            text = p.text
        else:
            text = None
            fields = {
                "name": p.name,
                "backend": p.backend,
                "description": p.description,
                "options": p.options,
                "native": p.native,
                "source": p.source,
            }
        rec = preset_record(p)
        presets[name] = _Preset(text, fields, p.source, rec, schema.short_hash(rec))
    return presets


def _exported_text(p) -> str:
    """An exported controller's preset file, its ``options.project`` absolute (`backends.exported.project_dir`)."""
    import tomlkit

    from mpcbench.backends.exported import project_dir

    doc = {"name": p.name, "backend": p.backend, "description": p.description}
    doc["options"] = dict(p.options, project=str(project_dir(p)))
    return tomlkit.dumps(doc)


def _realtime_cells(plan: Plan, presets: dict, cell: CellSpec, p: Point, versions: dict) -> list[CellSpec]:
    """The cell once per real-time variant of the suite (the ideal run, and each policy x slowdown of a timed
    cell), each with its config hash."""
    suite = plan.suite
    pr = presets[p.preset] if p.preset else None
    fields = cell.to_dict()  # what the hash and a replay's match read, once per cell
    out = []
    for pol, slow in realtime_variants(suite):
        if pol and not cell.timed:
            continue  # real-time rows keep their latency measured: timed seed pair only
        rt = {"rt_policy": pol, "target_slowdown": slow, "rt_latency": suite.realtime["latency"] if pol else None}
        rt["rt_trace"] = None
        if pol and suite.realtime.get("replay") is not None:
            from mpcbench.control.realtime import match_replay

            where = f"{suite.source}: realtime.latency"
            rt["rt_trace"] = match_replay(suite.realtime["replay"], dict(fields, **rt), where)
        h = config_hash(p.problem_rec, pr.record if pr else None, dict(fields, **rt), versions)
        out.append(CellSpec.from_dict(dict(fields, **rt, config_hash=h)))
    return out


def cell_role(cell: CellSpec, repeats_split: bool, repeat: int) -> str:
    """`schema.ROLES` of one cell: real-time and joint timed cells are both; in a split suite the timed
    seed pair's repeat 0 is both (its closed loop is that pair's accuracy too), its other repeats timing;
    untimed cells accuracy."""
    if cell.rt_policy:
        return "both"
    if not cell.timed:
        return "accuracy"
    if repeats_split:
        return "both" if repeat == 0 else "timing"
    return "both"


def pairing_key(cell: CellSpec) -> tuple:
    """The store key of a cell without its preset and repeat: cells sharing it are the ones a report
    compares (the same problem, condition, controller, M, seeds, overrides and real-time variant)."""
    return spec_key(cell).pairing


def run_order(planned: list[tuple[CellSpec, int, bool]], repeats: int) -> list[CellSpec]:
    """Cells in run order, paired: repeat-major (every configuration's repeat r before any repeat r + 1);
    inside a repeat the configurations sharing a `pairing_key` run back to back, their presets
    rotated by r places (repeat r starts with the group's r-th preset, modulo its size), so the cells a
    ratio compares run minutes-close and no preset always runs first. ``planned``: (cell, its repeats,
    whether its roles are split). Each cell gets ``repeat``, its ``role``, its ``key`` and ``run_order``
    (its 0-based position in this list)."""
    groups: dict = {}
    for c, n, split in planned:
        fields = c.to_dict()  # once per cell: each repeat is a new record of these fields
        key = spec_key(fields)
        groups.setdefault(key.pairing, []).append((c, fields, key, n, split))
    cells: list[CellSpec] = []
    for r in range(max([repeats] + [n for _, n, _ in planned])):
        for g in groups.values():
            g = [e for e in g if r < e[3]]
            if not g:
                continue
            k = r % len(g)
            for c, fields, key, _, split in g[k:] + g[:k]:
                role = cell_role(c, split, r)
                # `RunKey` reads the columns as they are: the repeat's key is the cell's with its repeat
                cells.append(
                    CellSpec.from_dict(
                        dict(fields, repeat=r, run_order=len(cells), role=role, key=key._replace(repeat=r))
                    )
                )
    return cells


def _crosscheck_spec(suite, cell: CellSpec, prec: dict, names: list, presets: dict, versions: dict) -> CrosscheckSpec:
    """The cross-check of one block: every preset of ``names`` against the reference on ``cell``'s problem,
    controller, M and seeds (``prec``: its problem record)."""
    from mpcbench.backends.presets import get_preset

    ctl, M = cell.controller, cell.support_size
    names = list(names)
    texts = {}
    for n in sorted(set(names) | {"ipopt"}):
        if n in presets:
            texts[n] = {"preset_text": presets[n].text, "preset_dict": presets[n].fields}
        else:  # the reference preset, when the suite does not list it
            texts[n] = {"preset_text": get_preset(n).text, "preset_dict": None}
    recs = {n: presets[n].record if n in presets else None for n in sorted(texts)}
    spec = {
        "suite": suite.id,
        "problem": cell.problem,
        "condition": cell.condition,
        "condition_record": cell.condition_record,
        "problem_file": cell.problem_file,
        "problem_text": cell.problem_text,
        "controller": ctl,
        "support_size": M,
        "gp_seed": cell.gp_seed,
        "noise_seed": cell.noise_seed,
        "overrides": cell.overrides,
        "overrides_json": cell.overrides_json,
        "presets": names,
        "preset_texts": texts,
        "reference": "ipopt",
        "samples": suite.crosscheck_samples,
        "timed": False,
        "compile_cache": suite.compile_cache,
    }
    if cell.gp_logs:
        spec["gp_logs"] = cell.gp_logs
    spec["config_hash"] = schema.short_hash(
        {
            "problem": prec,
            "controller": ctl,
            "support_size": M,
            "gp_seed": cell.gp_seed,
            "noise_seed": cell.noise_seed,
            "overrides": cell.overrides,
            "presets": recs,
            "reference": "ipopt",
            "samples": suite.crosscheck_samples,
            "versions": versions,
        }
    )
    group = CrosscheckKey.group_of_spec(cell)
    spec["key"] = tuple(group.values())  # `schema.CROSSCHECK_GROUP`: every preset of the cross-check shares it
    return CrosscheckSpec.from_dict(spec)
