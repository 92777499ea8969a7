"""ProbabilisticEnsemble (eqs. 17-20): uncertainty grows off the data, NLL falls, mixture maths."""

import numpy as np
import pytest
import torch as th

from agents.upper.ensemble import ProbabilisticEnsemble


def _data(n: int = 400, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1.0, 1.0, (n, 1)).astype(np.float32)
    y = (np.sin(3 * x) + 0.05 * rng.standard_normal((n, 1))).astype(np.float32)
    return x, y


@pytest.fixture(scope="module")
def trained() -> tuple[ProbabilisticEnsemble, list[float], float]:
    th.manual_seed(0)
    x, y = _data()
    ens = ProbabilisticEnsemble(1, 1, n_members=5, hidden_sizes=(64, 64), learning_rate=3e-3)
    ens.update_normalizer(x, y)
    before = ens.nll(x, y)
    hist = ens.fit(x, y, epochs=60, batch_size=64, seed=0)
    return ens, hist, before


def test_nll_falls(trained: tuple[ProbabilisticEnsemble, list[float], float]) -> None:
    ens, hist, before = trained
    x, y = _data(seed=1)
    assert hist[-1] < hist[0] - 1.0
    assert ens.nll(x, y) < before - 1.0


def test_uncertainty_larger_far_from_data(trained: tuple[ProbabilisticEnsemble, list[float], float]) -> None:
    ens, _, _ = trained
    on = ens.uncertainty(np.linspace(-0.9, 0.9, 50, dtype=np.float32)[:, None])
    far = ens.uncertainty(np.linspace(3.0, 5.0, 50, dtype=np.float32)[:, None])
    assert on.shape == (50,) and np.all(np.isfinite(on))
    assert far.mean() > 5.0 * on.mean()


def test_predict_fits_and_mixture(trained: tuple[ProbabilisticEnsemble, list[float], float]) -> None:
    ens, _, _ = trained
    x = np.linspace(-0.8, 0.8, 20, dtype=np.float32)[:, None]
    mean, var = ens.predict(x)
    assert mean.shape == (20, 1) and var.shape == (20, 1)
    assert np.abs(mean - np.sin(3 * x)).max() < 0.2
    mu_b, var_b = ens.member_predict(x)
    mu_b, var_b = mu_b.detach().numpy(), var_b.detach().numpy()
    expect = (var_b + mu_b**2).mean(0) - mu_b.mean(0) ** 2        # eq. 19, brackets fixed
    np.testing.assert_allclose(var, expect, rtol=1e-4, atol=1e-7)
    np.testing.assert_allclose(mean, mu_b.mean(0), rtol=1e-5, atol=1e-6)
    # predict(s, a) concatenates
    ens2 = ProbabilisticEnsemble(3, 2, n_members=2, hidden_sizes=(8,))
    s, a = np.zeros((4, 2), np.float32), np.ones((4, 1), np.float32)
    m1, _ = ens2.predict(s, a)
    m2, _ = ens2.predict(np.concatenate([s, a], 1))
    np.testing.assert_allclose(m1, m2)
    t_mean, t_var = ens2.predict(th.zeros(4, 3))
    assert isinstance(t_mean, th.Tensor) and t_var.shape == (4, 2)


def test_bad_input() -> None:
    ens = ProbabilisticEnsemble(2, 1, n_members=2, hidden_sizes=(8,))
    with pytest.raises(ValueError, match="inputs"):
        ens.predict(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="NaN"):
        ens.train_step(np.full((3, 2), np.nan), np.zeros((3, 1)))
    with pytest.raises(ValueError, match="targets"):
        ens.train_step(np.zeros((3, 2)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="reduce"):
        ens.uncertainty(np.zeros((3, 2)), reduce="median")
    with pytest.raises(ValueError, match="n_members"):
        ProbabilisticEnsemble(2, 1, n_members=0)


def test_state_dict_round_trip() -> None:
    x, y = _data(100)
    ens = ProbabilisticEnsemble(1, 1, n_members=3, hidden_sizes=(16,))
    ens.fit(x, y, epochs=2, batch_size=32)
    other = ProbabilisticEnsemble(1, 1, n_members=3, hidden_sizes=(16,))
    other.load_state_dict(ens.state_dict())
    np.testing.assert_array_equal(ens.predict(x)[0], other.predict(x)[0])
    np.testing.assert_array_equal(ens.uncertainty(x), other.uncertainty(x))
