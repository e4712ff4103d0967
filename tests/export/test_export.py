"""`mpcbench export`: the deployed controller as a C project, built with the system compiler and replayed.

The replay feeds the measured states of `run --config`'s closed loop to the C controller and compares its
thrusts with the recorded ones (max |du| <= 1e-9 N). Refusals (a configuration without a C step, a pinned
model whose checksum does not match, a non-empty --out) are exit 2, one line, nothing written.
"""

from __future__ import annotations

import json
import shutil
import sys
import tomllib
from pathlib import Path

import pytest

from mpcbench.cli.main import main
from mpcbench.export.build import build, replay

ROOT = Path(__file__).resolve().parents[2]
LATEST = ROOT / "reports" / "latest"
needs_cc = pytest.mark.skipif(shutil.which("cc") is None or shutil.which("make") is None, reason="no cc/make")


def _write_dep(path: Path, doc: dict) -> Path:
    from mpcbench.harness.select.deployment_file import write_deployment

    path.parent.mkdir(parents=True, exist_ok=True)
    write_deployment(path, doc)
    return path


def pid_deployment(tmp: Path, problems=("lemniscate", "circle-1")) -> Path:
    """A PID deployment with the shipped problems' [pid] gains (what `select` writes for a PID choice)."""
    from mpcbench.spec.catalog import get_problem

    probs = []
    for p in problems:
        g = get_problem(p).pid
        probs.append({"id": p, "problem_hash": "unknown", "pid": {k: list(getattr(g, k)) for k in ("kp", "kv", "ki")}})
    doc = {"schema_version": 2, "controller": "pid", "overrides": {}, "problems": probs, "evidence": {}}
    return _write_dep(tmp / "pid" / "deployment.toml", doc)


def latest_copy(tmp: Path, name: str = "latest") -> Path:
    """reports/latest's deployment.toml and its pinned GP model, copied (the committed pick)."""
    d = tmp / name
    d.mkdir(parents=True)
    if not (LATEST / "gp_model.json").is_file():
        pytest.skip("reports/latest pins no GP model (its pick has no GP)")
    for f in ("deployment.toml", "gp_model.json"):
        shutil.copy2(LATEST / f, d / f)
    return d / "deployment.toml"


def gp_deployment(tmp: Path) -> Path:
    """The committed deployment with its pinned GP model as offline-gp-mpc / rti-daqp (the committed pick
    today; rewritten to it if a regenerated report picks another configuration)."""
    src = latest_copy(tmp, "gp")
    doc = tomllib.loads(src.read_text())
    if (doc["controller"], doc["solver"]) == ("offline-gp-mpc", "rti-daqp"):
        return src
    M = len(json.loads((src.parent / "gp_model.json").read_text())["alpha"])
    return _variant(tmp, "gp-rewritten", controller="offline-gp-mpc", solver="rti-daqp", support_size=M)


def online_deployment(tmp: Path, solver: str = "rti-daqp", name: str = "online") -> Path:
    """The committed deployment's pinned model as online-gp-mpc on ``solver``: its points are the online GP's
    offline points (M = those + gp.online_window), as `select` writes an online pick."""
    src = latest_copy(tmp, name + "-src")
    doc = tomllib.loads(src.read_text())
    n_off = len(json.loads((src.parent / "gp_model.json").read_text())["alpha"])
    shutil.rmtree(src.parent)
    return _variant(
        tmp, name, controller="online-gp-mpc", solver=solver, support_size=n_off + doc["gp"]["online_window"]
    )


def _variant(tmp: Path, name: str, **changes) -> Path:
    """The committed deployment with top-level keys replaced (a preset name: its shipped preset table)."""
    from mpcbench.backends.presets import get_preset

    src = latest_copy(tmp, name)
    doc = tomllib.loads(src.read_text())
    doc.update(changes)
    if "solver" in changes:
        p = get_preset(changes["solver"])
        doc["preset"] = {"name": p.name, "backend": p.backend, "description": p.description}
        doc["preset"].update(options=dict(p.options), native=dict(p.native))
    import tomlkit

    src.write_text(tomlkit.dumps(doc))
    return src


def _refused(capsys, tmp: Path, dep: Path, *extra) -> str:
    out = tmp / "out"
    before = sorted(p.name for p in tmp.iterdir())
    assert main(["export", str(dep), "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert sorted(p.name for p in tmp.iterdir()) == before  # nothing written, no temporary directory left
    return err


def test_refuses_presets_without_a_c_step(tmp_path, capsys):
    err = _refused(capsys, tmp_path, _variant(tmp_path, "ipopt", solver="ipopt", controller="offline-gp-mpc"))
    assert "solver: expected a preset with a generated C step" in err and "got ipopt" in err and "IPOPT" in err
    assert "pid" in err  # says what would export
    err = _refused(capsys, tmp_path, _variant(tmp_path, "cvx", solver="cvxpy-osqp", controller="offline-gp-mpc"))
    assert "got cvxpy-osqp" in err and "cvxpy builds and solves the QP in Python" in err


def test_refuses_the_online_gp_on_a_preset_without_a_c_step(tmp_path, capsys):
    err = _refused(capsys, tmp_path, online_deployment(tmp_path, solver="rti-proxqp"))
    assert "solver: expected a preset with a generated C step" in err and "got rti-proxqp" in err
    assert "online-gp-mpc on rti-daqp or rti-daqp-c" in err  # what would export
    err = _refused(capsys, tmp_path, online_deployment(tmp_path, solver="rti-hpipm", name="online-hpipm"))
    assert "got rti-hpipm for online-gp-mpc" in err and "DAQP only" in err


def test_refuses_a_model_whose_checksum_does_not_match(tmp_path, capsys):
    dep = latest_copy(tmp_path)
    model = dep.parent / "gp_model.json"
    rec = json.loads(model.read_text())
    rec["alpha"][0][0] += 1e-12  # one number of the learned model changed
    model.write_text(json.dumps(rec))
    err = _refused(capsys, tmp_path, dep)
    assert "gp_model.json: sha256: expected" in err and "changed or replaced" in err
    # the file intact, the deployment's model checksum not the file's model
    other = tmp_path / "other"
    dep = latest_copy(other)
    text = dep.read_text()
    i = text.index('model_sha256 = "') + len('model_sha256 = "')
    dep.write_text(text[:i] + "0" * 64 + text[i + 64 :])
    err = _refused(capsys, other, dep)
    assert "gp_model.model_sha256: expected the checksum of" in err and "0" * 64 in err
    err = _refused(capsys, tmp_path, _variant(tmp_path, "osqp", solver="rti-osqp", controller="offline-gp-mpc"))
    assert "got rti-osqp" in err and "DAQP or HPIPM" in err


def test_refuses_an_existing_non_empty_out(tmp_path, capsys):
    dep = pid_deployment(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    (out / "mine.c").write_text("/* the user's */\n")
    assert main(["export", str(dep), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--out: expected a new or empty directory" in err
    assert [p.name for p in out.iterdir()] == ["mine.c"] and (out / "mine.c").read_text() == "/* the user's */\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "pid"]


@needs_cc
@pytest.mark.parametrize("problem", ["lemniscate", "circle-1"])
def test_pid_export_builds_and_replays_within_1e9(tmp_path, capsys, problem):
    """Export, build with `make` (no Python), replay every step of `run --config`: max |du| <= 1e-9 N."""
    dep = pid_deployment(tmp_path)
    out = tmp_path / "c"
    flags = "-O2 -ffp-contract=off -Wall -Wextra"
    cc = shutil.which("cc")
    assert main(["export", str(dep), "--out", str(out), "--problem", problem, "--cc", cc, "--cflags", flags]) == 0
    assert (
        f"\nCC = {cc}\n" in (out / "Makefile").read_text() and f"\nCFLAGS = {flags}\n" in (out / "Makefile").read_text()
    )
    text = capsys.readouterr().out
    assert f"pid on {problem}, 200 test vectors" in text and ": ok" in text
    man = json.loads((out / "export.json").read_text())
    assert man["problem"] == problem and man["steps"] == 200 and man["tolerance_N"] == 1e-9
    check = json.loads((out / "check.json").read_text())  # what the export's own build and checks measured
    assert check["replay"]["ok"] and check["replay"]["max_du_N"] <= 1e-9 and check["closed_loop"]["steps"] == 200
    # the vectors are the run --config closed loop: the same metrics as the Python run
    from mpcbench.harness.select.deploy import load_deployment, run_deployment

    from mpcbench.spec.catalog import get_problem

    res, log, _, _ = run_deployment(load_deployment(dep), get_problem(problem))
    assert man["metrics"] == res["metrics"]
    rows = (out / "vectors.csv").read_text().splitlines()
    assert len(rows) == 201 and float(rows[-1].split(",")[-1]) == log.U[-1, -1]
    # the built replay, run again: its number is the one checked
    br = replay(out)
    assert br.replay_ok and br.steps == 200 and br.max_du <= 1e-9, br.output
    # the replay can fail: a recorded thrust moved by 1e-6 N is caught
    bad = rows[:50] + [",".join(rows[50].split(",")[:-1] + [repr(float(rows[50].split(",")[-1]) + 1e-6)])] + rows[51:]
    (out / "vectors.csv").write_text("\n".join(bad) + "\n")
    br = replay(out)
    assert not br.replay_ok and br.max_du == pytest.approx(1e-6, rel=1e-3)


@needs_cc
def test_cmake_build_of_an_export(tmp_path, capsys):
    """The CMakeLists.txt builds the same library and replay (the cross-compilation route)."""
    import subprocess

    if shutil.which("cmake") is None:
        pytest.skip("no cmake")
    dep = pid_deployment(tmp_path, problems=("lemniscate",))
    out = tmp_path / "c"
    assert main(["export", str(dep), "--out", str(out), "--no-build"]) == 0
    assert "make -C" in capsys.readouterr().out and not (out / "replay").exists()
    b = tmp_path / "build"
    for cmd in (["cmake", "-S", str(out), "-B", str(b)], ["cmake", "--build", str(b)]):
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stdout + r.stderr
    r = subprocess.run([str(b / "replay"), "vectors.csv"], cwd=out, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "max |du| =" in r.stdout, r.stdout + r.stderr
    assert not (b / "replay-alloc").exists()  # not in the default build (it needs ld --wrap)
    if LINUX:  # make check-alloc's twin: a target and a ctest (replay, building replay-alloc, check-alloc)
        r = subprocess.run(["cmake", "--build", str(b), "--target", "check-alloc"], capture_output=True, text=True)
        assert r.returncode == 0 and "0 allocation(s) and 0 free(s) in 200 steps" in r.stdout, r.stdout + r.stderr
        r = subprocess.run(["ctest", "--output-on-failure"], cwd=b, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0 and "100% tests passed, 0 tests failed out of 3" in r.stdout, r.stdout + r.stderr
    assert build(out).ok  # and the Makefile still builds beside it


@needs_cc
def test_exported_pid_through_ctypes_equals_run_config(tmp_path):
    """The harness drives libmpcb.so as a closed-loop controller: the same trajectory as the Python PID."""
    from mpcbench.export.bench import closed_loop_check
    from mpcbench.export.deployment import export_deployment

    dep = pid_deployment(tmp_path, problems=("circle-1",))
    out = tmp_path / "c"
    export_deployment(dep, out)
    ck = closed_loop_check(out, dep)
    assert ck["steps"] == 200 and ck["pos_rmse_diff_m"] <= 1e-9 and ck["max_du_N"] <= 1e-9, ck
    assert ck["python"]["metrics"]["pos_rmse"] > 0 and ck["exported"]["step_ms"]["median"] > 0


def nominal_deployment(tmp: Path) -> Path:
    """The committed deployment's preset with the nominal model (no GP, no pinned model)."""
    src = _variant(tmp, "nominal", solver="rti-daqp")  # the exportable preset, whatever the committed pick
    doc = tomllib.loads(src.read_text())
    doc["controller"] = "nominal-mpc"
    for k in ("support_size", "gp", "gp_model"):
        doc.pop(k, None)
    import tomlkit

    src.write_text(tomlkit.dumps(doc))
    (src.parent / "gp_model.json").unlink()
    return src


def _reuse_daqp_objects(done: Path, new: Path) -> None:
    """Copy the compiled DAQP objects of one export into another whose DAQP sources and flags are byte-identical
    (make then sees them up to date): the same compilation, done once, to keep the test short."""
    import filecmp
    import os

    if not filecmp.cmp(done / "Makefile", new / "Makefile", shallow=False):
        ours = [ln for ln in (done / "Makefile").read_text().splitlines() if ln.startswith("DAQP_")]
        if ours != [ln for ln in (new / "Makefile").read_text().splitlines() if ln.startswith("DAQP_")]:
            return
    for o in (done / "daqp" / "src").glob("*.o"):
        c = new / "daqp" / "src" / (o.stem + ".c")
        if c.is_file() and filecmp.cmp(c, done / "daqp" / "src" / c.name, shallow=False):
            shutil.copy2(o, c.with_suffix(".o"))
            os.utime(c.with_suffix(".o"))


def _assert_steps_allocate_nothing(out: Path) -> None:
    """`make check-alloc` in an export: heap calls in mpcb_create (DAQP's and the C step's workspaces), none in
    the 200 replayed steps. Before DAQP's workspace was kept (daqp_quadprog per step) it counted 3600."""
    from mpcbench.export.build import check_alloc

    hc = check_alloc(out)
    assert hc.ok and hc.steps == 200 and hc.step_allocs == 0 and hc.step_frees == 0, hc.output[-2000:]
    assert hc.create_allocs is not None and hc.create_allocs > 0  # the counter sees the library's allocations


LINUX = sys.platform.startswith("linux")
needs_wrap = pytest.mark.skipif(not LINUX, reason="check-alloc needs ld --wrap (GNU ld, lld)")


@needs_cc
@pytest.mark.slow
def test_gp_mpc_and_nominal_exports_replay_within_1e9(tmp_path):
    """offline-gp-mpc / rti-daqp (the committed pick, its pinned GP model) on the two problems it was chosen
    on, and nominal-mpc / rti-daqp on circle-1: each exported, built with make, replayed within 1e-9 N; the
    first also driven by the simulator through ctypes beside the Python controller (RMSE to 1e-9 m)."""
    from mpcbench.export.bench import closed_loop_check
    from mpcbench.export.deployment import export_deployment

    dep = gp_deployment(tmp_path)
    first = None
    for problem, d in (("lemniscate", dep), ("lemniscate-tv", dep), ("circle-1", nominal_deployment(tmp_path))):
        out = tmp_path / f"c-{problem}"
        man = export_deployment(d, out, problem)
        assert man["steps"] == 200 and man["problem"] == problem
        files = set(man["files"])
        assert {"cstep.c", "cstep_problem.c", "cstep_casadi.c", "mpcb_mpc.c", "daqp/LICENSE"} <= files
        if man["controller"] == "offline-gp-mpc":
            assert any("model sha256" in n and "= gp_model.model_sha256" in n for n in man["pieces"])
        if first is not None:
            _reuse_daqp_objects(first, out)
        br = build(out)
        assert br.ok, br.output[-2000:]
        br = replay(out, br)
        assert br.replay_ok and br.steps == 200 and br.max_du <= 1e-9, br.output[-2000:]
        if LINUX:  # and no step allocates (check-alloc: ld --wrap)
            _assert_steps_allocate_nothing(out)
        if first is None:  # the library through ctypes in the simulator: the closed loop of `run --config`
            ck = closed_loop_check(out, d)
            assert ck["pos_rmse_diff_m"] <= 1e-9 and ck["max_du_N"] <= 1e-9, ck
            assert ck["exported"]["library"].startswith("offline-gp-mpc / rti-daqp on lemniscate")
            assert ck["exported"]["step_ms"]["median"] > 0 and ck["python"]["step_ms"]["median"] > 0
        first = out


@needs_cc
@pytest.mark.skipif(
    shutil.which("aarch64-linux-gnu-gcc") is None or shutil.which("qemu-aarch64") is None,
    reason="no aarch64 cross compiler and qemu-user (apt install gcc-aarch64-linux-gnu qemu-user)",
)
def test_pid_export_cross_compiled_for_aarch64_replays_under_qemu(tmp_path):
    """The documented cross-compilation (the toolchain file), the replay run under qemu-user: within 1e-9 N."""
    import subprocess

    from mpcbench.export.deployment import export_deployment

    dep = pid_deployment(tmp_path, problems=("lemniscate",))
    out = tmp_path / "c"
    export_deployment(dep, out)
    b = out / "build-arm"
    tc = out / "cmake" / "aarch64-linux-gnu.cmake"
    for cmd in (["cmake", "-S", str(out), "-B", str(b), f"-DCMAKE_TOOLCHAIN_FILE={tc}"], ["cmake", "--build", str(b)]):
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stdout + r.stderr
    r = subprocess.run(
        ["qemu-aarch64", "-L", "/usr/aarch64-linux-gnu", str(b / "replay"), "vectors.csv"],
        cwd=out,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0 and ": ok" in r.stdout, r.stdout + r.stderr


# ---- online GP-MPC: the window update in C (mpcb_observe) -------------------------------------------------


@pytest.fixture(scope="module")
def online_export(tmp_path_factory):
    """online-gp-mpc / rti-daqp exported on lemniscate-tv (the scenario where its loop is most sensitive),
    built once for the module: (deployment, project, the build with its replay)."""
    if shutil.which("cc") is None or shutil.which("make") is None:
        pytest.skip("no cc/make")
    from mpcbench.export.deployment import export_deployment

    tmp = tmp_path_factory.mktemp("online")
    dep = online_deployment(tmp)
    out = tmp / "c"
    man = export_deployment(dep, out, "lemniscate-tv")
    br = build(out)
    assert br.ok, br.output[-2000:]
    return dep, out, man, replay(out, br)


def test_online_gp_export_replays_within_its_bound(online_export):
    """The replay (recorded states and thrusts into the window, mpcb_observe_applied) reproduces every recorded
    thrust within the online GP's bound: twice the max |du| of the Python controller with its other refit of
    the same posterior on the same history (measured at export: 6.6e-9 N here, so not 1e-9 N); the project
    carries the window update in C and its data."""
    from mpcbench.export.project import ONLINE_FLOOR_FACTOR, c_double

    _, out, man, br = online_export
    floor = man["tolerance"]["python_refit_floor_N"]
    assert man["controller"] == "online-gp-mpc" and 1e-9 < floor < 1e-7  # lemniscate-tv: 6.6e-9 N measured
    assert man["tolerance_N"] == ONLINE_FLOOR_FACTOR * floor
    assert {"mpcb_online.h", "mpcb_nominal.c", "cstep.c", "daqp/LICENSE"} <= set(man["files"])
    assert any("model sha256" in n and "= gp_model.model_sha256" in n for n in man["pieces"])
    assert br.replay_ok and br.steps == 200 and br.max_du <= man["tolerance_N"], br.output[-2000:]
    text = (out / "mpcb_config.h").read_text()
    assert "#define MPCB_WINDOW 5 " in text and f"#define MPCB_REPLAY_TOLERANCE {c_double(man['tolerance_N'])} " in text


@needs_wrap
def test_online_gp_export_steps_allocate_nothing(online_export):
    """The online GP-MPC export (the C step, DAQP, the window update in C): no heap call in any replayed step."""
    _, out, _, _ = online_export
    _assert_steps_allocate_nothing(out)


def _drive(out, dep, observe: str):
    """Feed the recorded states to the library through ctypes; after each step observe the next recorded state
    with the recorded thrusts ("recorded") or not at all ("none"). Returns max |u - u_recorded| [N]."""
    import numpy as np

    from mpcbench.control.exported import ExportedController
    from mpcbench.harness.select.deploy import deployed_problem, load_deployment
    from mpcbench.spec.catalog import get_problem

    d = load_deployment(dep)
    pb = deployed_problem(d, get_problem("lemniscate-tv"))
    rows = np.loadtxt(out / "vectors.csv", delimiter=",", skiprows=1)
    nx, nu = pb.vehicle.nx, pb.vehicle.nu
    ctl = ExportedController(out, pb)
    du = 0.0
    try:
        for k, row in enumerate(rows):
            x, u_rec = row[2 : 2 + nx], row[2 + nx : 2 + nx + nu]
            u, _ = ctl.step(k, row[1], x)
            du = max(du, float(np.max(np.abs(u - u_rec))))
            if k + 1 < len(rows) and observe == "recorded":
                ctl.observe(x, u_rec, rows[k + 1, 2 : 2 + nx])
    finally:
        ctl.close()
    return du


def test_online_gp_window_update_in_c_is_what_reproduces_the_run(online_export):
    """Through ctypes: with the recorded samples the library reproduces the recorded thrusts as the replay does;
    without any window update (alpha of the offline points only) it does not: the check can fail."""
    dep, out, _, br = online_export
    assert _drive(out, dep, "recorded") == pytest.approx(br.max_du, rel=0, abs=1e-12)
    assert _drive(out, dep, "none") > 1e-3


def test_online_gp_observe_api(online_export):
    """mpcb_observe pairs x_next with the last step's (x, u): the same model as mpcb_observe_applied with them;
    before any step it is refused (MPCB_BAD_ARG), a non-finite sample too (MPCB_NOT_FINITE) and changes nothing."""
    import ctypes

    import numpy as np

    from mpcbench.control.exported import ExportedController
    from mpcbench.spec.catalog import get_problem

    dep, out, _, _ = online_export
    rows = np.loadtxt(out / "vectors.csv", delimiter=",", skiprows=1)
    pb = get_problem("lemniscate-tv")
    nx = pb.vehicle.nx
    a, b = ExportedController(out, pb), ExportedController(out, pb)
    dp = ctypes.POINTER(ctypes.c_double)
    try:
        assert a.window == 5
        x1 = np.ascontiguousarray(rows[1, 2 : 2 + nx])
        assert a.lib.mpcb_observe(a._c, x1.ctypes.data_as(dp)) == -1  # no step yet
        us = []
        for c in (a, b):
            for k in range(3):
                u, _ = c.step(k, rows[k, 1], rows[k, 2 : 2 + nx])
                nxt = np.ascontiguousarray(rows[k + 1, 2 : 2 + nx])
                if c is a:
                    assert a.lib.mpcb_observe(a._c, nxt.ctypes.data_as(dp)) == 0
                else:
                    c.observe(rows[k, 2 : 2 + nx], u, nxt)
            us.append(c.step(3, rows[3, 1], rows[3, 2 : 2 + nx])[0])
        assert np.array_equal(us[0], us[1])
        bad = np.array(rows[4, 2 : 2 + nx])
        bad[0] = np.nan
        with pytest.raises(ValueError, match="not finite"):
            b.observe(rows[3, 2 : 2 + nx], us[1], bad)
        # the refused sample changed nothing: a and b still agree
        for c in (a, b):
            c.observe(rows[3, 2 : 2 + nx], us[0], rows[4, 2 : 2 + nx])
        assert np.array_equal(
            a.step(4, rows[4, 1], rows[4, 2 : 2 + nx])[0], b.step(4, rows[4, 1], rows[4, 2 : 2 + nx])[0]
        )
    finally:
        a.close()
        b.close()


@pytest.mark.slow
def test_online_gp_export_in_closed_loop_through_ctypes(online_export):
    """The simulator drives the library (observe through mpcb_observe_applied) beside the Python controller:
    the position RMSE agrees within one resolution step of the selection's score (the online loop amplifies
    rounding: the two Python refits of the same posterior drift apart too, measured beside it)."""
    from mpcbench.export.bench import closed_loop_check

    dep, out, _, _ = online_export
    ck = closed_loop_check(out, dep)
    assert ck["steps"] == 200 and ck["ok"], ck
    assert 1e-4 < ck["tolerance_m"] < 1e-3  # 0.01 x 1 % of lemniscate-tv's extent (5.9 m)
    assert ck["pos_rmse_diff_m"] <= ck["tolerance_m"]
    assert ck["python_refits"]["online_refit"] == "full" and ck["python_refits"]["pos_rmse_diff_m"] <= ck["tolerance_m"]
    assert ck["exported"]["observe_ms"]["median"] > 0 and ck["python"]["observe_ms"]["median"] > 0


def test_online_gp_on_the_c_step_preset_is_exportable(tmp_path):
    """online-gp-mpc on rti-daqp-c (the whole step in C) passes the export's check; the project is the one of
    rti-daqp (the same generated step: `mpc.has_c_step`), only its test vectors come from the C-step run."""
    from mpcbench.export.exportable import check_exportable
    from mpcbench.export.mpc import has_c_step
    from mpcbench.harness.select.deploy import load_deployment

    dep = load_deployment(online_deployment(tmp_path, solver="rti-daqp-c"))
    check_exportable(dep)
    assert dep.controller == "online-gp-mpc" and has_c_step(dep.preset)
