"""Vehicle logs as GP training data (docs/logs.md): eq. 32 from logs against the exact residual, the
noise it carries, fit-gp's hold-out check, [gp] data through run / bench / load_controller, and
every malformed-log class refused with one line (exit 2) before anything is written."""

import csv
import hashlib
import io
import itertools
import json
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from mpcbench.cli.main import main
from mpcbench.errors import ProblemError
from mpcbench.control.record import record
from mpcbench.spec import logs
from mpcbench.model.residual import residual_targets
from mpcbench.model.vehicle import make_vehicle, rk4
from mpcbench.spec.catalog import get_problem
from mpcbench.spec.problem import load_problem, problem_record

LEM = """id = "{id}"
duration = {duration}
[reference]
kind = "lemniscate"
omega = 0.6283185307179586
x_amplitude = 1.5
x_offset = -1.5
depth = "sine"
depth_amplitude = 0.5
"""
GP = """[gp]
data = [{data}]
n_samples = {n}
support_size = {M}
online_offline = 6
online_window = 3
restarts = 0
"""


def _clean_log(dt=0.05, duration=10.0, excite=5.0, seed=1):
    """A noise-free PID log of lemniscate (true states = measurements), as LogArrays, and the problem."""
    pb = get_problem("lemniscate").replace(dt=dt, duration=duration, noise_std=(0.0,) * 8)
    text, run, _ = record(pb, "pid", None, excite, seed)
    arr = logs.parse_log(text, "<clean>", "auv", pb.vehicle.state_names, pb.vehicle.input_names, dt, pb.thrust_limit)
    return pb, arr, run


def test_noise_free_log_residuals_equal_the_exact_residual_to_first_order_in_dt():
    """eq. 32 on exact states is the mean of the true residual over the step: Delta(nu_k, F_k) + O(dt).
    Each halving of dt must at least halve the RMS error (ratio 2 +- 0.4 at the finest), and at dt = 12.5 ms it is below 6 %
    of the residual's RMS (at the problem's 50 ms it is ~20 %: the step average, docs/logs.md)."""
    errs, scale = [], None
    for dt in (0.05, 0.025, 0.0125):
        pb, arr, run = _clean_log(dt=dt, excite=0.0)
        np.testing.assert_allclose(
            arr.X, run.X[:-1], rtol=1e-8, atol=1e-8
        )  # noise-free: the log is the truth (9 digits)
        Z, A = logs.residuals(pb.vehicle, arr)
        exact = residual_targets(pb.vehicle, Z)
        errs.append(np.sqrt(np.mean((A - exact) ** 2, axis=0)))
        scale = np.sqrt(np.mean(exact**2, axis=0))
    ratios = [e0 / e1 for e0, e1 in itertools.pairwise(errs)]
    assert all(np.all(r > 1.6) for r in ratios), ratios  # at least first order at every halving
    assert np.all(np.abs(ratios[-1] - 2) < 0.4), ratios  # and first order once asymptotic (the
    #                                                                  stiff yaw rate is not yet at 50 ms)
    assert np.all(errs[-1] < 0.06 * scale), (errs[-1], scale)


def test_noisy_log_residual_error_matches_the_propagated_noise():
    """y = x + n: the eq. 32 error is (n^v_{k+1} - J_k n_k) / h, J_k = d(velocity part of the RK4 step)/dx;
    its per-output std over 10 fixed-seed noise draws matches the linearised prediction within 6 %."""
    pb, arr, _ = _clean_log()
    veh = pb.vehicle
    vi = veh.vel_idx
    sigma = np.array([0.005] * 4 + [0.02] * 4)
    _, A0 = logs.residuals(veh, arr)
    x, u = ca.SX.sym("x", 8), ca.SX.sym("u", 6)
    jac = ca.Function("J", [x, u], [ca.jacobian(rk4(veh.f_nominal, x, u, pb.dt)[vi], x)])
    h = np.diff(arr.t)
    pred = np.zeros((len(h), len(vi)))
    for k in range(len(h)):
        J = np.asarray(jac(arr.X[k], arr.F[k]))
        pred[k] = (sigma[vi] ** 2 + (J**2) @ sigma**2) / h[k] ** 2
    rng = np.random.default_rng(20)
    errs = []
    for _ in range(10):
        noisy = logs.LogArrays(arr.t, arr.X + sigma * rng.standard_normal(arr.X.shape), arr.F, ())
        errs.append(logs.residuals(veh, noisy)[1] - A0)
    emp = np.std(np.vstack(errs), axis=0)
    want = np.sqrt(np.mean(pred, axis=0))
    np.testing.assert_allclose(emp, want, rtol=0.06)


# ---- fit-gp on a plant with a known added residual --------------------------------------------------
def _known(nu, F):
    """The added residual [m/s^2, rad/s^2]: smooth in (nu, F), of the size of the real one."""
    u, v, w, r = nu
    return np.array(
        [-6.0 * u * abs(u) - 2.0 * u + 0.05 * F[0], -5.0 * v, -4.0 * w * abs(w) - 2.0 * w, -4.0 * r + 2.0 * u * v]
    )


def _synthetic_log(path, n=300, dt=0.05, flip_after=None, seed=0):
    """Nominal AUV + `_known` (removed from row ``flip_after`` on), random thrusts, sensor noise (2 mm,
    0.005 m/s: the eq. 32 noise, ~0.15 m/s^2, stays well below the residual)."""
    veh = make_vehicle("auv")
    rng = np.random.default_rng(seed)
    x = np.zeros(8)
    X, F = [], []
    f_nom = veh.f_nominal
    Fk = np.zeros(6)
    for k in range(n):
        Fk = np.clip(0.8 * Fk + 4.0 * rng.standard_normal(6), -20, 20)  # correlated excitation [N]
        X.append(x.copy())
        F.append(Fk.copy())
        sgn = 0.0 if flip_after is not None and k >= flip_after else 1.0

        def f(xx, uu, sgn=sgn):
            xd = np.asarray(f_nom(xx, uu)).ravel()
            xd[4:] += sgn * _known(xx[4:], uu)
            return xd

        x = rk4(f, x, Fk, dt, 10)
    Y = np.array(X) + np.array([0.002] * 4 + [0.005] * 4) * rng.standard_normal((n, 8))
    path.write_text(logs.log_text(veh, dt * np.arange(n), Y, np.array(F)))


def _problem_dir(tmp_path, name="known", data=("logs/a.csv",), duration=1.0, extra="", n=30, M=8):
    (tmp_path / "logs").mkdir(exist_ok=True)
    p = tmp_path / f"{name}.toml"
    p.write_text(
        LEM.format(id=name, duration=duration) + extra + GP.format(data=", ".join(f'"{d}"' for d in data), n=n, M=M)
    )
    return p


def test_fit_gp_recovers_a_known_added_residual_on_hold_out(tmp_path, capsys):
    prob = _problem_dir(tmp_path, n=60, M=20)
    _synthetic_log(tmp_path / "logs" / "a.csv")
    out = tmp_path / "fit"
    assert main(["fit-gp", str(prob), "--out", str(out)]) == 0, capsys.readouterr()
    rep = json.loads((out / "known_fit-gp.json").read_text())
    assert (out / "known_fit-gp.png").stat().st_size > 10_000
    assert rep["n_train"] == 60 and rep["support_size"] == 20 and rep["holdout"] == 60 and rep["passed"]
    for o in rep["outputs"]:  # stated margin: the support-set GP at least 40 % below no correction
        assert o["rmse_gp_support"] < 0.6 * o["rmse_no_correction"], o
    assert len(rep["coverage"]) == 10 and all(0 < c <= 1 for c in rep["coverage"])
    printed = capsys.readouterr().out
    assert "hold-out" in printed and "coverage" in printed and "d_min" in printed
    assert "read from the GP fit cache" not in printed  # the session's own cache: fitted (or said so) first
    # the same samples again: the fit is read from the cache, and the output says so (issue 30 point 9);
    # the first fit's files are the user's: refused without --force (exit 2, nothing written)
    before = (out / "known_fit-gp.json").read_bytes()
    assert main(["fit-gp", str(prob), "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err and (out / "known_fit-gp.json").read_bytes() == before
    assert main(["fit-gp", str(prob), "--out", str(out), "--force"]) == 0
    again = capsys.readouterr().out
    assert "fit read from the GP fit cache in" in again
    assert json.loads((out / "known_fit-gp.json").read_text())["fit_cache"] == "hit"


def test_fit_gp_exit_1_when_the_gp_does_not_beat_no_correction(tmp_path, capsys):
    """The plant's residual vanishes in the held-out last 20 %: the GP's learnt correction must be worse than none."""
    prob = _problem_dir(tmp_path, n=60, M=20)
    _synthetic_log(tmp_path / "logs" / "a.csv", flip_after=240)
    assert main(["fit-gp", str(prob), "--out", str(tmp_path / "fit")]) == 1
    assert "does not beat no correction" in capsys.readouterr().out
    assert not json.loads((tmp_path / "fit" / "known_fit-gp.json").read_text())["passed"]


# ---- [gp] data through run, bench and load_controller ------------------------------------------------
@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    d = tmp_path_factory.mktemp("logged")
    (d / "logs").mkdir()
    base = get_problem("lemniscate").replace(duration=3.0)
    text, _, _ = record(base.replace(noise_std=(0.005,) * 4 + (0.02,) * 4), "pid", None, 5.0, 3)
    (d / "logs" / "a.csv").write_text(text)
    return d, _problem_dir(d, "tlog")


def test_log_problem_records_names_and_hashes_and_hash_follows_the_bytes(logged, tmp_path):
    d, prob = logged
    pb = load_problem(prob)
    sha = hashlib.sha256((d / "logs" / "a.csv").read_bytes()).hexdigest()
    assert problem_record(pb)["gp"]["data"] == [{"file": "logs/a.csv", "sha256": sha}]
    assert "data" not in problem_record(get_problem("lemniscate"))["gp"]  # without data nothing changes
    from mpcbench.harness.plan import expand
    from mpcbench.harness.plan import suites

    (tmp_path / "logs").mkdir()
    text = (d / "logs" / "a.csv").read_text()
    (tmp_path / "logs" / "a.csv").write_text(text)
    p2 = _problem_dir(tmp_path, "tlog")
    sf = tmp_path / "s.toml"
    sf.write_text(f'id = "s"\nproblems = ["{p2}"]\ncontrollers = ["offline-gp-mpc"]\ntiming = false\n')
    h1 = {c.config_hash for c in expand.expand(suites.load_suite(str(sf)))[0]}
    lines = text.splitlines()
    lines[5] = lines[5].replace(lines[5].split(",")[1], f"{float(lines[5].split(',')[1]) + 1e-6:.9g}", 1)
    (tmp_path / "logs" / "a.csv").write_text("\n".join(lines) + "\n")
    cells2 = expand.expand(suites.load_suite(str(sf)))[0]
    assert {c.config_hash for c in cells2}.isdisjoint(h1)
    # the cell carries the content: it parses with the file gone (a Dask worker has no paths)
    (tmp_path / "logs" / "a.csv").unlink()
    from mpcbench.harness.run.cells import cell_problem

    assert cell_problem(cells2[0]).gp.data[0].text == "\n".join(lines) + "\n"


def test_log_gp_mpc_runs_in_run_bench_and_load_controller(logged, tmp_path, capsys):
    _, prob = logged
    js = tmp_path / "r.json"
    assert (
        main(
            ["run", str(prob), "--controller", "offline-gp-mpc", "--out", str(tmp_path), "--json", str(js), "--no-plot"]
        )
        == 0
    )
    rec = json.loads(js.read_text())["settings"]["problem"]["record"]["gp"]["data"]
    assert rec[0]["file"] == "logs/a.csv" and len(rec[0]["sha256"]) == 64

    from mpcbench.harness.plan import suites
    from mpcbench.harness.run.executors import SerialExecutor
    from mpcbench.harness.run.runner import run_bench

    sf = tmp_path / "tiny.toml"
    sf.write_text(
        f'id = "tiny"\nproblems = ["{prob}"]\ncontrollers = ["offline-gp-mpc", "online-gp-mpc"]\ntiming = false\n'
    )
    store = tmp_path / "store"
    run_bench(suites.load_suite(str(sf)), store, SerialExecutor(), echo=lambda *a, **k: None)
    from mpcbench.harness.store import schema
    from mpcbench.harness.store import check as store_check

    rows = store_check.read_table(store / schema.RUNS_CSV, schema.RUN_COLUMNS)
    assert {r["run_status"] for r in rows} == {"done"} and len(rows) == 2
    sha = rec[0]["sha256"]
    snap = store / "inputs" / "logs" / f"{sha}.csv"
    assert hashlib.sha256(snap.read_bytes()).hexdigest() == sha

    # a deployment naming the log by hash; the content comes from the problem, or from the store's snapshot
    from mpcbench import load_controller

    dep = store / "deployment.toml"
    dep.write_text(
        'schema_version = 1\ncontroller = "offline-gp-mpc"\nsolver = "ipopt"\nsupport_size = 8\n'
        '[preset]\nname = "ipopt"\nbackend = "ipopt"\n[gp]\nn_samples = 30\n'
        f'data = [{{file = "logs/a.csv", sha256 = "{sha}"}}]\n'
    )
    pb = load_problem(prob)
    ctl = load_controller(dep, pb)
    u = ctl.step(0.0, np.zeros(8))
    assert u.shape == (6,) and np.all(np.isfinite(u))
    plain = get_problem("lemniscate").replace(duration=1.0)  # no [gp] data: the snapshot is used
    assert load_controller(dep, plain).problem.gp.data[0].sha256 == sha
    dep.write_text(dep.read_text().replace(sha, "0" * 64))
    with pytest.raises(ProblemError, match="gp.data"):
        load_controller(dep, pb)


# ---- malformed logs --------------------------------------------------------------------------------------
def _good_rows():
    pb = get_problem("lemniscate")
    text, _, _ = record(pb.replace(duration=1.0), "pid", None, 0.0, 0)
    return list(csv.reader(io.StringIO(text)))


def _write(path, rows):
    path.write_text("".join(",".join(r) + "\n" for r in rows))


def _bad_cases():
    def edit(fn):
        def make(rows):
            rows = [list(r) for r in rows]
            fn(rows)
            return rows

        return make

    def setcell(i, col, val):
        return edit(lambda rows: rows[i].__setitem__(rows[0].index(col), val))

    return {
        "missing column (did you mean)": (
            edit(lambda r: r[0].__setitem__(r[0].index("psi"), "yaw_psi")),
            "did you mean 'yaw_psi'",
        ),
        "non-numeric": (setcell(4, "u", "abc"), "line 5, column u"),
        "non-finite": (setcell(6, "F3", "nan"), "line 7, column F3"),
        "non-increasing t": (setcell(3, "t", "0.05"), "line 4, column t"),
        "irregular t": (setcell(3, "t", "0.13"), "line 4, column t"),
        "dt differs": (
            edit(lambda r: [row.__setitem__(0, f"{0.1 * i:g}") for i, row in enumerate(r[1:])]),
            "the problem's dt = 0.05",
        ),
        "thrust beyond limits": (setcell(2, "F1", "75"), "line 3, column F1"),
        "too few rows": (edit(lambda r: r.__delitem__(slice(2, None))), "at least 2 data rows"),
        "duplicate column": (
            edit(lambda r: [row.append(row[1]) for row in r] and r[0].__setitem__(-1, "x")),
            "duplicate",
        ),
        "extra thruster": (edit(lambda r: [row.append("0") for row in r] and r[0].__setitem__(-1, "F7")), "F7"),
        "ragged row": (edit(lambda r: r[5].pop()), "line 6"),
    }


@pytest.mark.parametrize("case", list(_bad_cases()))
def test_every_malformed_log_is_one_line_exit_2_and_nothing_written(case, tmp_path, capsys):
    make, needle = _bad_cases()[case]
    bad = tmp_path / "bad.csv"
    _write(bad, make(_good_rows()))
    out = tmp_path / "out"
    assert main(["fit-gp", "lemniscate", "--data", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(bad) in err and needle in err, err
    assert not out.exists()
    # the same log in a problem's [gp] data: refused when the problem is loaded
    (tmp_path / "logs").mkdir()
    bad.rename(tmp_path / "logs" / "a.csv")
    prob = _problem_dir(tmp_path, "p")
    assert main(["run", str(prob), "--controller", "offline-gp-mpc", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "logs/a.csv" in err and needle in err, err
    assert not out.exists()


def test_steps_csvs_and_encoding_and_empty_files_are_refused(tmp_path, capsys):
    out = tmp_path / "out"
    steps = tmp_path / "steps.csv"
    assert (
        main(
            [
                "run",
                "lemniscate",
                "--controller",
                "pid",
                "--out",
                str(tmp_path / "run"),
                "--no-plot",
                "--steps-csv",
                str(steps),
            ]
        )
        == 0
    )
    assert logs.TRUE_STATE_MARKER in steps.read_text().splitlines()[0]
    old = tmp_path / "old-steps.csv"  # a per-step CSV written before the marker column existed
    old.write_text("\n".join(",".join(r[:-1]) for r in csv.reader(io.StringIO(steps.read_text()))) + "\n")
    empty, latin = tmp_path / "empty.csv", tmp_path / "latin.csv"
    empty.write_text("")
    latin.write_bytes("t,x\n0,\xe9\n".encode("latin-1"))
    capsys.readouterr()
    for f, needle in ((steps, "true states"), (old, "true states"), (empty, "empty file"), (latin, "UTF-8")):
        assert main(["fit-gp", "lemniscate", "--data", str(f), "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and str(f) in err and needle in err, err
        assert not out.exists()


def test_record_writes_measurements_not_truth(tmp_path, capsys):
    log = tmp_path / "rec.csv"
    assert (
        main(
            [
                "record",
                "lemniscate",
                "--controller",
                "pid",
                "--excite-std",
                "3",
                "--noise-std",
                "0.01",
                "--noise-seed",
                "5",
                "--log",
                str(log),
            ]
        )
        == 0
    )
    pb = get_problem("lemniscate")
    arr = logs.parse_log(
        log.read_text(), str(log), "auv", pb.vehicle.state_names, pb.vehicle.input_names, pb.dt, pb.thrust_limit
    )
    noisy = pb.replace(noise_std=(0.01,) * 8, noise_seed=5)
    _, run, _ = record(noisy, "pid", None, 3.0, 0)
    np.testing.assert_allclose(arr.X, run.Y[:-1], atol=1e-7)  # the measured states, as logged
    assert np.std(arr.X - run.X[:-1]) == pytest.approx(0.01, rel=0.1)  # not the true ones
    assert main(["record", "lemniscate", "--controller", "pid", "--solver", "ipopt", "--log", str(log)]) == 2
    assert main(["record", "lemniscate", "--noise-std", "1,2", "--log", str(log)]) == 2


def test_record_under_a_condition_logs_its_sensor_noise(tmp_path):
    """--condition sensor-noise: the logged states carry that condition's noise (the same tables the harness
    applies), checked against the condition file's own numbers; an unknown condition is one line, exit 2."""
    from mpcbench.spec.conditions import apply_condition, get_condition, sensor_noise
    from mpcbench.spec.problem import parse_problem
    from mpcbench.spec.strict import parse_toml

    log = tmp_path / "rec.csv"
    assert main(["record", "lemniscate", "--controller", "pid", "--condition", "sensor-noise", "--log", str(log)]) == 0
    pb = get_problem("lemniscate")
    arr = logs.parse_log(
        log.read_text(), str(log), "auv", pb.vehicle.state_names, pb.vehicle.input_names, pb.dt, pb.thrust_limit
    )
    cond = get_condition("sensor-noise")
    by_hand = parse_problem(apply_condition(parse_toml(Path(pb.source).read_text(), pb.source), cond), pb.source)
    _, run, _ = record(by_hand, "pid", None, 0.0, 0)
    np.testing.assert_allclose(arr.X, run.Y[:-1], atol=1e-7)  # what the controller measured
    want = np.asarray(sensor_noise(cond.sensor, "auv"))
    got = np.std(arr.X - run.X[:-1], axis=0)
    np.testing.assert_allclose(got, want, rtol=0.2)  # per state, the condition's std
    bad = tmp_path / "bad.csv"
    assert main(["record", "lemniscate", "--condition", "no-such-condition", "--log", str(bad)]) == 2
    assert not bad.exists()


def test_shipped_logs_are_package_data():
    import tomllib

    root = Path(__file__).resolve().parents[2]
    cfg = tomllib.loads((root / "pyproject.toml").read_text())
    assert "logs/*.csv" in cfg["tool"]["setuptools"]["package-data"]["mpcbench.data.problems"]
    for name in ("lemniscate-logged", "circle-1-logged", "l-shape-logged"):
        pb = get_problem(name)
        assert pb.gp.data and all(Path(lg.path).is_file() for lg in pb.gp.data)
