"""QP solvers for the SQP backends: one module each, this registry built from their adapter classes.

Every native solver module (``osqp``, ``proxqp``, ``clarabel``, ``hpipm`` (CasADi's conic plugin on the
stage structure), ``daqp`` (the QP condensed, then DAQP)) defines one `QpAdapter` subclass, ``Adapter``,
that carries the whole contract (`mpcbench.backends.qp.base.QpAdapter`: name, import and pip names,
defaults, tight settings, status map, and the optional hooks). ``qpsolvers`` is the stateless route to
any solver qpsolvers finds. Adding a native QP solver is one module, one line in `REGISTRY` and a
preset file; ``tests/backends/test_backend_contract.py`` checks every registered class.
"""

from __future__ import annotations

from mpcbench.backends.base import imports_available
from mpcbench.backends.options import Option
from mpcbench.backends.qp import clarabel, daqp, hpipm, osqp, proxqp, qpsolvers
from mpcbench.backends.qp.base import QpAdapter, QpResult, check_contract

# route "native": persistent / structured adapters, one line per solver
REGISTRY: tuple[type[QpAdapter], ...] = (
    osqp.Adapter,
    proxqp.Adapter,
    clarabel.Adapter,
    hpipm.Adapter,
    daqp.Adapter,
)
NATIVE: dict[str, type[QpAdapter]] = {cls.NAME: cls for cls in REGISTRY}
ROUTES = ("native", "qpsolvers")
# qp_solver = "auto" (route native): DAQP (condensed, dense active set) up to this horizon, HPIPM (Riccati,
# linear in N) above. Measured with HPIPM's C interface (SPEED_ABS, workspaces kept; `hpipm_c`) by
# benchmarks/hpipm_paired.py (offline GP-MPC, lemniscate, M = 20, 2 s closed loops, 4 interleaved repeats,
# shared 2-core machine, 2026-12-22), rti-daqp / rti-hpipm whole-step ratio per repeat, median (range):
# N = 5 0.75 (0.61-1.34), N = 10 1.34 (1.26-1.57), N = 20 2.2 (0.78-3.8; a second run 1.05); the ratio crosses 1
# at N ~ 7.1 (linear interpolation 5 -> 10). With CasADi's interface it was N ~ 13.7 (reports/speed: rti-daqp /
# rti-hpipm N = 10 0.619 / 0.694 ms, N = 20 1.336 / 1.127). `auto_solver` reads it; docs/presets.md.
AUTO = "auto"
AUTO_DAQP_MAX_N = 7
# the same choice for the whole step in C (step = "c"): reports/speed (2026-12-22, 10 paired repeats) measured
# rti-daqp-c / rti-hpipm-c at 0.199 / 0.285 ms (N = 10) and 0.562 / 0.545 ms (N = 20): the ratio crosses 1 at N ~ 19
AUTO_C_DAQP_MAX_N = 19

__all__ = [
    "NATIVE",
    "REGISTRY",
    "ROUTES",
    "QpAdapter",
    "QpResult",
    "available",
    "requires",
    "make_adapter",
    "native_schema",
    "agreement_solvers",
    "check_contract",
]


def auto_solver(N: int, c_step: bool = False) -> str:
    """The native solver ``qp_solver = "auto"`` takes at horizon ``N`` (`AUTO_DAQP_MAX_N`; ``c_step``: the
    whole step in C, `AUTO_C_DAQP_MAX_N`)."""
    return daqp.NAME if N <= (AUTO_C_DAQP_MAX_N if c_step else AUTO_DAQP_MAX_N) else hpipm.NAME


def requires(qp_solver: str, route: str) -> tuple[tuple[str, str], ...]:
    """The ``(import name, pip install)`` pairs this solver and route need (none if unknown)."""
    if qp_solver == AUTO and route == "native":
        return requires(daqp.NAME, route) + requires(hpipm.NAME, route)
    if route == "qpsolvers":
        return ((qpsolvers.IMPORT, qpsolvers.PIP),)
    adapter = NATIVE.get(qp_solver) if route == "native" else None
    return ((adapter.IMPORT, adapter.PIP),) if adapter else ()


def available(qp_solver: str, route: str) -> tuple[bool, str | None]:
    """Whether ``qp_solver`` can run through ``route`` here; else why, naming the pip install."""
    if route == "qpsolvers":
        return qpsolvers.available(qp_solver)
    if route != "native":
        return False, f"route must be one of {', '.join(ROUTES)}, got {route!r}"
    if qp_solver == AUTO:  # either may be chosen: both must run here
        for name in (daqp.NAME, hpipm.NAME):
            ok, why = available(name, route)
            if not ok:
                return False, f"qp_solver = 'auto' needs {name}: {why}"
        return True, None
    adapter = NATIVE.get(qp_solver)
    if adapter is None:
        return False, f'no native adapter for {qp_solver!r} (native: {sorted(NATIVE)}); use route = "qpsolvers"'
    ok, why = imports_available(requires(qp_solver, route))
    if ok:  # e.g. hpipm: a plugin of the installed casadi
        return adapter.plugin_available()
    return ok, why


def native_schema(qp_solver: str, route: str) -> dict[str, Option] | None:
    """What a preset's ``[native]`` may hold for this solver and route (None: not checkable here)."""
    if not available(qp_solver, route)[0]:
        return None
    if qp_solver == AUTO:  # the chosen solver's own defaults: no [native] settings
        return {}
    if route == "native":
        return NATIVE[qp_solver].native_schema()
    return qpsolvers.native_schema(qp_solver)


def make_adapter(qp_solver: str, route: str, H, rows, cols, n_eq, bounded, settings=None, structure=None) -> QpAdapter:
    """Adapter for ``qp_solver`` through ``route`` ("native" | "qpsolvers"); ``structure`` = (N, nx, nu)."""
    if route == "native":
        if qp_solver == AUTO:
            if structure is None:
                raise ValueError("qp_solver = 'auto' needs the OCP's stage structure (N, nx, nu)")
            qp_solver = auto_solver(int(structure[0]))
        if qp_solver not in NATIVE:
            raise ValueError(
                f'no native adapter for {qp_solver!r} (native: {sorted(NATIVE)}; use route = "qpsolvers" for others)'
            )
        cls = NATIVE[qp_solver]
        if cls.needs_structure and structure is None:
            raise ValueError(f"{qp_solver} needs the OCP's stage structure (N, nx, nu)")
        return cls(H, rows, cols, n_eq, bounded, settings, structure=structure)
    if route == "qpsolvers":
        return qpsolvers.Adapter(H, rows, cols, n_eq, bounded, settings, solver=qp_solver)
    raise ValueError(f"route must be 'native' or 'qpsolvers', got {route!r}")


def agreement_solvers() -> tuple[list[tuple[str, str, str, dict]], dict[str, str]]:
    """The solvers of the one-QP agreement at tight settings, and those left out with the reason.

    Returns:
        ``[(label, qp_solver, route, tight_settings)]`` (native first, then qpsolvers), and
        ``{label: reason}`` for every solver left out.
    """
    routes: list[tuple[str, str, str, dict]] = []
    dropped: dict[str, str] = {}
    for name, adapter in NATIVE.items():
        ok, why = available(name, "native")
        if ok:
            routes.append((name, name, "native", adapter.TIGHT))
        else:
            dropped[name] = why or "not available"
    if not qpsolvers.found_solvers():
        dropped["qpsolvers-*"] = qpsolvers.available("osqp")[1] or "qpsolvers finds no solver"
    for name in qpsolvers.found_solvers():
        label = f"qpsolvers-{name}"
        if name in qpsolvers.TIGHT:
            routes.append((label, name, "qpsolvers", qpsolvers.TIGHT[name]))
        else:
            dropped[label] = "no tight settings known for it (its default tolerances would be compared, not the solver)"
    return routes, dropped
