"""The C step (`rti-daqp-c`) beside the Python path (`rti-daqp`) and an acados RTI variant, paired.

    PYTHONPATH=. python benchmarks/cstep_paired.py [--N 5,20] [--repeats 5] [--duration 4] [--acados NAME]
                                                  [--presets rti-daqp-c,rti-daqp] [--json out.json]

Offline GP-MPC on lemniscate (M = 20), the closed loop of each preset in turn on the same OCP,
the order rotated every repeat (interleaved). Per run: the median whole controller step
(x_k in -> u_k out, as the simulator measures it) for the mpcbench presets, acados' own
``time_tot`` median for the peer. Ratios (the first of ``--presets`` over each other) are formed per repeat (paired) and summarised by
their median and range; the C step's own split (linearise, condense, DAQP + recovery) and the
Python around it are printed. Absolute times drift on a shared machine: read the ratios.
"""

from __future__ import annotations

import argparse
import json
import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402

from mpcbench.backends import availability  # noqa: E402
from mpcbench.control.controllers import MpcController  # noqa: E402
from mpcbench.control.simulate import simulate  # noqa: E402
from mpcbench.backends.presets import get_preset  # noqa: E402
from mpcbench.spec.catalog import get_problem  # noqa: E402


def preset_of(spec: str):
    """A preset from ``NAME[:options.KEY=VALUE[:native.KEY=VALUE...]]`` (VALUE in TOML: ``-O3`` as ``"-O3"``),
    renamed ``spec`` so that each variant builds its own code."""
    import dataclasses
    import tomllib

    name, *sets = spec.split(":")
    pre = get_preset(name)
    if not sets:
        return pre
    opts, nat = dict(pre.options), dict(pre.native)
    for s in sets:
        key, val = s.split("=", 1)
        table, k = key.split(".", 1)
        v = tomllib.loads(f"v = {val}")["v"]
        (opts if table == "options" else nat)[k] = v
    return dataclasses.replace(pre, name=spec.replace(":", "+").replace('"', ""), options=opts, native=nat)


def one_run(pb, preset, ocp, M):
    """``(median metric [ms], split medians [ms])`` of one closed loop."""
    ctl = MpcController(pb, "offline-gp-mpc", preset_of(preset), M, ocp=ocp)
    try:
        log = simulate(pb, ctl)
    finally:
        ctl.backend.close()
    recs = log.records[1:]  # the first step builds caches (reference buffers, DAQP's first allocation)
    split = {
        k: float(np.median([r[k] for r in recs if k in r])) * 1e3
        for k in sorted({k for r in recs for k in r})
        if k.startswith("t_")
    }
    if preset.startswith("acados"):
        return split["t_acados_time_tot"], split
    return float(np.median(log.step_s[1:])) * 1e3, split


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--N", default="5,20")
    ap.add_argument("--M", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--duration", type=float, default=4.0)
    ap.add_argument("--acados", default="acados-rti-discrete-cython")
    ap.add_argument(
        "--presets",
        default="rti-daqp-c,rti-daqp",
        help="mpcbench presets, NAME[:options.KEY=VALUE...] for a variant; ratios: the first over each",
    )
    ap.add_argument("--no-acados", action="store_true", help="leave out the --acados preset (or list it in --presets)")
    ap.add_argument("--pairs", default="", help="extra ratios A/B, comma-separated (A and B by their --presets index)")
    ap.add_argument("--json")
    a = ap.parse_args()
    presets = a.presets.split(",")
    first = presets[0]
    ok, why = availability(get_preset(a.acados))
    if a.no_acados:
        pass
    elif ok:
        presets.append(a.acados)
    else:
        print(f"{a.acados}: unavailable ({why})")
    pairs = [tuple(int(i) for i in p.split("/")) for p in a.pairs.split(",") if p]
    out = {}
    for N in (int(v) for v in a.N.split(",")):
        pb = get_problem("lemniscate").replace(horizon=N, duration=a.duration)
        base = MpcController(pb, "offline-gp-mpc", get_preset("rti-daqp"), a.M)
        for p in presets:  # warm every cache (compiled code, acados' build) before timing
            one_run(pb.replace(duration=2 * pb.dt), p, base.ocp, a.M)
        runs: dict = {p: [] for p in presets}
        splits: dict = {p: [] for p in presets}
        for r in range(a.repeats):
            order = presets[r % len(presets) :] + presets[: r % len(presets)]
            for p in order:
                v, s = one_run(pb, p, base.ocp, a.M)
                runs[p].append(v)
                splits[p].append(s)
        res = {"N": N, "medians_ms": {p: float(np.median(v)) for p, v in runs.items()}, "runs_ms": runs}
        for other in presets[1:]:
            ratio = np.asarray(runs[first]) / np.asarray(runs[other])
            res[f"{first}/{other}"] = {
                "median": float(np.median(ratio)),
                "min": float(ratio.min()),
                "max": float(ratio.max()),
            }
        for i, j in pairs:
            ratio = np.asarray(runs[presets[i]]) / np.asarray(runs[presets[j]])
            res[f"{presets[i]}/{presets[j]}"] = {
                "median": float(np.median(ratio)),
                "min": float(ratio.min()),
                "max": float(ratio.max()),
            }
        res["split_ms"] = {p: {k: float(np.median([s[k] for s in splits[p]])) for k in splits[p][0]} for p in presets}
        out[N] = res
        print(json.dumps(res, indent=1))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
