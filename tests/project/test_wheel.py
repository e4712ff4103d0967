"""The wheel holds every package, module and data file of the tree, and every module imports from it.

Builds ``pip wheel . --no-deps`` from a copy of the tracked files (so the checkout gets no
``build/``), installs it with ``--target`` into a temporary directory, and imports every module
from there in one child process (a few seconds). Also checks that the installed version is the
one source, ``mpcbench.__version__``.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
# not imported: the acados worker runs under the peer venv's python (acados_template); __main__ runs the CLI
NOT_IMPORTABLE_HERE = {"mpcbench.peers.acados_worker", "mpcbench.__main__"}


def _tracked_files() -> list[str]:
    r = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"not a git checkout: {r.stderr.strip()}")
    return [f for f in r.stdout.splitlines() if (ROOT / f).is_file()]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    for rel in _tracked_files():
        if rel.startswith(("reports/", "tests/", "benchmarks/", "docs/")):
            continue  # not part of the package; keeps the copy small
        (src / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / rel, src / rel)
    out = tmp / "dist"
    r = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "-q", "-w", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    if r.returncode != 0 and (
        "No matching distribution" in r.stderr or "Could not fetch" in r.stderr or "NewConnectionError" in r.stderr
    ):
        pytest.skip(f"the build backend could not be fetched (offline?): {r.stderr.strip().splitlines()[-1]}")
    assert r.returncode == 0, r.stderr
    (whl,) = out.glob("mpcbench-*.whl")
    return whl


def _source_modules() -> list[str]:
    mods = []
    for path in sorted((ROOT / "mpcbench").rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        mods.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return mods


def test_wheel_holds_every_package_module_and_data_file(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    missing = [
        m
        for m in _source_modules()
        if f"{m.replace('.', '/')}.py" not in names and f"{m.replace('.', '/')}/__init__.py" not in names
    ]
    assert not missing, f"modules not in the wheel: {missing}"
    for folder, package in (("problems", "problems"), ("solvers", "solvers"), ("suites", "suites")):
        data = sorted(p.name for p in (ROOT / folder).glob("*.toml"))
        assert data and all(f"mpcbench/data/{package}/{n}" in names for n in data), folder
    templates = sorted(
        p.relative_to(ROOT).as_posix() for p in (ROOT / "mpcbench/export/templates").rglob("*") if p.is_file()
    )
    assert templates and all(t in names for t in templates), "the export's C templates"
    # the C step's static sources (cstep.c, cstep.h) and DAQP's C sources it compiles with
    cdir = ROOT / "mpcbench" / "backends" / "cstep"
    csrc = sorted(str(p.relative_to(ROOT)) for p in cdir.rglob("*") if p.suffix in (".c", ".h") or p.name == "LICENSE")
    assert len(csrc) > 20 and not [f for f in csrc if f not in names], "C step sources missing from the wheel"


def test_every_module_imports_from_the_installed_wheel(wheel, tmp_path):
    site = tmp_path / "site"
    r = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(site), str(wheel)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    modules = [m for m in _source_modules() if m not in NOT_IMPORTABLE_HERE]
    code = (
        "import importlib, importlib.metadata as md, sys\n"
        f"for m in {modules!r}:\n"
        "    mod = importlib.import_module(m)\n"
        f"    assert mod.__file__.startswith({str(site)!r}), (m, mod.__file__)\n"
        "import mpcbench\n"
        "assert md.version('mpcbench') == mpcbench.__version__, (md.version('mpcbench'), mpcbench.__version__)\n"
        "print(len(sys.modules))\n"
    )
    env_path = [str(site)] + [p for p in sys.path if p and Path(p).resolve() != ROOT]
    r = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
        env={"PYTHONPATH": ":".join(env_path), "PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "MPLBACKEND": "Agg"},
    )
    assert r.returncode == 0, r.stderr[-3000:]
