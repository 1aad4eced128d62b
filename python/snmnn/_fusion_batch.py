"""Open-loop estimator replays run side by side (part of :mod:`snmnn.fusion`).

:func:`snmnn.evaluate.compare` replays every estimator over every outage
window of a flight (and over the whole flight). With the estimator run open
loop (its fix is its own dead reckoning, which does not depend on the
filter) and the default fused mode (no fix latency, no innovation gates, a
position-only update of the estimator's fix, a position reset when the fix
changes source), every such replay is the same sequence of operations: a
prediction per sample, the reset to the estimator's first fix, then a
position-only update per sample and a barometer update. The replays on one
clock therefore run together, as a stack of states and covariances, longest
first, the stack shrinking to its first rows as the shorter ones end: each
numpy call then does the work of every replay still running, where the
one-replay loop pays Python's and numpy's per-call cost for each.

The arithmetic is the lean filter's (:class:`snmnn.fusion.FusionFilter`
with ``lean=True``: filterpy's operations in filterpy's order), operation
for operation: numpy's stacked ``matmul`` calls the BLAS kernel once per
matrix as ``dot`` does for one matrix, the stacked solve the same LAPACK
kernel, and the elementwise steps are the same IEEE operations, so every
replay gives the bits it gives alone (tested against the one-replay loop,
and the tables of ``compare`` against the build before this module).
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
            and (a.baro is None or (b.baro is not None and np.array_equal(a.baro, b.baro)))
            and a.noise.baro == b.noise.baro and a.noise.acc_noise == b.noise.acc_noise
            and a.noise.acc_bias_rw == b.noise.acc_bias_rw
            and a.noise.baro_drift == b.noise.baro_drift)


def run(plans: Sequence[Plan]) -> list[FusionResult]:
    """Every plan's result, in order; plans on the same clock and process model run as
    one stack (longest first, the stack shrinking as the shorter ones end)."""
    groups: list[tuple[Plan, list[int]]] = []
    for i, p in enumerate(plans):
        for head, members in groups:
            if _same_clock(head.inp, p.inp):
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
    """Runs plans on one clock side by side (module docstring).

    A whole-flight plan's sample 0 (the barometer alone) is run first; after
    it every plan is the same sequence per sample (prediction, the estimator's
    fix: a reset at the first, then position-only updates, the barometer), so
    plans sorted by their number of such samples run as one stack whose
    active part is a prefix that shrinks as plans end.
    """
    from snmnn.fusion import FusionResult, _process_matrices, _solve

    head = plans[0].inp
    t, rot, accel, baro = head.t, head.rot, head.accel, head.baro
    noise0 = head.noise
    qa, qb, qc = noise0.acc_noise**2, noise0.acc_bias_rw**2, noise0.baro_drift**2
    r_baro = noise0.baro**2
    # the stack's order: most samples after sample 0 first
    first = [p.k_begin == 0 for p in plans]
    begin = np.array([p.k_begin + f for p, f in zip(plans, first, strict=True)])  # first predicted
    steps = np.array([p.k_end for p in plans]) - begin
    order = np.argsort(-steps, kind="stable")
    w = len(plans)
    n_max = int(steps.max())
    sp = [plans[j] for j in order]
    kb = begin[order]
    st = steps[order]
    active = [int(np.count_nonzero(st > i)) for i in range(n_max)]
    h0 = np.array([p.inp.noise.net_fix_h for p in sp])
    hr = np.array([p.inp.noise.net_fix_h_rate for p in sp])
    v0 = np.array([p.inp.noise.net_fix_v for p in sp])
    vr = np.array([p.inp.noise.net_fix_v_rate for p in sp])
    t_anchor = t[np.array([p.net_from for p in sp]) - 1]

    x = np.stack([np.array(p.x, dtype=np.float64) for p in sp])
    P = np.stack([np.array(p.P, dtype=np.float64) for p in sp])
    # rows 1.. of a plan: its predicted samples; row 0: a whole flight's sample 0
    states = np.empty((w, n_max + 1, 10))
    covs = np.empty((w, n_max + 1, 10))
    offset = np.array([int(first[j]) for j in order])  # the row of sample k_begin
    z_all = np.zeros((w, n_max, 3))
    for j, p in enumerate(sp):
        z_all[j, : p.net_z.shape[0]] = p.net_z
    eye3 = np.eye(3)
    eye_stack = np.broadcast_to(np.eye(10), (w, 10, 10)).copy()
    F = eye_stack.copy()
    R = np.zeros((w, 3, 3))

    def baro_update(x: Array, P: Array, ks: NDArray[np.intp]) -> tuple[Array, Array]:
        # FusionFilter._baro_update
        assert baro is not None
        a = x.shape[0]
        pht = P[:, :, 2] + P[:, :, 9]
        s = (pht[:, 2] + pht[:, 9]) + r_baro
        gain = pht * np.divide(1.0, s)[:, None]
        y = baro[ks] - (x[:, 2] + x[:, 9])
        x = x + gain * y[:, None]
        i_kh = eye_stack[:a].copy()
        i_kh[:, :, 2] -= gain
        i_kh[:, :, 9] -= gain
        kr = gain * r_baro
        P = (np.matmul(np.matmul(i_kh, P), np.swapaxes(i_kh, 1, 2))
             + kr[:, :, None] * gain[:, None, :])
        return x, P

    # sample 0 of the whole-flight plans: no prediction, no fix, the barometer
    zero = np.flatnonzero([first[j] for j in order])
    if zero.size:
        x0, p0 = x[zero], P[zero]
        if baro is not None:
            x0, p0 = baro_update(x0, p0, np.zeros(zero.size, dtype=np.intp))
        x[zero], P[zero] = x0, p0
        states[zero, 0] = x0
        covs[zero, 0] = np.diagonal(p0, axis1=1, axis2=2)

    # the process matrices of every step length met, built once each
    dts = t[1:] - t[:-1]
    uniq, inv = np.unique(dts, return_inverse=True)
    bq = [_process_matrices(d, qa, qb, qc) for d in uniq.tolist()]
    b_u = np.stack([m[0] for m in bq])
    q_u = np.stack([m[1] for m in bq])
    # every sample's scalars at once, (plans, samples), elementwise as the loop has them
    # (the samples past a plan's end are clipped and never read)
    kk = np.minimum(kb[:, None] + np.arange(n_max), t.shape[0] - 1)
    dt_all = dts[kk - 1]
    f_pb = -0.5 * dt_all * dt_all
    f_vb = -dt_all
    which_all = inv[kk - 1]
    tau = np.maximum(0.0, t[kk - 1] - t_anchor[:, None])
    hh = h0[:, None] + hr[:, None] * tau
    vv = v0[:, None] + vr[:, None] * tau
    r_h, r_v = hh * hh, vv * vv
    for i in range(n_max):
        a = active[i]
        if a < x.shape[0]:
            x, P = x[:a], P[:a]
        ks = kk[:a, i]
        # prediction (FusionFilter.predict, lean)
        rk = rot[ks - 1]
        Fa = F[:a]
        Fa[:, 0:3, 3:6] = eye3 * dt_all[:a, i, None, None]
        Fa[:, 0:3, 6:9] = rk * f_pb[:a, i, None, None]
        Fa[:, 3:6, 6:9] = rk * f_vb[:a, i, None, None]
        which = which_all[:a, i]
        x = (np.matmul(Fa, x[:, :, None])[:, :, 0]
             + np.matmul(b_u[which], accel[ks - 1][:, :, None])[:, :, 0])
        P = np.matmul(np.matmul(Fa, P), np.swapaxes(Fa, 1, 2)) + q_u[which]
        # the estimator's fix (FusionFilter.net_noise, update)
        Ra = R[:a]
        Ra[:, 0, 0] = Ra[:, 1, 1] = r_h[:a, i]
        Ra[:, 2, 2] = r_v[:a, i]
        z = z_all[:a, i]
        if i == 0:
            # a new aiding source: the position restarts from its fix (lag 0)
            x = x.copy()
            x[:, :3] = z + 0.0 * x[:, 3:6]
            P = P.copy()
            P[:, :3, :] = 0.0
            P[:, :, :3] = 0.0
            P[:, :3, :3] = Ra
        else:
            # position-only update, no lag (FusionFilter._position_update)
            gain = np.swapaxes(_solve(P[:, :3, :3] + Ra, np.swapaxes(P[:, :, :3], 1, 2)), 1, 2)
            gain[:, 3:] = 0.0
            x = x + np.matmul(gain, (z - x[:, :3])[:, :, None])[:, :, 0]
            i_kh = eye_stack[:a].copy()
            i_kh[:, :, :3] -= gain
            P = (np.matmul(np.matmul(i_kh, P), np.swapaxes(i_kh, 1, 2))
                 + np.matmul(np.matmul(gain, Ra), np.swapaxes(gain, 1, 2)))
        if baro is not None:
            x, P = baro_update(x, P, ks)
        states[:a, i + 1] = x
        covs[:a, i + 1] = np.diagonal(P, axis1=1, axis2=2)

    results: list[FusionResult | None] = [None] * w
    for r, j in enumerate(order.tolist()):
        p = sp[r]
        inp = p.inp
        rows = slice(1 - offset[r], 1 + int(st[r]))
        state, cov = states[r, rows], covs[r, rows]
        if not np.all(np.isfinite(state[:, :3])):
            raise FloatingPointError("the EKF diverged (non-finite state)")
        n = state.shape[0]
        fused = np.ones(n, dtype=bool)
        fused[: offset[r]] = False
        sl = slice(p.k_begin, p.k_end)
        results[j] = FusionResult(
            t=np.array(inp.t[sl], dtype=np.float64),
            pos=state[:, :3].copy(),
            vel=state[:, 3:6].copy(),
            bias=state[:, 6:9].copy(),
            cov=cov[:, :9].copy(),
            baro_offset=np.column_stack([state[:, 9], np.sqrt(cov[:, 9])]),
            truth=np.array(inp.truth[sl], dtype=np.float64),
            source=inp.source_name,
            outage=inp.outage,
            projection=inp.projection,
            origin=inp.origin,
            noise=inp.noise,
            streams_used=inp.streams + ("fix",),
            warnings=inp.warnings,
            fix_fused=fused,
            fix_rejected=np.zeros(n, dtype=bool),
        )
    return [r for r in results if r is not None]
