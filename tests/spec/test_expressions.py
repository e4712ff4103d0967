"""Tests of mpcbench.spec.expressions: values, rejections, safety, and a numpy cross-check."""

from __future__ import annotations

import ast
import builtins
import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, note, settings
from hypothesis import strategies as st

from mpcbench.spec.expressions import (
    ALLOWED_FUNCTIONS,
    ExpressionError,
    expression_function,
    parse_expression,
)


def value(src, t):
    """Evaluate expression ``src`` at time ``t`` [s] through a CasADi Function."""
    return float(expression_function(src)(t))


# ---- values ---------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "src, t, expected",
    [
        ("2.5*sin(0.35*t)", 1.3, 2.5 * np.sin(0.35 * 1.3)),
        ("if_else(t < 5, 1.5*t, 7.5)", 2.0, 3.0),
        ("if_else(t < 5, 1.5*t, 7.5)", 6.0, 7.5),
        ("if_else(t < 5, 1.5*t, 7.5)", 5.0, 7.5),
        ("atan2(t, 2)", -1.5, np.arctan2(-1.5, 2.0)),
        ("atan2(2, t)", -1.5, np.arctan2(2.0, -1.5)),
        ("min(t, 3)", 2.0, 2.0),
        ("min(t, 3)", 4.0, 3.0),
        ("max(t, 3)", 2.0, 3.0),
        ("max(t, 3)", 4.0, 4.0),
        ("-t**2", 3.0, -9.0),
        ("2**-1", 0.0, 0.5),
        ("2**3**2", 0.0, 512.0),
        ("t / 2 / 4", 8.0, 1.0),
        ("1 + 2*t", 3.0, 7.0),
        ("(1 + 2)*t", 3.0, 9.0),
        ("+t - -t", 1.5, 3.0),
        ("abs(-t)", 2.5, 2.5),
        ("abs(-t)", -2.5, 2.5),
        ("sqrt(t)", 2.0, np.sqrt(2.0)),
        ("exp(t)", 0.7, np.exp(0.7)),
        ("log(t)", 3.1, np.log(3.1)),
        ("tan(t)", 0.4, np.tan(0.4)),
        ("cos(pi*t)", 1.0, -1.0),
        ("pi", 0.0, np.pi),
        ("t**t", 2.0, 4.0),
        ("t**t", 0.5, 0.5**0.5),
        ("t**64", 1.01, 1.01**64),
        ("t**-64", 1.01, 1.01**-64),
        ("t < 2", 2.0, 0.0),
        ("t <= 2", 2.0, 1.0),
        ("t > 2", 2.0, 0.0),
        ("t >= 2", 2.0, 1.0),
        ("(t > 1)*10", 3.0, 10.0),
        ("1e-3*t", 2.0, 2e-3),
        ("4", 9.0, 4.0),
        ("  2*t", 1.5, 3.0),
        ("(t +\n 1)", 1.5, 2.5),
    ],
)
def test_values(src, t, expected):
    assert value(src, t) == pytest.approx(expected, rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("number", [3, 2.5, -1, 0, 1e300])
def test_plain_numbers_are_constants(number):
    t = ca.SX.sym("t")
    expr = parse_expression(number, t)
    assert isinstance(expr, ca.SX) and expr.is_constant()
    assert float(ca.evalf(expr)) == float(number)


def test_result_is_sx_of_t_and_function_named():
    t = ca.SX.sym("t")
    expr = parse_expression("2*t + 1", t)
    assert isinstance(expr, ca.SX) and expr.shape == (1, 1)
    assert ca.depends_on(expr, t)
    f = expression_function("2*t", name="ref_x")
    assert f.name() == "ref_x" and f.n_in() == 1 and f.n_out() == 1
    assert float(f(4.0)) == 8.0


def test_allowed_functions_table():
    arity = {name: n for name, (n, _) in ALLOWED_FUNCTIONS.items()}
    assert arity == {
        "sin": 1,
        "cos": 1,
        "tan": 1,
        "exp": 1,
        "log": 1,
        "sqrt": 1,
        "abs": 1,
        "atan2": 2,
        "min": 2,
        "max": 2,
        "if_else": 3,
    }
    assert ALLOWED_FUNCTIONS["abs"][1] is ca.fabs
    assert ALLOWED_FUNCTIONS["min"][1] is ca.fmin and ALLOWED_FUNCTIONS["max"][1] is ca.fmax


def test_error_format():
    t = ca.SX.sym("t")
    with pytest.raises(ExpressionError) as info:
        parse_expression("t + x", t)
    err = info.value
    assert isinstance(err, ValueError)
    assert str(err) == "unknown name 'x' at column 5"
    assert (err.column, err.token) == (5, "x")
    with pytest.raises(ExpressionError) as info:
        parse_expression("eval('1')", t)
    assert str(info.value) == "function 'eval' is not allowed at column 1"


# ---- rejections -----------------------------------------------------------------------------------
# (source, offending token named in the message, expected column or None to skip)
REJECTED = [
    ("__import__('os').system('true')", "__import__", 1),
    ("t.real", ".real", 2),
    ("lambda: 1", "lambda: 1", 1),
    ("[t for t in (1,)]", "[t for t in (1,)]", 1),
    ("(t for t in (1,))", "(t for t in (1,))", 1),
    ("x + 1", "x", 1),
    ("e", "e", 1),
    ("open('f')", "open", 1),
    ("t(1)", "t", 1),
    ("(sin)(t)", "(sin)", 1),
    ("sin(t, 1)", "sin", 1),
    ("if_else(t, 1)", "if_else", 1),
    ("sin(x=t)", "x", 5),
    ("t[0]", "[0]", 2),
    ("'a'", "'a'", 1),
    ("b'a'", "b'a'", 1),
    ("f'{t}'", "f'{t}'", 1),
    ("1j", "1j", 1),
    ("None", "None", 1),
    ("True + t", "True", 1),
    ("9**9**9", "9**9", 4),
    ("t**1000", "1000", 4),
    ("t ** -65", "-65", 6),
    ("t == 1", "==", 3),
    ("t != 1", "!=", 3),
    ("t  %  2", "%", 4),
    ("t // 2", "//", 3),
    ("t @ t", "@", 3),
    ("t & 1", "&", 3),
    ("~t", "~", 1),
    ("1 if t else 2", "if", 3),
    ("t and 1", "and", 3),
    ("not t", "not", 1),
    ("1 < t < 2", "<", 7),
    ("(t, 1)", "(t, 1)", 1),
    ("{t: 1}", "{t: 1}", 1),
    ("(y := 1)", "y := 1", 2),
    ("sin(*t)", "*t", 5),
    ("sin(t", "(", 4),
    ("  x", "x", 3),
    ("t.__class__.__mro__", ".__class__", 2),
    # cut short: reported where the expression ends, not at column 1
    ("2*t +", "+", 5),
    ("sin(2*t, ", ",", 8),
    ("  t <", "<", 5),
]


@pytest.mark.parametrize("src, token, column", REJECTED)
def test_rejected(src, token, column):
    with pytest.raises(ExpressionError) as info:
        parse_expression(src, ca.SX.sym("t"))
    err = info.value
    assert err.token == token
    assert repr(token) in str(err)
    if column is not None:
        assert err.column == column
        assert str(err).endswith(f" at column {column}")


def test_huge_exponent_message():
    with pytest.raises(ExpressionError, match="exponent too large"):
        parse_expression("t**1000", ca.SX.sym("t"))


def test_too_long():
    src = "+".join(["t"] * 2500)  # 4999 characters, otherwise valid
    with pytest.raises(ExpressionError, match="too long.*2000") as info:
        parse_expression(src, ca.SX.sym("t"))
    assert info.value.column is None
    parse_expression("t" + " " * 1999, ca.SX.sym("t"))  # exactly at the limit: fine


@pytest.mark.parametrize(
    "src, column",
    [
        ("(" * 200 + "t" + ")" * 200, 51),
        ("-" * 1999 + "t", 51),
        ("sin(" * 60 + "t" + ")" * 60, None),
    ],
)
def test_too_deep(src, column):
    with pytest.raises(ExpressionError, match="nesting deeper than 50") as info:
        parse_expression(src, ca.SX.sym("t"))
    if column is not None:
        assert info.value.column == column
    parse_expression("(" * 50 + "t" + ")" * 50, ca.SX.sym("t"))  # 50 levels: fine


@pytest.mark.parametrize("bad, kind", [(True, "bool"), (None, "NoneType"), ([1], "list"), (b"t", "bytes")])
def test_non_string_non_number(bad, kind):
    with pytest.raises(ExpressionError) as info:
        parse_expression(bad, ca.SX.sym("t"))
    assert str(info.value) == f"expected a string expression of t or a number, got {kind}"


@pytest.mark.parametrize(
    "payload",
    [
        "__import__('os').system('touch {p}')",
        "__import__('pathlib').Path('{p}').touch()",
        "open('{p}', 'w')",
        "[__import__('os').system('touch {p}') for _ in (1,)]",
        "sin(__import__('os').system('touch {p}'))",
    ],
)
def test_attack_has_no_side_effect(tmp_path, monkeypatch, payload):
    target = tmp_path / "pwned"
    src = payload.format(p=target)
    calls = []
    real_compile = builtins.compile

    def guarded_compile(source, filename, mode, flags=0, *args, **kwargs):
        calls.append(flags)
        if not flags & ast.PyCF_ONLY_AST:
            raise AssertionError("compile() to code object called")
        return real_compile(source, filename, mode, flags, *args, **kwargs)

    def forbidden(*args, **kwargs):
        raise AssertionError("eval/exec called")

    monkeypatch.setattr(builtins, "compile", guarded_compile)
    monkeypatch.setattr(builtins, "eval", forbidden)
    monkeypatch.setattr(builtins, "exec", forbidden)
    with pytest.raises(ExpressionError):
        parse_expression(src, ca.SX.sym("t"))
    parse_expression("2*sin(t)", ca.SX.sym("t"))  # a valid one goes through the same guards
    assert calls and all(f & ast.PyCF_ONLY_AST for f in calls)
    assert not target.exists()


# ---- property: CasADi result == independent numpy evaluation of the same AST ---------------------
NP_FUNCS = {
    "sin": np.sin,
    "cos": np.cos,
    "tan": np.tan,
    "exp": np.exp,
    "log": np.log,
    "sqrt": np.sqrt,
    "abs": np.abs,
    "atan2": np.arctan2,
    "min": np.fmin,
    "max": np.fmax,
}
NP_BINOPS = {
    ast.Add: np.add,
    ast.Sub: np.subtract,
    ast.Mult: np.multiply,
    ast.Div: np.divide,
    ast.Pow: np.power,
}
NP_CMP = {ast.Lt: np.less, ast.LtE: np.less_equal, ast.Gt: np.greater, ast.GtE: np.greater_equal}


class Ref:
    """Numpy reference evaluator of the generated AST.

    Also records the scale of the intermediates and whether an IEEE edge case
    occurred where CasADi's algebraic simplifications (0*x -> 0, x-x -> 0,
    x/x -> 1) may legitimately differ: a nan/inf fed into a further operation,
    or a (signed) zero fed into a sign-sensitive one (/, **, atan2).
    """

    def __init__(self, t: float):
        self.t = np.float64(t)
        self.scale = 1.0
        self.ieee_edge = False

    def __call__(self, node):
        v = np.float64(self._eval(node))
        if np.isfinite(v):
            self.scale = max(self.scale, abs(float(v)))
        return v

    def _args(self, nodes):
        vals = [self(n) for n in nodes]
        if not all(np.isfinite(vals)):
            self.ieee_edge = True
        return vals

    def _eval(self, node):
        if isinstance(node, ast.Constant):
            return node.value
        if isinstance(node, ast.Name):
            return {"t": self.t, "pi": np.pi}[node.id]
        if isinstance(node, ast.BinOp):
            a, b = self._args([node.left, node.right])
            if (isinstance(node.op, ast.Div) and b == 0) or (isinstance(node.op, ast.Pow) and a == 0):
                self.ieee_edge = True
            return NP_BINOPS[type(node.op)](a, b)
        if isinstance(node, ast.UnaryOp):
            (a,) = self._args([node.operand])
            return -a if isinstance(node.op, ast.USub) else a
        if isinstance(node, ast.Compare):
            a, b = self._args([node.left, node.comparators[0]])
            return 1.0 if NP_CMP[type(node.ops[0])](a, b) else 0.0
        if isinstance(node, ast.Call):
            if node.func.id == "if_else":
                (c,) = self._args([node.args[0]])
                (chosen,) = self._args([node.args[1] if c != 0 else node.args[2]])  # nan counts as true
                return chosen
            args = self._args(node.args)
            if node.func.id == "atan2" and 0 in args:
                self.ieee_edge = True
            return NP_FUNCS[node.func.id](*args)
        raise AssertionError(f"generator produced {ast.dump(node)}")


_number = st.one_of(
    st.integers(0, 9).map(str),
    st.floats(0, 10, allow_nan=False, allow_infinity=False).map(repr),
)
_leaf = st.one_of(st.just("t"), st.just("pi"), _number)
_exponent = st.sampled_from(["2", "3", "0.5", "-1", "-2", "1.5", "t", "(t)", "(-t)"])


def _extend(sub):
    return st.one_of(
        st.tuples(sub, st.sampled_from(["+", "-", "*", "/"]), sub, st.booleans()).map(
            lambda x: f"({x[0]}) {x[1]} ({x[2]})" if x[3] else f"{x[0]} {x[1]} {x[2]}"
        ),
        st.tuples(sub, _exponent).map(lambda x: f"({x[0]})**{x[1]}"),
        sub.map(lambda a: f"-{a}"),
        sub.map(lambda a: f"+({a})"),
        st.tuples(sub, st.sampled_from(["<", "<=", ">", ">="]), sub).map(lambda x: f"({x[0]} {x[1]} {x[2]})"),
        st.tuples(st.sampled_from(["sin", "cos", "tan", "exp", "log", "sqrt", "abs"]), sub).map(
            lambda x: f"{x[0]}({x[1]})"
        ),
        st.tuples(st.sampled_from(["atan2", "min", "max"]), sub, sub).map(lambda x: f"{x[0]}({x[1]}, {x[2]})"),
        st.tuples(sub, sub, sub).map(lambda x: f"if_else({x[0]}, {x[1]}, {x[2]})"),
    )


expressions = st.recursive(_leaf, _extend, max_leaves=10)
times = st.one_of(
    st.sampled_from([0.0, -0.0, 1.0, -1.0, 0.5, 2.0, math.pi / 2]),
    st.floats(-20, 20, allow_nan=False),
)


def _depth(node) -> int:
    return 1 + max((_depth(c) for c in ast.iter_child_nodes(node) if isinstance(c, ast.expr)), default=0)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(src=expressions, t=times)
def test_matches_numpy_reference(src, t):
    tree = ast.parse(src, mode="eval").body
    assume(_depth(tree) <= 40 and len(src) <= 2000)
    got = value(src, t)
    ref = Ref(t)
    with np.errstate(all="ignore"):
        want = float(ref(tree))
    note(f"src={src!r} t={t!r} casadi={got!r} numpy={want!r}")
    if ref.ieee_edge:
        return  # see Ref: IEEE corner where simplified CasADi graphs may differ
    if math.isnan(want):
        assert math.isnan(got)
    elif math.isinf(want):
        assert got == want
    else:
        # rtol on the result, plus a tiny atol on the scale of the intermediates
        # (cancellation of last-bit differences between libm and numpy)
        assert math.isclose(got, want, rel_tol=1e-9, abs_tol=1e-12 * ref.scale)
