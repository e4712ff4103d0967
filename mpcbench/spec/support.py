"""What the support size M of a GP controller means, decided and checked in one place (`SupportPlan`).

- offline GP-MPC: M points selected from the ``gp.n_samples`` training samples (default
  ``gp.support_size``);
- online GP-MPC: M = offline points + the FIFO window of ``gp.online_window`` closed-loop samples; the
  ``M - window`` offline points are selected from the training samples (default
  ``gp.online_offline + gp.online_window``);
- every M: an integer >= 1 and at most `MAX_SUPPORT` (M enters every stage of the OCP); online: M >
  the window; the offline points at most ``gp.n_samples``.

Every caller asks here: the suite's expansion (an M that does not fit a problem is left out with a
note), ``mpcbench run --support-size`` and the controllers, a deployment's ``support_size``, and the
problem file's own defaults. Errors are one line ``WHERE: expected ..., got ...`` (``WHERE`` names the
flag, or the file and key).
"""

from __future__ import annotations

from dataclasses import dataclass

from mpcbench.errors import UserError
from mpcbench.spec.names import GP_CONTROLLERS

MAX_SUPPORT = 500  # gp.support_size, gp.online_offline, gp.online_window and any M (M enters every OCP stage)
OFFLINE, ONLINE = GP_CONTROLLERS  # the offline and the online GP-MPC


@dataclass(frozen=True)
class SupportPlan:
    """The support set of one GP controller on one problem.

    Attributes:
        controller: "offline-gp-mpc" or "online-gp-mpc".
        M: rows of the OCP's support set.
        offline: points selected from the ``gp.n_samples`` training samples (offline: M; online: M - window).
        window: the online FIFO window of closed-loop samples (``gp.online_window``; 0 offline).
    """

    controller: str
    M: int
    offline: int
    window: int

    @staticmethod
    def default_M(gp, controller: str) -> int:
        """The problem's own M for ``controller`` (``gp``: the problem's `GpSettings`)."""
        return gp.support_size if controller == OFFLINE else gp.online_offline + gp.online_window

    @staticmethod
    def problem(gp, controller: str, M) -> tuple[str, object] | None:
        """``(expected, got)`` when ``M`` cannot be the support size of ``controller`` on ``gp``, else None."""
        if controller not in GP_CONTROLLERS:
            return "only with a GP controller", f"it with {controller}"
        if isinstance(M, bool) or not isinstance(M, int) or M < 1:
            return "an integer >= 1", M
        n, w = gp.n_samples, gp.online_window
        if controller == OFFLINE and M > n:
            return f"at most gp.n_samples = {n}", M
        if controller == ONLINE and M - w > n:
            return (
                f"at most gp.n_samples + gp.online_window = {n + w} for online-gp-mpc "
                f"(M - window offline points of the gp.n_samples = {n})",
                M,
            )
        if M > MAX_SUPPORT:
            return f"at most {MAX_SUPPORT} (the documented limit)", M
        if controller == ONLINE and M <= w:
            return f"more than gp.online_window = {w} for online-gp-mpc (M = offline points + online window)", M
        return None

    @classmethod
    def of(cls, gp, controller: str, M=None, where: str = "--support-size") -> SupportPlan:
        """The plan of ``M`` (None: the problem's default), checked; `UserError` ``WHERE: expected ..., got ...``."""
        M = cls.default_M(gp, controller) if M is None else M
        found = cls.problem(gp, controller, M)
        if found is not None:
            raise UserError(f"{where}: expected {found[0]}, got {found[1]}")
        window = gp.online_window if controller == ONLINE else 0
        return cls(controller, M, M - window, window)
