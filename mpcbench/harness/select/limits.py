"""What the selection holds every candidate to when the suite does not say: the deadline, the streak limits, the
default rule; and the cross-check verdicts by configuration."""

from __future__ import annotations

import math

from mpcbench.errors import UserError
from mpcbench.harness.select import score as scoring
from mpcbench.harness.select.score import Rule
from mpcbench.harness.store import schema
from mpcbench.harness.store.reader import Store, problem_settings


def default_deadline(store: Store) -> tuple[float, str]:
    """[select] deadline_ms of inputs/suite.toml, else half the smallest dt of the run JSONs [ms]."""
    sel = (store.suite or {}).get("select", {})
    if isinstance(sel, dict) and "deadline_ms" in sel:
        v = sel["deadline_ms"]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0 or not math.isfinite(v):
            raise UserError(
                f"{store.path / schema.INPUTS_DIR / 'suite.toml'}: select.deadline_ms: expected a number "
                f"> 0 [ms], got {v!r}"
            )
        return float(v), "the suite's [select] deadline_ms"
    dts = []
    for r in store.runs:
        js = store.run_json(r)
        dt = problem_settings(js).get("dt")
        if isinstance(dt, (int, float)) and dt > 0:
            dts.append(float(dt))
    if not dts:
        raise UserError(
            f"{store.path}: deadline: expected [select] deadline_ms in inputs/suite.toml or run JSONs "
            "with settings.problem.dt, got neither (pass --deadline-ms)"
        )
    return 0.5 * min(dts) * 1e3, f"half the control period (dt = {min(dts) * 1e3:g} ms)"


def _xc_index(store: Store) -> dict:
    out: dict = {}
    for x in store.crosschecks:
        k = (
            x.problem,
            x.condition or "ideal",
            x.controller,
            x.support_size,
            x.overrides or "{}",
            x.preset,
        )
        out.setdefault(k, []).append(x)
    return out


def streak_limits(store: Store) -> dict:
    """[select] max_miss_streak / max_failure_streak of inputs/suite.toml (absent: no limit) [steps]."""
    sel = (store.suite or {}).get("select", {})
    out = {}
    for k in ("max_miss_streak", "max_failure_streak"):
        v = sel.get(k) if isinstance(sel, dict) else None
        if v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise UserError(
                f"{store.path / schema.INPUTS_DIR / 'suite.toml'}: select.{k}: expected an integer >= 0 "
                f"[steps], got {v!r}"
            )
        out[k] = v
    return out


def default_rule(store: Store) -> tuple[Rule, str]:
    """The scoring keys of inputs/suite.toml's [select] (validated), else the documented default."""
    sel = (store.suite or {}).get("select", {})
    if not isinstance(sel, dict):
        raise UserError(f"{store.path / schema.INPUTS_DIR / 'suite.toml'}: select: expected a table, got {sel!r}")
    rule = scoring.parse_select_rule(sel, str(store.path / schema.INPUTS_DIR / "suite.toml"))
    keys = [k for k in scoring.RULE_KEYS if k in sel]
    return rule, ("the suite's [select] " + ", ".join(keys)) if keys else "the default rule"
