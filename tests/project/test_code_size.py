"""Every module in `mpcbench/` a reader can hold: no module above 500 physical lines and no function
or method above 100 lines (``end_lineno - lineno + 1``, decorators not counted). No allowlist."""

from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[2] / "mpcbench"
MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 100


def _sizes() -> tuple[list[tuple[str, int]], list[tuple[str, int]]]:
    """(modules above the limit, functions above the limit), each as (name, lines)."""
    big_modules: list[tuple[str, int]] = []
    big_functions: list[tuple[str, int]] = []
    for path in sorted(PKG.rglob("*.py")):
        if "__pycache__" in path.parts:
            continue
        rel = path.relative_to(PKG.parent).as_posix()
        text = path.read_text()
        n = len(text.splitlines())
        if n > MAX_MODULE_LINES:
            big_modules.append((rel, n))
        for node in ast.walk(ast.parse(text, filename=rel)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = (node.end_lineno or node.lineno) - node.lineno + 1
                if length > MAX_FUNCTION_LINES:
                    big_functions.append((f"{rel}:{node.lineno} {node.name}", length))
    return big_modules, big_functions


def test_the_size_check_sees_the_package():
    # a guard against a check that cannot fail: the walk finds the package's modules and functions
    assert len(list(PKG.rglob("*.py"))) > 50
    assert (PKG / "cli").is_dir()


def test_no_module_above_500_lines_and_no_function_above_100():
    big_modules, big_functions = _sizes()
    lines = [f"module {name}: {n} lines (> {MAX_MODULE_LINES})" for name, n in big_modules]
    lines += [f"function {name}: {n} lines (> {MAX_FUNCTION_LINES})" for name, n in big_functions]
    assert not lines, "split these:\n" + "\n".join(lines)
