from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from swarm.core import expr


@pytest.mark.parametrize(
    ("text", "fn"),
    [
        ("15*cos(0.04*x) + 12", lambda x: 15 * np.cos(0.04 * x) + 12),
        ("12.5*sin(0.03*x + 1.5) - 17.5", lambda x: 12.5 * np.sin(0.03 * x + 1.5) - 17.5),
        ("-8", lambda x: np.full_like(x, -8.0)),
        ("x**2/100 - x/3 + pi", lambda x: x**2 / 100 - x / 3 + math.pi),
        ("exp(-x*x/400) * 10 + sqrt(x*x + 4)", lambda x: np.exp(-x * x / 400) * 10 + np.sqrt(x * x + 4)),
        ("1/(2 + sin(x)) + x**1.5 * 0 + (x - 1)**3 / 50", lambda x: 1 / (2 + np.sin(x)) + (x - 1) ** 3 / 50),
        ("-(x) + +2 - e", lambda x: -x + 2 - math.e),
    ],
)
def test_value_and_derivatives_match_the_function(text: str, fn: object) -> None:
    e = expr.parse(text)
    xs = np.linspace(0.5, 40.0, 57)
    f = fn
    v, d1, d2 = e.jet(xs)
    np.testing.assert_allclose(v, f(xs), rtol=1e-12, atol=1e-12)
    h = 1e-4
    num1 = (f(xs + h) - f(xs - h)) / (2 * h)
    num2 = (f(xs + h) - 2 * f(xs) + f(xs - h)) / (h * h)
    np.testing.assert_allclose(d1, num1, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(d2, num2, rtol=1e-3, atol=1e-4)


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ("__import__('os').system('true')", "function"),
        ("x.__class__", "Attribute"),
        ("(lambda: 1)()", "function"),
        ("y + 1", "unknown name"),
        ("sin(x, 2)", "one argument"),
        ("x ** x", "exponent"),
        ("1/0", "division by zero"),
        ("[1, 2]", "List"),
        ("x if x else 1", "IfExp"),
        ("'12'", "not a number"),
        ("True + x", "not a number"),
        ("x // 2", "FloorDiv"),
        ("x +", "not a valid expression"),
        ("", "not a valid expression"),
        ("sqrt(-1)", "not a real number"),
        ("1e999 * x", "finite"),
        ("(" * 500 + "x" + ")" * 500, "nested"),
        ("x" + "+x" * 1500, "longer than"),
    ],
)
def test_rejects_what_is_not_a_border_expression(text: str, reason: str) -> None:
    with pytest.raises(expr.ExpressionError, match=reason):
        expr.parse(text)


@given(st.text(max_size=60))
def test_any_text_parses_or_raises_expression_error(text: str) -> None:
    try:
        e = expr.parse(text)
    except expr.ExpressionError:
        return
    e.jet(np.linspace(-5, 5, 7))


@given(st.text(alphabet="x0123456789.+-*/() sincoexpqrt", max_size=40))
def test_near_miss_expressions_parse_or_raise_expression_error(text: str) -> None:
    try:
        e = expr.parse(text)
    except expr.ExpressionError:
        return
    v = e(np.linspace(-5, 5, 7))
    assert v.shape == (7,)
