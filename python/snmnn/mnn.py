"""The spectrally normalised memory neuron network, ``snmnn.SNMNN``.

A thin Python face on the Rust core (``snmnn._core.Mnn``): the numerics,
argument checks and the GIL release live there; this class adds the epoch
loop with its callback and progress bar, saving, loading and pickling.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from snmnn import _core
from snmnn.modelfile import read_model_file, write_model_file

__all__ = ["SNMNN"]

_KIND = "SNMNN"


def _segments(segments: Sequence[int] | None) -> list[int] | None:
    if segments is None:
        return None
    try:
        segs = [int(s) for s in segments]
        exact = all(int(s) == s for s in segments)
    except (TypeError, ValueError):
        raise TypeError(f"segments: expected a list of positive segment lengths, got {segments!r}") from None
    if not exact or any(s <= 0 for s in segs):
        raise ValueError(f"segments: every segment length must be a positive integer, got {list(segments)!r}")
    return segs


class SNMNN:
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
        power_iterations: power-iteration steps per update.
        output_memory: use the output memory feedback y = n^L + c * r^L.
        seed: seeds initialisation and the shuffling of segments.

    Example:
        >>> m = SNMNN(n_inputs=3, n_outputs=1, hidden=[8], gamma=1.0)
        >>> loss = m.fit(X, Y, epochs=5)          # doctest: +SKIP
    """

    def __init__(self, n_inputs: int = 11, n_outputs: int = 3, hidden: Sequence[int] = (100,),
                 gamma: float | None = 1.0, norm: str = "exact", power_iterations: int = 1,
                 output_memory: bool = True, seed: int = 0) -> None:
        try:
            hidden_list = [int(h) for h in hidden]
        except TypeError:
            raise TypeError(f"hidden: expected a list of layer widths, got {hidden!r}") from None
        for name, v in (("n_inputs", n_inputs), ("n_outputs", n_outputs),
                        ("power_iterations", power_iterations), ("seed", seed)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                raise TypeError(f"{name}: expected an int, got {type(v).__name__}")
            if v < 0:
                raise ValueError(f"{name}: must be >= 0, got {v}")
        if gamma is not None:
            gamma = float(gamma)
        self._net = _core.Mnn(int(n_inputs), int(n_outputs), hidden_list, gamma, str(norm),
                              int(power_iterations), bool(output_memory), int(seed))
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
            shuffle: bool = True, progress: bool = False) -> np.ndarray:
        """Online training by modified backpropagation (one update per sample).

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

        Returns:
            (epochs_run,) mean squared error of each epoch (mean over samples
            and outputs, measured before each sample's update).

        Raises:
            TypeError / ValueError: bad shapes, dtypes, NaN, segments.
            snmnn.TrainingError: the loss or a weight became non-finite (the
                message names the epoch).
        """
        if isinstance(epochs, bool) or not isinstance(epochs, (int, np.integer)) or epochs < 0:
            raise ValueError(f"epochs: expected a non-negative int, got {epochs!r}")
        segs = _segments(segments)
        losses: list[float] = []
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=int(epochs), desc="training", unit="epoch")
        try:
            for epoch in range(int(epochs)):
                loss = self._net.fit_epoch(X, Y, segs, float(lr), float(lr_memory), bool(shuffle), epoch)
                losses.append(loss)
                self.history.append(loss)
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(loss=f"{loss:.3g}")
                if callback is not None and callback(epoch, loss) is False:
                    break
        finally:
            if bar is not None:
                bar.close()
        return np.asarray(losses, dtype=np.float64)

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
        power-iteration vectors uW1.., uQ1.. and the generator state rng."""
        return dict(self._net.get_params())

    def set_weights(self, weights: dict[str, np.ndarray]) -> None:
        """Replaces the parameters (same keys and shapes as ``weights()``;
        ``rng`` optional). Validated: shapes, float64, finite, a in [0, 1]."""
        if not isinstance(weights, dict):
            raise TypeError(f"weights: expected a dict of arrays, got {type(weights).__name__}")
        self._net.set_params(weights)

    def export_c(self, path: str | os.PathLike[str], dtype: str = "float64", **kwargs: Any) -> Any:
        """Writes a dependency-free C99 header; returns its ``snmnn.cexport.CExport`` (see ``export_c``)."""
        from snmnn.cexport import export_c
        return export_c(self, path, dtype=dtype, **kwargs)

    # -- persistence -------------------------------------------------------
    def save(self, path: str | os.PathLike[str]) -> None:
        """Writes the network to a model file (see ``snmnn.modelfile``)."""
        write_model_file(path, _KIND, {"config": self.config, "history": self.history}, self.weights())

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> SNMNN:
        """Reads a network written by ``save``; ValueError if malformed."""
        meta, arrays = read_model_file(path, _KIND)
        return cls._from_state(meta, arrays, source=os.fspath(path))

    @classmethod
    def _from_state(cls, meta: dict[str, Any], arrays: dict[str, np.ndarray], source: str = "state") -> SNMNN:
        try:
            cfg = dict(meta["config"])
            net = cls(**cfg)
            net.set_weights({k: (v.astype(np.float64) if k != "rng" else v.astype(np.uint64))
                             for k, v in arrays.items()})
            net.history = [float(v) for v in meta.get("history", [])]
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{source}: invalid SNMNN data ({exc})") from None
        return net

    def __getstate__(self) -> dict[str, Any]:
        return {"meta": {"config": self.config, "history": self.history}, "arrays": self.weights()}

    def __setstate__(self, state: dict[str, Any]) -> None:
        other = self._from_state(state["meta"], state["arrays"])
        self.__dict__.update(other.__dict__)
