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

Run: ``.venv/bin/python benches/bench_live.py [--duration 60] [--rate 50] [--hidden 100]``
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

import numpy as np


def _cpu_s(pid: int) -> float:
    """utime + stime of a process, seconds (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main(argv: list[str] | None = None) -> int:
    """Runs the benchmark and prints its numbers; returns 0."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="replayed flight, s")
    ap.add_argument("--rate", type=float, default=50.0, help="telemetry, network and fix rate, Hz")
    ap.add_argument("--hidden", type=int, default=100, help="hidden width of the network")
    args = ap.parse_args(argv)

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
    return 0


if __name__ == "__main__":
    sys.exit(main())
