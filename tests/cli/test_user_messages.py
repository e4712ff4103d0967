"""Issue 30 points 8-9: messages a new user met. Suite errors name the suite file and key; an INVALID file
fails `problems` and is never offered as a name; did-you-mean for names; log delimiter and case hints;
calibrate warns when its timings spread."""

from pathlib import Path

import pytest

from mpcbench.cli.main import main
from mpcbench.errors import ProblemError

ROOT = Path(__file__).resolve().parents[2]


def _err(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    return err


@pytest.fixture
def user_dir(tmp_path):
    d = tmp_path / "pd"
    d.mkdir()
    text = (ROOT / "problems" / "lemniscate.toml").read_text()
    lines = [ln for ln in text.splitlines() if not ln.startswith("id =")]
    (d / "survey-arc.toml").write_text('id = "survey-arc"\n' + "\n".join(lines) + "\n")
    (d / "broken.toml").write_text('id = "broken"\nduration = -1\n')
    return d


@pytest.mark.parametrize(
    "entry,key,got",
    [
        (
            'problems = ["../../../../etc/passwd.toml"]\ncontrollers = ["pid"]',
            "problems",
            "'../../../../etc/passwd.toml'",
        ),
        ('problems = ["lemniscate"]\ncontrollers = ["nominal-mpc"]\nsolvers = ["nope.toml"]', "solvers", "'nope.toml'"),
    ],
)
def test_suite_path_errors_name_the_suite_file_and_key(tmp_path, capsys, entry, key, got):
    """The first two printed only `nope.toml: expected an existing .toml file, got no such file`."""
    f = tmp_path / "mine.toml"
    f.write_text(f'id = "mine"\n{entry}\n')
    assert main(["bench", "--suite", str(f), "--dry-run", "--out", str(tmp_path / "o")]) == 2
    err = _err(capsys)
    assert err.startswith(f"mpcbench: error: {f}: {key}: expected ") and f"got {got} (no such file)" in err


def test_problems_exits_1_on_an_invalid_file_and_never_offers_it_as_a_name(tmp_path, capsys, user_dir):
    assert main(["problems", "--problems-dir", str(user_dir)]) == 1
    out = capsys.readouterr()
    assert "INVALID" in out.out and str(user_dir / "broken.toml") in out.err
    assert main(["run", "nosuch", "--problems-dir", str(user_dir)]) == 2
    err = _err(capsys)
    assert "survey-arc" in err and "broken" not in err


def test_did_you_mean_for_a_problem_and_a_condition(tmp_path, capsys, user_dir):
    assert main(["run", "survey-arcc", "--controller", "pid", "--problems-dir", str(user_dir)]) == 2
    assert _err(capsys).endswith("did you mean 'survey-arc'?")
    log = tmp_path / "x.csv"
    assert main(["record", "lemniscate", "--condition", "sensor-nosie", "--log", str(log)]) == 2
    assert _err(capsys).endswith("did you mean 'sensor-noise'?") and not log.exists()


def _parse(text: str):
    from mpcbench.spec.logs import parse_log
    from mpcbench.spec.catalog import get_problem

    pb = get_problem("lemniscate")
    v = pb.vehicle
    return parse_log(text, "mine.csv", v.kind, tuple(v.state_names), tuple(v.input_names), pb.dt, pb.thrust_limit)


def _header():
    from mpcbench.spec.catalog import get_problem

    v = get_problem("lemniscate").vehicle
    return ["t", *v.state_names, *v.input_names]


def test_a_semicolon_delimited_log_is_named_as_such():
    h = _header()
    text = ";".join(h) + "\n" + ";".join("0" for _ in h) + "\n"
    with pytest.raises(ProblemError) as e:
        _parse(text)
    msg = str(e.value)
    assert "semicolon-delimited" in msg and "comma" in msg and "no such column" not in msg


def test_a_header_in_another_case_says_names_are_case_sensitive():
    h = ["Psi" if c == "psi" else c for c in _header()]
    assert "Psi" in h
    with pytest.raises(ProblemError) as e:
        _parse(",".join(h) + "\n" + ",".join("0" for _ in h) + "\n")
    msg = str(e.value)
    assert "case-sensitive" in msg and "rename the column to 'psi'" in msg and "did you mean 'Psi'" not in msg


def test_calibrate_warns_when_min_and_median_differ_a_lot(tmp_path, capsys, monkeypatch):
    from mpcbench.harness.run import calibrate

    rec = {"value_ms": 16.5, "median_ms": 29.2, "repeats": 3, "workload": "w", "cpu": "c", "measured_at": "now"}
    rec |= {"probes_ms": [16.5, 16.6, 16.7, 16.8, 16.9], "spread": 0.02, "cpu_share": 0.99, "load_avg": 0.5}
    assert "1.77 x the minimum" in calibrate.spread_warning(rec, load=2.09)
    assert "load average of 2.09" in calibrate.spread_warning(rec, load=2.09)
    assert calibrate.spread_warning(dict(rec, median_ms=17.0), load=2.09) is None
    monkeypatch.setattr(calibrate, "measure", lambda repeats: rec)
    assert main(["calibrate", "--no-write"]) == 0
    assert "warning: the median 29.200 ms is 1.77 x the minimum 16.500 ms" in capsys.readouterr().err


def test_an_unknown_solver_in_a_pid_only_suite_names_the_suite_file_and_key(tmp_path, capsys):
    f = tmp_path / "mine.toml"
    f.write_text('id = "mine"\nproblems = ["lemniscate"]\ncontrollers = ["pid"]\nsolvers = ["ipoptt"]\n')
    assert main(["bench", "--suite", str(f), "--dry-run", "--out", str(tmp_path / "o")]) == 2
    err = _err(capsys)
    assert err.startswith(f"mpcbench: error: {f}: solvers: expected ") and "did you mean 'ipopt'?" in err
