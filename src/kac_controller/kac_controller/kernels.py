"""Gaussian (Mercer) kernel of the critic, paper Eq. 13.

    k(x, z) = <phi(x), phi(z)> = exp(-||x - z||^2 / (2 sigma^2))

States are normalised (about [0, 1] per dimension), so sigma is in normalised units.
"""
from __future__ import annotations

import numpy as np


def gaussian_kernel(x: np.ndarray, z: np.ndarray, sigma: float) -> float:
    """k(x, z) of Eq. 13 for two state vectors."""
    d = np.asarray(x, float) - np.asarray(z, float)
    return float(np.exp(-np.dot(d, d) / (2.0 * sigma * sigma)))


def gaussian_kernel_matrix(X: np.ndarray, Z: np.ndarray | None = None,
                           sigma: float = 1.0) -> np.ndarray:
    """Matrix [k(x_i, z_j)]_ij of Eq. 23 for rows x_i of X and z_j of Z (Z = X if None).

    Uses explicit differences (no |x|^2 + |z|^2 - 2 x.z cancellation), so k(x, x) = 1 exactly.
    """
    X = np.atleast_2d(np.asarray(X, float))
    Z = X if Z is None else np.atleast_2d(np.asarray(Z, float))
    diff = X[:, None, :] - Z[None, :, :]
    return np.exp(-np.einsum("ijk,ijk->ij", diff, diff) / (2.0 * sigma * sigma))


def gaussian_kernel_vector(X: np.ndarray, s: np.ndarray, sigma: float,
                           out: np.ndarray | None = None,
                           work: np.ndarray | None = None) -> np.ndarray:
    """[k(x_i, s)]_i for the rows of X (the column k_{t-1}(s_{t+1}) of Eq. 24).

    ``out`` (len(X),) and ``work`` (X.shape) are optional preallocated buffers.
    """
    if work is None:
        work = np.empty_like(X)
    if out is None:
        out = np.empty(X.shape[0])
    np.subtract(X, s, out=work)
    np.multiply(work, work, out=work)
    work.sum(axis=1, out=out)
    out *= -0.5 / (sigma * sigma)
    np.exp(out, out=out)
    return out
