"""Open-loop estimator replays run side by side (part of :mod:`snmnn.fusion`).

:func:`snmnn.evaluate.compare` replays every estimator over every outage
window of a flight (and over the whole flight). With the estimator run open
loop (its fix is its own dead reckoning, which does not depend on the
filter) and the default fused mode (no fix latency, no innovation gates, a
position-only update of the estimator's fix, a position reset when the fix
changes source), every such replay is the same sequence of operations: a
prediction per sample, the reset to the estimator's first fix, then a
position-only update per sample and a barometer update. Replays with the
same number of samples on the same clock are therefore run together, as
stacks of states and covariances: each numpy call then does the work of
every replay of the stack, where the one-replay loop pays Python's and
numpy's per-call cost for each.

The arithmetic is the lean filter's (:class:`snmnn.fusion.FusionFilter`
with ``lean=True``: filterpy's operations in filterpy's order), operation
for operation: numpy's stacked ``matmul`` calls the same BLAS kernel per
matrix as ``dot`` does for one, the stacked solve the same LAPACK kernel, and
the elementwise steps are the same IEEE operations, so every replay gives
the bits it gives alone (tested against the one-replay loop).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from snmnn.fusion import FusionResult, ReplayInputs, _Checkpoint

Array = NDArray[np.float64]


@dataclass
class Plan:
    """One replay to run in a stack: its inputs, span and the estimator's fixes.

    Attributes:
        inp: the prepared inputs. k_begin, k_end: the samples k_begin..k_end-1
        run. net_from: the first sample with an estimator fix (every later one
        has one). net_z: (k_end - net_from, 3) those fixes, local metres (set
        by the caller once the plan is known to run).
        x, P: the state and covariance before sample k_begin.
    """

    inp: ReplayInputs
    k_begin: int
    k_end: int
    net_from: int
    net_z: Array
    x: Array
    P: Array


def plan(inp: ReplayInputs, start: _Checkpoint | None, k_end: int, net_from: int, net_to: int,
         gps_at: NDArray[np.bool_], p0: Array) -> Plan | None:
    """A :class:`Plan` for this replay, or None when it is not one the stacks run.

    Runs that qualify: no fix latency, no gates, the estimator's fix
    position-only with a reset on a change of source, and every sample after
    the first one run (from sample 1 of the flight, or every sample of a
    window started from a GPS-fused checkpoint with nothing pending) fused
    with the estimator's fix and no GPS fix.
    """
    noise = inp.noise
    if (inp.fix_latency_s != 0.0 or noise.fix_gate is not None or noise.baro_gate is not None
            or not noise.net_fix_position_only or not noise.source_reset or inp.closed_loop):
        return None
    if start is None:
        k_begin, x, P = 0, inp.x0, p0
        if net_from != 1:
            return None
    else:
        if start.pending or start.aiding == "net" or net_from != start.k:
            return None
        k_begin, x, P = start.k, start.x, start.P
    if net_to != k_end or k_end - net_from < 1 or gps_at[k_begin:k_end].any():
        return None
    return Plan(inp, k_begin, k_end, net_from, np.empty((0, 3)), x, P)


def _same_clock(a: ReplayInputs, b: ReplayInputs) -> bool:
    if a is b:
        return True
    if (a.baro is None) != (b.baro is None) or a.t.shape != b.t.shape:
        return False
    return (np.array_equal(a.t, b.t) and np.array_equal(a.rot, b.rot)
            and np.array_equal(a.accel, b.accel)
            and (a.baro is None or np.array_equal(a.baro, b.baro))
            and a.noise.baro == b.noise.baro and a.noise.acc_noise == b.noise.acc_noise
            and a.noise.acc_bias_rw == b.noise.acc_bias_rw
            and a.noise.baro_drift == b.noise.baro_drift)


def run(plans: Sequence[Plan]) -> list[FusionResult]:
    """Every plan's result, in order; plans with the same span length on the same clock
    and process model run as one stack."""
    groups: list[tuple[Plan, list[int]]] = []
    for i, p in enumerate(plans):
        n, first = p.k_end - p.k_begin, p.k_begin == 0
        for head, members in groups:
            if (head.k_end - head.k_begin == n and (head.k_begin == 0) == first
                    and _same_clock(head.inp, p.inp)):
                members.append(i)
                break
        else:
            groups.append((p, [i]))
    out: list[FusionResult | None] = [None] * len(plans)
    for _, members in groups:
        for i, res in zip(members, _run_stack([plans[i] for i in members]), strict=True):
            out[i] = res
    return [r for r in out if r is not None]


def _run_stack(plans: Sequence[Plan]) -> list[FusionResult]:
    """Runs plans of one span length on one clock side by side (module docstring)."""
    from snmnn.fusion import FusionResult, _process_matrices, _solve

    head = plans[0].inp
    w = len(plans)
    n = plans[0].k_end - plans[0].k_begin
    t, rot, accel, baro = head.t, head.rot, head.accel, head.baro
    kb = np.array([p.k_begin for p in plans])
    noise0 = head.noise
    qa, qb, qc = noise0.acc_noise**2, noise0.acc_bias_rw**2, noise0.baro_drift**2
    r_baro = noise0.baro**2
    h0 = np.array([p.inp.noise.net_fix_h for p in plans])
    hr = np.array([p.inp.noise.net_fix_h_rate for p in plans])
    v0 = np.array([p.inp.noise.net_fix_v for p in plans])
    vr = np.array([p.inp.noise.net_fix_v_rate for p in plans])
    t_anchor = t[np.array([p.net_from for p in plans]) - 1]
    z_all = np.stack([p.net_z for p in plans])  # (w, samples with a fix, 3)

    x = np.stack([np.array(p.x, dtype=np.float64) for p in plans])
    P = np.stack([np.array(p.P, dtype=np.float64) for p in plans])
    state = np.empty((w, n, 10))
    cov = np.empty((w, n, 10))
    fused = np.zeros((w, n), dtype=bool)
    eye3, eye10 = np.eye(3), np.eye(10)
    F = np.broadcast_to(eye10, (w, 10, 10)).copy()
    R = np.zeros((w, 3, 3))
    by_dt: dict[float, tuple[Array, Array]] = {}
    first = kb[0] == 0  # whole-flight replays: sample 0 has no prediction and no fix
    for i in range(n):
        ks = kb + i
        if not (first and i == 0):
            # prediction (FusionFilter.predict, lean)
            dt = t[ks] - t[ks - 1]
            rk = rot[ks - 1]
            F[:, 0:3, 3:6] = eye3 * dt[:, None, None]
            F[:, 0:3, 6:9] = rk * (-0.5 * dt * dt)[:, None, None]
            F[:, 3:6, 6:9] = rk * (-dt)[:, None, None]
            bq = []
            for d in dt.tolist():
                m = by_dt.get(d)
                if m is None:
                    m = by_dt[d] = _process_matrices(d, qa, qb, qc)
                bq.append(m)
            B = np.stack([m[0] for m in bq])
            Q = np.stack([m[1] for m in bq])
            x = (np.matmul(F, x[:, :, None])[:, :, 0]
                 + np.matmul(B, accel[ks - 1][:, :, None])[:, :, 0])
            P = np.matmul(np.matmul(F, P), np.swapaxes(F, 1, 2)) + Q
            # the estimator's fix (FusionFilter.net_noise, update)
            tau = np.maximum(0.0, t[ks - 1] - t_anchor)
            hh = h0 + hr * tau
            vv = v0 + vr * tau
            R[:, 0, 0] = R[:, 1, 1] = hh * hh
            R[:, 2, 2] = vv * vv
            z = z_all[:, i - 1 if first else i]
            if i == (1 if first else 0):
                # a new aiding source: the position restarts from its fix (lag 0)
                x = x.copy()
                x[:, :3] = z + 0.0 * x[:, 3:6]
                P = P.copy()
                P[:, :3, :] = 0.0
                P[:, :, :3] = 0.0
                P[:, :3, :3] = R
            else:
                # position-only update, no lag (FusionFilter._position_update)
                gain = np.swapaxes(_solve(P[:, :3, :3] + R, np.swapaxes(P[:, :, :3], 1, 2)), 1, 2)
                gain[:, 3:] = 0.0
                x = x + np.matmul(gain, (z - x[:, :3])[:, :, None])[:, :, 0]
                i_kh = np.broadcast_to(eye10, (w, 10, 10)).copy()
                i_kh[:, :, :3] -= gain
                P = (np.matmul(np.matmul(i_kh, P), np.swapaxes(i_kh, 1, 2))
                     + np.matmul(np.matmul(gain, R), np.swapaxes(gain, 1, 2)))
            fused[:, i] = True
        if baro is not None:
            # barometer (FusionFilter._baro_update)
            pht = P[:, :, 2] + P[:, :, 9]
            s = (pht[:, 2] + pht[:, 9]) + r_baro
            gain_b = pht * np.divide(1.0, s)[:, None]
            y = baro[ks] - (x[:, 2] + x[:, 9])
            x = x + gain_b * y[:, None]
            i_kh = np.broadcast_to(eye10, (w, 10, 10)).copy()
            i_kh[:, :, 2] -= gain_b
            i_kh[:, :, 9] -= gain_b
            kr = gain_b * r_baro
            P = (np.matmul(np.matmul(i_kh, P), np.swapaxes(i_kh, 1, 2))
                 + kr[:, :, None] * gain_b[:, None, :])
        state[:, i] = x
        cov[:, i] = np.diagonal(P, axis1=1, axis2=2)

    results = []
    for j, p in enumerate(plans):
        inp = p.inp
        pos = state[j, :, :3]
        if not np.all(np.isfinite(pos)):
            raise FloatingPointError("the EKF diverged (non-finite state)")
        sl = slice(p.k_begin, p.k_end)
        streams = inp.streams + (("fix",) if fused[j].any() else ())
        results.append(FusionResult(
            t=np.array(inp.t[sl], dtype=np.float64),
            pos=pos.copy(),
            vel=state[j, :, 3:6].copy(),
            bias=state[j, :, 6:9].copy(),
            cov=cov[j, :, :9].copy(),
            baro_offset=np.column_stack([state[j, :, 9], np.sqrt(cov[j, :, 9])]),
            truth=np.array(inp.truth[sl], dtype=np.float64),
            source=inp.source_name,
            outage=inp.outage,
            projection=inp.projection,
            origin=inp.origin,
            noise=inp.noise,
            streams_used=streams,
            warnings=inp.warnings,
            fix_fused=fused[j].copy(),
            fix_rejected=np.zeros(n, dtype=bool),
        ))
    return results
