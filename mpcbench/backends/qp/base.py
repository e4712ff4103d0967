"""What every QP adapter shares: the QP's form, the result record, the fixed pattern, the interface.

Every adapter solves the linearised QP of the shared OCP in its *scaled* variables::

    min 1/2 x' H x + q' x   s.t.   Aeq x = beq,   lb <= x[bounded] <= ub

``H`` (csc, constant) and the structural pattern of ``Aeq`` (``rows``, ``cols`` in CasADi's
column-major nonzero order) are fixed at set-up; each `QpAdapter.solve` passes new *values*
only: ``Aeq_values`` in that same order, ``q``, ``beq``, ``lb``, ``ub`` (lengths
``n_bounded``, finite). The persistent adapters (OSQP, ProxQP, Clarabel) set their solver up
once and update values in exactly the set-up pattern; the permutation from CasADi's order to
each solver's storage order is computed once (`Pattern`). The ``qpsolvers`` route is
stateless: it builds a new solver every call (kept as the broad route, reported separately).

Dual convention for every adapter (OSQP's): ``H x + q + Aeq' y_eq + E' y_b = 0`` with
``y_b > 0`` at an active upper bound and ``< 0`` at an active lower bound; ``QpResult.y`` is
``[y_eq, y_b]``. Native statuses map to the common ones (`mpcbench.backends.base.STATUSES`)
through each solver module's ``STATUS`` table; an unknown one is ``numerical_error`` with a
warning.

The contract is `QpAdapter` (abstract): the class attributes the registry reads, the
required `QpAdapter.solve` and `QpAdapter.last_qp`, and optional hooks with defaults
(`QpAdapter.native_schema`, `QpAdapter.plugin_available`, `QpAdapter.describe`,
`QpAdapter.close`). `QpAdapter.last_qp` builds the last QP handed to the solver on demand
from references the adapter keeps to the arrays of that call (no copies on the timed path),
as acados' ``get_last_qp`` does.
"""

from __future__ import annotations

import abc
import time
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import scipy.sparse as sp

from mpcbench.backends.base import STATUSES, USABLE
from mpcbench.backends.options import Option


@dataclass
class QpResult:
    """One QP solve: primal ``x`` (n), duals ``y`` ([y_eq, y_b]) or None, common status."""

    x: np.ndarray | None
    y: np.ndarray | None
    status: str
    iterations: int = 0
    native_status: str = ""
    solve_s: float = 0.0  # [s] solver call
    build_s: float = 0.0  # [s] value copies / permutations into solver arrays
    info: dict = field(default_factory=dict)


class Pattern:
    """Fixed structure of ``A = [Aeq; E]`` (E selects the bounded variables) as a CSC matrix.

    ``perm[k]`` is the index into ``concat(Aeq_values, ones(nb))`` of the k-th CSC nonzero,
    computed once from labels (so explicit/numeric zeros never change the pattern).
    """

    def __init__(self, n, rows, cols, n_eq, bounded):
        rows, cols, bounded = np.asarray(rows, int), np.asarray(cols, int), np.asarray(bounded, int)
        self.n, self.n_eq, self.nb, self.nnz_eq = n, n_eq, len(bounded), len(rows)
        self.bounded = bounded
        r = np.concatenate([rows, n_eq + np.arange(self.nb)])
        c = np.concatenate([cols, bounded])
        labels = np.arange(1, len(r) + 1, dtype=float)
        A = sp.csc_matrix((labels, (r, c)), shape=(n_eq + self.nb, n))
        A.sort_indices()
        if A.nnz != len(r):
            raise ValueError("duplicate entries in the equality pattern")
        self.perm = A.data.astype(int) - 1
        self.indices, self.indptr = A.indices.copy(), A.indptr.copy()
        self.full = np.ones(len(r))  # values buffer, Aeq part overwritten each solve
        self.shape = A.shape
        # equality block alone in CSC (ProxQP, qpsolvers)
        Ae = sp.csc_matrix((np.arange(1, len(rows) + 1, dtype=float), (rows, cols)), shape=(n_eq, n))
        Ae.sort_indices()
        self.perm_eq = Ae.data.astype(int) - 1
        self.eq_indices, self.eq_indptr = Ae.indices.copy(), Ae.indptr.copy()
        self.E = sp.csc_matrix((np.ones(self.nb), (np.arange(self.nb), bounded)), shape=(self.nb, n))

    def data(self, Aeq_values):
        """CSC values of ``[Aeq; E]`` from ``Aeq``'s values in CasADi's order."""
        self.full[: self.nnz_eq] = Aeq_values
        return self.full[self.perm]

    def matrix(self, data):
        """``[Aeq; E]`` as a CSC matrix from its CSC values."""
        return sp.csc_matrix((data, self.indices, self.indptr), shape=self.shape)

    def eq_matrix(self, Aeq_values):
        """``Aeq`` alone as a CSC matrix from its values in CasADi's order."""
        return sp.csc_matrix(
            (np.asarray(Aeq_values, float)[self.perm_eq], self.eq_indices, self.eq_indptr), shape=(self.n_eq, self.n)
        )


def infeasible_bounds(lb, ub, t0, name) -> QpResult:
    """Crossed bounds (``lb > ub``): status infeasible without calling the solver."""
    bad = np.flatnonzero(np.asarray(lb) > np.asarray(ub))
    return QpResult(
        None,
        None,
        "infeasible",
        0,
        f"{name}: lb > ub at {len(bad)} bound(s), not passed to the solver",
        0.0,
        time.perf_counter() - t0,
    )


def exception_result(exc: Exception, t_call: float, t_start: float) -> QpResult:
    """A solver exception as a recorded ``exception`` status (never let one escape)."""
    return QpResult(
        None, None, "exception", 0, f"{type(exc).__name__}: {exc}"[:200], time.perf_counter() - t_call, t_call - t_start
    )


def finite_status(status: str, *arrays) -> str:
    """``status``, or ``numerical_error`` when a usable status comes with a missing or non-finite array."""
    if status in USABLE and not all(a is not None and np.all(np.isfinite(a)) for a in arrays):
        return "numerical_error"
    return status


class QpAdapter(abc.ABC):
    """The QP adapter contract: set up once in ``__init__``, then `solve` with new values each call.

    Class attributes every registered adapter sets (checked by `check_contract` and the contract test):

    - ``NAME``: the ``qp_solver`` name a preset uses (``route = "native"``).
    - ``IMPORT``, ``PIP``: the import name the adapter needs and the pip install that provides it.
    - ``DEFAULTS``: every native setting written out (a preset's ``[native]`` goes over them).
    - ``TIGHT``: settings for the one-QP agreement of ``crosscheck`` (the solvers are compared,
      not their default tolerances).
    - ``STATUS``: native status -> one of `mpcbench.backends.base.STATUSES`.

    Optional, with defaults: ``needs_structure`` (False; True: ``structure = (N, nx, nu)`` is
    required), ``persistent`` (True: one solver object across calls), ``warm_starts`` (True: uses
    ``solve(warm=...)``), and the hooks `native_schema`, `plugin_available`, `describe`, `close`.
    """

    NAME: ClassVar[str] = ""
    IMPORT: ClassVar[str] = ""
    PIP: ClassVar[str] = ""
    DEFAULTS: ClassVar[dict] = {}
    TIGHT: ClassVar[dict] = {}
    STATUS: ClassVar[dict] = {}
    needs_structure: ClassVar[bool] = False
    persistent: ClassVar[bool] = True
    warm_starts: ClassVar[bool] = True

    def __init__(
        self,
        H,
        rows,
        cols,
        n_eq: int,
        bounded,
        settings: dict | None = None,
        structure: tuple[int, int, int] | None = None,
    ):
        self.H = sp.csc_matrix(H)
        self.n: int = self.H.shape[0]
        self.pat = Pattern(self.n, rows, cols, n_eq, bounded)
        self.n_eq, self.nb = n_eq, self.pat.nb
        self.settings = dict(settings or {})
        self.name: str = self.NAME
        self.stage_dims = structure  # (N, nx, nu) when the caller knows them; None otherwise
        self._last: dict[str, Any] = {}  # references to the last call's arrays (see `last_qp`)

    # ---- required -----------------------------------------------------------------------------
    @abc.abstractmethod
    def solve(self, q, Aeq_values, beq, lb, ub, warm=None) -> QpResult:
        """Solve with new values; ``warm = (x, [y_eq, y_b])`` or None. Never raises: failures are statuses."""

    def last_qp(self) -> dict:
        """The last QP handed to the solver, as matrices: ``P``, ``q``, ``A = [Aeq; E]``, ``l``, ``u``
        (Clarabel: ``A = [Aeq; E; -E]`` and ``b``); ``{}`` before the first solve.

        Built on demand from references to that call's arrays, so it is valid until the next `solve`
        or until the caller changes the arrays it passed (the SQP loop's linearisation buffers)."""
        if not self._last:
            return {}
        out = {k: (np.array(v, copy=True) if isinstance(v, np.ndarray) else v) for k, v in self._last.items()}
        if "Ax" in out:
            out["A"] = self._assemble_A(out.pop("Ax"))
        if "beq" in out:  # equality values and bounds kept apart: l, u of A = [Aeq; E]
            beq, lb, ub = out.pop("beq"), out.pop("lb"), out.pop("ub")
            out["l"], out["u"] = np.concatenate([beq, lb]), np.concatenate([beq, ub])
        return out

    def _assemble_A(self, data):
        return self.pat.matrix(data)

    # ---- optional hooks (defaults) ------------------------------------------------------------
    @classmethod
    def native_schema(cls) -> dict[str, Option] | None:
        """What a preset's ``[native]`` may hold, read from the installed solver; None: not checkable."""
        return None

    @classmethod
    def plugin_available(cls) -> tuple[bool, str | None]:
        """Whether the solver runs here once ``IMPORT`` imports (e.g. a plugin of another package)."""
        return True, None

    def describe(self) -> dict:
        """The adapter's name, route and every native setting it handed the solver (for the run result)."""
        return {"qp_solver": self.name, "persistent": self.persistent, "native": dict(self.settings)}

    def close(self) -> None:
        """Release what the solver holds outside Python's memory (default: nothing to release)."""
        return None

    def _stacked_eq(self, data):
        """``[Aeq; E]`` from equality values in ``Aeq``'s own CSC order (ProxQP, qpsolvers)."""
        Ae = sp.csc_matrix((data, self.pat.eq_indices, self.pat.eq_indptr), shape=(self.n_eq, self.n))
        return sp.vstack([Ae, self.pat.E], format="csc")


def check_contract(cls: type[QpAdapter]) -> list[str]:
    """What a registered adapter class lacks of the contract (empty: it complies)."""
    found = []
    if not (isinstance(cls, type) and issubclass(cls, QpAdapter)):
        return [f"{cls!r} is not a QpAdapter subclass"]
    if getattr(cls, "__abstractmethods__", None):
        found.append(f"{cls.__name__}: abstract methods not implemented: {sorted(cls.__abstractmethods__)}")
    for attr in ("NAME", "IMPORT", "PIP"):
        if not isinstance(getattr(cls, attr), str) or not getattr(cls, attr):
            found.append(f"{cls.__name__}.{attr}: expected a non-empty string")
    for attr in ("DEFAULTS", "TIGHT", "STATUS"):
        if not isinstance(getattr(cls, attr), dict):
            found.append(f"{cls.__name__}.{attr}: expected a dict")
    if not cls.STATUS:
        found.append(f"{cls.__name__}.STATUS: expected at least one native status")
    bad = sorted(set(map(str, cls.STATUS.values())) - set(STATUSES))
    if bad:
        found.append(f"{cls.__name__}.STATUS: maps to {bad}, expected only {STATUSES}")
    return found
