"""One contract for every preset `mpcbench solvers` lists and every generated ``sqp-qpsolvers-*``.

Each preset: its settings are JSON, its status is one of the seven, a solve on a recorded
step (a real parameter vector and warm start from a short IPOPT closed loop) passes the
independent residual check of ``crosscheck`` (`OCP.residuals`: RK4 defects and bounds
recomputed from the returned trajectory), and with its packages blocked it is unavailable
with a reason that names the pip install.
"""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

from mpcbench.backends import BACKENDS, availability, make_backend
from mpcbench.backends.base import STATUSES
from mpcbench.backends.presets import all_preset_names, get_preset
from mpcbench.spec.catalog import get_problem
from mpcbench.control.crosscheck import CrossTolerance, is_rti, record_reference

PRESETS = all_preset_names(include_generated=True)
# the acados variants run the same backend code as acados-rti / acados-sqp, each with its own build
# (~17 s of code generation and C compilation, cold): they are run by tests/backends/test_acados_variants.py
# (a closed loop each, against rti-daqp / acados-sqp) and cross-checked by the speed suite
ACADOS_BASE = ("acados-rti", "acados-sqp")
RUN_PRESETS = [n for n in PRESETS if not n.startswith("acados-") or n in ACADOS_BASE]
TOL = CrossTolerance()


@pytest.fixture(scope="module")
def recorded():
    """Last two steps of a 0.6 s IPOPT closed loop on lemniscate: (ocp, p, warm start)."""
    pb = get_problem("lemniscate").replace(duration=0.6)
    ctl, _, steps = record_reference(pb, "nominal-mpc", None, get_preset("ipopt"), samples=pb.steps)
    (_, _, previous), (k, p, _) = steps[-2], steps[-1]
    assert k == pb.steps - 1
    ocp = ctl.ocp
    return ocp, p, ocp.shift(previous.iterate, p[ocp.layout["x0"]])


def test_every_listed_preset_and_every_generated_one_is_covered():
    assert {"ipopt", "sqp-osqp", "rti-proxqp", "cvxpy-clarabel"} <= set(PRESETS)
    try:
        import qpsolvers
    except ImportError:
        return
    assert {f"sqp-qpsolvers-{s}" for s in qpsolvers.available_solvers} <= set(PRESETS)


def test_every_status_table_maps_into_the_seven():
    from mpcbench.backends import cvxpy_qp, fatrop, ipopt, qp

    tables = {
        "ipopt": ipopt.NATIVE_STATUS,
        "cvxpy": cvxpy_qp.CVXPY_STATUS,
        "qpsolvers": qp.qpsolvers.STATUS,
        "fatrop": fatrop.NATIVE_STATUS,
    }
    assert set(fatrop.FLAGS) < set(fatrop.NATIVE_STATUS)  # every FATROP return flag has a status
    tables.update({name: module.STATUS for name, module in qp.NATIVE.items()})
    for name, table in tables.items():
        assert table and set(table.values()) <= set(STATUSES), name


@pytest.mark.parametrize("name", RUN_PRESETS)
def test_preset_contract(name, recorded):
    ocp, p, guess = recorded
    preset = get_preset(name)
    ok, why = availability(preset)
    if not ok:
        pytest.skip(why)
    backend = make_backend(ocp, preset)
    json.dumps(backend.settings())  # raises on anything that is not plain data
    sol = backend.solve(p, guess)
    assert sol.status in STATUSES
    assert sol.usable, (name, sol.status, sol.native_status, sol.info)
    res = ocp.residuals(sol.iterate.z, p)
    assert res["bounds"] <= TOL.bounds, (name, res)
    if not is_rti(preset):
        assert res["dynamics"] <= TOL.dynamics, (name, res)
        return
    # RTI takes one Gauss-Newton step by design: its RK4 defect shrinks but does not vanish; the
    # step must satisfy the *linearised* defects g(z0) + Jg(z0) dz = 0, Jg dz by a central
    # difference of the shared constraints along dz (independent of the QP solver and of CasADi's Jg)
    before = ocp.residuals(guess.z, p)["dynamics"]
    assert res["dynamics"] < 0.1 * before, (name, res, before)
    dz, h = sol.iterate.z - guess.z, 1e-4
    jg_dz = (
        np.asarray(ocp.constraints(guess.z + h * dz, p)).ravel()
        - np.asarray(ocp.constraints(guess.z - h * dz, p)).ravel()
    ) / (2 * h)
    linearised = np.asarray(ocp.constraints(guess.z, p)).ravel() + jg_dz
    assert np.max(np.abs(linearised)) <= TOL.dynamics, (name, np.max(np.abs(linearised)))


@pytest.mark.parametrize("name", PRESETS)
def test_preset_unavailable_without_its_packages_names_the_install(name, monkeypatch, tmp_path):
    preset = get_preset(name)
    required = BACKENDS[preset.backend].requires(preset)
    if preset.backend == "acados":  # a peer in its own venv: missing = no peer venv there
        monkeypatch.setenv("MPCBENCH_PEERS_DIR", str(tmp_path))
        ok, why = availability(preset)
        assert not ok and "mpcbench peers install acados" in why, (name, why)
        return
    assert required, name
    for module, _ in required:
        monkeypatch.setitem(sys.modules, module, None)  # import blocked, as if not installed
    ok, why = availability(preset)
    assert not ok and "pip install" in why, (name, why)
    assert any(pip in why for _, pip in required), (name, why)


def test_every_registered_qp_adapter_complies_with_the_contract():
    """The registry lists adapter classes; each carries the whole contract (`check_contract`)."""
    from mpcbench.backends import qp
    from mpcbench.backends.qp.base import QpAdapter, check_contract

    assert list(qp.NATIVE) == [cls.NAME for cls in qp.REGISTRY] and len(set(qp.NATIVE)) == len(qp.REGISTRY)
    for cls in qp.REGISTRY:
        assert check_contract(cls) == [], cls
    with pytest.raises(TypeError):  # abstract: solve is required
        QpAdapter(np.eye(1), [0], [0], 1, [])

    class Incomplete(QpAdapter):
        NAME = "incomplete"
        STATUS = {"ok": "fine"}

    found = check_contract(Incomplete)
    assert any("abstract methods" in f for f in found) and any("IMPORT" in f for f in found)
    assert any("maps to ['fine']" in f for f in found)


def test_a_new_qp_solver_is_one_class_and_one_registry_line(monkeypatch, recorded):
    """A QP solver added as one class and one registry entry: listed, available, checked, run by a preset.

    The added adapter delegates to OSQP's adapter under another name; nothing else is edited."""
    from mpcbench.backends import qp
    from mpcbench.backends.qp import osqp
    from mpcbench.backends.qp.base import QpAdapter, check_contract

    class Dummy(QpAdapter):
        NAME, IMPORT, PIP = "dummy", "osqp", "osqp"
        DEFAULTS, TIGHT, STATUS = osqp.Adapter.DEFAULTS, osqp.Adapter.TIGHT, osqp.Adapter.STATUS
        closed = 0

        def __init__(self, H, rows, cols, n_eq, bounded, settings=None, structure=None):
            super().__init__(H, rows, cols, n_eq, bounded, settings, structure)
            self.inner = osqp.Adapter(H, rows, cols, n_eq, bounded, settings)

        def solve(self, q, Aeq_values, beq, lb, ub, warm=None):
            return self.inner.solve(q, Aeq_values, beq, lb, ub, warm)

        def last_qp(self):
            return self.inner.last_qp()

        def close(self):
            Dummy.closed += 1

    assert check_contract(Dummy) == []
    monkeypatch.setattr(qp, "REGISTRY", (*qp.REGISTRY, Dummy))
    monkeypatch.setitem(qp.NATIVE, Dummy.NAME, Dummy)
    assert qp.available("dummy", "native") == (True, None)
    assert qp.requires("dummy", "native") == (("osqp", "osqp"),)
    assert "dummy" in [label for label, *_ in qp.agreement_solvers()[0]]
    from mpcbench.backends.base import SolverPreset

    preset = SolverPreset("sqp-dummy", "sqp", options={"qp_solver": "dummy", "route": "native"})
    assert BACKENDS["sqp"].preset_problems(preset) == []
    ocp, p, guess = recorded
    backend = make_backend(ocp, preset)
    sol = backend.solve(p, guess)
    assert sol.usable and backend.settings()["qp"]["qp_solver"] == "dummy"
    assert set(backend.adapter.last_qp()) == {"P", "q", "A", "l", "u"}
    backend.close()
    assert Dummy.closed == 1


def test_a_registered_qp_solver_is_versioned_in_machine_json_and_the_config_hash(monkeypatch):
    """The versions a store records derive from the registry's install names: a fake QP solver added to
    `qp.REGISTRY` (nothing else edited) appears in `package_versions`, ``machine.json`` and the config
    hash; without it the package set is the ten packages stores recorded before (so hashes are kept)."""
    from types import SimpleNamespace

    from mpcbench.backends import qp
    from mpcbench.backends.qp import osqp
    from mpcbench.harness.plan.expand import config_hash
    from mpcbench.harness.store.provenance import machine_record, package_versions, version_packages

    before = package_versions()
    assert set(before) == {
        "mpcbench",
        "casadi",
        "numpy",
        "scipy",
        "osqp",
        "proxsuite",
        "clarabel",
        "qpsolvers",
        "daqp",
        "cvxpy",
    }

    class Fake(osqp.Adapter):
        NAME, IMPORT, PIP = "fakeqp", "fakeqp", "fakeqp-dist-not-installed"

    monkeypatch.setattr(qp, "REGISTRY", (*qp.REGISTRY, Fake))
    assert version_packages()[-3:] == ("fakeqp-dist-not-installed", "qpsolvers", "cvxpy")
    after = package_versions()
    assert after == {**before, "fakeqp-dist-not-installed": None}
    suite = SimpleNamespace(cores=1)
    assert machine_record(suite, after, (None, None))["versions"]["fakeqp-dist-not-installed"] is None
    spec = {"controller": "pid", "support_size": None, "gp_seed": 0, "noise_seed": 0, "overrides": {}}
    assert config_hash({}, None, spec, after) != config_hash({}, None, spec, before)
