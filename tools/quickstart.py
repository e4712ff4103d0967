"""Run the README's Quick-start main command in a fresh clone, timed, and record it beside the store it writes.

    python tools/quickstart.py CLONE      # CLONE: a fresh `git clone` of this repository (nothing installed)

Reads the main command from README.md (the Quick start's first code block: venv, install, bench, report,
select), runs it in CLONE with a clean environment (no active virtual environment, no PYTHONPATH), and
writes ``quickstart.json`` into the store the command wrote (``CLONE/out/quick``): the command, its wall
time [s], start and end (UTC), exit status, the clone's commit, the CPU, the 1-minute load average
before, and how many compiled artefacts the compile cache held before (0: an empty cache, what a fresh
machine has). `tools/regenerate_latest.sh` calls it; the README's Quick-start sentence is generated from
the committed ``reports/latest/quickstart.json`` (`tools/claims.py`). A failing command exits with its
status and writes nothing.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RECORD = "quickstart.json"


def main_command(readme: Path = ROOT / "README.md") -> str:
    """The Quick start's main command: the first line of README.md that creates a venv and runs `mpcbench bench`."""
    for line in readme.read_text(encoding="utf-8").splitlines():
        if line.startswith("python3 -m venv .venv") and "mpcbench bench" in line:
            return line.strip()
    raise SystemExit(f"{readme}: no Quick-start line 'python3 -m venv .venv ... mpcbench bench ...'")


def store_of(command: str) -> str:
    """The directory the command's `mpcbench bench --out DIR` writes."""
    m = re.search(r"mpcbench bench [^&]*--out (\S+)", command)
    if not m:
        raise SystemExit(f"README main command: expected 'mpcbench bench ... --out DIR', got {command!r}")
    return m.group(1)


def clean_env() -> dict:
    """This process's environment without an active virtual environment or PYTHONPATH (a fresh shell's)."""
    env = dict(os.environ)
    venv = env.pop("VIRTUAL_ENV", None)
    env.pop("PYTHONPATH", None)
    env.pop("PYTHONHOME", None)
    if venv:
        env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep) if not p.startswith(venv))
    return env


def _cache_files() -> int:
    """Compiled artefacts in the compile cache (`mpcbench.util.caches.compile_cache_dir`)."""
    sys.path.insert(0, str(ROOT))
    from mpcbench.util.caches import compile_cache_dir

    d = compile_cache_dir()
    return sum(1 for p in d.iterdir() if p.is_file()) if d.is_dir() else 0


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform

    return platform.processor() or platform.machine()


def run(clone: Path) -> dict:
    command = main_command(clone / "README.md")
    store = clone / store_of(command)
    if store.exists():
        raise SystemExit(f"{store}: expected a new directory, got an existing path")
    commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=clone, capture_output=True, text=True, check=True)
    record = {
        "command": command,
        "commit": commit.stdout.strip(),
        "cpu": _cpu(),
        "cores": os.cpu_count(),
        "load_avg_1min_before": os.getloadavg()[0],
        "compile_cache_files_before": _cache_files(),
        "started_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }
    print(f"quickstart: running in {clone}: {command}", flush=True)
    t0 = time.monotonic()
    rc = subprocess.run(["bash", "-c", command], cwd=clone, env=clean_env()).returncode
    record["wall_s"] = round(time.monotonic() - t0, 1)
    record["finished_at"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
    record["exit_status"] = rc
    if rc != 0:
        raise SystemExit(
            f"quickstart: the README's main command exited {rc} after {record['wall_s']} s; nothing recorded"
        )
    tmp = store / (RECORD + ".tmp")
    tmp.write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
    tmp.replace(store / RECORD)
    print(f"quickstart: {record['wall_s']} s; wrote {store / RECORD}")
    return record


if __name__ == "__main__":
    if len(sys.argv) != 2 or sys.argv[1].startswith("-"):
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        raise SystemExit(2)
    run(Path(sys.argv[1]).resolve())
