"""gamma sweep on a thread pool of 1 and of 2 workers (the Rust training releases the GIL).

Four sweep points (gammas 0.5, 1, 2, None; 11-100-3, 50 epochs) on six
simulated 60 s flights, once with ThreadPoolExecutor(1) and once with
ThreadPoolExecutor(2), in the same run; prints wall times and the speed-up.
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import time

import snmnn


def main() -> None:
    logs = [snmnn.simulate(p, 60.0, seed=i)
            for i, p in enumerate(["random", "random", "square", "circle", "random", "random"])]
    train, test = snmnn.split_flights(logs, ratio=(3, 2), seed=0)
    gammas = [0.5, 1.0, 2.0, None]
    opts = {"epochs": 50, "windows": (2.0, 10.0), "progress": False, "fusion": False}
    times = {}
    tables = {}
    for workers in (1, 2):
        with cf.ThreadPoolExecutor(max_workers=workers) as ex:
            t0 = time.perf_counter()
            res = snmnn.sweep(train, test, gammas, executor=ex, **opts)
            times[workers] = time.perf_counter() - t0
        tables[workers] = res.to_csv()
    print(f"sweep of {len(gammas)} points, {len(train)} training flights, {opts['epochs']} epochs, "
          f"{os.cpu_count()} cores")
    for w, t in times.items():
        print(f"  ThreadPoolExecutor({w}): {t:7.2f} s")
    print(f"  speed-up 2 vs 1 worker: {times[1] / times[2]:.2f} x")
    print(f"  same table from both: {tables[1] == tables[2]}")


if __name__ == "__main__":
    main()
