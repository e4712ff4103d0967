"""CLI odds and ends: shipped data found from anywhere, tune-pid, listing commands, bad arguments."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from mpcbench.spec.catalog import get_problem
from mpcbench.control.tuning import pid_objective, tune_pid

ROOT = Path(__file__).resolve().parents[2]


def _run(args, cwd=None, timeout=300):
    return subprocess.run(
        [sys.executable, "-m", "mpcbench", *args], capture_output=True, text=True, cwd=cwd, timeout=timeout
    )


def test_shipped_problems_and_solvers_found_outside_checkout(tmp_path):
    code = (
        "from mpcbench.spec.catalog import index; import json; "
        "print(json.dumps([sorted(index('problems')), sorted(index('solvers'))]))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    problems, solvers = json.loads(r.stdout)
    assert {"lemniscate", "circle-1", "pool-figure"} <= set(problems) and len(problems) >= 9
    assert {"ipopt", "ipopt-plain", "sqp-osqp", "rti-clarabel", "cvxpy-osqp"} <= set(solvers)


def test_working_directory_problems_are_added(tmp_path):
    (tmp_path / "problems").mkdir()
    (tmp_path / "problems" / "my-helix.toml").write_text(
        'id = "my-helix"\ndescription = "user scenario"\n[reference]\nkind = "expression"\n'
        'x = "2*sin(0.3*t)"\ny = "2 - 2*cos(0.3*t)"\nz = "0.1*t"\npsi = "0.3*t"\n'
    )
    r = _run(["problems"], cwd=tmp_path)
    assert r.returncode == 0 and "my-helix" in r.stdout and "lemniscate" in r.stdout


def test_solvers_lists_availability():
    r = _run(["solvers"])
    assert r.returncode == 0
    assert "sqp-osqp" in r.stdout and "ipopt" in r.stdout and "sqp-qpsolvers-" in r.stdout


@pytest.mark.parametrize(
    "args,fragment",
    [
        (["run", "nosuch"], "expected a problem name"),
        (["run", "lemniscate", "--solver", "nosuch"], "expected a solver name"),
        (["run", "lemniscate", "--controller", "nominal-mpc", "--support-size", "20"], "only with a GP controller"),
        (["run", "lemniscate", "--controller", "offline-gp-mpc", "--support-size", "0"], "integer >= 1"),
        (["run", "missing.toml"], "expected an existing .toml file"),
        (["run", "lemniscate", "--solver", "sqp-qpsolvers-nosuchqp"], "unavailable"),
        # a solver with pid is refused like --support-size with nominal-mpc
        (["run", "lemniscate", "--controller", "pid", "--solver", "rti-osqp"], "--solver: expected only with an MPC"),
        # online M must exceed the online window: one line, not a traceback
        (
            ["run", "lemniscate", "--controller", "online-gp-mpc", "--support-size", "5"],
            "--support-size: expected more than gp.online_window = 5",
        ),
        (["run", "lemniscate", "--controller", "offline-gp-mpc", "--support-size", "101"], "at most gp.n_samples"),
    ],
)
def test_bad_arguments_exit_2_one_line(tmp_path, args, fragment):
    r = _run(args + ["--out", str(tmp_path)])
    assert r.returncode == 2, r.stderr
    assert fragment in r.stderr and "Traceback" not in r.stderr
    assert not list(tmp_path.glob("*.json"))
    assert r.stderr.count("\n") == 1 and not list(tmp_path.iterdir())


def test_support_size_capped_like_the_file(tmp_path):
    f = tmp_path / "big.toml"
    f.write_text('id = "big"\nduration = 0.1\n[reference]\nkind = "circle"\n[gp]\nn_samples = 5000\n')
    r = _run(["run", str(f), "--controller", "offline-gp-mpc", "--support-size", "501", "--out", str(tmp_path / "o")])
    assert r.returncode == 2 and "expected at most 500 (the documented limit), got 501" in r.stderr, r.stderr
    assert not (tmp_path / "o").exists()


def test_tune_pid_improves_the_objective():
    pb = get_problem("lemniscate").replace(duration=2.0, pid=None)
    gains, before, after = tune_pid(pb, maxiter=40)
    assert after < before
    assert pid_objective(pb, gains) == pytest.approx(after, rel=1e-9)  # the reported value is reproducible


def test_tune_pid_write_keeps_comments(tmp_path):
    src = ROOT / "problems" / "lemniscate.toml"
    f = tmp_path / "lemniscate-copy.toml"  # a problem's id is its file's stem
    shutil.copy(src, f)
    text = f.read_text().replace('id = "lemniscate"', 'id = "lemniscate-copy"')
    f.write_text(text.replace("[reference]", "duration = 1.0\n\n[reference]", 1))
    r = _run(["tune-pid", str(f), "--maxiter", "5", "--write", "--force"])
    assert r.returncode == 0, r.stderr
    out = f.read_text()
    assert "# [rad/s] pi/5" in out and "[pid]" in out and "kp = [" in out
    from mpcbench.spec.problem import load_problem

    assert load_problem(f).pid is not None


def test_missing_optional_backend_is_unavailable_with_reason(tmp_path):
    """With cvxpy not importable, its presets are listed as unavailable (with the pip fix), never a crash."""
    code = "import sys; sys.modules['cvxpy'] = None\nfrom mpcbench.cli.main import main\nsys.exit(main(sys.argv[1:]))\n"
    r = subprocess.run([sys.executable, "-c", code, "solvers"], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith("cvxpy-osqp"))
    assert "no:" in line and "pip install 'mpcbench[cvxpy]'" in line
    assert any(ln.startswith("sqp-osqp") and " yes " in ln for ln in r.stdout.splitlines())
    r = subprocess.run(
        [sys.executable, "-c", code, "run", "lemniscate", "--solver", "cvxpy-osqp", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert r.returncode == 2 and "unavailable" in r.stderr and "Traceback" not in r.stderr


# ---- listings, output paths, help texts, documented examples ----------------------------------------------
SHIPPED_LEMNISCATE = ROOT / "problems" / "lemniscate.toml"


def test_tune_pid_writes_a_copy_never_the_shipped_file(tmp_path):
    before = SHIPPED_LEMNISCATE.read_bytes()
    try:
        r = _run(["tune-pid", "lemniscate", "--maxiter", "2", "--write", "--force"], cwd=tmp_path)
        after = SHIPPED_LEMNISCATE.read_bytes()
    finally:
        SHIPPED_LEMNISCATE.write_bytes(before)  # (old code wrote here: keep the checkout intact)
    assert r.returncode == 0, r.stderr
    assert after == before
    copy = tmp_path / "problems" / "lemniscate.toml"
    assert "# wrote problems/lemniscate.toml" in r.stdout and "replaces the shipped 'lemniscate'" in r.stdout
    from mpcbench.spec.problem import load_problem

    text = copy.read_text()
    assert "# [rad/s] pi/5" in text and load_problem(copy).pid is not None


def test_tune_pid_refuses_the_shipped_directory_and_the_package(tmp_path):
    from mpcbench.spec.catalog import is_shipped

    if not is_shipped("problems", SHIPPED_LEMNISCATE):
        pytest.skip("mpcbench is imported from an installed copy: the checkout's problems/ is not the shipped one")
    before = SHIPPED_LEMNISCATE.read_bytes()
    try:  # from the checkout root, ./problems is the shipped directory
        r = _run(["tune-pid", "lemniscate", "--maxiter", "1", "--write"], cwd=ROOT)
        assert SHIPPED_LEMNISCATE.read_bytes() == before
    finally:
        SHIPPED_LEMNISCATE.write_bytes(before)
    assert r.returncode == 2 and "give --write PATH" in r.stderr and r.stderr.count("\n") == 1
    # the package the command itself imports from tmp_path (an installed copy in CI, the checkout here)
    pkg = subprocess.run(
        [sys.executable, "-c", "import mpcbench, os; print(os.path.dirname(mpcbench.__file__))"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    inside = Path(pkg) / "data" / "x.toml"
    r = _run(["tune-pid", "lemniscate", "--maxiter", "1", "--write", str(inside)], cwd=tmp_path)
    assert r.returncode == 2 and "outside the installed package" in r.stderr and not inside.exists()


def test_tune_pid_without_improvement_writes_only_with_force(tmp_path, monkeypatch, capsys):
    import mpcbench.control.tuning as tuning
    from mpcbench.cli.main import main

    f = tmp_path / "mine.toml"
    f.write_text('id = "mine"\nduration = 0.5\n[reference]\nkind = "circle"\n')
    original = f.read_text()
    monkeypatch.setattr(tuning, "tune_pid", lambda pb, maxiter: (tuning.default_pid(pb.vehicle), 0.25, 0.25))
    assert main(["tune-pid", str(f), "--write"]) == 1
    assert f.read_text() == original and "did not improve" in capsys.readouterr().err
    target = tmp_path / "elsewhere" / "mine.toml"
    assert main(["tune-pid", str(f), "--write", str(target), "--force"]) == 0
    assert f.read_text() == original and "[pid]" in target.read_text()
    assert f"# wrote {target}" in capsys.readouterr().out


def test_shadowing_is_shown_and_announced_once(tmp_path):
    (tmp_path / "problems").mkdir()
    shutil.copy(SHIPPED_LEMNISCATE, tmp_path / "problems" / "lemniscate.toml")
    with open(tmp_path / "problems" / "lemniscate.toml", "a") as fh:  # an identical copy replaces nothing
        fh.write("# my copy\n")
    extra = tmp_path / "more"
    extra.mkdir()
    (extra / "circle-1.toml").write_text('id = "circle-1"\n[reference]\nkind = "circle"\n')
    r = _run(["problems", "--problems-dir", str(extra)], cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    rows = {ln.split()[0]: ln for ln in r.stdout.splitlines()[2:]}
    assert "./problems (replaces shipped)" in rows["lemniscate"]
    assert f"--problems-dir {extra} (replaces shipped)" in rows["circle-1"]
    assert " shipped " in rows["l-shape"]
    notes = [ln for ln in r.stderr.splitlines() if ln.startswith("mpcbench: note:")]
    assert len(notes) == 2 and "replaces the shipped problem 'lemniscate'" in r.stderr
    sol = tmp_path / "mysolvers"
    sol.mkdir()
    shutil.copy(ROOT / "solvers" / "ipopt.toml", sol / "ipopt.toml")
    with open(sol / "ipopt.toml", "a") as fh:  # an identical copy replaces nothing
        fh.write("# my copy\n")
    r = _run(["solvers", "--solvers-dir", str(sol)], cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stderr.count("replaces the shipped solver 'ipopt'") == 1
    rows = {ln.split()[0]: ln for ln in r.stdout.splitlines()[2:] if ln.strip()}
    assert f"--solvers-dir {sol} (replaces shipped)" in rows["ipopt"] and " shipped " in rows["ipopt-plain"]


def test_listings_sort_naturally():
    from mpcbench.spec.catalog import index, natural_key

    problems, solvers = list(index("problems")), list(index("solvers"))
    assert problems.index("lemniscate") < problems.index("lemniscate-tv-offset") < problems.index("pool-circle")
    assert (
        solvers.index("ipopt")
        < solvers.index("ipopt-interp")
        < solvers.index("ipopt-plain")
        < solvers.index("ipopt-plain-adaptive-mu")
    )
    assert sorted(["circle-10", "circle-2", "lemniscate-tv", "lemniscate"], key=natural_key) == [
        "circle-2",
        "circle-10",
        "lemniscate",
        "lemniscate-tv",
    ]
    r = _run(["problems"])
    ids = [ln.split()[0] for ln in r.stdout.splitlines()[2:]]
    assert ids == problems


@pytest.mark.parametrize(
    "extra,fragment",
    [
        (["--out", "{tmp}/r.json"], "--out: expected a directory, got the existing file"),
        (["--json", "/proc/x.json"], "--json: expected a writable location"),
        (["--json", "{tmp}/r.json/x.json"], "under the file"),
        (["--steps-csv", "/proc/x.csv"], "--steps-csv: expected a writable location"),
        (["--json", "{tmp}"], "--json: expected a file path, got the existing directory"),
    ],
)
def test_run_checks_output_paths_before_running(tmp_path, extra, fragment):
    """A bad output path: one line, exit 2, nothing written, checked before the run (not a traceback after it)."""
    (tmp_path / "r.json").write_text("{}")
    args = [a.replace("{tmp}", str(tmp_path)) for a in extra]
    if "--out" not in args:
        args += ["--out", str(tmp_path / "out")]
    r = _run(["run", "lemniscate", "--controller", "pid", *args])
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and fragment in r.stderr, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json"] and (tmp_path / "r.json").read_text() == "{}"


def _docs_page(name: str) -> str:
    """A reference page under docs/ (the README links to each)."""
    return (ROOT / "docs" / name).read_text()


def test_readme_lists_every_flag_and_help_shows_defaults():
    import argparse

    from mpcbench.cli.main import _parser

    section = _docs_page("cli.md")
    sub = next(a for a in _parser()._actions if isinstance(a, argparse._SubParsersAction))
    missing = [
        f"{cmd} {opt}"
        for cmd, p in sub.choices.items()
        for a in p._actions
        for opt in a.option_strings
        if opt.startswith("--") and opt != "--help" and opt not in section
    ]
    assert not missing, f"docs/cli.md does not mention: {missing}"
    missing_cmds = [c for c in sub.choices if f"mpcbench {c}" not in section]
    assert not missing_cmds
    r = _run(["run", "--help"])
    help_text = " ".join(r.stdout.split())
    assert "(default: nominal-mpc)" in help_text and "(default: out)" in help_text
    assert "OUT/PROBLEM_CONTROLLER_SOLVER.json" in help_text
    r = _run(["tune-pid", "--help"])
    assert "(default: 300)" in " ".join(r.stdout.split())


def test_readme_documents_sinusoidal_me_and_null_refit(tmp_path):
    """The docs' sinusoidal example loads as written; ME is defined; gp_refit_ms is null without an online GP."""
    import re

    from mpcbench.spec.problem import load_problem

    text = _docs_page("problems.md")
    block = re.search(r"```toml\n(# sinusoidal current.*?)```", text, re.S).group(1)
    f = tmp_path / "wavy.toml"
    f.write_text('id = "wavy"\n[reference]\nkind = "circle"\n' + block)
    pb = load_problem(f)
    assert pb.disturbance.kind == "sinusoidal" and pb.disturbance.spec["wave"] == ["sin", "cos", "sin"]
    result = " ".join(_docs_page("cli.md").split())
    assert "ME (maximum error)" in result and "`null` without an online GP" in result
    from mpcbench.control.run import run_config

    res, _, _ = run_config(get_problem("lemniscate").replace(duration=0.2), "pid", None)
    assert res["gp_refit_ms"] is None  # what docs/cli.md says


def test_controller_names_defined_once():
    import importlib

    from mpcbench.control import controllers

    cli_main = importlib.import_module("mpcbench.cli.main")  # (mpcbench.cli.main the attribute is the function)
    assert controllers.CONTROLLER_NAMES == ("pid", "nominal-mpc", "offline-gp-mpc", "online-gp-mpc", "oracle-mpc")
    assert cli_main.CONTROLLER_NAMES is controllers.CONTROLLER_NAMES
    assert set(controllers.MPC_MODEL) == set(controllers.CONTROLLER_NAMES[1:])
    offenders = []
    for f in (ROOT / "mpcbench").rglob("*.py"):
        text = f.read_text()
        if f.name != "names.py" and '"offline-gp-mpc", "online-gp-mpc"' in text:
            offenders.append(f.relative_to(ROOT))
    assert not [o for o in offenders if o.parts[1] in ("cli", "spec", "control")], offenders


def test_atomic_write_defined_once():
    offenders = [
        f.relative_to(ROOT)
        for f in (ROOT / "mpcbench").rglob("*.py")
        if "os.replace(" in f.read_text() and f.relative_to(ROOT).as_posix() != "mpcbench/util/io.py"
    ]
    assert not offenders, f"atomic writes outside mpcbench/util/io.py: {offenders}"


def test_limit_threads_sets_and_keeps(tmp_path):
    env = {
        k: v
        for k, v in __import__("os").environ.items()
        if k not in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
    }
    code = (
        "import os, sys; import mpcbench.cli.main; "
        "print(os.environ['OMP_NUM_THREADS'], os.environ['OPENBLAS_NUM_THREADS'], os.environ['MKL_NUM_THREADS'])"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["1", "1", "1"]
    code = (
        "import os; from mpcbench.util.machine import limit_threads; "
        "a = limit_threads(); b = limit_threads(force=True); print(a['OMP_NUM_THREADS'], b['OMP_NUM_THREADS'])"
    )
    r = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env={**env, "OMP_NUM_THREADS": "4"}, cwd=tmp_path
    )
    assert r.stdout.split() == ["4", "1"], r.stderr
