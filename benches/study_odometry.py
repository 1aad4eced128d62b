"""The odometry filter study (SPEC §11): real fast flights, real hovering flights, simulated flights.

``python benches/study_odometry.py [--seeds 3] [--epochs 30] [--only blackbird,crazyflie,sim,bound,cost]
[--reference DIR] [--out FILE]`` prints (and writes) Markdown tables:

* Blackbird clover 5 m/s (shared/data/blackbird): trained on ``train``, GPS
  (mocap) lost at t = 3 s of ``val`` until its end: RMSE, horizontal RMSE,
  end error and both as % of the distance flown, beside hold, physics dead
  reckoning and physics with offset adaptation (recommended before the
  filter); the ablation (IMU only, + drag, + thrust and scales, + fitted
  Gauss-Markov wind, + velocity prior (the default), + SN-MNN, + SN-MNN
  trained multi-step), the gamma sweep of the learned
  measurement, rotor speeds out of the training range, and the fix coming
  back after a 17 s outage;
* Crazyflie (shared/data/crazyflie/brushed): 3:2 splits by flight as in
  :mod:`snmnn.study`, 2 s and 10 s windows through :func:`snmnn.evaluate.compare`;
* simulated demo flights (:func:`snmnn.demo.demo_flights`): 3:2 splits, 2 s,
  10 s and 60 s windows;
* ``--only bound``: the simulated section's lower bound alone
  (:mod:`snmnn.odometry.bound`), without training;
* ``--only cost``: the default filter's cost per IMU step against a reference
  build (``--reference``, a ``python/`` directory; default ``$SNMNN_REFERENCE``),
  alternating subprocesses, min and median of 7.

The Blackbird HDF5 files go through :func:`snmnn.logs.load_log` like any other
log (:mod:`snmnn.logs.blackbird`: FLU body frame, four equal rotor speeds
carrying the collective thrust).
"""

from __future__ import annotations

import argparse
import copy
import math
import os
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from snmnn import study
from snmnn.baselines import G, Physics, causal_velocity
from snmnn.demo import DemoConfig, demo_flights
from snmnn.estimator import prepare_log
from snmnn.logs import FlightLog, load_log, split_flights
from snmnn.models import RECOMMENDED_EPOCHS, adaptive_physics
from snmnn.odometry import OdometryEstimator
from snmnn.odometry.learned import learned_inputs

HERE = os.path.dirname(os.path.abspath(__file__))
DATA = os.environ.get("SNMNN_DATA", os.path.join(HERE, "..", "..", "shared", "data"))
if not os.path.isdir(DATA):
    DATA = "/work/shared/data"
BLACKBIRD = os.path.join(DATA, "blackbird", "clover-yawforward-5ms")
GAMMAS: tuple[float | None, ...] = (0.25, 1.0, 4.0, 16.0, None)
#: Eq. (1) physics with offset adaptation (snmnn.models.adaptive_physics), recommended before the filter.
PHYSICS_ROW = "physics + adaptation (recommended before)"


# -- estimators -------------------------------------------------------------------
def ablation() -> list[tuple[str, Callable[[int], Any], bool]]:
    """(name, make(seed), trains a network) of the filter's ablation."""
    off = {"velocity_prior": False}
    return [
        ("odometry: IMU only", lambda s: OdometryEstimator(drag=False, thrust=False, drag_scale=False,
                                                            thrust_scale=False, seed=s, **off), False),
        ("odometry: + drag", lambda s: OdometryEstimator(thrust=False, thrust_scale=False, seed=s, **off), False),
        ("odometry: + thrust, drag and thrust scales", lambda s: OdometryEstimator(seed=s, **off), False),
        ("odometry: + fitted Gauss-Markov wind (when the wind state is on)",
         lambda s: OdometryEstimator(wind_fit=True, seed=s, **off), False),
        ("odometry: + velocity prior (default)", lambda s: OdometryEstimator(seed=s), False),
        ("odometry: default + fitted Gauss-Markov wind", lambda s: OdometryEstimator(wind_fit=True, seed=s), False),
        ("odometry: IMU only + velocity prior", lambda s: OdometryEstimator(drag=False, thrust=False, drag_scale=False,
                                                                          thrust_scale=False, seed=s), False),
        ("odometry: rotor drag model", lambda s: OdometryEstimator(drag_model="rotor", seed=s), False),
        ("odometry: + SN-MNN (gamma auto, the default)", lambda s: OdometryEstimator(learned=True, seed=s), True),
        ("odometry: + SN-MNN where held-back training data says it helps (learned='auto', gamma auto)",
         lambda s: OdometryEstimator(learned="auto", seed=s), True),
        ("odometry: + SN-MNN gamma=4, multi-step training (TBPTT, window 50, stride 2)",
         lambda s: OdometryEstimator(learned=True, gamma=4.0, learned_loss="multi-step", seed=s), True),
    ]


def gamma_sweep() -> list[tuple[str, Callable[[int], Any], bool]]:
    return [(f"odometry + SN-MNN gamma={'None (MNN)' if g is None else f'{g:g}'}",
             lambda s, g=g: OdometryEstimator(learned=True, gamma=g, seed=s), True) for g in GAMMAS]


# -- Blackbird ---------------------------------------------------------------------
def _outage_metrics(pred: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    e = pred - truth
    dist = float(np.sum(np.linalg.norm(np.diff(truth, axis=0), axis=1)))
    rmse = float(np.sqrt(np.mean(np.sum(e * e, axis=1))))
    end = float(np.linalg.norm(e[-1]))
    return {"rmse": rmse, "rmse_h": float(np.sqrt(np.mean(np.sum(e[:, :2] ** 2, axis=1)))), "end": end,
            "dist": dist, "rmse_pct": 100 * rmse / dist, "end_pct": 100 * end / dist}


def _row(name: str, m: dict[str, float]) -> str:
    return (f"| {name} | {m['rmse']:.3f} | {m['rmse_h']:.3f} | {m['end']:.3f} | {m['rmse_pct']:.2f} | "
            f"{m['end_pct']:.2f} |")


def blackbird(epochs: int, seeds: int) -> str:
    train = load_log(os.path.join(BLACKBIRD, "train", "data.hdf5"))
    val = load_log(os.path.join(BLACKBIRD, "val", "data.hdf5"))
    rate = 50.0
    res = prepare_log(val, rate)
    t, y = res.t, res.pos
    j0 = int(np.searchsorted(t, 3.0, side="right")) - 1
    n = len(t)
    head = ("| estimator | RMSE 3-D (m) | RMSE horizontal (m) | end error (m) | RMSE % of distance | "
            "end % of distance |\n|---|---|---|---|---|---|")
    lines = [(f"### Blackbird clover 5 m/s: train on `train` ({train.duration:.0f} s), `val` with GPS lost at "
             f"t = {t[j0]:.2f} s to the end ({t[-1] - t[j0]:.1f} s, "
             f"{_outage_metrics(y[j0 + 1:], y[j0 + 1:])['dist']:.1f} m flown); free mode\n"), head]
    lines.append(_row("hold", _outage_metrics(np.repeat(y[j0][None], n - 1 - j0, axis=0), y[j0 + 1:])))
    phys = Physics.fit([prepare_log(train, rate)])
    lines.append(_row("physics dead reckoning (Eq. 1)",
                      _outage_metrics(phys.rollout(res, j0, n - 1, causal_velocity(res)), y[j0 + 1:])))
    rec = adaptive_physics()
    rec.fit([train], epochs=0, progress=False)
    lines.append(_row(PHYSICS_ROW, _outage_metrics(rec.stepper(val).free(j0), y[j0 + 1:])))
    results: dict[str, list[dict[str, float]]] = {}
    for name, make, learned in ablation() + gamma_sweep():
        runs, choices = [], []
        for s in range(seeds if learned else 1):
            est = make(s)
            est.fit([train], epochs=epochs, progress=False)
            runs.append(_outage_metrics(est.stepper(val).free(j0), y[j0 + 1:]))
            if learned and "auto" in (getattr(est, "learned_option", None), getattr(est, "gamma_option", None)):
                choices.append(f"{est.gamma:g}" if est.use_learned else "off (no network)")
        results[name] = runs
        m = {k: float(np.mean([r[k] for r in runs])) for k in runs[0]}
        label = name if len(runs) == 1 else f"{name} [mean of {len(runs)} seeds]"
        lines.append(_row(label, m))
        if len(runs) > 1:
            per_seed = ", ".join(f"{r['rmse']:.3f}" for r in runs)
            lines[-1] += f" (RMSE per seed: {per_seed})"
            if choices:
                lines[-1] += " (gamma chosen per seed: " + ", ".join(choices) + ")"
    lines.append("\nReference (Cioffi et al., RA-L 2023, on the held-out third flight, not available here): "
                 "0.49 m RMSE over 30 s / 82 m (0.6 %).\n")
    lines.append(_blackbird_windows(train, val, epochs))
    lines.append(_out_of_range(train, val, epochs, j0))
    lines.append(_gps_return(train, val, epochs))
    return "\n".join(lines)


def _blackbird_windows(train: FlightLog, val: FlightLog, epochs: int) -> str:
    """2 s and 10 s outage windows tiled over ``val`` (the fast-flight windows of the targets)."""
    from snmnn.evaluate import compare

    ests: dict[str, Any] = {PHYSICS_ROW: adaptive_physics(),
                            "odometry (default)": OdometryEstimator(),
                            "odometry + SN-MNN (gamma auto)": OdometryEstimator(learned=True),
                            "odometry + SN-MNN (gamma=1)": OdometryEstimator(learned=True, gamma=1.0),
                            "odometry + SN-MNN (gamma=4)": OdometryEstimator(learned=True, gamma=4.0)}
    for e in ests.values():
        e.fit([train], epochs=epochs if getattr(e, "use_learned", False) else 0, progress=False)
    comp = compare([train], [val], estimators=ests, windows=(2.0, 10.0), fusion=False)
    return _window_table([comp], (2.0, 10.0), "### Blackbird `val`: 2 s and 10 s outage windows tiled after "
                                              "a 3 s warm-up (trained on `train`)")


def _out_of_range(train: FlightLog, val: FlightLog, epochs: int, j0: int) -> str:
    """Rotor speeds scaled by a factor at the learned measurement's input only: its change vs the bound."""
    out = ["### Blackbird: rotor speeds out of the training range (x factor) at the SN-MNN's input\n",
           ("Change of the learned body-velocity measurement when the rotor-speed inputs are scaled "
           "(the rest of the inputs as flown): RMS change (m/s), and the largest ratio "
           "|dy / sigma_y| / |dx / sigma_x| over every 25th sample (standardised units; the memory as "
           "flown, only the current input scaled) beside the Lipschitz bound prod sigma(W); the filter's RMSE over the "
           "outage when the scaled measurement is fused (5-sigma innovation gate), and the fraction the gate "
           "rejected. |dx| is the mean size of the input change in training standard deviations.\n"),
           ("| gamma | Lipschitz bound | factor | mean abs(dx) (std units) | RMS change (m/s) | max ratio | "
           "filter RMSE (m) | rejected |"),
           "|---|---|---|---|---|---|---|---|"]
    for g in GAMMAS:
        est = OdometryEstimator(learned=True, gamma=g, seed=0)
        est.fit([train], epochs=epochs, progress=False)
        lv = est.learned
        assert lv is not None and lv.x_scaler is not None and lv.y_scaler is not None
        st = est.stepper(val)
        x = learned_inputs(val, st.t, lv.omega_max, lv.groups)
        base = st.body
        assert base is not None
        for factor in (1.02, 1.1, 1.5):
            xs = x.copy()
            xs[:, :4] *= factor
            # the current-input sensitivity: same memory (run on the true inputs), one sample perturbed
            ratios = []
            zx = lv.x_scaler.transform(x)
            zs = lv.x_scaler.transform(xs)
            for k in range(0, len(x), 25):
                ys = []
                for z in (zx[k], zs[k]):
                    lv.net.reset()
                    if k:
                        lv.net.predict(zx[:k])
                    ys.append(lv.net.step(z))
                ratios.append(np.linalg.norm(ys[1] - ys[0]) / max(np.linalg.norm(zs[k] - zx[k]), 1e-12))
            lv.net.reset()
            z_scaled = lv.y_scaler.inverse(lv.net.predict(zs))
            change = float(np.sqrt(np.mean(np.sum((z_scaled - base) ** 2, axis=1))))
            st.body = z_scaled
            pred = st.free(j0)
            rejected = st.rejected / (len(st) - 1)
            st.body = base
            rmse = float(np.sqrt(np.mean(np.sum((pred - st.truth[j0 + 1:]) ** 2, axis=1))))
            dx = float(np.mean(np.linalg.norm(zs - zx, axis=1)))
            out.append(f"| {'None (MNN)' if g is None else f'{g:g}'} | {est.lipschitz_bound():.3f} | {factor:g} | "
                       f"{dx:.2f} | {change:.3f} | {max(ratios):.3f} | {rmse:.3f} | {100 * rejected:.0f} % |")
    return "\n".join(out) + "\n"


def _gps_return(train: FlightLog, val: FlightLog, epochs: int) -> str:
    """GPS lost from 3 s to 20 s, then back: error and the filter's stated std around the return."""
    out = ["### Blackbird: GPS lost from t = 3 s to t = 20 s, then back (fix every 20 ms)\n",
           ("| estimator | error at 20 s (m) | stated std at 20 s (m) | error 0.1 s after (m) | 0.5 s after (m) | "
           "1 s after (m) | 5 s after (m) |"), "|---|---|---|---|---|---|---|"]
    for name, est in (("odometry (default)", OdometryEstimator()),
                      ("odometry + SN-MNN (gamma auto)", OdometryEstimator(learned=True))):
        est.fit([train], epochs=epochs, progress=False)
        st = est.stepper(val)
        t = st.t
        j0 = int(np.searchsorted(t, 3.0, side="right")) - 1
        j1 = int(np.searchsorted(t, 20.0, side="right")) - 1
        st.warm(j0 + 1)
        prev = st.truth[j0]
        err = {}
        for k in range(j0 + 1, len(st)):
            # no fix while t_{k-1} is inside the outage: feed the own output back
            prev = st.step(k, prev if k - 1 <= j1 else st.truth[k - 1])
            if k == j1:
                _, p = st.state()
                err["std"] = float(np.sqrt(np.trace(p[:3, :3])))
            err[k] = float(np.linalg.norm(prev - st.truth[k]))
        dt = t[1] - t[0]
        cells = [err[j1], err["std"]] + [err[j1 + round(s / dt)] for s in (0.1, 0.5, 1.0, 5.0)]
        out.append(f"| {name} | " + " | ".join(f"{c:.3f}" for c in cells) + " |")
    return "\n".join(out) + "\n"


# -- windows over many flights ------------------------------------------------------
def _window_table(comps: Sequence[Any], windows: Sequence[float], title: str) -> str:
    """Free rows: mean (± sd over runs) of the windows' end error and drift (% of distance)."""
    keys: list[str] = []
    vals: dict[tuple[str, float], list[tuple[float, float, int]]] = {}
    for comp in comps:
        for r in comp.rows:
            if r.mode != "free":
                continue
            if r.name not in keys:
                keys.append(r.name)
            for w in windows:
                s = r.windows.get(float(w))
                if s is not None and s.n_windows:
                    vals.setdefault((r.name, float(w)), []).append((s.end_error, s.drift_pct, s.n_windows))
    head = ["estimator (free)"]
    for w in windows:
        n = [v[2] for (nm, ww), vs in vals.items() if ww == float(w) for v in vs]
        head += [f"{w:g} s end (m) [{np.mean(n) if n else 0:.0f} windows/run]", f"{w:g} s drift (%)"]
    lines = [title, "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def cell(xs: list[float], digits: int) -> str:
        if not xs:
            return "-"
        mu = float(np.mean(xs))
        if not math.isfinite(mu):
            return "-"
        return f"{mu:.{digits}f}" if len(xs) < 2 else f"{mu:.{digits}f} ± {float(np.std(xs, ddof=1)):.{digits}f}"

    for name in keys:
        row = [name]
        for w in windows:
            v = vals.get((name, float(w)), [])
            row += [cell([a for a, _, _ in v], 3), cell([b for _, b, _ in v], 1)]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def _configs(epochs: int, sweep: bool) -> list[study.Config]:
    cfgs = [study.Config(PHYSICS_ROW, adaptive_physics, RECOMMENDED_EPOCHS)]
    for name, make, learned in ablation() + (gamma_sweep() if sweep else []):
        cfgs.append(study.Config(name, make, epochs if learned else 0))
    return cfgs


def crazyflie(epochs: int, seeds: int) -> str:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        logs = study.load_crazyflie()
    comps = [study.run(tr, te, _configs(epochs, True), s, windows=(2.0, 10.0))
             for s, (tr, te) in ((s, split_flights(logs, seed=s)) for s in range(seeds))]
    return _window_table(comps, (2.0, 10.0), f"### Crazyflie, all {len(logs)} flights, 3:2 by flight, {seeds} "
                                             "seeds (split and network), rpm repaired")


def simulated(epochs: int, seeds: int) -> str:
    logs = demo_flights(DemoConfig())
    splits = [split_flights(logs, seed=s) for s in range(seeds)]
    comps = [study.run(tr, te, _configs(epochs, False), s, windows=(2.0, 10.0, 60.0))
             for s, (tr, te) in enumerate(splits)]
    table = _window_table(comps, (2.0, 10.0, 60.0),
                          f"### Simulated demo flights ({len(logs)} x {DemoConfig().duration_s:g} s), 3:2, {seeds} "
                          "seeds")
    tests = [te for _, te in splits]
    return table + "\n" + _imu_oracle(tests, (2.0, 10.0, 60.0)) + "\n" + _bound(tests, (2.0, 10.0, 60.0))


def bound(epochs: int, seeds: int) -> str:
    """The outage lower bound alone (``--only bound``): no training."""
    del epochs
    logs = demo_flights(DemoConfig())
    return _bound([te for _, te in (split_flights(logs, seed=s) for s in range(seeds))], (2.0, 10.0, 60.0))


def _bound(tests: Sequence[Sequence[FlightLog]], windows: Sequence[float]) -> str:
    """The smallest expected horizontal end error any estimator can have on these windows
    (:func:`snmnn.odometry.bound.outage_bound`: the Kalman filter of the simulator's own drag,
    gust and noise model), and that filter run on the same test windows with the truth it
    assumes given (:func:`snmnn.odometry.bound.oracle_errors`), beside its own prediction."""
    from snmnn.evaluate import WARMUP_S, tile_windows
    from snmnn.odometry.bound import oracle_errors, outage_bound

    lg0 = tests[0][0]
    params, rate = lg0.meta["params"], float(lg0.meta["rates"]["imu"])
    rows = []
    for att, label in ((False, "the true attitude"), (True, "the reported attitude")):
        cells = []
        for w in windows:
            # every test window's own warm-up: the fixes from the flight start to its anchor
            memo: dict[float, float] = {}
            per_split = []
            for te in tests:
                ms = []
                for lg in te:
                    for j0, _ in tile_windows(lg.t, w, WARMUP_S):
                        t0 = round(float(lg.t[j0] - lg.t[0]), 6)
                        if t0 not in memo:
                            memo[t0] = outage_bound(params, (w,), rate_hz=rate, warmup_s=t0,
                                                    attitude_noise=att).mean_norm[0]
                        ms.append(memo[t0])
                per_split.append(float(np.mean(ms)))
            cells.append(f"{np.mean(per_split):.3f}")
        rows.append(f"| bound, {label} (expected horizontal end error) | " + " | ".join(cells) + " |")
    got, said = [], []
    for w in windows:
        per_split, pred = [], []
        for te in tests:
            res = [r for lg in te for r in oracle_errors(lg, w, warmup_s=WARMUP_S)]
            per_split.append(float(np.mean([e for e, _ in res])))
            pred.append(float(np.mean([p for _, p in res])))
        got.append(f"{np.mean(per_split):.3f} ± {np.std(per_split):.3f}")
        said.append(f"{np.mean(pred):.3f}")
    rows.append("| the filter in 3-D along the flown test windows, given the truth (attitude, body-z specific "
                "force, drag, steady wind, gust statistics): its own expected horizontal end error (the bound "
                "there) | " + " | ".join(said) + " |")
    rows.append("| the same filter's horizontal end error on those windows | " + " | ".join(got) + " |")
    # what it depends on: the bound at the last window length with other gusts and accelerometers
    w_last = float(windows[-1])
    gusts, accs = (0.3, 0.2, 0.1, 0.0), (0.05, 0.02)
    sens = [(f"\n{w_last:g} s bound (reported attitude, {WARMUP_S:g} s / 30 s of fixes before) with other "
             "gusts and accelerometers (the simulator's: gusts "
             f"{params['wind']['gust_std'][0]:g} m/s, accelerometer {params['noise']['acc_std']:g} m/s^2):\n"),
            "| gust std (m/s) | " + " | ".join(f"acc_std {a:g}" for a in accs) + " |",
            "|---|" + "---|" * len(accs)]
    for gs in gusts:
        cells = []
        for a in accs:
            p = copy.deepcopy(params)
            p["wind"]["gust_std"] = [gs, gs, p["wind"]["gust_std"][2]]
            p["noise"]["acc_std"] = a
            b3, b30 = (outage_bound(p, (w_last,), rate_hz=rate, warmup_s=ws).mean_norm[0]
                       for ws in (WARMUP_S, 30.0))
            cells.append(f"{b3:.2f} / {b30:.2f}")
        sens.append(f"| {gs:g} | " + " | ".join(cells) + " |")
    return ("### Simulated demo flights: what any estimator can hold (snmnn.odometry.bound)\n\n"
            "Position fixes from the flight start to each window's start, then the accelerometer against "
            "the simulator's linear drag, with its gust statistics, steady wind, drag coefficient and thrust "
            "given; the same windows as the tables above.\n\n| horizontal error (m) | " + " | ".join(f"{w:g} s end" for w in windows) + " |\n"
            "|---|" + "---|" * len(windows) + "\n" + "\n".join(rows) + "\n" + "\n".join(sens) + "\n")


def _imu_oracle(tests: Sequence[Sequence[FlightLog]], windows: Sequence[float]) -> str:
    """What the simulated IMU alone holds given what no filter knows: the accelerometer's true
    bias, the true velocity and position at the outage start (the reported attitude, as the
    filter gets it). Not an estimator: a bound on what the IMU contributes."""
    from snmnn.evaluate import tile_windows
    from snmnn.frames import rotation_matrices

    cells = []
    for w in windows:
        per_split = []
        for te in tests:
            ends = []
            for lg in te:
                truth = lg.meta["truth"]
                a = (np.einsum("nij,nj->ni", rotation_matrices(lg.quat), lg.acc - truth["acc_bias"])
                     - np.array([0.0, 0.0, G]))
                for j0, j1 in tile_windows(lg.t, w):
                    p, v = lg.pos[j0].copy(), lg.vel[j0].copy()
                    for k in range(j0, j1):
                        dt = lg.t[k + 1] - lg.t[k]
                        p, v = p + v * dt + 0.5 * a[k] * dt * dt, v + a[k] * dt
                    ends.append(float(np.linalg.norm(p - lg.pos[j1])))
            per_split.append(float(np.mean(ends)))
        cells.append(f"{np.mean(per_split):.3f} ± {np.std(per_split):.3f}")
    return ("### Simulated demo flights: the IMU alone with the true bias and the true start velocity "
            "(a bound, not an estimator)\n\n"
            "| integration of the logged IMU (reported attitude, true accelerometer bias, true position and "
            "velocity at the outage start) | " + " | ".join(f"{w:g} s end (m)" for w in windows) + " |\n"
            "|---|" + "---|" * len(windows) + "\n| the same windows as above | " + " | ".join(cells) + " |\n")


_COST_SNIPPET = r"""
import json, sys, time, warnings
import numpy as np
from snmnn import _core, study
from snmnn.odometry import OdometryEstimator
from snmnn.odometry.fit import native_streams
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    logs = study.load_crazyflie()
est = OdometryEstimator()
est.fit(logs[1:], epochs=0, progress=False)
log = max(logs, key=lambda lg: len(lg.t))
s = native_streams(log)
st = est.stepper(log)
best = float("inf")
for _ in range(int(sys.argv[1])):
    core = _core.Odometry(est._core_model(), s["t"], s["acc"], s["quat"], s["rpm"], None, st._x0, st._p0)
    t0 = time.perf_counter()
    core.advance(float(s["t"][-1]))
    best = min(best, (time.perf_counter() - t0) / (len(s["t"]) - 1) * 1e6)
print(json.dumps({"us": best, "n": len(s["t"])}))
"""


def cost(reference: str | None, repeats: int = 7, inner: int = 5) -> str:
    """Per-IMU-step cost of the default filter (fitted on 18 Crazyflie flights, run over the longest,
    500 Hz, no barometer), this build against a reference build's ``python/`` directory, in
    alternating subprocesses; min and median over ``repeats`` (each the best of ``inner`` runs)."""
    import json
    import subprocess

    if not reference:
        return "### Cost\n\nno reference build given (--reference DIR or $SNMNN_REFERENCE)\n"
    here = os.path.join(HERE, "..", "python")
    runs: dict[str, list[float]] = {"new": [], "reference": []}
    n = 0
    for _ in range(repeats):
        for name, path in (("reference", reference), ("new", here)):
            env = dict(os.environ, PYTHONPATH=os.path.abspath(path), SNMNN_DATA=DATA)
            out = subprocess.run([sys.executable, "-c", _COST_SNIPPET, str(inner)], env=env, cwd="/",
                                 capture_output=True, text=True, check=True)
            res = json.loads(out.stdout.strip().splitlines()[-1])
            runs[name].append(float(res["us"]))
            n = int(res["n"])
    new, ref = np.array(runs["new"]), np.array(runs["reference"])
    return ("### Cost per IMU step (default filter, real 500 Hz Crazyflie flight, " + f"{n} samples)\n\n"
            "| figure | new (us) | reference (us) | new / reference |\n|---|---|---|---|\n"
            f"| min of {repeats} | {new.min():.3f} | {ref.min():.3f} | {new.min() / ref.min():.2f} |\n"
            f"| median of {repeats} | {np.median(new):.3f} | {np.median(ref):.3f} | "
            f"{np.median(new) / np.median(ref):.2f} |\n")


def main(argv: list[str] | None = None) -> str:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--epochs", type=int, default=30, help="epochs of the learned measurement")
    ap.add_argument("--only", default="blackbird,crazyflie,sim")
    ap.add_argument("--out", default=None)
    ap.add_argument("--reference", default=os.environ.get("SNMNN_REFERENCE"),
                    help="python/ directory of a reference build, for --only cost")
    args = ap.parse_args(argv)
    parts = []
    for part in args.only.split(","):
        t0 = time.perf_counter()
        if part == "cost":
            text = cost(args.reference)
        else:
            text = {"blackbird": blackbird, "crazyflie": crazyflie, "sim": simulated,
                    "bound": bound}[part](args.epochs, args.seeds)
        parts.append(text + f"\n({time.perf_counter() - t0:.0f} s)\n")
        sys.stdout.write(parts[-1] + "\n")
        sys.stdout.flush()
    text = "\n".join(parts)
    if args.out:
        with open(args.out, "w", encoding="utf-8") as fh:
            fh.write(text)
    return text


if __name__ == "__main__":
    main()
