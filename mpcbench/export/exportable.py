"""Which deployments `mpcbench export` writes as C, and the one-line reason for the others."""

from __future__ import annotations

from mpcbench.errors import UserError

# controllers with an exported C implementation (online-gp-mpc: its window update in C, mpcb_observe; oracle-mpc
# knows the plant and is never deployed)
EXPORTABLE_CONTROLLERS = ("pid", "nominal-mpc", "offline-gp-mpc", "online-gp-mpc")


def c_step_presets() -> tuple[str, ...]:
    """Preset names whose whole control step exists as generated C (`mpcbench.ocp.cstep`), () without it."""
    from importlib.util import find_spec

    if find_spec("mpcbench.backends.cstep") is None:  # the generated C step is not in this tree
        return ()
    from mpcbench.export import mpc

    return mpc.C_STEP_PRESETS


def _would_export() -> str:
    names = c_step_presets()
    if not names:
        return "pid, or no MPC preset in this version"
    daqp = [n for n in names if "hpipm" not in n]
    return f"pid, nominal-mpc or offline-gp-mpc on {' or '.join(names)}, or online-gp-mpc on {' or '.join(daqp)}"


def _why_not_preset(preset) -> str:
    """Why a preset has no C step (its backend, mode or QP solver), one clause."""
    b = preset.backend
    if b == "ipopt":
        return "IPOPT solves the NLP through CasADi's plugin from Python: there is no generated C step"
    if b == "cvxpy":
        return "cvxpy builds and solves the QP in Python: there is no generated C step"
    if b == "acados":
        return "the acados peer runs in its own Python process; export its generated code with acados' own tools"
    o = preset.options
    if b == "sqp" and o.get("mode", "sqp") != "rti":
        return f'mode {o.get("mode", "sqp")!r}: only the real-time iteration (mode = "rti") has a generated C step'
    if b == "sqp":
        if o.get("qp_solver") == "hpipm":
            return "HPIPM through CasADi's conic('hpipm') (interface = 'casadi'): the exported step calls HPIPM's C API"
        return (
            f"QP solver {o.get('qp_solver')!r}: the generated C step calls DAQP or HPIPM through their C APIs "
            "(no other QP solver)"
        )
    return f"backend {b!r} has no generated C step"


def check_exportable(dep) -> None:
    """A `UserError` (one line: the deployment file, the key, why, what would export) unless ``dep``
    (a `Deployment`) can be written as C."""
    if dep.controller not in EXPORTABLE_CONTROLLERS:
        why = {
            "oracle-mpc": "it knows the simulated plant and is never deployed",
        }.get(dep.controller, "no C implementation")
        raise UserError(
            f"{dep.source}: controller: expected an exportable controller ({_would_export()}), got "
            f"{dep.controller}: {why}"
        )
    if dep.controller == "pid":
        return
    from mpcbench.export.mpc import HPIPM_CONTROLLERS, has_c_step, is_hpipm

    if not c_step_presets() or not has_c_step(dep.preset):
        raise UserError(
            f"{dep.source}: solver: expected a preset with a generated C step ({_would_export()}), got "
            f"{dep.solver}: {_why_not_preset(dep.preset)}"
        )
    if is_hpipm(dep.preset) and dep.controller not in HPIPM_CONTROLLERS:
        raise UserError(
            f"{dep.source}: solver: expected a preset with a generated C step ({_would_export()}), got "
            f"{dep.solver} for {dep.controller}: the online GP's export runs on DAQP only in this version"
        )
