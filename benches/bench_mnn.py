"""SN-MNN training and inference throughput.

    python benches/bench_mnn.py                      # against the NumPy reference
    python benches/bench_mnn.py --reference DIR      # against another build

Without ``--reference`` (and without ``$SNMNN_REFERENCE``): trains one epoch
of 20,000 samples of an 11-100-3 SN-MNN (gamma = 1) with snmnn and with the
pure-NumPy reference implementation (tests/reference_mnn.py) from the same
weights, and times single inference steps.

With ``--reference DIR`` (a ``python/`` directory holding another build of
the package with its compiled extension): runs the same workloads under that
build and under this checkout's ``python/``, each in its own subprocess,
alternating, ``--repeats`` times; prints for every figure the best and the
median of both builds and the ratio of the medians, and checks that both
builds produce bit-identical weights, losses and predictions.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time
from typing import Any

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parent
T = 20_000
WINDOW = 50
FEEDBACK: dict[str, Any] = {"cols": [0, 1, 2], "outputs": [0, 1, 2], "d": 1.0, "alpha": 0.1, "beta": 0.0}


def _data(seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(T, 11))
    Y = np.cumsum(rng.normal(scale=0.01, size=(T, 3)), axis=0)
    return X, Y


def _digest(h: Any, m: Any) -> None:
    for k, v in sorted(m.weights().items()):
        h.update(k.encode())
        h.update(np.ascontiguousarray(v).tobytes())


def worker(inner: int) -> dict[str, Any]:
    """Times every workload (best of ``inner`` runs, each from a fresh
    network) in the snmnn on the path; returns seconds and output digests."""
    from snmnn import SNMNN

    X, Y = _data(0)
    times: dict[str, float] = {}
    digests: dict[str, str] = {}
    cases: list[tuple[str, dict[str, Any]]] = [
        ("one-step sgd", {"optimizer": "sgd"}),
        ("one-step adam", {"optimizer": "adam"}),
        ("multi-step sgd", {"optimizer": "sgd", "loss": "multi-step", "window": WINDOW, "feedback": FEEDBACK}),
        ("multi-step adam", {"optimizer": "adam", "loss": "multi-step", "window": WINDOW, "feedback": FEEDBACK}),
    ]
    for name, kw in cases:
        best = float("inf")
        h = hashlib.sha256()
        for _ in range(inner):
            m = SNMNN(n_inputs=11, n_outputs=3, hidden=[100], gamma=1.0, seed=0)
            t0 = time.perf_counter()
            loss = m.fit(X, Y, epochs=1, lr=1e-4, lr_memory=1e-4, shuffle=False, **kw)
            best = min(best, time.perf_counter() - t0)
            h = hashlib.sha256(loss.tobytes())
            _digest(h, m)
        times[name] = best
        digests[name] = h.hexdigest()
    m = SNMNN(n_inputs=11, n_outputs=3, hidden=[100], gamma=1.0, seed=0)
    m.fit(X[:2000], Y[:2000], epochs=1, lr=1e-3, lr_memory=1e-4, shuffle=False)
    best = float("inf")
    for _ in range(inner):
        t0 = time.perf_counter()
        P = m.predict(X)
        best = min(best, time.perf_counter() - t0)
    times["predict"] = best
    digests["predict"] = hashlib.sha256(P.tobytes()).hexdigest()
    x = X[0].copy()
    reps = 20_000
    best = float("inf")
    for _ in range(inner):
        m.reset()
        t0 = time.perf_counter()
        for _ in range(reps):
            y = m.step(x)
        best = min(best, (time.perf_counter() - t0) / reps)
    times["step"] = best
    digests["step"] = hashlib.sha256(y.tobytes()).hexdigest()
    return {"times": times, "digests": digests}


def _run(pythonpath: pathlib.Path, inner: int) -> dict[str, Any]:
    env = dict(os.environ, PYTHONPATH=str(pythonpath))
    with tempfile.TemporaryDirectory() as cwd:  # not a checkout: import from PYTHONPATH only
        out = subprocess.run([sys.executable, str(pathlib.Path(__file__).resolve()), "--worker",
                              "--inner", str(inner)], env=env, cwd=cwd, check=True,
                             capture_output=True, text=True)
    res: dict[str, Any] = json.loads(out.stdout)
    return res


def _figure(name: str, seconds: float) -> tuple[float, str]:
    """(value, unit) of a timing: samples/s for training, us per step otherwise."""
    if name == "predict":
        return seconds / T * 1e6, "us/step"
    if name == "step":
        return seconds * 1e6, "us/call"
    return T / seconds, "samples/s"


def compare(reference: pathlib.Path, repeats: int, inner: int) -> bool:
    """Alternates reference and new workers; prints the table; whether every
    output was bit-identical."""
    new_path = REPO / "python"
    runs: dict[str, list[dict[str, Any]]] = {"new": [], "reference": []}
    for i in range(repeats):
        order = [("reference", reference), ("new", new_path)]
        if i % 2:
            order.reverse()
        for label, path in order:
            runs[label].append(_run(path, inner))
    print(f"11-100-3 SN-MNN (gamma=1, exact), one epoch of {T} samples, multi-step K = {WINDOW}; "
          f"{repeats} alternating runs per build, best of {inner} within each")
    print(f"  new:       {new_path}\n  reference: {reference}")
    print(f"  {'figure':16s} {'unit':10s} {'new best':>12s} {'new median':>12s} {'ref best':>12s} "
          f"{'ref median':>12s} {'median':>7s} {'best':>7s}  bits")
    identical = True
    for name in runs["new"][0]["times"]:
        vals = {label: [_figure(name, r["times"][name])[0] for r in rs] for label, rs in runs.items()}
        unit = _figure(name, 1.0)[1]
        higher_better = unit == "samples/s"
        pick_best = max if higher_better else min
        med_new, med_ref = statistics.median(vals["new"]), statistics.median(vals["reference"])
        ratio = med_new / med_ref if higher_better else med_ref / med_new
        b_new, b_ref = pick_best(vals["new"]), pick_best(vals["reference"])
        ratio_best = b_new / b_ref if higher_better else b_ref / b_new
        same = {r["digests"][name] for r in runs["new"] + runs["reference"]}
        identical &= len(same) == 1
        print(f"  {name:16s} {unit:10s} {b_new:12,.3f} {med_new:12,.3f} "
              f"{b_ref:12,.3f} {med_ref:12,.3f} {ratio:6.2f}x {ratio_best:6.2f}x  "
              f"{'identical' if len(same) == 1 else 'DIFFERENT'}")
    print("  (median, best: speed-up new / reference of the medians and of the best runs; "
          "'bits': weights, losses and outputs of both builds)")
    return identical


def bench_multistep() -> None:
    """Samples/s of multi-step training (truncated BPTT, K = WINDOW,
    non-overlapping windows, previous-position feedback on 3 columns) against
    one-step training, same network and data, SGD and Adam."""
    from snmnn import SNMNN

    rng = np.random.default_rng(1)
    X = rng.normal(size=(T, 11))
    Y = np.cumsum(rng.normal(scale=0.01, size=(T, 3)), axis=0)
    print(f"training, one epoch of {T} samples (11-100-3, gamma=1, exact), multi-step K = {WINDOW}:")
    for opt in ("sgd", "adam"):
        times = {}
        for loss in ("one-step", "multi-step"):
            m = SNMNN(n_inputs=11, n_outputs=3, hidden=[100], gamma=1.0, seed=0)
            kw: dict[str, Any] = {"window": WINDOW, "feedback": FEEDBACK} if loss == "multi-step" else {}
            t0 = time.perf_counter()
            m.fit(X, Y, epochs=1, lr=1e-4, lr_memory=1e-4, shuffle=False, loss=loss, optimizer=opt, **kw)
            times[loss] = time.perf_counter() - t0
        print(f"  {opt:4s} one-step    {T / times['one-step']:12,.0f} samples/s")
        print(f"  {opt:4s} multi-step  {T / times['multi-step']:12,.0f} samples/s   "
              f"(ratio multi/one {times['one-step'] / times['multi-step']:.2f} x)")


def against_numpy() -> None:
    sys.path.insert(0, str(REPO / "tests"))
    from reference_mnn import ReferenceMNN
    from snmnn import SNMNN

    X, Y = _data(0)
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
    bench_multistep()


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--reference", type=pathlib.Path, default=os.environ.get("SNMNN_REFERENCE"),
                    help="python/ directory of the reference build (default $SNMNN_REFERENCE)")
    ap.add_argument("--repeats", type=int, default=5, help="alternating runs per build (default 5)")
    ap.add_argument("--inner", type=int, default=3, help="best of this many timings within a run (default 3)")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args([] if argv is None else argv)
    if args.worker:
        print(json.dumps(worker(args.inner)))
    elif args.reference is not None:
        if not compare(pathlib.Path(args.reference).resolve(), args.repeats, args.inner):
            sys.exit("outputs of the two builds differ")
    else:
        against_numpy()


if __name__ == "__main__":
    main(sys.argv[1:])
