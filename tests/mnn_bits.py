"""Fixed-seed SN-MNN workloads whose results must not change by a single bit.

Every workload trains or runs a network from a fixed seed on fixed synthetic
data and returns its results as float64 arrays (weights, Adam moments,
power-iteration vectors, losses, predictions). ``tests/test_mnn_bits.py``
compares them bit for bit with ``tests/data/mnn_bits.npz``, which this script
writes with the build whose numbers are the reference (the README and docs
tables were trained with it)::

    cd /tmp && PYTHONPATH=<reference build>/python \\
        python <repo>/tests/mnn_bits.py --write <repo>/tests/data/mnn_bits.npz

``benches/bench_mnn.py --reference`` runs the same workloads under both builds.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from collections.abc import Callable
from typing import Any

import numpy as np

FEEDBACK: dict[str, Any] = {"cols": [0, 1, 2], "outputs": [0, 1, 2], "d": 1.0, "alpha": 0.1, "beta": 0.0}


def data(T: int, n_in: int, n_out: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Inputs (T, n_in) and random-walk targets (T, n_out), from ``seed``."""
    rng = np.random.default_rng(seed)
    X = rng.random((T, n_in)) * 2.0 - 1.0
    Y = np.cumsum((rng.random((T, n_out)) - 0.5) * 0.02, axis=0)
    return X, Y


def _weights(prefix: str, m: Any) -> dict[str, np.ndarray]:
    return {f"{prefix}/{k}": np.asarray(v, dtype=np.float64) for k, v in m.weights().items()}


def workloads(SNMNN: Callable[..., Any]) -> dict[str, np.ndarray]:
    """Runs every workload with the model class ``SNMNN``; results by name."""
    out: dict[str, np.ndarray] = {}
    X, Y = data(2400, 11, 3, 1)
    segs = [700, 1100, 600]
    out["inputs_digest"] = np.frombuffer(hashlib.sha256(X.tobytes() + Y.tobytes()).digest(), dtype=np.uint8)

    # the paper's 11-100-3 SN-MNN, one-step SGD, shuffled segments
    m = SNMNN(n_inputs=11, n_outputs=3, hidden=[100], gamma=1.0, seed=3)
    out["sgd/loss"] = m.fit(X, Y, epochs=2, lr=1e-3, lr_memory=1e-4, segments=segs)
    out.update(_weights("sgd", m))
    out["sgd/predict"] = m.predict(X[:600], segments=[250, 350])
    m.reset()
    out["sgd/step"] = np.stack([m.step(x) for x in X[:40]])
    out["sgd/predict_free"] = m.predict_free(X[:500], FEEDBACK, segments=[200, 300], start=[20, 5])

    # one-step Adam
    m = SNMNN(n_inputs=11, n_outputs=3, hidden=[100], gamma=1.0, seed=4)
    out["adam/loss"] = m.fit(X[:1200], Y[:1200], epochs=1, lr=1e-3, lr_memory=1e-4, optimizer="adam")
    out.update(_weights("adam", m))

    # multi-step (truncated BPTT), SGD and Adam, with feedback
    m = SNMNN(n_inputs=11, n_outputs=3, hidden=[100], gamma=1.0, seed=5)
    out["ms_sgd/loss"] = m.fit(X, Y, epochs=1, lr=1e-3, lr_memory=1e-4, segments=segs, loss="multi-step",
                               window=50, feedback=FEEDBACK)
    out.update(_weights("ms_sgd", m))
    m = SNMNN(n_inputs=11, n_outputs=3, hidden=[100], gamma=1.0, seed=6)
    out["ms_adam/loss"] = m.fit(X, Y, epochs=1, lr=1e-3, lr_memory=1e-4, segments=segs, loss="multi-step",
                                window=20, stride=10, feedback=FEEDBACK, optimizer="adam")
    out.update(_weights("ms_adam", m))
    out["ms_adam/multistep_loss"] = np.array([m.multistep_loss(X, Y, 30, FEEDBACK, segments=segs)])

    # other shapes: odd widths, three weight layers, clipping, several
    # power iterations, no output memory, the plain MNN
    X5, Y2 = data(900, 5, 2, 2)
    m = SNMNN(n_inputs=5, n_outputs=2, hidden=[37, 9], gamma=2.0, norm="clip", power_iterations=3,
              output_memory=False, seed=7)
    out["deep/loss"] = m.fit(X5, Y2, epochs=2, lr=3e-3, lr_memory=1e-3, segments=[400, 500])
    out.update(_weights("deep", m))
    out["deep/predict"] = m.predict(X5[:300])
    m = SNMNN(n_inputs=5, n_outputs=2, hidden=[37, 9], gamma=0.8, power_iterations=2, seed=8)
    out["deep_ms/loss"] = m.fit(X5, Y2, epochs=1, lr=3e-3, lr_memory=1e-3, loss="multi-step", window=13,
                                stride=7, feedback={"cols": [1], "outputs": [0], "d": 0.5, "alpha": 1.0,
                                                    "beta": 0.1}, optimizer="adam")
    out.update(_weights("deep_ms", m))
    m = SNMNN(n_inputs=11, n_outputs=3, hidden=[100], gamma=None, seed=9)
    out["plain/loss"] = m.fit(X[:1500], Y[:1500], epochs=1, lr=1e-3, lr_memory=1e-4, shuffle=False)
    out.update(_weights("plain", m))
    out["plain/predict"] = m.predict(X[:300])
    return {k: np.asarray(v) for k, v in out.items()}


FULL = ("sgd/", "plain/predict", "deep/predict")
"""Results stored in full (to show where they differ); the rest as digests."""


def digest(a: np.ndarray) -> np.ndarray:
    """SHA-256 of an array's dtype, shape and bytes, as 32 uint8."""
    a = np.ascontiguousarray(a)
    h = hashlib.sha256(f"{a.dtype.str}{a.shape}".encode() + a.tobytes())
    return np.frombuffer(h.digest(), dtype=np.uint8)


def stored(res: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """What the fixture keeps of ``res``: every result as ``name#sha256``,
    and in full the names starting with one of :data:`FULL`."""
    out = {f"{k}#sha256": digest(v) for k, v in res.items()}
    out.update({k: v for k, v in res.items() if k.startswith(FULL)})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", metavar="NPZ", required=True, help="where to write the results")
    args = ap.parse_args()
    import snmnn

    res: dict[str, Any] = stored(workloads(snmnn.SNMNN))
    np.savez_compressed(args.write, **res)
    print(f"{len(res)} arrays from {snmnn.__file__} -> {args.write}", file=sys.stderr)


if __name__ == "__main__":
    main()
