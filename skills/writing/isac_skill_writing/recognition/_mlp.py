"""A compact multi-layer perceptron in numpy (forward pass for recognition, Adam for building)."""

from __future__ import annotations

import numpy as np

__all__ = ["mlp_forward", "mlp_train"]


def mlp_forward(params: list[np.ndarray], X: np.ndarray) -> np.ndarray:
    """Class log-probabilities of inputs.

    Parameters
    ----------
    params : list of arrays
        ``[W1, b1, W2, b2, ..., WL, bL]``; hidden layers use ReLU.
    X : array of shape (n, n_in)

    Returns
    -------
    logp : array of shape (n, n_classes)
    """
    h = X
    n_layers = len(params) // 2
    for li in range(n_layers):
        h = h @ params[2 * li] + params[2 * li + 1]
        if li < n_layers - 1:
            h = np.maximum(h, 0.0)
    h = h - h.max(1, keepdims=True)
    return h - np.log(np.exp(h).sum(1, keepdims=True))


def mlp_train(X: np.ndarray, y: np.ndarray, *, hidden: tuple[int, ...] = (256, 256),
              n_classes: int = 10, epochs: int = 20, batch: int = 256, lr: float = 1e-3,
              weight_decay: float = 1e-5, seed: int = 0, sample_weight: np.ndarray | None = None,
              log=None) -> list[np.ndarray]:
    """Train by Adam on softmax cross-entropy; returns ``params`` for :func:`mlp_forward`.

    ``sample_weight`` (n,), if given, weighs each sample's loss (scaled to mean 1, so the learning rate and
    weight decay mean what they mean without it).
    """
    rng = np.random.default_rng(seed)
    sw = None if sample_weight is None else (np.asarray(sample_weight, np.float32) /
                                             np.float32(np.mean(sample_weight)))
    sizes = [X.shape[1], *hidden, n_classes]
    params: list[np.ndarray] = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        params += [(rng.normal(0, np.sqrt(2.0 / a), (a, b))).astype(np.float32),
                   np.zeros(b, np.float32)]
    m = [np.zeros_like(p) for p in params]
    v = [np.zeros_like(p) for p in params]
    step = 0
    n = len(X)
    L = len(params) // 2
    for ep in range(epochs):
        order = rng.permutation(n)
        lr_ep = lr * 0.5 * (1 + np.cos(np.pi * ep / epochs))  # cosine schedule
        tot = 0.0
        for s in range(0, n, batch):
            idx = order[s:s + batch]
            xb, yb = X[idx], y[idx]
            acts = [xb]
            h = xb
            for li in range(L):
                h = h @ params[2 * li] + params[2 * li + 1]
                if li < L - 1:
                    h = np.maximum(h, 0.0)
                acts.append(h)
            z = acts[-1] - acts[-1].max(1, keepdims=True)
            p = np.exp(z)
            p /= p.sum(1, keepdims=True)
            tot += float(-np.log(p[np.arange(len(yb)), yb] + 1e-12).sum())
            g = p
            g[np.arange(len(yb)), yb] -= 1.0
            if sw is not None:
                g *= sw[idx, None]
            g /= len(yb)
            grads = [None] * len(params)
            for li in range(L - 1, -1, -1):
                grads[2 * li] = acts[li].T @ g + weight_decay * params[2 * li]
                grads[2 * li + 1] = g.sum(0)
                if li > 0:
                    g = (g @ params[2 * li].T) * (acts[li] > 0)
            step += 1
            for i, gr in enumerate(grads):
                m[i] = 0.9 * m[i] + 0.1 * gr
                v[i] = 0.999 * v[i] + 0.001 * gr * gr
                mh = m[i] / (1 - 0.9 ** step)
                vh = v[i] / (1 - 0.999 ** step)
                params[i] -= (lr_ep * mh / (np.sqrt(vh) + 1e-8)).astype(np.float32)
        if log is not None:
            log(f"epoch {ep + 1}/{epochs}: loss {tot / n:.4f}")
    return params
