"""Instructions per step of the exported C header and of the Rust core.

Counts instructions with valgrind's callgrind (deterministic, unlike wall
time) for an 11-100-3 SN-MNN with output memory, trained briefly on real
Crazyflie flights and streamed over another real flight's raw inputs:

* (a) the C driver ``benches/callgrind/step_cost.c`` calling ``snmnn_step`` of
  a float32 and of a float64 header (standardisation folded in), gcc -O2;
* (b) the Rust driver ``examples/step_cost.rs`` calling ``Mnn::step`` with
  the same scaling around it (cargo --release).

Each program runs N1 and N2 steps; (Ir(N2) - Ir(N1)) / (N2 - N1) is the cost
of one step with start-up (loading, file reading) cancelled. A second pair of
runs with ``--toggle-collect=*tanh*`` counts the instructions spent inside
libm's tanh/tanhf. The microseconds on a 216 MHz Cortex-M7 are an estimate:
cycles = instructions x an assumed CPI (printed), and x86-64 instruction
counts only approximate ARMv7E-M (Thumb-2 + FPv5) counts.

    python benches/bench_cexport.py            # or: python benches/bench.py cexport

Needs valgrind, a C compiler and cargo; the real flights are read from
``$SNMNN_DATA`` or ``<repo root>/../shared/data`` (synthetic inputs otherwise,
said so in the output).
"""

from __future__ import annotations

import os
import re
import shutil
import struct
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import snmnn

REPO = Path(__file__).resolve().parent.parent
N1, N2 = 2_000, 12_000
M7_HZ = 216e6
#: Assumed cycles per instruction on a Cortex-M7 (dual-issue, FPU, code and
#: weights in TCM or cached flash). 1.0 is the nominal figure; the band below
#: brackets stalls on flash wait states (high) and dual issue (low).
CPI = 1.0
CPI_BAND = (0.7, 1.5)
TRAIN_FLIGHTS = ("jana00", "jana02", "jana03", "jana10")
STREAM_FLIGHT = "jana01"
RATE_HZ = 50.0


def _data_dir() -> Path | None:
    env = os.environ.get("SNMNN_DATA")
    candidates = [Path(env)] if env else []
    candidates.append(REPO / ".." / "shared" / "data")
    git = REPO / ".git"
    if git.is_file():  # a worktree: also try the main checkout's neighbour
        text = git.read_text().strip()
        if text.startswith("gitdir:"):
            candidates.append(Path(text.split(":", 1)[1].strip()).parents[2] / ".." / "shared" / "data")
    for c in candidates:
        if (c / "crazyflie" / "brushed").is_dir():
            return (c / "crazyflie" / "brushed").resolve()
    return None


def _flight_x(path: Path) -> tuple[np.ndarray, np.ndarray]:
    log = snmnn.load_log(path).resample(RATE_HZ)
    pos = np.asarray(log.pos, dtype=np.float64)
    x = np.hstack([pos[:-1], np.asarray(log.rpm)[1:] / float(log.omega_max), np.asarray(log.quat)[1:]])
    return x, pos[1:]


def _data() -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray, str]:
    folder = _data_dir()
    if folder is not None and all((folder / f).is_file() for f in (*TRAIN_FLIGHTS, STREAM_FLIGHT)):
        xs, ys = zip(*(_flight_x(folder / f) for f in TRAIN_FLIGHTS), strict=True)
        stream, _ = _flight_x(folder / STREAM_FLIGHT)
        return list(xs), list(ys), stream, f"real Crazyflie flights ({', '.join(TRAIN_FLIGHTS)}; stream {STREAM_FLIGHT})"
    rng = np.random.default_rng(0)
    xs, ys = [], []
    for _ in range(3):
        pos = np.cumsum(rng.normal(scale=0.01, size=(1000, 3)), axis=0)
        x = np.hstack([pos[:-1], 0.8 + 0.05 * rng.normal(size=(999, 4)), rng.normal(size=(999, 4))])
        xs.append(x)
        ys.append(pos[1:])
    return xs, ys, xs[0], "SYNTHETIC inputs (real flights not found)"


def _callgrind(cmd: list[str], extra: list[str] | None = None) -> int:
    full = ["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null", *(extra or []), *cmd]
    res = subprocess.run(full, capture_output=True, text=True, check=True)
    m = re.search(r"Collected\s*:\s*(\d+)", res.stderr)
    if m is None:
        raise RuntimeError(f"no callgrind summary in:\n{res.stderr}")
    return int(m.group(1))


def _per_step(cmd: list[str], extra: list[str] | None = None) -> float:
    a = _callgrind([*cmd, str(N1)], extra)
    b = _callgrind([*cmd, str(N2)], extra)
    return (b - a) / (N2 - N1)


def _write_weights(net: snmnn.SNMNN, path: Path, x_mean: np.ndarray, x_std: np.ndarray,
                   y_mean: np.ndarray, y_std: np.ndarray) -> None:
    """The weight file of examples/step_cost.rs (its doc comment has the layout)."""
    cfg = net.config
    sizes = [cfg["n_inputs"], *cfg["hidden"], cfg["n_outputs"]]
    w = net.weights()
    parts = [struct.pack(f"<{len(sizes) + 2}I", len(sizes), *sizes, int(cfg["output_memory"]))]
    arrays = []
    for l in range(1, len(sizes)):
        arrays += [w[f"W{l}"], w[f"Q{l}"], w[f"b{l}"]]
    arrays += [w[f"a{l}"] for l in range(len(sizes))] + [w["c"], x_mean, x_std, y_mean, y_std]
    parts += [np.ascontiguousarray(a, dtype="<f8").tobytes() for a in arrays]
    path.write_bytes(b"".join(parts))


def _tool(name: str) -> str | None:
    return shutil.which(name)


def main() -> None:
    cc = _tool("cc") or _tool("gcc") or _tool("clang")
    missing = [n for n, p in (("valgrind", _tool("valgrind")), ("a C compiler", cc), ("cargo", _tool("cargo")))
               if p is None]
    if missing:
        print(f"skipped: {', '.join(missing)} not found")
        return
    xs, ys, stream, source = _data()
    X, Y = np.vstack(xs), np.vstack(ys)
    x_mean, x_std, y_mean, y_std = X.mean(0), X.std(0), Y.mean(0), Y.std(0)
    net = snmnn.SNMNN(n_inputs=11, n_outputs=3, hidden=[100], gamma=1.0, output_memory=True, seed=0)
    net.fit((X - x_mean) / x_std, (Y - y_mean) / y_std, epochs=3, segments=[len(x) for x in xs])

    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        inputs = tmp / "inputs.bin"
        inputs.write_bytes(struct.pack("<I", len(stream)) + np.ascontiguousarray(stream, dtype="<f8").tobytes())
        weights = tmp / "weights.bin"
        _write_weights(net, weights, x_mean, x_std, y_mean, y_std)

        progs: dict[str, list[str]] = {}
        foot: dict[str, tuple[int, int]] = {}
        cflags = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic"]
        for dtype in ("float32", "float64"):
            info = net.export_c(tmp / f"snmnn_{dtype}.h", dtype, input_mean=x_mean, input_std=x_std,
                                output_mean=y_mean, output_std=y_std)
            foot[dtype] = (info.weight_bytes, info.state_bytes)
            exe = tmp / f"step_cost_{dtype}"
            subprocess.run([cc, *cflags, f'-DNET_HEADER="{info.path.name}"', "-I", str(tmp),
                            str(REPO / "benches" / "callgrind" / "step_cost.c"), "-o", str(exe), "-lm"],
                           check=True)
            progs[f"C {dtype} (snmnn_step, gcc -O2)"] = [str(exe), str(inputs)]
        subprocess.run(["cargo", "build", "--quiet", "--release", "--example", "step_cost"], cwd=REPO, check=True)
        target = Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
        rust = target / "release" / "examples" / "step_cost"
        progs["Rust f64 (Mnn::step, --release)"] = [str(rust), str(weights), str(inputs)]

        sums = {k: float(subprocess.run([*cmd, str(N2)], capture_output=True, text=True, check=True).stdout)
                for k, cmd in progs.items()}
        rows = []
        for label, cmd in progs.items():
            total = _per_step(cmd)
            in_tanh = _per_step(cmd, ["--toggle-collect=*tanh*"])
            rows.append((label, total, in_tanh))

    print(f"11-100-3 SN-MNN (output memory, gamma=1), inputs: {source}")
    cc_version = subprocess.run([cc, "--version"], capture_output=True, text=True, check=False).stdout
    print(f"callgrind instructions per step = (Ir(N={N2}) - Ir(N={N1})) / {N2 - N1}; "
          f"x86-64, {sys.platform}, {cc_version.splitlines()[0] if cc_version else cc}")
    print(f"{'':34s} {'instr/step':>11s} {'in tanh':>9s} {'M7 us @CPI ' + str(CPI):>15s} "
          f"{'band CPI ' + str(CPI_BAND[0]) + '-' + str(CPI_BAND[1]):>20s}")
    for label, total, in_tanh in rows:
        us = total * CPI / M7_HZ * 1e6
        lo, hi = (total * c / M7_HZ * 1e6 for c in CPI_BAND)
        print(f"  {label:32s} {total:11,.0f} {in_tanh:9,.0f} {us:15.1f} {lo:12.1f} - {hi:5.1f}")
    print(f"Cortex-M7 estimate: {M7_HZ / 1e6:.0f} MHz, {CPI} cycles per instruction assumed; x86-64 counts "
          "only approximate Thumb-2/FPv5 counts; float64 needs an M7 with the double-precision FPU.")
    ref = sums["Rust f64 (Mnn::step, --release)"]
    for k, v in sums.items():
        print(f"  output checksum over {N2} steps, {k:32s} {v: .12e}  (rel. diff to Rust {abs(v - ref) / abs(ref):.1e})")
    for dtype, (wb, sb) in foot.items():
        print(f"footprint {dtype}: weights {wb} bytes, state {sb} bytes")


if __name__ == "__main__":
    main()
