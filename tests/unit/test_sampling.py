"""swarm.core.sampling: extremes of a function of x in bounded memory, refined where the grid is coarse."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.core import sampling


def test_the_fine_grid_is_numpy_linspace() -> None:
    seen: list[np.ndarray] = []

    def record(xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        seen.append(xs.copy())
        return xs, np.sin(xs)

    found = sampling.extremes(record, -5.0, 1000.0, 0.01)
    xs = np.concatenate(seen)
    assert np.array_equal(xs, np.linspace(-5.0, 1000.0, int(1005 / 0.01) + 1))
    assert len(seen) > 1  # in chunks
    assert found is not None and found.bad_x_m is None
    w = np.sin(xs)
    assert (found.max_value, found.x_of_max_m) == (w.max(), xs[np.argmax(w)])


def test_a_coarse_grid_is_refined_around_each_extreme() -> None:
    # A narrow dip at x = 123456.789 in 1e6 m: the coarse grid (0.5 m) brackets it, the refinement finds it.
    def f(xs: np.ndarray) -> np.ndarray:
        return 10.0 - 5.0 * np.exp(-(((xs - 123456.789) / 3.0) ** 2))

    found = sampling.extremes(sampling.of(f), 0.0, 1e6, 0.01)
    assert found is not None
    assert found.x_of_min_m == pytest.approx(123456.789, abs=0.01)
    assert found.min_value == pytest.approx(5.0, abs=1e-4)


def test_the_first_non_finite_x_is_reported() -> None:
    with np.errstate(invalid="ignore"):
        found = sampling.extremes(sampling.of(lambda xs: np.sqrt(100.0 - xs)), 0.0, 300.0, 0.05)
    assert found is not None and found.bad_x_m == pytest.approx(100.05, abs=0.051)
    assert found.max_value == 10.0


def test_nothing_kept_is_none_and_an_infinite_range_is_refused() -> None:
    assert sampling.extremes(lambda xs: (xs[:0], xs[:0]), 0.0, 1.0, 0.1) is None
    with pytest.raises(ValueError, match="not finite"):
        sampling.extremes(sampling.of(np.sin), 0.0, math.inf, 0.1)
