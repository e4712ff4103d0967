"""The exported library benchmarked like any preset: a preset ``backend = "exported"`` naming a project of
`mpcbench export` runs in a bench cell through ctypes (timed like every cell), its cross-check compares it
with its Python twin (the deployment's preset and pinned model), and its cells are only those of the
configuration compiled into it. One export is built for the module."""

from __future__ import annotations

import shutil

import pytest

from mpcbench.errors import ProblemError


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """offline-gp-mpc / rti-daqp (the committed pinned model, M = its points) exported on lemniscate and built
    once: (deployment, project directory, manifest)."""
    if shutil.which("cc") is None or shutil.which("make") is None:
        pytest.skip("no cc/make")
    from test_export import gp_deployment

    from mpcbench.export.build import build
    from mpcbench.export.deployment import export_deployment

    tmp = tmp_path_factory.mktemp("exportbench")
    dep = gp_deployment(tmp)
    out = tmp / "proj"
    man = export_deployment(dep, out, "lemniscate")
    br = build(out)
    assert br.ok, br.output[-2000:]
    return dep, out, man


def _preset(d, project, name="exported-offline", text=None):
    d.mkdir(parents=True, exist_ok=True)
    f = d / f"{name}.toml"
    f.write_text(text or f'name = "{name}"\nbackend = "exported"\n[options]\nproject = "{project}"\n')
    return f


def _suite(tmp, man, solvers, extra=""):
    from mpcbench.harness.plan import suites

    f = tmp / "xb.toml"
    f.write_text(
        f'id = "xb"\nproblems = ["lemniscate"]\ncontrollers = ["offline-gp-mpc"]\nsolvers = {solvers!r}\n'
        f"support_sizes = [{man['support_size']}]\ngp_seeds = [0]\nrepeats = 1\n".replace("'", '"')
        + extra
    )
    return suites.load_suite(str(f), solvers_dir=[str(tmp / "solvers")])


def test_exported_preset_benches_like_a_preset_and_equals_the_python_row(exported, tmp_path):
    """A tiny suite: rti-daqp (Python-driven) beside the exported library (relative project path), both timed,
    cross-checked against IPOPT; the exported row's pos RMSE equals the Python row's to 1e-9 m, and its
    cross-check passes against its Python twin (the same closed loop, pos RMSE to 1e-9 m)."""
    import os

    from mpcbench.harness.run.executors import SerialExecutor
    from mpcbench.harness.run.runner import run_bench
    from mpcbench.harness.store.writer import Store

    _, out, man = exported
    _preset(tmp_path / "solvers", os.path.relpath(out, tmp_path / "solvers"))
    s = _suite(  # a 2 s run (a duration override keeps the exported cells: the library does not depend on it)
        tmp_path,
        man,
        ["rti-daqp", "exported-offline"],
        "timing = true\ncrosscheck = true\ncrosscheck_samples = 3\n[overrides]\nduration = [2.0]\n",
    )
    res = run_bench(s, tmp_path / "store", SerialExecutor(), echo=lambda *a, **k: None)
    assert res["crosschecks"] == 1
    rows = {r["solver"]: r for r in Store(tmp_path / "store").rows()}
    assert set(rows) == {"rti-daqp", "exported-offline"}
    py, cx = rows["rti-daqp"], rows["exported-offline"]
    assert py["run_status"] == cx["run_status"] == "done", (py["error"], cx["error"])
    assert cx["steps"] == py["steps"] == 40 and cx["failures"] == 0
    assert abs(cx["pos_rmse"] - py["pos_rmse"]) <= 1e-9 and cx["pos_rmse"] > 0
    assert cx["timed"] and cx["solve_time_ms_median"] > 0 and py["solve_time_ms_median"] > 0
    assert cx["compiled"] and cx["preset_hash"] != py["preset_hash"]
    xc = {r["preset"]: r for r in Store(tmp_path / "store").crosscheck_rows()}
    assert xc["exported-offline"]["verdict"] == "pass", xc["exported-offline"]["reason"]
    assert xc["rti-daqp"]["verdict"] == "pass"
    assert abs(xc["exported-offline"]["closed_loop_pos_rmse"] - xc["rti-daqp"]["closed_loop_pos_rmse"]) <= 1e-9
    # never a selection candidate (its preset pins no model): `select` chooses among the presets, saying so
    from mpcbench.harness.select.selection import select
    from mpcbench.harness.store.reader import load_store

    sel = select(load_store(tmp_path / "store"))
    assert [c.label for c in sel.candidates] == ['offline-gp-mpc / rti-daqp / M=15 / {"duration":2.0}']
    assert any(n.startswith("not candidates: exported-offline (exported libraries") for n in sel.notes)


def test_exported_cells_only_where_the_export_fits_the_rest_said(exported, tmp_path):
    """Another M, another GP seed or a horizon override: the exported preset is left out of those cells, each
    said in the notes; a duration override (the run's length) keeps it."""
    from mpcbench.harness.plan.expand import expand

    _, out, man = exported
    _preset(tmp_path / "solvers", out)
    M = man["support_size"]
    s = _suite(tmp_path, man, ["rti-daqp", "exported-offline"], "[overrides]\nduration = [1.0]\nhorizon = [5, 10]\n")
    s.support_sizes = [M, M + 1]
    s.gp_seeds = [0, 1]
    cells, notes, _ = expand(s)
    ex = [c for c in cells if c.preset == "exported-offline"]
    assert len(ex) == 1 and ex[0].support_size == M and ex[0].gp_seed == 0
    assert len([c for c in cells if c.preset == "rti-daqp"]) == 8
    text = "\n".join(notes)
    assert f"exported-offline left out at support_size = {M + 1}" in text
    assert "left out at gp_seed = 1" in text and "left out at horizon = 10" in text


def test_exported_preset_is_validated_on_load(exported, tmp_path):
    """Each mistake is one ProblemError line naming the file and the key; a project whose library is not built
    is unavailable, with the make command."""
    import json

    from mpcbench.backends import availability
    from mpcbench.backends.presets import load_preset

    _, out, _ = exported
    d = tmp_path / "solvers"
    for project, key, what in (
        (tmp_path / "nowhere", "options.project", "not a directory"),
        (tmp_path, "options.project", "no export.json"),
    ):
        with pytest.raises(ProblemError) as e:
            load_preset(_preset(d, project))
        msg = str(e.value)
        assert msg.startswith(str(d / "exported-offline.toml")) and key in msg and what in msg and "\n" not in msg
    with pytest.raises(ProblemError, match="name: expected a name starting with 'exported-'"):
        load_preset(
            _preset(d, out, name="mine", text=f'name = "mine"\nbackend = "exported"\n[options]\nproject = "{out}"\n')
        )
    with pytest.raises(ProblemError, match="options.project: expected"):
        load_preset(_preset(d, out, text='name = "exported-offline"\nbackend = "exported"\n'))
    with pytest.raises(ProblemError, match="native.tol: expected a known option"):
        load_preset(
            _preset(
                d,
                out,
                text=f'name = "exported-offline"\nbackend = "exported"\n[options]\nproject = "{out}"\n[native]\ntol = 1\n',
            )
        )
    old = tmp_path / "old"  # an export written before its manifest said what a cell needs
    old.mkdir()
    m = json.loads((out / "export.json").read_text())
    del m["horizon"]
    (old / "export.json").write_text(json.dumps(m))
    with pytest.raises(ProblemError, match="export it again"):
        load_preset(_preset(d, old))
    ok, why = availability(load_preset(_preset(d, out)))
    assert ok and why is None
    (old / "export.json").write_text((out / "export.json").read_text())
    ok, why = availability(load_preset(_preset(d, old)))
    assert not ok and "libmpcb.so is not built (make -C" in why


def test_exported_controller_refuses_another_configuration(exported, tmp_path):
    """Built for a cell it was not exported for (another controller or M), the controller says so in one line."""
    from mpcbench.backends.presets import load_preset
    from mpcbench.control.controllers import make_controller
    from mpcbench.errors import UserError
    from mpcbench.spec.catalog import get_problem

    _, out, man = exported
    p = load_preset(_preset(tmp_path / "solvers", out))
    pb = get_problem("lemniscate")
    with pytest.raises(
        UserError, match="expected an export of nominal-mpc on lemniscate, got controller = 'offline-gp-mpc'"
    ):
        make_controller(pb, "nominal-mpc", p)
    with pytest.raises(UserError, match="got support_size"):
        make_controller(pb, "offline-gp-mpc", p, man["support_size"] + 1)
    ctl = make_controller(pb, "offline-gp-mpc", p, man["support_size"])
    assert ctl.settings()["project"] == str(out.resolve()) and ctl.backend.compile_info()["compiled"]
    ctl.close()
