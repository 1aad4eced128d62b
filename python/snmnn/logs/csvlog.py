"""Reading CSV flight logs: :func:`read_csv`.

The layout (the paper's 12 columns, the header comments and the named extra
columns) and the writer are in :mod:`snmnn.logs.csvformat`, whose docstring
is the one description of the format. A plain numeric file with the 12 paper
columns and no header is read too.
"""

from __future__ import annotations

import io
from typing import Any

import numpy as np

from snmnn.logs.clock import from_zero
from snmnn.logs.csvformat import MAGIC_LINE, PAPER_COLUMNS, RPM_COLUMNS, stream_columns, write_csv
from snmnn.logs.errors import LogError, loader
from snmnn.logs.flightlog import OPTIONAL_STREAMS, FlightLog

__all__ = ["PAPER_COLUMNS", "read_csv", "sniff_csv", "write_csv"]


def sniff_csv(head: bytes) -> bool:
    """True if ``head`` looks like a CSV flight log (our header, or 12+ numbers a line)."""
    try:
        text = head.decode("ascii")
    except UnicodeDecodeError:
        return False
    lines = [ln.strip() for ln in text.splitlines()]
    if len(lines) > 1 and not head.endswith(b"\n"):
        lines = lines[:-1]  # the last line may be cut by the sniff window
    lines = [ln for ln in lines if ln and not ln.startswith("#")]
    if text.startswith(MAGIC_LINE):
        return True
    if not lines:
        return False
    cells = [c.strip() for c in lines[0].split(",")]
    if tuple(cells[:12]) == PAPER_COLUMNS:
        return True
    try:
        return len(cells) >= 12 and all(np.isfinite(float(c)) for c in cells)
    except ValueError:
        return False


def _parse_comment(line: str, meta: dict[str, str]) -> None:
    body = line[1:].strip()
    if "=" in body:
        key, value = body.split("=", 1)
        meta[key.strip()] = value.strip()


@loader
def read_csv(
    path: str,
    *,
    rate_hz: float | None = None,
    omega_max: float | None = None,
    origin: tuple[float, float, float] | None = None,
    **_: Any,
) -> FlightLog:
    """Read a CSV flight log (see the module doc for the layout).

    Args:
        path: the file.
        rate_hz: resample to this rate (Hz); None keeps the file's clock.
        omega_max: rev/min; overrides the file's ``# omega_max=`` line (the
            normalised columns are then scaled by it and raw rpm columns ignored).
        origin: (lat0, lon0, h0) when the file has none.

    Raises:
        LogError: unreadable file, missing or unknown columns, non-numeric
            cells, wrong column count, NaN/inf, non-monotonic time.

    The log's ``t`` starts at 0 (see :mod:`snmnn.logs.clock`): ``meta["t0"]``
    is the file's first ``t`` plus its ``# t0=`` comment, when it has one.
    """
    where = path
    try:
        with open(where, encoding="ascii") as fh:
            text = fh.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise LogError(f"{where}: cannot read as ASCII CSV ({exc})") from None
    comments: dict[str, str] = {}
    body: list[str] = []
    for line in text.splitlines():
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            _parse_comment(s, comments)
        else:
            body.append(s)
    if not body:
        raise LogError(f"{where}: no data rows")
    first = [c.strip() for c in body[0].split(",")]
    try:
        [float(c) for c in first]
        numeric_first = True
    except ValueError:
        numeric_first = False
    if numeric_first:
        if len(first) != 12:
            raise LogError(f"{where}: a CSV without a header row must have exactly the 12 paper "
                           f"columns {','.join(PAPER_COLUMNS)}; got {len(first)} columns")
        header, rows = list(PAPER_COLUMNS), body
    else:
        header, rows = first, body[1:]
    if tuple(header[:12]) != PAPER_COLUMNS:
        raise LogError(f"{where}: header must start with {','.join(PAPER_COLUMNS)}; got {','.join(header[:12])}")
    if len(set(header)) != len(header):
        raise LogError(f"{where}: duplicated column names in the header")
    if not rows:
        raise LogError(f"{where}: header but no data rows")
    try:
        data = np.loadtxt(io.StringIO("\n".join(rows)), delimiter=",", dtype=np.float64, ndmin=2)
    except ValueError as exc:
        raise LogError(f"{where}: bad CSV data ({exc})") from None
    if data.shape[1] != len(header):
        raise LogError(f"{where}: {data.shape[1]} columns in the data, {len(header)} in the header")
    bad = ~np.isfinite(data)
    if np.any(bad):
        r, c = np.argwhere(bad)[0]
        raise LogError(f"{where}: column {header[c]!r}: {int(bad.any(axis=1).sum())} row(s) are "
                       f"NaN/inf (first at data row {r})")
    col = {name: data[:, i] for i, name in enumerate(header)}

    if omega_max is None:
        try:
            omega = float(comments.get("omega_max", "1.0"))
        except ValueError:
            raise LogError(f"{where}: omega_max comment is not a number: {comments['omega_max']!r}") from None
        use_raw = all(c in col for c in RPM_COLUMNS)
    else:
        omega, use_raw = float(omega_max), False
    if not (np.isfinite(omega) and omega > 0):
        raise LogError(f"{where}: omega_max must be a positive rev/min, got {omega!r}")
    norm = np.stack([col[f"w{i}"] for i in range(1, 5)], axis=1)
    rpm = norm * omega
    if use_raw:
        raw = np.stack([col[c] for c in RPM_COLUMNS], axis=1)
        if not np.allclose(raw, rpm, rtol=1e-12, atol=1e-9 * omega):
            raise LogError(f"{where}: columns rpm_1..rpm_4 disagree with w1..w4 * omega_max")
        rpm = raw
    file_origin = origin
    if file_origin is None and "origin" in comments:
        try:
            file_origin = tuple(float(v) for v in comments["origin"].split(","))  # type: ignore[assignment]
        except ValueError:
            raise LogError(f"{where}: origin comment is not three numbers: {comments['origin']!r}") from None

    used = set(PAPER_COLUMNS) | (set(RPM_COLUMNS) if all(c in col for c in RPM_COLUMNS) else set())
    streams: dict[str, np.ndarray] = {}
    for name, tail in OPTIONAL_STREAMS.items():
        cols = stream_columns(name, tail[0] if tail else None, True)
        if all(c in col for c in cols):
            streams[name] = np.stack([col[c] for c in cols], axis=1) if tail else col[cols[0]]
            used.update(cols)
        elif any(c in col for c in cols):
            missing = [c for c in cols if c not in col]
            raise LogError(f"{where}: stream {name!r} is incomplete: missing column(s) {missing}")
    extra = _group_extra([h for h in header if h not in used], col)
    meta: dict[str, Any] = {"source": where, "format": "csv", "rates": {}}
    t = from_zero(col["t"], meta, comments.get("t0_clock", "s on the file's t column"))
    if "t0" in comments:
        try:
            meta["t0"] += float(comments["t0"])
        except ValueError:
            raise LogError(f"{where}: t0 comment is not a number: {comments['t0']!r}") from None
    log = FlightLog(
        t=t,
        rpm=rpm,
        pos=np.stack([col[c] for c in "xyz"], axis=1),
        quat=np.stack([col[c] for c in ("qw", "qx", "qy", "qz")], axis=1),
        origin=file_origin,
        omega_max=omega,
        rpm_source=comments.get("rpm_source", "measured"),
        extra=extra,
        meta=meta,
        **streams,
    )
    log.meta["rates"] = {"csv": log.rate_hz}
    return log.resample(rate_hz) if rate_hz is not None else log


def _group_extra(names: list[str], col: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Group ``name_0 .. name_{k-1}`` columns back into (N, k) arrays."""
    out: dict[str, np.ndarray] = {}
    done: set[str] = set()
    for name in names:
        if name in done:
            continue
        base, _, idx = name.rpartition("_")
        if base and idx == "0":
            k = 0
            while f"{base}_{k}" in col:
                k += 1
            members = [f"{base}_{i}" for i in range(k)]
            out[base] = np.stack([col[m] for m in members], axis=1)
            done.update(members)
        else:
            out[name] = col[name]
            done.add(name)
    return out
