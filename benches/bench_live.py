"""Latency and CPU of ``snmnn live`` on a flight replayed in real time over loopback UDP.

The ``snmnn live`` command runs as its own process (as on a companion
computer); this script is the autopilot: it replays a simulated flight's
telemetry log at its recorded rate (every stream at ``--rate`` Hz:
ESC_TELEMETRY_1_TO_4, ATTITUDE_QUATERNION, LOCAL_POSITION_NED, HIGHRES_IMU,
SCALED_PRESSURE, GPS_RAW_INT, GLOBAL_POSITION_INT) and receives the
GPS_INPUT fixes.

* Latency: from sending a sample's ATTITUDE_QUATERNION (the last input
  message a sample waits for) to receiving the GPS_INPUT whose time_usec is
  that sample's time. Both ends' clocks are this machine's monotonic clock.
* CPU: the live process's user + system CPU time (from /proc) over the
  replay, divided by the replay's wall time (1.0 = one core).

Then (``--odometry`` alone) the odometry filter's stream, the live loop's
estimator for ``OdometryEstimator``: microseconds per ``push`` over every
sample of a real Crazyflie flight (the shared data, ``$SNMNN_DATA``) on the
estimator's 50 Hz clock, against the stream it replaced (two
``_core.Odometry`` filters built per push, kept below as the reference),
the same samples in the same run, their outputs checked equal.

Run: ``.venv/bin/python benches/bench_live.py [--duration 60] [--rate 50] [--hidden 100] [--odometry]``
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from snmnn.logs import FlightLog
    from snmnn.odometry import OdometryEstimator


def _cpu_s(pid: int) -> float:
    """utime + stime of a process, seconds (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class _TwoFilterStream:
    """The odometry stream before ``_core.OdometryStep`` (the reference): per push, one
    two-sample ``_core.Odometry`` to propagate and another to fuse the sample on a copy."""

    def __init__(self, est: OdometryEstimator) -> None:
        self._est = est
        self._model = est._core_model()
        self._fix_std = est.fix_std
        self._prev: tuple[float, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._x: np.ndarray | None = None
        self._p: np.ndarray | None = None
        self._last: np.ndarray | None = None

    def push(self, t: float, quat: Any, rpm: Any, prev_pos: Any, trusted: bool, vel: Any = None,
             acc: Any = None) -> np.ndarray | None:
        from snmnn import _core

        sample = (float(t), np.asarray(acc, dtype=np.float64).reshape(3),
                  np.asarray(quat, dtype=np.float64).reshape(4), np.asarray(rpm, dtype=np.float64).reshape(4))
        prev, self._prev = self._prev, sample
        if prev is None:
            return None
        if self._x is None or self._p is None:
            v0 = np.zeros(3) if vel is None else np.asarray(vel, dtype=np.float64).reshape(3)
            self._x, self._p = self._est._initial_state(np.asarray(prev_pos, dtype=np.float64), v0, False)
            self._last = np.asarray(prev_pos, dtype=np.float64).copy()
        far = sample[0] + 1.0
        chunk = _core.Odometry(self._model, np.array([prev[0], far]), np.stack([prev[1], sample[1]]),
                               np.stack([prev[2], sample[2]]), np.stack([prev[3], sample[3]]), None,
                               self._x, self._p)
        if trusted and prev_pos is not None and (self._last is None or not np.array_equal(prev_pos, self._last)):
            chunk.fuse_position(np.asarray(prev_pos, dtype=np.float64), self._fix_std)
        chunk.advance(sample[0])
        x, p = chunk.state()
        self._x, self._p = np.asarray(x), np.asarray(p)
        probe = _core.Odometry(self._model, np.array([sample[0], far]), np.stack([sample[1], sample[1]]),
                               np.stack([sample[2], sample[2]]), np.stack([sample[3], sample[3]]), None,
                               self._x, self._p)
        out = np.asarray(probe.state()[0])[0:3].copy()
        self._last = out.copy()
        return out


def _push_all(stream: Any, log: FlightLog, outage_k: int) -> tuple[np.ndarray, float]:
    """Every sample of ``log`` pushed (trusted positions up to ``outage_k``, then the stream's own);
    (outputs, seconds)."""
    t, q, w, a, pos = log.t, log.quat, log.rpm, log.acc, log.pos
    assert a is not None
    out = np.zeros((len(t), 3))
    own = pos[0]
    t0 = time.perf_counter()
    stream.push(t[0], q[0], w[0], None, False, acc=a[0])
    for k in range(1, len(t)):
        trusted = k <= outage_k
        own = stream.push(t[k], q[k], w[k], pos[k - 1] if trusted else own, trusted, acc=a[k])
        out[k] = own
    return out, time.perf_counter() - t0


def odometry_push_cost(repeats: int = 7) -> None:
    """Prints µs per push of the odometry stream and of the reference, same samples, same run."""
    import warnings

    from snmnn import study
    from snmnn.odometry import OdometryEstimator

    try:
        logs = study.load_crazyflie()
    except FileNotFoundError as exc:
        print(f"odometry stream: skipped ({exc})")
        return
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        est = OdometryEstimator(baro=False)  # the Crazyflie logs have no barometer
        est.fit(logs[2:], progress=False)
    log = logs[1].resample(est.rate_hz)  # the longest of the first two (51 s)
    n = len(log) - 1
    k_out = n // 2
    new_t, old_t = [], []
    ref = None
    for _ in range(repeats):  # alternating, so both see the same machine load
        out_new, dt_new = _push_all(est.stream(), log, k_out)
        out_old, dt_old = _push_all(_TwoFilterStream(est), log, k_out)
        new_t.append(dt_new / n * 1e6)
        old_t.append(dt_old / n * 1e6)
        ref = (out_new, out_old)
    assert ref is not None
    same = np.array_equal(ref[0], ref[1])
    print(f"odometry stream, {n} pushes of a real Crazyflie flight at {est.rate_hz:g} Hz "
          f"({k_out} trusted, then dead reckoning), min / median of {repeats}:")
    print(f"  OdometryStep       {min(new_t):.2f} / {np.median(new_t):.2f} µs per push")
    print(f"  two filters/push   {min(old_t):.2f} / {np.median(old_t):.2f} µs per push (reference)")
    print(f"  ratio              {min(old_t) / min(new_t):.2f}x (min), outputs equal: {same}")


def main(argv: list[str] | None = None) -> int:
    """Runs the benchmark and prints its numbers; returns 0."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="replayed flight, s")
    ap.add_argument("--rate", type=float, default=50.0, help="telemetry, network and fix rate, Hz")
    ap.add_argument("--hidden", type=int, default=100, help="hidden width of the network")
    ap.add_argument("--odometry", action="store_true",
                    help="only the odometry stream's cost per push")
    args = ap.parse_args([] if argv is None else argv)  # bench.py calls main()
    if args.odometry:
        odometry_push_cost()
        return 0

    from pymavlink import mavutil
    from pymavlink.dialects.v20 import ardupilotmega as dialect
    from snmnn.estimator import Estimator
    from snmnn.logs import write_tlog
    from snmnn.sim import simulate

    tmp = Path(tempfile.mkdtemp(prefix="bench_live_"))
    est = Estimator(gamma=1.0, hidden=[args.hidden], rate_hz=args.rate)
    est.fit([simulate("random", 60.0, seed=1, rate_hz=args.rate)], epochs=2, progress=False)
    model = tmp / "model.snmnn"
    est.save(model)
    flight = simulate("figure8", args.duration, seed=2, rate_hz=args.rate)
    tlog = tmp / "flight.tlog"
    write_tlog(flight, tlog)
    m = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    frames = []
    while (msg := m.recv_match()) is not None:
        if msg.get_type() != "BAD_DATA":
            frames.append((msg._timestamp, msg.get_type(), getattr(msg, "time_boot_ms", None),
                           msg.get_msgbuf()))
    m.close()

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cmd = [sys.executable, "-m", "snmnn.cli", "live", "--model", str(model), "--connect",
           f"udpin:127.0.0.1:{port}", "--omega-max", repr(flight.omega_max),
           "--send-rate", f"{args.rate:g}", "--status-every", "10", "--log-level", "warning"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(3.0)  # imports and model loading

    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.settimeout(0.05)
    sent_att: dict[int, float] = {}
    recv: list[tuple[int, float]] = []
    done = threading.Event()

    def receive() -> None:
        parser = dialect.MAVLink(None)
        while not done.is_set():
            try:
                data = peer.recv(65536)
            except (TimeoutError, OSError):
                continue
            now = time.monotonic()
            for msg in parser.parse_buffer(data) or []:
                if msg.get_type() == "GPS_INPUT":
                    recv.append((int(msg.time_usec), now))

    rx = threading.Thread(target=receive, daemon=True)
    rx.start()
    t_first = frames[0][0]
    wall0 = time.monotonic()
    cpu0 = _cpu_s(proc.pid)
    for t_rec, kind, boot_ms, buf in frames:
        target = wall0 + (t_rec - t_first)
        delay = target - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        peer.sendto(buf, ("127.0.0.1", port))
        if kind == "ATTITUDE_QUATERNION":
            sent_att[int(boot_ms) * 1000] = time.monotonic()
    wall1 = time.monotonic()
    cpu1 = _cpu_s(proc.pid)
    time.sleep(0.5)
    done.set()
    rx.join(2.0)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=20)
    peer.close()

    lat = np.array([t - sent_att[u] for u, t in recv if u in sent_att]) * 1e3
    n_samples = int(args.duration * args.rate)
    print(f"snmnn live, loopback UDP, hidden {args.hidden}, {args.rate:g} Hz telemetry / network / "
          f"fixes, {args.duration:g} s flight replayed in real time")
    print(f"  fixes received   {len(recv)} of {n_samples} samples; exit code {proc.returncode}")
    if lat.size:
        print(f"  latency          median {np.median(lat):.2f} ms, p99 {np.quantile(lat, 0.99):.2f} ms, "
              f"max {lat.max():.2f} ms (ATTITUDE_QUATERNION sent -> GPS_INPUT received)")
    print(f"  CPU              {100 * (cpu1 - cpu0) / (wall1 - wall0):.1f} % of one core "
          f"({cpu1 - cpu0:.2f} s CPU over {wall1 - wall0:.1f} s)")
    print(f"  machine          {os.cpu_count()} cores (shared), Python {sys.version.split()[0]}")
    print("  " + out.strip().splitlines()[-1] if out.strip() else "  (no output)")
    if proc.returncode != 0:
        print(err, file=sys.stderr)
    odometry_push_cost()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
