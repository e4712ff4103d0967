"""The report's figures (PNG, matplotlib Agg), byte-reproducible: fixed size, dpi and metadata.

Same inputs, same bytes: no timestamps or software tag in the PNG, a fixed figure size
(no tight bounding box search), and every series plotted in sorted order.
"""
from __future__ import annotations

from mpcbench.util.io import atomic_path  # noqa: E402

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

DPI = 100
CONTROLLER_MARKERS = {"nominal-mpc": "D", "offline-gp-mpc": "o", "online-gp-mpc": "^", "oracle-mpc": "s"}
CONTROLLER_LINES = {"nominal-mpc": ":", "offline-gp-mpc": "-", "online-gp-mpc": "--", "oracle-mpc": "-."}


def _colours(names: list[str]) -> dict:
    cmap = plt.get_cmap("tab10" if len(names) <= 10 else "tab20")
    return {n: cmap(i % cmap.N) for i, n in enumerate(sorted(names))}


def save(fig, path) -> None:
    """PNG without metadata that changes between runs, written atomically."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=DPI, metadata={"Software": None})
    plt.close(fig)


def sweep_figure(path, series: dict) -> None:
    """Support-set sweep: ``series`` {(controller, preset): [(M, mean pos RMSE [m], p99 cycle [ms])]}."""
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    fig.subplots_adjust(left=0.07, right=0.8, bottom=0.13, top=0.9, wspace=0.28)
    col = _colours(sorted({p for _, p in series}))
    for (c, p) in sorted(series):
        pts = sorted(series[(c, p)])
        Ms = [m for m, _, _ in pts]
        a1.plot(Ms, [r for _, r, _ in pts], CONTROLLER_LINES.get(c, "-"), marker=CONTROLLER_MARKERS.get(c, "o"),
                color=col[p], label=f"{c} / {p}", ms=4, lw=1)
        a2.plot(Ms, [t for _, _, t in pts], CONTROLLER_LINES.get(c, "-"), marker=CONTROLLER_MARKERS.get(c, "o"),
                color=col[p], ms=4, lw=1)
    a1.set(xlabel="support size M", ylabel="position RMSE [m] (mean over problems)", title="accuracy vs M")
    a2.set(xlabel="support size M", ylabel="p99 cycle time [ms] (max over cells)", title="p99 cycle vs M",
           yscale="log")
    from matplotlib.ticker import NullFormatter, ScalarFormatter
    a2.yaxis.set_major_formatter(ScalarFormatter())
    a2.yaxis.set_minor_formatter(NullFormatter())
    for a in (a1, a2):
        a.grid(alpha=0.3)
    fig.legend(*a1.get_legend_handles_labels(), loc="center right", fontsize=7, frameon=False)
    save(fig, path)


def pareto_figure(path, points: list[dict], front: list[int], deadlines=()) -> None:
    """Tracking error vs p99 cycle time; colour = preset (backend), marker = controller, size = M.

    ``points``: dicts with label, controller, preset, M, p99, score; ``front``: indices on the front.
    """
    fig, ax = plt.subplots(figsize=(10, 5.2))
    fig.subplots_adjust(left=0.08, right=0.8, bottom=0.11, top=0.92)
    col = _colours(sorted({p["preset"] for p in points}))
    for p in points:
        size = 18 + 2.0 * (p["M"] or 0)
        ax.scatter([p["p99"]], [p["score"]], s=size, color=col[p["preset"]],
                   marker=CONTROLLER_MARKERS.get(p["controller"], "o"), alpha=0.8, zorder=3)
    fr = sorted((points[i] for i in front), key=lambda p: p["p99"])
    if fr:
        xs, ys = [fr[0]["p99"]], [fr[0]["score"]]
        for p in fr[1:]:
            xs += [p["p99"], p["p99"]]
            ys += [ys[-1], p["score"]]
        ax.plot(xs, ys, "k-", lw=1, zorder=2, label="Pareto front")
        ax.scatter([p["p99"] for p in fr], [p["score"] for p in fr], s=90, facecolors="none", edgecolors="k",
                   lw=1.2, zorder=4)
    for d in deadlines:
        ax.axvline(d, color="0.6", lw=0.6, ls=":", zorder=1)
    ax.set_xscale("log")
    ax.set(xlabel="p99 cycle time [ms] (step + GP refit, max over cells; dotted: deadline ladder)",
           ylabel="relative position RMSE (mean over problems; 1 = best)",
           title="tracking error vs p99 cycle time (marker: controller, size: M)")
    ax.grid(alpha=0.3, which="both")
    from matplotlib.lines import Line2D
    h, _ = ax.get_legend_handles_labels()
    h = [Line2D([], [], color=col[n], marker="s", ls="", label=n) for n in sorted(col)] + h
    h += [Line2D([], [], color="k", marker=m, ls="", label=c) for c, m in sorted(CONTROLLER_MARKERS.items())
          if any(p["controller"] == c for p in points)]
    fig.legend(handles=h, loc="center right", fontsize=8, frameon=False)
    save(fig, path)


def slowdown_figure(path, series: dict) -> None:
    """Position RMSE against emulated target slowdown: ``series`` {label: [(F, mean pos RMSE [m])]}; the
    ideal run of each label (F = 1, no emulation) as a dotted horizontal line when given as (0, rmse)."""
    fig, ax = plt.subplots(figsize=(8, 4.2))
    fig.subplots_adjust(left=0.1, right=0.62, bottom=0.13, top=0.9)
    col = _colours(sorted(series))
    for name in sorted(series):
        pts = sorted(p for p in series[name] if p[0] > 0)
        ideal = [r for f, r in series[name] if f == 0]
        if pts:
            ax.plot([f for f, _ in pts], [r for _, r in pts], "-", marker="o", color=col[name], label=name)
        if ideal:
            ax.axhline(ideal[0], color=col[name], linestyle=":", linewidth=1)
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("emulated target slowdown F (latency x F; not a measurement of a target)")
    ax.set_ylabel("position RMSE [m] (mean over cells)")
    ax.set_title("Accuracy under real-time emulation (dotted: ideal run)")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    save(fig, path)
