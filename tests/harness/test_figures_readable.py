"""The report's figures read as a reader needs them: checked on the matplotlib artists (axis scales and
limits, tick labels, legends, marked points) for the shipped stores and a one-M, one-problem user store."""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from types import SimpleNamespace

import matplotlib
import numpy as np
import pytest

from mpcbench.harness.report import figures as F
from mpcbench.harness.report.render import build
from mpcbench.harness.report.context import LADDER_MS, Ctx
from mpcbench.harness.store.reader import load_store
from tests.storegen import ROOT, row, write_store

matplotlib.use("Agg")
import matplotlib.pyplot as plt

SHIPPED = [d for d in ("reports/latest", "reports/paper", "reports/speed") if (ROOT / d / "runs.csv").is_file()]


def _figs(store_dir):
    store = load_store(store_dir)
    return Ctx(store), build(store)


def _pareto(spec):
    return F.pareto_fig(spec[1], spec[2], LADDER_MS, **(spec[3] if len(spec) > 3 else {}))


def _legend_texts(fig) -> list[str]:
    return [t.get_text() for leg in fig.legends for t in leg.get_texts()]


def _visible_ticklabels(ax, axis="y") -> list[str]:
    a = getattr(ax, f"{axis}axis")
    lo, hi = sorted(getattr(ax, f"get_{axis}lim")())
    return [t.get_text() for t, v in zip(a.get_ticklabels(), a.get_ticklocs()) if lo <= v <= hi and t.get_text()]


def _inside_figure(fig) -> None:
    """Every non-empty text of every axes (labels, tick labels, title) is inside the figure."""
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    W, H = fig.bbox.width, fig.bbox.height
    for ax in fig.axes:
        texts = [ax.xaxis.label, ax.yaxis.label, ax.title]
        for name in ("x", "y"):  # the tick labels drawn: those of ticks inside the view limits
            a, (lo, hi) = getattr(ax, f"{name}axis"), sorted(getattr(ax, f"get_{name}lim")())
            texts += [t for t, v in zip(a.get_ticklabels(), a.get_ticklocs()) if lo <= v <= hi]
        for t in texts:
            if not t.get_text() or not t.get_visible():
                continue
            bb = t.get_window_extent(r)
            assert bb.x0 >= -1 and bb.y0 >= -1 and bb.x1 <= W + 1 and bb.y1 <= H + 1, (t.get_text(), bb, W, H)


def _check_sweep(series):
    fig = F.sweep_fig(series)
    a1, a2 = fig.axes[:2]
    Ms = sorted({m for pts in series.values() for m, _, _ in pts})
    for ax, vals in (
        (a1, [r for p in series.values() for _, r, _ in p]),
        (a2, [t for p in series.values() for _, _, t in p]),
    ):
        assert ax.get_yscale() == "log"
        lo, hi = ax.get_ylim()
        assert lo <= min(vals) and max(vals) <= hi
        assert len(_visible_ticklabels(ax)) >= 2, _visible_ticklabels(ax)  # a readable scale, not one tick
        assert list(ax.get_xticks()) == Ms and [t.get_text() for t in ax.get_xticklabels()] == [str(m) for m in Ms]
        xlo, xhi = ax.get_xlim()
        assert xlo < Ms[0] and Ms[-1] < xhi
    _inside_figure(fig)
    plt.close(fig)


def _check_pareto(ctx, spec):
    fig = _pareto(spec)
    ax = fig.axes[0]
    texts = _legend_texts(fig)
    extra = spec[3]
    # the deadline: red, labelled in the legend; every other ladder line labelled on the axes
    if ctx.deadline is not None:
        dl = [ln for ln in ax.get_lines() if ln.get_gid() == "deadline"]
        assert len(dl) == 1 and dl[0].get_xdata()[0] == pytest.approx(ctx.deadline)
        assert any(t.startswith(f"deadline {ctx.deadline:g} ms") for t in texts), texts
    labels = {t.get_text() for t in ax.texts if t.get_gid() in ("ladder-label", "deadline-label")}
    assert {f"{d:g} ms" for d in LADDER_MS} <= labels
    # the chosen configuration: marked where select's choice is, named in the legend
    sel = ctx.select(ctx.deadline) if ctx.deadline is not None else None
    if sel is not None and sel.choice is not None:
        ch = [c for c in ax.collections if c.get_gid() == "chosen"]
        assert len(ch) == 1
        x, y = ch[0].get_offsets()[0]
        pt = next(p for p in spec[1] if p["label"] == sel.choice.label)  # its place on the figure's axes
        assert x == pytest.approx(sel.choice.cycle_p99_max) and y == pytest.approx(pt["score"])
        assert any(sel.choice.label in t and t.startswith("chosen") for t in texts), texts
    # marker size: a legend entry per M shown
    Ms = sorted({p["M"] for p in spec[1] + extra["failed"] if p.get("M") is not None})
    assert Ms and all(f"M = {m}" in texts for m in (Ms if len(Ms) <= 4 else [Ms[0], Ms[-1]])), texts
    # failed configurations: greyed, with why
    if ctx.clean is not None and ctx.clean.rejected:
        assert any(t.startswith("failed (grey)") for t in texts), texts
        shown = [c for c in ax.collections if c.get_gid() == "failed"]
        note = [t for t in ax.texts if t.get_gid() == "failed-unplotted"]
        n_note = int(note[0].get_text().split()[0]) if note else 0
        assert len(shown) + n_note == len(ctx.clean.rejected)
        whys = {t.get_text() for t in ax.texts if t.get_gid() == "failed-why"}
        assert whys <= {c.criterion for c in ctx.clean.rejected} and (whys or n_note)
    _inside_figure(fig)
    plt.close(fig)


@pytest.mark.parametrize("store", SHIPPED)
def test_shipped_store_figures(store):
    ctx, (_, figs) = _figs(ROOT / store)
    assert figs, store
    if "sweep.png" in figs:
        _check_sweep(figs["sweep.png"][1])
    if "pareto.png" in figs:
        _check_pareto(ctx, figs["pareto.png"])


USER_PROBLEM = """id = "my-pond"
description = "a user's own problem (no [paper] table)"
"""


def _user_store(tmp_path) -> Path:
    rows = [
        row(
            problem="my-pond",
            controller="offline-gp-mpc",
            solver="ipopt",
            M=20,
            pos_rmse=0.021,
            cycle_ms_p99=6.0,
            cycle_ms_median=3.0,
        ),
        row(
            problem="my-pond",
            controller="offline-gp-mpc",
            solver="rti-osqp",
            M=20,
            pos_rmse=0.0215,
            cycle_ms_p99=1.2,
            cycle_ms_median=0.8,
        ),
        row(
            problem="my-pond",
            controller="offline-gp-mpc",
            solver="sqp-osqp",
            M=20,
            pos_rmse=0.30,
            failures=3,
            cycle_ms_p99=3.0,
        ),
        row(problem="my-pond", controller="nominal-mpc", solver="ipopt", M=None, pos_rmse=0.05, cycle_ms_p99=2.0),
    ]
    st = write_store(tmp_path / "user", rows, problems=(), suite='id = "mine"\n[select]\ndeadline_ms = 25.0\n')
    (st / "inputs" / "problems" / "my-pond.toml").write_text(USER_PROBLEM, encoding="utf-8")
    return st


def test_one_m_one_problem_user_store(tmp_path):
    st = _user_store(tmp_path)
    ctx, (text, figs) = _figs(st)
    assert set(figs) == {"sweep.png", "pareto.png"}
    _check_sweep(figs["sweep.png"][1])
    _check_pareto(ctx, figs["pareto.png"])
    fig = F.sweep_fig(figs["sweep.png"][1])
    assert [t.get_text() for t in fig.axes[0].get_xticklabels()] == ["20"]  # not 19.0 ... 21.0
    plt.close(fig)
    concl = text.split("## What to conclude", 1)[1]
    assert "GP correction" in concl and "40%" not in concl and "paper" not in concl


def test_paper_store_conclusion_keeps_the_claim():
    if "reports/paper" not in SHIPPED:
        pytest.skip("no reports/paper store")
    _, (text, _) = _figs(ROOT / "reports/paper")
    concl = text.split("## What to conclude", 1)[1]
    assert "GP correction" not in concl or "40%" in concl


def test_sweep_log_axis_keeps_small_differences_visible():
    """A failed configuration's 0.30 m does not flatten the 0.007-0.035 m ones: on the log axis their
    spread takes a visible share of the height."""
    series = {
        ("offline-gp-mpc", "ipopt"): [(10, 0.035, 5.0), (20, 0.02, 6.0), (40, 0.007, 8.0)],
        ("offline-gp-mpc", "sqp-osqp"): [(10, 0.30, 3.0), (20, 0.30, 3.5), (40, 0.29, 4.0)],
    }
    fig = F.sweep_fig(series)
    ax = fig.axes[0]
    lo, hi = ax.get_ylim()
    share = (math.log(0.035) - math.log(0.007)) / (math.log(hi) - math.log(lo))
    assert share > 0.3, share
    plt.close(fig)


def test_3d_path_tick_labels_do_not_overlap():
    from mpcbench.spec.catalog import get_problem
    from mpcbench.control.plots import run_fig

    pb = get_problem("lemniscate")
    assert pb.vehicle.heave
    t = np.arange(0, pb.duration + 1e-9, pb.dt)
    Xref = np.zeros((len(t), pb.vehicle.nx))
    Xref[:, 0], Xref[:, 1], Xref[:, 2] = 4 * np.sin(0.3 * t), 2 * np.sin(0.6 * t), 0.05 * t / t[-1]
    X = np.vstack([Xref + 0.01, Xref[-1:]])
    log = SimpleNamespace(X=X, Xref=Xref, t=t)
    fig = run_fig(pb, {"offline-gp-mpc": log})
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    ax = fig.axes[0]
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        boxes = [lb.get_window_extent(r) for lb in axis.get_ticklabels() if lb.get_text() and lb.get_visible()]
        assert len(boxes) >= 2
        for a, b in itertools.combinations(boxes, 2):
            assert not a.overlaps(b), (axis.axis_name, [lb.get_text() for lb in axis.get_ticklabels()])
    plt.close(fig)


def _facecolours(fig) -> dict:
    """legend label -> RGBA of every legend entry drawn as a square (the presets)."""
    out = {}
    for leg in fig.legends:
        for h, t in zip(leg.legend_handles, leg.get_texts()):
            if getattr(h, "get_marker", lambda: None)() == "s":
                out[t.get_text()] = tuple(matplotlib.colors.to_rgba(h.get_color()))
    return out


def test_one_colour_per_preset_in_every_figure_and_pid_labelled_in_pareto(tmp_path):
    """Issue 30 point 10: ipopt was orange in pareto.png and blue in sweep.png; pid had an unlabelled blue square
    and no controller entry."""
    rows = [
        row(controller="offline-gp-mpc", solver=s, M=M, pos_rmse=0.01 + 0.001 * i, cycle_ms_p99=1.0 + i)
        for i, (s, M) in enumerate(itertools.product(("ipopt", "rti-osqp", "sqp-osqp"), (10, 20)))
    ]
    rows += [row(controller="nominal-mpc", solver="ipopt", M=None, pos_rmse=0.03, cycle_ms_p99=0.9)]
    rows += [row(controller="pid", solver="", M=None, pos_rmse=0.05, cycle_ms_p99=0.01)]
    # rti-osqp only in the sweep (sqp-osqp / rti-osqp in both): the sweep draws a subset of the pareto's presets
    st = write_store(tmp_path / "s", rows, suite='id = "mine"\n[select]\ndeadline_ms = 25.0\n')
    store = load_store(st)
    _, figs = build(store)
    colours = F.preset_colours({r.get("solver") or "" for r in store.runs})
    pareto = F.pareto_fig(*figs["pareto.png"][1:3], LADDER_MS, colours=colours, **figs["pareto.png"][3])
    sweep = F.sweep_fig(figs["sweep.png"][1], colours)
    texts = _legend_texts(pareto)
    assert "" not in texts and F.NO_PRESET in texts and "pid" in texts  # pid: its preset square and its marker
    pc = _facecolours(pareto)
    assert set(pc) >= {"ipopt", "rti-osqp", "sqp-osqp", F.NO_PRESET}
    assert len(set(pc.values())) == len(pc)  # distinct
    for line in sweep.axes[0].get_lines():  # every sweep line is in its preset's pareto colour
        preset = line.get_label().split(" / ")[1]
        assert tuple(matplotlib.colors.to_rgba(line.get_color())) == pc[preset], preset
    # a figure drawn with a subset of the presets keeps the mapping: the same function, the same colours
    sub = {k: v for k, v in figs["sweep.png"][1].items() if k[1] == "sqp-osqp"}
    only = F.sweep_fig(sub, colours)
    assert tuple(matplotlib.colors.to_rgba(only.axes[0].get_lines()[0].get_color())) == pc["sqp-osqp"]
    for f in (pareto, sweep, only):
        plt.close(f)
    # and the report's own figures use that mapping (write_report passes it)
    from mpcbench.harness.report.render import write_report

    assert any(p.name == "pareto.png" for p in write_report(st))
