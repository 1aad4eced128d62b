"""load_log dispatch on content, clear errors, and garbage that never crashes."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from snmnn import FlightLog, LogError, load_log
from snmnn.logs import detect_format


def test_dispatch_ignores_the_extension(tmp_path, crazyflie_small, ulog_files) -> None:
    cf = tmp_path / "flight.csv"  # a Crazyflie log under a misleading name
    cf.write_bytes(crazyflie_small.read_bytes())
    assert detect_format(cf) == "crazyflie"
    assert load_log(cf).meta["format"].startswith("crazyflie")
    ul = tmp_path / "flight.bin"
    ul.write_bytes(ulog_files[0].read_bytes())
    assert detect_format(ul) == "ulog"


def test_csv_detected_by_content(tmp_path) -> None:
    n = 5
    q = np.tile([1.0, 0, 0, 0], (n, 1))
    log = FlightLog(t=np.arange(n, dtype=float), rpm=np.ones((n, 4)), pos=np.zeros((n, 3)), quat=q)
    p = tmp_path / "no_extension"
    log.to_csv(p)
    assert detect_format(p) == "csv"
    assert len(load_log(p)) == n


@pytest.mark.parametrize(("name", "content", "match"), [
    ("empty.csv", b"", "empty file"),
    ("text.ulg", b"hello, this is a text file\nnot a log\n", "extension says a PX4 ULog"),
    ("magic.bin", b"\xbc\x07\x00garbage" * 10, "unrecognised"),
    ("short.ulg", b"ULog\x01\x12\x35\x01", "short.ulg"),
])
def test_unrecognised_or_broken_inputs(tmp_path, name: str, content: bytes, match: str) -> None:
    p = tmp_path / name
    p.write_bytes(content)
    with pytest.raises(LogError, match=match) as info:
        load_log(p)
    assert name in str(info.value)


def test_missing_file() -> None:
    with pytest.raises(LogError, match="does-not-exist.ulg: cannot read"):
        load_log("/nonexistent/does-not-exist.ulg")


def test_wrong_magic_of_real_crazyflie_file(tmp_path, crazyflie_small) -> None:
    data = bytearray(crazyflie_small.read_bytes())
    data[0] = 0xBD
    p = tmp_path / "wrongmagic"
    p.write_bytes(bytes(data))
    with pytest.raises(LogError, match="wrongmagic"):
        load_log(p)


PREFIXES = [b"", b"\xbc", b"\xbc\x02\x00\x02\x00", b"ULog\x01\x12\x35", b"\xfe", b"\xfd",
            b"\xa3\x95", b"t,w1,w2,w3,w4,x,y,z,qw,qx,qy,qz\n", b"# snmnn flight log v1\n"]


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(prefix=st.sampled_from(PREFIXES), body=st.binary(max_size=600))
def test_garbage_raises_only_logerror(tmp_path: Path, prefix: bytes, body: bytes) -> None:
    p = tmp_path / "garbage.bin"
    p.write_bytes(prefix + body)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            log = load_log(p)
        except LogError as exc:
            assert "garbage.bin" in str(exc)
        else:  # accepting garbage is allowed only if it is a valid FlightLog
            assert isinstance(log, FlightLog) and np.all(np.isfinite(log.pos))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_mutated_real_crazyflie_raises_only_logerror(tmp_path: Path, crazyflie_small, data) -> None:
    original = crazyflie_small.read_bytes()
    raw = bytearray(original)
    cut = data.draw(st.integers(0, len(raw)))
    flips = data.draw(st.lists(st.integers(0, len(raw) - 1), max_size=5))
    for i in flips:
        raw[i] ^= 0xA5
    p = tmp_path / "mutated"
    p.write_bytes(bytes(raw[:cut]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            load_log(p)
        except LogError as exc:
            assert "mutated" in str(exc)
        else:  # only an unchanged file passes the record walk and the CRC32
            assert bytes(raw[:cut]) == original
