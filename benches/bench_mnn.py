"""SN-MNN training and inference throughput, snmnn vs the NumPy reference.

Trains one epoch of 20,000 samples of an 11-100-3 SN-MNN (gamma = 1) with
snmnn and with the pure-NumPy reference implementation (tests/reference_mnn.py)
from the same weights, and times single inference steps.
"""

from __future__ import annotations

import pathlib
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "tests"))
from reference_mnn import ReferenceMNN
from snmnn import SNMNN


def bench_multistep(T: int = 20_000, window: int = 50) -> None:
    """Samples/s of multi-step training (truncated BPTT, K = window,
    non-overlapping windows, previous-position feedback on 3 columns) against
    one-step training, same network and data, SGD and Adam."""
    rng = np.random.default_rng(1)
    X = rng.normal(size=(T, 11))
    Y = np.cumsum(rng.normal(scale=0.01, size=(T, 3)), axis=0)
    fb = {"cols": [0, 1, 2], "outputs": [0, 1, 2], "d": 1.0, "alpha": 0.1, "beta": 0.0}
    print(f"training, one epoch of {T} samples (11-100-3, gamma=1, exact), multi-step K = {window}:")
    for opt in ("sgd", "adam"):
        times = {}
        for loss in ("one-step", "multi-step"):
            m = SNMNN(n_inputs=11, n_outputs=3, hidden=[100], gamma=1.0, seed=0)
            kw = {"window": window, "feedback": fb} if loss == "multi-step" else {}
            t0 = time.perf_counter()
            m.fit(X, Y, epochs=1, lr=1e-4, lr_memory=1e-4, shuffle=False, loss=loss, optimizer=opt, **kw)
            times[loss] = time.perf_counter() - t0
        print(f"  {opt:4s} one-step    {T / times['one-step']:12,.0f} samples/s")
        print(f"  {opt:4s} multi-step  {T / times['multi-step']:12,.0f} samples/s   "
              f"(ratio multi/one {times['one-step'] / times['multi-step']:.2f} x)")


def main() -> None:
    T = 20_000
    rng = np.random.default_rng(0)
    X = rng.normal(size=(T, 11))
    Y = np.cumsum(rng.normal(scale=0.01, size=(T, 3)), axis=0)
    m = SNMNN(n_inputs=11, n_outputs=3, hidden=[100], gamma=1.0, seed=0)
    ref = ReferenceMNN(m.weights(), gamma=1.0)

    t0 = time.perf_counter()
    m.fit(X, Y, epochs=1, lr=1e-3, lr_memory=1e-4, shuffle=False)
    t_rust = time.perf_counter() - t0

    n_ref = 2_000  # the reference is slow; time a prefix and scale per sample
    t0 = time.perf_counter()
    ref.fit_epoch(X[:n_ref], Y[:n_ref], [n_ref], 1e-3, 1e-4)
    t_ref = (time.perf_counter() - t0) * T / n_ref

    print(f"training, one epoch of {T} samples (11-100-3, gamma=1, exact):")
    print(f"  snmnn            {T / t_rust:12,.0f} samples/s")
    print(f"  numpy reference  {T / t_ref:12,.0f} samples/s   (timed on {n_ref} samples)")
    print(f"  ratio            {t_ref / t_rust:12.1f} x")

    x = X[0].copy()
    reps = 100_000
    m.reset()
    t0 = time.perf_counter()
    for _ in range(reps):
        m.step(x)
    t_step = (time.perf_counter() - t0) / reps
    t0 = time.perf_counter()
    P = m.predict(X)
    t_pred = (time.perf_counter() - t0) / T
    assert P.shape == (T, 3)
    print("inference (11-100-3):")
    print(f"  predict(), per step in the Rust loop  {t_pred * 1e6:8.3f} us")
    print(f"  step() from Python, per call          {t_step * 1e6:8.3f} us  (includes the Python call)")
    bench_multistep(T)


if __name__ == "__main__":
    main()
