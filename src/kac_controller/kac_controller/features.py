"""Feature maps phi(s) for the actors' mean/logits k_theta(s) = theta^T phi(s).

The paper does not define k_theta(s) (Eq. 45). Our choice: linear in Gaussian RBF features of
the normalised state plus a bias,

    phi(s) = [exp(-||s - c_1||^2 / (2 w^2)), ..., exp(-||s - c_m||^2 / (2 w^2)), 1],

with centres c_j on a regular grid over [low, high]^d (``RBFConfig.per_dim`` per dimension).
Any object with ``n_features`` and ``__call__(s) -> (n_features,) array`` can be passed to the
controllers instead (the feature map is a parameter).
"""
from __future__ import annotations

import itertools
from typing import Protocol

import numpy as np

from .config import RBFConfig


class FeatureMap(Protocol):
    n_features: int

    def __call__(self, s: np.ndarray) -> np.ndarray:
        ...


class RBFFeatures:
    """Gaussian RBF features on given centres (rows of ``centers``) plus an optional bias.

    The returned array is a reused internal buffer: copy it if you keep it across calls.
    """

    def __init__(self, centers: np.ndarray, width: float, bias: bool = True,
                 normalize: bool = False):
        self.centers = np.atleast_2d(np.asarray(centers, float)).copy()
        if not width > 0:
            raise ValueError(f"RBFFeatures.width = {width!r} is out of range: valid (0, inf)")
        self.width = float(width)
        self.bias = bool(bias)
        self.normalize = bool(normalize)
        m, self.state_dim = self.centers.shape
        self.n_rbf = m
        self.n_features = m + (1 if bias else 0)
        self._out = np.empty(self.n_features)
        if bias:
            self._out[-1] = 1.0
        # ||s - c||^2 / (2 w^2) = |c|^2/(2w^2) + |s|^2/(2w^2) - c.s / w^2 (one matmul per call)
        self._k = 0.5 / (self.width * self.width)
        self._cs = self.centers * (2.0 * self._k)
        self._hc = -self._k * np.einsum("ij,ij->i", self.centers, self.centers)

    @classmethod
    def from_config(cls, cfg: RBFConfig) -> "RBFFeatures":
        axis = np.linspace(cfg.low, cfg.high, cfg.per_dim) if cfg.per_dim > 1 else \
            np.array([(cfg.low + cfg.high) / 2.0])
        centers = np.array(list(itertools.product(axis, repeat=cfg.state_dim)), float)
        return cls(centers, cfg.width, cfg.bias, cfg.normalize)

    def __call__(self, s: np.ndarray) -> np.ndarray:
        rbf = self._out[: self.n_rbf]
        self._cs.dot(s, out=rbf)
        rbf += self._hc
        rbf -= self._k * s.dot(s)
        np.exp(rbf, out=rbf)            # (rounding may give 1 + 1e-16 at a centre)
        if self.normalize:
            tot = rbf.sum()
            if tot > 0:
                rbf /= tot
        return self._out
