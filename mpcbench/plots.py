"""Figures (PNG, matplotlib Agg): trajectory vs reference and errors vs time; bar charts."""
from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mpcbench.metrics import tracking_errors  # noqa: E402


def _save(fig, path):
    tmp = f"{path}.part.png"
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    plt.close(fig)
    os.replace(tmp, path)


def run_figure(path, problem, logs: dict, title: str | None = None):
    """One figure: 3-D (or 2-D) path of every controller in ``logs`` {name: RunLog} vs reference,
    and position / yaw error vs time."""
    veh = problem.vehicle
    first = next(iter(logs.values()))
    fig = plt.figure(figsize=(14, 4.4))
    fig.subplots_adjust(wspace=0.5)
    if veh.heave:
        ax = fig.add_subplot(1, 3, 1, projection="3d")
        ax.plot(*first.Xref[:, :3].T, "k--", lw=1.2, label="reference")
        for name, log in logs.items():
            ax.plot(*log.X[:-1, :3].T, lw=1, label=name)
        ax.set_zlabel("z [m]")
    else:
        ax = fig.add_subplot(1, 3, 1)
        ax.plot(*first.Xref[:, :2].T, "k--", lw=1.2, label="reference")
        for name, log in logs.items():
            ax.plot(*log.X[:-1, :2].T, lw=1, label=name)
        ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(fontsize=7, loc="best")
    ax1, ax2 = fig.add_subplot(1, 3, 2), fig.add_subplot(1, 3, 3)
    for name, log in logs.items():
        ep, ey = tracking_errors(log.X[:-1], log.Xref, veh.npos, veh.yaw_idx)
        ax1.plot(log.t, ep, lw=1, label=name)
        ax2.plot(log.t, ey, lw=1, label=name)
    ax1.set(xlabel="t [s]", ylabel="position error [m]", yscale="log")
    ax2.set(xlabel="t [s]", ylabel="|yaw error| [rad]", yscale="log")
    ax1.grid(alpha=0.3)
    ax2.grid(alpha=0.3)
    fig.suptitle(title or problem.id)
    _save(fig, path)


def bar_chart(path, groups: list, series: dict, ylabel: str, title: str):
    """Grouped bars: ``series`` {label: [value per group]}."""
    fig, ax = plt.subplots(figsize=(9, 3.6))
    n = len(series)
    w = 0.8 / max(n, 1)
    x = np.arange(len(groups))
    for i, (label, vals) in enumerate(series.items()):
        ax.bar(x + (i - (n - 1) / 2) * w, vals, w, label=label)
    ax.set_xticks(x, groups, rotation=20, fontsize=8)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    _save(fig, path)
