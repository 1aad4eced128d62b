"""``snmnn demo --quick``, ``snmnn demo`` and the README's ``compare``, this checkout against a reference build.

Each run is a fresh ``snmnn demo`` process (interpreter start, imports,
simulation, training, evaluation, figures), run from a scratch directory
that is not a checkout, with ``PYTHONPATH`` set to one build's ``python/``
directory. Reference and new runs alternate (reference first, then new, then
reference again, ...), so both see the same load on a shared machine.
Printed per demo: end-to-end wall seconds (min / median over the repeats) of
each build and the ratio reference / new, the CPU seconds of the demo and
its worker processes (user + system: less sensitive than the wall time to
what else the machine runs), the per-stage seconds the demo
itself records (``results.json``), and whether the two builds wrote the same
table: ``table.csv`` byte for byte, the rows of ``results.json`` (every
float at full precision) and the table printed on stdout. ``quickstart``
times the README's ``compare`` example (in a fresh process; its own seconds,
the process's wall and CPU) and compares its table as CSV.

Usage::

    python benches/bench_demo.py --reference /path/to/reference/python [--repeats 3]
        [--demos quick,full]

``--reference`` defaults to ``$SNMNN_REFERENCE``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
NEW = HERE.parent / "python"
STAGES = ("simulate", "train", "evaluate", "figures")


def run_demo(python_dir: Path, quick: bool, out: Path, scratch: Path) -> dict[str, Any]:
    """One ``snmnn demo`` process on the build in ``python_dir``; wall time and what it wrote."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(python_dir)
    env.setdefault("MPLBACKEND", "Agg")
    cmd = [sys.executable, "-c", "import sys; from snmnn.cli import main; sys.exit(main())",
           "demo", "--out", str(out), "--no-progress"] + (["--quick"] if quick else [])
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    tic = time.perf_counter()
    proc = subprocess.run(cmd, cwd=scratch, env=env, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - tic
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if proc.returncode != 0:
        raise SystemExit(f"demo failed under {python_dir}:\n{proc.stderr[-3000:]}")
    results = json.loads((out / "results.json").read_text(encoding="utf-8"))
    # the printed table: every stdout line but the timings and the file paths
    table = [ln for ln in proc.stdout.splitlines()
             if not ln.startswith(("time:", "wrote "))]
    return {"wall": wall, "cpu": cpu, "seconds": results["seconds"], "rows": results["rows"],
            "csv": (out / "table.csv").read_bytes(), "stdout": table}


#: the README's quick start of ``compare`` (printing its table, then the seconds it took)
QUICKSTART = """
import time, snmnn
logs = [snmnn.simulate(p, 30, seed=i)
        for i, p in enumerate(["random", "random", "square", "circle", "random"])]
train, test = snmnn.split_flights(logs, ratio=(3, 2), seed=0)
tic = time.perf_counter()
table = snmnn.evaluate.compare(train, test, estimators={"recommended": snmnn.recommended()},
                               windows=(2, 10), epochs=5)
took = time.perf_counter() - tic
print(table.to_csv())
print(took)
"""


def run_quickstart(python_dir: Path, scratch: Path) -> dict[str, Any]:
    """The README's ``compare`` quick start in a fresh process: its table and seconds."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(python_dir)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    tic = time.perf_counter()
    proc = subprocess.run([sys.executable, "-W", "ignore", "-c", QUICKSTART], cwd=scratch,
                          env=env, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - tic
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"quick start failed under {python_dir}:\n{proc.stderr[-3000:]}")
    *table, took = proc.stdout.strip().splitlines()
    return {"wall": wall, "compare": float(took), "table": table,
            "cpu": (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)}


def bench_quickstart(reference: Path, repeats: int) -> bool:
    runs: dict[str, list[dict[str, Any]]] = {"reference": [], "new": []}
    with tempfile.TemporaryDirectory(prefix="bench_quickstart_") as tmp:
        for _ in range(repeats):
            for label, where in (("reference", reference), ("new", NEW)):
                runs[label].append(run_quickstart(where, Path(tmp)))
    ref, new = runs["reference"], runs["new"]
    same = all(r["table"] == ref[0]["table"] for r in ref + new)
    print(f"\nREADME quick start, compare (recommended, windows 2 and 10 s): {repeats} runs of "
          "each build, alternating; seconds min / median")
    for what, key in (("compare", "compare"), ("process, wall", "wall"), ("process, CPU", "cpu")):
        n, r = [x[key] for x in new], [x[key] for x in ref]
        print(f"  {what:<22} {_span(n):>17} {_span(r):>17} {min(r) / min(n):9.2f}x "
              f"{statistics.median(r) / statistics.median(n):9.2f}x")
    print(f"  same table (CSV, full precision): {same}")
    return same


def _span(values: list[float]) -> str:
    return f"{min(values):7.2f} / {statistics.median(values):7.2f}"


def bench(reference: Path, quick: bool, repeats: int) -> bool:
    name = "snmnn demo --quick" if quick else "snmnn demo"
    runs: dict[str, list[dict[str, Any]]] = {"reference": [], "new": []}
    with tempfile.TemporaryDirectory(prefix="bench_demo_") as tmp:
        scratch = Path(tmp)
        for i in range(repeats):
            for label, where in (("reference", reference), ("new", NEW)):
                out = scratch / f"{label}{i}"
                runs[label].append(run_demo(where, quick, out, scratch))
    ref, new = runs["reference"], runs["new"]
    same_csv = all(r["csv"] == ref[0]["csv"] for r in ref + new)
    same_rows = all(r["rows"] == ref[0]["rows"] for r in ref + new)
    same_stdout = all(r["stdout"] == ref[0]["stdout"] for r in ref + new)
    print(f"\n{name}: {repeats} runs of each build, alternating; seconds min / median")
    print(f"  {'figure':<22} {'new':>17} {'reference':>17} {'ratio (min, median)':>22}")

    def line(what: str, n: list[float], r: list[float]) -> None:
        ratio_min = min(r) / min(n) if min(n) > 0 else float("nan")
        ratio_med = (statistics.median(r) / statistics.median(n)
                     if statistics.median(n) > 0 else float("nan"))
        print(f"  {what:<22} {_span(n):>17} {_span(r):>17} {ratio_min:9.2f}x {ratio_med:9.2f}x")

    print("  (stages: the demo's own seconds per stage; the new build draws the figures in a "
          "worker while it evaluates)")
    line("end to end (wall)", [x["wall"] for x in new], [x["wall"] for x in ref])
    line("CPU, all processes", [x["cpu"] for x in new], [x["cpu"] for x in ref])
    for stage in STAGES:
        line(f"  {stage}", [x["seconds"].get(stage, 0.0) for x in new],
             [x["seconds"].get(stage, 0.0) for x in ref])
    print(f"  same table.csv (bytes): {same_csv}; same results.json rows: {same_rows}; "
          f"same printed table: {same_stdout}")
    return same_csv and same_rows and same_stdout


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reference", default=os.environ.get("SNMNN_REFERENCE"),
                    help="python/ directory of the reference build (default $SNMNN_REFERENCE)")
    ap.add_argument("--repeats", type=int, default=3, help="runs of each build per demo")
    ap.add_argument("--demos", default="quick,full,quickstart",
                    help="comma-separated: quick, full, quickstart (the README's compare)")
    # run by bench.py, the command line holds bench.py's own arguments: leave them
    args, _ = ap.parse_known_args(argv)
    if not args.reference:
        print("bench_demo: no reference build (--reference DIR or $SNMNN_REFERENCE); "
              "nothing to compare against, skipped")
        return 0
    reference = Path(args.reference).resolve()
    if not (reference / "snmnn" / "__init__.py").is_file():
        ap.error(f"--reference: {reference} has no snmnn package")
    demos = [d.strip() for d in args.demos.split(",") if d.strip()]
    for d in demos:
        if d not in ("quick", "full", "quickstart"):
            ap.error(f"--demos: unknown demo {d!r} (quick, full, quickstart)")
    if args.repeats < 1:
        ap.error("--repeats: at least 1")
    print(f"new: {NEW}\nreference: {reference}\n{os.cpu_count()} cores")
    ok = True
    for d in demos:
        ok &= (bench_quickstart(reference, args.repeats) if d == "quickstart"
               else bench(reference, d == "quick", args.repeats))
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
