"""Optimisation on flat parameter vectors: Adam, global-norm gradient clipping, Polyak
averaging of target networks."""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from .arrays import _assign
from .networks import MLP


class Adam:
    """Adam on a flat parameter vector, bias-corrected as in Kingma & Ba (2015), Alg. 1::

        m <- b1 m + (1-b1) g;  v <- b2 v + (1-b2) g^2;  t <- t+1
        p <- p - lr * (m / (1-b1^t)) / (sqrt(v / (1-b2^t)) + eps)
    """

    def __init__(self, n: int, lr: float = 1e-3, beta1: float = 0.9, beta2: float = 0.999,
                 eps: float = 1e-8):
        self.lr, self.beta1, self.beta2, self.eps = float(lr), float(beta1), float(beta2), float(eps)
        self.m = np.zeros(n)
        self.v = np.zeros(n)
        self.t = 0
        self._tmp = np.zeros(n)
        self._tmp2 = np.zeros(n)

    def step(self, params: np.ndarray, grad: np.ndarray) -> None:
        """Update ``params`` in place from ``grad``."""
        b1, b2 = self.beta1, self.beta2
        self.t += 1
        self.m *= b1
        self.m += (1.0 - b1) * grad
        self.v *= b2
        np.multiply(grad, grad, out=self._tmp)
        self._tmp *= 1.0 - b2
        self.v += self._tmp
        c1 = 1.0 - b1 ** self.t
        c2 = 1.0 - b2 ** self.t
        # denominator: sqrt(v / c2) + eps
        np.multiply(self.v, 1.0 / c2, out=self._tmp)
        np.sqrt(self._tmp, out=self._tmp)
        self._tmp += self.eps
        np.divide(self.m, self._tmp, out=self._tmp2)
        self._tmp2 *= self.lr / c1
        params -= self._tmp2

    def state_dict(self) -> dict:
        return {"m": self.m.copy(), "v": self.v.copy(), "t": int(self.t)}

    def load_state_dict(self, d: Mapping[str, Any]) -> None:
        _assign(self.m, d["m"], "adam.m")
        _assign(self.v, d["v"], "adam.v")
        self.t = int(d["t"])


def _polyak(target: MLP, online: MLP, tau: float) -> None:
    """``target <- (1 - tau) target + tau online`` (an exact copy for ``tau >= 1``)."""
    if tau >= 1.0:
        target.params[...] = online.params
    else:
        target.params *= 1.0 - tau
        target.params += tau * online.params


def _clip_(g: np.ndarray, max_norm: float) -> float:
    """Scale ``g`` in place to global L2 norm <= ``max_norm`` (0 = off); returns the norm before."""
    # einsum, not g @ g: BLAS ddot goes multi-threaded above ~10k elements, and on a loaded
    # machine its thread hand-off cost milliseconds per call (measured: 3.4 ms for 13k)
    gn = math.sqrt(float(np.einsum("i,i->", g, g)))
    if max_norm > 0.0 and gn > max_norm:
        g *= max_norm / gn
    return gn


def _set_adam(opt: Adam, lr: float, c) -> None:
    """Use the agent's current config (it may be replaced at run time, e.g. a new lr)."""
    opt.lr, opt.beta1, opt.beta2, opt.eps = lr, c.adam_beta1, c.adam_beta2, c.adam_eps
