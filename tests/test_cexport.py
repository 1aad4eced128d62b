"""The C99 header export: compiled with the machine's C compiler and streamed
through real Crazyflie flights, it must agree with the Rust model.

float64 headers must match ``SNMNN.predict`` (plus the numpy scaling an
estimator applies) within 1e-12 m over whole flights, float32 headers within
1e-4 m; the header must compile warning-free as strict C99, link from two
translation units, and use nothing but tanh from libm.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import snmnn
from snmnn.cexport import CExport, export_c, render_c

CC = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler (cc/gcc/clang) on PATH")
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wconversion", "-Wshadow",
          "-Wstrict-prototypes", "-Wmissing-prototypes", "-Wdouble-promotion", "-O2"]
FLIGHTS = ("jana00", "jana02")  # two short real flights (9 s and 8 s)
RATE_HZ = 50.0

DRIVER = r"""
#include <stdio.h>
#define {NAME}_IMPLEMENTATION
#include "{header}"

/* Streams records of (flags, x[N_IN]) float64 from stdin through the network
   and writes y[N_OUT] as float64 to stdout. Flags: 1 resets the memory before
   the step, 2 replaces x[0..2] by the last output (free mode). */
int main(void)
{{
    {name}_state s;
    double rec[1 + {NAME}_N_IN];
    double out[{NAME}_N_OUT];
    {name}_real x[{NAME}_N_IN], y[{NAME}_N_OUT];
    int i;
    fprintf(stderr, "%lu %d %d\n", (unsigned long)sizeof(s), {NAME}_STATE_BYTES, {NAME}_WEIGHT_BYTES);
    {name}_init(&s);
    for (i = 0; i < {NAME}_N_OUT; ++i) y[i] = 0;
    while (fread(rec, sizeof(double), 1 + {NAME}_N_IN, stdin) == 1 + {NAME}_N_IN) {{
        int flag = (int)rec[0];
        if (flag & 1) {name}_reset(&s);
        for (i = 0; i < {NAME}_N_IN; ++i) x[i] = ({name}_real)rec[1 + i];
        if (flag & 2) for (i = 0; i < 3; ++i) x[i] = y[i]; /* own output as previous position */
        {name}_step(&s, x, y);
        for (i = 0; i < {NAME}_N_OUT; ++i) out[i] = (double)y[i];
        if (fwrite(out, sizeof(double), {NAME}_N_OUT, stdout) != {NAME}_N_OUT) return 1;
    }}
    return 0;
}}
"""


# -- real flights ------------------------------------------------------------
def _flight_xy(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """The paper's 11 inputs (previous position, rpm / omega_max, quaternion)
    and the position target of one real flight at 50 Hz."""
    log = snmnn.load_log(path).resample(RATE_HZ)
    pos = np.asarray(log.pos, dtype=np.float64)
    rpm = np.asarray(log.rpm, dtype=np.float64) / float(log.omega_max)
    quat = np.asarray(log.quat, dtype=np.float64)
    x = np.hstack([pos[:-1], rpm[1:], quat[1:]])
    return x, pos[1:]


@pytest.fixture(scope="module")
def flights(crazyflie_files: list[Path]) -> dict[str, Any]:
    """Two real flights as one stream with segment lengths, plus scalers."""
    by_name = {p.name: p for p in crazyflie_files}
    missing = [f for f in FLIGHTS if f not in by_name]
    if missing:
        pytest.skip(f"Crazyflie flights {missing} not found")
    xs, ys = zip(*(_flight_xy(by_name[f]) for f in FLIGHTS), strict=True)
    X, Y = np.vstack(xs), np.vstack(ys)
    segments = [len(x) for x in xs]
    D = Y - X[:, :3]  # displacement target
    return {"X": X, "Y": Y, "D": D, "segments": segments,
            "x_mean": X.mean(0), "x_std": X.std(0), "y_mean": Y.mean(0), "y_std": Y.std(0),
            "d_mean": D.mean(0), "d_std": D.std(0)}


def _train(fl: dict[str, Any], hidden: list[int], output_memory: bool, target: str = "position",
           gamma: float | None = 1.0) -> snmnn.SNMNN:
    Xs = (fl["X"] - fl["x_mean"]) / fl["x_std"]
    T = fl["Y"] if target == "position" else fl["D"]
    m, s = (fl["y_mean"], fl["y_std"]) if target == "position" else (fl["d_mean"], fl["d_std"])
    net = snmnn.SNMNN(n_inputs=11, n_outputs=3, hidden=hidden, gamma=gamma,
                      output_memory=output_memory, seed=3)
    net.fit(Xs, (T - m) / s, epochs=2, lr=1e-3, lr_memory=1e-4, segments=fl["segments"])
    if output_memory:
        w = net.weights()
        assert np.any(w["c"] != 0.0)  # the output feedback is exercised
    return net


def _reference(net: snmnn.SNMNN, fl: dict[str, Any], target: str = "position") -> np.ndarray:
    """What the Python pipeline predicts: numpy scaling around the Rust model."""
    Xs = (fl["X"] - fl["x_mean"]) / fl["x_std"]
    ys = net.predict(Xs, segments=fl["segments"])
    if target == "position":
        return ys * fl["y_std"] + fl["y_mean"]
    return fl["X"][:, :3] + (ys * fl["d_std"] + fl["d_mean"])


# -- compiling and running -----------------------------------------------------
def _compile(tmp: Path, sources: dict[str, str], exe: str = "prog") -> Path:
    for fname, text in sources.items():
        (tmp / fname).write_text(text)
    out = tmp / exe
    cmd = [str(CC), *CFLAGS, "-I", str(tmp), *[str(tmp / f) for f in sources if f.endswith(".c")],
           "-o", str(out), "-lm"]
    res = subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, f"{' '.join(cmd)}\n{res.stderr}"
    assert res.stderr.strip() == "", res.stderr  # no warning of any kind
    return out


def _run_stream(exe: Path, X: np.ndarray, segments: list[int] | None, n_out: int,
                resets: np.ndarray | None = None, feedback: np.ndarray | None = None) -> tuple[np.ndarray, str]:
    flags = np.zeros(len(X))
    if resets is not None:
        flags[resets] = 1.0
    elif segments is not None:
        flags[np.concatenate([[0], np.cumsum(segments)[:-1]]).astype(int)] = 1.0
    if feedback is not None:
        flags[feedback] += 2.0
    rec = np.hstack([flags[:, None], X]).astype("<f8")
    res = subprocess.run([str(exe)], input=rec.tobytes(), capture_output=True, timeout=60, check=False)
    assert res.returncode == 0, res.stderr.decode()
    out = np.frombuffer(res.stdout, dtype="<f8")
    assert out.size == len(X) * n_out, f"driver wrote {out.size} values for {len(X)} records"
    return out.reshape(len(X), n_out), res.stderr.decode()


def _build_driver(tmp: Path, info: CExport) -> Path:
    src = DRIVER.format(name=info.name, NAME=info.name.upper(), header=info.path.name)
    return _compile(tmp, {"driver.c": src})


def _export_estimator_like(net: snmnn.SNMNN, fl: dict[str, Any], path: Path, dtype: str,
                           target: str = "position") -> CExport:
    if target == "position":
        return net.export_c(path, dtype, input_mean=fl["x_mean"], input_std=fl["x_std"],
                            output_mean=fl["y_mean"], output_std=fl["y_std"])
    return net.export_c(path, dtype, input_mean=fl["x_mean"], input_std=fl["x_std"],
                        output_mean=fl["d_mean"], output_std=fl["d_std"], output_offset_input=[0, 1, 2])


NETS = [pytest.param([100], True, id="11-100-3-outmem"),
        pytest.param([100], False, id="11-100-3"),
        pytest.param([16, 8], True, id="11-16-8-3-outmem"),
        pytest.param([16, 8], False, id="11-16-8-3")]


# -- agreement over whole real flights -----------------------------------------
@needs_cc
@pytest.mark.parametrize(("hidden", "output_memory"), NETS)
def test_float64_header_matches_rust_over_real_flights(tmp_path: Path, flights: dict[str, Any],
                                                       hidden: list[int], output_memory: bool) -> None:
    net = _train(flights, hidden, output_memory)
    info = _export_estimator_like(net, flights, tmp_path / "net64.h", "float64")
    exe = _build_driver(tmp_path, info)
    got, err = _run_stream(exe, flights["X"], flights["segments"], 3)
    want = _reference(net, flights)
    assert np.std(want, axis=0).min() > 1e-3  # a real, moving track, not a constant
    assert np.max(np.abs(got - want)) <= 1e-12
    state_sizeof, state_def, weight_def = (int(v) for v in err.split())
    assert state_sizeof == state_def == info.state_bytes
    assert weight_def == info.weight_bytes


@needs_cc
@pytest.mark.parametrize(("hidden", "output_memory"), NETS)
def test_float32_header_within_1e4_m_over_real_flights(tmp_path: Path, flights: dict[str, Any],
                                                       hidden: list[int], output_memory: bool) -> None:
    net = _train(flights, hidden, output_memory)
    info = _export_estimator_like(net, flights, tmp_path / "net32.h", "float32")
    assert info.state_bytes * 2 == _export_estimator_like(net, flights, tmp_path / "x.h", "float64").state_bytes
    exe = _build_driver(tmp_path, info)
    got, _ = _run_stream(exe, flights["X"], flights["segments"], 3)
    want = _reference(net, flights)
    diff = np.max(np.abs(got - want))
    assert diff <= 1e-4
    assert diff > 0.0  # really single precision (a float64 path would be exact)


@needs_cc
@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_delta_target_adds_previous_position(tmp_path: Path, flights: dict[str, Any], dtype: str) -> None:
    net = _train(flights, [100], True, target="delta")
    info = _export_estimator_like(net, flights, tmp_path / "delta.h", dtype, target="delta")
    got, _ = _run_stream(_build_driver(tmp_path, info), flights["X"], flights["segments"], 3)
    want = _reference(net, flights, target="delta")
    assert np.max(np.abs(got - want)) <= (1e-12 if dtype == "float64" else 1e-4)


@needs_cc
def test_unscaled_export_and_single_layer(tmp_path: Path, flights: dict[str, Any]) -> None:
    """No scaling: the C step is the network on the values it is given (L = 1 too)."""
    Xs = (flights["X"] - flights["x_mean"]) / flights["x_std"]
    for hidden in ([], [32]):
        net = _train(flights, hidden, True, gamma=None)
        info = net.export_c(tmp_path / f"raw{len(hidden)}.h", name=f"raw{len(hidden)}")
        assert not info.standardised
        sub = tmp_path / f"d{len(hidden)}"
        sub.mkdir()
        shutil.copy(info.path, sub / info.path.name)
        got, _ = _run_stream(_build_driver(sub, info), Xs, flights["segments"], 3)
        want = net.predict(Xs, segments=flights["segments"])
        assert np.max(np.abs(got - want)) <= 1e-12


@needs_cc
def test_segment_reset_is_observable(tmp_path: Path, flights: dict[str, Any]) -> None:
    """Skipping the reset at the second flight changes the output: the
    agreement tests would catch a broken reset."""
    net = _train(flights, [100], True)
    info = _export_estimator_like(net, flights, tmp_path / "net.h", "float64")
    exe = _build_driver(tmp_path, info)
    one_reset, _ = _run_stream(exe, flights["X"], None, 3, resets=np.array([0]))
    want = _reference(net, flights)
    k = flights["segments"][0]
    assert np.max(np.abs(one_reset[:k] - want[:k])) <= 1e-12
    assert np.max(np.abs(one_reset[k:] - want[k:])) > 1e-9


# -- the header as C -------------------------------------------------------------
def _small_net(hidden: tuple[int, ...] = (6,), output_memory: bool = True, seed: int = 0) -> snmnn.SNMNN:
    return snmnn.SNMNN(n_inputs=4, n_outputs=2, hidden=hidden, gamma=1.0,
                       output_memory=output_memory, seed=seed)


@needs_cc
def test_two_translation_units_and_two_networks_link(tmp_path: Path) -> None:
    """Every file may include the header; one defines the implementation.
    Two networks with different prefixes live in one program."""
    a, b = _small_net(seed=1), _small_net(hidden=(3, 5), output_memory=False, seed=2)
    a.export_c(tmp_path / "net_a.h", name="net_a")
    b.export_c(tmp_path / "net_b.h", "float32", name="net_b")
    impl = "#define NET_A_IMPLEMENTATION\n#include \"net_a.h\"\n#define NET_B_IMPLEMENTATION\n#include \"net_b.h\"\n"
    user = r"""
#include <stdio.h>
#include "net_a.h"
#include "net_a.h" /* twice: the include guard holds */
#include "net_b.h"
int main(void)
{
    net_a_state sa;
    net_b_state sb;
    double xa[NET_A_N_IN] = {0.5, -0.25, 1.0, 0.0}, ya[NET_A_N_OUT];
    float xb[NET_B_N_IN] = {0.5f, -0.25f, 1.0f, 0.0f}, yb[NET_B_N_OUT];
    int k;
    net_a_init(&sa);
    net_b_init(&sb);
    for (k = 0; k < 3; ++k) {
        net_a_step(&sa, xa, ya);
        net_b_step(&sb, xb, yb);
        printf("%.17g %.17g %.9g %.9g\n", ya[0], ya[1], (double)yb[0], (double)yb[1]);
    }
    return 0;
}
"""
    exe = _compile(tmp_path, {"impl.c": impl, "main.c": user})
    res = subprocess.run([str(exe)], capture_output=True, text=True, timeout=30, check=True)
    got = np.array([[float(v) for v in line.split()] for line in res.stdout.splitlines()])
    x = np.array([[0.5, -0.25, 1.0, 0.0]] * 3)
    assert np.max(np.abs(got[:, :2] - a.predict(x))) <= 1e-12
    assert np.max(np.abs(got[:, 2:] - b.predict(x))) <= 1e-5


@needs_cc
def test_header_without_implementation_compiles_alone(tmp_path: Path) -> None:
    _small_net().export_c(tmp_path / "n.h")
    src = '#include "n.h"\nint use(snmnn_state *s);\nint use(snmnn_state *s) { return (int)sizeof(*s); }\n'
    (tmp_path / "u.c").write_text(src)
    res = subprocess.run([str(CC), *CFLAGS, "-c", str(tmp_path / "u.c"), "-o", str(tmp_path / "u.o")],
                         capture_output=True, text=True, timeout=60, check=False)
    assert res.returncode == 0 and res.stderr == "", res.stderr


@needs_cc
def test_wrong_footprint_define_fails_to_compile(tmp_path: Path) -> None:
    """The header checks its documented footprint at compile time."""
    text, info = render_c(_small_net())
    broken = text.replace(f"#define SNMNN_WEIGHT_BYTES {info['weight_bytes']}",
                          f"#define SNMNN_WEIGHT_BYTES {info['weight_bytes'] + 8}")
    assert broken != text
    (tmp_path / "snmnn.h").write_text(broken)
    src = DRIVER.format(name="snmnn", NAME="SNMNN", header="snmnn.h")
    (tmp_path / "d.c").write_text(src)
    res = subprocess.run([str(CC), *CFLAGS, "-c", str(tmp_path / "d.c"), "-o", str(tmp_path / "d.o")],
                         capture_output=True, text=True, timeout=60, check=False)
    assert res.returncode != 0


_ALLOWED_CALLS = {"tanh", "tanhf", "sizeof", "defined", "for", "if", "while", "return"}


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_header_is_dependency_free(tmp_path: Path, dtype: str) -> None:
    net = _small_net(hidden=(5, 4))
    info = net.export_c(tmp_path / "h.h", dtype, input_mean=np.zeros(4), input_std=np.ones(4) * 2,
                        output_mean=[0.0, 1.0], output_std=[1.0, 3.0])
    text = info.path.read_text()
    assert text.isascii()
    includes = re.findall(r"#include\s*<([^>]+)>", text)
    assert sorted(includes) == ["math.h", "stddef.h", "stdint.h"]
    assert '#include "' not in text
    code = re.sub(r"/\*.*?\*/", "", text, flags=re.DOTALL)
    called = set(re.findall(r"\b([A-Za-z_]\w*)\s*\(", code))
    own = {f"snmnn_{f}" for f in ("init", "reset", "step")}
    assert called - own - _ALLOWED_CALLS == set(), called
    assert ("tanhf" in called) == (dtype == "float32")
    assert ("tanh" in called) == (dtype == "float64")
    for word in ("malloc", "calloc", "free", "alloca", "static int", "goto"):
        assert word not in code
    # footprint: every constant array once, state = r and n of every level
    size = 4 if dtype == "float32" else 8
    n_params = sum(v.size for k, v in net.weights().items() if k[0] in "WQbac" and not k.startswith("u"))
    assert info.weight_bytes == (n_params + 2 * 4 + 2 * 2) * size
    assert info.state_bytes == 2 * (4 + 5 + 4 + 2) * size
    assert f"#define SNMNN_WEIGHT_BYTES {info.weight_bytes}" in text
    assert f"#define SNMNN_STATE_BYTES {info.state_bytes}" in text
    assert f"= {net.lipschitz_bound():.9g}" in text
    assert snmnn.__version__ in text


def test_export_is_deterministic_and_tracks_weights(tmp_path: Path) -> None:
    net = _small_net()
    p1, p2 = tmp_path / "a.h", tmp_path / "b.h"
    net.export_c(p1)
    net.export_c(p2)
    assert p1.read_bytes().replace(b"a.h", b"b.h") == p2.read_bytes()
    w = net.weights()
    w["b1"] = w["b1"] + 1e-3
    net.set_weights(w)
    net.export_c(p2)
    digest = re.compile(rb'WEIGHT_DIGEST "([0-9a-f]+)"')
    d1, d2 = digest.search(p1.read_bytes()), digest.search(p2.read_bytes())
    assert d1 is not None and d2 is not None and d1.group(1) != d2.group(1)


def test_float_literals_round_trip_exactly(tmp_path: Path) -> None:
    net = _small_net()
    for dtype, np_type in (("float64", np.float64), ("float32", np.float32)):
        text = net.export_c(tmp_path / f"{dtype}.h", dtype).path.read_text()
        body = text.split("static const snmnn_real snmnn_W1[6][4] = {", 1)[1].split("};", 1)[0]
        # parse as the C compiler does: the decimal rounded once to the real type
        vals = np.array([np_type(v.rstrip("f")) for v in re.findall(r"[-+0-9.e]+f?", body)])
        want = net.weights()["W1"].astype(np_type).reshape(-1)
        assert vals.size == want.size
        np.testing.assert_array_equal(vals, want)


# -- bad arguments ------------------------------------------------------------------
@pytest.mark.parametrize(("kwargs", "exc", "word"), [
    ({"dtype": "float16"}, ValueError, "dtype"),
    ({"dtype": 32}, ValueError, "dtype"),
    ({"name": "2net"}, ValueError, "name"),
    ({"name": "int"}, ValueError, "name"),
    ({"name": "a-b"}, ValueError, "name"),
    ({"input_mean": np.zeros(4)}, ValueError, "input_std"),
    ({"output_std": np.ones(2)}, ValueError, "output_mean"),
    ({"input_mean": np.zeros(3), "input_std": np.ones(3)}, ValueError, "input_mean"),
    ({"input_mean": np.zeros(4), "input_std": np.array([1.0, 0.0, 1.0, 1.0])}, ValueError, "input_std"),
    ({"input_mean": [0, 0, np.nan, 0], "input_std": np.ones(4)}, ValueError, "input_mean"),
    ({"output_mean": ["a", "b"], "output_std": [1, 1]}, TypeError, "output_mean"),
    ({"output_offset_input": [0, 4]}, ValueError, "output_offset_input"),
    ({"output_offset_input": [0]}, ValueError, "output_offset_input"),
    ({"output_offset_input": [0.5, 1]}, ValueError, "output_offset_input"),
])
def test_bad_arguments_name_the_argument(tmp_path: Path, kwargs: dict[str, Any], exc: type, word: str) -> None:
    with pytest.raises(exc, match=word):
        export_c(_small_net(), tmp_path / "x.h", **kwargs)
    assert not (tmp_path / "x.h").exists()


def test_missing_folder_names_path(tmp_path: Path) -> None:
    with pytest.raises(OSError, match="path"):
        _small_net().export_c(tmp_path / "no" / "such" / "x.h")
    with pytest.raises(OSError, match="path"):
        _small_net().export_c(tmp_path)


# -- the estimator's pipeline ----------------------------------------------------
@needs_cc
@pytest.mark.parametrize("target", ["position", "delta"])
def test_estimator_export_teacher_and_free_over_real_flights(tmp_path: Path, crazyflie_files: list[Path],
                                                             target: str) -> None:
    """Estimator.export_c: raw features in, metres out, as Estimator.predict
    in teacher mode and in free mode (own output fed back after an outage)."""
    from snmnn import features as F
    from snmnn.estimator import prepare_log

    by_name = {p.name: p for p in crazyflie_files}
    if any(f not in by_name for f in FLIGHTS):
        pytest.skip(f"Crazyflie flights {FLIGHTS} not found")
    logs = [snmnn.load_log(by_name[f]) for f in FLIGHTS]
    est = snmnn.Estimator(gamma=1.0, hidden=[100], target=target, rate_hz=RATE_HZ, seed=1)
    est.fit(logs, epochs=2, progress=False)
    log = logs[1]
    X, _ = F.make_xy(prepare_log(log, RATE_HZ), est.features, est.target)
    t = np.asarray(prepare_log(log, RATE_HZ).t)
    j0 = len(t) // 2  # outage after sample j0: rows j0 + 1.. feed back
    outage = float(t[j0])
    teacher = est.predict(log, mode="teacher").pos
    free = est.predict(log, mode="free", outage_start=outage).pos
    assert np.max(np.abs(free[j0 + 1:] - teacher[j0 + 1:])) > 1e-6  # free mode really differs
    for dtype, tol in (("float64", 1e-12), ("float32", 1e-4)):
        sub = tmp_path / dtype
        sub.mkdir()
        info = est.export_c(sub / "est.h", dtype)
        text = info.path.read_text()
        assert f"target '{target}'" in text and "prev_x" in text
        exe = _build_driver(sub, info)
        got_t, _ = _run_stream(exe, X, [len(X)], 3)
        assert np.max(np.abs(got_t - teacher)) <= tol
        got_f, _ = _run_stream(exe, X, [len(X)], 3, feedback=np.arange(j0 + 1, len(X)))
        assert np.max(np.abs(got_f - free)) <= tol


def test_estimator_export_needs_fitting(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError, match="fit"):
        snmnn.Estimator(hidden=[4]).export_c(tmp_path / "e.h")
