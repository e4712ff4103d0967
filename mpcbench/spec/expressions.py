"""Safe parsing of time expressions (references, disturbances) into CasADi.

Problem files (TOML) give time-varying quantities as expressions of the time
``t`` (in seconds), e.g. ``"2.5*sin(0.35*t)"`` or
``"if_else(t < 5, 1.5*t, 7.5)"``; a plain int/float is accepted as a constant.
The unit of the result is whatever the problem file says the quantity is in.

The source is parsed with :func:`ast.parse` (``mode="eval"``) and the syntax
tree is walked against a whitelist; nothing is ever passed to ``eval``,
``exec`` or ``compile``.  Allowed are number literals, the names ``t`` and
``pi``, ``+ - * / **``, unary ``+``/``-``, parentheses, single comparisons
``< <= > >=`` and calls of the functions in :data:`ALLOWED_FUNCTIONS`.
Everything else raises :class:`ExpressionError` naming the offending token and
its 1-based column.
"""

from __future__ import annotations

import ast
import math
import re
import warnings
from typing import Callable

import casadi as ca

__all__ = [
    "ExpressionError",
    "ALLOWED_FUNCTIONS",
    "MAX_LENGTH",
    "MAX_DEPTH",
    "MAX_EXPONENT",
    "parse_expression",
    "expression_function",
]

#: Longest accepted source string, in characters.
MAX_LENGTH = 2000
#: Deepest accepted nesting (brackets in the source, and depth of the syntax tree).
MAX_DEPTH = 50
#: Largest accepted magnitude of a constant exponent in ``a ** b``.
MAX_EXPONENT = 64

#: name -> (arity, CasADi function).  All arguments are positional.
ALLOWED_FUNCTIONS: dict[str, tuple[int, Callable]] = {
    "sin": (1, ca.sin),
    "cos": (1, ca.cos),
    "tan": (1, ca.tan),
    "exp": (1, ca.exp),
    "log": (1, ca.log),
    "sqrt": (1, ca.sqrt),
    "abs": (1, ca.fabs),
    "atan2": (2, ca.atan2),
    "min": (2, ca.fmin),
    "max": (2, ca.fmax),
    "if_else": (3, ca.if_else),
}

_BINOPS: dict[type, tuple[str, Callable | None]] = {
    ast.Add: ("+", lambda a, b: a + b),
    ast.Sub: ("-", lambda a, b: a - b),
    ast.Mult: ("*", lambda a, b: a * b),
    ast.Div: ("/", lambda a, b: a / b),
    ast.Pow: ("**", None),  # handled separately (exponent check)
    ast.Mod: ("%", None),
    ast.FloorDiv: ("//", None),
    ast.MatMult: ("@", None),
    ast.LShift: ("<<", None),
    ast.RShift: (">>", None),
    ast.BitOr: ("|", None),
    ast.BitXor: ("^", None),
    ast.BitAnd: ("&", None),
}

_CMPOPS: dict[type, tuple[str, Callable | None]] = {
    ast.Lt: ("<", lambda a, b: a < b),
    ast.LtE: ("<=", lambda a, b: a <= b),
    ast.Gt: (">", lambda a, b: a > b),
    ast.GtE: (">=", lambda a, b: a >= b),
    ast.Eq: ("==", None),
    ast.NotEq: ("!=", None),
    ast.Is: ("is", None),
    ast.IsNot: ("is not", None),
    ast.In: ("in", None),
    ast.NotIn: ("not in", None),
}

_UNARYOPS: dict[type, str] = {ast.USub: "-", ast.UAdd: "+", ast.Not: "not", ast.Invert: "~"}

# Human-readable names of rejected node kinds.
_NODE_NAMES: dict[type, str] = {
    ast.Attribute: "attribute access",
    ast.Subscript: "subscript",
    ast.Lambda: "lambda",
    ast.ListComp: "list comprehension",
    ast.SetComp: "set comprehension",
    ast.DictComp: "dict comprehension",
    ast.GeneratorExp: "generator expression",
    ast.Starred: "starred expression",
    ast.JoinedStr: "f-string",
    ast.FormattedValue: "f-string",
    ast.Tuple: "tuple",
    ast.List: "list",
    ast.Dict: "dict",
    ast.Set: "set",
    ast.NamedExpr: "assignment expression",
    ast.IfExp: "conditional expression",
    ast.BoolOp: "boolean operator",
    ast.Await: "await",
    ast.Yield: "yield",
    ast.YieldFrom: "yield",
    ast.Slice: "slice",
}

_NEWLINE = re.compile(r"\r\n|\r|\n")
_MAX_TOKEN_SHOWN = 40


class ExpressionError(ValueError):
    """Bad expression; ``.column`` is 1-based (or None), ``.token`` is the offending text.

    ``message`` is the bare description; when a column is given,
    ``" at column N"`` is appended, so ``str(err)`` reads e.g.
    ``"unknown name 'x' at column 5"``.  The column is the 1-based character
    position in the source string (for one-line sources: the column).
    """

    def __init__(self, message: str, column: int | None = None, token: str | None = None):
        self.message = message
        self.column = column
        self.token = token
        full = message if column is None else f"{message} at column {column}"
        super().__init__(full)


def _shown(token: str) -> str:
    """Token as quoted in messages (truncated if long)."""
    if len(token) > _MAX_TOKEN_SHOWN:
        token = token[: _MAX_TOKEN_SHOWN - 3] + "..."
    return repr(token)


class _Converter:
    """Walk a validated-size AST and build the CasADi expression."""

    def __init__(self, src: str, offset: int, t):
        self.src = src  # the parsed text (leading whitespace stripped)
        self.offset = offset  # number of characters stripped from the original
        self.t = t
        self.line_starts = [0] + [m.end() for m in _NEWLINE.finditer(src)]

    # -- positions -------------------------------------------------------
    def index(self, lineno: int, col: int) -> int:
        """0-based index into self.src of (1-based line, 0-based column); source is ASCII."""
        return self.line_starts[lineno - 1] + col

    def column(self, node: ast.AST) -> int:
        return self.index(node.lineno, node.col_offset) + self.offset + 1

    def segment(self, node: ast.AST) -> str:
        start = self.index(node.lineno, node.col_offset)
        end = self.index(node.end_lineno, node.end_col_offset)
        return self.src[start:end]

    def between(self, left: ast.AST, right: ast.AST, symbol: str) -> int:
        """1-based column of ``symbol`` located between two sibling nodes."""
        start = self.index(left.end_lineno, left.end_col_offset)
        end = self.index(right.lineno, right.col_offset)
        pos = self.src.find(symbol, start, end)
        if pos < 0:  # should not happen; fall back to the gap start
            pos = start
        return pos + self.offset + 1

    def fail(self, message: str, node: ast.AST, token: str | None = None):
        token = self.segment(node) if token is None else token
        raise ExpressionError(message, self.column(node), token)

    # -- conversion ------------------------------------------------------
    def convert(self, node: ast.AST):
        if isinstance(node, ast.Constant):
            return self.constant(node)
        if isinstance(node, ast.Name):
            return self.name(node)
        if isinstance(node, ast.BinOp):
            return self.binop(node)
        if isinstance(node, ast.UnaryOp):
            return self.unaryop(node)
        if isinstance(node, ast.Compare):
            return self.compare(node)
        if isinstance(node, ast.Call):
            return self.call(node)
        if isinstance(node, ast.Attribute):
            # Report the innermost problem first, e.g. '__import__' in
            # "__import__('os').system", then the attribute itself.
            self.convert(node.value)
            col = self.between(node.value, _End(node), ".")
            raise ExpressionError(f"attribute access {_shown('.' + node.attr)} is not allowed", col, "." + node.attr)
        if isinstance(node, ast.Subscript):
            self.convert(node.value)
            col = self.between(node.value, _End(node), "[")
            tok = self.segment(node)[col - self.column(node) :]
            raise ExpressionError(f"subscript {_shown(tok)} is not allowed", col, tok)
        if isinstance(node, ast.IfExp):
            col = self.between(node.body, node.test, "if")
            raise ExpressionError("use if_else(cond, a, b): conditional expression 'if' is not allowed", col, "if")
        if isinstance(node, ast.BoolOp):
            word = "and" if isinstance(node.op, ast.And) else "or"
            col = self.between(node.values[0], node.values[1], word)
            raise ExpressionError(f"boolean operator {_shown(word)} is not allowed", col, word)
        what = _NODE_NAMES.get(type(node), type(node).__name__)
        tok = self.segment(node)
        self.fail(f"{what} {_shown(tok)} is not allowed", node, tok)

    def constant(self, node: ast.Constant):
        value = node.value
        tok = self.segment(node)
        if isinstance(value, bool) or value is None or value is Ellipsis:
            self.fail(f"constant {_shown(tok)} is not allowed", node, tok)
        if isinstance(value, str):
            self.fail(f"string literal {_shown(tok)} is not allowed", node, tok)
        if isinstance(value, bytes):
            self.fail(f"bytes literal {_shown(tok)} is not allowed", node, tok)
        if isinstance(value, complex):
            self.fail(f"complex number {_shown(tok)} is not allowed", node, tok)
        if isinstance(value, (int, float)):
            try:
                return self._const(float(value))
            except OverflowError:
                self.fail(f"number {_shown(tok)} is too large", node, tok)
        self.fail(f"literal {_shown(tok)} is not allowed", node, tok)  # pragma: no cover

    def name(self, node: ast.Name):
        if node.id == "t":
            return self.t
        if node.id == "pi":
            return self._const(math.pi)
        if node.id in ALLOWED_FUNCTIONS:
            self.fail(f"function {_shown(node.id)} must be called", node, node.id)
        self.fail(f"unknown name {_shown(node.id)}", node, node.id)

    def _const(self, value: float):
        return ca.SX(value) if isinstance(self.t, ca.SX) else ca.MX(value)

    def binop(self, node: ast.BinOp):
        symbol, fun = _BINOPS.get(type(node.op), (type(node.op).__name__, None))
        if isinstance(node.op, ast.Pow):
            base = self.convert(node.left)
            exponent = self.convert(node.right)
            value = _constant_value(exponent)
            if value is not None and not (abs(value) <= MAX_EXPONENT or math.isnan(value)):
                tok = self.segment(node.right)
                raise ExpressionError(
                    f"exponent too large (|exponent| > {MAX_EXPONENT}): {_shown(tok)}",
                    self.column(node.right),
                    tok,
                )
            return base**exponent
        if fun is None:
            col = self.between(node.left, node.right, symbol)
            raise ExpressionError(f"operator {_shown(symbol)} is not allowed", col, symbol)
        return fun(self.convert(node.left), self.convert(node.right))

    def unaryop(self, node: ast.UnaryOp):
        if isinstance(node.op, ast.USub):
            return -self.convert(node.operand)
        if isinstance(node.op, ast.UAdd):
            return self.convert(node.operand)
        symbol = _UNARYOPS.get(type(node.op), type(node.op).__name__)
        what = "boolean operator" if isinstance(node.op, ast.Not) else "operator"
        self.fail(f"{what} {_shown(symbol)} is not allowed", node, symbol)

    def compare(self, node: ast.Compare):
        operands = [node.left, *node.comparators]
        for i, op in enumerate(node.ops):
            symbol, fun = _CMPOPS.get(type(op), (type(op).__name__, None))
            if fun is None:
                first = symbol.split()[0]
                col = self.between(operands[i], operands[i + 1], first)
                raise ExpressionError(f"operator {_shown(symbol)} is not allowed", col, symbol)
        if len(node.ops) > 1:
            symbol = _CMPOPS[type(node.ops[1])][0]
            col = self.between(operands[1], operands[2], symbol)
            raise ExpressionError(f"chained comparison {_shown(symbol)} is not allowed", col, symbol)
        fun = _CMPOPS[type(node.ops[0])][1]
        return fun(self.convert(node.left), self.convert(node.comparators[0]))

    def call(self, node: ast.Call):
        func = node.func
        if not isinstance(func, ast.Name):
            self.convert(func)  # raises for attributes, subscripts, calls, ...
            tok = self.segment(func)
            self.fail(f"calling {_shown(tok)} is not allowed", func, tok)
        if (func.lineno, func.col_offset) != (node.lineno, node.col_offset):
            # e.g. "(sin)(t)": the callee is parenthesised
            start = self.index(node.lineno, node.col_offset)
            close = self.src.find(")", self.index(func.end_lineno, func.end_col_offset))
            tok = self.src[start : close + 1]
            self.fail(f"call functions by their bare name: calling {_shown(tok)} is not allowed", node, tok)
        if func.id not in ALLOWED_FUNCTIONS:
            self.fail(f"function {_shown(func.id)} is not allowed", func, func.id)
        arity, fun = ALLOWED_FUNCTIONS[func.id]
        for kw in node.keywords:
            tok = kw.arg if kw.arg is not None else "**"
            self.fail(f"keyword argument {_shown(tok)} is not allowed in {func.id}()", kw, tok)
        for arg in node.args:
            if isinstance(arg, ast.Starred):
                self.fail(f"starred argument {_shown(self.segment(arg))} is not allowed", arg)
        if len(node.args) != arity:
            plural = "argument" if arity == 1 else "arguments"
            self.fail(f"function {_shown(func.id)} takes {arity} {plural} ({len(node.args)} given)", func, func.id)
        return fun(*[self.convert(arg) for arg in node.args])


class _End:
    """Zero-width pseudo node at the end of ``node`` (for :meth:`_Converter.between`)."""

    def __init__(self, node: ast.AST):
        self.lineno = self.end_lineno = node.end_lineno
        self.col_offset = self.end_col_offset = node.end_col_offset


def _constant_value(x) -> float | None:
    """Value of a constant CasADi scalar, or None if it depends on a symbol."""
    try:
        if not x.is_constant():
            return None
        return float(ca.evalf(x))
    except Exception:  # pragma: no cover - defensive
        return None


def _incomplete(body: str) -> bool:
    """True when ``body`` is a valid expression cut short: appending one operand makes it parse."""
    if not body.rstrip() or body.rstrip()[-1] not in "+-*/<>=,(":
        return False
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ast.parse(body.rstrip() + " 1" + ")" * max(body.count("(") - body.count(")"), 0), mode="eval")
    except SyntaxError:
        return False
    return True


def _check_bracket_depth(src: str) -> None:
    depth = 0
    for i, ch in enumerate(src):
        if ch in "([{":
            depth += 1
            if depth > MAX_DEPTH:
                raise ExpressionError(f"nesting deeper than {MAX_DEPTH} levels: {_shown(ch)}", i + 1, ch)
        elif ch in ")]}":
            depth = max(depth - 1, 0)


def _check_tree_depth(tree: ast.AST, conv: _Converter) -> None:
    """Iteratively reject syntax trees deeper than MAX_DEPTH (no recursion)."""
    stack = [(tree, 1)]
    while stack:
        node, depth = stack.pop()
        if depth > MAX_DEPTH:
            tok = conv.segment(node) if hasattr(node, "lineno") else ""
            raise ExpressionError(
                f"nesting deeper than {MAX_DEPTH} levels: {_shown(tok)}",
                conv.column(node) if hasattr(node, "lineno") else None,
                tok,
            )
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.expr, ast.keyword)):
                stack.append((child, depth + 1))


def parse_expression(src: str | int | float, t) -> "ca.SX":
    """Return the CasADi expression of ``src`` in the scalar symbol ``t``.

    ``src`` is an expression string of the time ``t`` (s) or a plain int/float
    (a constant).  ``t`` is a scalar ``casadi.SX`` symbol (``casadi.MX``
    works as well).  Raises :class:`ExpressionError` for anything outside the
    whitelist (see module docstring).
    """
    if not isinstance(t, (ca.SX, ca.MX)) or not t.is_scalar():
        raise TypeError(f"t must be a scalar casadi.SX (or MX) symbol, got {type(t).__name__}")
    const = ca.SX if isinstance(t, ca.SX) else ca.MX
    if isinstance(src, bool) or not isinstance(src, (str, int, float)):
        raise ExpressionError(f"expected a string expression of t or a number, got {type(src).__name__}")
    if isinstance(src, (int, float)):
        try:
            return const(float(src))
        except OverflowError:
            raise ExpressionError(f"number {_shown(str(src))} is too large", None, str(src)) from None

    src = str.__str__(src)  # plain str (e.g. from a str subclass of a TOML library)
    if len(src) > MAX_LENGTH:
        raise ExpressionError(f"expression too long: {len(src)} characters (limit {MAX_LENGTH})")
    for i, ch in enumerate(src):
        if not ch.isascii() or ch == "\x00":
            raise ExpressionError(f"character {_shown(ch)} is not allowed", i + 1, ch)
    _check_bracket_depth(src)

    body = src.lstrip()
    if not body.strip():
        raise ExpressionError("empty expression")
    offset = len(src) - len(body)
    conv = _Converter(body, offset, t)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            tree = ast.parse(body, mode="eval")
    except SyntaxError as err:
        if _incomplete(body):  # e.g. '2*t +': Python points at column 1; the mistake is at the end
            last = len(body.rstrip())
            token = body[last - 1]
            raise ExpressionError(
                f"syntax error: the expression ends after {_shown(token)}, an operand is missing", last + offset, token
            ) from None
        column, token = None, None
        if err.lineno is not None and err.offset is not None and err.lineno <= len(conv.line_starts):
            idx = conv.index(err.lineno, max(err.offset - 1, 0))
            column = idx + offset + 1
            token = body[idx] if idx < len(body) else "end of expression"
        where = f" (near {_shown(token)})" if token is not None and repr(token) not in err.msg else ""
        raise ExpressionError(f"syntax error: {err.msg}{where}", column, token) from None
    except (RecursionError, MemoryError):
        raise ExpressionError(f"nesting deeper than {MAX_DEPTH} levels") from None

    _check_tree_depth(tree.body, conv)
    return conv.convert(tree.body)


def expression_function(src: str | int | float, name: str = "f") -> ca.Function:
    """CasADi Function ``name(t) -> value`` of the expression ``src``; t is scalar time in s."""
    t = ca.SX.sym("t")
    expr = parse_expression(src, t)
    return ca.Function(name, [t], [expr], ["t"], ["value"])
