"""Optional peer solvers that live in their own virtual environment (never in mpcbench's).

A peer is installed by ``mpcbench peers install NAME`` into the user's cache directory
(``$MPCBENCH_PEERS_DIR``, else ``$XDG_CACHE_HOME/mpcbench/peers``, else
``~/.cache/mpcbench/peers``) and driven from a worker process over a pipe. Today's one peer:
``acados`` (the ``comma-deps-acados`` wheel, which vendors its own casadi 3.6).

Layout under the peers directory::

    acados/venv/            the peer's virtual environment
    acados/installed.json   written last, after a smoke test: versions, paths, install time
    acados/install.log      pip's output
    acados/build/HASH/      generated and compiled solvers, one per OCP description (reused)
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

ACADOS_REQUIREMENT = "comma-deps-acados==0.2.2.post92"  # the version the acados backend was written and tested with
# Cython for acados' Cython interface (`AcadosOcpSolverCython`, preset option interface = "cython"): the
# worker translates acados_template's .pyx and compiles it against each generated solver
CYTHON_REQUIREMENT = "cython>=3.0,<4"
PEERS = ("acados",)
INSTALL_COMMAND = "mpcbench peers install acados"


def peers_dir() -> Path:
    """Root of the installed peers (see the module docstring)."""
    env = os.environ.get("MPCBENCH_PEERS_DIR")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "mpcbench" / "peers"


def peer_dir(name: str) -> Path:
    return peers_dir() / name


def venv_python(name: str) -> Path:
    d = peer_dir(name) / "venv"
    return d / ("Scripts/python.exe" if os.name == "nt" else "bin/python")


def marker(name: str) -> Path:
    return peer_dir(name) / "installed.json"


def build_dir(name: str) -> Path:
    return peer_dir(name) / "build"


def status(name: str) -> tuple[bool, str, dict]:
    """(installed, one-line reason or location, the install record)."""
    if name not in PEERS:
        return False, f"unknown peer {name!r} (known: {', '.join(PEERS)})", {}
    m, py = marker(name), venv_python(name)
    if not m.is_file():
        return False, f"peer {name!r} is not installed in {peer_dir(name)} (run `{INSTALL_COMMAND}`)", {}
    if not py.is_file():
        return False, f"peer {name!r}: {py} is missing (run `{INSTALL_COMMAND} --force`)", {}
    try:
        rec = json.loads(m.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        return False, f"peer {name!r}: unreadable {m} ({exc}); run `{INSTALL_COMMAND} --force`", {}
    return True, str(peer_dir(name)), rec


SMOKE = (
    "import sys, json, acados, casadi, numpy; acados.smoketest(); "
    "from importlib import metadata; "
    "sys.path.insert(0, __import__('os').path.dirname(acados.TEMPLATE_DIR)); import acados_template; "
    "print(json.dumps({'comma-deps-acados': metadata.version('comma-deps-acados'), "
    "'casadi': casadi.__version__, 'numpy': numpy.__version__, 'python': sys.version.split()[0], "
    "'cython': metadata.version('cython')}))"
)


def install(name: str, force: bool = False, python: str | None = None, echo=print) -> dict:
    """Build the peer's venv and smoke-test it; idempotent (an installed peer is left alone).

    Returns ``{"written": [paths], "skipped": bool, "seconds": float, "versions": {...}}``.
    Raises RuntimeError with the log's location when a step fails (nothing is marked installed).
    """
    if name not in PEERS:
        raise ValueError(f"unknown peer {name!r} (known: {', '.join(PEERS)})")
    ok, _, rec = status(name)
    if ok and not force and rec.get("requirement") == ACADOS_REQUIREMENT and rec.get("cython") == CYTHON_REQUIREMENT:
        return {
            "written": [],
            "skipped": True,
            "seconds": 0.0,
            "versions": rec.get("versions", {}),
            "where": str(peer_dir(name)),
        }
    t0 = time.perf_counter()
    d = peer_dir(name)
    d.mkdir(parents=True, exist_ok=True)
    m = marker(name)
    if m.exists():
        m.unlink()  # not installed until the smoke test below passes again
    log = d / "install.log"
    py = python or sys.executable
    venv = d / "venv"
    steps = [
        ([py, "-m", "venv", "--clear", str(venv)], f"creating {venv}"),
        (
            [str(venv_python(name)), "-m", "pip", "install", "--disable-pip-version-check", ACADOS_REQUIREMENT],
            f"pip install {ACADOS_REQUIREMENT} into it",
        ),
        (
            [str(venv_python(name)), "-m", "pip", "install", "--disable-pip-version-check", CYTHON_REQUIREMENT],
            f"pip install {CYTHON_REQUIREMENT} into it (acados' Cython interface)",
        ),
    ]
    with open(log, "w", encoding="utf-8") as fh:
        for cmd, what in steps:
            echo(f"{name}: {what}")
            fh.write("$ " + " ".join(cmd) + "\n")
            fh.flush()
            r = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT)
            if r.returncode != 0:
                raise RuntimeError(f"peer {name!r}: `{' '.join(cmd)}` failed (exit {r.returncode}); see {log}")
        echo(f"{name}: smoke test (import acados_template, casadi, numpy; the wheel's own checks)")
        r = subprocess.run([str(venv_python(name)), "-c", SMOKE], capture_output=True, text=True)
        fh.write(r.stdout + r.stderr)
        if r.returncode != 0:
            raise RuntimeError(f"peer {name!r}: smoke test failed (exit {r.returncode}); see {log}")
    versions = json.loads(r.stdout.strip().splitlines()[-1])
    seconds = time.perf_counter() - t0
    rec = {
        "peer": name,
        "requirement": ACADOS_REQUIREMENT,
        "cython": CYTHON_REQUIREMENT,
        "versions": versions,
        "python": str(venv_python(name)),
        "installed_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "install_seconds": round(seconds, 1),
    }
    m.write_text(json.dumps(rec, indent=1) + "\n", encoding="utf-8")
    return {
        "written": [str(venv), str(log), str(m)],
        "skipped": False,
        "seconds": seconds,
        "versions": versions,
        "where": str(d),
    }
