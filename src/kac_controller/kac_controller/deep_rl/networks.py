"""Fully connected networks in numpy with manual backprop, and the Huber loss."""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np


class MLP:
    """Fully connected network ``x -> act(x W1 + b1) -> ... -> x Wn + bn`` (linear output).

    Parameters are stored in one flat float64 vector ``params`` (layer ``i`` has
    ``W[i]`` of shape ``(sizes[i], sizes[i+1])`` and ``b[i]`` of shape ``(sizes[i+1],)``, both
    views into ``params``); :meth:`backward` writes into the matching flat ``grad`` vector.

    Init: biases zero; weights He-normal (std ``sqrt(2/fan_in)``) for ReLU,
    Glorot-uniform (limit ``sqrt(6/(fan_in+fan_out))``) for tanh. The output layer uses
    Glorot-uniform scaled by ``out_scale`` so initial outputs are small.
    """

    ACTIVATIONS = ("relu", "tanh")

    def __init__(self, sizes: Sequence[int], activation: str = "relu",
                 rng: np.random.Generator | None = None, out_scale: float = 1.0):
        sizes = tuple(int(s) for s in sizes)
        if len(sizes) < 2 or any(s < 1 for s in sizes):
            raise ValueError(f"sizes={sizes!r} is invalid; need >= 2 layer sizes, each >= 1")
        if activation not in self.ACTIVATIONS:
            raise ValueError(f"activation={activation!r} is invalid; valid: {self.ACTIVATIONS}")
        self.sizes = sizes
        self.activation = activation
        n = sum(sizes[i] * sizes[i + 1] + sizes[i + 1] for i in range(len(sizes) - 1))
        self.n_params = n
        self.params = np.zeros(n)
        self.grad = np.zeros(n)
        self.W, self.b = self._views(self.params)
        self.gW, self.gb = self._views(self.grad)
        if rng is not None:
            self.init(rng, out_scale)

    def _views(self, flat: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
        Ws, bs, k = [], [], 0
        for i in range(len(self.sizes) - 1):
            fi, fo = self.sizes[i], self.sizes[i + 1]
            Ws.append(flat[k:k + fi * fo].reshape(fi, fo))
            k += fi * fo
            bs.append(flat[k:k + fo])
            k += fo
        return Ws, bs

    def init(self, rng: np.random.Generator, out_scale: float = 1.0) -> None:
        """(Re)initialise the weights in place from ``rng``; biases are set to zero."""
        last = len(self.W) - 1
        for i, (W, b) in enumerate(zip(self.W, self.b)):
            fi, fo = W.shape
            if i == last or self.activation == "tanh":
                lim = math.sqrt(6.0 / (fi + fo)) * (out_scale if i == last else 1.0)
                W[...] = rng.uniform(-lim, lim, size=W.shape)
            else:
                W[...] = rng.standard_normal(W.shape) * math.sqrt(2.0 / fi)
            b[...] = 0.0

    def clone(self) -> "MLP":
        """A copy with its own parameter storage (used for target networks)."""
        other = MLP(self.sizes, self.activation)
        other.params[...] = self.params
        return other

    def forward(self, x: np.ndarray, keep: bool = False):
        """Output for a batch ``x`` of shape ``(B, sizes[0])``: ``(B, sizes[-1])``.

        With ``keep=True`` returns ``(out, cache)`` for :meth:`backward`, else just ``out``.
        """
        h = x
        cache = [x]
        last = len(self.W) - 1
        relu = self.activation == "relu"
        for i in range(last + 1):
            z = np.matmul(h, self.W[i])
            z += self.b[i]
            if i < last:
                if relu:
                    np.maximum(z, 0.0, out=z)
                else:
                    np.tanh(z, out=z)
                if keep:
                    cache.append(z)
            h = z
        return (h, cache) if keep else h

    def backward(self, cache: list[np.ndarray], dout: np.ndarray) -> np.ndarray:
        """Write d(loss)/d(params) into ``self.grad`` given ``dout`` = d(loss)/d(out).

        ``cache`` is from ``forward(x, keep=True)``; returns ``self.grad`` (the flat vector).
        """
        relu = self.activation == "relu"
        d = dout
        for i in range(len(self.W) - 1, -1, -1):
            h_in = cache[i]
            np.matmul(h_in.T, d, out=self.gW[i])
            np.sum(d, axis=0, out=self.gb[i])
            if i > 0:
                d = np.matmul(d, self.W[i].T)
                if relu:
                    d *= h_in > 0.0
                else:
                    d *= 1.0 - h_in * h_in
        return self.grad


def huber(x: np.ndarray, delta: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Elementwise Huber loss of residual ``x`` and its derivative d(loss)/dx.

    loss = x^2 / 2 for |x| <= delta, delta (|x| - delta/2) otherwise; dloss/dx = clip(x, -delta, delta).
    """
    x = np.asarray(x, dtype=float)
    ax = np.abs(x)
    quad = ax <= delta
    loss = np.where(quad, 0.5 * x * x, delta * (ax - 0.5 * delta))
    return loss, np.clip(x, -delta, delta)

