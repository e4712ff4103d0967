"""`mpcbench compare STORE_A STORE_B`: two stores side by side (before/after a change, machine A vs B).

Per cell (the key without suite and repeat), from the finished rows of runs.csv: the ratio
B / A of the median over repeats of ``cycle_ms_median`` and of ``cycle_ms_p99``, and the change
B - A of the repeat-mean position RMSE [m]. Cells present in only one store are listed.
"""
from __future__ import annotations

import math

import numpy as np

from mpcbench.harness.store_reader import load_store

CELL = ("problem", "condition", "controller", "solver", "support_size", "gp_seed", "noise_seed", "overrides")


def _agg(store) -> dict:
    groups: dict = {}
    for r in store.runs:
        if r.get("run_status") == "done":
            groups.setdefault(tuple(r.get(k) for k in CELL), []).append(r)
    out = {}
    for k, g in groups.items():
        def med(col):
            v = [r[col] for r in g if r.get(col) is not None]
            return float(np.median(v)) if v else None
        rm = [r["pos_rmse"] for r in g if r.get("pos_rmse") is not None]
        out[k] = {"median": med("cycle_ms_median"), "p99": med("cycle_ms_p99"),
                  "rmse": sum(rm) / len(rm) if rm else None, "n": len(g)}
    return out


def _ratio(b, a):
    if a is None or b is None or a <= 0:
        return None
    return b / a


def _sk(k):
    return tuple((v is None, v) for v in k)


def compare(path_a, path_b) -> dict:
    A, B = load_store(path_a), load_store(path_b)
    a, b = _agg(A), _agg(B)
    both = sorted(set(a) & set(b), key=_sk)
    rows = []
    for k in both:
        rows.append({"cell": k, "median_ratio": _ratio(b[k]["median"], a[k]["median"]),
                     "p99_ratio": _ratio(b[k]["p99"], a[k]["p99"]),
                     "rmse_change": None if a[k]["rmse"] is None or b[k]["rmse"] is None else b[k]["rmse"] - a[k]["rmse"],
                     "repeats": (a[k]["n"], b[k]["n"])})
    return {"a": A, "b": B, "rows": rows, "only_a": sorted(set(a) - set(b), key=_sk),
            "only_b": sorted(set(b) - set(a), key=_sk)}


def _g(v, fmt):
    return "-" if v is None else format(v, fmt)


def render(res: dict, name_a: str, name_b: str) -> list[str]:
    A, B = res["a"], res["b"]
    out = [f"A = {name_a}, B = {name_b}"]
    ca, cb = (A.machine or {}).get("cpu"), (B.machine or {}).get("cpu")
    if ca != cb:
        out.append(f"note: different machines (A: {ca or 'unknown'}; B: {cb or 'unknown'}): ratios compare the "
                   "machines as much as the code")
    ga = sorted({r.get("git_commit") for r in A.runs if r.get("git_commit")})
    gb = sorted({r.get("git_commit") for r in B.runs if r.get("git_commit")})
    out.append(f"commits: A {', '.join(ga) or '-'}; B {', '.join(gb) or '-'}")
    out += ["", "Per cell, finished rows only (ratio < 1: B faster; RMSE change in m, B - A):", "",
            "| problem | condition | controller | preset | M | gp seed | noise seed | overrides | median B/A | p99 B/A | "
            "pos RMSE B-A | repeats A/B |", "|" + "---|" * 12]
    for r in res["rows"]:
        p, cond, c, s, m, g, n, ov = r["cell"]
        out.append(f"| {p} | {cond} | {c} | {s or '-'} | {'-' if m is None else m} | {'-' if g is None else g} | "
                   f"{'-' if n is None else n} | {'' if ov in ('{}', None) else ov} | {_g(r['median_ratio'], '.3f')} | "
                   f"{_g(r['p99_ratio'], '.3f')} | {_g(r['rmse_change'], '+.4f')} | {r['repeats'][0]}/{r['repeats'][1]} |")
    med = [r["median_ratio"] for r in res["rows"] if r["median_ratio"]]
    p99 = [r["p99_ratio"] for r in res["rows"] if r["p99_ratio"]]
    if med:
        out += ["", f"geometric mean over {len(med)} cells: median B/A {math.exp(np.mean(np.log(med))):.3f}, "
                    f"p99 B/A {math.exp(np.mean(np.log(p99))):.3f}" if p99 else ""]
    for tag, cells in (("only in A", res["only_a"]), ("only in B", res["only_b"])):
        if cells:
            out += ["", f"{tag} ({len(cells)} cells):"]
            out += [f"- {p} [{cond}] | {c} | {s or '-'} | M={'-' if m is None else m} | gp_seed {g} | noise_seed {n}"
                    + ("" if ov in ("{}", None) else f" | {ov}") for p, cond, c, s, m, g, n, ov in cells]
    return out
