"""Provenance: what a store records about where its numbers come from (machine, versions, git, code).

`provenance` (the columns every row kind records about which cell it is and where it comes from),
`package_versions` (installed metadata of `version_packages`, no imports), `git_state` (the checkout's commit and whether
it is dirty), `machine_record` (the store's ``machine.json``). The code fingerprint itself is
`fingerprint`. Nothing heavy at import time: a spawned cell imports this before numpy.
"""

from __future__ import annotations

import os
import platform
import socket
import subprocess
import sys
from pathlib import Path

from mpcbench.harness.store import schema
from mpcbench.harness.store.fingerprint import code_record
from mpcbench.harness.store.rows import CrosscheckKey, RunKey
from mpcbench.util.machine import THREAD_VARS, cpu_name

CORE_PACKAGES = ("mpcbench", "casadi", "numpy", "scipy")  # besides the solvers' own (`backends.install_names`)


def version_packages() -> tuple[str, ...]:
    """The packages whose versions a store records: `CORE_PACKAGES` and the solver registry's install
    names (`mpcbench.backends.install_names`), each once."""
    from mpcbench.backends import install_names

    return tuple(dict.fromkeys((*CORE_PACKAGES, *install_names())))


def provenance(
    table: str,
    spec=None,
    *,
    fingerprint: str | None = None,
    run_id: str | None = None,
    git: tuple | None = None,
) -> dict:
    """The provenance columns of a row of ``table`` (runs | crosscheck), the same for a done row and a
    failure row: the one place they are assembled. With ``spec`` (a `records.CellSpec` /
    `records.CrosscheckSpec`, or its dict): ``schema_version``, the key columns (`rows.RunKey.of_spec`;
    a cross-check's group, `rows.CrosscheckKey.group_of_spec`, its rows add their preset),
    ``config_hash`` and ``code_fingerprint`` = ``fingerprint`` (the code that computed the row; None when
    no code did: a cell that returned nothing); a run row adds the problem and preset hashes, this host
    and the worker (``MPCBENCH_WORKER``). ``run_id``: the bench invocation (the client adds it);
    ``git``: (commit, dirty) of the client's checkout (runs only)."""
    out: dict = {}
    if spec is not None:
        s = spec if isinstance(spec, dict) else spec.to_dict()
        if table == "runs":
            key: dict = RunKey.of_spec(s)._asdict()
        else:
            key = CrosscheckKey.group_of_spec(s)
        out.update(schema_version=schema.SCHEMA_VERSION, **key, config_hash=s["config_hash"])
        out["code_fingerprint"] = fingerprint
        if table == "runs":
            out.update(
                problem_hash=s.get("problem_hash"),
                preset_hash=s.get("preset_hash"),
                host=socket.gethostname(),
                worker=os.environ.get("MPCBENCH_WORKER", "local"),
            )
    if run_id is not None:
        out["run_id"] = run_id
    if git is not None and table == "runs":
        out.update(git_commit=git[0], git_dirty=git[1])
    return out


def package_versions() -> dict:
    """Versions of mpcbench and every package of `version_packages` (installed metadata; None when not
    installed). Imports the backend registry, not the solvers."""
    from importlib import metadata

    out: dict[str, str | None] = {}
    for p in version_packages():
        try:
            out[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            out[p] = None
    from mpcbench._version import __version__

    out["mpcbench"] = __version__
    return out


def git_state() -> tuple[str | None, bool | None]:
    """(commit, dirty) of the source checkout mpcbench runs from; (None, None) outside a git checkout."""
    root = Path(__file__).resolve().parents[3]
    try:
        commit = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10
        )
        if commit.returncode != 0:
            return None, None
        st = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
        )
        return commit.stdout.strip(), bool(st.stdout.strip())
    except (OSError, subprocess.SubprocessError):
        return None, None


def machine_record(suite, versions: dict, git: tuple) -> dict:
    """The store's machine.json: CPU, cores, affinity, thread settings and policy, versions, git, code."""
    aff = sorted(os.sched_getaffinity(0))
    return {
        "cpu": cpu_name(),
        "cores": os.cpu_count(),
        "affinity": aff,
        "host": socket.gethostname(),
        "timed_cell_cpus": aff[: suite.cores],
        "suite_cores": suite.cores,
        "threads": {v: os.environ.get(v) for v in THREAD_VARS},
        "thread_policy": "timed cells: spawned child, sched_setaffinity before numpy loads, "
        "OMP/OPENBLAS/MKL_NUM_THREADS = 1, checked with threadpoolctl (row column threads)",
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "versions": versions,
        "git_commit": git[0],
        "git_dirty": git[1],
        "code": code_record(git),
    }
