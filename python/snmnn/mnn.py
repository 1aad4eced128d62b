"""The spectrally normalised memory neuron network, ``snmnn.SNMNN``.

A thin Python face on the Rust core (``snmnn._core.Mnn``): the numerics,
argument checks and the GIL release live there; this class adds the epoch
loop with its callback and progress bar, saving, loading and pickling.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterable, Sequence
from typing import Any, TypeGuard, TypeVar

import numpy as np

from snmnn import _core
from snmnn.literals import Loss, Norm, Optimizer
from snmnn.modelfile import Persistent

__all__ = ["MAX_POWER_ITERATIONS", "SNMNN"]

_UINT_KEYS = ("rng", "adam_t")
_S = TypeVar("_S", bound=str)

#: Most power-iteration steps per update (see ``SNMNN``).
MAX_POWER_ITERATIONS: int = int(_core.MAX_POWER_ITERATIONS)

#: Largest length (rows, a window, a stride, a segment offset) the core takes.
_MAX_LEN = sys.maxsize
_MAX_SEED = 2**64 - 1


def _is_int(value: object) -> TypeGuard[int | np.integer[Any]]:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _int(name: str, value: object, lo: int, hi: int) -> int:
    """``value`` as an int in [lo, hi]: TypeError naming ``name`` if it is not
    an int (a bool or a float included), ValueError if outside the range."""
    if not _is_int(value):
        raise TypeError(f"{name}: expected an int, got {type(value).__name__} ({value!r:.60})")
    v = int(value)
    if not lo <= v <= hi:
        raise ValueError(f"{name}: expected an int in [{lo}, {hi}], got {v}")
    return v


def _length(name: str, value: object) -> int:
    """A length >= 1; anything beyond the address space means "all of it" and
    is clipped (the core clips windows and offsets to the segment)."""
    if not _is_int(value):
        raise TypeError(f"{name}: expected an int >= 1, got {type(value).__name__} ({value!r:.60})")
    v = int(value)
    if v < 1:
        raise ValueError(f"{name}: expected an int >= 1, got {v}")
    return min(v, _MAX_LEN)


def _float(name: str, value: object) -> float:
    """``value`` (an int or a float, not a bool) as a float; TypeError or
    ValueError naming ``name`` otherwise. Finiteness is the caller's check."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name}: expected a float, got {type(value).__name__} ({value!r:.60})")
    try:
        return float(value)
    except OverflowError:
        raise ValueError(f"{name}: {value!r:.60} is too large for a float64") from None


def _flag(name: str, value: object) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name}: expected a bool, got {type(value).__name__} ({value!r:.60})")
    return bool(value)


def _choice(name: str, value: object, choices: tuple[_S, ...]) -> _S:
    """``value`` if it is one of ``choices``; TypeError / ValueError naming ``name`` else."""
    if not isinstance(value, str):
        raise TypeError(f"{name}: expected one of {list(choices)}, got {type(value).__name__} ({value!r:.60})")
    for c in choices:
        if value == c:
            return c
    raise ValueError(f"{name}: expected one of {list(choices)}, got {value!r}")


def _items(name: str, value: object, what: str) -> list[Any]:
    """The items of a sequence argument (not a str); TypeError naming it else."""
    if isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
        raise TypeError(f"{name}: expected {what}, got {type(value).__name__} ({value!r:.60})")
    try:
        return list(value)
    except TypeError:  # a 0-d array is Iterable but does not iterate
        raise TypeError(f"{name}: expected {what}, got {type(value).__name__} ({value!r:.60})") from None


def _segments(segments: Sequence[int] | None) -> list[int] | None:
    if segments is None:
        return None
    segs = _items("segments", segments, "a list of positive segment lengths")
    for i, s in enumerate(segs):
        integral = isinstance(s, (float, np.floating)) and float(s).is_integer()
        if not (_is_int(s) or integral):
            raise TypeError(f"segments[{i}]: expected a positive int, got {type(s).__name__} ({s!r:.60})")
    out = [int(s) for s in segs]
    bad = [s for s in out if not 1 <= s <= _MAX_LEN]
    if bad:
        raise ValueError(f"segments: every segment length must be an int in [1, {_MAX_LEN}], got {bad[0]}")
    return out


_FEEDBACK_KEYS = ("cols", "outputs", "d", "alpha", "beta")


def _int_list(name: str, value: Any) -> list[int]:
    try:
        items = list(np.atleast_1d(np.asarray(value)))
    except (TypeError, ValueError):
        raise TypeError(f"{name}: expected a sequence of ints, got {value!r:.60}") from None
    if any(not _is_int(v) for v in items):
        raise TypeError(f"{name}: expected a sequence of ints, got {value!r:.60}")
    return [int(v) for v in items]


def _float_list(name: str, value: Any, n: int) -> list[float]:
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError, OverflowError):
        raise TypeError(f"{name}: expected a float or a sequence of {n} floats, got {value!r:.60}") from None
    if arr.dtype.kind not in "fiu" or arr.ndim > 1:
        raise TypeError(f"{name}: expected a float or a sequence of {n} floats, got {value!r:.60}")
    arr = np.broadcast_to(arr.astype(np.float64), (n,)) if arr.ndim == 0 else arr.astype(np.float64)
    if arr.shape != (n,):
        raise ValueError(f"{name}: expected a float or shape ({n},) like feedback['cols'], got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: must be finite, got {value!r:.60}")
    return [float(v) for v in arr]


def _feedback(feedback: dict[str, Any] | None, n_inputs: int, n_outputs: int
              ) -> tuple[list[int], list[int], list[float], list[float], list[float]]:
    """Checks a feedback dict and returns (cols, outputs, d, alpha, beta)."""
    if feedback is None:
        return [], [], [], [], []
    if not isinstance(feedback, dict):
        raise TypeError(f"feedback: expected a dict with keys {list(_FEEDBACK_KEYS)}, got {type(feedback).__name__}")
    unknown = sorted(map(str, set(feedback) - set(_FEEDBACK_KEYS)))
    if unknown:
        raise ValueError(f"feedback: unknown keys {unknown}, expected some of {list(_FEEDBACK_KEYS)}")
    for key in ("cols", "outputs"):
        if key not in feedback:
            raise ValueError(f"feedback: missing key {key!r} (a sequence of ints)")
    cols = _int_list("feedback['cols']", feedback["cols"])
    outs = _int_list("feedback['outputs']", feedback["outputs"])
    n = len(cols)
    if len(outs) != n:
        raise ValueError(f"feedback['outputs']: expected shape ({n},) like feedback['cols'], got ({len(outs)},)")
    if any(not 0 <= c < n_inputs for c in cols) or len(set(cols)) != n:
        raise ValueError(f"feedback['cols']: expected distinct input columns in [0, {n_inputs}), got {cols}")
    if any(not 0 <= o < n_outputs for o in outs):
        raise ValueError(f"feedback['outputs']: expected outputs in [0, {n_outputs}), got {outs}")
    d = _float_list("feedback['d']", feedback.get("d", 0.0), n)
    alpha = _float_list("feedback['alpha']", feedback.get("alpha", 1.0), n)
    beta = _float_list("feedback['beta']", feedback.get("beta", 0.0), n)
    return cols, outs, d, alpha, beta


_OPTIMIZERS: tuple[Optimizer, ...] = ("sgd", "adam")
_LOSSES: tuple[Loss, ...] = ("one-step", "multi-step")
_NORMS: tuple[Norm, ...] = ("exact", "clip")


def _adam_options(optimizer: object, betas: object, eps: object) -> dict[str, Any]:
    opt = _choice("optimizer", optimizer, _OPTIMIZERS)
    pair = _items("betas", betas, "a pair of floats (beta1, beta2)")
    if len(pair) != 2:
        raise TypeError(f"betas: expected a pair of floats (beta1, beta2), got {betas!r:.60}")
    b1, b2 = _float("betas[0]", pair[0]), _float("betas[1]", pair[1])
    for name, b in (("betas[0]", b1), ("betas[1]", b2)):
        if not 0.0 <= b < 1.0:
            raise ValueError(f"{name}: must lie in [0, 1), got {b}")
    e = _float("eps", eps)
    if not (np.isfinite(e) and e > 0):
        raise ValueError(f"eps: expected a finite float > 0, got {e!r}")
    return {"optimizer": opt, "beta1": b1, "beta2": b2, "eps": e}


class SNMNN(Persistent):
    """Spectrally normalised memory neuron network (SPEC §2).

    Args:
        n_inputs: number of inputs N_0 (11 for the paper's features).
        n_outputs: number of outputs N_L.
        hidden: hidden layer widths; ``[100]`` gives the paper's 11-100-3 net (L = 2).
        gamma: Lipschitz bound; every W and Q is held at spectral norm
            ``gamma ** (1 / L)``. ``None`` is the plain MNN. gamma bounds the
            network in the units it is trained in (the Estimator's
            standardised inputs and outputs).
        norm: ``"exact"`` rescales every matrix to the target norm after each
            update (the paper); ``"clip"`` only when it exceeds it.
        power_iterations: power-iteration steps per update, 1 to
            :data:`MAX_POWER_ITERATIONS` (100). One step (torch's default)
            is usual: the persistent vector already tracks the top singular
            vector between updates; each step costs two matrix-vector
            products per matrix.
        output_memory: use the output memory feedback y = n^L + c * r^L.
        seed: seeds initialisation and the shuffling of segments, an int in
            [0, 2**64).

    Raises:
        TypeError / ValueError: an argument of the wrong type or outside its
            range (the message names it).

    Threads:
        One model may be used from several threads. :meth:`predict`,
        :meth:`predict_free`, :meth:`spectral_norms`,
        :meth:`lipschitz_bound`, :meth:`weights` and :attr:`config` only read
        the network and run at the same time (with the GIL released), each
        prediction with a memory of its own. :meth:`fit`,
        :meth:`multistep_loss` and :meth:`set_weights` change the network:
        each call (each epoch of ``fit``) waits for the reads in progress
        and runs alone. What is not thread-safe is the streaming memory:
        :meth:`step`, :meth:`reset` and the end state every prediction
        leaves behind are one memory per model, so steps from several
        threads interleave into one sequence (each call is atomic, nothing
        crashes). Stream from several threads with one copy per stream
        (``copy.deepcopy(model)``).

    Example:
        >>> m = SNMNN(n_inputs=3, n_outputs=1, hidden=[8], gamma=1.0)
        >>> loss = m.fit(X, Y, epochs=5)          # doctest: +SKIP
    """

    MODEL_KIND = "SNMNN"

    def __init__(self, n_inputs: int = 11, n_outputs: int = 3, hidden: Sequence[int] = (100,),
                 gamma: float | None = 1.0, norm: Norm = "exact", power_iterations: int = 1,
                 output_memory: bool = True, seed: int = 0) -> None:
        widths = _items("hidden", hidden, "a list of layer widths")
        hidden_list = [_int(f"hidden[{i}]", h, 1, _MAX_LEN) for i, h in enumerate(widths)]
        n_in = _int("n_inputs", n_inputs, 1, _MAX_LEN)
        n_out = _int("n_outputs", n_outputs, 1, _MAX_LEN)
        pi = _int("power_iterations", power_iterations, 1, MAX_POWER_ITERATIONS)
        seed_ = _int("seed", seed, 0, _MAX_SEED)
        g = None if gamma is None else _float("gamma", gamma)
        norm_ = _choice("norm", norm, _NORMS)
        self._net = _core.Mnn(n_in, n_out, hidden_list, g, norm_, pi,
                              _flag("output_memory", output_memory), seed_)
        self.history: list[float] = []

    # -- configuration ---------------------------------------------------
    @property
    def config(self) -> dict[str, Any]:
        """The constructor arguments, as a dict."""
        return dict(self._net.config())

    @property
    def n_inputs(self) -> int:
        return int(self._net.config()["n_inputs"])

    @property
    def n_outputs(self) -> int:
        return int(self._net.config()["n_outputs"])

    @property
    def gamma(self) -> float | None:
        return self._net.config()["gamma"]

    def __repr__(self) -> str:
        c = self.config
        return (f"SNMNN(n_inputs={c['n_inputs']}, n_outputs={c['n_outputs']}, hidden={c['hidden']}, "
                f"gamma={c['gamma']}, norm={c['norm']!r}, output_memory={c['output_memory']})")

    # -- training and inference ------------------------------------------
    def fit(self, X: np.ndarray, Y: np.ndarray, epochs: int = 50, lr: float = 1e-3,
            lr_memory: float = 1e-4, segments: Sequence[int] | None = None,
            callback: Callable[[int, float], bool | None] | None = None, *,
            shuffle: bool = True, progress: bool = False, loss: Loss = "one-step",
            window: int | None = None, stride: int | None = None,
            feedback: dict[str, Any] | None = None, optimizer: Optimizer = "sgd",
            betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8) -> np.ndarray:
        """Online training, one-step (modified backpropagation, one update per
        sample) or multi-step (truncated backpropagation through time, one
        update per window of ``window`` steps).

        Args:
            X: (T, n_inputs) float64 inputs. Y: (T, n_outputs) float64 targets.
            epochs: passes over the data; each visits every segment once, in
                an order shuffled by the seed (when ``shuffle``).
            lr: learning rate of W, Q, b and c. lr_memory: of the memory
                coefficients a.
            segments: lengths of the independent sequences (flights) that X
                is made of, summing to T; memory restarts at each. None: one.
            callback: ``callback(epoch, loss)`` after each epoch; returning
                False stops training.
            progress: show a tqdm bar over epochs.
            loss: ``"one-step"`` (the paper) or ``"multi-step"``: along each
                segment, windows of ``window`` steps start every ``stride``
                samples (default ``window``: non-overlapping); a window's
                first step gets the true input, every later step gets the
                ``feedback`` columns computed from the previous step's output
                (free mode, as in a GPS outage); the loss is the window's mean
                squared error and its gradient runs back through all its
                steps, the feedback and the memory. A teacher-forced run
                (with the weights of the moment) warms the memory for each
                window. One update per window, then the spectral projection.
            window: K, required with ``loss="multi-step"``; a window longer
                than a segment is that segment (K is clipped to the longest
                segment), and the step records of a window may hold at most
                100 million values (ValueError naming ``window`` beyond).
            stride: samples between window starts (default ``window``).
            feedback: how outputs become inputs in free mode, in the network's
                own (standardised) units:
                ``x[cols[i]]_k = d[i] * x[cols[i]]_{k-1} + alpha[i] * y[outputs[i]]_{k-1} + beta[i]``.
                Keys ``cols``, ``outputs`` (sequences of F ints), ``d``
                (default 0), ``alpha`` (default 1), ``beta`` (default 0),
                floats or sequences of F. For standardised position inputs
                (mu_x, sigma_x) and targets (mu_y, sigma_y): target
                "position": d = 0, alpha = sigma_y / sigma_x,
                beta = (mu_y - mu_x) / sigma_x; target "delta": d = 1,
                alpha = sigma_y / sigma_x, beta = mu_y / sigma_x. None: no
                feedback (truncated BPTT on the true inputs).
            optimizer: ``"sgd"`` or ``"adam"`` (Kingma & Ba, bias-corrected;
                the moments are saved with the weights, so training resumes
                identically after save/load or pickling). The projection
                follows every Adam step, so the moments track the gradient
                of the unprojected parameters.
            betas: Adam's (beta1, beta2), each in [0, 1). eps: Adam's epsilon.

        Returns:
            (epochs_run,) mean squared error of each epoch (mean over samples,
            or windows' steps, and outputs, measured before each update).

        Raises:
            TypeError / ValueError: bad shapes, dtypes, NaN, segments, options
                (the message names the argument).
            snmnn.TrainingError: the loss or a weight became non-finite (the
                message names the epoch).
        """
        if not _is_int(epochs):
            raise TypeError(f"epochs: expected a non-negative int, got {type(epochs).__name__} ({epochs!r:.60})")
        if epochs < 0:
            raise ValueError(f"epochs: expected a non-negative int, got {epochs!r}")
        n_epochs = int(epochs)
        kind = _choice("loss", loss, _LOSSES)
        opts = _adam_options(optimizer, betas, eps)
        segs = _segments(segments)
        rates = _float("lr", lr), _float("lr_memory", lr_memory)
        shuffle_ = _flag("shuffle", shuffle)
        show = _flag("progress", progress)
        if callback is not None and not callable(callback):
            raise TypeError(f"callback: expected a callable(epoch, loss) or None, got {type(callback).__name__}")
        if kind == "multi-step":
            if window is None:
                raise ValueError("window: required with loss='multi-step' (the number of steps K per window)")
            k = _length("window", window)
            st = k if stride is None else _length("stride", stride)
            fb = _feedback(feedback, self.n_inputs, self.n_outputs)

            def run(epoch: int) -> float:
                return self._net.fit_epoch_multistep(X, Y, segs, k, st, *fb, *rates, shuffle_, epoch, **opts)
        else:
            for name, v in (("window", window), ("stride", stride), ("feedback", feedback)):
                if v is not None:
                    raise ValueError(f"{name}: only meaningful with loss='multi-step'")

            def run(epoch: int) -> float:
                return self._net.fit_epoch(X, Y, segs, *rates, shuffle_, epoch, **opts)
        losses: list[float] = []
        bar = None
        if show:
            from tqdm.auto import tqdm

            bar = tqdm(total=n_epochs, desc="training", unit="epoch")
        try:
            for epoch in range(n_epochs):
                value = run(epoch)
                losses.append(value)
                self.history.append(value)
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(loss=f"{value:.3g}")
                if callback is not None and callback(epoch, value) is False:
                    break
        finally:
            if bar is not None:
                bar.close()
        return np.asarray(losses, dtype=np.float64)

    def multistep_loss(self, X: np.ndarray, Y: np.ndarray, window: int, feedback: dict[str, Any] | None,
                       stride: int | None = None, segments: Sequence[int] | None = None) -> float:
        """The multi-step loss ``fit(loss="multi-step")`` minimises, without
        training: the mean squared error over windows of ``window`` steps
        (every ``stride``, default ``window``) run in free mode with
        ``feedback`` after a teacher-forced warm-up (``window`` is clipped to
        the longest segment, as in ``fit``). Leaves the memory where the last
        window's warm-up ended."""
        k = _length("window", window)
        st = k if stride is None else _length("stride", stride)
        fb = _feedback(feedback, self.n_inputs, self.n_outputs)
        return float(self._net.multistep_loss(X, Y, _segments(segments), k, st, *fb))

    def predict_free(self, X: np.ndarray, feedback: dict[str, Any], segments: Sequence[int] | None = None,
                     start: int | Sequence[int] = 1) -> np.ndarray:
        """Closed-loop (free-mode) outputs (T, n_outputs) for X (T, n_inputs).

        In each segment (memory restarts at each), rows before ``start`` get
        their true inputs and rows from ``start`` on get the ``feedback``
        columns (see ``fit``) computed from the previous row's input and
        output: dead reckoning from the last true input at row
        ``start - 1``. Equal to a loop of ``step`` calls with the feedback
        applied by hand. Leaves the memory at the end of X.

        Args:
            X: (T, n_inputs) float64. feedback: as in ``fit``.
            segments: lengths summing to T, or None (one).
            start: offset within each segment of the first fed-back row
                (>= 1; beyond the segment: no feedback), one int for all
                segments or one per segment.
        """
        if feedback is None:
            raise TypeError("feedback: expected a dict with keys 'cols' and 'outputs' (and d, alpha, beta)")
        cols, outs, d, alpha, beta = _feedback(feedback, self.n_inputs, self.n_outputs)
        segs = _segments(segments)
        n_segs = 1 if segs is None else len(segs)
        if _is_int(start):
            starts = [int(start)] * n_segs
        else:
            starts = _int_list("start", start)
            if len(starts) != n_segs:
                raise ValueError(f"start: expected an int or shape ({n_segs},) (one per segment), "
                                 f"got ({len(starts)},)")
        if any(s < 1 for s in starts):
            raise ValueError(f"start: must be >= 1 (row 0 has no previous output), got {start!r:.60}")
        starts = [min(s, _MAX_LEN) for s in starts]  # beyond the segment: no feedback
        return self._net.predict_free(X, segs, starts, cols, outs, d, alpha, beta)

    def predict(self, X: np.ndarray, segments: Sequence[int] | None = None) -> np.ndarray:
        """Teacher-forced outputs (T, n_outputs) for X (T, n_inputs); memory
        restarts at each segment. Leaves the memory at the end of X."""
        return self._net.predict(X, _segments(segments))

    def reset(self) -> None:
        """Zeroes the memory (start of a new sequence)."""
        self._net.reset()

    def step(self, x: np.ndarray) -> np.ndarray:
        """One streaming step: x (n_inputs,) float64 -> y (n_outputs,)."""
        return self._net.step(x)

    def rollout(self, exo: np.ndarray, prev0: np.ndarray, x_mean: np.ndarray, x_std: np.ndarray,
                y_mean: np.ndarray, y_std: np.ndarray, delta: bool = False) -> np.ndarray:
        """Dead reckoning of a position estimator, continuing from the memory.

        For a network whose first three inputs are the previous position and
        whose three outputs are the next one (or its change), all standardised:
        row k's input is ``(p - x_mean) / x_std`` of the previous position p,
        then ``exo[k]``; the next position is ``y * y_std + y_mean`` (``delta``:
        p plus that). The same bits as that loop of :meth:`step` calls written
        in Python, run in the core with the GIL released. Leaves the memory at
        the end.

        Args:
            exo: (T, n_inputs - 3) float64, the standardised other inputs.
            prev0: (3,) the position before row 0.
            x_mean, x_std: (3,) standardisation of the position inputs.
            y_mean, y_std: (3,) standardisation of the outputs.
            delta: the outputs are position changes.

        Returns:
            (T, 3) positions.
        """
        return self._net.rollout(exo, prev0, x_mean, x_std, y_mean, y_std, bool(delta))

    # -- inspection --------------------------------------------------------
    def spectral_norms(self) -> dict[str, float]:
        """Exact spectral norms (SVD) of every W^l and Q^l, keyed W1, Q1, ..."""
        out: dict[str, float] = {}
        for i, (w, q) in enumerate(self._net.spectral_norms(), start=1):
            out[f"W{i}"] = w
            out[f"Q{i}"] = q
        return out

    def lipschitz_bound(self) -> float:
        """prod_l sigma(W^l): Lipschitz constant w.r.t. the current input."""
        return float(self._net.lipschitz_bound())

    def weights(self) -> dict[str, np.ndarray]:
        """Copies of every parameter: W1.., Q1.., b1.., a0..aL, c, the
        power-iteration vectors uW1.., uQ1.., the generator state rng and,
        once Adam has been used, its step count adam_t and moments
        adam_m.W1.., adam_v.W1.. (one per parameter)."""
        return dict(self._net.get_params())

    def set_weights(self, weights: dict[str, np.ndarray]) -> None:
        """Replaces the parameters (same keys and shapes as ``weights()``;
        ``rng`` optional). Resets the memory.

        Validated before anything changes: every key present and none
        unknown, shapes, float64 (uint64 for ``rng`` and ``adam_t``),
        finite values, a in [0, 1], and with ``gamma`` set every W and Q
        keeping the configured spectral norm s = gamma^(1/L): at most
        ``2 s`` (``snmnn._core.LOAD_NORM_SLACK``; one power-iteration step
        per update lets a trained matrix run ahead of s, measured up to
        1.24 s with Adam at lr 0.03), and at least s (up to 1e-6) for
        ``norm="exact"``.

        Raises:
            TypeError: not a dict, or an array of the wrong dtype.
            ValueError: a missing or unknown key, a wrong shape, NaN or inf,
                a out of [0, 1], or weights breaking the norm bound (the
                message names the key).
        """
        if not isinstance(weights, dict):
            raise TypeError(f"weights: expected a dict of arrays, got {type(weights).__name__}")
        self._net.set_params(weights)

    def export_c(self, path: str | os.PathLike[str], dtype: str = "float64", **kwargs: Any) -> Any:
        """Writes a dependency-free C99 header; returns its ``snmnn.cexport.CExport`` (see ``export_c``)."""
        from snmnn.cexport import export_c
        return export_c(self, path, dtype=dtype, **kwargs)

    # -- persistence -------------------------------------------------------
    def _state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        return {"config": self.config, "history": self.history}, self.weights()

    @classmethod
    def _from_state(cls, meta: dict[str, Any], arrays: dict[str, np.ndarray], source: str = "state") -> SNMNN:
        """Rebuilds a network from a configuration and its arrays; every
        failure (a configuration out of range, a missing, unknown, misshapen
        or non-finite array, weights that break the configured gamma) is a
        ValueError naming ``source``."""
        try:
            cfg = dict(meta["config"])
            net = cls(**cfg)
            net.set_weights({k: (v.astype(np.uint64) if k in _UINT_KEYS else v.astype(np.float64))
                             for k, v in arrays.items()})
            net.history = [float(v) for v in meta.get("history", [])]
        except (KeyError, TypeError, ValueError, OverflowError, AttributeError) as exc:
            raise ValueError(f"{source}: invalid SNMNN data ({type(exc).__name__}: {exc})") from None
        return net
