"""Cross-check changes between two stores (`mpcbench compare`): which cross-check verdicts moved from A to B,
and how many cross-checks only one store has. A compared cell is the store key without suite and repeat."""

from __future__ import annotations

from mpcbench.harness.store.rows import CrosscheckRow, RunRow


def sort_key(k: tuple) -> tuple:
    return tuple((v is None, v) for v in k)


def cell_of(row: RunRow | CrosscheckRow) -> tuple:
    """The compared cell of a row (`CELL` for a run, `XC_CELL` for a cross-check)."""
    return row.key.cell


def crosscheck_verdicts(xa: list[CrosscheckRow], xb: list[CrosscheckRow]) -> list[dict]:
    """Cross-check verdict changes per (problem, controller, M, gp_seed, overrides, preset)."""
    ia = {cell_of(r): r for r in xa}
    ib = {cell_of(r): r for r in xb}
    out = []
    bad = {"fail", "error"}
    for k in sorted(set(ia) | set(ib), key=sort_key):
        xa_k, xb_k = ia.get(k), ib.get(k)
        va, vb = (xa_k.verdict if xa_k else None), (xb_k.verdict if xb_k else None)
        if va == vb or vb is None or (va is None and vb not in bad):  # only in A, or a new non-failing one
            continue
        reg = vb in bad and va not in bad
        out.append(
            {
                "cell": k,
                "a": va,
                "b": vb,
                "reason": (xb_k.reason if xb_k else None) or "",
                "regression": "crosscheck" if reg else None,
            }
        )
    return out


def crosscheck_one_side(xa: list[CrosscheckRow], xb: list[CrosscheckRow]) -> tuple[int, int]:
    """How many cross-check rows only A has, and only B has (new ones that pass are not changes)."""
    ia = {cell_of(r) for r in xa}
    ib = {cell_of(r) for r in xb}
    return len(ia - ib), len(ib - ia)
