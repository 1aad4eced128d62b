"""The model file loader: every malformed file raises ValueError naming the file, nothing else."""

from __future__ import annotations

import io
import json
import pickle
import struct
import subprocess
import sys
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from snmnn import SNMNN, Estimator, simulate
from snmnn.hybrid import HybridEstimator
from snmnn.modelfile import (
    MAX_META_DEPTH,
    Persistent,
    read_kind,
    read_model_file,
    write_model_file,
)
from snmnn.models import adaptive_physics, load_model

LOADERS: dict[str, Any] = {"SNMNN": SNMNN.load, "Estimator": Estimator.load,
                           "HybridEstimator": HybridEstimator.load}


@pytest.fixture(scope="module")
def good_files(tmp_path_factory) -> dict[str, Path]:
    """A valid model file of each kind."""
    d = tmp_path_factory.mktemp("models")
    log = simulate("circle", 8.0, seed=1)
    net = SNMNN(n_inputs=5, n_outputs=3, hidden=[4], seed=2)
    est = Estimator(hidden=[4], rate_hz=25)
    est.fit([log], epochs=1, progress=False)
    hyb = adaptive_physics(seed=0)
    hyb.fit([log], epochs=0, progress=False)
    out = {}
    for kind, obj in (("SNMNN", net), ("Estimator", est), ("HybridEstimator", hyb)):
        out[kind] = d / f"{kind}.snmnn"
        obj.save(out[kind])
    return out


def members(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as z:
        return {i.filename: z.read(i) for i in z.infolist()}


def rezip(path: Path, content: dict[str, bytes] | list[tuple[str, bytes]],
          compression: int = zipfile.ZIP_STORED) -> Path:
    items = content.items() if isinstance(content, dict) else content
    with zipfile.ZipFile(path, "w", compression) as z:
        for name, data in items:
            z.writestr(name, data)
    return path


def npy(arr: Any, **kw: Any) -> bytes:
    buf = io.BytesIO()
    np.save(buf, arr, **kw)
    return buf.getvalue()


def npy_header(shape: tuple[int, ...], descr: str = "<f8", payload: bytes = b"\0" * 8) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": descr, "fortran_order": False,
                                              "shape": shape})
    return buf.getvalue() + payload


def with_meta(good: Path, dst: Path, kind: str, change: Any) -> Path:
    meta, arrays = read_model_file(good, kind)
    change(meta)
    write_model_file(dst, kind, meta, arrays)
    return dst


def expect_value_error(path: Path, kind: str = "SNMNN", match: str | None = None) -> str:
    with pytest.raises(ValueError) as info:
        LOADERS[kind](path)
    msg = str(info.value)
    assert str(path) in msg, msg
    if match is not None:
        assert match in msg, msg
    return msg


# -- the cases of the issue, one by one ------------------------------------------------------------


def test_an_added_zip_member(good_files, tmp_path):
    content = members(good_files["SNMNN"])
    content["notes.txt"] = b"hello"
    expect_value_error(rezip(tmp_path / "extra.snmnn", content), match="unexpected member 'notes.txt'")
    content = members(good_files["SNMNN"])
    content["extra.npy"] = b"not an npy file"
    expect_value_error(rezip(tmp_path / "extra2.snmnn", content), match="extra")


def test_an_altered_zip_version_field(good_files, tmp_path):
    raw = bytearray(good_files["SNMNN"].read_bytes())
    at = raw.index(b"PK\x01\x02")  # first central directory entry
    raw[at + 6:at + 8] = struct.pack("<H", 255)  # version needed to extract: 25.5
    p = tmp_path / "version.snmnn"
    p.write_bytes(bytes(raw))
    expect_value_error(p, match="version")


@pytest.mark.parametrize(("key", "value"), [("hidden", [2**70]), ("seed", 2**70),
                                            ("hidden", [-3]), ("n_inputs", "eleven"),
                                            ("gamma", [1.0]), ("norm", None)])
def test_crafted_config_values(good_files, tmp_path, key, value):
    p = with_meta(good_files["SNMNN"], tmp_path / "cfg.snmnn", "SNMNN",
                  lambda m: m["config"].__setitem__(key, value))
    expect_value_error(p)


def test_deeply_nested_meta(good_files, tmp_path):
    content = members(good_files["SNMNN"])
    depth = 100_000
    content["__meta__.npy"] = npy(np.array("[" * depth + "]" * depth))
    expect_value_error(rezip(tmp_path / "deep.snmnn", content), match="nested deeper")
    # nesting hidden inside strings does not count
    meta, arrays = read_model_file(good_files["SNMNN"], "SNMNN")
    meta["note"] = "[" * 1000
    write_model_file(tmp_path / "brackets.snmnn", "SNMNN", meta, arrays)
    SNMNN.load(tmp_path / "brackets.snmnn")
    inner = MAX_META_DEPTH - 1  # inside the top-level object
    ok = {"config": meta["config"], "history": [], "x": json.loads("[" * inner + "]" * inner)}
    write_model_file(tmp_path / "limit.snmnn", "SNMNN", ok, arrays)
    SNMNN.load(tmp_path / "limit.snmnn")
    ok["x"] = [ok["x"]]
    write_model_file(tmp_path / "over.snmnn", "SNMNN", ok, arrays)
    expect_value_error(tmp_path / "over.snmnn", match="nested deeper")


@pytest.mark.parametrize("shape", [(10**12,), (10**6, 10**6), (2**62, 4), (-1,)])
def test_npy_header_claiming_more_than_the_file_holds(good_files, tmp_path, shape):
    content = members(good_files["SNMNN"])
    content["W1.npy"] = npy_header(shape)
    msg = expect_value_error(rezip(tmp_path / "huge.snmnn", content), match="W1")
    assert "MemoryError" not in msg


@pytest.mark.parametrize(("member", "header"), [
    ("W1.npy", npy_header((10**12,))),
    ("__meta__.npy", npy_header((), descr="<U100000000", payload=b"")),
])
def test_a_huge_header_is_rejected_before_allocating(good_files, tmp_path, member, header):
    # in a child process with a 3 GiB address-space limit: allocating what the
    # header claims raises MemoryError there (or kills the child)
    content = members(good_files["SNMNN"])
    content[member] = header
    p = rezip(tmp_path / "huge.snmnn", content)
    code = ("import resource, sys\n"
            "resource.setrlimit(resource.RLIMIT_AS, (2**30 * 3, 2**30 * 3))\n"
            "from snmnn import SNMNN\n"
            "try:\n    SNMNN.load(sys.argv[1])\nexcept ValueError as e:\n"
            "    print('ValueError', e)\n")
    res = subprocess.run([sys.executable, "-c", code, str(p)], capture_output=True, text=True,
                         timeout=120, check=False)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("ValueError") and str(p) in res.stdout


def test_a_bare_npy_a_text_file_a_pickle_and_a_directory(tmp_path):
    cases = {
        "bare.npy": npy(np.zeros(3)),
        "text.snmnn": b"this is a text file, not a model\n",
        "pickle.snmnn": pickle.dumps({"W1": np.zeros(3)}),
        "empty.snmnn": b"",
    }
    for name, data in cases.items():
        p = tmp_path / name
        p.write_bytes(data)
        msg = expect_value_error(p)
        assert "allow_pickle" not in msg
        assert "not a zip archive" in msg
    d = tmp_path / "dir.snmnn"
    d.mkdir()
    expect_value_error(d, match="is a directory")
    with pytest.raises(FileNotFoundError, match="missing.snmnn"):
        SNMNN.load(tmp_path / "missing.snmnn")


def test_bad_members(good_files, tmp_path):
    good = members(good_files["SNMNN"])
    cases: dict[str, tuple[Any, str]] = {
        "object": ({**good, "W1.npy": npy(np.array([{"a": 1}], dtype=object), allow_pickle=True)},
                   "dtype object"),
        "strings": ({**good, "W1.npy": npy(np.array(["a", "b"]))}, "dtype <U1"),
        "complex": ({**good, "W1.npy": npy(np.zeros(3, complex))}, "dtype complex128"),
        "structured": ({**good, "W1.npy": npy(np.zeros(3, "f8,i4"))}, "W1"),
        "version_2d": ({**good, "__version__.npy": npy(np.ones((2, 2), np.int64))}, "scalar"),
        "version_str": ({**good, "__version__.npy": npy(np.array("1"))}, "__version__"),
        "version_float": ({**good, "__version__.npy": npy(np.array(1.0))}, "__version__"),
        "version_9": ({**good, "__version__.npy": npy(np.array(9))}, "format version 9"),
        "version_0": ({**good, "__version__.npy": npy(np.array(0))}, "format version 0"),
        "version_huge": ({**good, "__version__.npy": npy(np.array(2**64 - 1, np.uint64))},
                         "format version"),
        "format": ({**good, "__format__.npy": npy(np.array("other"))}, "format 'other'"),
        "kind": ({**good, "__kind__.npy": npy(np.array("Estimator"))}, "holds a 'Estimator'"),
        "meta_list": ({**good, "__meta__.npy": npy(np.array("[1, 2]"))}, "not a JSON object"),
        "meta_bad": ({**good, "__meta__.npy": npy(np.array("{"))}, "not valid JSON"),
        "meta_int": ({**good, "__meta__.npy": npy(np.array(3))}, "__meta__"),
        "npy_v3": ({**good, "W1.npy": b"\x93NUMPY\x03\x00" + good["W1.npy"][8:]}, "version (3, 0)"),
        "truncated_npy": ({**good, "W1.npy": good["W1.npy"][:-8]}, "W1"),
        "padded_npy": ({**good, "W1.npy": good["W1.npy"] + b"\0" * 8}, "W1"),
        "bad_magic": ({**good, "W1.npy": b"\x93NUMPZ" + good["W1.npy"][6:]}, "W1"),
        "unknown_header": ({**good, "__secret__.npy": npy(np.zeros(1))}, "unknown header"),
        "dir_member": ({**good, "sub/": b""}, "unexpected member"),
        "no_kind": ({k: v for k, v in good.items() if k != "__kind__.npy"}, "missing header __kind__"),
        "no_W1": ({k: v for k, v in good.items() if k != "W1.npy"}, "W1"),
    }
    for name, (content, match) in cases.items():
        expect_value_error(rezip(tmp_path / f"{name}.snmnn", content), match=match)
    dup = [*good.items(), ("W1.npy", good["W1.npy"])]
    with pytest.warns(UserWarning, match="Duplicate name"):
        p = rezip(tmp_path / "dup.snmnn", dup)
    expect_value_error(p, match="appears twice")


def test_encryption_flag_and_compression_method(good_files, tmp_path):
    raw = good_files["SNMNN"].read_bytes()
    for name, offset, value, match in (("encrypted", 8, 1, "encrypted"),
                                       ("method", 10, 99, "compression method 99")):
        b = bytearray(raw)
        at = b.index(b"PK\x01\x02")
        b[at + offset:at + offset + 2] = struct.pack("<H", value)
        p = tmp_path / f"{name}.snmnn"
        p.write_bytes(bytes(b))
        expect_value_error(p, match=match)


def test_compressed_files_load(good_files, tmp_path):
    p = rezip(tmp_path / "deflated.snmnn", members(good_files["SNMNN"]), zipfile.ZIP_DEFLATED)
    a, b = SNMNN.load(p), SNMNN.load(good_files["SNMNN"])
    for k, v in b.weights().items():
        np.testing.assert_array_equal(a.weights()[k], v)


def test_load_model_and_read_kind_name_the_file(good_files, tmp_path):
    assert isinstance(load_model(good_files["HybridEstimator"]), HybridEstimator)
    assert isinstance(load_model(good_files["Estimator"]), Estimator)
    assert read_kind(good_files["SNMNN"]) == "SNMNN"
    with pytest.raises(ValueError, match="holds a 'SNMNN', not an estimator"):
        load_model(good_files["SNMNN"])
    p = tmp_path / "text.snmnn"
    p.write_text("no model here")
    for fn in (load_model, read_kind):
        with pytest.raises(ValueError, match="text.snmnn"):
            fn(p)


class _Checked(Persistent):
    MODEL_KIND = "Checked"

    def __init__(self, n: int) -> None:
        self.n = n

    def _state(self):
        return {"n": self.n}, {"x": np.zeros(self.n)}

    @classmethod
    def _from_state(cls, meta, arrays, source="state"):
        return cls(int(meta["n"]))

    def _validate(self) -> None:
        if self.n > 3:
            raise ValueError(f"n = {self.n} does not fit")


def test_load_calls_the_validate_hook(tmp_path):
    _Checked(2).save(tmp_path / "ok.snmnn")
    assert _Checked.load(tmp_path / "ok.snmnn").n == 2
    _Checked(5).save(tmp_path / "bad.snmnn")
    with pytest.raises(ValueError, match=r"bad\.snmnn: n = 5 does not fit"):
        _Checked.load(tmp_path / "bad.snmnn")


@pytest.mark.parametrize(("features", "n"), [("euler", 10), ("thrust", 14)])
def test_an_estimator_whose_features_do_not_fit_its_network_fails_at_load(good_files, tmp_path,
                                                                           features, n):
    meta, _ = read_model_file(good_files["Estimator"], "Estimator")
    assert meta["config"]["features"] == "paper" and meta["net"]["config"]["n_inputs"] == 11
    p = with_meta(good_files["Estimator"], tmp_path / f"{features}.snmnn", "Estimator",
                  lambda m: m["config"].__setitem__("features", features))
    for load in (Estimator.load, load_model):
        with pytest.raises(ValueError, match=rf"{features}\.snmnn: features '{features}' give {n} "
                                             r"inputs but the network has 11"):
            load(p)


def _hybrid_change(meta: dict[str, Any], what: str) -> None:
    if what == "residual_features":
        meta["config"]["residual_features"] = "vt"
    elif what == "physics c":
        meta["physics"]["c"] = float("nan")
    elif what == "physics k_d":
        meta["physics"]["k_d"] = float("inf")
    elif what == "config physics":
        meta["config"]["physics"] = {"c": 12.0, "k_d": float("nan"), "g": 9.80665}
    elif what == "omega_max":
        meta["omega_max"] = -1.0


@pytest.mark.parametrize(("what", "match"), [
    ("residual_features", "residual_features 'vt' give 6 inputs but the network has 14"),
    ("physics c", "physics: c must be a finite number"),
    ("physics k_d", "physics: k_d must be a finite number"),
    ("config physics", "config physics: k_d must be a finite number"),
    ("omega_max", "omega_max: must be a positive rev/min"),
])
def test_an_inconsistent_hybrid_fails_at_load(good_files, tmp_path, what, match):
    p = with_meta(good_files["HybridEstimator"], tmp_path / "hybrid.snmnn", "HybridEstimator",
                  lambda m: _hybrid_change(m, what))
    for load in (HybridEstimator.load, load_model):
        with pytest.raises(ValueError) as info:
            load(p)
        assert str(p) in str(info.value) and match in str(info.value), info.value


@pytest.mark.parametrize("kind", ["Estimator", "HybridEstimator"])
def test_scalers_that_do_not_fit_fail_at_load(good_files, tmp_path, kind):
    meta, arrays = read_model_file(good_files[kind], kind)
    for name, value in (("x_mean", arrays["x_mean"][:-1]), ("y_std", np.zeros(3)),
                        ("x_std", np.full_like(arrays["x_std"], np.nan))):
        p = tmp_path / f"{kind}-{name}.snmnn"
        write_model_file(p, kind, meta, arrays | {name: value})
        for load in (LOADERS[kind], load_model):
            with pytest.raises(ValueError, match=rf"{kind}-{name}\.snmnn"):
                load(p)


def test_valid_estimators_pass_their_own_check(good_files):
    for kind in ("Estimator", "HybridEstimator"):
        obj = LOADERS[kind](good_files[kind])
        obj._validate()
        unfitted = type(obj)(**obj.config)
        unfitted._validate()


# -- property-based: mutated files -----------------------------------------------------------------


def _check_load(path: Path, kind: str, original: Path, same: bool = True) -> None:
    """Loading raises ValueError naming the file, or loads what the original holds
    (with ``same=False``: or loads an object of that kind)."""
    loaders = [LOADERS[kind]] + ([load_model] if kind != "SNMNN" else [])
    for load in loaders:
        try:
            obj = load(path)
        except ValueError as exc:
            assert str(path) in str(exc), exc
        else:
            assert type(obj).__name__ == kind
            if not same:
                continue
            ref = LOADERS[kind](original)
            mine, theirs = obj._state(), ref._state()
            assert mine[0] == theirs[0]
            assert mine[1].keys() == theirs[1].keys()
            for k, v in theirs[1].items():
                np.testing.assert_array_equal(mine[1][k], v)


SETTINGS = settings(max_examples=150, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])


@SETTINGS
@given(kind=st.sampled_from(sorted(LOADERS)), data=st.data())
def test_byte_mutations_raise_only_value_error(good_files, tmp_path, kind, data):
    raw = bytearray(good_files[kind].read_bytes())
    for _ in range(data.draw(st.integers(1, 4))):
        op = data.draw(st.sampled_from(["flip", "set", "cut", "insert", "delete"]))
        i = data.draw(st.integers(0, max(len(raw) - 1, 0)))
        if op == "flip" and raw:
            raw[i] ^= 1 << data.draw(st.integers(0, 7))
        elif op == "set" and raw:
            raw[i] = data.draw(st.sampled_from([0, 0xFF, 0x7F, 0x80]))
        elif op == "cut":
            del raw[i:]
        elif op == "insert":
            raw[i:i] = data.draw(st.binary(min_size=1, max_size=16))
        elif op == "delete":
            del raw[i:i + data.draw(st.integers(1, 16))]
    p = tmp_path / "mutated.snmnn"
    p.write_bytes(bytes(raw))
    _check_load(p, kind, good_files[kind])


@SETTINGS
@given(kind=st.sampled_from(sorted(LOADERS)), data=st.data())
def test_member_mutations_raise_only_value_error(good_files, tmp_path, kind, data):
    content = members(good_files[kind])
    name = data.draw(st.sampled_from(sorted(content)))
    op = data.draw(st.sampled_from(["drop", "garbage", "shape", "dtype", "header", "rename",
                                    "meta"]))
    if op == "drop":
        del content[name]
    elif op == "garbage":
        content[name] = data.draw(st.binary(max_size=64))
    elif op == "shape":
        shape = tuple(data.draw(st.lists(st.integers(-2, 2**40), max_size=3)))
        content[name] = npy_header(shape, payload=data.draw(st.binary(max_size=64)))
    elif op == "dtype":
        descr = data.draw(st.sampled_from(["<f4", ">f8", "<i8", "|u1", "|b1", "<c16", "<U3",
                                           "|O", "|V8", "<M8[s]", "<m8[s]"]))
        content[name] = npy_header((1,), descr=descr)
    elif op == "header":
        head = content[name][:data.draw(st.integers(0, 128))]
        content[name] = head + data.draw(st.binary(max_size=32))
    elif op == "rename":
        content[data.draw(st.sampled_from(["x.npy", "x", "__meta__.npy", "W1.npy", ".npy"]))] = \
            content.pop(name)
    elif op == "meta":
        meta = json.loads(np.load(io.BytesIO(content["__meta__.npy"]))[()])
        value = data.draw(st.recursive(
            st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
            lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=5), c, max_size=3),
            max_leaves=8))
        section = meta.get("config", meta)
        key = data.draw(st.sampled_from(sorted(section) or ["x"]))
        section[key] = value
        content["__meta__.npy"] = npy(np.array(json.dumps(meta)))
    p = rezip(tmp_path / "mutated.snmnn", content)
    _check_load(p, kind, good_files[kind], same=op != "meta")
