"""The paper report's sections beyond the paper's tables: how much of the nominal gap the GP closes, the GP fit, the
step times and the conclusion."""

from __future__ import annotations

from mpcbench.studies import paper_claims as claims_mod
from mpcbench.studies.reproduce import (
    CONTROLLERS,
    DISTURBED,
    PAPER_SCENARIOS,
    POOL_SCENARIOS,
    Study,
)
from mpcbench.util.tables import markdown_table


def section_nominal_gap(study: Study) -> str:
    gap = claims_mod.nominal_gap(study)
    if not gap["rows"]:
        return ""
    rows = [
        [
            r["problem"],
            f"{r['ours']['pos_rmse']:.3f}",
            f"{r['paper']['pos_rmse']:.3f}",
            f"{r['ratio']['pos_rmse']:.1f}x",
            f"{r['ours']['yaw_rmse']:.3f}",
            f"{r['paper']['yaw_rmse']:.3f}",
            f"{r['ratio']['yaw_rmse']:.1f}x",
            f"{100 * r['gp_mpc_vs_paper_nominal']['pos_rmse']:.0f}%",
        ]
        for r in gap["rows"]
    ]
    mm = gap["mismatch"]
    variant_names = list(next(iter(gap["variants"].values()), {}))
    vrows = []
    for r in gap["rows"]:
        variants = gap["variants"].get(r["problem"], {})
        orc = study.metrics(r["problem"], "oracle-mpc")
        vrows.append(
            [r["problem"], f"{r['ours']['pos_rmse']:.3f}"]
            + [f"{variants[n]['pos_rmse']:.3f}" if n in variants else "-" for n in variant_names]
            + ["-" if orc is None else f"{orc['pos_rmse']:.3f}"]
        )
    ratios = [r["ratio"]["pos_rmse"] for r in gap["rows"]]
    vs_paper = [r["gp_mpc_vs_paper_nominal"]["pos_rmse"] for r in gap["rows"]]
    return "\n".join(
        [
            "## Our nominal MPC against the paper's",
            "",
            f"Our nominal MPC's position RMSE is {min(ratios):.1f}-{max(ratios):.1f}x the paper's (worse on "
            f'{sum(x > 1 for x in ratios)} of {len(ratios)} scenarios), so the ">= 40 % below nominal" verdicts above '
            "pass by wide margins partly because our baseline is weak. Against the paper's own nominal numbers our "
            f"GP-MPC's position RMSE is {100 * min(vs_paper):.0f}-{100 * max(vs_paper):.0f} % lower (last column).",
            "",
            markdown_table(
                [
                    "scenario",
                    "ours pos",
                    "paper pos",
                    "ratio",
                    "ours yaw",
                    "paper yaw",
                    "ratio",
                    "GP-MPC pos vs paper's nominal",
                ],
                rows,
                title="Nominal MPC RMSE, ours against the paper's",
            ),
            "",
            "The nominal model (spec section 4, the paper's eq. 7) is the rigid body alone. From the stored vehicle "
            f"parameters: mass {mm['surge']['nominal']:g} kg on every axis against the plant's "
            f"{mm['surge']['true']:g} / {mm['sway']['true']:g} / {mm['heave']['true']:g} kg in surge / sway / heave "
            f"({mm['surge']['ratio']:.2f}x / {mm['sway']['ratio']:.2f}x / {mm['heave']['ratio']:.2f}x); yaw inertia "
            f"Iz = {mm['yaw']['nominal']:g} kg m^2 against m44 = {mm['yaw']['true']:g} ({mm['yaw']['ratio']:.2f}x: for "
            f"one yaw moment the nominal model predicts {mm['yaw']['ratio']:.2f}x the plant's yaw acceleration); and no "
            f"damping (the plant's yaw damping Nr = {mm['yaw_damping']['Nr']:g} kg m^2/s alone gives a yaw time constant "
            f"m44 / Nr = {mm['yaw_damping']['time_constant_s']:.3f} s, under two control steps).",
            "",
            "Measured, which part of the mismatch costs the tracking: nominal MPC rerun with parts of the true model "
            "given to its nominal model (the plant unchanged), and `oracle-mpc` (the whole true model without "
            "current):",
            "",
            markdown_table(
                ["scenario", "nominal MPC"] + variant_names + ["oracle-mpc"],
                vrows,
                title="Nominal MPC position RMSE [m] with parts of the true model",
            ),
            "",
            _gap_closed(gap, variant_names) + " The paper does not give its nominal model "
            "beyond eq. 7, so why its nominal MPC tracks better than ours is not known; ours follows the spec.",
        ]
    )


def _gap_closed(gap: dict, variant_names: list[str]) -> str:
    """How much of the gap nominal MPC -> oracle-mpc each variant closes (position RMSE)."""
    parts = []
    for name in variant_names:
        closed = [
            (r["ours"]["pos_rmse"] - gap["variants"][r["problem"]][name]["pos_rmse"])
            / (r["ours"]["pos_rmse"] - r["oracle_pos_rmse"])
            for r in gap["rows"]
            if r["problem"] in gap["variants"]
            and r.get("oracle_pos_rmse") is not None
            and r["ours"]["pos_rmse"] > r["oracle_pos_rmse"]
        ]
        if closed:
            parts.append(
                f"{name} closes {100 * min(closed):.0f} to {100 * max(closed):.0f} % (median "
                f"{100 * sorted(closed)[len(closed) // 2]:.0f} %)"
            )
    if not parts:
        return ""
    return (
        "Of the gap between our nominal MPC and `oracle-mpc`, " + "; ".join(parts) + " (negative: worse). "
        "The rest lies in the terms the variants leave out: damping, sway and heave added mass, Coriolis."
    )


def section_gp_fit(study: Study) -> str:
    fit = study.gp_fit
    if fit is None:
        return "## GP residual model (AUV)\n\nNot stored: `facts.json` has no GP fit (run `reproduce` with lemniscate)."
    off = study.runs.get((fit["problem"], "offline-gp-mpc"))
    fit_s = off["settings"]["controller"]["gp"]["hyper_fit_s"] if off else None
    names_in, names_out = fit["inputs"], fit["outputs"]
    hyper = [
        [o]
        + [f"{v:.3g}" for v in fit["lengthscales"][j]]
        + [f"{fit['sf2'][j]:.3g}", f"{fit['sn2'][j]:.2g}", ", ".join(fit["at_bound"][j]) or "-"]
        for j, o in enumerate(names_out)
    ]
    held = [["target std"] + [f"{s:.3g}" for s in fit["target_std"]]]
    held += [[f"M = {m}"] + [f"{e:.3g}" for e in err] for m, err in fit["held_out_rmse"].items()]
    sel = []
    for m, info in fit["selection"].items():
        how = "exact" if info["exact"] else f"not reachable exactly: {info['dropped']} point(s) dropped"
        dmin = "-" if info["d_min"] is None else f"{info['d_min']:.4f}"
        sel.append(f"M = {m}: rule {info['rule']}, d_min = {dmin}, {how}")
    return "\n".join(
        [
            "## GP residual model (AUV)",
            "",
            f"Training: {fit['n_samples']} LHS samples of |nu| <= limits, |F| <= {fit['thrust_limit']:g} N, seed "
            f"{fit['seed']}; hyperparameters by maximum marginal likelihood (L-BFGS-B on standardised data, the default start "
            f"+ {fit['restarts']} fixed Halton starts)"
            + (f", {fit_s:.2f} s in the stored {fit['problem']} offline-gp-mpc run" if fit_s is not None else "")
            + f". Held-out: {fit['test_points']} fresh LHS points (seed {fit['test_seed']}).",
            "",
            markdown_table(
                ["output"] + [f"l[{n}]" for n in names_in] + ["sf2", "sn2", "parameters at a bound"],
                hyper,
                title="Hyperparameters per output",
            ),
            "",
            markdown_table(
                ["support"] + names_out,
                held,
                title="Held-out RMSE per output [m/s^2, rad/s^2] (std of the target for scale)",
            ),
            "",
            "Support selection (min-max normalised inputs): " + "; ".join(sel) + ".",
        ]
    )


def section_step_times(study: Study) -> str:
    rows = [
        [
            r["controller"],
            f"{r['median']:.2f}",
            f"{r['p99']:.2f}",
            f"{r['max']:.2f}",
            "-" if r["refit_median"] is None else f"{r['refit_median']:.2f}",
        ]
        for r in claims_mod.step_time_summary(study, CONTROLLERS)
    ]
    return "\n".join(
        [
            "## Solve time per step (stored in the run records; one run each, not a benchmark)",
            "",
            markdown_table(
                [
                    "controller",
                    "median [ms] over scenarios",
                    "worst p99 [ms]",
                    "worst max [ms]",
                    "GP refit median [ms]",
                ],
                rows,
                title="IPOPT step times over the paper scenarios",
            ),
        ]
    )


def section_conclusion(study: Study, claims: list[dict]) -> str:
    def failed(group, with_metrics=True):
        names = sorted(
            {c["problem"] for c in claims if c["group"] == group and not c["holds"]}, key=PAPER_SCENARIOS.index
        )
        if not with_metrics:
            return names
        return [
            n
            + " ("
            + ", ".join(c["metric"] for c in claims if c["group"] == group and c["problem"] == n and not c["holds"])
            + ")"
            for n in names
        ]

    n_hold = sum(c["holds"] for c in claims)
    pid_fail, nom_fail, onl_fail = failed("vs pid"), failed("vs nominal-mpc"), failed("online vs offline")
    transient = {
        r["problem"]
        for r in claims_mod.transient_diagnostic(study)
        if r["controller"] == "online-gp-mpc" and r["early_share"] > 0.5
    }
    onl_transient = [n for n in failed("online vs offline", False) if n in transient]
    ratios = [r["ratio"]["pos_rmse"] for r in claims_mod.nominal_gap(study)["rows"]]
    weaker = f"{sum(x > 1 for x in ratios)} of {len(ratios)}"
    lines = [
        f"{n_hold} of {len(claims)} judged claims hold.",
        "",
        "- Against nominal MPC: "
        + ("every claim holds" if not nom_fail else "fails on " + ", ".join(nom_fail))
        + f"; our nominal MPC tracks worse than the paper's on {weaker} scenarios, which widens the margins "
        "(section above).",
        "- Against PID: "
        + (
            "every claim holds."
            if not pid_fail
            else "fails on " + ", ".join(pid_fail) + ": against our tuned cascade PID the GP-MPC's "
            "gain there is below 40 % or negative."
        ),
        "- Online over offline under current: "
        + (
            "holds everywhere."
            if not onl_fail
            else "fails on "
            + ", ".join(onl_fail)
            + "."
            + (
                f" On {', '.join(onl_transient)} more than half of "
                "the squared position error falls in the first second "
                "(start-up transient; diagnostic above)."
                if onl_transient
                else ""
            )
        ),
    ]
    if any(study.has(p, "nominal-mpc") for p in POOL_SCENARIOS):
        lines.append("- Pool scenarios: simulated stand-ins for a physical test, thrust-limited; not judged.")
    n_pid_fail, n_pid = pid_claim_failures(claims)
    lines += [
        "",
        "What a reader should conclude: "
        + _gp_vs_oracle(study)
        + " Online learning "
        + (
            "helps under current wherever judged"
            if not onl_fail
            else f"helps under current except on {', '.join(failed('online vs offline', False))}"
        )
        + ". The paper's > 40 % gain over PID "
        + (
            "is reproduced"
            if not pid_fail
            else f"is not reproduced against our tuned PID on {n_pid_fail} of {n_pid} scenarios"
        )
        + "; the gain over nominal MPC is measured against the spec's rigid-body nominal model (no damping, no "
        f"added mass), which tracks worse than the paper's nominal MPC on {weaker} scenarios.",
    ]
    return "\n".join(["## Conclusion", ""] + lines)


def oracle_ratios(study: Study) -> list[float]:
    """offline-gp-mpc's position RMSE over oracle-mpc's, per undisturbed paper scenario that has both."""
    return [
        study.metrics(n, "offline-gp-mpc")["pos_rmse"] / study.metrics(n, "oracle-mpc")["pos_rmse"]
        for n in PAPER_SCENARIOS
        if n not in DISTURBED and study.has(n, "offline-gp-mpc") and study.has(n, "oracle-mpc")
    ]


def pid_claim_failures(claims: list[dict]) -> tuple[int, int]:
    """(scenarios where a "vs pid" claim fails, scenarios judged against PID)."""
    judged = {c["problem"] for c in claims if c["group"] == "vs pid"}
    return len({c["problem"] for c in claims if c["group"] == "vs pid" and not c["holds"]}), len(judged)


def _gp_vs_oracle(study: Study) -> str:
    ratios = oracle_ratios(study)
    if not ratios:
        return ""
    return (
        f"the offline GP correction brings nominal MPC to within {min(ratios):.2f}-{max(ratios):.2f}x of "
        "`oracle-mpc`'s position RMSE on the undisturbed scenarios (the exact model's tracking)."
    )
