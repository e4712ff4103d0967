"""Crosscheck cells: one untimed `studies.crosscheck` run per (problem, controller, M, seeds,
overrides) of a suite, turned into crosscheck.csv rows; never raises."""

from __future__ import annotations

import os
import socket
import time

from mpcbench.harness.records import CrosscheckSpec
from mpcbench.harness.store import schema
from mpcbench.harness.run.cells import cell_problem, compile_env
from mpcbench.harness.store.fingerprint import code_fingerprint
from mpcbench.harness.store.provenance import provenance


def crosscheck_slug(spec: CrosscheckSpec) -> str:
    ov = spec.overrides_json
    return "__".join(
        [
            spec.problem,
            spec.condition or "ideal",
            spec.controller,
            f"M{spec.support_size}" if spec.support_size is not None else "M-",
            f"g{spec.gp_seed}",
            "o" + (schema.short_hash(spec.overrides, 8) if ov != "{}" else "-"),
        ]
    )


def run_crosscheck(spec: dict) -> dict:
    """One crosscheck (``spec``: a `CrosscheckSpec` as plain values, untimed): {"rows": crosscheck.csv
    rows, "record": the full record}; never raises. Its backends compile into the spec's
    ``compile_cache_dir`` when it has one (as the run cells do)."""
    spec = CrosscheckSpec.from_dict(spec)
    with compile_env(spec):
        return _run_crosscheck(spec)


def _run_crosscheck(spec: CrosscheckSpec) -> dict:
    import tempfile
    from pathlib import Path

    t0, c0 = time.perf_counter(), time.process_time()
    try:
        from mpcbench.control import crosscheck as cc

        problem = cell_problem(spec)
        with tempfile.TemporaryDirectory(prefix="mpcbench-presets-") as d:
            from mpcbench.spec.catalog import index

            found = index("solvers")
            for n, t in spec.preset_texts.items():  # the presets by content, found by name
                same = n in found and found[n].read_text(encoding="utf-8") == t["preset_text"]
                if t["preset_text"] is not None and not same:  # (an identical file is found by name already)
                    Path(d, f"{n}.toml").write_text(t["preset_text"], encoding="utf-8")
            record = cc.crosscheck(
                problem,
                spec.controller,
                spec.support_size,
                spec.samples,
                spec.reference,
                [p for p in spec.presets if p != spec.reference],
                solvers_dir=[d],
            )
        rows = _adopt(cc.crosscheck_rows(record), spec)
        record["harness"] = {
            "key": list(spec.key),
            "config_hash": spec.config_hash,
            "host": socket.gethostname(),
            "worker": os.environ.get("MPCBENCH_WORKER", "local"),
            "wall_s": time.perf_counter() - t0,
            "cpu_s": time.process_time() - c0,
            "code_fingerprint": code_fingerprint(),
        }
        return {"rows": rows, "record": record}
    except Exception as exc:
        msg = f"{type(exc).__name__}: {exc}"[:500]
        rows = _adopt(
            [{"preset": p, "reference": spec.reference, "verdict": "error", "reason": msg} for p in spec.presets], spec
        )
        return {
            "rows": rows,
            "record": {
                "error": msg,
                "cell": {k: getattr(spec, k) for k in ("problem", "controller", "support_size", "gp_seed")},
            },
        }


def _adopt(rows: list[dict], spec: CrosscheckSpec) -> list[dict]:
    """Rows of `studies.crosscheck.crosscheck_rows`, completed with this cell's key and hash."""
    out = []
    for r in rows:
        row = {c: None for c in schema.CROSSCHECK_COLUMNS}
        row.update(r)
        row.update(provenance("crosscheck", spec, fingerprint=code_fingerprint()))
        out.append(row)
    return out
