"""Benchmark of snmnn.geodesy against pymap3d: throughput and accuracy in one run.

Run standalone with ``python benches/bench_geodesy.py [--points N] [--repeat R]``;
``benches/bench.py`` calls :func:`main`.

Two conversions on the same random points: ``ecef_to_geodetic`` (1,000,000 points
uniform over directions, heights -10 km to 1000 km) and ``enu_to_geodetic``
(1,000,000 points within 50 km / 5 km of an origin at 13 deg N, 77.6 deg E,
900 m). Each method is timed on its own preferred layout (snmnn: one (N, 3)
C-order array; pymap3d: three contiguous 1-D arrays), best of ``repeat`` runs,
wall clock. snmnn is timed with its default threading and with one thread.

Accuracy is measured against a reference that iterates the exact geodetic
latitude of the same float64 input in ``numpy.longdouble`` (x87 80-bit, 64-bit
mantissa, on x86-64) when that type is wider than float64; otherwise against a
40-digit mpmath iteration on a subsample of 2,000 points; otherwise only the
geodetic -> ECEF -> geodetic round trip is reported.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections.abc import Callable

import numpy as np
from snmnn import _core, geodesy

A = 6378137.0
F = 1.0 / 298.257223563
ORIGIN = (13.0, 77.6, 900.0)


def _best_time(
    fn: Callable[[], object], repeat: int, clock: Callable[[], float] = time.perf_counter
) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = clock()
        fn()
        best = min(best, clock() - t0)
    return best


def _reference_longdouble(ecef: np.ndarray) -> np.ndarray:
    """Exact geodetic [lat deg, h m] of float64 ECEF points, iterated in long double."""
    ld = np.longdouble
    a = ld(A)
    f = ld(1) / ld("298.257223563")
    e2 = f * (2 - f)
    x, y, z = (ecef[:, i].astype(ld) for i in range(3))
    rho = np.sqrt(x * x + y * y)
    lat = np.arctan2(z, rho * (1 - e2))
    for _ in range(14):  # contraction factor ~e^2 = 0.0067 per step
        s = np.sin(lat)
        n = a / np.sqrt(1 - e2 * s * s)
        lat = np.arctan2(z + e2 * n * s, rho)
    s, c = np.sin(lat), np.cos(lat)
    h = rho * c + z * s - a * np.sqrt(1 - e2 * s * s)
    return np.column_stack([np.degrees(lat), h])


def _reference_mpmath(ecef: np.ndarray) -> np.ndarray:
    import mpmath as mp

    out = np.empty((len(ecef), 2))
    with mp.workdps(40):
        a = mp.mpf(A)
        f = 1 / mp.mpf("298.257223563")
        e2 = f * (2 - f)
        for i, (xf, yf, zf) in enumerate(ecef):
            x, y, z = mp.mpf(xf), mp.mpf(yf), mp.mpf(zf)
            rho = mp.sqrt(x * x + y * y)
            lat = mp.atan2(z, rho * (1 - e2))
            for _ in range(40):
                n = a / mp.sqrt(1 - e2 * mp.sin(lat) ** 2)
                lat = mp.atan2(z + e2 * n * mp.sin(lat), rho)
            h = rho * mp.cos(lat) + z * mp.sin(lat) - a * mp.sqrt(1 - e2 * mp.sin(lat) ** 2)
            out[i] = float(mp.degrees(lat)), float(h)
    return out


def _reference(ecef: np.ndarray) -> tuple[np.ndarray | None, np.ndarray, str]:
    """(reference [lat, h] or None, indices it covers, description)."""
    if np.finfo(np.longdouble).eps < 1e-18:
        return _reference_longdouble(ecef), np.arange(len(ecef)), "numpy.longdouble iteration"
    try:
        import mpmath  # noqa: F401
    except ImportError:
        return None, np.arange(0), "none (no long double, no mpmath)"
    idx = np.random.default_rng(1).choice(len(ecef), size=min(2000, len(ecef)), replace=False)
    return _reference_mpmath(ecef[idx]), idx, "40-digit mpmath iteration, 2000-point subsample"


def _errors(lla: np.ndarray, ref: np.ndarray | None, idx: np.ndarray) -> str:
    if ref is None:
        return ""
    sub = lla[idx]
    dh = np.abs(sub[:, 2] - ref[:, 1])
    # latitude error as a distance along the meridian (upper bound on the radius)
    dn = np.abs(np.radians(sub[:, 0] - ref[:, 0])) * (A + np.abs(ref[:, 1]))
    return (
        f"  |dh| max {dh.max():.2e} rms {np.sqrt(np.mean(dh**2)):.2e} m"
        f"  |dlat| max {dn.max():.2e} m"
    )


def _random_lla(rng: np.random.Generator, n: int) -> np.ndarray:
    lat = np.degrees(np.arcsin(rng.uniform(-1, 1, n)))
    return np.column_stack([lat, rng.uniform(-180, 180, n), rng.uniform(-1e4, 1e6, n)])


def _run_case(
    title: str,
    n: int,
    repeat: int,
    ours: Callable[[int | None], np.ndarray],
    theirs: Callable[[], np.ndarray],
    ecef_of_input: np.ndarray,
) -> dict[str, float]:
    import pymap3d

    ref, idx, how = _reference(ecef_of_input)
    lla_ours = ours(None)
    lla_theirs = theirs()
    t_ours = _best_time(lambda: ours(None), repeat)
    t_ours1 = _best_time(lambda: ours(1), repeat)
    t_theirs = _best_time(theirs, max(1, repeat // 2))
    # CPU time of the calling thread: steadier than wall clock on a shared machine
    cpu_ours1 = _best_time(lambda: ours(1), repeat, time.thread_time)
    cpu_theirs = _best_time(theirs, max(1, repeat // 2), time.thread_time)
    cpus = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else range(os.cpu_count() or 1)
    threads = min(len(cpus), 8)
    print(f"{title}: {n:,} points; accuracy against {how}")
    print(f"  snmnn ({threads} threads) {n / t_ours:12,.0f} points/s" + _errors(lla_ours, ref, idx))
    print(f"  snmnn (1 thread)  {n / t_ours1:12,.0f} points/s")
    print(
        f"  pymap3d {pymap3d.__version__:<9} {n / t_theirs:12,.0f} points/s"
        + _errors(lla_theirs, ref, idx)
    )
    print(
        f"  ratio snmnn / pymap3d: {t_theirs / t_ours:.1f}x ({threads} threads), "
        f"{t_theirs / t_ours1:.1f}x (1 thread); CPU time per point, 1 thread: "
        f"snmnn {cpu_ours1 / n * 1e9:.1f} ns, pymap3d {cpu_theirs / n * 1e9:.1f} ns "
        f"({cpu_theirs / cpu_ours1:.1f}x)"
    )
    out = {
        "snmnn_points_per_s": n / t_ours,
        "snmnn_1thread_points_per_s": n / t_ours1,
        "pymap3d_points_per_s": n / t_theirs,
        "ratio": t_theirs / t_ours,
        "ratio_1thread": t_theirs / t_ours1,
        "cpu_ratio_1thread": cpu_theirs / cpu_ours1,
    }
    if ref is not None:
        for name, lla in (("snmnn", lla_ours), ("pymap3d", lla_theirs)):
            out[f"{name}_h_err_max_m"] = float(np.abs(lla[idx, 2] - ref[:, 1]).max())
    return out


def main(argv: list[str] | None = None) -> dict[str, dict[str, float]]:
    """Runs the benchmark, prints the table and returns the figures.

    ``argv`` are command-line style options (``["--points", "100000"]``); the
    defaults when called with none, as ``benches/bench.py`` does.
    """
    import pymap3d

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=1_000_000)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args([] if argv is None else argv)
    n, repeat = args.points, args.repeat
    rng = np.random.default_rng(0)
    results = {}

    lla = _random_lla(rng, n)
    ecef = geodesy.geodetic_to_ecef(lla)
    x, y, z = (np.ascontiguousarray(ecef[:, i]) for i in range(3))
    results["ecef_to_geodetic"] = _run_case(
        "ecef_to_geodetic (heights -10 km .. 1000 km)",
        n,
        repeat,
        lambda threads: _core.geodesy_convert("ecef_to_geodetic", ecef, None, A, F, threads=threads),
        lambda: np.column_stack(pymap3d.ecef2geodetic(x, y, z)),
        ecef,
    )

    enu = np.column_stack(
        [rng.uniform(-5e4, 5e4, n), rng.uniform(-5e4, 5e4, n), rng.uniform(-5e3, 5e3, n)]
    )
    e, nn, u = (np.ascontiguousarray(enu[:, i]) for i in range(3))
    results["enu_to_geodetic"] = _run_case(
        "enu_to_geodetic (within 50 km of 13 N 77.6 E 900 m)",
        n,
        repeat,
        lambda threads: _core.geodesy_convert(
            "enu_to_geodetic", enu, ORIGIN, A, F, threads=threads
        ),
        lambda: np.column_stack(pymap3d.enu2geodetic(e, nn, u, *ORIGIN)),
        # the reference starts from the same float64 ECEF points both methods pass through
        geodesy.enu_to_ecef(enu, *ORIGIN),
    )

    # the public API on the same input (array checks and the (N, 3) contract included)
    t_api = _best_time(lambda: geodesy.ecef_to_geodetic(ecef), repeat)
    print(f"geodesy.ecef_to_geodetic (public API, default threads): {n / t_api:,.0f} points/s")
    rt = geodesy.ecef_to_geodetic(ecef)
    print(
        f"round trip geodetic -> ECEF -> geodetic: |dh| max {np.abs(rt[:, 2] - lla[:, 2]).max():.2e} m,"
        f" |dlat| max {np.abs(rt[:, 0] - lla[:, 0]).max():.2e} deg"
    )
    rt_p = np.column_stack(pymap3d.ecef2geodetic(*pymap3d.geodetic2ecef(*lla.T)))
    print(f"pymap3d round trip: |dh| max {np.abs(rt_p[:, 2] - lla[:, 2]).max():.2e} m")
    return results


if __name__ == "__main__":
    main(sys.argv[1:])
