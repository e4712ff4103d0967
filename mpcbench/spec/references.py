"""References and disturbances as CasADi functions of time (spec sections 8 and 10).

A reference is a set of scalar expressions of ``t`` [s]: positions (x, y[, z]) [m] and yaw
psi [rad], and body velocities (u, v[, w], r) [m/s, rad/s]. Velocities not given are
derived exactly: CasADi differentiates the world positions and yaw, and the world velocity
is rotated into the body frame. Families (circle, l-shape, lemniscate) are formulas of
this module; users give their own with ``kind = "expression"``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from mpcbench.model.vehicle import Vehicle

OMEGA = math.pi / 5  # [rad/s] the paper's angular rate of every simulated reference


def derive_velocities(vehicle: Vehicle, t: ca.SX, pos: list, psi) -> dict:
    """Body velocities from the world path: u, v by rotating (xdot, ydot) by -psi, w = zdot, r = psidot."""
    xd, yd = ca.jacobian(pos[0], t), ca.jacobian(pos[1], t)
    out = {
        "u": ca.cos(psi) * xd + ca.sin(psi) * yd,
        "v": -ca.sin(psi) * xd + ca.cos(psi) * yd,
        "r": ca.jacobian(psi, t),
    }
    if vehicle.heave:
        out["w"] = ca.jacobian(pos[2], t)
    return out


@dataclass(frozen=True)
class Reference:
    """Reference trajectory; ``fun(t) -> x_ref`` (nx,) in the vehicle's state order."""

    kind: str
    fun: ca.Function
    exprs: dict  # name -> SX expression of the symbol ``t`` (for tests and reports)
    spec: dict = field(default_factory=dict, compare=False)  # the [reference] table, defaults filled in

    def window(self, t0: float, N: int, dt: float) -> np.ndarray:
        """(N+1, nx) reference at t0, t0 + dt, ..., t0 + N dt."""
        ts = t0 + dt * np.arange(N + 1)
        return np.asarray(self._mapped(N + 1)(ts.reshape(1, -1))).T

    def at(self, ts) -> np.ndarray:
        ts = np.atleast_1d(np.asarray(ts, float))
        return np.asarray(self._mapped(len(ts))(ts.reshape(1, -1))).T

    def _mapped(self, n: int) -> ca.Function:
        cache = self.__dict__.setdefault("_map_cache", {})
        if n not in cache:
            cache[n] = self.fun.map(n)
        return cache[n]


def build_reference(vehicle: Vehicle, kind: str, exprs_of_t, t: ca.SX, spec: dict | None = None) -> Reference:
    """Assemble a Reference from position/yaw expressions; missing velocities are derived.
    ``spec`` is the resolved [reference] table it came from (kept for the run record)."""
    e = dict(exprs_of_t)
    pos_names = ["x", "y", "z"][: vehicle.npos]
    derived = derive_velocities(vehicle, t, [e[n] for n in pos_names], e["psi"])
    for name in vehicle.state_names[vehicle.npos + 1 :]:
        if e.get(name) is None:
            e[name] = derived[name]
    x = ca.vertcat(*[e[n] for n in vehicle.state_names])
    return Reference(kind, ca.Function("x_ref", [t], [x], ["t"], ["x_ref"]), e, dict(spec or {"kind": kind}))


# ---- families ---------------------------------------------------------------------------------
def circle(t, radius: float = 2.0, omega: float = OMEGA, climb_rate: float = 0.25) -> dict:
    """Helix: x = R sin(wt), y = R - R cos(wt), z = vz t, psi = wt; u = wR, v = 0, w = vz, r = w."""
    return {
        "x": radius * ca.sin(omega * t),
        "y": radius - radius * ca.cos(omega * t),
        "z": climb_rate * t,
        "psi": omega * t,
        "u": omega * radius + 0 * t,
        "v": 0 * t,
        "w": climb_rate + 0 * t,
        "r": omega + 0 * t,
    }


def l_shape(t, speed: float = 1.5, turn_time: float = 5.0, climb_rates=(0.25, 0.75)) -> dict:
    """Straight along x, then (t >= turn_time) along y with yaw pi/2; climb rate changes at the turn."""
    c0, c1 = climb_rates
    before = t < turn_time
    xe = speed * turn_time
    return {
        "x": ca.if_else(before, speed * t, xe),
        "y": ca.if_else(before, 0, speed * (t - turn_time)),
        "z": ca.if_else(before, c0 * t, c1 * t - (c1 - c0) * turn_time),
        "psi": ca.if_else(before, 0, math.pi / 2),
        "u": speed + 0 * t,
        "v": 0 * t,
        "w": ca.if_else(before, c0, c1),
        "r": 0 * t,
    }


def lemniscate(
    t,
    omega: float = OMEGA,
    x_amplitude: float = 1.5,
    x_offset: float = -1.5,
    depth: str = "sine",
    depth_amplitude: float = 0.5,
    depth_rate: float = 0.5,
    depth_offset: float = 0.0,
) -> dict:
    """Figure-eight: x = A cos(wt) + x_offset, y = cos(wt) sin(wt), psi = 0; z = a sin(wt) ("sine")
    or z = rate t + offset ("ramp"). Velocities as the paper gives them (psi = 0: body = world)."""
    wt = omega * t
    out = {
        "x": x_amplitude * ca.cos(wt) + x_offset,
        "y": ca.cos(wt) * ca.sin(wt),
        "psi": 0 * t,
        "u": -x_amplitude * omega * ca.sin(wt),
        "v": omega * (ca.cos(wt) ** 2 - ca.sin(wt) ** 2),
        "r": 0 * t,
    }
    if depth == "sine":
        out["z"], out["w"] = depth_amplitude * ca.sin(wt) + depth_offset, depth_amplitude * omega * ca.cos(wt)
    else:
        out["z"], out["w"] = depth_rate * t + depth_offset, depth_rate + 0 * t
    return out


FAMILIES = {"circle": circle, "l-shape": l_shape, "lemniscate": lemniscate}
FAMILY_PARAMS = {  # key -> (type, default) accepted in [reference] for each family
    "circle": {"radius": (float, 2.0), "omega": (float, OMEGA), "climb_rate": (float, 0.25)},
    "l-shape": {"speed": (float, 1.5), "turn_time": (float, 5.0), "climb_rates": (list, [0.25, 0.75])},
    "lemniscate": {
        "omega": (float, OMEGA),
        "x_amplitude": (float, 1.5),
        "x_offset": (float, -1.5),
        "depth": (str, "sine"),
        "depth_amplitude": (float, 0.5),
        "depth_rate": (float, 0.5),
        "depth_offset": (float, 0.0),
    },
}


# ---- disturbances -------------------------------------------------------------------------------
@dataclass(frozen=True)
class Disturbance:
    """External force D(t) [N] on (x, y[, z]); ``frame`` "world" (rotated into the body frame by the
    plant, [choice] spec section 3) or "body"."""

    kind: str
    frame: str
    fun: ca.Function  # t -> D (ndist,)
    spec: dict = field(default_factory=dict, compare=False)  # the [disturbance] table, defaults filled in

    @property
    def body(self) -> float:
        return 1.0 if self.frame == "body" else 0.0

    def plant_samples(self, t0: float, dt: float, substeps: int) -> np.ndarray:
        """(ndist, 3*substeps): D at the start, middle and end of each plant substep from t0."""
        hs = dt / substeps
        ts = np.array([[t0 + i * hs, t0 + (i + 0.5) * hs, t0 + (i + 1) * hs] for i in range(substeps)]).ravel()
        cache = self.__dict__.setdefault("_map_cache", {})
        if len(ts) not in cache:
            cache[len(ts)] = self.fun.map(len(ts))
        return np.asarray(cache[len(ts)](ts.reshape(1, -1)))


def build_disturbance(kind: str, frame: str, components: list, t: ca.SX, spec: dict | None = None) -> Disturbance:
    """D(t) from one expression per axis; ``spec`` is the resolved [disturbance] table (for the record)."""
    return Disturbance(
        kind,
        frame,
        ca.Function("D", [t], [ca.vertcat(*components)], ["t"], ["D"]),
        dict(spec or {"kind": kind, "frame": frame}),
    )


def wrap_angle(a):
    """Wrap to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def shift_yaw_window(x_ref: np.ndarray, psi_measured: float, yaw_idx: int) -> np.ndarray:
    """[choice] shift the whole yaw reference by the multiple of 2 pi that brings its first value
    nearest the measured yaw (spec section 6), so the quadratic cost stays smooth."""
    k = round((float(psi_measured) - float(x_ref[0, yaw_idx])) / (2 * np.pi))  # half to even, as np.round
    if k == 0:
        return x_ref
    out = x_ref.copy()
    out[:, yaw_idx] += 2 * np.pi * k
    return out
