"""Backend registry: explicit, greppable; a missing optional dependency keeps its reason.

Each backend is one module; ``BACKENDS`` maps a preset's ``backend`` key to its class. The QP
solvers of the SQP backends have a registry of their own (`mpcbench.backends.qp`); preset
files are loaded and validated by `mpcbench.backends.presets`.
"""

from __future__ import annotations

from mpcbench.errors import BackendUnavailable

BACKENDS: dict = {}
UNAVAILABLE: dict[str, str] = {}  # backend key -> reason and the pip install that fixes it

from mpcbench.backends.ipopt import Ipopt  # noqa: E402  (casadi is a core dependency)

BACKENDS["ipopt"] = Ipopt
from mpcbench.backends.fatrop import Fatrop  # noqa: E402  (casadi's FATROP plugin; availability says if it is there)

BACKENDS["fatrop"] = Fatrop
from mpcbench.backends.acados import Acados  # noqa: E402  (the peer: its own venv, driven over a pipe)

BACKENDS["acados"] = Acados
from mpcbench.backends.exported import Exported  # noqa: E402  (a project of `mpcbench export`: a whole controller)

BACKENDS["exported"] = Exported

try:
    from mpcbench.backends.sqp import Sqp  # noqa: E402

    BACKENDS["sqp"] = Sqp
except ImportError as exc:  # pragma: no cover - depends on the environment
    UNAVAILABLE["sqp"] = f"{exc} (pip install 'mpcbench[qp]')"

try:
    from mpcbench.backends.cvxpy_qp import CvxpyQp  # noqa: E402

    BACKENDS["cvxpy"] = CvxpyQp
except ImportError as exc:  # pragma: no cover
    UNAVAILABLE["cvxpy"] = f"{exc} (pip install 'mpcbench[cvxpy]')"


def availability(preset) -> tuple[bool, str | None]:
    """Whether a preset can run here, and if not why (with the install that fixes it)."""
    cls = BACKENDS.get(preset.backend)
    if cls is None:
        return False, UNAVAILABLE.get(preset.backend, f"unknown backend {preset.backend!r}")
    return cls.available(preset)


def make_backend(ocp, preset):
    """The backend for ``preset`` on ``ocp`` (set-up, untimed); BackendUnavailable if it cannot run here."""
    ok, why = availability(preset)
    if not ok:
        raise BackendUnavailable(f"solver preset '{preset.name}' is unavailable: {why}")
    return BACKENDS[preset.backend](ocp, preset)
