"""Border expressions in x, parsed without ever evaluating Python.

A border such as ``"15*cos(0.04*x) + 12"`` is parsed with :mod:`ast` (parsing runs no code) and
checked node by node against a whitelist: numbers, the variable ``x``, the constants ``pi`` and
``e``, ``+ - * / **``, unary minus and the functions listed in :data:`FUNCTIONS`. Anything else is
an :class:`ExpressionError`. The accepted tree is turned into a tree of small closures that
evaluate the value and its first two derivatives together (a second-order jet), which the nearest-
point search needs for Newton steps. Sub-trees without ``x`` are folded into constants once.
"""

from __future__ import annotations

import ast
import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
# Derivatives that do not vary with x stay Python floats, so constant factors cost no array operation.
Num = FloatArray | float
# A jet: value, first and second derivative with respect to x.
Jet = tuple[FloatArray, Num, Num]
_JetFn = Callable[[FloatArray], Jet]

FUNCTIONS = ("sin", "cos", "exp", "sqrt")
CONSTANTS = {"pi": math.pi, "e": math.e}
MAX_LENGTH = 2000
MAX_DEPTH = 60


class ExpressionError(ValueError):
    """The text is not a border expression we accept."""


@dataclass(frozen=True)
class _Const:
    value: float


@dataclass(frozen=True)
class _Var:
    fn: _JetFn


_Node = _Const | _Var


def _x_jet(x: FloatArray) -> Jet:
    return x, 1.0, 0.0


def _lift(node: _Node) -> _JetFn:
    if isinstance(node, _Var):
        return node.fn
    value = node.value
    return lambda x: (np.full_like(x, value), 0.0, 0.0)


def _add(a: _Node, b: _Node, sign: float) -> _Node:
    if isinstance(a, _Const) and isinstance(b, _Const):
        return _Const(a.value + sign * b.value)
    if isinstance(b, _Const):
        fa, cb = a.fn, sign * b.value  # type: ignore[union-attr]
        return _Var(lambda x: _shift(fa(x), cb))
    if isinstance(a, _Const):
        fb, ca = b.fn, a.value
        return _Var(lambda x: _shift(_scale(fb(x), sign), ca))
    fa2, fb2 = a.fn, b.fn

    def add(x: FloatArray) -> Jet:
        (u, u1, u2), (v, v1, v2) = fa2(x), fb2(x)
        return u + sign * v, u1 + sign * v1, u2 + sign * v2

    return _Var(add)


def _shift(j: Jet, c: float) -> Jet:
    return j[0] + c, j[1], j[2]


def _scale(j: Jet, c: float) -> Jet:
    return c * j[0], c * j[1], c * j[2]


def _mul(a: _Node, b: _Node) -> _Node:
    if isinstance(a, _Const) and isinstance(b, _Const):
        return _Const(a.value * b.value)
    if isinstance(a, _Const) or isinstance(b, _Const):
        c, v = (a, b) if isinstance(a, _Const) else (b, a)
        fv, cv = v.fn, c.value  # type: ignore[union-attr]
        return _Var(lambda x: _scale(fv(x), cv))
    fa, fb = a.fn, b.fn

    def mul(x: FloatArray) -> Jet:
        (u, u1, u2), (v, v1, v2) = fa(x), fb(x)
        return u * v, u1 * v + u * v1, u2 * v + 2.0 * u1 * v1 + u * v2

    return _Var(mul)


def _reciprocal(j: Jet) -> Jet:
    u, u1, u2 = j
    r = 1.0 / u
    r2 = r * r
    return r, -u1 * r2, (2.0 * u1 * u1 * r - u2) * r2


def _div(a: _Node, b: _Node) -> _Node:
    if isinstance(b, _Const):
        if b.value == 0.0:
            raise ExpressionError("division by zero")
        return _mul(a, _Const(1.0 / b.value))
    fb = b.fn
    return _mul(a, _Var(lambda x: _reciprocal(fb(x))))


def _pow(a: _Node, b: _Node) -> _Node:
    if not isinstance(b, _Const):
        raise ExpressionError("an exponent must not depend on x")
    p = b.value
    if isinstance(a, _Const):
        try:
            return _Const(float(math.pow(a.value, p)))
        except (OverflowError, ValueError) as exc:
            raise ExpressionError(f"{a.value} ** {p} is not a real number") from exc
    fa = a.fn

    def power(x: FloatArray) -> Jet:
        u, u1, u2 = fa(x)
        if p == 2.0:
            return u * u, 2.0 * u * u1, 2.0 * (u1 * u1 + u * u2)
        d0 = np.power(u, p)
        d1 = p * np.power(u, p - 1.0)
        d2 = p * (p - 1.0) * np.power(u, p - 2.0)
        return d0, d1 * u1, d2 * u1 * u1 + d1 * u2

    return _Var(power)


def _outer(d0: Callable[[FloatArray], FloatArray], a: _Node, name: str) -> _Node:
    """Chain rule for f(u) given f, f', f'' computed from u by d0."""
    if isinstance(a, _Const):
        with np.errstate(all="ignore"):
            value = float(d0(np.array([a.value]))[0])
        if not math.isfinite(value):
            raise ExpressionError(f"{name}({a.value}) is not a real number")
        return _Const(value)
    fa = a.fn
    return _Var(lambda x: _chain(name, fa(x)))


def _chain(name: str, j: Jet) -> Jet:
    u, u1, u2 = j
    if name == "sin":
        s, c = np.sin(u), np.cos(u)
        f0, f1, f2 = s, c, -s
    elif name == "cos":
        s, c = np.sin(u), np.cos(u)
        f0, f1, f2 = c, -s, -c
    elif name == "exp":
        f0 = np.exp(u)
        f1 = f2 = f0
    else:  # sqrt
        f0 = np.sqrt(u)
        f1 = 0.5 / f0
        f2 = -0.5 * f1 / u
    # u2 is 0.0 for every argument linear in x: skip its term then.
    second = f2 * (u1 * u1) if isinstance(u2, float) and u2 == 0.0 else f2 * (u1 * u1) + f1 * u2
    return f0, f1 * u1, second


_SCALAR = {"sin": np.sin, "cos": np.cos, "exp": np.exp, "sqrt": np.sqrt}


def _build(node: ast.AST, depth: int) -> _Node:
    if depth > MAX_DEPTH:
        raise ExpressionError(f"nested deeper than {MAX_DEPTH} levels")
    if isinstance(node, ast.Expression):
        return _build(node.body, depth + 1)
    if isinstance(node, ast.Constant):
        if isinstance(node.value, bool) or not isinstance(node.value, int | float):
            raise ExpressionError(f"{node.value!r} is not a number")
        value = float(node.value)
        if not math.isfinite(value):
            raise ExpressionError(f"{node.value!r} is not a finite number")
        return _Const(value)
    if isinstance(node, ast.Name):
        if node.id == "x":
            return _Var(_x_jet)
        if node.id in CONSTANTS:
            return _Const(CONSTANTS[node.id])
        raise ExpressionError(f"unknown name {node.id!r} (only x, pi and e)")
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.UAdd):
        inner = _build(node.operand, depth + 1)
        return _mul(_Const(-1.0 if isinstance(node.op, ast.USub) else 1.0), inner)
    if isinstance(node, ast.BinOp):
        left, right = _build(node.left, depth + 1), _build(node.right, depth + 1)
        if isinstance(node.op, ast.Add):
            return _add(left, right, 1.0)
        if isinstance(node.op, ast.Sub):
            return _add(left, right, -1.0)
        if isinstance(node.op, ast.Mult):
            return _mul(left, right)
        if isinstance(node.op, ast.Div):
            return _div(left, right)
        if isinstance(node.op, ast.Pow):
            return _pow(left, right)
        raise ExpressionError(f"operator {type(node.op).__name__} is not allowed (only + - * / **)")
    if isinstance(node, ast.Call):
        if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
            raise ExpressionError(f"only the functions {', '.join(FUNCTIONS)} are allowed")
        if len(node.args) != 1 or node.keywords:
            raise ExpressionError(f"{node.func.id}() takes exactly one argument")
        name = node.func.id
        return _outer(_SCALAR[name], _build(node.args[0], depth + 1), name)
    raise ExpressionError(f"{type(node).__name__} is not allowed in a border expression")


@dataclass(frozen=True)
class Expression:
    """A parsed function of x: ``jet(x)`` gives value, slope and curvature term."""

    text: str
    _fn: _JetFn

    def jet(self, x: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Value, first and second derivative at each x (NaN/inf where undefined, never a warning)."""
        with np.errstate(all="ignore"):
            v, d1, d2 = self._fn(x)
        return v, np.broadcast_to(d1, v.shape), np.broadcast_to(d2, v.shape)

    def raw_jet(self, x: FloatArray) -> Jet:
        """As :meth:`jet`, without the error-state guard or broadcasting (for hot loops that set
        ``np.errstate`` once themselves); derivatives may be plain floats."""
        return self._fn(x)

    def __call__(self, x: FloatArray) -> FloatArray:
        with np.errstate(all="ignore"):
            return self._fn(x)[0]


def parse(text: str) -> Expression:
    """Parse a border expression in x; raise :class:`ExpressionError` if it is not one."""
    if not isinstance(text, str):
        raise ExpressionError("an expression must be a string")
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"longer than {MAX_LENGTH} characters")
    if "\x00" in text:
        raise ExpressionError("contains a NUL character")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SyntaxWarning)  # "1x" warns before it fails; we say why instead
            tree = ast.parse(text.strip(), mode="eval")
    except (SyntaxError, ValueError, RecursionError, MemoryError) as exc:
        raise ExpressionError(f"not a valid expression: {exc}") from None
    try:
        node = _build(tree, 0)
    except RecursionError:
        raise ExpressionError("nested too deeply") from None
    return Expression(text, _lift(node))
