"""The vehicle, defined once in CasADi: kinematics, true plant, nominal model, allocation, RK4.

Two instances of one abstraction (spec sections 1-4, 8):

- ``auv``: 8 states ``[x, y, z, psi, u, v, w, r]``, 6 thrusters (F1..F4 horizontal,
  vectored at ``theta_T``; F5, F6 vertical), Table 1 parameters.
- ``surface``: the 3-DOF pool vehicle, states ``[x, y, psi, u, v, r]``, 4 horizontal
  thrusters, Table 1 masses and hydrodynamics scaled by the mass ratio 12.5 / 7.3 [choice].

Every simulator and controller uses the ``casadi.Function`` objects exported here; there is
no second numpy copy of the dynamics.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np


@dataclass(frozen=True)
class VehicleParams:
    """Rigid-body, added-mass and damping parameters (paper Table 1), SI units.

    Damping magnitudes are positive; the plant applies them against the motion.
    """

    m: float = 7.3  # [kg] rigid-body mass (nominal model)
    Iz: float = 0.15  # [kg m^2] rigid-body yaw inertia (nominal model)
    m11: float = 9.9  # [kg] surge mass incl. added mass
    m22: float = 25.8  # [kg] sway
    m33: float = 20.6  # [kg] heave
    m44: float = 0.43  # [kg m^2] yaw
    Xu: float = 0.0  # [kg/s] linear damping
    Yv: float = 0.26  # [kg/s]
    Zw: float = 0.19  # [kg/s]
    Nr: float = 4.64  # [kg m^2/s]
    Xuu: float = 34.96  # [kg/m] quadratic damping
    Yvv: float = 103.25  # [kg/m]
    Zww: float = 74.23  # [kg/m]
    Nrr: float = 0.43  # [kg m^2]
    theta_T: float = math.pi / 4  # [rad] horizontal thruster angle to the body Y axis
    d: float = 0.15  # [m] yaw moment arm of the horizontal thrusters

    def scaled(self, ratio: float) -> "VehicleParams":
        """Masses, inertias and damping times ``ratio``; geometry unchanged."""
        keep = {"theta_T", "d"}
        return dataclasses.replace(
            self, **{f.name: getattr(self, f.name) * ratio for f in dataclasses.fields(self) if f.name not in keep}
        )


POOL_MASS = 12.5  # [kg] paper Table 9
AUV_PARAMS = VehicleParams()
SURFACE_PARAMS = AUV_PARAMS.scaled(POOL_MASS / AUV_PARAMS.m)  # [choice] spec section 8


def rk4(f, x, u, h: float, substeps: int = 1):
    """Classic RK4 of ``xdot = f(x, u)`` over ``h`` seconds in ``substeps`` equal steps (ZOH on u).

    Works on CasADi symbols and numbers alike; the MPC models use one step (spec section 6).
    """
    hs = h / substeps
    for _ in range(substeps):
        k1 = f(x, u)
        k2 = f(x + hs / 2 * k1, u)
        k3 = f(x + hs / 2 * k2, u)
        k4 = f(x + hs * k3, u)
        x = x + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


@dataclass(frozen=True)
class Vehicle:
    """A vehicle model: dimensions, names and the CasADi dynamics built from ``params``."""

    kind: str  # "auv" | "surface"
    params: VehicleParams = field(default_factory=VehicleParams)

    def __post_init__(self):
        if self.kind not in ("auv", "surface"):
            raise ValueError(f"unknown vehicle kind {self.kind!r}")

    # ---- layout -------------------------------------------------------------------------
    @property
    def heave(self) -> bool:
        return self.kind == "auv"

    @property
    def state_names(self) -> tuple[str, ...]:
        return ("x", "y", "z", "psi", "u", "v", "w", "r") if self.heave else ("x", "y", "psi", "u", "v", "r")

    @property
    def input_names(self) -> tuple[str, ...]:
        return tuple(f"F{i}" for i in range(1, (7 if self.heave else 5)))

    @property
    def nx(self) -> int:
        return len(self.state_names)

    @property
    def nu(self) -> int:
        return len(self.input_names)

    @property
    def npos(self) -> int:
        """Number of position coordinates (x, y[, z])."""
        return 3 if self.heave else 2

    @property
    def pos_idx(self) -> list[int]:
        return list(range(self.npos))

    @property
    def yaw_idx(self) -> int:
        return self.npos

    @property
    def vel_idx(self) -> list[int]:
        """Indices of the body velocities (u, v[, w], r) in the state."""
        return list(range(self.npos + 1, self.nx))

    @property
    def nv(self) -> int:
        return len(self.vel_idx)

    @property
    def ndist(self) -> int:
        """Disturbance force components (world x, y[, z])."""
        return self.npos

    @property
    def gp_input_names(self) -> tuple[str, ...]:
        return tuple(self.state_names[i] for i in self.vel_idx) + self.input_names

    # ---- symbolic building blocks ----------------------------------------------------------
    def allocation_matrix(self) -> np.ndarray:
        """B (nv x nu): generalised body forces ``[Tu, Tv, (Tw,) Tr] = B F`` [N, N m]."""
        p = self.params
        s, c, d = math.sin(p.theta_T), math.cos(p.theta_T), p.d
        horiz = np.array([[s, s, -s, -s], [c, -c, c, -c], [d, -d, -d, d]])
        if not self.heave:
            return horiz
        B = np.zeros((4, 6))
        B[0, :4], B[1, :4], B[3, :4] = horiz
        B[2, 4:] = 1.0
        return B

    def _kinematics(self, x):
        psi = x[self.yaw_idx]
        nu = x[self.npos + 1 :]
        u, v = nu[0], nu[1]
        rows = [u * ca.cos(psi) - v * ca.sin(psi), u * ca.sin(psi) + v * ca.cos(psi)]
        if self.heave:
            rows.append(nu[2])
        rows.append(nu[-1])
        return ca.vertcat(*rows)

    def _nudot_nominal(self, nu, F):
        """Rigid-body-only dynamics (spec section 4)."""
        p = self.params
        T = ca.mtimes(ca.DM(self.allocation_matrix()), F)
        u, v, r = nu[0], nu[1], nu[-1]
        rows = [T[0] / p.m + v * r, T[1] / p.m - u * r]
        if self.heave:
            rows.append(T[2] / p.m)
        rows.append(T[-1] / p.Iz)
        return ca.vertcat(*rows)

    def _nudot_true(self, nu, F, d_body):
        """Plant with added mass, Coriolis, linear + quadratic damping, body-frame force d_body (spec section 3)."""
        p = self.params
        T = ca.mtimes(ca.DM(self.allocation_matrix()), F)
        u, v, r = nu[0], nu[1], nu[-1]
        rows = [
            (p.m22 * v * r - p.Xu * u - p.Xuu * ca.fabs(u) * u + T[0] + d_body[0]) / p.m11,
            (-p.m11 * u * r - p.Yv * v - p.Yvv * ca.fabs(v) * v + T[1] + d_body[1]) / p.m22,
        ]
        if self.heave:
            w = nu[2]
            rows.append((-p.Zw * w - p.Zww * ca.fabs(w) * w + T[2] + d_body[2]) / p.m33)
        rows.append(((p.m11 - p.m22) * u * v - p.Nr * r - p.Nrr * ca.fabs(r) * r + T[-1]) / p.m44)
        return ca.vertcat(*rows)

    def world_to_body(self, psi, d_world):
        """Rotate a world-frame force (x, y[, z]) into the body frame (yaw only) [choice, spec 3]."""
        rows = [
            ca.cos(psi) * d_world[0] + ca.sin(psi) * d_world[1],
            -ca.sin(psi) * d_world[0] + ca.cos(psi) * d_world[1],
        ]
        if self.heave:
            rows.append(d_world[2])
        return ca.vertcat(*rows)

    # ---- exported functions ----------------------------------------------------------------
    @cached_property
    def f_nominal(self) -> ca.Function:
        """xdot = f_nominal(x, F): kinematics + rigid-body dynamics."""
        x, F = ca.SX.sym("x", self.nx), ca.SX.sym("F", self.nu)
        nu = x[self.npos + 1 :]
        return ca.Function(
            "f_nominal", [x, F], [ca.vertcat(self._kinematics(x), self._nudot_nominal(nu, F))], ["x", "F"], ["xdot"]
        )

    @cached_property
    def f_plant(self) -> ca.Function:
        """xdot = f_plant(x, F, D, body): true plant; D is the disturbance force [N], world frame
        unless ``body`` = 1 (then already body frame)."""
        x, F = ca.SX.sym("x", self.nx), ca.SX.sym("F", self.nu)
        D, body = ca.SX.sym("D", self.ndist), ca.SX.sym("body")
        psi = x[self.yaw_idx]
        d_body = ca.if_else(body > 0.5, D, self.world_to_body(psi, D))
        nu = x[self.npos + 1 :]
        xdot = ca.vertcat(self._kinematics(x), self._nudot_true(nu, F, d_body))
        return ca.Function("f_plant", [x, F, D, body], [xdot], ["x", "F", "D", "body"], ["xdot"])

    @cached_property
    def f_oracle(self) -> ca.Function:
        """xdot = f_oracle(x, F): the exact plant without disturbance (diagnostic MPC model)."""
        x, F = ca.SX.sym("x", self.nx), ca.SX.sym("F", self.nu)
        return ca.Function("f_oracle", [x, F], [self.f_plant(x, F, ca.DM.zeros(self.ndist), 0)], ["x", "F"], ["xdot"])

    @cached_property
    def nudot_nominal(self) -> ca.Function:
        nu, F = ca.SX.sym("nu", self.nv), ca.SX.sym("F", self.nu)
        return ca.Function("nudot_nominal", [nu, F], [self._nudot_nominal(nu, F)], ["nu", "F"], ["nudot"])

    @cached_property
    def nudot_true(self) -> ca.Function:
        """Plant acceleration without disturbance (GP training targets come from this)."""
        nu, F = ca.SX.sym("nu", self.nv), ca.SX.sym("F", self.nu)
        return ca.Function(
            "nudot_true", [nu, F], [self._nudot_true(nu, F, ca.DM.zeros(self.ndist))], ["nu", "F"], ["nudot"]
        )

    def plant_step(self, substeps: int, dt: float) -> ca.Function:
        """x_next = plant_step(x, F, D, body): RK4 over ``dt`` [s] in ``substeps`` substeps, ZOH on F.

        ``D`` (ndist x 3*substeps) holds the disturbance [N] at each substep's RK4 stage times
        (start, middle, end), so a time-varying current is evaluated at every substep.
        """
        x, F = ca.SX.sym("x", self.nx), ca.SX.sym("F", self.nu)
        Dm, body = ca.SX.sym("D", self.ndist, 3 * substeps), ca.SX.sym("body")
        hs = dt / substeps
        f = self.f_plant
        xi = x
        for i in range(substeps):
            d0, dm, d1 = Dm[:, 3 * i], Dm[:, 3 * i + 1], Dm[:, 3 * i + 2]  # t, t + h/2, t + h
            k1 = f(xi, F, d0, body)
            k2 = f(xi + hs / 2 * k1, F, dm, body)
            k3 = f(xi + hs / 2 * k2, F, dm, body)
            k4 = f(xi + hs * k3, F, d1, body)
            xi = xi + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return ca.Function("plant_step", [x, F, Dm, body], [xi], ["x", "F", "D", "body"], ["x_next"])


def make_vehicle(kind: str, overrides: dict | None = None) -> Vehicle:
    """Vehicle preset ``kind`` ("auv" | "surface") with parameter ``overrides`` (names of VehicleParams)."""
    base = AUV_PARAMS if kind == "auv" else SURFACE_PARAMS
    return Vehicle(kind, dataclasses.replace(base, **(overrides or {})))
