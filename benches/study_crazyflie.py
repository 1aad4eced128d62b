"""The estimator study on the 19 real Crazyflie flights (docs/estimators.md).

``python benches/study_crazyflie.py [--seeds 3] [--fusion] [--out FILE]``
prints (and writes) Markdown tables: the ablation over 3:2 splits by flight
(mean ± sd over seeds, the split and the networks seeded alike), the same on
the clean subset (flights whose rotor-speed channels all work), leave one
trajectory type out, and the gamma sweep of the hybrid (SN-MNN residual + adaptation).
"""

from __future__ import annotations

import argparse
import sys
import time

from snmnn import study
from snmnn.logs import split_flights

WINDOWS = (2.0, 10.0)
GAMMAS = (0.25, 1.0, 4.0, None)


def _splits(logs: list, seeds: range) -> list:
    return [(s, *split_flights(logs, seed=s)) for s in seeds]


def main(argv: list[str] | None = None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--fusion", action="store_true", help="fused (EKF) rows on the 3:2 splits")
    ap.add_argument("--epochs", type=int, default=50, help="epochs of the pure networks")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    seeds = range(args.seeds)
    configs = study.ablation(epochs=args.epochs)
    parts = []

    logs = study.load_crazyflie()
    comps = [study.run(tr, te, configs, s, windows=WINDOWS, fusion=args.fusion)
             for s, tr, te in _splits(logs, seeds)]
    parts.append(f"### All {len(logs)} flights, 3:2 by flight, {args.seeds} seeds (rpm repaired)\n\n"
                 + study.aggregate(comps).to_markdown())

    cl = study.clean(logs)
    comps = [study.run(tr, te, configs, s, windows=WINDOWS) for s, tr, te in _splits(cl, seeds)]
    parts.append(f"### Clean subset ({len(cl)} flights with working rpm), 3:2, {args.seeds} seeds\n\n"
                 + study.aggregate(comps).to_markdown(modes=("teacher", "free")))

    raw = study.load_crazyflie(repair=False)
    comps = [study.run(tr, te, configs[-2:], s, windows=WINDOWS) for s, tr, te in _splits(raw, seeds)]
    parts.append(f"### All flights without the rpm repair, 3:2, {args.seeds} seeds\n\n"
                 + study.aggregate(comps).to_markdown(modes=("free",)))

    for kind, tr, te in study.leave_one_type_out(logs):
        comps = [study.run(tr, te, configs, s, windows=WINDOWS) for s in seeds]
        parts.append(f"### Leave one type out: test = {kind} ({len(te)} flights), train = "
                     f"{len(tr)} others, {args.seeds} network seeds\n\n"
                     + study.aggregate(comps).to_markdown(modes=("free",)))

    sweep = [study.Config(f"hybrid gamma={'None' if g is None else f'{g:g}'}",
                          lambda s, g=g: study.hybrid(s, gamma=g), study.HYBRID_EPOCHS)
             for g in GAMMAS]
    comps = [study.run(tr, te, sweep, s, windows=WINDOWS) for s, tr, te in _splits(logs, seeds)]
    parts.append(f"### Gamma sweep of the hybrid (SN-MNN residual + adaptation), all flights 3:2, {args.seeds} seeds\n\n"
                 + study.aggregate(comps).to_markdown(modes=("free",)))

    text = "\n".join(parts) + f"\n({time.perf_counter() - t0:.0f} s)\n"
    if args.out:
        with open(args.out, "w", encoding="utf-8") as fh:
            fh.write(text)
    sys.stdout.write(text)
    return text


if __name__ == "__main__":
    main()
