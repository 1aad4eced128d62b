"""The estimator study on the simulated demo flights (docs/estimators.md).

``python benches/study_sim.py [--seeds 3] [--fusion] [--out FILE]`` prints
(and writes) Markdown tables: the ablation of :func:`snmnn.study.ablation`
on ``snmnn.demo.demo_flights(snmnn.demo.DemoConfig())`` (10 flights of 90 s)
split 3:2 by flight (mean ± sd over seeds), and the gamma sweep of the
recommended estimator.
"""

from __future__ import annotations

import argparse
import sys
import time

from snmnn import study
from snmnn.demo import DemoConfig, demo_flights
from snmnn.logs import split_flights

WINDOWS = (2.0, 10.0)
GAMMAS = (0.25, 1.0, 4.0, None)


def main(argv: list[str] | None = None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--fusion", action="store_true", help="fused (EKF) rows")
    ap.add_argument("--epochs", type=int, default=50, help="epochs of the pure networks")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    logs = demo_flights(DemoConfig())
    splits = [(s, *split_flights(logs, seed=s)) for s in range(args.seeds)]
    comps = [study.run(tr, te, study.ablation(epochs=args.epochs), s, windows=WINDOWS,
                       fusion=args.fusion) for s, tr, te in splits]
    parts = [f"### Simulated demo flights ({len(logs)} x {DemoConfig().duration_s:g} s), 3:2, "
             f"{args.seeds} seeds\n\n" + study.aggregate(comps).to_markdown()]
    sweep = [study.Config(f"hybrid gamma={'None' if g is None else f'{g:g}'}",
                          lambda s, g=g: study.hybrid(s, gamma=g), study.HYBRID_EPOCHS)
             for g in GAMMAS]
    comps = [study.run(tr, te, sweep, s, windows=WINDOWS) for s, tr, te in splits]
    parts.append(f"### Gamma sweep of the hybrid (SN-MNN residual + adaptation), simulated, {args.seeds} seeds\n\n"
                 + study.aggregate(comps).to_markdown(modes=("free",)))
    text = "\n".join(parts) + f"\n({time.perf_counter() - t0:.0f} s)\n"
    if args.out:
        with open(args.out, "w", encoding="utf-8") as fh:
            fh.write(text)
    sys.stdout.write(text)
    return text


if __name__ == "__main__":
    main()
