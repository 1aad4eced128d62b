"""The ``snmnn`` command line."""

from __future__ import annotations

import argparse
import sys

import numpy as np

__all__ = ["main"]


def _quickstart(args: argparse.Namespace) -> int:
    """Trains an SN-MNN and a plain MNN on a synthetic sequence and prints both."""
    from snmnn import SNMNN

    rng = np.random.default_rng(0)
    T = 4000
    u = np.cumsum(rng.normal(scale=0.05, size=(T, 4)), axis=0)
    y = np.zeros((T, 2))
    for k in range(1, T):
        y[k] = 0.95 * y[k - 1] + 0.05 * np.tanh(u[k, :2] - u[k, 2:])
    X = np.hstack([np.vstack([np.zeros((1, 2)), y[:-1]]), u])
    X = (X - X.mean(0)) / X.std(0)
    Y = (y - y.mean(0)) / y.std(0)
    split = 3 * T // 5
    print(f"{'model':<10} {'train MSE':>10} {'test RMSE':>10} {'Lipschitz':>10}")
    for name, gamma in (("SN-MNN", 1.0), ("MNN", None)):
        m = SNMNN(n_inputs=6, n_outputs=2, hidden=[32], gamma=gamma, seed=0)
        loss = m.fit(X[:split], Y[:split], epochs=20 if not args.quick else 5, lr=1e-3)
        pred = m.predict(X[split:])
        rmse = float(np.sqrt(np.mean(np.sum((pred - Y[split:]) ** 2, axis=1))))
        print(f"{name:<10} {loss[-1]:>10.4g} {rmse:>10.4g} {m.lipschitz_bound():>10.3g}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="snmnn", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="run the main job")
    demo.add_argument("--out", default="out/demo", help="output folder")
    demo.add_argument("--quick", action="store_true", help="a short run")
    demo.set_defaults(func=_quickstart)
    args = parser.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
