"""Preset files are validated when loaded, against each backend's schema and the solvers' own settings.

Bad presets end in one line ``FILE: KEY: expected ..., got ...`` and exit 2, before anything
runs or is written; the generated ``sqp-qpsolvers-*`` presets are part of every listing; the
``inaccurate`` rule is written where users read it.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from mpcbench.backends.presets import all_preset_names, load_preset
from mpcbench.errors import ProblemError

ROOT = Path(__file__).resolve().parents[2]
SQP = 'name = "{name}"\nbackend = "sqp"\n[options]\nmode = "sqp"\nqp_solver = "{qp}"\n'
IPOPT = 'name = "{name}"\nbackend = "ipopt"\n[options]\nwarm_start = "primal-dual"\n'
CVXPY = 'name = "{name}"\nbackend = "cvxpy"\n[options]\nqp_solver = "{qp}"\n'

# (file content, key in the message, fragment of "expected ...") -- one per malformed-input class
CLI_CASES = {
    "unknown-option": (SQP + "max_iters = 3\n", "options.max_iters", "did you mean 'max_iter'?"),
    "bad-mode": (SQP.replace('"sqp"\nqp', '"fast"\nqp'), "options.mode", "one of 'sqp', 'rti'"),
    "wrong-type": (SQP + 'max_iter = "many"\n', "options.max_iter", "an integer >= 1"),
    "ipopt-warm-start": (
        IPOPT.replace('"primal-dual"', '"warm"'),
        "options.warm_start",
        "one of 'primal-dual', 'primal', 'none'",
    ),
    "native-unknown": (SQP + "[native]\neps_abss = 1e-6\n", "native.eps_abss", "did you mean 'eps_abs'?"),
    "negative-tolerance": (SQP + "[native]\neps_abs = -1e-6\n", "native.eps_abs", "a number >= 0"),
}


def _write(tmp_path, name, text, qp="osqp"):
    path = tmp_path / f"{name}.toml"
    path.write_text(text.format(name=name, qp=qp))
    return path


def test_bad_presets_exit_2_with_one_line_before_anything_runs(tmp_path):
    """``mpcbench run ... --solver bad.toml`` per class (in parallel subprocesses: ~2 s of imports each)."""
    procs = {}
    for case, (text, _, _) in CLI_CASES.items():
        path = _write(tmp_path, case, text)
        out = tmp_path / f"out-{case}"
        procs[case] = (
            path,
            path.read_text(),
            out,
            subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "mpcbench",
                    "run",
                    "lemniscate",
                    "--solver",
                    str(path),
                    "--out",
                    str(out),
                    "--json",
                    str(out / "r.json"),
                ],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            ),
        )
    for case, (path, text, out, proc) in procs.items():
        stdout, stderr = proc.communicate(timeout=300)
        _, key, fragment = CLI_CASES[case]
        assert proc.returncode == 2, (case, stderr)
        lines = stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in stderr, (case, stderr)
        assert lines[0].startswith(f"mpcbench: error: {path}: {key}: expected "), (case, lines[0])
        assert fragment in lines[0] and ", got " in lines[0], (case, lines[0])
        assert not out.exists() and path.read_text() == text, case  # nothing written, the file untouched


NATIVE_CASES = [
    (SQP + "[native]\neps_abss = 1e-6\n", "proxqp", "native.eps_abss", "did you mean 'eps_abs'?"),
    (SQP + "[native]\neps_abs = -1.0\n", "proxqp", "native.eps_abs", ">= 0"),
    (SQP + '[native]\ninitial_guess = "warm"\n', "proxqp", "native.initial_guess", "'warm_start'"),
    (SQP + "[native]\ntol_fes = 1e-7\n", "clarabel", "native.tol_fes", "did you mean 'tol_feas'?"),
    (SQP + "[native]\ntol_feas = -1e-7\n", "clarabel", "native.tol_feas", ">= 0"),
    (SQP + '[native]\nmax_iter = "many"\n', "clarabel", "native.max_iter", "an integer"),
    (SQP + '[native]\npolishing = "yes"\n', "osqp", "native.polishing", "an integer (or true/false)"),
    (IPOPT + "[native]\ntoll = 1e-8\n", "", "native.toll", "did you mean 'tol'?"),
    (IPOPT + "[native]\ntol = -1e-8\n", "", "native.tol", "a number > 0"),
    (IPOPT + '[native]\nmu_strategy = "fast"\n', "", "native.mu_strategy", "'monotone', 'adaptive'"),
    (IPOPT + "[native]\nmax_iter = 2.5\n", "", "native.max_iter", "an integer >= 0"),
    (CVXPY + "[native]\neps_abss = 1e-6\n", "OSQP", "native.eps_abss", "did you mean 'eps_abs'?"),
    (CVXPY, "GUROBI", "options.qp_solver", "one of 'OSQP', 'CLARABEL'"),
    (SQP.replace('"sqp"\n[', '"turbo"\n['), "osqp", "backend", "one of acados, cvxpy, exported, fatrop, ipopt, sqp"),
    (SQP + 'route = "native"\n', "highs", "options.qp_solver", "route = 'qpsolvers'"),
]


@pytest.mark.parametrize(
    "text,qp,key,fragment", NATIVE_CASES, ids=[f"{qp or 'ipopt'}-{key}" for _, qp, key, _ in NATIVE_CASES]
)
def test_native_options_are_checked_against_the_solver(tmp_path, text, qp, key, fragment):
    path = _write(tmp_path, "bad", text, qp)
    with pytest.raises(ProblemError) as err:
        load_preset(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: {key}: expected ") and fragment in msg and "\n" not in msg, msg


def test_preset_that_is_not_utf8_is_one_line(tmp_path):
    path = tmp_path / "latin.toml"
    path.write_bytes(b'name = "latin"\nbackend = "sqp"\ndescription = "caf\xe9"\n')
    with pytest.raises(ProblemError, match=r"latin.toml: \(file\): expected UTF-8 text, got 'byte 0xe9 at 49'"):
        load_preset(path)


def test_shipped_presets_pass_their_own_schema():
    for name in all_preset_names(include_generated=False):
        load_preset(ROOT / "solvers" / f"{name}.toml")


def test_native_schemas_come_from_the_solvers():
    """The known names are the installed solvers' own: a settings field added to the solver is known."""
    import clarabel
    import proxsuite

    from mpcbench.backends.ipopt import native_schema as ipopt_schema
    from mpcbench.backends.qp import clarabel as cl_module
    from mpcbench.backends.qp import proxqp as px_module

    assert set(cl_module.Adapter.native_schema()) >= {
        k
        for k, v in vars(type(clarabel.DefaultSettings())).items()
        if not k.startswith("_") and isinstance(getattr(clarabel.DefaultSettings(), k), (bool, int, float, str))
    }
    assert "eps_abs" in px_module.Adapter.native_schema() and hasattr(proxsuite.proxqp.Settings(), "eps_abs")
    ipopt = ipopt_schema()
    assert len(ipopt) > 200 and {"tol", "mu_strategy", "warm_start_init_point", "linear_solver"} <= set(ipopt)


def test_generated_presets_are_in_the_unknown_name_list(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "mpcbench", "run", "lemniscate", "--solver", "nosuch", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "expected a solver name (" in r.stderr and "sqp-qpsolvers-daqp" in r.stderr, r.stderr


def test_crosscheck_default_is_every_preset_including_generated(monkeypatch):
    import mpcbench.control.crosscheck as cc
    from mpcbench.spec.catalog import get_problem

    monkeypatch.setattr(cc, "availability", lambda preset: (False, "not run in this test"))
    res = cc.crosscheck(get_problem("lemniscate").replace(duration=0.3), "nominal-mpc", None, samples=2)
    assert set(res["backends"]) == set(all_preset_names()) - {"ipopt"}
    assert "sqp-qpsolvers-daqp" in res["backends"]


def test_qp_agreement_names_the_solvers_it_leaves_out():
    import qpsolvers

    from mpcbench.backends.presets import get_preset

    from mpcbench.spec.catalog import get_problem
    from mpcbench.control.crosscheck import CrossTolerance, qp_agreement, record_reference

    pb = get_problem("lemniscate").replace(duration=0.3)
    ctl, _, recorded = record_reference(pb, "nominal-mpc", None, get_preset("ipopt"), samples=2)
    qa = qp_agreement(ctl, recorded, CrossTolerance())
    compared = set(qa["solvers"])
    for name in qpsolvers.available_solvers:
        label = f"qpsolvers-{name}"
        assert (label in compared) != (label in qa["dropped"]), label  # compared or left out with a reason
    for label, why in qa["dropped"].items():
        assert why and label not in compared
    if "highs" in qpsolvers.available_solvers:
        assert "tight settings" in qa["dropped"]["qpsolvers-highs"]


def test_inaccurate_rule_is_written_where_users_read_it(tmp_path):
    """Not "out of iterations": the rule is "accuracy no longer improves".

    The same ``solvers`` call lists a broken user preset as INVALID with its one-line reason.
    """
    for path in sorted((ROOT / "solvers").glob("*.toml")):
        text = path.read_text()
        assert "out of iterations below this" not in text, path
        if "acceptable_tol" in text:
            assert "no longer improves" in text, path
    readme = (ROOT / "docs" / "presets.md").read_text()  # the presets page (README points to it)
    assert "no longer improves" in readme
    _write(tmp_path, "my-broken", SQP + 'max_iter = "many"\n')
    r = subprocess.run(
        [sys.executable, "-m", "mpcbench", "solvers", "--solvers-dir", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0 and "no longer improves" in r.stdout and "not usable" in r.stdout, r.stdout
    row = next(ln for ln in r.stdout.splitlines() if ln.startswith("my-broken"))
    assert "INVALID" in row and "options.max_iter: expected an integer >= 1" in row, row


def test_sqp_schema_covers_exactly_its_defaults():
    from mpcbench.backends import sqp

    # the C step's compiler flags have no default entry (unset: the build's own, not in any preset's settings)
    assert set(sqp.OPTIONS) - set(sqp.DEFAULT_OPTIONS) == {"c_optimize", "march_native"}
    assert set(sqp.DEFAULT_OPTIONS) <= set(sqp.OPTIONS)
    for name, value in sqp.DEFAULT_OPTIONS.items():
        assert sqp.OPTIONS[name].accepts(value), name


def test_crosscheck_output_names_the_qp_solvers_left_out(tmp_path):
    """The printed QP-agreement line says which solvers it left out and why."""
    import qpsolvers

    from mpcbench.backends.qp import agreement_solvers

    dropped = agreement_solvers()[1]
    if not dropped:
        pytest.skip(f"every QP solver here is compared ({qpsolvers.available_solvers})")
    text = (ROOT / "problems" / "lemniscate.toml").read_text().replace('id = "lemniscate"', 'id = "lem-short"')
    (tmp_path / "lem-short.toml").write_text(text.replace("[reference]", "duration = 0.5\n\n[reference]", 1))
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "mpcbench",
            "crosscheck",
            str(tmp_path / "lem-short.toml"),
            "--controller",
            "nominal-mpc",
            "--samples",
            "2",
            "--solvers",
            "sqp-osqp",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith("QP agreement"))
    for label, why in dropped.items():
        assert f"left out {label}: {why}" in line, line


def test_a_refused_preset_text_is_refused_on_every_path_with_one_message(tmp_path):
    """`SolverPreset.from_text` is the one parser and validator of a preset's text: the text it refuses is
    refused when the file is loaded, when a suite names the file (before it expands), by the dry run's
    estimate and by the cell that carries the text (its recorded error), always with the same line
    ``FILE: KEY: expected ..., got ...``."""
    from mpcbench.backends.base import SolverPreset
    from mpcbench.harness.plan import expand, suites
    from mpcbench.harness.plan.estimates import _spec_family
    from mpcbench.harness.run import cells

    path = tmp_path / "bad.toml"
    bad = (ROOT / "solvers" / "rti-osqp.toml").read_text().replace('name = "rti-osqp"', 'name = "bad"')
    bad = bad.replace("[options]\n", "[options]\nmax_iters = 3\n", 1)
    path.write_text(bad)
    with pytest.raises(ProblemError) as err:
        load_preset(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: options.max_iters: expected a known option (") and msg.endswith(", got 3")
    with pytest.raises(ProblemError) as err:
        SolverPreset.from_text(bad, str(path))
    assert str(err.value) == msg
    suite = tmp_path / "s.toml"
    suite.write_text(
        f'id = "s"\nproblems = ["lemniscate"]\ncontrollers = ["nominal-mpc"]\nsolvers = ["{path}"]\n'
        "timing = false\n[overrides]\nduration = [0.2]\n"
    )
    with pytest.raises(ProblemError) as err:
        suites.load_suite(str(suite))
    assert str(err.value) == msg
    # a cell planned from the valid file, then carrying the refused text (a changed file, a hand-made spec)
    path.write_text(bad.replace("max_iters = 3\n", ""))
    (cell,) = expand.expand(suites.load_suite(str(suite)))[0]
    assert cell.preset_file == str(path) and cells.preset_from_spec(cell).name == "bad"
    cell = cell.replace(preset_text=bad)
    with pytest.raises(ProblemError) as err:
        _spec_family(cell)
    assert str(err.value) == msg
    row = cells.execute(cell, in_child=False).row
    assert row["run_status"] == "error" and row["error"] == f"ProblemError: {msg}"
