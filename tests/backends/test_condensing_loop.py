"""DAQP's stage-loop condensing (numpy over the stage matrices, used above ``SX_MAX_N``) against the
straight-line SX condensing and against an independent sparse QP solver (ProxQP on the full QP; at N = 20 with soft
bounds Clarabel's tight solution is 5e-5 away from both, at a higher objective)."""

import dataclasses

import numpy as np
import pytest

import mpcbench.backends.qp.daqp as daqp_mod
from mpcbench.backends.qp import NATIVE, make_adapter
from mpcbench.ocp.nlp import OCP


def _qp(problem, N, w, seed=0):
    pb = dataclasses.replace(problem, horizon=N, velocity_slack=w)
    ocp = OCP(pb, "nominal")
    x0 = np.asarray(problem.initial_state, float)
    x0[ocp.vehicle.vel_idx[0]] = (1.6 if w else 0.95) * problem.velocity_limits[0]  # soft: unreachable bound
    p = ocp.pack(x0, ocp.reference_window(0.9, x0[ocp.vehicle.yaw_idx]))
    rng = np.random.default_rng(seed)
    z = np.clip(ocp.initial_guess(x0) + 0.1 * rng.standard_normal(ocp.nz), ocp.lbz, ocp.ubz)
    grad, g, Jg = ocp.linearization(z, p)
    b = ocp.bounded
    return (
        ocp,
        z,
        (
            np.asarray(grad).ravel(),
            np.asarray(Jg.nonzeros(), float),
            -np.asarray(g).ravel(),
            ocp.lbz[b] - z[b],
            ocp.ubz[b] - z[b],
        ),
    )


def _adapter(name, ocp, settings):
    return make_adapter(
        name, "native", ocp.H, ocp.Jg_rows, ocp.Jg_cols, ocp.ng, ocp.bounded, settings, structure=ocp.qp_structure
    )


@pytest.mark.parametrize("w", [0.0, 1e3])
def test_stage_loop_equals_sx_condensing(lemniscate, monkeypatch, w):
    ocp, _, args = _qp(lemniscate, 4, w)
    res = {}
    for limit in (100, 0):  # SX up to N = 100, then the loop for every N
        monkeypatch.setattr(daqp_mod, "SX_MAX_N", limit)
        ad = _adapter("daqp", ocp, NATIVE["daqp"].TIGHT)
        res[ad.condensing] = ad.solve(*args)
    sx, loop = res["sx"], res["stage-loop"]
    assert sx.status == loop.status == "optimal"
    np.testing.assert_allclose(loop.x, sx.x, atol=1e-11)
    np.testing.assert_allclose(loop.y, sx.y, atol=1e-9)


@pytest.mark.parametrize("w", [0.0, 1e3])
def test_stage_loop_at_a_long_horizon_matches_proxqp(lemniscate, w):
    """N = 20 (the SX condensing does not build there): primal and duals equal ProxQP's on the full QP."""
    ocp, z, args = _qp(lemniscate, 20, w, seed=2)
    ad = _adapter("daqp", ocp, NATIVE["daqp"].TIGHT)
    assert ad.condensing == "stage-loop" and ad.describe()["condensing"]["kind"] == "stage-loop"
    r = ad.solve(*args)
    ref = _adapter("proxqp", ocp, NATIVE["proxqp"].TIGHT).solve(*args)
    assert r.status == ref.status == "optimal"
    np.testing.assert_allclose(r.x, ref.x, atol=1e-8)
    np.testing.assert_allclose(r.y, ref.y, atol=1e-4 * (1 + np.max(np.abs(ref.y))))
    if w:  # the unreachable bound is softened, not reported infeasible
        assert np.max(ocp.slacks(z + r.x)) > 0.1
