"""Executor overhead at scale (a benchmark, not a test): N near-empty cells through each executor.

Each cell carries a spec of realistic size (4 KB problem text, 0.5 KB preset) and returns a row of
60 columns plus a 4 KB steps CSV, but does no work, so the time measured is the executor's own
cost: submission, transport, scheduling, collection. Reports cells/s, overhead per cell
(wall time x workers / N: worker-seconds spent per cell) and the client's resident memory after
each batch. The runner's store writes are not included (see the harness scale benchmark).

    PYTHONPATH=$PWD python benchmarks/scale_executors.py --sizes 1000,2000,5000 --workers 2 [--json out.json]
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import os
import sys
import time

PROBLEM_TEXT = "# synthetic problem file\n" + "x = 1.0\n" * 512  # ~4 KB
PRESET_TEXT = "# synthetic preset\n" + "tol = 1e-8\n" * 40  # ~0.5 KB
STEPS_CSV = "k,t,x,y,psi,u0,u1,u2,solve_ms\n" + "1,0.05,0.1,0.2,0.3,1.0,2.0,3.0,1.5\n" * 110  # ~4 KB


def empty_cell(spec: dict) -> dict:
    """Returns a row-sized result at once (no solve)."""
    row = {f"col{i}": 1.0 for i in range(60)}
    row.update(key=spec["key"], worker=os.environ.get("MPCBENCH_WORKER", "local"), run_status="done")
    return {"row": row, "result": {"status": "done"}, "steps_csv": STEPS_CSV}


def rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def run(kind: str, sizes: list[int], workers: int) -> list[dict]:
    from mpcbench.harness.run.executors import make_executor

    opts = {} if kind == "serial" else {"workers": workers}
    out = []
    t0 = time.perf_counter()
    with make_executor(kind, **opts) as ex:
        start_s = time.perf_counter() - t0
        for n in sizes:
            specs = [
                {
                    "key": f"{kind}-{n}-{i}",
                    "problem_text": PROBLEM_TEXT,
                    "preset_text": PRESET_TEXT,
                    "timed": False,
                    "suite": "scale",
                    "controller": "pid",
                }
                for i in range(n)
            ]
            t = time.perf_counter()
            futs = [ex.submit(empty_cell, s) for s in specs]
            got = 0
            for f in cf.as_completed(futs):
                f.result()
                got += 1
            wall = time.perf_counter() - t
            assert got == n
            w = 1 if kind == "serial" else workers
            out.append(
                {
                    "executor": kind,
                    "workers": w,
                    "cells": n,
                    "wall_s": round(wall, 3),
                    "cells_per_s": round(n / wall, 1),
                    "overhead_ms_per_cell": round(1e3 * wall * w / n, 3),
                    "client_rss_mb": round(rss_mb(), 1),
                    "startup_s": round(start_s, 2),
                }
            )
            print(json.dumps(out[-1]), flush=True)
            del futs, specs
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1000,2000,5000")
    ap.add_argument("--workers", type=int, default=len(os.sched_getaffinity(0)))
    ap.add_argument("--executors", default="serial,process,dask")
    ap.add_argument("--json", default=None, help="write the measurements here")
    args = ap.parse_args(argv)
    sizes = [int(s) for s in args.sizes.split(",")]
    rows = []
    for kind in args.executors.split(","):
        rows += run(kind, sizes, args.workers)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"machine_cpus": len(os.sched_getaffinity(0)), "rows": rows}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
