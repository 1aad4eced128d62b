"""The demo's comparison (SPEC §4) on the real Crazyflie flights.

    python benches/compare_crazyflie.py [--out DIR] [--epochs 50]

Loads the 19 flights of ../shared/data/crazyflie/brushed, splits them 3:2 by
flight (seed 0), trains the SN-MNN (gamma = 1) and the plain MNN in the
paper's configuration (11-100-3, "paper" features, "position" target, 50 Hz),
and prints and writes the table with the EKF rows. The Crazyflie logs have no
barometer and no GPS: the EKF runs IMU-only between fixes, and the "GPS" fix
is the motion-capture position plus white noise (snmnn.fusion.replay).
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time
import warnings

import snmnn

ROOT = pathlib.Path(__file__).resolve().parent.parent
DATA = ROOT.parent / "shared" / "data" / "crazyflie" / "brushed"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/crazyflie")
    ap.add_argument("--epochs", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    files = sorted(DATA.glob("jana*"))
    if not files:
        print(f"no Crazyflie flights in {DATA}", file=sys.stderr)
        return 1
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        logs = [snmnn.load_log(f) for f in files]
    train, test = snmnn.split_flights(logs, ratio=(3, 2), seed=args.seed)
    print("train:", [pathlib.Path(lg.meta["source"]).name for lg in train])
    print("test: ", [pathlib.Path(lg.meta["source"]).name for lg in test])
    tic = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cmp = snmnn.evaluate.compare(train, test, gammas=(1.0, None), epochs=args.epochs,
                                     windows=(2.0, 10.0, 30.0), progress=True)
    print(cmp.to_markdown())
    print(f"{time.perf_counter() - tic:.1f} s")
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "table.md").write_text(cmp.to_markdown())
    cmp.to_csv(out / "table.csv")
    return 0


if __name__ == "__main__":
    sys.exit(main())
