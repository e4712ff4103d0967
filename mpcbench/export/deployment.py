"""Write the C project of one deployment on one problem (`export_deployment`), all files built in memory and
moved into place at once: a refusal or a failure leaves nothing behind."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path

from mpcbench.errors import UserError
from mpcbench.spec.names import GP_CONTROLLERS
from mpcbench.export.project import (
    DEFAULT_CC,
    DEFAULT_CFLAGS,
    MANIFEST,
    TOLERANCE_N,
    VECTORS,
    c_double,
    check_out_dir,
    fill,
    pid_project,
    template,
    vectors_csv,
)


def export_deployment(
    deployment, out, problem=None, cc: str = DEFAULT_CC, cflags: str = DEFAULT_CFLAGS, problems_dir=None, progress=None
) -> dict:
    """Write the C project of ``deployment`` (a deployment.toml path) on ``problem`` (an id or .toml path;
    default: the first problem the deployment was chosen on) into ``out``. Every input is checked (the
    deployment, that it can be exported, the pinned model's checksum, ``out``) before anything is written.
    Returns the manifest (also written as export.json)."""
    from mpcbench.export.exportable import check_exportable
    from mpcbench.harness.select.deploy import (
        build_controller,
        deployed_problem,
        load_deployment,
        pinned_gp_model,
        run_deployment,
    )
    from mpcbench.spec.catalog import get_problem

    out = Path(out)
    dep = load_deployment(deployment)
    check_out_dir(out)
    if problem is None:
        if not dep.problems:
            raise UserError(
                f"{dep.source}: problems: expected the problem(s) it was chosen on (or pass --problem), got none"
            )
        problem = dep.problems[0]
    pb0 = get_problem(str(problem), problems_dir)
    pinned_gp_model(dep, deployed_problem(dep, pb0))  # the pinned model's SHA-256, before anything else
    check_exportable(dep)
    pb, ctl = build_controller(dep, pb0)  # every value checked
    if dep.controller == "pid":
        proj = pid_project(pb, dep, ctl)
    else:
        from mpcbench.export import mpc

        proj = mpc.mpc_project(pb, dep, ctl)
    result, log, _, _ = run_deployment(dep, pb0, progress=progress)  # what `run --config` runs
    tol = {"tolerance_N": TOLERANCE_N, "why": "the C step does the Python controller's operations in its order"}
    if dep.controller == "online-gp-mpc":
        from mpcbench.export.mpc import online_replay_tolerance

        tol = online_replay_tolerance(dep, pb, ctl, log)
    proj.files["mpcb_config.h"] = fill(proj.files["mpcb_config.h"], {"REPLAY_TOLERANCE": c_double(tol["tolerance_N"])})
    proj.add(VECTORS, vectors_csv(pb, log))
    proj.add("mpcb.h", template("mpcb.h"))
    proj.add("replay.c", template("replay.c"))
    proj.add("alloc_count.c", template("alloc_count.c"))
    values = _build_values(proj, cc, cflags)
    proj.add("Makefile", fill(template("Makefile"), values))
    proj.add("CMakeLists.txt", fill(template("CMakeLists.txt"), values))
    proj.add("cmake/aarch64-linux-gnu.cmake", template("cmake/aarch64-linux-gnu.cmake"))
    manifest = _manifest(dep, pb, ctl, proj, result, log, tol, cc, cflags)
    proj.add(MANIFEST, json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    _write_all(out, proj.files)
    return manifest


def _build_values(proj, cc: str, cflags: str) -> dict:
    """The Makefile's and CMakeLists.txt's placeholders for ``proj`` (compiler, flags, sources, libraries)."""
    return {
        "CC": cc,
        "CFLAGS": cflags,
        "CPPFLAGS": proj.cppflags,
        "LDLIBS": proj.ldlibs,
        "SRCS": " ".join(proj.srcs),
        "CMAKE_INCLUDES": proj.cmake_includes,
        "DAQP_SRCS": " ".join(proj.daqp_srcs),
        "DAQP_CFLAGS": proj.daqp_cflags,
        "CMAKE_DAQP_FLAGS": ";".join(proj.daqp_cflags.split()),
        "PER_FILE": "\n".join(f"EXTRA_{Path(f).stem} = {v}" for f, v in proj.per_file.items()),
        "CMAKE_PER_FILE": "\n".join(
            f'set_source_files_properties({f} PROPERTIES COMPILE_OPTIONS "{";".join(v.split())}")'
            for f, v in proj.per_file.items()
        ),
        "CMAKE_LIBS": proj.cmake_libs,
        "MAKE_VARS": (
            f"# HPIPM and BLASFEO (BSD-2-Clause), linked from CasADi's wheel where this project was exported\n"
            f"HPIPM_DIR = {proj.hpipm_dir}\n"
            if proj.hpipm_dir
            else ""
        ),
        "CMAKE_VARS": (
            f'set(HPIPM_DIR "{proj.hpipm_dir}" CACHE PATH "libhpipm.so, libblasfeo.so and include/ (CasADi\'s wheel)")\n'
            if proj.hpipm_dir
            else ""
        ),
    }


def _manifest(dep, pb, ctl, proj, result, log, tol: dict, cc: str, cflags: str) -> dict:
    """export.json: what was exported from which deployment, the benchmarked run's metrics, the replay's
    tolerance, the build flags, the versions and every file's SHA-256."""
    from mpcbench.backends.exported import FORMAT

    dep_bytes = Path(dep.source).read_bytes()
    return {
        "format": FORMAT,
        "deployment": str(Path(dep.source).resolve()),
        "deployment_sha256": hashlib.sha256(dep_bytes).hexdigest(),
        "controller": dep.controller,
        "solver": dep.solver,
        "support_size": dep.support_size,
        # what a bench cell of this project checks and its Python twin is built from (docs/export.md)
        "preset": None
        if dep.preset is None
        else {
            "name": dep.preset.name,
            "backend": dep.preset.backend,
            "description": dep.preset.description,
            "options": dict(dep.preset.options),
            "native": dict(dep.preset.native),
        },
        "gp_seed": (dep.gp or {}).get("seed") if dep.controller in GP_CONTROLLERS else None,
        "overrides": dict(dep.overrides),
        "horizon": pb.horizon,
        "gp_model_file": _model_file(dep),
        "problem": pb.id,
        "problem_source": pb.source,
        "problem_sha256": pb.sha256,
        "chosen_on": list(dep.problems),
        "gp_model": ctl.gp_model_note,
        "steps": int(len(log.t)),
        "dt": pb.dt,
        "metrics": result["metrics"],
        "tolerance_N": tol["tolerance_N"],
        "tolerance": tol,
        "cc": cc,
        "cflags": cflags,
        "versions": result["versions"],
        "pieces": proj.notes,
        "files": {n: hashlib.sha256(t.encode()).hexdigest() for n, t in sorted(proj.files.items())},
    }


def _model_file(dep) -> dict | None:
    """The pinned model file (absolute path, its SHA-256) of a GP deployment, None otherwise."""
    t = dep.gp_model
    if dep.controller not in GP_CONTROLLERS or not t or t.get("refit") or not t.get("file"):
        return None
    return {"path": str((Path(dep.source).parent / t["file"]).resolve()), "sha256": t["sha256"]}


def _write_all(out: Path, files: dict) -> None:
    """Every file into a temporary directory beside ``out``, then renamed to ``out`` in one step."""
    parent = out.resolve().parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=parent))
    try:
        for name, text in files.items():
            p = tmp / name
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_text(text, encoding="utf-8")
        os.chmod(tmp, 0o755)
        if out.is_dir():
            out.rmdir()  # empty (checked): replaced by the complete project
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
