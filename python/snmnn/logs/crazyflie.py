"""Crazyflie uSD-deck event logs (format versions 1 and 2).

File layout (little-endian, see ``shared/data/crazyflie/README.md``)::

    u8  magic 0xBC
    u16 version (1: u32 millisecond timestamps, 2: u64 microsecond timestamps)
    u16 number of event types
    per event type: u16 id, NUL-terminated name, u16 number of variables,
                    that many NUL-terminated "name(T)" strings, T a struct code
    records to the end of the file minus 4 bytes:
                    u16 event id, timestamp, the values packed in the event's format
    u32 CRC32 (zlib) of every byte before it

Decoding is vectorised: a record's length follows from its event id, so the
record boundaries are the orbit of the header's end under ``next(p) = p +
len(id at p)``. The orbit is found by pointer doubling (``log2(256)`` numpy
gathers over the byte positions that hold a declared event id, a Python loop
over one anchor per 256 records, then 255 gathers over the anchors), after which every event type is decoded at once
with a packed numpy structured dtype. A 2.5 MB log (28,000 records) decodes in
a few tens of milliseconds.

Units on the way in (``usd-config.txt``): ``gyro.*`` deg/s, ``acc.*`` g,
``rpm.m*`` rev/min (RPM deck), ``locSrv.*`` m (motion capture),
``stateEstimate.*`` m, m/s and a unit quaternion, all in the mocap frame (z
up, treated as ENU; the body frame is the Crazyflie's FLU).
"""

from __future__ import annotations

import os
import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from snmnn.logs.clock import from_zero
from snmnn.logs.errors import loader, notice
from snmnn.logs.flightlog import FlightLog, LogError, interp_linear

__all__ = [
    "CF_MAGIC",
    "OMEGA_MAX_BRUSHED",
    "CrazyflieEvents",
    "read_crazyflie",
    "read_events",
    "sniff_crazyflie",
]

CF_MAGIC = 0xBC
#: Standard gravity (m/s^2): the Crazyflie's accelerometer reports in g.
G0 = 9.80665
#: Default ``omega_max`` (rev/min) for the Crazyflie 2.1 brushed 7x16 mm
#: coreless motors: their loaded full-throttle speed, estimated from the 19
#: flights of shared/data. Hover sits near 19,800 rev/min at PWM ~46,000 of
#: 65,535 (70 %); the highest reading is 23,310 rev/min at PWM 61,385 (94 %);
#: a quadratic least-squares fit of rpm against PWM reaches ~23,500 rev/min
#: at full PWM. 24,000 rounds that up, so every measured speed normalises into
#: [0, 0.98] and hover to ~0.82 (a nominal no-load figure would compress the
#: range the network sees for no gain).
OMEGA_MAX_BRUSHED = 24000.0
#: A motor reading below this (rev/min) while commanded above DROPOUT_PWM is
#: an RPM-deck dropout.
DROPOUT_RPM = 5000.0
#: PWM command (0..65535) above which a spinning motor must read >> DROPOUT_RPM.
DROPOUT_PWM = 20000.0
#: A channel whose median reading is below this fraction of the median of the
#: other three (all driven) is a faulty sensor: in shared/data, motor 1 of
#: jana20-33 reads 0 or about half the others' speed (~9,800 against ~20,000
#: rev/min) throughout; healthy channels stay above 0.85 of the others.
FAULT_RATIO = 0.75

_STRUCT_TO_NUMPY = {
    "b": "i1", "B": "u1", "h": "<i2", "H": "<u2", "i": "<i4", "I": "<u4",
    "l": "<i4", "L": "<u4", "q": "<i8", "Q": "<u8", "f": "<f4", "d": "<f8",
    "e": "<f2", "c": "S1", "?": "u1",
}
_MAX_EVENT_TYPES = 1024
_MAX_VARIABLES = 1024
_JUMP = 256  # records per doubling anchor (a power of two)


@dataclass
class CrazyflieEvents:
    """A decoded event log: one structured array per event type.

    Attributes:
        version: file format version (1 or 2).
        events: event name -> structured array with a ``timestamp`` field
            (seconds, float64) and one field per variable (its logged dtype).
        ids: event name -> numeric event id.
        n_records: number of records in the file.
    """

    version: int
    events: dict[str, np.ndarray]
    ids: dict[str, int]
    n_records: int


def sniff_crazyflie(head: bytes) -> bool:
    """True if ``head`` (the first bytes of a file) looks like a uSD event log.

    Checks the magic byte, a known version and a plausible header: a sane number
    of event types and a first event name of printable characters.
    """
    if len(head) < 8 or head[0] != CF_MAGIC:
        return False
    version = int.from_bytes(head[1:3], "little")
    n_types = int.from_bytes(head[3:5], "little")
    if version not in (1, 2) or not 0 < n_types <= _MAX_EVENT_TYPES:
        return False
    name = head[7:].split(b"\0", 1)[0]
    return bool(name) and all(32 <= c < 127 for c in name[:64])


class _Reader:
    """Bounds-checked header reader that raises LogError naming the file."""

    def __init__(self, data: bytes, where: str) -> None:
        self.data = data
        self.pos = 0
        self.where = where

    def u16(self, what: str) -> int:
        if self.pos + 2 > len(self.data):
            raise LogError(f"{self.where}: header truncated while reading {what} at byte {self.pos}")
        value = int.from_bytes(self.data[self.pos:self.pos + 2], "little")
        self.pos += 2
        return value

    def cstr(self, what: str) -> str:
        end = self.data.find(b"\0", self.pos)
        if end < 0:
            raise LogError(f"{self.where}: header truncated in {what} at byte {self.pos}")
        raw = self.data[self.pos:end]
        self.pos = end + 1
        try:
            return raw.decode("ascii")
        except UnicodeDecodeError:
            raise LogError(f"{self.where}: {what} at byte {self.pos} is not ASCII") from None


def _parse_header(data: bytes, where: str) -> tuple[int, int, dict[int, tuple[str, np.dtype]]]:
    if len(data) < 9 or data[0] != CF_MAGIC:
        raise LogError(f"{where}: not a Crazyflie uSD event log (magic byte 0xBC missing)")
    rd = _Reader(data, where)
    rd.pos = 1
    version = rd.u16("version")
    if version not in (1, 2):
        raise LogError(f"{where}: unsupported uSD log version {version} (expected 1 or 2)")
    ts_dtype = "<u4" if version == 1 else "<u8"
    n_types = rd.u16("number of event types")
    if not 0 < n_types <= _MAX_EVENT_TYPES:
        raise LogError(f"{where}: implausible number of event types {n_types}")
    types: dict[int, tuple[str, np.dtype]] = {}
    for _ in range(n_types):
        eid = rd.u16("event id")
        name = rd.cstr("event name")
        n_vars = rd.u16(f"variable count of event {name!r}")
        if n_vars > _MAX_VARIABLES:
            raise LogError(f"{where}: event {name!r} declares {n_vars} variables")
        fields: list[tuple[str, str]] = [("id", "<u2"), ("timestamp", ts_dtype)]
        for _ in range(n_vars):
            spec = rd.cstr(f"variable of event {name!r}")
            if len(spec) < 4 or spec[-3] != "(" or spec[-1] != ")" or spec[-2] not in _STRUCT_TO_NUMPY:
                raise LogError(f"{where}: event {name!r}: bad variable declaration {spec!r}")
            fields.append((spec[:-3], _STRUCT_TO_NUMPY[spec[-2]]))
        if eid in types:
            raise LogError(f"{where}: event id {eid} declared twice")
        try:
            dtype = np.dtype(fields)  # packed: no alignment padding
        except (ValueError, TypeError) as exc:
            raise LogError(f"{where}: event {name!r}: {exc}") from None
        types[eid] = (name, dtype)
    return version, rd.pos, types


def _record_starts(buf: np.ndarray, start: int, end: int, sizes: np.ndarray, where: str) -> np.ndarray:
    """Offsets of every record in ``buf[start:end]``, found without a per-record loop.

    ``sizes`` maps an event id (0..65535) to its record length in bytes (0 for
    undeclared ids). Only byte positions holding a declared id can start a
    record; on those candidates ``next`` is a forward pointer (to another
    candidate, or to a sink: clean end, undeclared id, past the end) and the
    chain from the first record is found by pointer doubling.

    Raises:
        LogError: a record starts with an undeclared id, or the last record
            runs past ``end`` (truncated).
    """
    n = end - start
    if n == 0:
        return np.empty(0, dtype=np.int64)
    seg = buf[start:end]
    ids = seg[:-1].astype(np.int32) | (seg[1:].astype(np.int32) << 8)
    cand = np.flatnonzero(sizes[ids] > 0)
    m = cand.size
    sink_end, sink_bad, sink_trunc = m, m + 1, m + 2
    if m == 0 or cand[0] != 0:
        first = int(ids[0]) if ids.size else -1
        raise LogError(f"{where}: corrupt record at byte {start}: undeclared event id {first}")
    nxt_pos = cand + sizes[ids[cand]]
    lookup = np.full(n + 1, sink_bad, dtype=np.int64)
    lookup[cand] = np.arange(m)
    lookup[n] = sink_end
    nxt = np.where(nxt_pos > n, sink_trunc, lookup[np.minimum(nxt_pos, n)])
    nxt = np.concatenate([nxt, [sink_end, sink_bad, sink_trunc]])
    # jump = next^_JUMP; sinks are fixed points.
    jump = nxt
    for _ in range(_JUMP.bit_length() - 1):
        jump = jump[jump]
    anchors = [0]
    p = 0
    while jump[p] < m:
        p = int(jump[p])
        anchors.append(p)
    cols = [np.asarray(anchors, dtype=np.int64)]
    for _ in range(_JUMP - 1):
        cols.append(nxt[cols[-1]])
    grid = np.stack(cols, axis=1).ravel()
    chain = grid[grid < m]  # candidate indices, increasing
    last = int(chain[-1])
    term = int(nxt[last])
    last_pos = int(cand[last])
    if term == sink_bad:
        bad_pos = int(nxt_pos[last])
        bad_id = int(ids[bad_pos]) if bad_pos < ids.size else int(seg[bad_pos])
        raise LogError(
            f"{where}: corrupt record at byte {start + bad_pos}: undeclared event id {bad_id} "
            f"(after {chain.size} good records)"
        )
    if term == sink_trunc:
        need = int(sizes[int(ids[last_pos])])
        raise LogError(
            f"{where}: truncated last record at byte {start + last_pos}: needs {need} bytes, "
            f"{n - last_pos} left before the CRC"
        )
    return cand[chain].astype(np.int64) + start


@loader
def read_events(path: str) -> CrazyflieEvents:
    """Decode a uSD-deck event log into one structured array per event type.

    Args:
        path: the log file.

    Returns:
        The decoded events; timestamps converted to float64 seconds.

    Raises:
        LogError: not an event log, corrupt header, undeclared event id,
            truncated last record, CRC32 mismatch, or timestamps going backwards.
    """
    where = os.fspath(path)
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        raise LogError(f"{where}: cannot read ({exc.strerror})") from None
    if not data:
        raise LogError(f"{where}: empty file")
    version, hdr_end, types = _parse_header(data, where)
    if len(data) < hdr_end + 4:
        raise LogError(f"{where}: file ends inside the header or before the CRC32")
    end = len(data) - 4
    buf = np.frombuffer(data, dtype=np.uint8)
    sizes = np.zeros(65536, dtype=np.int64)
    for eid, (_, dtype) in types.items():
        sizes[eid] = dtype.itemsize
    starts = _record_starts(buf, hdr_end, end, sizes, where)
    crc_file = int.from_bytes(data[end:], "little")
    crc = zlib.crc32(data[:end]) & 0xFFFFFFFF
    if crc != crc_file:
        raise LogError(f"{where}: CRC32 mismatch (file says {crc_file:#010x}, data gives {crc:#010x})")
    rec_ids = buf[starts].astype(np.int64) | (buf[starts + 1].astype(np.int64) << 8)
    scale = 1e-3 if version == 1 else 1e-6
    events: dict[str, np.ndarray] = {}
    ids: dict[str, int] = {}
    for eid, (name, dtype) in types.items():
        pos = starts[rec_ids == eid]
        raw = buf[pos[:, None] + np.arange(dtype.itemsize)].reshape(-1).view(dtype)
        out_fields = [("timestamp", "<f8")] + [
            (f, dtype[f].str) for f in (dtype.names or ()) if f not in ("id", "timestamp")
        ]
        rec = np.empty(raw.shape[0], dtype=out_fields)
        ts = raw["timestamp"]
        if ts.size > 1 and np.any(np.diff(ts.astype(np.int64)) < 0):
            i = int(np.argmax(np.diff(ts.astype(np.int64)) < 0))
            raise LogError(f"{where}: event {name!r}: timestamp goes backwards at record {i + 1}")
        rec["timestamp"] = ts * scale
        for f in (rec.dtype.names or ())[1:]:
            rec[f] = raw[f]
        events[name] = rec
        ids[name] = eid
    return CrazyflieEvents(version=version, events=events, ids=ids, n_records=int(starts.size))


def _need(ev: CrazyflieEvents, event: str, fields: list[str], where: str) -> np.ndarray:
    if event not in ev.events or ev.events[event].size == 0:
        raise LogError(f"{where}: missing stream: event {event!r} has no records")
    rec = ev.events[event]
    missing = [f for f in fields if f not in (rec.dtype.names or ())]
    if missing:
        raise LogError(f"{where}: missing stream: event {event!r} lacks {', '.join(missing)}")
    return rec


def _finite_rows(name: str, arr: np.ndarray, where: str, max_bad: float) -> np.ndarray:
    good = np.isfinite(arr).reshape(arr.shape[0], -1).all(axis=1)
    bad = int(arr.shape[0] - np.count_nonzero(good))
    if bad:
        if bad > max_bad * arr.shape[0]:
            raise LogError(f"{where}: {name}: {bad} of {arr.shape[0]} samples are NaN/inf (too many)")
        notice(f"{name}: dropped {bad} NaN/inf sample(s)")
    return good


@loader
def read_crazyflie(
    path: str,
    *,
    rate_hz: float | None = None,
    omega_max: float | None = None,
    origin: tuple[float, float, float] | None = None,
    fixed_event: str = "fixedFrequency",
    mocap_event: str = "estPose",
    max_bad_fraction: float = 0.01,
    rpm_dropouts: str = "mask",
    **_: Any,
) -> FlightLog:
    """Load a Crazyflie uSD-deck flight as a FlightLog.

    The clock is the ``fixedFrequency`` event (500 Hz in shared/data),
    restricted to the span covered by motion capture, from 0 at its first
    sample (``meta["t0"]``: that sample's uSD timestamp, s since the
    Crazyflie booted); the mocap position
    (``locSrv.x/y/z``, ~55 Hz) is linearly interpolated onto it, never
    extrapolated. Attitude is ``stateEstimate.q*`` (the onboard filter),
    gyro deg/s -> rad/s, acc g -> m/s^2, rpm from the RPM deck (measured).

    Args:
        path: the event log.
        rate_hz: resample to this rate (Hz); None keeps the fixedFrequency clock.
        omega_max: normalising rotor speed, rev/min (default
            :data:`OMEGA_MAX_BRUSHED`, 24,000).
        origin: (lat0 deg, lon0 deg, h0 m) to attach to the mocap frame
            (the logs have none).
        fixed_event: name of the fixed-rate event with rpm/attitude/IMU.
        mocap_event: name of the mocap event with ``locSrv.*``.
        max_bad_fraction: reject the file when more than this fraction of a
            stream's samples is NaN/inf (fewer are dropped with a warning).
        rpm_dropouts: what to do with RPM-deck dropouts, samples where a motor
            reads below :data:`DROPOUT_RPM` while its PWM command is above
            :data:`DROPOUT_PWM` (physically impossible: hover needs ~20,000
            rev/min). ``"mask"`` (default) keeps them, warns with the count
            per motor and marks them 0 in ``extra["rpm_valid"]`` (N, 4);
            ``"drop"`` removes those samples (with a warning); ``"raise"``
            raises LogError. Independently, a whole channel whose median is
            below :data:`FAULT_RATIO` of the other motors' is marked invalid
            (warning; ``meta["rpm_faulty_motors"]``): motor 1 of flights
            jana20-33 in shared/data is such a channel, reading 0 for 17-88 %
            of the samples and about half the true speed otherwise.

    Returns:
        The flight. ``extra`` holds the onboard estimate ``est_pos`` (N, 3) m
        and ``est_vel`` (N, 3) m/s, ``pwm`` (N, 4) commanded 0..65535,
        ``vbat`` (N,) V and ``rpm_valid`` (N, 4) 1/0; ``meta`` has the native
        rates and the longest gap of each event stream (``max_gap_s``: the uSD
        deck drops records now and then, mocap packets go missing for up to
        ~0.2 s, and those gaps are bridged by linear interpolation). The mocap
        quaternion is not used (``stateEstimate`` is the attitude).

    Raises:
        LogError: corrupt file, a missing event or variable, too many
            non-finite samples, or no overlap between mocap and the fixed clock.
    """
    where = os.fspath(path)
    ev = read_events(path)
    rpm_f = [f"rpm.m{i}" for i in range(1, 5)]
    q_f = ["stateEstimate.qw", "stateEstimate.qx", "stateEstimate.qy", "stateEstimate.qz"]
    est_f = ["stateEstimate.x", "stateEstimate.y", "stateEstimate.z"]
    fx = _need(ev, fixed_event, rpm_f + q_f, where)
    mc = _need(ev, mocap_event, ["locSrv.x", "locSrv.y", "locSrv.z"], where)
    names = fx.dtype.names or ()

    def cols(fields: list[str]) -> np.ndarray:
        return np.stack([fx[f].astype(np.float64) for f in fields], axis=1)

    t_fx = fx["timestamp"]
    t_mc = mc["timestamp"]
    mpos = np.stack([mc[f"locSrv.{a}"].astype(np.float64) for a in "xyz"], axis=1)
    good = _finite_rows("locSrv", mpos, where, max_bad_fraction)
    t_mc, mpos = t_mc[good], mpos[good]
    keep = np.concatenate([[True], np.diff(t_mc) > 0]) if t_mc.size else np.zeros(0, bool)
    t_mc, mpos = t_mc[keep], mpos[keep]
    if t_mc.size < 2:
        raise LogError(f"{where}: missing stream: fewer than 2 mocap samples in {mocap_event!r}")

    streams = {"rpm": cols(rpm_f), "quat": cols(q_f)}
    if all(f"gyro.{a}" in names for a in "xyz"):
        streams["gyro"] = np.deg2rad(cols([f"gyro.{a}" for a in "xyz"]))
    if all(f"acc.{a}" in names for a in "xyz"):
        streams["acc"] = cols([f"acc.{a}" for a in "xyz"]) * G0
    extra: dict[str, np.ndarray] = {}
    if all(f in names for f in est_f):
        extra["est_pos"] = cols(est_f)
    if all(f"stateEstimate.v{a}" in names for a in "xyz"):
        extra["est_vel"] = cols([f"stateEstimate.v{a}" for a in "xyz"])
    pwm_f = [f"pwm.m{i}_pwm" for i in range(1, 5)]
    if all(f in names for f in pwm_f):
        extra["pwm"] = cols(pwm_f)
    if "pm.vbatMV" in names:
        extra["vbat"] = fx["pm.vbatMV"].astype(np.float64) * 1e-3

    good = np.ones(t_fx.shape[0], dtype=bool)
    for name, arr in list(streams.items()) + list(extra.items()):
        good &= _finite_rows(name, arr if arr.ndim > 1 else arr[:, None], where, max_bad_fraction)
    dup = np.concatenate([[False], np.diff(t_fx) <= 0])
    if np.any(dup):
        notice(f"{fixed_event}: dropped {int(dup.sum())} duplicated timestamp(s)")
    inside = (t_fx >= t_mc[0]) & (t_fx <= t_mc[-1])
    sel = good & ~dup & inside
    if np.count_nonzero(sel) < 2:
        raise LogError(f"{where}: {fixed_event} and {mocap_event} do not overlap in time")
    rpm_valid = np.ones((t_fx.shape[0], 4), dtype=bool)
    faulty: list[int] = []
    if "pwm" in extra:
        driven = extra["pwm"] > DROPOUT_PWM
        rpm_valid = ~((streams["rpm"] < DROPOUT_RPM) & driven)
        # A channel whose readings sit far below the other three motors' is a sensor fault.
        r = streams["rpm"][sel & driven.all(axis=1)]
        if r.shape[0] > 10:
            for i in range(4):
                ratio = np.median(r[:, i]) / max(float(np.median(np.delete(r, i, axis=1))), 1.0)
                if ratio < FAULT_RATIO:
                    faulty.append(i)
                    notice(f"rpm.m{i + 1}: median reading is {ratio:.2f} of the other "
                                  f"motors' (RPM-deck fault); the channel is marked invalid in "
                                  f"extra['rpm_valid']")
    n_drop = (~rpm_valid[sel]).sum(axis=0)
    n_drop[faulty] = 0
    if faulty and rpm_dropouts == "raise":
        raise LogError(f"{where}: rpm: RPM-deck dropouts: channel(s) "
                       f"{', '.join(f'rpm.m{i + 1}' for i in faulty)} read far below the other motors")
    if rpm_dropouts not in ("mask", "drop", "raise"):
        raise LogError(f"{where}: rpm_dropouts must be 'mask', 'drop' or 'raise', got {rpm_dropouts!r}")
    if n_drop.any():
        msg = (f"rpm: RPM-deck dropouts (reading < {DROPOUT_RPM:.0f} rev/min while the "
               f"motor is commanded) in {n_drop.tolist()} samples of motors 1-4 out of "
               f"{int(sel.sum())}")
        if rpm_dropouts == "raise":
            raise LogError(f"{where}: {msg}")
        if rpm_dropouts == "drop":
            ok = rpm_valid.copy()
            ok[:, faulty] = True
            sel &= ok.all(axis=1)
            if np.count_nonzero(sel) < 2:
                raise LogError(f"{where}: {msg}; fewer than 2 samples are left after dropping them")
            notice(msg + "; dropped")
        else:
            notice(msg + "; kept and marked in extra['rpm_valid']")
    rpm_valid[:, faulty] = False
    extra["rpm_valid"] = rpm_valid.astype(np.float64)
    t = t_fx[sel]
    quat = streams.pop("quat")[sel]
    qn = np.linalg.norm(quat, axis=1)
    if np.any(np.abs(qn - 1.0) > 1e-2):
        i = int(np.argmax(np.abs(qn - 1.0)))
        raise LogError(f"{where}: stateEstimate quaternion sample {i} has norm {qn[i]:.4f}")
    native = {fixed_event: _rate(t_fx), mocap_event: _rate(t_mc)}
    meta: dict[str, Any] = {}
    t_log = from_zero(t, meta, "s since the Crazyflie booted (uSD-deck timestamps)")
    log = FlightLog(
        t=t_log,
        rpm=streams.pop("rpm")[sel],
        pos=interp_linear(t_mc, mpos, t),
        quat=quat / qn[:, None],
        acc=streams["acc"][sel] if "acc" in streams else None,
        gyro=streams["gyro"][sel] if "gyro" in streams else None,
        origin=origin,
        omega_max=OMEGA_MAX_BRUSHED if omega_max is None else omega_max,
        rpm_source="measured",
        extra={k: v[sel] for k, v in extra.items()},
        meta={
            "source": where,
            "format": f"crazyflie-usd-v{ev.version}",
            "vehicle": "Crazyflie 2.1 (brushed, RPM deck)",
            "rates": {"rpm": native[fixed_event], "quat": native[fixed_event],
                      "acc": native[fixed_event], "gyro": native[fixed_event],
                      "pos": native[mocap_event], **native},
            "pos_source": f"{mocap_event} locSrv (motion capture)",
            "quat_source": f"{fixed_event} stateEstimate (onboard filter)",
            "estimate": "extra['est_pos'], extra['est_vel']: onboard stateEstimate",
            "n_records": ev.n_records,
            "max_gap_s": {fixed_event: float(np.max(np.diff(t_fx))),
                          mocap_event: float(np.max(np.diff(t_mc)))},
            "rpm_dropouts": n_drop.tolist() if rpm_dropouts == "mask" else [0, 0, 0, 0],
            "rpm_faulty_motors": [i + 1 for i in faulty],
            "rpm_channels": rpm_f,
            **meta,
        },
    )
    return log.resample(rate_hz) if rate_hz is not None else log


def _rate(t: np.ndarray) -> float:
    """Mean sample rate (Hz) of a timestamp array: (samples - 1) / span."""
    span = float(t[-1] - t[0]) if t.size > 1 else 0.0
    return (t.size - 1) / span if span > 0 else 0.0
