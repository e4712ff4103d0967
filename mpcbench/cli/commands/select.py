"""``mpcbench select [STORE]``: the deployable configuration from a store (deployment.toml)."""

from __future__ import annotations

from mpcbench.cli.commands.stores import _warn_mixed_fingerprints, default_store
from mpcbench.cli.parsing import STORE_HELP, damaged


def add_parser(sub) -> None:
    """The command's arguments on ``sub`` (the CLI's subparsers)."""
    p = sub.add_parser("select", help="choose the deployable configuration from a store; writes deployment.toml")
    p.add_argument("store", nargs="?", default=None, help=STORE_HELP)
    damaged(p)
    p.add_argument(
        "--replace",
        action="store_true",
        help="overwrite an existing deployment.toml that this selection changes (without it: refused, exit 2, "
        "nothing written); when nothing is feasible, remove it (default: keep the last good one and write the "
        "failed attempt's reasons to selection-failed.txt beside it)",
    )
    p.add_argument(
        "--deadline-ms",
        type=float,
        default=None,
        help="p99 cycle-time budget [ms] (default: the suite's [select] deadline_ms, else dt / 2)",
    )
    p.add_argument("--cores", type=int, default=None, help="only rows measured under this core budget")
    p.add_argument(
        "--target-slowdown",
        type=float,
        default=None,
        metavar="F",
        help="choose among the real-time rows emulating a computer F times slower (default: the ideal rows)",
    )
    p.add_argument(
        "--require-quiet",
        action="store_true",
        help="refuse (exit 1) when the choice or the runner-up rests on cells flagged busy",
    )
    p.add_argument("--json", action="store_true", help="print the selection as JSON")


def cmd_select(args) -> int:
    """Exit 0 with deployment.toml written, 1 when nothing is feasible (no file) or, with --require-quiet,
    when the choice or the runner-up rests on busy cells."""
    import json

    from mpcbench.harness.select.deployment_file import select_deployment
    from mpcbench.harness.select.selection import render_head_to_head, render_text

    args.store = default_store(args.store)
    _warn_mixed_fingerprints(args.store, args.accept_damaged)
    sel, out = select_deployment(
        args.store,
        args.deadline_ms,
        args.cores,
        accept_damaged=args.accept_damaged,
        target_slowdown=args.target_slowdown,
        require_quiet=args.require_quiet,
        replace=args.replace,
    )
    h2h = render_head_to_head(getattr(sel, "head_to_head", {}))
    busy = _all_busy_note(args.store, args.accept_damaged)
    if busy and not args.json:
        h2h = [busy, *h2h]
    if args.json:
        print(json.dumps(out, indent=2, sort_keys=True))
    elif out["deployment"] is None:
        print("\n".join(h2h + render_text(sel)))
        print(f"mpcbench: {out['message']}")
    else:
        print(
            "\n".join(
                h2h
                + render_text(sel)
                + [
                    (f"unchanged: {out['deployment']}" if out.get("unchanged") else f"wrote {out['deployment']}")
                    + (f" and {out['gp_model_file']}" if out.get("gp_model_file") else "")
                ]
            )
        )
    return 0 if out["deployment"] is not None else 1


def _all_busy_note(store_dir, accept_damaged: bool) -> str | None:
    """One line when every finished cell of the store is flagged busy (its timing taken on a loaded machine)."""
    from collections import Counter

    from mpcbench.harness.store.reader import load_store

    done = [r for r in load_store(store_dir, accept_damaged, warn=lambda line: None).runs if r["run_status"] == "done"]
    if not done or not all(r.get("busy") for r in done):
        return None
    why = Counter((r.get("busy_reason") or "no reason recorded").split(":")[0] for r in done).most_common(2)
    return (
        f"WARNING: every one of the {len(done)} finished cell(s) in {store_dir} is flagged busy (timed on a loaded "
        f"machine: {'; '.join(f'{w} ({n})' for w, n in why)}): every timing below is untrusted; run "
        "`mpcbench bench --remeasure-busy` on a quiet machine"
    )
