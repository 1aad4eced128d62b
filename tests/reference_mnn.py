"""A plain NumPy implementation of SPEC §2, written for clarity, one step at a
time. It is the independent reference the Rust core is tested against.

Nothing here is shared with the package: the equations are re-derived from
the specification.
"""

from __future__ import annotations

import numpy as np

EPS = 1e-12


class ReferenceMNN:
    """Memory neuron network with optional spectral normalisation.

    Parameters use the package's key names: W1..WL, Q1..QL, b1..bL, a0..aL,
    c, uW1.., uQ1.. (power-iteration left vectors).
    """

    def __init__(self, weights: dict[str, np.ndarray], gamma: float | None, norm: str = "exact",
                 power_iterations: int = 1, output_memory: bool = True) -> None:
        self.L = sum(1 for k in weights if k.startswith("W"))
        self.p = {k: np.array(v, dtype=np.float64, copy=True) for k, v in weights.items() if k != "rng"}
        self.gamma = gamma
        self.norm = norm
        self.iters = power_iterations
        self.output_memory = output_memory
        self.reset()

    def sizes(self) -> list[int]:
        return [self.p["W1"].shape[1]] + [self.p[f"W{l}"].shape[0] for l in range(1, self.L + 1)]

    def reset(self) -> None:
        sizes = self.sizes()
        self.r = [np.zeros(n) for n in sizes]          # r^l_{k-1}
        self.n_prev = [np.zeros(n) for n in sizes[:-1]]  # n^l_{k-1}
        self.y_prev = np.zeros(sizes[-1])               # y_{k-1}

    def step(self, x: np.ndarray) -> dict[str, object]:
        """Forward step; returns everything backprop needs."""
        L, p = self.L, self.p
        prev = self.n_prev + [self.y_prev]
        r_old = self.r
        r_new = [p[f"a{l}"] * prev[l] + (1.0 - p[f"a{l}"]) * r_old[l] for l in range(L + 1)]
        n = [np.asarray(x, dtype=np.float64)]
        for l in range(1, L + 1):
            z = p[f"b{l}"] + p[f"W{l}"] @ n[l - 1] + p[f"Q{l}"] @ r_new[l - 1]
            n.append(np.tanh(z) if l < L else z)
        y = n[L] + (p["c"] * r_new[L] if self.output_memory else 0.0)
        cache = {"n": n, "r": r_new, "prev": prev, "r_old": r_old, "y": y}
        self.r = r_new
        self.n_prev = n[:L]
        self.y_prev = y
        return cache

    def train_step(self, x: np.ndarray, t: np.ndarray, lr: float, lr_memory: float) -> float:
        L, p = self.L, self.p
        c = self.step(x)
        n, r, prev, r_old, y = c["n"], c["r"], c["prev"], c["r_old"], c["y"]
        e = y - t
        delta = {L: e}
        for l in range(L - 1, 0, -1):
            delta[l] = (p[f"W{l + 1}"].T @ delta[l + 1]) * (1.0 - n[l] ** 2)
        grads = {}
        for l in range(1, L + 1):
            grads[f"W{l}"] = np.outer(delta[l], n[l - 1])
            grads[f"Q{l}"] = np.outer(delta[l], r[l - 1])
            grads[f"b{l}"] = delta[l]
        grads_a = {l: (p[f"Q{l + 1}"].T @ delta[l + 1]) * (prev[l] - r_old[l]) for l in range(L)}
        if self.output_memory:
            grads_a[L] = e * p["c"] * (prev[L] - r_old[L])
            grads["c"] = e * r[L]
        for k, g in grads.items():
            p[k] = p[k] - lr * g
        for l, g in grads_a.items():
            p[f"a{l}"] = np.clip(p[f"a{l}"] - lr_memory * g, 0.0, 1.0)
        self.project()
        return float(e @ e)

    def project(self) -> None:
        if self.gamma is None:
            return
        s = self.gamma ** (1.0 / self.L)
        for l in range(1, self.L + 1):
            for m in ("W", "Q"):
                w, u = self.p[f"{m}{l}"], self.p[f"u{m}{l}"]
                for _ in range(self.iters):
                    v = w.T @ u
                    v = v / max(np.linalg.norm(v), EPS)
                    wv = w @ v
                    u = wv / max(np.linalg.norm(wv), EPS)
                sigma = float(u @ wv)
                if (self.norm == "exact" and sigma > EPS) or (self.norm == "clip" and sigma > s):
                    w = w * (s / sigma)
                self.p[f"{m}{l}"], self.p[f"u{m}{l}"] = w, u

    def fit_epoch(self, X, Y, segments, lr, lr_memory) -> float:
        total, k = 0.0, 0
        for length in segments:
            self.reset()
            for _ in range(length):
                total += self.train_step(X[k], Y[k], lr, lr_memory)
                k += 1
        return total / (X.shape[0] * Y.shape[1])

    def predict(self, X, segments) -> np.ndarray:
        out, k = [], 0
        for length in segments:
            self.reset()
            for _ in range(length):
                out.append(self.step(X[k])["y"])
                k += 1
        return np.array(out)
