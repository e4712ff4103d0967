"""Backend registry: explicit, greppable; a missing optional dependency keeps its reason.

Each backend is one module; ``BACKENDS`` maps a preset's ``backend`` key to its class. The QP
solvers of the SQP backends have a registry of their own (`mpcbench.backends.qp`); preset
files are loaded and validated by `mpcbench.backends.presets`.
"""

from __future__ import annotations

from mpcbench.errors import BackendUnavailable

# the registry (defined in `base`, where `SolverPreset.from_table` checks a preset's backend against it)
from mpcbench.backends.base import BACKENDS, UNAVAILABLE  # noqa: E402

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


def install_names() -> tuple[str, ...]:
    """The pip distributions the solvers come from, each once, in registry order: casadi (IPOPT, FATROP,
    HPIPM's plugin), every native QP solver of `qp.REGISTRY`, qpsolvers, cvxpy. Their versions enter
    ``machine.json`` and every config hash (`mpcbench.harness.store.provenance.version_packages`), so a
    QP solver added to the registry is versioned without a second list. The acados peer records its own."""
    from mpcbench.backends import qp
    from mpcbench.backends.cvxpy_qp import CvxpyAdapter

    return tuple(dict.fromkeys(["casadi", *(cls.PIP for cls in qp.REGISTRY), qp.qpsolvers.PIP, CvxpyAdapter.PIP]))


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
