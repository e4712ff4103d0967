"""The CI recipe's paired mode end to end: `benchmarks/regression_gate.sh --rerun CHECKOUT` benches the
baseline checkout and this code interleaved on a tiny suite. Unchanged code passes; the same code with
one preset slowed deliberately (its shipped options with OSQP asked for much more work: eps_abs 1e-10,
termination checked every iteration, 2000 polish refinements; 4.1x the median step of the interpreted
path the tests run (8.4 vs 2.0 ms per step, measured here with MPCBENCH_COMPILE=never), the same closed
loop (position RMSE equal to 1e-15 m, no failure); given to the change side with --solvers-dir: no hook
in mpcbench) fails and names that preset.

The recipe is given ``--include-busy`` (judge busy rows too) and ``--busy-retries 0`` so that a
moderately loaded machine still gives verdicts. On a heavily loaded one (1-minute load average above
the CPU count) the test is skipped, saying so: there the per-round ratios spread so far that 4 rounds
cannot show even this slowdown (measured on the shared 2-core machine at a load of about 12: the
slowed preset's median ratio 3.6 with a one-sided lower bound of 0.94), which is what the gate's
`undecided` exists for."""

import json
import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TINY = """id = "gate-tiny"
problems = ["lemniscate"]
controllers = ["pid", "nominal-mpc"]
solvers = ["rti-osqp"]
repeats = 4
timing = true
[machine]
cores = 1
[overrides]
duration = [2.0]
"""


def _gate(tmp_path, name, *change_args):
    env = dict(
        os.environ,
        MPCBENCH_GATE_SUITE=str(tmp_path / "gate-tiny.toml"),
        MPCBENCH_GATE_COMPARE_ARGS="--include-busy --bench-args=--busy-retries=0",
    )
    out = tmp_path / name
    cmd = ["bash", str(ROOT / "benchmarks" / "regression_gate.sh"), "--rerun", str(ROOT), str(out)]
    p = subprocess.run(cmd + (["--", *change_args] if change_args else []), env=env, capture_output=True, text=True)
    return p, out


@pytest.mark.alone
@pytest.mark.slow
def test_the_paired_recipe_passes_unchanged_code_and_fails_a_slowed_preset(tmp_path):
    load, ncpu = os.getloadavg()[0], os.cpu_count() or 1
    if load > ncpu:
        pytest.skip(f"load average {load:.1f} > {ncpu} CPUs: too busy for timing verdicts at 4 rounds")
    (tmp_path / "gate-tiny.toml").write_text(TINY)
    p, out = _gate(tmp_path, "same")
    assert p.returncode == 0, p.stdout + p.stderr
    assert "regression_gate: pass" in p.stdout and "paired: the rounds of interleaved session" in p.stdout
    order = json.loads((out / "change" / "paired.json").read_text())["order"]
    assert order == ["AB", "BA", "AB", "BA"]
    slow = tmp_path / "slow-solvers"
    slow.mkdir()
    text = (ROOT / "solvers" / "rti-osqp.toml").read_text()
    for a, b in (
        ("eps_abs = 1e-6 ", "eps_abs = 1e-10"),
        ("check_termination = 25", "check_termination = 1 "),
        ("polish_refine_iter = 3", "polish_refine_iter = 2000"),
    ):
        assert a in text
        text = text.replace(a, b)
    (slow / "rti-osqp.toml").write_text(text)
    p, out = _gate(tmp_path, "slowed", "--solvers-dir", str(slow))
    assert p.returncode == 1, p.stdout + p.stderr
    regs = json.loads((out / "compare.json").read_text())["regressions"]
    assert regs and all(r["category"] == "slower" and r["cell"]["solver"] == "rti-osqp" for r in regs), regs
    assert "slower: lemniscate | nominal-mpc | rti-osqp" in p.stdout


def test_each_side_imports_its_own_tree_even_from_another_checkouts_root(tmp_path):
    """`python -m mpcbench` run from a checkout's root would import that root's `mpcbench/` ahead of
    PYTHONPATH (the working directory comes first): the baseline side would silently run the change.
    A side's environment (`interleave.side_env`) puts its tree first for real (PYTHONSAFEPATH)."""
    import sys

    from mpcbench.harness.run.interleave import side_env

    for name in ("base", "change"):
        pkg = tmp_path / name / "mpcbench"
        pkg.mkdir(parents=True)
        (pkg / "__init__.py").write_text("")
        (pkg / "__main__.py").write_text(f"print({name!r})\n")
    cwd = tmp_path / "change"  # the user runs the gate from the change's checkout root
    for tree, want in (("base", "base"), ("change", "change")):
        env = side_env(str(tmp_path / tree))
        p = subprocess.run([sys.executable, "-m", "mpcbench"], cwd=cwd, env=env, capture_output=True, text=True)
        assert p.stdout.strip() == want, (tree, p.stdout, p.stderr)
    env = dict(side_env(str(tmp_path / "base")), PYTHONSAFEPATH="")  # without it: the working directory wins
    p = subprocess.run([sys.executable, "-m", "mpcbench"], cwd=cwd, env=env, capture_output=True, text=True)
    assert p.stdout.strip() == "change"
