"""CLI odds and ends: shipped data found from anywhere, tune-pid, listing commands, bad arguments."""
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from mpcbench.spec.catalog import get_problem
from mpcbench.control.tuning import pid_objective, tune_pid

ROOT = Path(__file__).resolve().parents[1]


def _run(args, cwd=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "mpcbench", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=timeout)


def test_shipped_problems_and_solvers_found_outside_checkout(tmp_path):
    code = ("from mpcbench.spec.catalog import index; import json; "
            "print(json.dumps([sorted(index('problems')), sorted(index('solvers'))]))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    problems, solvers = json.loads(r.stdout)
    assert {"lemniscate", "circle-1", "pool-figure"} <= set(problems) and len(problems) >= 9
    assert {"ipopt", "ipopt-plain", "sqp-osqp", "rti-clarabel", "cvxpy-osqp"} <= set(solvers)


def test_working_directory_problems_are_added(tmp_path):
    (tmp_path / "problems").mkdir()
    (tmp_path / "problems" / "my-helix.toml").write_text(
        'id = "my-helix"\ndescription = "user scenario"\n[reference]\nkind = "expression"\n'
        'x = "2*sin(0.3*t)"\ny = "2 - 2*cos(0.3*t)"\nz = "0.1*t"\npsi = "0.3*t"\n')
    r = _run(["problems"], cwd=tmp_path)
    assert r.returncode == 0 and "my-helix" in r.stdout and "lemniscate" in r.stdout


def test_solvers_lists_availability():
    r = _run(["solvers"])
    assert r.returncode == 0
    assert "sqp-osqp" in r.stdout and "ipopt" in r.stdout and "sqp-qpsolvers-" in r.stdout


@pytest.mark.parametrize("args,fragment", [
    (["run", "nosuch"], "expected a problem name"),
    (["run", "lemniscate", "--solver", "nosuch"], "expected a solver name"),
    (["run", "lemniscate", "--controller", "nominal-mpc", "--support-size", "20"], "only with a GP controller"),
    (["run", "lemniscate", "--controller", "offline-gp-mpc", "--support-size", "0"], "integer >= 1"),
    (["run", "missing.toml"], "expected an existing .toml file"),
    (["run", "lemniscate", "--solver", "sqp-qpsolvers-nosuchqp"], "unavailable"),
])
def test_bad_arguments_exit_2_one_line(tmp_path, args, fragment):
    r = _run(args + ["--out", str(tmp_path)])
    assert r.returncode == 2, r.stderr
    assert fragment in r.stderr and "Traceback" not in r.stderr
    assert not list(tmp_path.glob("*.json"))


def test_tune_pid_improves_the_objective():
    pb = get_problem("lemniscate").replace(duration=2.0, pid=None)
    gains, before, after = tune_pid(pb, maxiter=40)
    assert after < before
    assert pid_objective(pb, gains) == pytest.approx(after, rel=1e-9)   # the reported value is reproducible


def test_tune_pid_write_keeps_comments(tmp_path):
    src = ROOT / "problems" / "lemniscate.toml"
    f = tmp_path / "lemniscate-copy.toml"   # a problem's id is its file's stem
    shutil.copy(src, f)
    text = f.read_text().replace('id = "lemniscate"', 'id = "lemniscate-copy"')
    f.write_text(text.replace("[reference]", "duration = 1.0\n\n[reference]", 1))
    r = _run(["tune-pid", str(f), "--maxiter", "5", "--write"])
    assert r.returncode == 0, r.stderr
    out = f.read_text()
    assert "# [rad/s] pi/5" in out and "[pid]" in out and "kp = [" in out
    from mpcbench.spec.problem import load_problem
    assert load_problem(f).pid is not None


def test_missing_optional_backend_is_unavailable_with_reason(tmp_path):
    """With cvxpy not importable, its presets are listed as unavailable (with the pip fix), never a crash."""
    code = ("import sys; sys.modules['cvxpy'] = None\n"
            "from mpcbench.cli.main import main\n"
            "sys.exit(main(sys.argv[1:]))\n")
    r = subprocess.run([sys.executable, "-c", code, "solvers"], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith("cvxpy-osqp"))
    assert "no:" in line and "pip install 'mpcbench[cvxpy]'" in line
    assert any(ln.startswith("sqp-osqp") and " yes " in ln for ln in r.stdout.splitlines())
    r = subprocess.run([sys.executable, "-c", code, "run", "lemniscate", "--solver", "cvxpy-osqp", "--out",
                        str(tmp_path)], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 2 and "unavailable" in r.stderr and "Traceback" not in r.stderr


def test_runs_table_is_rendered_from_records(tmp_path):
    from mpcbench.studies.reproduce import render_runs_table
    from mpcbench.util.io import write_json
    from mpcbench.control.run import run_config
    res, _, _ = run_config(get_problem("lemniscate").replace(duration=0.5), "nominal-mpc", "rti-osqp")
    write_json(tmp_path / "rti-osqp.json", res)
    text = render_runs_table(tmp_path, "t")
    row = next(ln for ln in text.splitlines() if ln.startswith("| lemniscate"))
    assert "rti-osqp" in row and f"{res['metrics']['pos_rmse']:.5f}" in row and "linearize" in row
