"""A small fully connected network in numpy, fitted with scipy's L-BFGS (no DL framework).

tanh hidden layers, linear output, mean squared error with a little weight decay. Inputs and outputs
are standardized inside, so callers pass raw features and targets. Seeded: the same data and seed give
the same weights.
"""

from __future__ import annotations

import itertools
import logging
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

log = logging.getLogger(__name__)


@dataclass
class MLP:
    weights: list[np.ndarray]       # W_l, (n_in × n_out) per layer
    biases: list[np.ndarray]
    in_mean: np.ndarray
    in_std: np.ndarray
    out_mean: np.ndarray
    out_std: np.ndarray

    def predict(self, x: np.ndarray) -> np.ndarray:
        h = ((np.asarray(x, np.float32) - self.in_mean) / self.in_std).astype(np.float32)
        for W, b in zip(self.weights[:-1], self.biases[:-1]):
            h = np.tanh(h @ W + b)
        return (h @ self.weights[-1] + self.biases[-1]) * self.out_std + self.out_mean

    def to_arrays(self, prefix: str = "mlp_") -> dict[str, np.ndarray]:
        out = {f"{prefix}n_layers": np.array(len(self.weights))}
        for i, (W, b) in enumerate(zip(self.weights, self.biases)):
            out[f"{prefix}W{i}"] = W
            out[f"{prefix}b{i}"] = b
        for k in ("in_mean", "in_std", "out_mean", "out_std"):
            out[prefix + k] = getattr(self, k)
        return out

    @classmethod
    def from_arrays(cls, arrays, prefix: str = "mlp_") -> MLP:
        n = int(arrays[f"{prefix}n_layers"])
        f32 = lambda k: np.asarray(arrays[prefix + k], np.float32)  # noqa: E731
        return cls([f32(f"W{i}") for i in range(n)], [f32(f"b{i}") for i in range(n)],
                   f32("in_mean"), f32("in_std"), f32("out_mean"), f32("out_std"))


def _shapes(sizes):
    return list(itertools.pairwise(sizes))


def _unpack(theta, sizes):
    Ws, bs, k = [], [], 0
    for a, b in _shapes(sizes):
        Ws.append(theta[k:k + a * b].reshape(a, b))
        k += a * b
        bs.append(theta[k:k + b])
        k += b
    return Ws, bs


def _loss_and_grad(theta64, X, Y, sizes, decay):
    theta = theta64.astype(np.float32)
    Ws, bs = _unpack(theta, sizes)
    acts = [X]
    for W, b in zip(Ws[:-1], bs[:-1]):
        acts.append(np.tanh(acts[-1] @ W + b))
    out = acts[-1] @ Ws[-1] + bs[-1]
    n = len(X)
    err = out - Y
    loss = 0.5 * float(np.sum(err.astype(np.float64) ** 2)) / n
    loss += 0.5 * decay * sum(float(np.sum(W.astype(np.float64) ** 2)) for W in Ws)
    grads = []
    delta = err / n
    for layer in range(len(Ws) - 1, -1, -1):
        gW = acts[layer].T @ delta + decay * Ws[layer]
        gb = delta.sum(axis=0)
        grads.append((gW, gb))
        if layer > 0:
            delta = (delta @ Ws[layer].T) * (1.0 - acts[layer] ** 2)
    flat = []
    for gW, gb in reversed(grads):
        flat.extend([gW.ravel(), gb])
    return loss, np.concatenate(flat).astype(np.float64)


def fit_mlp(x: np.ndarray, y: np.ndarray, hidden: tuple[int, ...] = (32, 32, 32), seed: int = 0,
            max_iter: int = 400, decay: float = 1e-6) -> MLP:
    """Fit ``y ≈ f(x)`` by L-BFGS from a seeded Glorot initialization."""
    x = np.asarray(x, np.float32)
    y = np.asarray(y, np.float32)
    in_mean, in_std = x.mean(0), x.std(0) + 1e-6
    out_mean, out_std = y.mean(0), y.std(0) + 1e-6
    X = (x - in_mean) / in_std
    Y = (y - out_mean) / out_std
    sizes = [x.shape[1], *hidden, y.shape[1]]
    rng = np.random.default_rng(seed)
    parts = []
    for a, b in _shapes(sizes):
        parts.extend([rng.normal(0.0, np.sqrt(2.0 / (a + b)), a * b), np.zeros(b)])
    theta0 = np.concatenate(parts)
    res = minimize(_loss_and_grad, theta0, args=(X, Y, sizes, decay), jac=True, method="L-BFGS-B",
                   options={"maxiter": int(max_iter)})
    log.info("MLP fit: loss %.4g after %d iterations (%s)", res.fun, res.nit, res.message)
    Ws, bs = _unpack(res.x.astype(np.float32), sizes)
    return MLP([W.copy() for W in Ws], [b.copy() for b in bs], in_mean, in_std, out_mean, out_std)
