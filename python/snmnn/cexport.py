"""Export a trained SN-MNN as one dependency-free C99 header.

The header carries the weights as ``static const`` arrays, a state struct and
an ``init`` / ``reset`` / ``step`` API that computes exactly the forward step
of the Rust core (SPEC §2), in the same order of floating-point operations,
so a float64 export agrees with ``SNMNN.predict`` to rounding (the tests hold
it to 1e-12 over whole real flights). It needs ``<stdint.h>``, ``<stddef.h>``
and ``<math.h>`` for ``tanh``/``tanhf`` only: no allocation, no recursion, no
other library call, every loop of fixed length.

When the standardisation of an estimator is given, it is folded into the C
API: the flight controller feeds raw features in SI units and gets metres::

    x_std = (x - input_mean) / input_std        (the same division as numpy)
    y     = y_std * output_std + output_mean    (+ x[output_offset_input], target "delta")

The header uses the single-header pattern: every translation unit may include
it for the declarations; exactly one defines ``<NAME>_IMPLEMENTATION`` before
including it, which emits the weights (once, in flash) and the functions. See
``docs/flight_controller.md``.

Example:
    >>> net.export_c("snmnn_net.h", dtype="float32")       # doctest: +SKIP
"""

from __future__ import annotations

import hashlib
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["DTYPES", "CExport", "export_c", "render_c"]

#: Supported real types of the generated code and their byte sizes.
DTYPES = {"float32": 4, "float64": 8}

_C_KEYWORDS = frozenset((
    "auto", "break", "case", "char", "const", "continue", "default", "do", "double", "else", "enum",
    "extern", "float", "for", "goto", "if", "inline", "int", "long", "register", "restrict", "return",
    "short", "signed", "sizeof", "static", "struct", "switch", "typedef", "union", "unsigned", "void",
    "volatile", "while", "_Bool", "_Complex", "_Imaginary"))
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


@dataclass(frozen=True)
class CExport:
    """What :func:`export_c` wrote.

    Attributes:
        path: the header file.
        name: the C prefix of every symbol (``<name>_step``, ``<NAME>_N_IN``).
        dtype: ``"float32"`` or ``"float64"``.
        sizes: level widths N_0..N_L.
        weight_bytes: bytes of every constant array (weights, memory
            coefficients, scaling): the flash the network takes.
        state_bytes: ``sizeof(<name>_state)``: the RAM one instance takes.
        standardised: whether the input/output scaling is folded in.
    """

    path: Path
    name: str
    dtype: str
    sizes: tuple[int, ...]
    weight_bytes: int
    state_bytes: int
    standardised: bool


def _check_name(name: Any) -> str:
    if not isinstance(name, str) or not _IDENT.match(name) or name in _C_KEYWORDS or name.startswith("__"):
        raise ValueError(f"name: expected a C identifier such as 'snmnn' (letters, digits, '_'), got {name!r}")
    return name


def _check_dtype(dtype: Any) -> str:
    if not isinstance(dtype, str) or dtype not in DTYPES:
        raise ValueError(f"dtype: expected 'float32' or 'float64', got {dtype!r}")
    return dtype


def _vector(arg: str, value: Any, n: int, positive: bool = False) -> np.ndarray | None:
    if value is None:
        return None
    try:
        v = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise TypeError(f"{arg}: expected a sequence of {n} numbers, got {type(value).__name__}") from None
    if v.shape != (n,):
        raise ValueError(f"{arg}: expected shape ({n},), got {np.shape(value)}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{arg}: every value must be finite")
    if positive and not np.all(v > 0):
        raise ValueError(f"{arg}: every standard deviation must be > 0")
    return v


def _pair(mean_arg: str, std_arg: str, mean: Any, std: Any, n: int) -> tuple[np.ndarray, np.ndarray] | None:
    if (mean is None) != (std is None):
        missing = std_arg if std is None else mean_arg
        raise ValueError(f"{missing}: {mean_arg} and {std_arg} must be given together")
    m = _vector(mean_arg, mean, n)
    s = _vector(std_arg, std, n, positive=True)
    return None if m is None or s is None else (m, s)


def _offsets(value: Any, n_in: int, n_out: int) -> list[int] | None:
    if value is None:
        return None
    try:
        idx = [int(i) for i in value]
        exact = all(int(i) == i and not isinstance(i, bool) for i in value)
    except (TypeError, ValueError):
        raise TypeError(f"output_offset_input: expected {n_out} input indices, got {value!r}") from None
    if not exact or len(idx) != n_out or any(not 0 <= i < n_in for i in idx):
        raise ValueError(f"output_offset_input: expected {n_out} integer input indices in [0, {n_in}), "
                         f"got {list(value)!r}")
    return idx


class _Fmt:
    """Literal formatting for one real type (exact round trip of every value)."""

    def __init__(self, dtype: str) -> None:
        self.f32 = dtype == "float32"
        self.ctype = "float" if self.f32 else "double"
        self.tanh = "tanhf" if self.f32 else "tanh"
        self.one = "1.0f" if self.f32 else "1.0"

    def lit(self, v: float) -> str:
        if self.f32:
            # 9 significant digits round-trip every float32 exactly.
            return f"{float(np.float32(v)):.8e}f"
        return repr(float(v))  # shortest string that round-trips the double

    def values(self, arr: np.ndarray, indent: str) -> str:
        items = [self.lit(v) for v in np.asarray(arr, dtype=np.float64).reshape(-1)]
        lines, line = [], ""
        for it in items:
            piece = it + ","
            if line and len(line) + 1 + len(piece) > 96:
                lines.append(line)
                line = piece
            else:
                line = f"{line} {piece}" if line else piece
        if line:
            lines.append(line)
        return "\n".join(indent + ln for ln in lines)


def _weight_digest(params: dict[str, np.ndarray], keys: Sequence[str]) -> str:
    h = hashlib.sha256()
    for k in keys:
        a = np.ascontiguousarray(params[k], dtype="<f8")
        h.update(k.encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


def render_c(net: Any, *, dtype: str = "float64", name: str = "snmnn",
             input_mean: Any = None, input_std: Any = None,
             output_mean: Any = None, output_std: Any = None,
             output_offset_input: Sequence[int] | None = None,
             description: str | None = None, filename: str | None = None) -> tuple[str, dict[str, Any]]:
    """The header text of :func:`export_c` and its footprint, without writing.

    Returns:
        (text, info) where info has ``sizes``, ``weight_bytes``,
        ``state_bytes`` and ``standardised``.
    """
    from snmnn import __version__

    dtype = _check_dtype(dtype)
    name = _check_name(name)
    cfg = net.config
    params = net.weights()
    sizes = [int(cfg["n_inputs"]), *[int(h) for h in cfg["hidden"]], int(cfg["n_outputs"])]
    big_l = len(sizes) - 1
    n_in, n_out = sizes[0], sizes[-1]
    out_mem = bool(cfg["output_memory"])
    xs = _pair("input_mean", "input_std", input_mean, input_std, n_in)
    ys = _pair("output_mean", "output_std", output_mean, output_std, n_out)
    offs = _offsets(output_offset_input, n_in, n_out)
    if description is not None and ("*/" in description or not description.isprintable()):
        raise ValueError("description: must be printable text without '*/'")

    if filename is None or "*/" in filename or not filename.isprintable():
        filename = f"{name}.h"
    fmt = _Fmt(dtype)
    real = f"{name}_real"
    up = name.upper()
    size = DTYPES[dtype]

    # constant arrays: (C name, shape, values, comment)
    consts: list[tuple[str, tuple[int, ...], np.ndarray, str]] = []
    keys: list[str] = []
    for l in range(1, big_l + 1):
        shape = (sizes[l], sizes[l - 1])
        act = "tanh" if l < big_l else "identity"
        consts.append((f"{name}_W{l}", shape, params[f"W{l}"], f"W^{l}: level {l - 1} -> {l} ({act}), row-major"))
        consts.append((f"{name}_Q{l}", shape, params[f"Q{l}"], f"Q^{l}: memory of level {l - 1} -> {l}, row-major"))
        consts.append((f"{name}_b{l}", (sizes[l],), params[f"b{l}"], f"b^{l}"))
        keys += [f"W{l}", f"Q{l}", f"b{l}"]
    mem_levels = list(range(big_l + 1)) if out_mem else list(range(big_l))
    for l in mem_levels:
        consts.append((f"{name}_a{l}", (sizes[l],), params[f"a{l}"], f"a^{l}: memory coefficients of level {l}"))
        keys.append(f"a{l}")
    if out_mem:
        consts.append((f"{name}_c", (n_out,), params["c"], "c: output memory feedback, y = n^L + c * r^L"))
        keys.append("c")
    if xs is not None:
        consts.append((f"{name}_in_mean", (n_in,), xs[0], "input standardisation: mean (raw units)"))
        consts.append((f"{name}_in_std", (n_in,), xs[1], "input standardisation: standard deviation"))
    if ys is not None:
        consts.append((f"{name}_out_mean", (n_out,), ys[0], "output un-standardisation: mean (metres)"))
        consts.append((f"{name}_out_std", (n_out,), ys[1], "output un-standardisation: standard deviation"))
    n_consts = sum(int(np.prod(s)) for _, s, _, _ in consts)
    weight_bytes = n_consts * size
    state_levels = mem_levels  # r^l and n^l_{k-1} are kept for every level with memory
    state_reals = 2 * sum(sizes[l] for l in state_levels)
    state_bytes = state_reals * size

    gamma = cfg.get("gamma")
    lip = float(net.lipschitz_bound())
    norms = net.spectral_norms()
    digest = _weight_digest(params, keys)
    norm_txt = ", ".join(f"{k} {v:.6g}" for k, v in norms.items())
    arch = "-".join(str(s) for s in sizes)

    o: list[str] = []
    w = o.append
    guard = f"{up}_H"
    w("/*")
    w(f" * {filename}: a spectrally normalised memory neuron network (SN-MNN), {arch},")
    w(f" * exported by snmnn {__version__} as dependency-free C99 ({dtype}).")
    if description:
        w(f" * {description}")
    w(" *")
    w(f" * Network (snmnn SPEC section 2), levels l = 0..L, L = {big_l}:")
    w(" *   r^l = a^l * n^l_{k-1} + (1 - a^l) * r^l        memory, every level with memory")
    w(" *   n^l = tanh(W^l n^{l-1} + Q^l r^{l-1} + b^l)     l = 1..L-1 (identity at l = L)")
    if out_mem:
        w(" *   y   = n^L + c * r^L, and n^L_{k-1} := y_{k-1}   (output memory)")
    else:
        w(" *   y   = n^L                                        (no output memory)")
    w(f" * Sizes N_0..N_L = {arch}; inputs {n_in}, outputs {n_out}; output memory: {'yes' if out_mem else 'no'}.")
    w(f" * Config: gamma = {gamma}, norm = {cfg.get('norm')}, power_iterations = {cfg.get('power_iterations')}, "
      f"seed = {cfg.get('seed')}.")
    w(f" * Spectral norms: {norm_txt}.")
    w(f" * Lipschitz bound w.r.t. the current (standardised) input: prod sigma(W^l) = {lip:.9g}.")
    if xs is not None and ys is not None:
        raw = lip * float(np.max(ys[1])) / float(np.min(xs[1])) + (1.0 if offs is not None else 0.0)
        w(f" * In raw units (x in SI units, y in metres) it is at most {raw:.9g}")
        w(" * (= bound * max(out_std) / min(in_std)" + (" + 1 for the added previous position)."
                                                        if offs is not None else ")."))
    w(f" * Weight digest (sha256 of the float64 parameters, first 16 hex digits): {digest}.")
    w(" *")
    w(" * Scaling folded into the API:")
    if xs is not None:
        w(" *   x_std = (x - in_mean) / in_std      x: raw features in SI units")
    else:
        w(" *   none on the input: x is fed to the network as it is")
    if ys is not None and offs is not None:
        w(f" *   y[k] = x[off[k]] + (y_std * out_std + out_mean)[k], off = {{{', '.join(map(str, offs))}}}:"
          " a displacement added to the previous position, metres")
    elif ys is not None:
        w(" *   y = y_std * out_std + out_mean      metres")
    elif offs is not None:
        w(f" *   y[k] = x[off[k]] + y_std[k], off = {{{', '.join(map(str, offs))}}}")
    else:
        w(" *   none on the output: y is the network's output as it is")
    w(" *")
    w(" * Memory footprint:")
    w(f" *   weights  {weight_bytes} bytes ({n_consts} x {size}-byte {fmt.ctype}, static const: flash)")
    w(f" *   state    {state_bytes} bytes per instance ({state_reals} x {size}-byte {fmt.ctype}: RAM)")
    w(" *   stack    a few scalars and loop counters; no allocation, no recursion")
    w(" *")
    w(" * Usage: every file may include this header; exactly one defines")
    w(f" * {up}_IMPLEMENTATION before including it (weights and code go there).")
    w(f" *   {name}_state s; {name}_init(&s);        once")
    w(f" *   {name}_reset(&s);                      at the start of every flight/segment")
    w(f" *   {name}_step(&s, x, y);                 every sample; x and y must not overlap")
    w(" * libm: only " + fmt.tanh + " (hidden levels). Compile with -ffp-contract=off (the default")
    w(" * of gcc -std=c99) for results identical to snmnn's Rust core.")
    w(" */")
    w(f"#ifndef {guard}")
    w(f"#define {guard}")
    w("")
    w("#include <stddef.h>")
    w("#include <stdint.h>")
    w("#include <math.h>")
    w("")
    w(f'#define {up}_SNMNN_VERSION "{__version__}"')
    w(f'#define {up}_WEIGHT_DIGEST "{digest}"')
    w(f"#define {up}_N_IN {n_in}")
    w(f"#define {up}_N_OUT {n_out}")
    w(f"#define {up}_N_LAYERS {big_l}")
    for l, s in enumerate(sizes):
        w(f"#define {up}_N{l} {s}")
    w(f"#define {up}_OUTPUT_MEMORY {1 if out_mem else 0}")
    w(f"#define {up}_STANDARDISED {1 if (xs is not None or ys is not None) else 0}")
    w(f"#define {up}_REAL_BYTES {size}")
    w(f"#define {up}_WEIGHT_BYTES {weight_bytes}")
    w(f"#define {up}_STATE_BYTES {state_bytes}")
    w("")
    w(f"typedef {fmt.ctype} {real};")
    w("")
    w("/* Memory of one network instance. r<l> is the memory r^l of level l; n<l> is")
    w(" * level l's output of the previous step (the standardised input for l = 0")
    w(" * and y_(k-1), standardised, for l = L). Zero at a segment start. */")
    w("typedef struct {")
    for l in state_levels:
        w(f"    {real} r{l}[{sizes[l]}];")
    for l in state_levels:
        w(f"    {real} n{l}[{sizes[l]}];")
    w(f"}} {name}_state;")
    w("")
    w("#ifdef __cplusplus")
    w('extern "C" {')
    w("#endif")
    w(f"/* Zeroes the memory (same as {name}_reset): call once before the first step. */")
    w(f"void {name}_init({name}_state *s);")
    w("/* Zeroes the memory: call at the start of every flight or segment. */")
    w(f"void {name}_reset({name}_state *s);")
    w(f"/* One step: raw input x[{up}_N_IN] -> prediction y[{up}_N_OUT]. */")
    w(f"void {name}_step({name}_state *s, const {real} x[{up}_N_IN], {real} y[{up}_N_OUT]);")
    w("#ifdef __cplusplus")
    w("}")
    w("#endif")
    w("")
    w(f"#endif /* {guard} */")
    w("")
    impl_guard = f"{up}_IMPLEMENTATION_DONE"
    w(f"#if defined({up}_IMPLEMENTATION) && !defined({impl_guard})")
    w(f"#define {impl_guard}")
    w("")
    for cname, shape, vals, comment in consts:
        dims = "".join(f"[{d}]" for d in shape)
        w(f"/* {comment} */")
        w(f"static const {real} {cname}{dims} = {{")
        if len(shape) == 2:
            arr = np.asarray(vals, dtype=np.float64).reshape(shape)
            for i in range(shape[0]):
                w("    {")
                w(fmt.values(arr[i], "        "))
                w("    },")
        else:
            w(fmt.values(vals, "    "))
        w("};")
        w("")
    # compile-time check that the documented weight footprint is the real one
    sum_sizeof = " + ".join(f"sizeof({c})" for c, _, _, _ in consts)
    w("/* Compile-time checks of the documented footprint. */")
    w(f"typedef char {name}_check_weight_bytes[({sum_sizeof}) == {up}_WEIGHT_BYTES ? 1 : -1];")
    w(f"typedef char {name}_check_state_bytes[sizeof({name}_state) == {up}_STATE_BYTES ? 1 : -1];")
    w("")
    w(f"void {name}_reset({name}_state *s)")
    w("{")
    w("    int i;")
    for l in state_levels:
        w(f"    for (i = 0; i < {sizes[l]}; ++i) {{ s->r{l}[i] = 0; s->n{l}[i] = 0; }}")
    w("}")
    w("")
    w(f"void {name}_init({name}_state *s)")
    w("{")
    w(f"    {name}_reset(s);")
    w("}")
    w("")
    w(f"void {name}_step({name}_state *s, const {real} x[{up}_N_IN], {real} y[{up}_N_OUT])")
    w("{")
    w("    int i, j;")
    w(f"    {real} acc;")
    # hidden-level activations of the current step are written into n<l> right
    # after that level's memory was updated from it (it is not needed again)
    w("    /* memory: r^l = a^l * n^l_(k-1) + (1 - a^l) * r^l, from last step's outputs */")
    for l in state_levels:
        w(f"    for (i = 0; i < {sizes[l]}; ++i) {{")
        w(f"        s->r{l}[i] = {name}_a{l}[i] * s->n{l}[i] + ({fmt.one} - {name}_a{l}[i]) * s->r{l}[i];")
        w("    }")
    w("    /* level 0: the (standardised) input */")
    if xs is not None:
        w(f"    for (i = 0; i < {n_in}; ++i) s->n0[i] = (x[i] - {name}_in_mean[i]) / {name}_in_std[i];")
    else:
        w(f"    for (i = 0; i < {n_in}; ++i) s->n0[i] = x[i];")
    for l in range(1, big_l + 1):
        last = l == big_l
        w(f"    /* layer {l}: level {l - 1} -> {l}, {'identity' if last else 'tanh'};"
          " summed in the Rust core's order: b, then W n, then Q r */")
        w(f"    for (i = 0; i < {sizes[l]}; ++i) {{")
        w(f"        acc = {name}_b{l}[i];")
        w(f"        for (j = 0; j < {sizes[l - 1]}; ++j) acc += {name}_W{l}[i][j] * s->n{l - 1}[j];")
        w(f"        for (j = 0; j < {sizes[l - 1]}; ++j) acc += {name}_Q{l}[i][j] * s->r{l - 1}[j];")
        if not last:
            w(f"        s->n{l}[i] = {fmt.tanh}(acc);")
            w("    }")
            continue
        if out_mem:
            w(f"        acc = acc + {name}_c[i] * s->r{l}[i];   /* y_std = n^L + c * r^L */")
            w(f"        s->n{l}[i] = acc;")
        if ys is not None:
            w(f"        y[i] = acc * {name}_out_std[i] + {name}_out_mean[i];")
        else:
            w("        y[i] = acc;")
        w("    }")
    if offs is not None:
        w("    /* displacement target: add the previous position (raw inputs) */")
        for i, j in enumerate(offs):
            w(f"    y[{i}] = x[{j}] + y[{i}];")
    w("}")
    w("")
    w(f"#endif /* {up}_IMPLEMENTATION */")
    text = "\n".join(o) + "\n"
    info = {"sizes": tuple(sizes), "weight_bytes": weight_bytes, "state_bytes": state_bytes,
            "standardised": xs is not None or ys is not None}
    return text, info


def export_c(net: Any, path: str | os.PathLike[str], *, dtype: str = "float64", name: str = "snmnn",
             input_mean: Any = None, input_std: Any = None,
             output_mean: Any = None, output_std: Any = None,
             output_offset_input: Sequence[int] | None = None,
             description: str | None = None) -> CExport:
    """Writes ``net`` as a single dependency-free C99 header.

    The output is deterministic (no date in it): the same network and
    arguments give the same bytes.

    Args:
        net: a trained ``snmnn.SNMNN``.
        path: the header to write, e.g. ``"snmnn_net.h"``; its folder must exist.
        dtype: ``"float64"`` (agrees with the Rust core to rounding) or
            ``"float32"`` (single-precision FPUs such as a Cortex-M4F/M7).
        name: C prefix of every symbol: ``<name>_step``, ``<name>_state``,
            ``<NAME>_N_IN``, ``<NAME>_IMPLEMENTATION``.
        input_mean, input_std: (n_inputs,) standardisation of the inputs,
            folded in as ``(x - mean) / std``; both or neither.
        output_mean, output_std: (n_outputs,) un-standardisation of the
            outputs, ``y_std * std + mean``; both or neither.
        output_offset_input: for a displacement target (``"delta"``), the
            n_outputs input indices whose raw values are added to the output
            (the previous position, ``[0, 1, 2]`` for the paper's features).
        description: one line of text for the header's comment block.

    Returns:
        A :class:`CExport` with the footprint (bytes of weights, of state).

    Raises:
        ValueError: dtype, name, or a scaling argument is invalid (the
            message names it).
        TypeError: a scaling argument is not numeric.
        FileNotFoundError: path's folder does not exist.
    """
    dtype = _check_dtype(dtype)
    name = _check_name(name)
    try:
        target = Path(os.fspath(path))
    except TypeError:
        raise TypeError(f"path: expected a file path, got {type(path).__name__}") from None
    parent = target.parent if str(target.parent) else Path(".")
    if not parent.is_dir():
        raise FileNotFoundError(f"path: folder {str(parent)!r} does not exist (writing {str(target)!r})")
    if target.is_dir():
        raise IsADirectoryError(f"path: {str(target)!r} is a folder, expected a header file name")
    text, info = render_c(net, dtype=dtype, name=name, input_mean=input_mean, input_std=input_std,
                          output_mean=output_mean, output_std=output_std,
                          output_offset_input=output_offset_input, description=description,
                          filename=target.name)
    target.write_text(text, encoding="ascii")
    return CExport(path=target, name=name, dtype=dtype, **info)

