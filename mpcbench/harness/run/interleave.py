"""Baseline and change benched side by side: two code trees, one suite, repeats interleaved.

`bench_interleaved` benches the suite ``repeats`` times per side in rounds: round r runs repeat r
of side A (the baseline checkout) and of side B (this code), in the order A, B on even rounds and
B, A on odd ones, each as ``python -m mpcbench bench --repeats r+1`` into the side's own store (the
store resumes, so only repeat r runs). Machine drift over the session is shared by the two rows
of a round, so `compare` can pair them (``paired.json`` in both stores names the session; the
verdict then works on the per-round log ratios). Each side runs in its own environment: the same
interpreter with the side's tree first on ``PYTHONPATH`` (mpcbench is pure Python; the compiled
dependencies are those of the running environment, the same for both sides), or a virtual
environment of its own when the side is given as one (``python`` of a venv where it is installed).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import uuid
from datetime import datetime, timezone
from pathlib import Path

from mpcbench.errors import UserError

PAIRED_JSON = "paired.json"  # in each store of an interleaved session: the session and the other side


def side_env(tree: str | None) -> dict:
    """The environment of a side: this one, with ``tree`` first on PYTHONPATH when given, and
    ``PYTHONSAFEPATH=1`` so that ``python -m mpcbench`` does not put the working directory ahead of it
    (run from a checkout's root, the working directory's ``mpcbench/`` would otherwise be imported for
    both sides, and the baseline would silently be the change)."""
    env = dict(os.environ)
    env["PYTHONSAFEPATH"] = "1"
    if tree:
        env["PYTHONPATH"] = str(Path(tree).resolve()) + (
            os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else ""
        )
    return env


def check_checkout(path: str) -> Path:
    """A baseline checkout: a directory holding the ``mpcbench`` package."""
    p = Path(path)
    if not (p / "mpcbench" / "__init__.py").is_file():
        raise UserError(f"{path}: expected a checkout of mpcbench (a directory with mpcbench/__init__.py), got none")
    return p


def bench_interleaved(
    suite: str,
    baseline: str,
    out_a: str,
    out_b: str,
    repeats: int,
    bench_args_b: tuple = (),
    bench_args: tuple = (),
    python: str | None = None,
    echo=print,
) -> dict:
    """Bench ``suite`` with the baseline checkout into ``out_a`` and with this code (the tree first on
    the current PYTHONPATH, else the installed package) into ``out_b``, ``repeats`` interleaved rounds;
    ``bench_args_b`` go to side B only (e.g. ``--solvers-dir`` with a changed preset), ``bench_args``
    to both. Returns the session record written to both stores' ``paired.json``."""
    check_checkout(baseline)
    for o in (out_a, out_b):
        if Path(o).exists():
            raise UserError(f"{o}: expected a new directory (every row measured in this session), got an existing one")
    if repeats < 2:
        raise UserError(f"--repeats: expected at least 2 interleaved rounds, got {repeats}")
    py = python or sys.executable
    here = str(Path(__file__).resolve().parents[3])  # this code's tree
    sides = {
        "A": (side_env(baseline), out_a, tuple(bench_args)),
        "B": (side_env(here), out_b, tuple(bench_args) + tuple(bench_args_b)),
    }
    order = []
    for r in range(repeats):
        seq = ("A", "B") if r % 2 == 0 else ("B", "A")
        order.append("".join(seq))
        for side in seq:
            env, out, extra = sides[side]
            cmd = [py, "-m", "mpcbench", "bench", "--suite", suite, "--out", out, "--repeats", str(r + 1), *extra]
            echo(f"interleaved: round {r + 1}/{repeats}, side {side} ({'baseline' if side == 'A' else 'change'})")
            p = subprocess.run(cmd, env=env, capture_output=True, text=True)
            if p.returncode != 0:
                tail = (p.stderr or p.stdout).strip().splitlines()[-1:] or ["(no output)"]
                raise UserError(f"interleaved bench of side {side} (round {r + 1}) exited {p.returncode}: {tail[0]}")
    session = {
        "session": uuid.uuid4().hex[:12],
        "finished_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "rounds": repeats,
        "order": order,
        "baseline_checkout": str(Path(baseline).resolve()),
        "change_tree": here,
        "bench_args_b": list(bench_args_b),
        "stores": {"A": str(Path(out_a).resolve()), "B": str(Path(out_b).resolve())},
    }
    for side in ("A", "B"):
        d = dict(session, side=side)
        (Path(sides[side][1]) / PAIRED_JSON).write_text(json.dumps(d, indent=1) + "\n", encoding="utf-8")
    echo(f"interleaved: {repeats} rounds, order {' '.join(order)}; wrote {out_a}, {out_b}")
    return session


def read_session(store_dir) -> dict | None:
    """The interleaved session of a store (``paired.json``), or None."""
    try:
        d = json.loads((Path(store_dir) / PAIRED_JSON).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return d if isinstance(d, dict) and isinstance(d.get("session"), str) else None
