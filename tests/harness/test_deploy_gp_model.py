"""deployment.toml schema_version 2 pins the benchmarked GP model: `select` writes it as gp_model.json
with its SHA-256, `run --config` and `load_controller` use it without refitting, refuse a changed file
(one line, exit 2), refit only with ``gp_model.refit = true`` (saying so), and read a version 1 file."""

import json
import tomllib

import numpy as np
import pytest

from mpcbench import load_controller
from mpcbench.cli.main import main
from mpcbench.harness.store import schema
from mpcbench.harness.store import check as store_check
from mpcbench.harness.select.deployment_file import GP_MODEL_FILE
from mpcbench.model import gp_record
from storegen import real_store, short_problem


@pytest.fixture(scope="module")
def pinned(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("pin")
    pf = short_problem(tmp)
    st = real_store(
        tmp / "store",
        pf,
        [("offline-gp-mpc", "sqp-osqp", 20)],
        suite='id = "pin-test"\n[select]\ndeadline_ms = 10000.0\n',
    )
    assert main(["select", str(st)]) == 0
    row = store_check.read_table(st / schema.RUNS_CSV, schema.RUN_COLUMNS)[0]
    return pf, st, st / schema.DEPLOYMENT_TOML, row, tmp


def _no_fit(monkeypatch):
    from mpcbench.control import controllers
    from mpcbench.model import gp

    def boom(*a, **k):
        raise AssertionError("the deployment refitted the GP")

    monkeypatch.setattr(controllers, "fit_residual_model", boom)
    monkeypatch.setattr(gp, "fit_hyperparameters", boom)


def test_select_pins_the_benchmarked_model(pinned):
    pf, st, dep, row, tmp = pinned
    doc = tomllib.loads(dep.read_text())
    assert doc["schema_version"] == 3
    t = doc["gp_model"]
    side = st / GP_MODEL_FILE
    assert t["file"] == GP_MODEL_FILE and t["refit"] is False and t["seed"] == 0
    assert t["sha256"] == gp_record.file_sha256(side.read_bytes())
    run = json.loads((st / row["run_file"]).read_text())
    rec = json.loads(side.read_text())
    assert rec == run["gp_model"] and t["model_sha256"] == run["gp_model"]["sha256"]
    assert rec["format"] == gp_record.FORMAT and len(rec["training"]["X"]) == 100 and len(rec["support"]["X"]) == 20


def test_run_config_uses_the_pinned_model_without_refitting(pinned, monkeypatch, capsys):
    pf, st, dep, row, tmp = pinned
    _no_fit(monkeypatch)
    out = tmp / "rerun.json"
    assert main(["run", str(pf), "--config", str(dep), "--no-plot", "--json", str(out)]) == 0
    assert "note:" not in capsys.readouterr().out
    res = json.loads(out.read_text())
    stored = json.loads((st / row["run_file"]).read_text())["gp_model"]
    assert res["gp_model"]["sha256"] == stored["sha256"] and res["gp_model"]["fit"]["cache"] == "pinned"
    assert {k: v for k, v in res["gp_model"].items() if k != "fit"} == {k: v for k, v in stored.items() if k != "fit"}
    assert res["settings"]["controller"]["gp"]["model_source"] == "pinned"
    assert res["deployment"]["gp_refitted"] is False and stored["sha256"][:12] in res["deployment"]["gp_model"]
    for k in ("pos_rmse", "yaw_rmse"):
        assert res["metrics"][k] == pytest.approx(row[k], rel=1e-9, abs=1e-12)
    ctl = load_controller(dep, pf)  # the API: the same model
    assert ctl.controller.gp_info["model_sha256"] == stored["sha256"]


def test_changed_model_file_is_refused(pinned, tmp_path, capsys):
    pf, st, dep, row, tmp = pinned
    d = tmp_path / "dep"
    d.mkdir()
    (d / "deployment.toml").write_text(dep.read_text())
    text = (st / GP_MODEL_FILE).read_text()
    rec = json.loads(text)
    rec["alpha"][0][0] = float(np.nextafter(rec["alpha"][0][0], np.inf))  # one ulp of alpha
    (d / GP_MODEL_FILE).write_text(json.dumps(rec, sort_keys=True, indent=1) + "\n")
    assert main(["run", str(pf), "--config", str(d / "deployment.toml"), "--no-plot", "--out", str(d / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(d / GP_MODEL_FILE) in err and "sha256: expected" in err, err
    assert not (d / "o").exists()
    (d / GP_MODEL_FILE).unlink()  # missing file: one line too
    assert main(["run", str(pf), "--config", str(d / "deployment.toml"), "--no-plot"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "expected the pinned GP model file" in err
    # a bad [gp_model] table
    for body, msg in (
        (dep.read_text().replace('file = "gp_model.json"', 'file = "../x.json"'), "gp_model.file"),
        (dep.read_text().replace("refit = false", 'refit = "no"'), "gp_model.refit"),
        (dep.read_text().replace("schema_version = 3", "schema_version = 7"), "schema_version"),
        (dep.read_text().replace("schema_version = 3", "schema_version = 2"), "schema_version"),  # v2 has no [values]
    ):
        (d / "bad.toml").write_text(body)
        assert main(["run", str(pf), "--config", str(d / "bad.toml"), "--no-plot"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and msg in err, err


def test_refit_only_when_asked_and_version_1_files_migrate(pinned, tmp_path, capsys):
    pf, st, dep, row, tmp = pinned
    text = dep.read_text()
    refit = tmp_path / "refit.toml"
    refit.write_text(text.replace("refit = false", "refit = true"))
    assert main(["run", str(pf), "--config", str(refit), "--no-plot", "--json", str(tmp_path / "r.json")]) == 0
    assert (
        "note: " in capsys.readouterr().out
        and "gp_model.refit = true" in json.loads((tmp_path / "r.json").read_text())["deployment"]["gp_model"]
    )
    res = json.loads((tmp_path / "r.json").read_text())
    assert res["deployment"]["gp_refitted"] is True and res["gp_model"]["fit"]["cache"] in ("hit", "miss", "off")
    # schema_version 1 (no [gp_model]): read, the GP refitted, and said
    doc = tomllib.loads(text)
    del doc["gp_model"]
    for k in ("provenance", "selection", "conditions", "values"):  # what version 3 added
        del doc[k]
    doc["schema_version"] = 1
    import tomlkit

    v1 = tmp_path / "v1.toml"
    v1.write_text(tomlkit.dumps(doc))
    with pytest.warns(UserWarning, match="schema_version 1"):
        ctl = load_controller(v1, pf)
    # this machine's refit is the benchmarked model here (same machine, same code)
    assert ctl.controller.gp_info["model_sha256"] == json.loads((st / GP_MODEL_FILE).read_text())["sha256"]
    assert np.all(np.isfinite(ctl.step(0.0, np.asarray(ctl.problem.initial_state, float))))
