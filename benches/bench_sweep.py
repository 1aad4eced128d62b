"""gamma sweep on a thread pool of 1 and of 2 workers, this checkout and a reference build.

Four sweep points (by default gammas 0.5, 1, 2, None; ``--gammas``; 11-100-3, 50 epochs) on six
simulated 60 s flights (3:2 split), once with ThreadPoolExecutor(1) and once
with ThreadPoolExecutor(2). Each measurement is a fresh process with
``PYTHONPATH`` set to one build's ``python/`` directory, run from a scratch
directory; reference and new processes alternate so both see the same load.
Prints, per build, the wall time of each pool size (min / median over the
repeats) and the speed-up 2 vs 1 worker, the ratio new / reference at each
pool size, and whether every run wrote the same table.

``--fusion`` adds the fused (EKF) rows, whose filterpy replays dominate then; ``--pool
process`` uses ProcessPoolExecutor instead (the filterpy replays hold the GIL).

Usage::

    python benches/bench_sweep.py --reference /path/to/reference/python [--repeats 3]
        [--gammas 0.5,1,2,4] [--fusion] [--pool thread|process]

``--reference`` defaults to ``$SNMNN_REFERENCE``; without one only this
checkout is measured.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
NEW = HERE.parent / "python"

#: what one measurement runs (in a child process): the sweep on a pool of WORKERS threads
CHILD = """
import concurrent.futures as cf, hashlib, json, sys, time
import snmnn
workers = int(sys.argv[1])
logs = [snmnn.simulate(p, 60.0, seed=i)
        for i, p in enumerate(["random", "random", "square", "circle", "random", "random"])]
train, test = snmnn.split_flights(logs, ratio=(3, 2), seed=0)
gammas = [None if g == "None" else float(g) for g in sys.argv[2].split(",")]
opts = {"epochs": 50, "windows": (2.0, 10.0), "progress": False,
        "fusion": None if sys.argv[3] == "fused" else False}
pool = cf.ThreadPoolExecutor if sys.argv[4] == "thread" else cf.ProcessPoolExecutor
with pool(max_workers=workers) as ex:
    t0 = time.perf_counter()
    res = snmnn.sweep(train, test, gammas, executor=ex, **opts)
    wall = time.perf_counter() - t0
print(json.dumps({"wall": wall, "table": hashlib.sha256(res.to_csv().encode()).hexdigest()}))
"""


def measure(python_dir: Path, workers: int, scratch: Path, gammas: str, fused: bool = False,
            pool: str = "thread") -> dict[str, float | str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(python_dir)
    proc = subprocess.run([sys.executable, "-c", CHILD, str(workers), gammas,
                           "fused" if fused else "free", pool], cwd=scratch, env=env,
                          capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise SystemExit(f"sweep failed under {python_dir}:\n{proc.stderr[-3000:]}")
    out: dict[str, float | str] = json.loads(proc.stdout.strip().splitlines()[-1])
    return out


def _span(v: list[float]) -> str:
    return f"{min(v):6.2f} / {statistics.median(v):6.2f} s"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reference", default=os.environ.get("SNMNN_REFERENCE"),
                    help="python/ directory of the reference build (default $SNMNN_REFERENCE)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--gammas", default="0.5,1,2,None",
                    help="the sweep's points (None: the plain MNN, which trains in about 55 %% of "
                         "an SN-MNN point's time, so these four cannot split evenly over 2 workers: "
                         "at best 1.80x; 0.5,1,2,4 split evenly)")
    ap.add_argument("--fusion", action="store_true",
                    help="with the fused (EKF) rows: the sweep replays the filterpy EKF baselines "
                         "(once for all points; they hold the GIL, so use --pool process)")
    ap.add_argument("--pool", choices=("thread", "process"), default="thread",
                    help="ThreadPoolExecutor (default) or ProcessPoolExecutor of 1 and of 2 workers")
    # run by bench.py, the command line holds bench.py's own arguments: leave them
    args, _ = ap.parse_known_args(argv)
    builds = {"new": NEW}
    if args.reference:
        ref = Path(args.reference).resolve()
        if not (ref / "snmnn" / "__init__.py").is_file():
            ap.error(f"--reference: {ref} has no snmnn package")
        builds = {"reference": ref, "new": NEW}
    walls: dict[tuple[str, int], list[float]] = {}
    tables: set[str] = set()
    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as tmp:
        for _ in range(args.repeats):
            for workers in (1, 2):
                for label, where in builds.items():
                    r = measure(where, workers, Path(tmp), args.gammas, args.fusion, args.pool)
                    walls.setdefault((label, workers), []).append(float(r["wall"]))
                    tables.add(str(r["table"]))
    print(f"sweep of 4 points ({args.gammas}), 50 epochs, 4 training flights, "
          f"{'with' if args.fusion else 'without'} the fused rows, {args.pool} pool, "
          f"{os.cpu_count()} cores; {args.repeats} runs each, alternating builds; min / median")
    for label in builds:
        one, two = walls[(label, 1)], walls[(label, 2)]
        print(f"  {label:<9} 1 worker {_span(one)}   2 workers {_span(two)}   speed-up 2 vs 1: "
              f"{min(one) / min(two):.2f}x (min) {statistics.median(one) / statistics.median(two):.2f}x "
              "(median)")
    if "reference" in builds:
        for workers in (1, 2):
            n, r = walls[("new", workers)], walls[("reference", workers)]
            print(f"  reference / new, {workers} worker(s): {min(r) / min(n):.2f}x (min) "
                  f"{statistics.median(r) / statistics.median(n):.2f}x (median)")
    print(f"  same table from every run: {len(tables) == 1}"
          + ("" if len(tables) == 1 else f" ({len(tables)} different: "
             + ", ".join(sorted(hashlib.sha256(t.encode()).hexdigest()[:8] for t in tables)) + ")"))
    return 0 if len(tables) == 1 else 1


if __name__ == "__main__":
    raise SystemExit(main())
