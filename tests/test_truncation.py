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
