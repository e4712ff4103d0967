"""Vehicle dynamics against hand-derived values (spec sections 2-4)."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mpcbench.model.vehicle import AUV_PARAMS, make_vehicle, rk4

AUV = make_vehicle("auv")
S, C, D = math.sin(math.pi / 4), math.cos(math.pi / 4), 0.15


def tau(F, veh=AUV):
    return veh.allocation_matrix() @ np.asarray(F, float)


def test_allocation_pure_axes():
    np.testing.assert_allclose(tau([1, 1, -1, -1, 0, 0]), [4 * S, 0, 0, 0], atol=1e-15)
    np.testing.assert_allclose(tau([1, -1, 1, -1, 0, 0]), [0, 4 * C, 0, 0], atol=1e-15)
    np.testing.assert_allclose(tau([0, 0, 0, 0, 1, 1]), [0, 0, 2, 0], atol=1e-15)
    np.testing.assert_allclose(tau([1, -1, -1, 1, 0, 0]), [0, 0, 0, 4 * D], atol=1e-15)


def test_horizontal_rows_orthogonal():
    B = AUV.allocation_matrix()[[0, 1, 3], :4]
    G = B @ B.T
    np.testing.assert_allclose(G - np.diag(np.diag(G)), 0, atol=1e-15)


def test_surface_vehicle_is_same_abstraction():
    sv = make_vehicle("surface")
    assert (sv.nx, sv.nu, sv.state_names) == (6, 4, ("x", "y", "psi", "u", "v", "r"))
    np.testing.assert_allclose(sv.allocation_matrix(), AUV.allocation_matrix()[[0, 1, 3], :4])
    assert sv.params.m == pytest.approx(12.5) and sv.params.m11 == pytest.approx(9.9 * 12.5 / 7.3)


def test_coriolis_and_damping_vanish_at_rest():
    F = np.array([3.0, -1.0, 2.0, 0.5, 4.0, -2.0])
    nudot = np.asarray(AUV.nudot_true(np.zeros(4), F)).ravel()
    T = tau(F)
    p = AUV_PARAMS
    np.testing.assert_allclose(nudot, [T[0] / p.m11, T[1] / p.m22, T[2] / p.m33, T[3] / p.m44], rtol=1e-14)


def test_world_current_rotated_into_body():
    # at psi = pi/2 a world +x force acts along body -y
    x = np.zeros(8)
    x[3] = math.pi / 2
    xdot = np.asarray(AUV.f_plant(x, np.zeros(6), [10.0, 0, 0], 0)).ravel()
    np.testing.assert_allclose(xdot[4:], [0, -10.0 / AUV_PARAMS.m22, 0, 0], atol=1e-14)
    # body-frame option leaves it alone
    xdot_b = np.asarray(AUV.f_plant(x, np.zeros(6), [10.0, 0, 0], 1)).ravel()
    np.testing.assert_allclose(xdot_b[4:], [10.0 / AUV_PARAMS.m11, 0, 0, 0], atol=1e-14)


def test_steady_surge_speed_is_drag_balance_root():
    a = 5.0
    F = np.array([a, a, -a, -a, 0, 0])
    Tu = 4 * S * a
    p = AUV_PARAMS
    # Xu u + Xuu u^2 = Tu  (u > 0)
    u_star = (-p.Xu + math.sqrt(p.Xu**2 + 4 * p.Xuu * Tu)) / (2 * p.Xuu)
    step = AUV.plant_step(10, 0.05)
    x = np.zeros(8)
    for _ in range(600):  # 30 s, far past the time constant
        x = np.asarray(step(x, F, np.zeros((3, 30)), 0)).ravel()
    assert x[4] == pytest.approx(u_star, rel=1e-6)
    assert abs(x[5]) < 1e-12 and abs(x[7]) < 1e-12


def test_rk4_error_ratio_16():
    F = np.array([2.0, 1.0, -1.0, 0.5, 1.0, 0.3])
    x0 = np.array([0, 0, 0, 0.1, 0.5, 0.1, 0.0, 0.2])
    T = 2.0
    ref = solve_ivp(
        lambda t, x: np.asarray(AUV.f_nominal(x, F)).ravel(), (0, T), x0, rtol=1e-12, atol=1e-12, method="DOP853"
    ).y[:, -1]

    def integrate(h):
        x = x0.copy()
        for _ in range(int(round(T / h))):
            x = np.asarray(rk4(AUV.f_nominal, x, F, h)).ravel()
        return np.max(np.abs(x - ref))

    e1, e2 = integrate(0.1), integrate(0.05)
    assert 13 < e1 / e2 < 19


def test_plant_substeps_converge_to_fine_solution():
    F = np.array([20.0, 10.0, -5.0, 5.0, 10.0, 10.0])
    x0 = np.array([0, 0, 0, 0, 0.5, 0.2, 0.1, 0.3])
    ref = solve_ivp(
        lambda t, x: np.asarray(AUV.f_plant(x, F, [40 * math.sin(t), 0, 0], 0)).ravel(),
        (0, 0.05),
        x0,
        rtol=1e-12,
        atol=1e-12,
        method="DOP853",
    ).y[:, -1]
    from mpcbench.spec.references import build_disturbance
    import casadi as ca

    t = ca.SX.sym("t")
    dist = build_disturbance("expression", "world", [40 * ca.sin(t), 0 * t, 0 * t], t)
    x = np.asarray(AUV.plant_step(10, 0.05)(x0, F, dist.plant_samples(0.0, 0.05, 10), 0)).ravel()
    np.testing.assert_allclose(x, ref, atol=1e-9)
