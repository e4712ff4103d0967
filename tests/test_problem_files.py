"""Problem files: every shipped file loads; broken files give one clear line; derived velocities."""
import math
import subprocess
import sys

import numpy as np
import pytest

from mpcbench.spec.catalog import index
from mpcbench.errors import ProblemError
from mpcbench.spec.problem import R_PAPER, load_problem

SHIPPED = sorted(index("problems"))


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_files_load(name):
    pb = load_problem(index("problems")[name])
    assert pb.id == name
    assert pb.steps == round(pb.duration / pb.dt)
    assert np.all(np.isfinite(pb.reference.at([0.0, 1.0, 5.0])))


def test_all_nine_scenarios_shipped():
    assert {"circle-1", "circle-2", "l-shape", "lemniscate", "lemniscate-const", "lemniscate-tv",
            "lemniscate-tv-offset", "pool-circle", "pool-figure"} <= set(SHIPPED)


def test_minimal_file_gets_spec_defaults(tmp_path):
    f = tmp_path / "mini.toml"
    f.write_text('id = "mini"\n[reference]\nkind = "lemniscate"\n')
    pb = load_problem(f)
    assert (pb.duration, pb.dt, pb.horizon, pb.thrust_limit) == (10.0, 0.05, 5, 60.0)
    assert pb.Q == (10, 10, 10, 1, 0.1, 0.1, 0.1, 0.1) and pb.R == (1e-6,) * 6 and pb.Qend == pb.Q
    assert pb.velocity_limits == (2.5, 1.5, 1.0, math.pi / 2) and pb.plant_substeps == 10
    assert pb.disturbance.kind == "none" and pb.initial_state == (0.0,) * 8


def test_named_paper_R_and_qend_factor(tmp_path):
    f = tmp_path / "mini.toml"
    f.write_text('id = "mini"\n[reference]\nkind = "circle"\n[weights]\nR = "paper"\nQend = "3Q"\n')
    pb = load_problem(f)
    assert pb.R == (R_PAPER,) * 6 and pb.Qend == tuple(3 * q for q in pb.Q)


BROKEN = [
    ('[reference]\nkind = "circle"\n', "id", "a string"),
    ('id = "Bad_Id"\n[reference]\nkind = "circle"\n', "id", "kebab-case"),
    ('id = "a"\n', "reference", "a [reference] table"),
    ('id = "a"\ncolour = 3\n[reference]\nkind = "circle"\n', "colour", "no such key"),
    ('id = "a"\n[reference]\nkind = "spiral"\n', "reference.kind", 'one of "circle"'),
    ('id = "a"\n[reference]\nkind = "circle"\nradius = "big"\n', "reference.radius", "a number"),
    ('id = "a"\n[reference]\nkind = "circle"\nradiuss = 2\n', "reference.radiuss", "no such key"),
    ('id = "a"\ndt = 0\n[reference]\nkind = "circle"\n', "dt", "> 0"),
    ('id = "a"\ndt = -0.1\n[reference]\nkind = "circle"\n', "dt", "> 0"),
    ('id = "a"\nhorizon = 0\n[reference]\nkind = "circle"\n', "horizon", ">= 1"),
    ('id = "a"\nhorizon = 2.5\n[reference]\nkind = "circle"\n', "horizon", "an integer"),
    ('id = "a"\n[reference]\nkind = "circle"\n[weights]\nQ = [1, 1, 1, -1, 0, 0, 0, 0]\n', "weights.Q", ">= 0"),
    ('id = "a"\n[reference]\nkind = "circle"\n[weights]\nQ = [1, 1]\n', "weights.Q", "8 numbers"),
    ('id = "a"\n[reference]\nkind = "circle"\n[weights]\nR = -1\n', "weights.R", ">= 0"),
    ('id = "a"\n[reference]\nkind = "circle"\n[limits]\nthrust = -5\n', "limits.thrust", "> 0"),
    ('id = "a"\n[reference]\nkind = "circle"\n[limits]\nvelocity = [1, 1, -1, 1]\n', "limits.velocity", "> 0"),
    ('id = "a"\n[reference]\nkind = "expression"\nx = "t"\ny = "0"\nz = "0"\npsi = "__import__(\'os\')"\n',
     "reference.psi", "a valid expression"),
    ('id = "a"\n[reference]\nkind = "expression"\nx = "t"\ny = "0"\npsi = "0"\n', "reference.z", "missing"),
    ('id = "a"\n[reference]\nkind = "circle"\n[disturbance]\nkind = "constant"\nvalue = [1, 2]\n',
     "disturbance.value", "3 numbers"),
    ('id = "a"\n[reference]\nkind = "circle"\n[disturbance]\nkind = "sinusoidal"\namplitude = [1, 1, 1]\n'
     'wave = ["sin", "tan", "sin"]\n', "disturbance.wave", '"sin" / "cos"'),
    ('id = "a"\n[reference]\nkind = "circle"\n[disturbance]\nframe = "earth"\n', "disturbance.frame", "one of"),
    ('id = "a"\n[reference]\nkind = "circle"\n[gp]\nsupport_size = 500\n', "gp.support_size", "<= gp.n_samples"),
    ('id = "a"\ninitial_state = [0, 0, 0, 0, 9, 0, 0, 0]\n[reference]\nkind = "circle"\n', "initial_state",
     "<= limits.velocity"),
    ('id = "a"\n[reference\nkind = "circle"\n', "(syntax)", "valid TOML"),
    ('id = "a"\ndt = 0.3\nduration = 1.0\n[reference]\nkind = "circle"\n', "dt", "divides duration"),
    ('id = "a"\n[reference]\nkind = "expression"\nx = "t"\ny = "0"\nz = "0"\npsi = "log(t)"\n', "reference.psi",
     "finite over 0 <= t"),
    ('id = "a"\n[reference]\nkind = "expression"\nx = "sqrt(5 - t)"\ny = "0"\nz = "0"\npsi = "0"\n', "reference",
     "finite over 0 <= t"),
]


@pytest.mark.parametrize("text,key,expected", BROKEN, ids=[b[1] + ":" + b[2][:12] for b in BROKEN])
def test_broken_files_name_file_key_expectation(tmp_path, text, key, expected):
    f = tmp_path / "broken.toml"
    f.write_text(text)
    with pytest.raises(ProblemError) as ei:
        load_problem(f)
    msg = str(ei.value)
    assert msg.startswith(f"{f}: {key}: expected "), msg
    assert expected in msg and "\n" not in msg


def test_cli_bad_file_exits_2_with_one_line(tmp_path):
    f = tmp_path / "broken.toml"
    f.write_text('id = "a"\nhorizon = 0\n[reference]\nkind = "circle"\n')
    r = subprocess.run([sys.executable, "-m", "mpcbench", "run", str(f), "--out", str(tmp_path)],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and r.stderr.strip().count("\n") == 0
    assert "horizon: expected an integer >= 1, got 0" in r.stderr
    assert not list(tmp_path.glob("*.json"))


def _as_expression_file(tmp_path, name):
    """Write a shipped family scenario as an expression file with positions and yaw only."""
    pb = load_problem(index("problems")[name])
    fam = FAMILY_TEXT[name]
    f = tmp_path / f"{name}-expr.toml"
    f.write_text(f'id = "{name}-expr"\n[reference]\nkind = "expression"\n' +
                 "".join(f'{k} = "{v}"\n' for k, v in fam.items()))
    return pb, load_problem(f)


W = "(pi/5)"
FAMILY_TEXT = {
    "circle-1": {"x": f"2*sin({W}*t)", "y": f"2 - 2*cos({W}*t)", "z": "0.25*t", "psi": f"{W}*t"},
    "circle-2": {"x": f"3*sin({W}*t)", "y": f"3 - 3*cos({W}*t)", "z": "0.75*t", "psi": f"{W}*t"},
    "l-shape": {"x": "if_else(t < 5, 1.5*t, 7.5)", "y": "if_else(t < 5, 0, 1.5*(t - 5))",
                "z": "if_else(t < 5, 0.25*t, 0.75*t - 2.5)", "psi": "if_else(t < 5, 0, pi/2)"},
    "lemniscate": {"x": f"1.5*cos({W}*t) - 1.5", "y": f"cos({W}*t)*sin({W}*t)", "z": f"0.5*sin({W}*t)",
                   "psi": "0"},
    "lemniscate-const": {"x": f"1.5*cos({W}*t) - 1.5", "y": f"cos({W}*t)*sin({W}*t)", "z": "0.5*t", "psi": "0"},
    "lemniscate-tv": {"x": f"1.5*cos({W}*t) - 1.5", "y": f"cos({W}*t)*sin({W}*t)", "z": "0.5*t", "psi": "0"},
    "lemniscate-tv-offset": {"x": f"1.5*cos({W}*t)", "y": f"cos({W}*t)*sin({W}*t)", "z": "0.5*t + 0.5",
                             "psi": "0"},
}


@pytest.mark.parametrize("name", sorted(FAMILY_TEXT))
def test_derived_velocities_equal_papers(tmp_path, name):
    fam, expr = _as_expression_file(tmp_path, name)
    ts = np.concatenate([np.linspace(0, 4.9, 25), np.linspace(5.1, 9.95, 25)])   # away from the L-shape's corner
    np.testing.assert_allclose(expr.reference.at(ts), fam.reference.at(ts), atol=1e-12)
