"""agents.common.plots: the training plots and their CSV tables."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from PIL import Image

from agents.common import plots


def test_trailing_mean_std_by_hand():
    mean, std = plots.trailing_mean_std(np.array([1.0, 3.0, 5.0, 7.0]), 2)
    np.testing.assert_allclose(mean, [1.0, 2.0, 4.0, 6.0])
    np.testing.assert_allclose(std, [0.0, 1.0, 1.0, 1.0])


def test_write_csv_round_trip(tmp_path):
    path = plots.write_csv(tmp_path / "sub" / "t.csv", ["a", "b"], [(1, 2.5), (3, 4.0)])
    with open(path, newline="") as fh:
        assert list(csv.reader(fh)) == [["a", "b"], ["1", "2.5"], ["3", "4.0"]]


@pytest.mark.parametrize("values", [[], [1.0], list(np.linspace(-5, 5, 40))])
def test_figures_are_pngs(tmp_path, values):
    curve = plots.save_learning_curve(tmp_path / "lc.png", values, 8, "return", "title")
    h = plots.save_h_over_time(tmp_path / "h.png", [(k, 13 + k % 7, 0.1) for k in range(len(values))], 16, "V10")
    cross = plots.save_cross_curve(tmp_path / "c.png", [(k + 1, 10 * k, -float(k), k % 2, 3, 2)
                                                        for k in range(len(values))], "V10")
    for path in (curve, h, cross):
        with Image.open(path) as im:
            assert im.format == "PNG" and im.size[0] > 300
