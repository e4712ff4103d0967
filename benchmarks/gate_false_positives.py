"""False-positive rate of `mpcbench compare` at its default thresholds: bench the same suite N times
with the same code on the same machine, compare consecutive pairs of stores (1-2, 2-3, ...; each
store is in at most two pairs), and count the pairs and the (cell, metric) verdicts that call a
regression.

    python benchmarks/gate_false_positives.py --suite tests-tiny.toml --stores 6 --out /tmp/fp

Every store is written under --out (a new directory); nothing else is written. The numbers depend
on how busy the machine is: the counts are given with the default busy-machine filter
(``--busy-cpu-fraction 0.5``) and without it.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from collections import Counter
from pathlib import Path


def _describe(res: dict, reg: dict) -> str:
    """'slower median rti-osqp 1.234' (the ratio B / A, or the change B - A for an accuracy metric)."""
    for c in res["cells"]:
        v = c.get(reg["metric"]) if c.cell == reg["cell"] else None
        if v is not None:
            num = v.ratio if v.ratio is not None else v.change
            return f"{reg['category']} {reg['metric']} {reg['cell'][2]} {num:.4g}"
    return f"{reg['category']} {reg['metric']} {reg['cell'][2]}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", required=True, help="suite name or .toml file (use repeats >= 2)")
    ap.add_argument("--stores", type=int, default=6, help="how many stores to bench")
    ap.add_argument("--out", required=True, help="a new directory for the stores")
    a = ap.parse_args(argv)
    out = Path(a.out)
    if out.exists():
        print(f"gate_false_positives: {out}: expected a new directory, got an existing one", file=sys.stderr)
        return 2
    stores = []
    for i in range(a.stores):
        s = out / f"s{i + 1}"
        subprocess.run(
            [sys.executable, "-m", "mpcbench", "bench", "--suite", a.suite, "--out", str(s)],
            check=True,
            stdout=subprocess.DEVNULL,
        )
        stores.append(s)
        print(f"benched {s}", flush=True)
    from mpcbench.harness.report import verdicts as V
    from mpcbench.harness.report.compare import compare, parse_fail_on

    for busy in (V.Thresholds().busy_cpu_fraction, 0.0):  # the default busy-machine filter, and none
        th = V.Thresholds(busy_cpu_fraction=busy)
        failed, verdicts, judged = 0, Counter(), 0
        print(f"\n--busy-cpu-fraction {busy:g}:")
        for x, y in zip(stores, stores[1:]):
            res = compare(x, y, th, fail_on=parse_fail_on(None))
            failed += res["failed"]
            for c in res["cells"]:
                for v in c.verdicts:
                    verdicts[(v.metric, v.verdict)] += 1
                    judged += v.metric in th.timing_metrics and v.verdict != "not decidable"
            print(
                f"  {x.name} vs {y.name}: {'FAIL' if res['failed'] else 'pass'} "
                + ", ".join(_describe(res, r) for r in res["regressions"]),
                flush=True,
            )
        print(f"  pairs failing the gate: {failed} of {len(stores) - 1}; timing verdicts decided: {judged}")
        for (m, v), n in sorted(verdicts.items()):
            print(f"    {m}: {v} {n}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
