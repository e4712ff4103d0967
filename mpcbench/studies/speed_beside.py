"""Beside the targets: every exported library's step beside the Python-driven steps and acados (`exported_beside`),
and each RTI preset's and acados RTI variant's cost per stage and fixed cost (`stage_costs`), from one run's rows."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpcbench.studies.paired import NotMeasured, NotPaired, Paired, paired_ratio
from mpcbench.studies.speed_runs import ACADOS_RTI, RunView, _admit


# ---- the exported library beside the presets (not a target: the deployed artefact's own time) -------------
PYTHON_DRIVEN = ("rti-daqp-c", "rti-hpipm-c", "rti-daqp")  # the Python-driven steps an exported library is shown beside


@dataclass
class Beside:
    """One exported library's whole step (through ctypes) beside one compared time, paired per repeat."""

    preset: str  # the exported controller's preset (`backends.exported.PREFIX`*)
    N: int
    done: str  # "finished/all" rows of the exported preset
    step_ms: float | None  # median over repeats of its solve_time_ms_median [ms]
    other: str  # the compared preset
    what: str  # what the compared time is ("whole step", "acados time_tot")
    other_ms: float | None = None
    stats: Paired | None = None  # exported / other, per repeat
    why: str = ""  # why there is no ratio


def exported_beside(v: RunView, xc: dict) -> list[Beside]:
    """Every exported library's row of run ``v`` (presets named `backends.exported.PREFIX`*) beside the
    Python-driven C step and DAQP step (`PYTHON_DRIVEN`) and the fastest admitted acados RTI variant's own
    ``time_tot`` (as the RTI targets admit it) at the same N, each a ratio paired per repeat."""
    from mpcbench.backends.exported import PREFIX

    out: list[Beside] = []
    for N in sorted({n for _, n in v.cfg if n is not None}):
        for s in [x for x in v.solvers(N) if x.startswith(PREFIX)]:
            g = v.rows(s, N)
            fin = [r for r in g if r.get("run_status") == "done"]
            try:
                med = v.median(s, N, "solve_time_ms_median")
            except NotMeasured as exc:
                out.append(Beside(s, N, f"{len(fin)}/{len(g)}", None, "-", "-", why=str(exc)))
                continue
            comps = [(b, "whole step", "solve_time_ms_median") for b in PYTHON_DRIVEN]
            try:
                a, _ = v.fastest(
                    ACADOS_RTI, N, "peer_solve_ms_median", peer=True, admit=_admit(xc, N, ("pass", "reported"))
                )
                comps.append((a, "acados time_tot", "peer_solve_ms_median"))
            except NotMeasured as exc:
                out.append(Beside(s, N, f"{len(fin)}/{len(g)}", med, f"{ACADOS_RTI}*", "acados time_tot", why=str(exc)))
            for b, what, col in comps:
                row = Beside(s, N, f"{len(fin)}/{len(g)}", med, b, what)
                try:
                    row.other_ms = v.median(b, N, col)
                    row.stats = paired_ratio(v.done(s, N), v.done(b, N), "solve_time_ms_median", col)
                except (NotMeasured, NotPaired) as exc:
                    row.why = str(exc)
                out.append(row)
    return out


@dataclass
class StageCost:
    """A preset's whole step against the horizon: ``time = fixed + per_stage * N`` (least squares over the
    medians at each N the run has, ms); acados: its own ``time_tot``."""

    preset: str
    horizons: list
    medians_ms: list
    per_stage_ms: float
    fixed_ms: float


def _line(Ns, ts) -> tuple[float, float]:
    """(intercept, slope) of the least-squares line through (N, t)."""
    slope, icpt = np.polyfit(np.asarray(Ns, float), np.asarray(ts, float), 1)
    return float(icpt), float(slope)


def stage_costs(v: RunView, xc: dict) -> list[StageCost]:
    """Every RTI preset (``rti-*``) and admitted acados RTI variant of run ``v`` with clean rows at three or more
    horizons: its per-stage cost and fixed cost (`StageCost`), from the medians over the repeats."""
    out = []
    Ns_all = sorted({n for _, n in v.cfg if n is not None})
    for s in sorted({x for N in Ns_all for x in v.solvers(N)}):
        peer = s.startswith(ACADOS_RTI)
        if not (s.startswith("rti-") or peer):
            continue
        col = "peer_solve_ms_median" if peer else "solve_time_ms_median"
        Ns, meds = [], []
        for N in Ns_all:
            if peer and _admit(xc, N, ("pass", "reported"))(s) is not None:
                continue
            try:
                if not v.clean(s, N, col):
                    continue
                meds.append(v.median(s, N, col))
                Ns.append(N)
            except NotMeasured:
                continue
        if len(Ns) >= 3:
            icpt, slope = _line(Ns, meds)
            out.append(StageCost(s, Ns, meds, slope, icpt))
    return out
