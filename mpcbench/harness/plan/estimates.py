"""How long a plan takes: the dry run's estimate of a cell's and a cross-check's wall time [s].

A table of rough per-step costs by backend family, plus the fixed costs of a cell (a fresh
child, the GP fit, the backend's set-up, the load probe). An estimate for planning, never a
measurement: `mpcbench bench --dry-run` prints it, nothing is stored from it.
"""

from __future__ import annotations

from functools import lru_cache

from mpcbench.spec.names import GP_CONTROLLERS

from mpcbench.harness.records import CellSpec, CrosscheckSpec

# Rough per-step controller cost [ms] on a 2-core machine (single runs of every backend on lemniscate):
# nominal/oracle model, and the GP model's cost growing linearly with M (value at M = 20).
STEP_MS_NOMINAL = {"pid": 0.05, "ipopt": 2.5, "sqp": 2.0, "rti": 0.6, "cvxpy": 10.0}
STEP_MS_GP20 = {"ipopt": 8.0, "sqp": 6.0, "rti": 1.5, "cvxpy": 16.0}
# Refinements of the ipopt row (M = 20): IPOPT with interpreted derivatives (compiled = false, 16-18 ms
# cold-started) and the acados peer (about 1.4 ms per step through its pipe, plus starting its worker).
STEP_MS_NOMINAL.update({"ipopt-interp": 6.0, "acados": 1.0})
STEP_MS_GP20.update({"ipopt-interp": 17.0, "acados": 1.5})
# an exported C controller through ctypes (0.14 ms at M = 15 measured, docs/export.md; the cross-check's twin is
# an RTI preset): the C step's cost
STEP_MS_NOMINAL["exported"], STEP_MS_GP20["exported"] = 0.1, 0.2
REFIT_MS = 0.5  # online GP refit per step
PLANT_MS = 0.5  # plant integration, noise and records per step (outside the timed region)
CHILD_S = 1.3  # spawning a fresh child and importing numpy, CasADi and the solver packages
# the GP terms of the OCP and the fit read from the disk cache (every GP cell's set-up); a fit not yet cached
# costs about 2 s more, once per (problem data, GP seed) on a machine: not counted (measured: reports/latest)
GP_FIT_S = 0.3
BUILD_S = {"pid": 0.0, "ipopt": 0.3, "sqp": 0.3, "rti": 0.3, "cvxpy": 1.5, "ipopt-interp": 0.3, "acados": 1.0}
BUILD_S["exported"] = 0.0  # the library is built by `mpcbench export`: loading it only
PROBE_S = 0.15  # a timed cell's load probe: the calibration workload 4 times before and after
RT_PLANT_MS = 0.5  # real-time cells: the plant integrated in two segments when an input changes mid-period


def family(preset) -> str:
    """pid | ipopt | sqp | rti | cvxpy | exported (the estimate table's rows)."""
    if preset is None:
        return "pid"
    d = preset if isinstance(preset, dict) else {"backend": preset.backend, "options": preset.options}
    if d["backend"] == "sqp":
        return "rti" if d.get("options", {}).get("mode") == "rti" else "sqp"
    return d["backend"] if d["backend"] in STEP_MS_NOMINAL else "ipopt"


def _spec_family(spec: CellSpec) -> str:
    """The estimate table's row of a cell: `family`, refined to ipopt-interp (IPOPT, compiled = false)
    and acados (the peer)."""
    if not spec.preset:
        return "pid"
    d = (
        spec.preset_dict
        if spec.preset_dict is not None
        else _preset_fields(spec.preset_text or "", spec.preset_file or f"{spec.preset}.toml")
    )
    if d.get("backend") == "acados":
        return "acados"
    if d.get("backend") == "ipopt" and not d.get("options", {}).get("compiled", False):
        return "ipopt-interp"
    return family(d)


@lru_cache(maxsize=64)
def _preset_fields(text: str, file: str) -> dict:
    """Backend and options of a cell's preset text, read by `SolverPreset.from_text` (once per text)."""
    from mpcbench.backends.base import SolverPreset

    p = SolverPreset.from_text(text, file)
    return {"backend": p.backend, "options": p.options}


def _horizon_factor(spec: CellSpec) -> float:
    """Per-step cost relative to N = 5 under a horizon override (``N`` or ``horizon``): linear in N."""
    ov = spec.overrides or {}
    n = ov.get("N", ov.get("horizon"))
    return float(n) / 5.0 if isinstance(n, (int, float)) and not isinstance(n, bool) and n > 0 else 1.0


def step_ms(controller: str, fam: str, M) -> float:
    if controller == "pid":
        return STEP_MS_NOMINAL["pid"]
    if controller in GP_CONTROLLERS:
        nom, g20 = STEP_MS_NOMINAL[fam], STEP_MS_GP20[fam]
        return nom + (g20 - nom) * (M or 20) / 20 + (REFIT_MS if controller == "online-gp-mpc" else 0.0)
    return STEP_MS_NOMINAL[fam]


def estimate_s(spec: CellSpec) -> float:
    """Estimated wall time of one cell [s] (see the table above)."""
    fam = _spec_family(spec)
    per = step_ms(spec.controller, fam, spec.support_size) * _horizon_factor(spec)
    s = spec.steps * (per + PLANT_MS) / 1e3
    s += per / 1e3  # warm-up solve
    s += BUILD_S[fam] + (GP_FIT_S if spec.controller in GP_CONTROLLERS else 0.0)
    if spec.setup_warm:
        s += BUILD_S[fam]  # the second set-up after the run (GP fit reused in the process)
    if spec.rt_policy:
        s += spec.steps * RT_PLANT_MS / 1e3
    return s + (CHILD_S + PROBE_S if spec.timed else 0.0)


def estimate_crosscheck_s(spec: CrosscheckSpec, cells: list[CellSpec]) -> float:
    """Reference closed loop + replays + closed loops of the RTI presets (from the cells' estimates)."""
    same = [
        c
        for c in cells
        if c.problem == spec.problem
        and c.controller == spec.controller
        and c.condition == spec.condition
        and c.support_size == spec.support_size
        and c.gp_seed == spec.gp_seed
        and c.repeat == 0
        and c.overrides_json == spec.overrides_json
        and not c.rt_policy
    ]
    steps = same[0].steps if same else 200
    gp = spec.controller in GP_CONTROLLERS
    s = steps * (step_ms(spec.controller, "ipopt", spec.support_size) + PLANT_MS) / 1e3 + (GP_FIT_S if gp else 0)
    for c in same:
        fam = _spec_family(c)
        per = step_ms(spec.controller, fam, spec.support_size) / 1e3
        s += BUILD_S[fam] + spec.samples * per + (steps * (per + PLANT_MS / 1e3) if fam == "rti" else 0.0)
        if fam == "exported":  # its closed loop and its Python twin's (an RTI preset)
            twin = step_ms(spec.controller, "rti", spec.support_size) / 1e3
            s += steps * (per + twin + 2 * PLANT_MS / 1e3)
    return s + 1.0  # the one-QP agreement check
