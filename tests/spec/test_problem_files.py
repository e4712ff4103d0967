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
    assert {
        "circle-1",
        "circle-2",
        "l-shape",
        "lemniscate",
        "lemniscate-const",
        "lemniscate-tv",
        "lemniscate-tv-offset",
        "pool-circle",
        "pool-figure",
    } <= set(SHIPPED)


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
    (
        'id = "a"\n[reference]\nkind = "expression"\nx = "t"\ny = "0"\nz = "0"\npsi = "__import__(\'os\')"\n',
        "reference.psi",
        "a valid expression",
    ),
    ('id = "a"\n[reference]\nkind = "expression"\nx = "t"\ny = "0"\npsi = "0"\n', "reference.z", "missing"),
    (
        'id = "a"\n[reference]\nkind = "circle"\n[disturbance]\nkind = "constant"\nvalue = [1, 2]\n',
        "disturbance.value",
        "3 numbers",
    ),
    (
        'id = "a"\n[reference]\nkind = "circle"\n[disturbance]\nkind = "sinusoidal"\namplitude = [1, 1, 1]\n'
        'wave = ["sin", "tan", "sin"]\n',
        "disturbance.wave",
        '"sin" / "cos"',
    ),
    ('id = "a"\n[reference]\nkind = "circle"\n[disturbance]\nframe = "earth"\n', "disturbance.frame", "one of"),
    ('id = "a"\n[reference]\nkind = "circle"\n[gp]\nsupport_size = 500\n', "gp.support_size", "at most gp.n_samples"),
    (  # the offline points of online GP-MPC come from the training samples (`SupportPlan`)
        'id = "a"\n[reference]\nkind = "circle"\n[gp]\nn_samples = 30\nonline_offline = 31\n',
        "gp.online_offline",
        "the default M = 36 of online-gp-mpc fits (at most gp.n_samples + gp.online_window = 35",
    ),
    (
        'id = "a"\ninitial_state = [0, 0, 0, 0, 9, 0, 0, 0]\n[reference]\nkind = "circle"\n',
        "initial_state",
        "<= limits.velocity",
    ),
    ('id = "a"\n[reference\nkind = "circle"\n', "(syntax)", "valid TOML"),
    ('id = "a"\ndt = 0.3\nduration = 1.0\n[reference]\nkind = "circle"\n', "dt", "divides duration"),
    (
        'id = "a"\n[reference]\nkind = "expression"\nx = "t"\ny = "0"\nz = "0"\npsi = "log(t)"\n',
        "reference.psi",
        "finite over 0 <= t",
    ),
    (
        'id = "a"\n[reference]\nkind = "expression"\nx = "sqrt(5 - t)"\ny = "0"\nz = "0"\npsi = "0"\n',
        "reference",
        "finite over 0 <= t",
    ),
    # an unknown key names the nearest known one
    ('id = "a"\nduraton = 10.0\n[reference]\nkind = "circle"\n', "duraton", "did you mean duration?"),
    ('id = "a"\n[reference]\nkind = "circle"\n[gp]\nn_sample = 10\n', "gp.n_sample", "did you mean gp.n_samples?"),
    # absurd sizes are refused at load, before anything is allocated
    ('id = "a"\nhorizon = 1000000000\n[reference]\nkind = "circle"\n', "horizon", "an integer <= 200"),
    ('id = "a"\nduration = 1e7\ndt = 0.001\n[reference]\nkind = "circle"\n', "dt", "at most 1000000 control steps"),
    ('id = "a"\nduration = 1e300\ndt = 1e-300\n[reference]\nkind = "circle"\n', "dt", "at most 1000000 control"),
    ('id = "a"\n[reference]\nkind = "circle"\n[gp]\nn_samples = 10000000\n', "gp.n_samples", "an integer <= 5000"),
    ('id = "a"\n[reference]\nkind = "circle"\n[gp]\nsupport_size = 100000\n', "gp.support_size", "an integer <= 500"),
    ('id = "a"\n[reference]\nkind = "circle"\n[gp]\nonline_window = 100000\n', "gp.online_window", "an integer <= 500"),
    (
        'id = "a"\n[reference]\nkind = "circle"\n[sim]\nplant_substeps = 100000000\n',
        "sim.plant_substeps",
        "an integer <= 1000",
    ),
    ('id = "a"\n[reference]\nkind = "circle"\n[gp]\nrestarts = 100000\n', "gp.restarts", "an integer <= 100"),
]


@pytest.mark.parametrize("text,key,expected", BROKEN, ids=[b[1] + ":" + b[2][:12] for b in BROKEN])
def test_broken_files_name_file_key_expectation(tmp_path, text, key, expected):
    f = tmp_path / "a.toml"  # id "a" where a file has one: only the mistake under test is reported
    f.write_text(text)
    with pytest.raises(ProblemError) as ei:
        load_problem(f)
    msg = str(ei.value)
    assert msg.startswith(f"{f}: {key}: expected "), msg
    assert expected in msg and "\n" not in msg


def test_cli_bad_file_exits_2_with_one_line(tmp_path):
    f = tmp_path / "broken.toml"
    f.write_text('id = "a"\nhorizon = 0\n[reference]\nkind = "circle"\n')
    r = subprocess.run(
        [sys.executable, "-m", "mpcbench", "run", str(f), "--out", str(tmp_path)], capture_output=True, text=True
    )
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and r.stderr.strip().count("\n") == 0
    assert "horizon: expected an integer >= 1, got 0" in r.stderr
    assert not list(tmp_path.glob("*.json"))


def _as_expression_file(tmp_path, name):
    """Write a shipped family scenario as an expression file with positions and yaw only."""
    pb = load_problem(index("problems")[name])
    fam = FAMILY_TEXT[name]
    f = tmp_path / f"{name}-expr.toml"
    f.write_text(
        f'id = "{name}-expr"\n[reference]\nkind = "expression"\n' + "".join(f'{k} = "{v}"\n' for k, v in fam.items())
    )
    return pb, load_problem(f)


W = "(pi/5)"
FAMILY_TEXT = {
    "circle-1": {"x": f"2*sin({W}*t)", "y": f"2 - 2*cos({W}*t)", "z": "0.25*t", "psi": f"{W}*t"},
    "circle-2": {"x": f"3*sin({W}*t)", "y": f"3 - 3*cos({W}*t)", "z": "0.75*t", "psi": f"{W}*t"},
    "l-shape": {
        "x": "if_else(t < 5, 1.5*t, 7.5)",
        "y": "if_else(t < 5, 0, 1.5*(t - 5))",
        "z": "if_else(t < 5, 0.25*t, 0.75*t - 2.5)",
        "psi": "if_else(t < 5, 0, pi/2)",
    },
    "lemniscate": {"x": f"1.5*cos({W}*t) - 1.5", "y": f"cos({W}*t)*sin({W}*t)", "z": f"0.5*sin({W}*t)", "psi": "0"},
    "lemniscate-const": {"x": f"1.5*cos({W}*t) - 1.5", "y": f"cos({W}*t)*sin({W}*t)", "z": "0.5*t", "psi": "0"},
    "lemniscate-tv": {"x": f"1.5*cos({W}*t) - 1.5", "y": f"cos({W}*t)*sin({W}*t)", "z": "0.5*t", "psi": "0"},
    "lemniscate-tv-offset": {"x": f"1.5*cos({W}*t)", "y": f"cos({W}*t)*sin({W}*t)", "z": "0.5*t + 0.5", "psi": "0"},
}


@pytest.mark.parametrize("name", sorted(FAMILY_TEXT))
def test_derived_velocities_equal_papers(tmp_path, name):
    fam, expr = _as_expression_file(tmp_path, name)
    ts = np.concatenate([np.linspace(0, 4.9, 25), np.linspace(5.1, 9.95, 25)])  # away from the L-shape's corner
    np.testing.assert_allclose(expr.reference.at(ts), fam.reference.at(ts), atol=1e-12)


# ---- upper limits, ids equal to file names, problem records --------------------------------------------------------
def _cli(args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "mpcbench", *args], capture_output=True, text=True, cwd=cwd, timeout=300
    )


def test_not_utf8_is_one_line(tmp_path):
    f = tmp_path / "a.toml"
    f.write_bytes('id = "a"\ndescription = "caf\u00e9"\n[reference]\nkind = "circle"\n'.encode("latin-1"))
    with pytest.raises(ProblemError) as ei:
        load_problem(f)
    assert str(ei.value).startswith(f"{f}: (encoding): expected UTF-8 text, got 'byte 0xe9 at offset 27")
    r = _cli(["run", str(f), "--out", str(tmp_path / "out")])
    assert r.returncode == 2 and "Traceback" not in r.stderr and r.stderr.count("\n") == 1
    assert "(encoding): expected UTF-8 text" in r.stderr and not (tmp_path / "out").exists()


def test_absurd_horizon_refused_by_cli_without_running(tmp_path):
    f = tmp_path / "a.toml"
    f.write_text('id = "a"\nhorizon = 1000000000\n[reference]\nkind = "circle"\n')
    r = _cli(["run", str(f), "--out", str(tmp_path / "out")])
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert f"{f}: horizon: expected an integer <= 200" in r.stderr and not (tmp_path / "out").exists()


def test_id_must_equal_file_stem(tmp_path):
    """Listed under the file name but run under the id: refused, as presets are."""
    f = tmp_path / "helix.toml"
    f.write_text('id = "my-helix"\n[reference]\nkind = "circle"\n')
    with pytest.raises(ProblemError) as ei:
        load_problem(f)
    assert str(ei.value).startswith(f"{f}: id: expected the file's stem 'helix'") and "got 'my-helix'" in str(ei.value)
    (tmp_path / "problems").mkdir()
    f.rename(tmp_path / "problems" / "helix.toml")
    r = _cli(["run", "helix", "--out", str(tmp_path / "out")], cwd=tmp_path)
    assert r.returncode == 2 and "id: expected the file's stem 'helix'" in r.stderr and r.stderr.count("\n") == 1
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("name", SHIPPED)
def test_record_round_trips_through_json(name):
    """problem_record is plain JSON and rebuilds the same problem."""
    import json

    from mpcbench.spec.problem import problem_from_record, problem_record

    pb = load_problem(index("problems")[name])
    rec = problem_record(pb)
    logs = {lg.name: lg.text for lg in pb.gp.data} or None  # a record names its logs by hash only
    back = problem_from_record(json.loads(json.dumps(rec)), logs=logs)
    assert problem_record(back) == rec
    ts = np.linspace(0, pb.duration, 41)
    np.testing.assert_array_equal(back.reference.at(ts), pb.reference.at(ts))
    np.testing.assert_array_equal(
        np.asarray(back.disturbance.fun(ts.reshape(1, -1))), np.asarray(pb.disturbance.fun(ts.reshape(1, -1)))
    )
    assert (back.vehicle.params, back.Q, back.R, back.Qend, back.pid, back.gp, back.noise_std) == (
        pb.vehicle.params,
        pb.Q,
        pb.R,
        pb.Qend,
        pb.pid,
        pb.gp,
        pb.noise_std,
    )


def test_record_has_every_parameter_and_is_canonical(tmp_path):
    from mpcbench.spec.problem import problem_record

    pb = load_problem(index("problems")["lemniscate-tv"])
    rec = problem_record(pb)
    assert rec["reference"] == {
        "kind": "lemniscate",
        "omega": pytest.approx(math.pi / 5),
        "x_amplitude": 1.5,
        "x_offset": -1.5,
        "depth": "ramp",
        "depth_amplitude": 0.5,
        "depth_rate": 0.5,
        "depth_offset": 0.0,
    }
    dist = rec["disturbance"]
    assert dist["kind"] == "sinusoidal" and dist["omega"] == 1.0 and len(dist["amplitude"]) == 3
    assert set(rec) >= {"vehicle_params", "weights", "limits", "sensor", "sim", "gp"}
    assert rec["vehicle_params"]["m11"] == 9.9 and rec["gp"]["n_samples"] == 100
    # same problem written two ways (comments, omitted defaults, ints for floats) -> the same record
    a, b = tmp_path / "p.toml", tmp_path / "q" / "p.toml"
    b.parent.mkdir()
    a.write_text('id = "p"\n[reference]\nkind = "expression"\nx = "t"\ny = "0"\nz = 0\npsi = "0"\n')
    b.write_text(
        '# a comment\nid = "p"\nhorizon = 5\ndt = 0.05\n[reference]\nkind = "expression"\n'
        'x = "t"\ny = "0"\nz = 0.0\npsi = "0"\n[weights]\nR = 1e-6\nQend = "1Q"\n'
    )
    pa, pb_ = load_problem(a), load_problem(b)
    assert problem_record(pa) == problem_record(pb_)
    assert pa.sha256 != pb_.sha256 and pa.source != pb_.source


def test_source_is_absolute_and_hash_is_of_the_bytes(tmp_path, monkeypatch):
    import hashlib

    f = tmp_path / "mini.toml"
    f.write_text('id = "mini"\n[reference]\nkind = "circle"\n')
    monkeypatch.chdir(tmp_path)
    pb = load_problem("mini.toml")
    assert pb.source == str(f.resolve()) and pb.sha256 == hashlib.sha256(f.read_bytes()).hexdigest()
    s = pb.settings()
    assert (s["source"], s["sha256"]) == (pb.source, pb.sha256) and s["record"]["id"] == "mini"
