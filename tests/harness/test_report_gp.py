"""The report's GP model section: the fits the cells used, and a flag when cells of one configuration
and GP seed used different fits (from the store's gp_* columns alone)."""

import json

from mpcbench.harness.report.render import build
from mpcbench.harness.store.reader import load_store
from storegen import row, write_store


def _h(sf2_0):
    return json.dumps(
        {"lengthscales": [[1.0, 2.0]], "sf2": [sf2_0], "sn2": [1e-3]}, sort_keys=True, separators=(",", ":")
    )


def test_gp_section_lists_fits_and_flags_differing_ones(tmp_path):
    gp = dict(
        gp_data_sha256="d" * 64, gp_lml=12.5, gp_fit_cache="miss", gp_fit_warnings="output 0: sf2 at its upper bound"
    )
    rows = [
        row(
            controller="offline-gp-mpc",
            solver="ipopt",
            M=20,
            repeat=0,
            gp_hyper=_h(2.0),
            gp_model_sha256="a" * 64,
            **gp,
        ),
        row(
            controller="offline-gp-mpc",
            solver="ipopt",
            M=20,
            repeat=1,
            gp_hyper=_h(2.0),
            gp_model_sha256="a" * 64,
            **gp,
        ),
        row(
            controller="offline-gp-mpc",
            solver="sqp-osqp",
            M=20,
            repeat=0,
            gp_hyper=_h(2.0),
            gp_model_sha256="a" * 64,
            **gp,
        ),
        row(
            controller="offline-gp-mpc",
            solver="sqp-osqp",
            M=20,
            repeat=1,
            gp_hyper=_h(2.01),
            gp_model_sha256="b" * 64,
            **gp,
        ),
        row(controller="nominal-mpc", solver="ipopt", M=None),
    ]
    md, _ = build(load_store(write_store(tmp_path / "s", rows)))
    sec = md[md.index("## The learned GP model") :]
    sec = sec[: sec.index("\n## ", 5)]
    fits = [ln for ln in sec.splitlines() if ln.startswith("| lemniscate | 0 | dddddddddddd |")]
    assert len(fits) == 2 and {ln.split(" | ")[3] for ln in fits} == {"3", "1"}  # cells per fit
    assert "| 2, 2.01 |" not in sec and "output 0: sf2 at its upper bound" in sec
    flag = [ln for ln in sec.splitlines() if ln.startswith("| lemniscate | offline-gp-mpc / sqp-osqp")]
    assert len(flag) == 1 and "| 2 | 2 | 4.98e-03 | 1 |" in flag[0], flag  # 2 cells, 2 fits, sf2: 0.01 / 2.01
    assert "FLAG: cells of one configuration" in sec
    assert not any("offline-gp-mpc / ipopt" in ln for ln in sec.splitlines() if ln.startswith("| lemniscate |"))


def test_gp_section_for_a_store_without_model_columns(tmp_path):
    md, _ = build(load_store(write_store(tmp_path / "s", [row(controller="offline-gp-mpc", M=20)])))
    assert "record no fitted model" in md
    md, _ = build(load_store(write_store(tmp_path / "t", [row(controller="nominal-mpc", M=None)])))
    assert "## The learned GP model" not in md
