"""`nominal-mpc / rti-hpipm` exported: the generated C step calling HPIPM's C API (mpcbench's hpipm_ocp.c, linked
against the libhpipm.so and libblasfeo.so CasADi's wheel ships), built with make and replayed on two shipped
scenarios within 1e-9 N, no heap call in a step, and driven through ctypes in the closed loop beside the Python
controller. Skipped, with the reason, where CasADi's wheel has no HPIPM libraries or there is no C compiler."""

from __future__ import annotations

import shutil
import sys
import tomllib

import pytest

from mpcbench.export.build import build, replay

PROBLEMS = ("lemniscate", "circle-1")


def _missing() -> str | None:
    if shutil.which("cc") is None or shutil.which("make") is None:
        return "no cc/make"
    from mpcbench.export.mpc import hpipm_dir

    d = hpipm_dir()
    gone = [f for f in ("libhpipm.so", "libblasfeo.so", "include/hpipm_d_ocp_qp_ipm.h") if not (d / f).exists()]
    return f"CasADi's wheel at {d} has no {', '.join(gone)}" if gone else None


@pytest.fixture(scope="module")
def hpipm_exports(tmp_path_factory):
    """The committed deployment's preset table replaced by rti-hpipm, as nominal-mpc, exported on both problems and
    built once for the module: (deployment, {problem: (project, manifest, build with replay)}). The export runs the
    Python rti-hpipm path on HPIPM's C API (compiled: the test suite's MPCBENCH_COMPILE=never is lifted here)."""
    why = _missing()
    if why:
        pytest.skip(why)
    import tomlkit
    from test_export import _variant

    from mpcbench.export.deployment import export_deployment

    tmp = tmp_path_factory.mktemp("hpipm")
    with pytest.MonkeyPatch.context() as mp:
        mp.delenv("MPCBENCH_COMPILE", raising=False)
        dep = _variant(tmp, "nominal-hpipm", solver="rti-hpipm")
        doc = tomllib.loads(dep.read_text())
        doc["controller"] = "nominal-mpc"
        for k in ("support_size", "gp", "gp_model"):
            doc.pop(k, None)
        dep.write_text(tomlkit.dumps(doc))
        (dep.parent / "gp_model.json").unlink()
        out = {}
        for problem in PROBLEMS:
            d = tmp / f"c-{problem}"
            man = export_deployment(dep, d, problem)
            br = build(d)
            assert br.ok, br.output[-2000:]
            out[problem] = (d, man, replay(d, br))
        yield dep, out


@pytest.mark.parametrize("problem", PROBLEMS)
def test_hpipm_export_replays_within_1e9(hpipm_exports, problem):
    """The replay of every step of `run --config` (nominal-mpc / rti-hpipm): max |du| <= 1e-9 N; the project
    carries mpcbench's HPIPM interface and links CasADi's libraries (no DAQP sources)."""
    from mpcbench.export.mpc import hpipm_dir

    _, exports = hpipm_exports
    d, man, br = exports[problem]
    assert man["solver"] == "rti-hpipm" and man["controller"] == "nominal-mpc" and man["steps"] == 200
    assert "hpipm_ocp.c" in man["files"] and not any(f.startswith("daqp/") for f in man["files"])
    assert f"\nHPIPM_DIR = {hpipm_dir()}\n" in (d / "Makefile").read_text()
    assert "#define CSTEP_HPIPM 1" in (d / "cstep_problem.h").read_text()
    assert br.replay_ok and br.steps == 200 and br.max_du <= 1e-9, br.output[-2000:]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="check-alloc needs ld --wrap (GNU ld, lld)")
def test_hpipm_export_steps_allocate_nothing(hpipm_exports):
    """HPIPM's workspace is created in mpcb_create (hpo_create): `make check-alloc` counts no heap call in a step."""
    from mpcbench.export.build import check_alloc

    d, _, _ = hpipm_exports[1]["lemniscate"]
    hc = check_alloc(d)
    assert hc.ok and hc.steps == 200 and hc.step_allocs == 0 and hc.step_frees == 0, hc.output[-2000:]
    assert hc.create_allocs is not None and hc.create_allocs > 0


def test_hpipm_export_in_closed_loop_through_ctypes(hpipm_exports, monkeypatch):
    """The simulator drives the library beside the Python rti-hpipm controller: position RMSE to 1e-9 m."""
    from mpcbench.export.bench import closed_loop_check

    monkeypatch.delenv("MPCBENCH_COMPILE", raising=False)
    dep, exports = hpipm_exports
    d, _, _ = exports["circle-1"]
    ck = closed_loop_check(d, dep)
    assert ck["steps"] == 200 and ck["pos_rmse_diff_m"] <= 1e-9 and ck["max_du_N"] <= 1e-9, ck
    assert ck["exported"]["library"].startswith("nominal-mpc / rti-hpipm on circle-1")
