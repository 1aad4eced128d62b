"""Runs every benchmark script in this folder (bench_*.py) in turn.

    python benches/bench.py            # all
    python benches/bench.py mnn geodesy  # some

Each script prints its own figures and the ratio against the reference it
measures in the same run.
"""

from __future__ import annotations

import importlib.util
import pathlib
import sys

HERE = pathlib.Path(__file__).resolve().parent


def main(argv: list[str]) -> None:
    wanted = set(argv)
    for path in sorted(HERE.glob("bench_*.py")):
        name = path.stem.removeprefix("bench_")
        if wanted and name not in wanted:
            continue
        spec = importlib.util.spec_from_file_location(path.stem, path)
        if spec is None or spec.loader is None:
            continue
        module = importlib.util.module_from_spec(spec)
        sys.path.insert(0, str(HERE.parent / "tests"))
        spec.loader.exec_module(module)
        print(f"== {name} ==", flush=True)
        module.main()


if __name__ == "__main__":
    main(sys.argv[1:])
