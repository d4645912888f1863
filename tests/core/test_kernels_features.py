"""Eq. 13 kernel and the RBF feature map against direct formulas."""
import numpy as np

from kac_controller.config import RBFConfig
from kac_controller.features import RBFFeatures
from kac_controller.kernels import gaussian_kernel, gaussian_kernel_matrix, gaussian_kernel_vector


def test_gaussian_kernel_matches_formula():
    rng = np.random.default_rng(0)
    X = rng.random((7, 3))
    Z = rng.random((5, 3))
    sigma = 0.3
    K = gaussian_kernel_matrix(X, Z, sigma)
    for i in range(7):
        for j in range(5):
            d2 = sum((X[i, k] - Z[j, k]) ** 2 for k in range(3))
            assert abs(K[i, j] - np.exp(-d2 / (2 * sigma ** 2))) < 1e-15
            assert abs(gaussian_kernel(X[i], Z[j], sigma) - K[i, j]) < 1e-15
    Kxx = gaussian_kernel_matrix(X, sigma=sigma)
    assert np.array_equal(np.diag(Kxx), np.ones(7))
    assert np.allclose(Kxx, Kxx.T, atol=0)
    assert np.allclose(gaussian_kernel_vector(X, Z[0], sigma), K[:, 0], atol=1e-15)


def test_rbf_features_grid_and_values():
    f = RBFFeatures.from_config(RBFConfig(state_dim=2, per_dim=3, width=0.2, bias=True))
    assert f.n_features == 10
    assert {tuple(c) for c in f.centers} == {(a, b) for a in (0, .5, 1) for b in (0, .5, 1)}
    s = np.array([0.3, 0.8])
    phi = f(s).copy()
    direct = np.exp(-((f.centers - s) ** 2).sum(1) / (2 * 0.04))
    assert np.allclose(phi[:-1], direct, rtol=1e-12, atol=1e-15)
    assert phi[-1] == 1.0
    fn = RBFFeatures.from_config(RBFConfig(state_dim=2, per_dim=3, width=0.2, bias=False,
                                           normalize=True))
    assert fn.n_features == 9
    assert abs(fn(s).sum() - 1.0) < 1e-12
    assert np.all(f(f.centers[4]) <= 1.0 + 1e-12)
