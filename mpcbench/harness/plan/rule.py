"""The selection rule: a suite's [select] scoring keys, validated when the suite file loads.

`Rule` is what `mpcbench.harness.select.score` scores with; `parse_select_rule` checks the keys
(one-line `UserError` naming the file and the key). The scoring itself is in `select.score`.
"""

from __future__ import annotations

import math

from dataclasses import dataclass

from mpcbench.errors import UserError

METRICS = ("pos_rmse", "yaw_rmse", "pos_me", "yaw_me")
AGGREGATES = ("mean", "worst")
TIE = 0.01  # scores within 1 % of the best are a tie
DEFAULT_BOOTSTRAP = 1000  # resamples
MAX_BOOTSTRAP = 100_000
INTERVAL = (2.5, 97.5)  # [%] percentile interval of the bootstrap


@dataclass(frozen=True)
class Rule:
    """The [select] table's scoring keys (deadline_ms is read by `select`)."""

    weights: tuple = tuple((m, 1.0) for m in METRICS)  # ((metric, weight), ...) with weight > 0
    aggregate: str = "mean"
    bootstrap: int = DEFAULT_BOOTSTRAP
    bootstrap_seed: int = 0

    def as_dict(self) -> dict:
        return {
            "metrics": dict(self.weights),
            "aggregate": self.aggregate,
            "bootstrap": self.bootstrap,
            "bootstrap_seed": self.bootstrap_seed,
        }


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def parse_select_rule(sel: dict, file: str) -> Rule:
    """Validate the scoring keys of a [select] table; one-line `UserError` naming FILE and the key."""

    def bad(key, expected, got):
        return UserError(f"{file}: select.{key}: expected {expected}, got {got!r}")

    w = sel.get("metrics")
    weights = Rule().weights
    if w is not None:
        if not isinstance(w, dict) or not w:
            raise bad(
                "metrics",
                "a table of metric weights like { pos_rmse = 1.0, yaw_rmse = 0.5 } (metrics: "
                + ", ".join(METRICS)
                + ")",
                w,
            )
        out = []
        for k, v in w.items():
            if k not in METRICS:
                raise bad(f"metrics.{k}", "a metric name (" + ", ".join(METRICS) + ")", k)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise bad(f"metrics.{k}", "a weight >= 0 (a number)", v)
            if v > 0:
                out.append((k, float(v)))
        if not out:
            raise bad("metrics", "at least one weight > 0", w)
        weights = tuple(sorted(out, key=lambda kv: METRICS.index(kv[0])))
    agg = sel.get("aggregate", "mean")
    if agg not in AGGREGATES:
        raise bad("aggregate", '"mean" or "worst" (over conditions, seeds and repeats)', agg)
    boot = sel.get("bootstrap", DEFAULT_BOOTSTRAP)
    if not _is_int(boot) or not 0 <= boot <= MAX_BOOTSTRAP:
        raise bad("bootstrap", f"an integer 0..{MAX_BOOTSTRAP} (resamples; 0: no bootstrap)", boot)
    seed = sel.get("bootstrap_seed", 0)
    if not _is_int(seed) or seed < 0:
        raise bad("bootstrap_seed", "an integer >= 0", seed)
    return Rule(weights, agg, boot, seed)


# ---- the score -------------------------------------------------------------------------------------
