"""Cascade PID baseline [choice, spec section 7a].

Position loop (P, world frame, reference velocity fed forward) -> world velocity command,
rotated into the body frame; yaw loop (P on the wrapped error, yaw-rate feed-forward);
velocity loop (PI, conditional integration against wind-up) -> surge/sway/(heave)/yaw generalised forces; thrusts by the
pseudo-inverse of the allocation matrix, saturated at the thrust limit.
"""

from __future__ import annotations

import numpy as np

from mpcbench.spec.problem import PidGains, Problem, default_pid
from mpcbench.spec.references import wrap_angle


class PidController:
    """Cascade PID; ``gains`` default to the problem's [pid] table, else `default_pid`."""

    name = "pid"
    solver = None

    def __init__(self, problem: Problem, gains: PidGains | None = None):
        self.problem = problem
        self.gains = gains or problem.pid or default_pid(problem.vehicle)
        veh = problem.vehicle
        self.Binv = np.linalg.pinv(veh.allocation_matrix())
        self.kp, self.kv, self.ki = (np.asarray(g, float) for g in (self.gains.kp, self.gains.kv, self.gains.ki))
        self.reset()

    def reset(self):
        """Back to the state right after construction: velocity-loop integrators at zero."""
        self.integral = np.zeros(self.problem.vehicle.nv)

    def snapshot(self):
        """The integrators before a step (real-time emulation: a late result dropped goes back to them)."""
        return self.integral.copy()

    def restore(self, snap) -> None:
        self.integral = snap.copy()

    def settings(self) -> dict:
        return {"kp": self.kp.tolist(), "kv": self.kv.tolist(), "ki": self.ki.tolist()}

    def step(self, k: int, t: float, x: np.ndarray):
        """Thrusts [N] (nu,) for measured state x at time t [s]."""
        pb = self.problem
        veh = pb.vehicle
        npos, yi = veh.npos, veh.yaw_idx
        ref = pb.reference.at(t)[0]
        psi, psi_r = x[yi], ref[yi]
        # reference body velocities -> world for the feed-forward
        ur, vr = ref[yi + 1], ref[yi + 2]
        c, s = np.cos(psi_r), np.sin(psi_r)
        v_world = np.array([c * ur - s * vr, s * ur + c * vr] + ([ref[yi + 3]] if veh.heave else []))
        e_pos = ref[:npos] - x[:npos]
        cmd_world = v_world + self.kp[:npos] * e_pos
        c, s = np.cos(psi), np.sin(psi)
        cmd = [c * cmd_world[0] + s * cmd_world[1], -s * cmd_world[0] + c * cmd_world[1]]
        if veh.heave:
            cmd.append(cmd_world[2])
        cmd.append(ref[-1] + self.kp[npos] * wrap_angle(psi_r - psi))
        cmd = np.clip(np.array(cmd), -np.asarray(pb.velocity_limits), np.asarray(pb.velocity_limits))
        e_vel = cmd - x[veh.vel_idx]
        trial = self.integral + e_vel * pb.dt
        F = self.Binv @ (self.kv * e_vel + self.ki * trial)
        if np.max(np.abs(F)) <= pb.thrust_limit:  # conditional integration: no wind-up while saturated
            self.integral = trial
        else:
            F = self.Binv @ (self.kv * e_vel + self.ki * self.integral)
        return np.clip(F, -pb.thrust_limit, pb.thrust_limit), {"status": "ok"}
