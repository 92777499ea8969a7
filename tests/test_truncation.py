"""Adaptive truncation (eqs. 21, 23, 28): bounds and monotonicity in V-hat, property-tested."""

import numpy as np
import pytest
import torch as th
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from agents.upper.truncation import TruncationConfig, imve_horizon, imve_weight, interaction_step

v_arrays = arrays(np.float64, st.integers(1, 50), elements=st.floats(0.0, 1e6, allow_nan=False))
omegas = st.floats(0.01, 100.0)


@settings(max_examples=100, deadline=None)
@given(v=v_arrays, omega=omegas, base=st.floats(-50, 50), lo=st.integers(1, 10), span=st.integers(0, 20))
def test_h_bounds_and_monotone(v: np.ndarray, omega: float, base: float, lo: int, span: int) -> None:
    hi = lo + span
    h = interaction_step(v, omega, base, lo, hi)
    assert h.dtype == np.int64 and np.all((h >= lo) & (h <= hi))
    order = np.argsort(v)
    assert np.all(np.diff(h[order]) <= 0)          # more uncertainty, shorter interaction
    inside = (-omega * v + base >= lo) & (-omega * v + base <= hi)
    np.testing.assert_array_equal(h[inside], np.floor(-omega * v[inside] + base))


@settings(max_examples=100, deadline=None)
@given(v=v_arrays, omega=omegas, base=st.floats(-50, 50), n_max=st.integers(1, 10))
def test_n_bounds_and_monotone(v: np.ndarray, omega: float, base: float, n_max: int) -> None:
    n = imve_horizon(v, omega, base, n_max)
    assert np.all((n >= 1) & (n <= n_max))
    assert np.all(np.diff(n[np.argsort(v)]) <= 0)


@settings(max_examples=100, deadline=None)
@given(v=v_arrays, omega=omegas, base=st.floats(-5, 5), w_min=st.floats(0.0, 1.0))
def test_w_bounds_and_monotone(v: np.ndarray, omega: float, base: float, w_min: float) -> None:
    w = imve_weight(v, omega, base, w_min)
    assert np.all((w >= w_min) & (w <= 1.0))
    assert np.all(np.diff(w[np.argsort(v)]) <= 1e-12)


def test_examples_and_torch() -> None:
    v = np.array([0.0, 0.5, 2.0, 10.0])
    np.testing.assert_array_equal(interaction_step(v, 2.0, 16.0, 13, 19), [16, 15, 13, 13])
    np.testing.assert_array_equal(imve_horizon(v, 1.0, 3.0, 4), [3, 2, 1, 1])
    np.testing.assert_allclose(imve_weight(v, 0.5, 1.0, 0.2), [1.0, 0.75, 0.2, 0.2])
    t = th.tensor([0.0, 0.5, 2.0])
    assert interaction_step(t, 2.0, 16.0).tolist() == [16, 15, 13]
    assert imve_horizon(t, 1.0, 3.0).dtype == th.int64
    cfg = TruncationConfig(n_base=3.0, n_max=3)
    np.testing.assert_array_equal(cfg.n(v), [3, 2, 1, 1])


def test_bad_input() -> None:
    with pytest.raises(ValueError, match="h_min"):
        interaction_step(np.zeros(2), h_min=5, h_max=4)
    with pytest.raises(ValueError, match="NaN"):
        imve_horizon(np.array([np.nan]))
    with pytest.raises(ValueError, match="w_min"):
        imve_weight(np.zeros(2), w_min=1.5)
    with pytest.raises(ValueError, match="n_max"):
        TruncationConfig(n_max=0)


def test_spanning_puts_h_n_and_w_on_the_measured_scale() -> None:
    t = TruncationConfig.spanning(1.3, 2.5, h_min=4, h_max=8)
    v = np.linspace(1.3, 2.5, 25)[1:]                  # H and N take h_max and n_max just above v_lo
    h, n, w = np.asarray(t.h(v)), np.asarray(t.n(v)), np.asarray(t.w(v))
    assert h[-1] == 4 and set(h.tolist()) == {4, 5, 6, 7} and np.all(np.diff(h) <= 0)
    assert n[-1] == 1 and set(n.tolist()) == {1, 2, 3} and np.all(np.diff(n) <= 0)
    assert t.h(np.array([1.0]))[0] == 8 and t.n(np.array([1.0]))[0] == 4
    assert np.isclose(t.w(np.array([1.3]))[0], 1.0) and np.isclose(w[-1], 0.1) and np.all(np.diff(w) < 0)
    assert t.h(np.array([0.0]))[0] == 8 and t.w(np.array([9.0]))[0] == 0.1     # bounds outside the scale
    with pytest.raises(ValueError, match="v_lo < v_hi"):
        TruncationConfig.spanning(2.0, 1.0, h_min=4, h_max=8)
