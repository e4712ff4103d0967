"""The axes of a suite's run cells, declared once: each a function of the cell so far (`Point`) yielding its
values, each filter yielding the cell or nothing; `walk` is their product, depth first.

The axes, outer to inner: problem, condition x overrides, GP seed, noise seed (the problem parsed as run,
and how the cell is measured), controller, support size M (`spec.support.SupportPlan` decides which M a
problem takes), preset; the filters: an exported controller's compiled-in configuration, the suite's
``exclude`` entries. `plan.expand` makes each point a `records.CellSpec`, adds the real-time variants and the
repeats (`expand.run_order`) and the cross-checks. Nothing here runs a controller.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field, replace
from typing import Any

from mpcbench.harness.store import schema


def _problem_record(problem) -> dict:
    """The parsed problem as run (`spec.problem.problem_record`: every parsed value, defaults filled
    in), without the words and the paper's numbers, which do not change the simulation."""
    from mpcbench.spec.problem import problem_record

    rec = problem_record(problem)
    rec.pop("description", None)
    rec.pop("paper", None)
    return rec


@dataclass(frozen=True)
class Plan:
    """What every axis reads: the suite, whether its roles are split (the first seed pair timed, every other
    pair one untimed accuracy cell) and the notes on cells left out (appended to by the axes)."""

    suite: Any
    split: bool
    notes: list


@dataclass(frozen=True)
class Point:
    """A cell so far, outer axis to inner: each axis of `AXES` sets its fields (empty until it is walked).
    ``block`` is the positions of problem, condition x overrides and GP seed: a cross-check's block."""

    block: tuple = ()
    problem_name: str = ""
    condition: Any = None  # `spec.conditions.Condition`
    overrides: dict = field(default_factory=dict)
    overrides_json: str = "{}"  # their canonical JSON
    gp_seeds: tuple = ()  # the seeds of this problem x condition x overrides (the suite's, or the problem's own)
    noise_seeds: tuple = ()
    gp_seed: int = 0
    noise_seed: int = 0
    problem: Any = None  # the parsed problem as run (condition, overrides and seeds applied)
    problem_rec: dict = field(default_factory=dict)  # `_problem_record(problem)`
    timed: bool = False
    repeats: int = 1
    repeats_split: bool = False  # split roles: repeat 0 is both, the others timing (`cell_role`)
    controller: str = ""
    support_size: int | None = None
    preset: str | None = None  # None for pid


def _problems(plan: Plan, p: Point) -> Iterator[Point]:
    """Axis: the suite's problems, in its order."""
    for i, name in enumerate(plan.suite.problems):
        yield replace(p, block=(i,), problem_name=name)


def _conditions(plan: Plan, p: Point) -> Iterator[Point]:
    """Axis: every condition (default: ideal) x every override combination; the seeds are the suite's, or the
    problem's own under them; one noise seed with exact measurements (it changes nothing)."""
    from mpcbench.harness.plan.overrides import problem_table
    from mpcbench.spec.conditions import has_noise
    from mpcbench.spec.problem import parse_problem

    s = plan.suite
    pdata, pfile = s.problem_data[p.problem_name], str(s.problem_files[p.problem_name])
    for i, (cond, combo) in enumerate(_condition_combos(s)):
        base = parse_problem(problem_table(pdata, combo, condition=cond), pfile)
        gp_seeds = s.gp_seeds if s.gp_seeds is not None else [base.gp.seed]
        noise_seeds = s.noise_seeds if s.noise_seeds is not None else [base.noise_seed]
        if not has_noise(base):
            noise_seeds = noise_seeds[:1]
        yield replace(
            p,
            block=(*p.block, i),
            condition=cond,
            overrides=combo,
            overrides_json=schema.canonical_json(combo),
            gp_seeds=tuple(gp_seeds),
            noise_seeds=tuple(noise_seeds),
        )


def _gp_seeds(plan: Plan, p: Point) -> Iterator[Point]:
    """Axis: the GP seeds."""
    for i, gs in enumerate(p.gp_seeds):
        yield replace(p, block=(*p.block, i), gp_seed=gs)


def _noise_seeds(plan: Plan, p: Point) -> Iterator[Point]:
    """Axis: the noise seeds, each with the problem parsed as run and how it is measured: split roles time the
    first seed pair `repeats` times and run every other pair once untimed; joint roles every cell alike."""
    from mpcbench.harness.plan.overrides import problem_table
    from mpcbench.spec.problem import parse_problem

    s = plan.suite
    pdata, pfile = s.problem_data[p.problem_name], str(s.problem_files[p.problem_name])
    for ns in p.noise_seeds:
        pb = parse_problem(problem_table(pdata, p.overrides, p.gp_seed, ns, condition=p.condition), pfile)
        timed_pair = (p.gp_seed, ns) == (p.gp_seeds[0], p.noise_seeds[0])
        if not plan.split or timed_pair:
            measure = {"timed": s.timing, "repeats": s.repeats, "repeats_split": plan.split}
        else:
            measure = {"timed": False, "repeats": 1, "repeats_split": False}
        yield replace(p, noise_seed=ns, problem=pb, problem_rec=_problem_record(pb), **measure)


def _controllers(plan: Plan, p: Point) -> Iterator[Point]:
    """Axis: the controllers; one without a GP only at the first GP seed (the seed changes nothing for it)."""
    from mpcbench.spec.names import GP_CONTROLLERS

    for ctl in plan.suite.controllers:
        if ctl in GP_CONTROLLERS or p.gp_seed == p.gp_seeds[0]:
            yield replace(p, controller=ctl)


def _support_sizes(plan: Plan, p: Point) -> Iterator[Point]:
    """Axis: a GP controller's support sizes M (the suite's, or the problem's own); an M that `SupportPlan`
    refuses on this problem is left out with a note. None for the other controllers."""
    from mpcbench.spec.names import GP_CONTROLLERS
    from mpcbench.spec.support import SupportPlan

    if p.controller not in GP_CONTROLLERS:
        yield p
        return
    for M in plan.suite.support_sizes or [SupportPlan.default_M(p.problem.gp, p.controller)]:
        found = SupportPlan.problem(p.problem.gp, p.controller, M)  # what M means and may be: one definition
        if found is not None:
            plan.notes.append(f"{p.problem.id}: {p.controller} M = {M} left out: expected {found[0]}")
        else:
            yield replace(p, support_size=M)


def _presets(plan: Plan, p: Point) -> Iterator[Point]:
    """Axis: the suite's solver presets of an MPC controller (none for pid)."""
    for preset in [None] if p.controller == "pid" else plan.suite.solvers:
        yield replace(p, preset=preset)


def _exported_fits(plan: Plan, p: Point) -> Iterator[Point]:
    """Filter: an exported controller's preset runs only in the cell of the controller, problem, M, GP seed,
    horizon and overrides it was exported with (they are compiled into the library; a ``duration`` override,
    the length of the run, is not); a cell left out is said in the notes. Every other preset passes."""
    pr = plan.suite.presets.get(p.preset) if p.preset else None
    if pr is None or pr.backend != "exported":
        yield p
        return
    from mpcbench.backends.exported import project_dir, read_manifest

    man, _ = read_manifest(project_dir(pr))  # validated when the preset was loaded
    man = man or {}
    got = {"controller": p.controller, "problem": p.problem.id, "support_size": p.support_size}
    got["horizon"] = p.problem.horizon
    if man.get("gp_seed") is not None:
        got["gp_seed"] = p.gp_seed
    got["overrides"] = {k: v for k, v in p.overrides.items() if k not in ("duration", "N", "horizon")}
    want = dict(man, overrides={k: v for k, v in (man.get("overrides") or {}).items() if k != "duration"})
    for k, v in got.items():
        if want.get(k) != v:
            plan.notes.append(
                f"{p.problem.id}: {p.controller} / {p.preset} left out at {k} = {v!r}: its project {project_dir(pr)} "
                f"was exported with {k} = {want.get(k)!r} (the configuration is compiled in)"
            )
            return
    yield p


def _not_excluded(plan: Plan, p: Point) -> Iterator[Point]:
    """Filter: the cell unless an ``exclude`` entry matches it: every key, each a value or a list of values (any
    of them); a key naming an ``[overrides]`` axis matches that axis' value of the cell."""
    from mpcbench.harness.plan.overrides import EXCLUDE_KEYS

    def one(k, v) -> bool:
        if k == "problem":
            return p.problem.id == v or p.problem_name == v
        if k == "solver":
            return (p.preset or "") == v
        if k == "condition":
            return p.condition.id == v
        if k not in EXCLUDE_KEYS:
            return k in p.overrides and p.overrides[k] == v
        return getattr(p, k) == v  # controller, support_size, gp_seed, noise_seed

    # a list is one value of a list-valued override axis, or a list of values
    if not any(
        all(any(one(k, x) for x in ([v] + v if isinstance(v, list) else [v])) for k, v in e.items())
        for e in plan.suite.exclude
    ):
        yield p


# The product the suite declares, outer to inner (the run order is `expand.run_order`'s, repeat-major): each axis a
# function of the cell so far yielding its values, each filter yielding the cell or nothing. The real-time
# variants and the repeats (`expand`) are walked per cell of this product.
AXES: tuple[Callable[[Plan, Point], Iterator[Point]], ...] = (
    _problems,
    _conditions,
    _gp_seeds,
    _noise_seeds,
    _controllers,
    _support_sizes,
    _presets,
    _exported_fits,
    _not_excluded,
)


def walk(plan: Plan) -> Iterator[Point]:
    """The cells of the product of `AXES`, depth first (the nested loops' order), lazily."""
    points: Iterable[Point] = (Point(),)
    for axis in AXES:
        points = _then(axis, plan, points)
    return iter(points)


def _then(axis, plan: Plan, points: Iterable[Point]) -> Iterator[Point]:
    for p in points:
        yield from axis(plan, p)


def _condition_combos(suite) -> list:
    """(condition, overrides) pairs: every condition of the suite (default: ideal) x every override combination."""
    import itertools

    from mpcbench.harness.plan.overrides import override_combinations
    from mpcbench.spec.conditions import Condition

    conds = list(suite.conditions.values()) or [Condition("ideal", "", "<default>")]
    return list(itertools.product(conds, override_combinations(suite.overrides)))
