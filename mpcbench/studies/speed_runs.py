"""The rows of one run of the speed configuration (`RunView`): its cells by (preset, N), the horizon a row ran
(`horizon_of`) and the fastest preset of a family."""

from __future__ import annotations

import json

import numpy as np

from mpcbench.harness.store import schema
from mpcbench.studies.paired import NotMeasured
from mpcbench.studies.paired import _time as _time
from mpcbench.studies.paired import median_interval as median_interval
from mpcbench.studies.paired import pair_rows as pair_rows
from mpcbench.studies.paired import summarize as summarize

ACADOS_RTI, ACADOS_SQP = "acados-rti", "acados-sqp"  # prefixes of the peer's variants
N_DEFAULT = 5  # lemniscate's horizon (no horizon key in the problem file: the default)
HORIZON_KEYS = ("N", "horizon")  # the override names of the horizon
ALLOWED_OVERRIDES = frozenset({"duration", *HORIZON_KEYS})  # a shorter run, another horizon: still the problem


# ---- the rows of one run -------------------------------------------------------------------------------
def _overrides(ov) -> dict | None:
    try:
        d = json.loads(ov or "{}")
    except (TypeError, json.JSONDecodeError):
        return None
    return d if isinstance(d, dict) and set(d) <= ALLOWED_OVERRIDES else None


def horizon_of(ov) -> int | None:
    """N of a row's overrides (the problem's own N_DEFAULT when there is no horizon override)."""
    d = _overrides(ov)
    if d is None:
        return None
    for k in HORIZON_KEYS:
        if k in d:
            return int(d[k])
    return N_DEFAULT


def _is_peer(solver: str) -> bool:
    return solver.startswith("acados-")


class RunView:
    """The rows of one run_id for the configuration: (solver, N) -> rows (the last row per key of the run;
    one duration per run: no duration override preferred, else the shortest)."""

    def __init__(self, run_id: str, rows: list[dict]):
        self.run_id = run_id
        rows = schema.latest(rows)
        durs = {(_overrides(r.get("overrides")) or {}).get("duration") for r in rows}
        self.duration = None if None in durs else min(durs)
        self.cfg: dict = {}
        for r in rows:
            if (_overrides(r.get("overrides")) or {}).get("duration") != self.duration:
                continue
            self.cfg.setdefault((r.get("solver") or "", horizon_of(r.get("overrides"))), []).append(r)

    def rows(self, solver: str, N: int) -> list[dict]:
        return self.cfg.get((solver, N), [])

    def done(self, solver: str, N: int) -> list[dict]:
        """The finished rows of (solver, N); NotMeasured saying why there are none."""
        g = self.rows(solver, N)
        if not g:
            raise NotMeasured(f"no {solver} row at N = {N} in run {self.run_id}")
        from mpcbench.util.busy import is_busy

        fin = [r for r in g if r.get("run_status") == "done"]
        d = [r for r in fin if not is_busy(r)]  # timed on a busy machine: not evidence for a speed target
        if fin and not d:
            raise NotMeasured(f"every finished {solver} row at N = {N} in run {self.run_id} was timed busy")
        if not d:
            r = g[-1]
            raise NotMeasured(
                f"{solver} at N = {N} is {r.get('run_status')} in run {self.run_id}"
                + (f" ({(r.get('error') or '')[:160]})" if r.get("error") else "")
            )
        return d

    def median(self, solver: str, N: int, col: str) -> float:
        vals = [r.get(col) for r in self.done(solver, N) if r.get(col) is not None]
        if not vals:
            raise NotMeasured(f"{solver} at N = {N} in run {self.run_id} has no {col}")
        return float(np.median(vals))

    def solvers(self, N: int | None = None) -> list[str]:
        return sorted({s for s, n in self.cfg if s and (N is None or n == N)})

    def clean(self, solver: str, N: int, col: str) -> bool:
        """Every row finished without one failed step, and every row not timed busy has ``col`` (busy rows
        are left out of the timing, `done`, not held against the preset)."""
        g = self.rows(solver, N)
        if any(r.get("run_status") != "done" or (r.get("failures") or 0) for r in g):
            return False
        try:
            d = self.done(solver, N)
        except NotMeasured:
            return False
        return all(r.get(col) is not None for r in d)

    def fastest(self, prefix: str, N: int, col: str, peer: bool = False, admit=None) -> tuple[str, float]:
        """(preset, median over repeats of ``col`` [ms]) of the fastest clean preset named ``prefix*`` at N
        (mpcbench presets, or the peer's with ``peer``); ``admit(preset)`` -> None or why it is left out."""
        fam = [s for s in self.solvers(N) if s.startswith(prefix) and _is_peer(s) == peer]
        if not fam:
            raise NotMeasured(f"no {prefix}* row at N = {N} in run {self.run_id}")
        ok, why = [], []
        for s in fam:
            if not self.clean(s, N, col):
                try:
                    self.done(s, N)  # raises NotMeasured with its reason
                    g = self.rows(s, N)
                    f = sum(r.get("failures") or 0 for r in g if r.get("run_status") == "done")
                    undone = sum(1 for r in g if r.get("run_status") != "done")
                    why.append(
                        f"{s}: {f} failed step(s)"
                        if f
                        else f"{s}: {undone} row(s) not done"
                        if undone
                        else f"{s}: a row not timed busy without {col}"
                    )
                except NotMeasured as exc:
                    why.append(str(exc))
                continue
            w = admit(s) if admit else None
            if w:
                why.append(f"{s}: {w}")
            else:
                ok.append(s)
        if not ok:
            raise NotMeasured(f"no {prefix}* preset usable at N = {N} in run {self.run_id} ({'; '.join(why)})")
        best = min(ok, key=lambda s: (self.median(s, N, col), s))
        return best, self.median(best, N, col)


def _admit(xc: dict, N: int, ok: tuple):
    def f(s):
        v = (xc.get((s, N)) or {}).get("verdict")
        return None if v in ok else f"cross-check {v or 'not run'} (needs {' or '.join(ok)})"

    return f
