"""Whether two stores were timed on comparable machines: the machine signature (CPU model, core budget, thread
settings) and the differences between two."""

from __future__ import annotations

import json


# ---- machines ----------------------------------------------------------------------------------------
def machine_signature(store) -> dict:
    """What timing depends on beyond the code: CPU model, the core budget of timed cells, thread settings."""
    m = store.machine or {}
    cores = m.get("suite_cores")
    if cores is None:
        cs = sorted({r.cores for r in store.runs if r.cores is not None})
        cores = cs[0] if len(cs) == 1 else (cs or None)
    threads = m.get("threads")
    if isinstance(threads, dict):
        threads = {k: v for k, v in sorted(threads.items()) if v is not None}
    cal = m.get("calibration") if isinstance(m.get("calibration"), dict) else {}
    value = cal.get("value_ms") if isinstance(cal.get("value_ms"), (int, float)) else None
    return {"cpu": m.get("cpu"), "core budget": cores, "threads": threads, "calibration": value}


CALIBRATION_RATIO = 1.25  # two stores' calibration values further apart than this: not the same machine


def machine_differences(sa: dict, sb: dict) -> list[str]:
    """What differs between two machine signatures; the calibration value (the quiet probe, [ms]) only
    when both have one and they differ by more than ``CALIBRATION_RATIO`` (the same CPU name on other
    hardware, or a reference taken on a loaded machine)."""
    out = []
    for k in sa:
        a, b = sa[k], sb.get(k)
        if k == "calibration":
            if a and b and max(a, b) / min(a, b) > CALIBRATION_RATIO:
                out.append(f"calibration: {a:.1f} ms vs {b:.1f} ms (x{max(a, b) / min(a, b):.2f})")
            continue
        if a != b:
            out.append(
                f"{k}: {json.dumps(a) if not isinstance(a, str) else a} vs {json.dumps(b) if not isinstance(b, str) else b}"
            )
    return out
