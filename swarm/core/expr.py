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
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
# Derivatives that do not vary with x stay Python floats, so constant factors cost no array operation.
Num = FloatArray | float
# A jet: value, first and second derivative with respect to x.
Jet = tuple[FloatArray, Num, Num]
JetFn = Callable[[FloatArray], Jet]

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
    """A sub-tree in x, as ``scale * tree + offset``. The tree is a builder that is handed its outer affine
    map when the expression is compiled, so constant factors and offsets fold into the leaves and into the
    float factors of the derivatives instead of costing array operations of their own:
    ``15*cos(0.04*x) + 12`` costs 7 array operations per jet, not 11. On the few points of a small
    swarm an array operation costs far more than its arithmetic, so their count is the cost."""

    build: Callable[[float, float], JetFn]
    scale: float = 1.0
    offset: float = 0.0

    def then(self, scale: float, offset: float) -> _Var:
        """``scale * self + offset``, still one tree."""
        return _Var(self.build, scale * self.scale, scale * self.offset + offset)

    def compile(self) -> JetFn:
        return self.build(self.scale, self.offset)


_Node = _Const | _Var


def constant(value: float) -> FloatArray:
    """A constant of a hot loop as a 0-d array: numpy takes one about 0.2 us faster per operation than a
    Python float, which it converts on every call; on a few points that is a third of the cost."""
    return np.array(value, dtype=np.float64)


def _affine(scale: float, offset: float) -> Callable[[FloatArray], FloatArray]:
    """v -> scale v + offset on arrays, decided when the expression is compiled: the identity parts cost
    nothing, the others take 0-d constants."""
    k, c = constant(scale), constant(offset)
    if scale == 1.0:
        return (lambda v: v) if offset == 0.0 else (lambda v: v + c)
    return (lambda v: k * v) if offset == 0.0 else (lambda v: k * v + c)


def _scaled(d: Num, scale: float) -> Num:
    return d if scale == 1.0 else scale * d


def _times(a: FloatArray, k: float, w: Num) -> Num:
    """a * k * w, the float factors multiplied first: one array operation when w is a float."""
    if isinstance(w, float):
        return a * (k * w)
    return _scaled(a * w, k)


def _x(scale: float, offset: float) -> JetFn:
    if scale == 1.0 and offset == 0.0:
        return lambda x: (x, 1.0, 0.0)
    affine = _affine(scale, offset)
    return lambda x: (affine(x), scale, 0.0)


def _lift(node: _Node) -> JetFn:
    if isinstance(node, _Var):
        return node.compile()
    value = node.value
    return lambda x: (np.full_like(x, value), 0.0, 0.0)


def _add(a: _Node, b: _Node, sign: float) -> _Node:
    if isinstance(a, _Const) and isinstance(b, _Const):
        return _Const(a.value + sign * b.value)
    if isinstance(b, _Const):
        assert isinstance(a, _Var)
        return a.then(1.0, sign * b.value)
    if isinstance(a, _Const):
        return b.then(sign, a.value)
    u, v = a, b

    def build(scale: float, offset: float) -> JetFn:
        # scale * (u + sign v) + offset = (scale u + offset) + (scale sign) v
        fu, fv = u.then(scale, offset).compile(), v.then(scale * sign, 0.0).compile()

        def add(x: FloatArray) -> Jet:
            (u0, u1, u2), (v0, v1, v2) = fu(x), fv(x)
            return u0 + v0, u1 + v1, u2 + v2

        return add

    return _Var(build)


def _mul(a: _Node, b: _Node) -> _Node:
    if isinstance(a, _Const) and isinstance(b, _Const):
        return _Const(a.value * b.value)
    if isinstance(a, _Const):
        assert isinstance(b, _Var)
        return b.then(a.value, 0.0)
    if isinstance(b, _Const):
        return a.then(b.value, 0.0)
    u, v = a, b

    def build(scale: float, offset: float) -> JetFn:
        fu, fv = u.then(scale, 0.0).compile(), v.compile()
        shift = _affine(1.0, offset)

        def mul(x: FloatArray) -> Jet:
            (u0, u1, u2), (v0, v1, v2) = fu(x), fv(x)
            return shift(u0 * v0), u1 * v0 + u0 * v1, u2 * v0 + 2.0 * u1 * v1 + u0 * v2

        return mul

    return _Var(build)


def _reciprocal(j: Jet) -> Jet:
    u, u1, u2 = j
    r = 1.0 / u
    r2 = r * r
    return r, -u1 * r2, (2.0 * u1 * u1 * r - u2) * r2


def _power(j: Jet, p: float) -> Jet:
    u, u1, u2 = j
    if p == 2.0:
        return u * u, 2.0 * u * u1, 2.0 * (u1 * u1 + u * u2)
    d0 = np.power(u, p)
    d1 = p * np.power(u, p - 1.0)
    d2 = p * (p - 1.0) * np.power(u, p - 2.0)
    return d0, d1 * u1, d2 * u1 * u1 + d1 * u2


def _unary(a: _Var, fn: Callable[[Jet], Jet]) -> _Var:
    """fn of the sub-tree a, then its outer affine map."""

    def build(scale: float, offset: float) -> JetFn:
        fa = a.compile()
        affine = _affine(scale, offset)

        def unary(x: FloatArray) -> Jet:
            v, d1, d2 = fn(fa(x))
            return affine(v), _scaled(d1, scale), _scaled(d2, scale)

        return unary

    return _Var(build)


def _div(a: _Node, b: _Node) -> _Node:
    if isinstance(b, _Const):
        if b.value == 0.0:
            raise ExpressionError("division by zero")
        return _mul(a, _Const(1.0 / b.value))
    return _mul(a, _unary(b, _reciprocal))


def _pow(a: _Node, b: _Node) -> _Node:
    if not isinstance(b, _Const):
        raise ExpressionError("an exponent must not depend on x")
    p = b.value
    if isinstance(a, _Const):
        try:
            return _Const(float(math.pow(a.value, p)))
        except (OverflowError, ValueError) as exc:
            raise ExpressionError(f"{a.value} ** {p} is not a real number") from exc
    return _unary(a, lambda j: _power(j, p))


# f' = k1 b1 and f'' = k2 b2 for the arrays b1, b2 of _OUTER_VALUES: cos' = -1 * sin, sqrt'' = -0.5 * sqrt' / u.
_FACTORS = {"sin": (1.0, -1.0), "cos": (-1.0, -1.0), "exp": (1.0, 1.0), "sqrt": (1.0, -0.5)}
_HALF = constant(0.5)


def _sin(u: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    s = np.sin(u)
    return s, np.cos(u), s


def _cos(u: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    c = np.cos(u)
    return c, np.sin(u), c


def _exp(u: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    e = np.exp(u)
    return e, e, e


def _sqrt(u: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    f0 = np.sqrt(u)
    b1 = _HALF / f0
    return f0, b1, b1 / u


# f(u) and the arrays b1, b2 of its derivatives f' = k1 b1, f'' = k2 b2 (see _FACTORS).
_OUTER_VALUES = {"sin": _sin, "cos": _cos, "exp": _exp, "sqrt": _sqrt}


def _outer(d0: Callable[[FloatArray], FloatArray], a: _Node, name: str) -> _Node:
    """Chain rule for f(u): scale f(u) + offset, with derivatives f'(u) u' and f''(u) u'^2 + f'(u) u''."""
    if isinstance(a, _Const):
        with np.errstate(all="ignore"):
            value = float(d0(np.array([a.value]))[0])
        if not math.isfinite(value):
            raise ExpressionError(f"{name}({a.value}) is not a real number")
        return _Const(value)
    arg = a
    k1, k2 = _FACTORS[name]

    values = _OUTER_VALUES[name]

    def build(scale: float, offset: float) -> JetFn:
        affine = _affine(scale, offset)
        if arg.build is _x:
            # f(a x + b), the usual border: u' = a and u'' = 0, so each derivative is b1 or b2 times a
            # constant known now, and u is one affine map of x.
            c1, c2 = constant(k1 * scale * arg.scale), constant(k2 * scale * arg.scale * arg.scale)
            argument = _affine(arg.scale, arg.offset)

            def linear(x: FloatArray) -> Jet:
                f0, b1, b2 = values(argument(x))
                return affine(f0), b1 * c1, b2 * c2

            return linear

        fa = arg.compile()

        def general(x: FloatArray) -> Jet:
            u, u1, u2 = fa(x)
            f0, b1, b2 = values(u)
            second = _times(b2, k2 * scale, u1 * u1)
            # u2 is 0.0 for every argument linear in x: skip its term then.
            if not (isinstance(u2, float) and u2 == 0.0):
                second = second + _times(b1, k1 * scale, u2)
            return affine(f0), _times(b1, k1 * scale, u1), second

        return general

    return _Var(build)


_SCALAR = {"sin": np.sin, "cos": np.cos, "exp": np.exp, "sqrt": np.sqrt}


def _build(node: ast.AST, depth: int, params: Mapping[str, float]) -> _Node:
    if depth > MAX_DEPTH:
        raise ExpressionError(f"nested deeper than {MAX_DEPTH} levels")
    if isinstance(node, ast.Expression):
        return _build(node.body, depth + 1, params)
    if isinstance(node, ast.Constant):
        if isinstance(node.value, bool) or not isinstance(node.value, int | float):
            raise ExpressionError(f"{node.value!r} is not a number")
        try:
            value = float(node.value)
        except OverflowError:  # an integer of hundreds of digits
            raise ExpressionError(f"a number of {len(str(node.value))} digits is too large") from None
        if not math.isfinite(value):
            raise ExpressionError(f"{node.value!r} is not a finite number")
        return _Const(value)
    if isinstance(node, ast.Name):
        if node.id == "x":
            return _Var(_x)
        if node.id in CONSTANTS:
            return _Const(CONSTANTS[node.id])
        if node.id in params:  # a named parameter is a constant: folded as the number written in its place is
            return _Const(float(params[node.id]))
        named = "".join(f", {p}" for p in params)
        raise ExpressionError(f"unknown name {node.id!r} (only x, pi, e{named})")
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.UAdd):
        inner = _build(node.operand, depth + 1, params)
        return _mul(_Const(-1.0 if isinstance(node.op, ast.USub) else 1.0), inner)
    if isinstance(node, ast.BinOp):
        left, right = _build(node.left, depth + 1, params), _build(node.right, depth + 1, params)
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
        return _outer(_SCALAR[name], _build(node.args[0], depth + 1, params), name)
    raise ExpressionError(f"{type(node).__name__} is not allowed in a border expression")


@dataclass(frozen=True)
class Expression:
    """A parsed function of x: ``jet(x)`` gives value, slope and curvature term."""

    text: str
    _fn: JetFn

    def jet(self, x: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Value, first and second derivative at each x (NaN/inf where undefined, never a warning)."""
        with np.errstate(all="ignore"):
            v, d1, d2 = self._fn(x)
        return v, np.broadcast_to(d1, v.shape), np.broadcast_to(d2, v.shape)

    @property
    def raw_jet(self) -> JetFn:
        """As :meth:`jet`, without the error-state guard or broadcasting (for hot loops that set
        ``np.errstate`` once themselves); derivatives may be plain floats. The compiled function itself:
        one Python call less per evaluation."""
        return self._fn

    def __call__(self, x: FloatArray) -> FloatArray:
        with np.errstate(all="ignore"):
            return self._fn(x)[0]


RESERVED = frozenset({"x", *CONSTANTS, *FUNCTIONS})


def parameter_problem(name: str, value: object) -> str | None:
    """Why ``name = value`` cannot be a named parameter of a border expression (None if it can): a name of its
    own (not x, a constant or a function) and a finite number."""
    if not name.isidentifier() or name in RESERVED or name.startswith("_"):
        return f"a name other than {', '.join(sorted(RESERVED))} (letters, digits, _)"
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    return None if ok else "a finite number"


def parse(text: str, params: Mapping[str, float] | None = None) -> Expression:
    """Parse a border expression in x, with ``params`` the named parameters it may use (``a*cos(k*x)``); raise
    :class:`ExpressionError` if it is not one."""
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
        node = _build(tree, 0, params or {})
    except RecursionError:
        raise ExpressionError("nested too deeply") from None
    return Expression(text, _lift(node))
