"""The report's section on the learned GP model: the fits the cells used (from the store's ``gp_*``
columns, `model.gp_record.summary`) and a flag for cells of one configuration whose fits differ."""

from __future__ import annotations

import json

import numpy as np

from mpcbench.harness.report.context import Ctx, dash, fmt_num, titled_table
from mpcbench.harness.select.selection import GP_CONTROLLERS, config_label, config_of

FIT_REL = 1e-3  # hyperparameters agreeing to this (relative) are the same fit for the flag's "max rel. diff."


def _hyper(text: str | None):
    """(vector of every hyperparameter, the parsed record) of a row's ``gp_hyper`` text; (None, None) if unreadable."""
    try:
        h = json.loads(text or "")
        return np.concatenate([np.ravel(h["lengthscales"]), h["sf2"], h["sn2"]]).astype(float), h
    except (TypeError, ValueError, KeyError):
        return None, None


def _max_rel(vecs) -> float:
    """Largest spread of one hyperparameter over the fits, relative to its largest magnitude (symmetric)."""
    a = np.array(vecs)
    big = np.max(np.abs(a), axis=0)
    return float(np.max((a.max(axis=0) - a.min(axis=0)) / np.where(big > 0, big, 1.0)))


def section_gp_model(ctx: Ctx) -> list[str]:
    gp_rows = [r for r in ctx.done if r.controller in GP_CONTROLLERS]
    if not gp_rows:
        return []
    out = ["## The learned GP model", ""]
    rec = [r for r in gp_rows if r.gp_hyper]
    if not rec:
        return out + [
            "The store's GP cells record no fitted model (written before runs recorded their GP model): "
            "nothing to show or compare.",
            "",
        ]
    fits: dict = {}
    for r in rec:
        key = (r.problem, r.gp_seed, r.gp_hyper)
        fits.setdefault(key, []).append(r)
    rows = []
    for (p, seed, hj), g in sorted(fits.items(), key=lambda kv: (kv[0][0], (kv[0][1] is None, kv[0][1]), kv[0][2])):
        _, h = _hyper(g[0].gp_hyper)
        if h is None:
            continue
        rows.append(
            [
                p,
                dash(seed),
                (g[0].gp_data_sha256 or "-")[:12],
                len(g),
                fmt_num(g[0].gp_lml, ".3f"),
                ", ".join(format(v, ".4g") for v in h["sf2"]),
                ", ".join(format(v, ".3g") for v in h["sn2"]),
                ", ".join(sorted({r.gp_fit_cache or "-" for r in g})),
                (g[0].gp_fit_warnings or "-")[:200],
            ]
        )
    out += titled_table(
        "The fits the GP cells used (one row per distinct set of hyperparameters; sf2, sn2 per output "
        "in output units^2; LML summed over the outputs; every length-scale, restart LML, the support "
        "set and alpha are in each run JSON's gp_model):",
        ["problem", "gp seed", "training data", "cells", "LML", "sf2", "sn2", "source", "warnings"],
        rows,
    )
    flags = []
    groups: dict = {}
    for r in rec:
        groups.setdefault((r.problem, config_of(r), r.gp_seed), []).append(r)
    for (p, cfg, seed), g in sorted(groups.items(), key=lambda kv: (kv[0][0], str(kv[0][1]), str(kv[0][2]))):
        hs = sorted({r.gp_hyper for r in g})
        if len(hs) > 1:
            vecs = [v for v in (_hyper(h)[0] for h in hs) if v is not None]
            same_shape = len({v.shape for v in vecs}) == 1
            flags.append(
                [
                    p,
                    config_label(cfg),
                    dash(seed),
                    len(g),
                    len(hs),
                    fmt_num(_max_rel(vecs), ".2e") if same_shape and vecs else "-",
                    len({r.gp_data_sha256 for r in g}),
                ]
            )
    if flags:
        out += titled_table(
            f"FLAG: cells of one configuration and GP seed whose fitted models differ (same training "
            f"data should give the same fit; more than {FIT_REL:g} relative points to another "
            "machine's floating-point path, another code version or a store mixing runs):",
            [
                "problem",
                "configuration",
                "gp seed",
                "cells",
                "distinct fits",
                "max rel. diff.",
                "distinct training data",
            ],
            flags,
        )
    else:
        out += ["Every configuration's cells at one GP seed used the same fitted model.", ""]
    missing = len(gp_rows) - len(rec)
    if missing:
        out += [f"{missing} GP cell(s) record no fitted model (written before runs recorded their GP model).", ""]
    return out
