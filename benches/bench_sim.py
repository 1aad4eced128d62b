"""Simulator benchmark: wall time of a 10-minute flight at 500 Hz integration.

Run standalone (``python benches/bench_sim.py``) or through ``benches/bench.py``,
which calls ``main()``. Prints, per pattern, the best wall time of a few runs
of ``snmnn.simulate`` (50 Hz log, 500 Hz RK4; the FlightLog and the geodetic
GPS conversion included) and of the core call alone, with the real-time factor
(simulated seconds per wall-clock second).
"""

from __future__ import annotations

import time

import snmnn
from snmnn import _core

DURATION_S = 600.0
REPEATS = 3


def _best(fn, repeats: int = REPEATS) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    """Prints the benchmark table."""
    print(f"snmnn.simulate: {DURATION_S:.0f} s flight, 500 Hz RK4, 50 Hz log, best of {REPEATS}")
    print(f"{'pattern':<9} {'wall (s)':>9} {'x real time':>12} {'core (s)':>9} {'x real time':>12}")
    for pattern in snmnn.sim.PATTERNS:
        full = _best(lambda p=pattern: snmnn.simulate(p, DURATION_S, 1, rate_hz=50.0, sim_hz=500.0))
        core = _best(lambda p=pattern: _core.simulate(p, DURATION_S, 1, rate_hz=50.0, sim_hz=500.0))
        print(
            f"{pattern:<9} {full:>9.3f} {DURATION_S / full:>12.0f} {core:>9.3f} {DURATION_S / core:>12.0f}"
        )


if __name__ == "__main__":
    main()
