"""swarm_gym.validation: one-line errors that name the field."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_gym.validation import check_int, check_number


@pytest.mark.parametrize("value, minimum", [(1, 1), (np.int64(3), 1), (0, 0), (-2, -2)])
def test_check_int_accepts(value, minimum):
    out = check_int("n", value, minimum)
    assert out == value and type(out) is int


@pytest.mark.parametrize("value, minimum, match", [
    (0, 1, "n must be a positive integer, got 0"),
    (-1, 0, "n must be a non-negative integer, got -1"),
    (2, 3, "n must be an integer >= 3, got 2"),
    (True, 1, "positive integer, got True"),
    (1.0, 1, "got 1.0"),
    ("2", 1, "got '2'"),
])
def test_check_int_rejects(value, minimum, match):
    with pytest.raises(ValueError, match=match):
        check_int("n", value, minimum)


@pytest.mark.parametrize("value", [0, 0.5, np.float32(2.0), np.int32(4)])
def test_check_number_accepts(value):
    assert check_number("w", value, minimum=0) == float(value)


@pytest.mark.parametrize("value, match", [
    (-0.1, "w must be a finite number >= 0, got -0.1"),
    (float("nan"), "finite number"),
    (float("inf"), "finite number"),
    (False, "got False"),
    (None, "got None"),
])
def test_check_number_rejects(value, match):
    with pytest.raises(ValueError, match=match):
        check_number("w", value, minimum=0)
