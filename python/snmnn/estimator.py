"""``snmnn.Estimator``: an SN-MNN position estimator trained on flight logs (SPEC §3, §4, §9).

The estimator owns the feature pipeline (:mod:`snmnn.features`), the input
and target standardisation (fitted on the training flights only) and one
:class:`snmnn.SNMNN`. Every prediction goes through a :class:`Stepper`, which
runs the network one sample at a time on a log resampled to ``rate_hz`` with
whatever previous position the caller feeds it:

* teacher mode feeds the true previous position;
* free mode feeds the true previous position up to the outage start (the
  network's memory warms on the true track, as it would while GPS was still
  there), then its own last output;
* the EKF's closed loop feeds its fused position.

Outputs come back in ENU metres. With target ``"delta"`` the network predicts
y_k - y_{k-1} and the stepper adds it to the previous position it was given,
so in free mode the increments are integrated.

gamma bounds the network's Lipschitz constant in *standardised* units (inputs
and outputs divided by their training standard deviations), not in metres.
"""

from __future__ import annotations

import copy
import os
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from snmnn import features as F
from snmnn.mnn import SNMNN
from snmnn.modelfile import Persistent

__all__ = ["MODES", "Estimator", "Stepper", "Track"]

#: Prediction modes of :meth:`Estimator.predict`.
MODES = ("teacher", "free")


def _where(log: Any) -> str:
    meta = getattr(log, "meta", None)
    src = meta.get("source") if isinstance(meta, dict) else None
    return str(src) if src else "log"


def prepare_log(log: Any, rate_hz: float) -> Any:
    """A log resampled to ``rate_hz`` after checking the streams the features need.

    Args:
        log: a FlightLog.
        rate_hz: the network's sample rate, Hz.

    Returns:
        The resampled FlightLog (at least 3 samples).

    Raises:
        TypeError: ``log`` is not a FlightLog-like object.
        ValueError: a needed stream is missing (the message names the log's
            source and the stream), or the log is too short at ``rate_hz``.
    """
    if not hasattr(log, "resample") or not hasattr(log, "t"):
        raise TypeError(f"expected a snmnn.FlightLog, got {type(log).__name__}")
    for name in ("t", "pos", "rpm", "quat"):
        if getattr(log, name, None) is None:
            raise ValueError(f"{_where(log)}: stream {name!r} is missing; the estimator needs "
                             "t, pos, rpm and quat")
    res = log.resample(rate_hz)
    if len(res.t) < 3:
        raise ValueError(f"{_where(log)}: only {len(res.t)} samples at {rate_hz} Hz; need at least 3")
    return res


@dataclass
class Track:
    """A predicted trajectory on a log resampled to the estimator's rate.

    Attributes:
        t: (M,) seconds, log time, of the predicted samples (M = N - 1: every
            resampled sample but the first, which has no previous position).
        pos: (M, 3) predicted positions, ENU metres.
        truth: (M, 3) true positions at the same samples, ENU metres.
        mode: ``"teacher"`` or ``"free"``.
        outage_start: free mode's outage start, seconds (log time), or None
            (teacher mode, or free from the second sample on).
    """

    t: np.ndarray
    pos: np.ndarray
    truth: np.ndarray
    mode: str
    outage_start: float | None = None

    @property
    def error(self) -> np.ndarray:
        """(M,) 3-D position error ||pos - truth||, metres."""
        return np.linalg.norm(self.pos - self.truth, axis=1)


class Stepper:
    """Runs an estimator's network one sample at a time over one log.

    Samples are those of the log resampled to the estimator's ``rate_hz``;
    ``step(k, prev_pos)`` must be called for k = 1, 2, ... in order (the
    network has memory). Each stepper owns a copy of the network, so several
    may run at once.

    Attributes:
        t: (N,) seconds, the resampled clock.
        truth: (N, 3) true positions on it, ENU metres.
        log: the resampled FlightLog.
    """

    def __init__(self, estimator: Estimator, log: Any) -> None:
        estimator._check_fitted()
        self._est = estimator
        self.log = prepare_log(log, estimator.rate_hz)
        self.t = np.asarray(self.log.t, dtype=np.float64)
        self.truth = np.asarray(self.log.pos, dtype=np.float64)
        self._exo = F.exogenous(self.log, estimator.features)
        self._net = copy.deepcopy(estimator.net)
        xs, ys = estimator.x_scaler, estimator.y_scaler
        assert xs is not None and ys is not None
        self._xm, self._xs = xs.mean, xs.std
        self._ym, self._ys = ys.mean, ys.std
        self._delta = estimator.target == "delta"
        self._k = 1
        self._net.reset()

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def next_k(self) -> int:
        """The sample index the next :meth:`step` must be called with."""
        return self._k

    def reset(self) -> None:
        """Zeroes the network's memory; the next step is k = 1."""
        self._net.reset()
        self._k = 1

    def _out(self, prev: np.ndarray, ys: np.ndarray) -> np.ndarray:
        y = ys * self._ys + self._ym
        return prev + y if self._delta else y

    def step(self, k: int, prev_pos: np.ndarray) -> np.ndarray:
        """Predicted position at sample k given the previous position.

        Args:
            k: resampled sample index, 1 <= k < N, equal to :attr:`next_k`.
            prev_pos: (3,) the position at sample k - 1 to feed, ENU metres
                (true, the network's own, or a fused estimate).

        Returns:
            (3,) predicted position at sample k, ENU metres.

        Raises:
            ValueError: k out of order or out of range, or prev_pos not a
                finite (3,) array.
        """
        if k != self._k:
            raise ValueError(f"step: expected sample k={self._k} next (memory is sequential), got {k}; "
                             "call reset() to start again")
        if k >= len(self):
            raise ValueError(f"step: k={k} is past the last sample {len(self) - 1}")
        prev = np.asarray(prev_pos, dtype=np.float64)
        if prev.shape != (3,) or not np.all(np.isfinite(prev)):
            raise ValueError(f"step: prev_pos must be a finite (3,) ENU position, got shape {prev.shape}")
        x = np.concatenate([prev, self._exo[k]])
        ys = self._net.step((x - self._xm) / self._xs)
        self._k += 1
        return self._out(prev, ys)

    def warm(self, k: int) -> np.ndarray:
        """Resets, then runs teacher-forced over samples 1..k-1.

        Equivalent to ``reset()`` followed by ``step(j, truth[j - 1])`` for
        j = 1..k-1 (tested), but batched in the core.

        Args:
            k: the sample the next step will be (1 <= k <= N).

        Returns:
            (k - 1, 3) teacher-forced predictions of samples 1..k-1, metres.
        """
        if not (1 <= k <= len(self)):
            raise ValueError(f"warm: k must be in [1, {len(self)}], got {k}")
        self.reset()
        if k == 1:
            return np.zeros((0, 3))
        prev = self.truth[: k - 1]
        x = np.hstack([prev, self._exo[1:k]])
        ys = self._net.predict((x - self._xm) / self._xs)
        self._k = k
        return self._out(prev, ys)

    def free(self, j0: int, j1: int | None = None) -> np.ndarray:
        """Dead reckoning from the true position at sample j0.

        Warms the memory teacher-forced over samples 1..j0, then predicts
        samples j0+1..j1 feeding truth[j0] first and the network's own last
        output after it.

        Args:
            j0: the last sample whose true position is known (0 <= j0 < N - 1).
            j1: the last sample to predict (default N - 1).

        Returns:
            (j1 - j0, 3) predictions of samples j0+1..j1, metres.
        """
        n = len(self)
        j1 = n - 1 if j1 is None else j1
        if not (0 <= j0 < j1 <= n - 1):
            raise ValueError(f"free: need 0 <= j0 < j1 <= {n - 1}, got j0={j0}, j1={j1}")
        self.warm(j0 + 1)
        out = np.empty((j1 - j0, 3))
        prev = self.truth[j0]
        for i, k in enumerate(range(j0 + 1, j1 + 1)):
            prev = self.step(k, prev)
            out[i] = prev
        return out


def track_of(st: Any, mode: str, outage_start: float | None) -> Track:
    """The :class:`Track` of a stepper (any estimator's: ``warm``, ``free``,
    ``t``, ``truth``) in teacher or free mode; see :meth:`Estimator.predict`."""
    n = len(st)
    if mode == "teacher":
        if outage_start is not None:
            raise ValueError("outage_start: only meaningful in free mode")
        pos = st.warm(n)
    else:
        j0 = 0
        if outage_start is not None:
            o = float(outage_start)
            if not (np.isfinite(o) and st.t[0] <= o < st.t[-1]):
                raise ValueError(f"outage_start: must lie in [{st.t[0]}, {st.t[-1]}) s, got "
                                 f"{outage_start!r}")
            j0 = int(np.searchsorted(st.t, o, side="right")) - 1
        pos = np.vstack([st.warm(j0 + 1), st.free(j0)])
    return Track(t=st.t[1:].copy(), pos=pos, truth=st.truth[1:].copy(), mode=mode,
                 outage_start=None if outage_start is None else float(outage_start))


class Estimator(Persistent):
    """GPS-free position estimator: features -> standardisation -> SN-MNN -> metres.

    Args:
        gamma: Lipschitz bound of the network in standardised units (see the
            module docstring); None trains the plain MNN.
        hidden: hidden layer widths.
        features: ``"paper"``, ``"euler"`` or ``"thrust"`` (:mod:`snmnn.features`).
        target: ``"position"`` or ``"delta"``.
        rate_hz: every log is resampled to this rate, Hz.
        norm: ``"exact"`` or ``"clip"`` spectral normalisation.
        output_memory: the output memory feedback y = n^L + c r^L.
        seed: seeds the network's initialisation and segment shuffling.
        lr: learning rate of W, Q, b, c. lr_memory: of the memory coefficients.
        power_iterations: power-iteration steps per update.

    Example:
        >>> est = Estimator(gamma=1.0, hidden=[100])      # doctest: +SKIP
        >>> est.fit(train_logs, epochs=50)                 # doctest: +SKIP
        >>> track = est.predict(test_log, mode="free", outage_start=10.0)  # doctest: +SKIP
    """

    MODEL_KIND = "Estimator"

    def __init__(self, gamma: float | None = 1.0, hidden: Sequence[int] = (100,),
                 features: str = "paper", target: str = "position", rate_hz: float = 50.0,
                 norm: str = "exact", output_memory: bool = True, seed: int = 0,
                 lr: float = 1e-3, lr_memory: float = 1e-4, power_iterations: int = 1,
                 loss: str = "one-step", window: int = 50, optimizer: str = "sgd") -> None:
        self.features = F.check_features(features)
        self.target = F.check_target(target)
        if isinstance(rate_hz, bool) or not isinstance(rate_hz, (int, float, np.integer, np.floating)):
            raise TypeError(f"rate_hz: expected a number, got {type(rate_hz).__name__}")
        if not (np.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz: must be positive and finite, got {rate_hz!r}")
        self.rate_hz = float(rate_hz)
        for name, v in (("lr", lr), ("lr_memory", lr_memory)):
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise TypeError(f"{name}: expected a number, got {type(v).__name__}")
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: must be >= 0 and finite, got {v!r}")
        self.lr = float(lr)
        self.lr_memory = float(lr_memory)
        if loss not in ("one-step", "multi-step"):
            raise ValueError(f"loss: expected 'one-step' or 'multi-step', got {loss!r}")
        if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 1:
            raise ValueError(f"window: expected a positive number of steps, got {window!r}")
        if optimizer not in ("sgd", "adam"):
            raise ValueError(f"optimizer: expected 'sgd' or 'adam', got {optimizer!r}")
        self.loss, self.window, self.optimizer = loss, int(window), optimizer
        self.net = SNMNN(n_inputs=F.n_features(self.features), n_outputs=3, hidden=hidden,
                         gamma=gamma, norm=norm, power_iterations=power_iterations,
                         output_memory=output_memory, seed=seed)
        self.x_scaler: F.Scaler | None = None
        self.y_scaler: F.Scaler | None = None
        #: rev/min the training flights' rotor speeds were divided by (None: mixed or unfitted)
        self.omega_max: float | None = None

    # -- configuration -----------------------------------------------------
    @property
    def config(self) -> dict[str, Any]:
        """The constructor arguments, as a dict."""
        c = self.net.config
        return {"gamma": c["gamma"], "hidden": list(c["hidden"]), "features": self.features,
                "target": self.target, "rate_hz": self.rate_hz, "norm": c["norm"],
                "output_memory": bool(c["output_memory"]), "seed": int(c["seed"]), "lr": self.lr,
                "lr_memory": self.lr_memory, "power_iterations": int(c["power_iterations"]),
                "loss": self.loss, "window": self.window, "optimizer": self.optimizer}

    @property
    def gamma(self) -> float | None:
        return self.net.gamma

    @property
    def fitted(self) -> bool:
        """True once :meth:`fit` has set the scalers (even with 0 epochs)."""
        return self.x_scaler is not None

    @property
    def history(self) -> list[float]:
        """Mean squared error (standardised units) of every epoch trained so far."""
        return list(self.net.history)

    def spectral_norms(self) -> dict[str, float]:
        """Exact spectral norms of the network's matrices (see :meth:`SNMNN.spectral_norms`)."""
        return self.net.spectral_norms()

    def lipschitz_bound(self) -> float:
        """The network's Lipschitz bound in standardised units (see :meth:`SNMNN.lipschitz_bound`)."""
        return self.net.lipschitz_bound()

    def __repr__(self) -> str:
        c = self.config
        return (f"Estimator(gamma={c['gamma']}, hidden={c['hidden']}, features={c['features']!r}, "
                f"target={c['target']!r}, rate_hz={c['rate_hz']}, fitted={self.fitted})")

    def _check_fitted(self) -> None:
        if not self.fitted:
            raise RuntimeError("Estimator is not fitted; call fit(logs) first")

    # -- training ------------------------------------------------------------
    def fit(self, logs: Any, epochs: int = 50, progress: bool = True,
            callback: Callable[[int, float], bool | None] | None = None) -> np.ndarray:
        """Trains on whole flights (teacher forcing, one update per sample).

        Each log is resampled to ``rate_hz``; the scalers are fitted on these
        training flights only; the network trains with one segment per flight
        so its memory restarts at each. Calling fit again refits the scalers
        and continues training the same network.

        Args:
            logs: a FlightLog or a sequence of them.
            epochs: passes over the flights (0 fits the scalers only).
            progress: tqdm bar over epochs.
            callback: ``callback(epoch, loss)`` after each epoch; False stops.

        Returns:
            (epochs_run,) mean squared error per epoch, standardised units.

        Raises:
            TypeError: not FlightLogs. ValueError: no logs, or a log lacks a
                needed stream (named with the log's source).
        """
        if hasattr(logs, "resample"):
            logs = [logs]
        try:
            logs = list(logs)
        except TypeError:
            raise TypeError(f"logs: expected a FlightLog or a sequence of them, got "
                            f"{type(logs).__name__}") from None
        if not logs:
            raise ValueError("logs: need at least one training flight")
        xs, ys = [], []
        for log in logs:
            res = prepare_log(log, self.rate_hz)
            x, y = F.make_xy(res, self.features, self.target)
            xs.append(x)
            ys.append(y)
        x_all, y_all = np.vstack(xs), np.vstack(ys)
        # the rotor-speed features are rpm / omega_max of each flight: record the
        # normalisation so a live deployment can use the same one
        oms = sorted({float(getattr(log, "omega_max", float("nan"))) for log in logs})
        self.omega_max = oms[0] if len(oms) == 1 and np.isfinite(oms[0]) else None
        if self.omega_max is None:
            warnings.warn(f"training flights normalise rotor speeds by different omega_max {oms}; "
                          "the estimator records none", stacklevel=2)
        self.x_scaler = F.Scaler.fit(x_all)
        self.y_scaler = F.Scaler.fit(y_all)
        extra: dict[str, Any] = {"optimizer": self.optimizer}
        if self.loss == "multi-step":
            extra.update(loss="multi-step", window=self.window, feedback=self.feedback())
        return self.net.fit(self.x_scaler.transform(x_all), self.y_scaler.transform(y_all),
                            epochs=epochs, lr=self.lr, lr_memory=self.lr_memory,
                            segments=[len(x) for x in xs], callback=callback, progress=progress,
                            **extra)

    def feedback(self) -> dict[str, Any]:
        """How the network's output becomes its previous-position input in free
        mode, in its standardised units (the core's affine feedback model):
        input column i = d * (its previous value) + alpha * output i + beta.

        Target "position": the previous position is the output itself
        (d = 0, alpha = sigma_y / sigma_x, beta = (mu_y - mu_x) / sigma_x);
        target "delta": it integrates the predicted displacement
        (d = 1, alpha = sigma_y / sigma_x, beta = mu_y / sigma_x).
        """
        self._check_fitted()
        assert self.x_scaler is not None and self.y_scaler is not None
        mx, sx = self.x_scaler.mean[:3], self.x_scaler.std[:3]
        my, sy = self.y_scaler.mean, self.y_scaler.std
        delta = self.target == "delta"
        return {"cols": [0, 1, 2], "outputs": [0, 1, 2], "d": [1.0 if delta else 0.0] * 3,
                "alpha": (sy / sx).tolist(),
                "beta": ((my / sx) if delta else ((my - mx) / sx)).tolist()}

    # -- inference -----------------------------------------------------------
    def stepper(self, log: Any) -> Stepper:
        """A :class:`Stepper` over ``log`` resampled to ``rate_hz``."""
        return Stepper(self, log)

    def predict(self, log: Any, mode: str = "teacher", outage_start: float | None = None) -> Track:
        """Predicted trajectory of one flight.

        Args:
            log: a FlightLog (resampled to ``rate_hz`` here).
            mode: ``"teacher"`` (true previous position fed at every sample)
                or ``"free"`` (true previous position up to ``outage_start``,
                then the network's own output).
            outage_start: free mode only; seconds, log time. The last true
                position fed is that of the last sample with t <= outage_start;
                every later sample is dead reckoned. None: free from the second
                sample on (only the first position is known).

        Returns:
            A :class:`Track` over the resampled samples 1..N-1.

        Raises:
            ValueError: unknown mode, outage_start given in teacher mode or
                outside the flight, or a bad log.
        """
        if mode not in MODES:
            raise ValueError(f"mode: expected one of {list(MODES)}, got {mode!r}")
        return track_of(self.stepper(log), mode, outage_start)

    # -- export --------------------------------------------------------------
    def export_c(self, path: str | os.PathLike[str], dtype: str = "float64", name: str = "snmnn") -> Any:
        """Writes the network with this estimator's scaling as a C99 header.

        The flight controller feeds the raw features of :mod:`snmnn.features`
        (previous position in ENU metres, ``rpm / omega_max``, attitude ...)
        at ``rate_hz`` and gets the predicted position in ENU metres (target
        ``"delta"``: the previous position is added back in the header). See
        :func:`snmnn.cexport.export_c` and ``docs/flight_controller.md``.

        Returns:
            The :class:`snmnn.cexport.CExport` (path, footprint).

        Raises:
            RuntimeError: not fitted. ValueError / OSError: as ``export_c``.
        """
        from snmnn.cexport import export_c

        self._check_fitted()
        assert self.x_scaler is not None and self.y_scaler is not None
        names = ", ".join(F.feature_names(self.features))
        return export_c(self.net, path, dtype=dtype, name=name,
                        input_mean=self.x_scaler.mean, input_std=self.x_scaler.std,
                        output_mean=self.y_scaler.mean, output_std=self.y_scaler.std,
                        output_offset_input=[0, 1, 2] if self.target == "delta" else None,
                        description=f"Estimator: features {self.features!r} at {self.rate_hz:g} Hz, "
                                    f"target {self.target!r}; x = [{names}]")

    # -- persistence -----------------------------------------------------------
    def _state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        meta: dict[str, Any] = {"config": self.config, "fitted": self.fitted,
                                "omega_max": self.omega_max,
                                "net": {"config": self.net.config, "history": self.net.history}}
        arrays = {f"net.{k}": v for k, v in self.net.weights().items()}
        if self.x_scaler is not None and self.y_scaler is not None:
            arrays.update({"x_mean": self.x_scaler.mean, "x_std": self.x_scaler.std,
                           "y_mean": self.y_scaler.mean, "y_std": self.y_scaler.std})
        return meta, arrays

    @classmethod
    def _from_state(cls, meta: dict[str, Any], arrays: dict[str, np.ndarray],
                    source: str = "state") -> Estimator:
        try:
            est = cls(**dict(meta["config"]))
            net_arrays = {k[4:]: v for k, v in arrays.items() if k.startswith("net.")}
            est.net = SNMNN._from_state(dict(meta["net"]), net_arrays, source=source)
            om = meta.get("omega_max")
            est.omega_max = None if om is None else float(om)
            if meta["fitted"]:
                est.x_scaler = F.Scaler(arrays["x_mean"], arrays["x_std"])
                est.y_scaler = F.Scaler(arrays["y_mean"], arrays["y_std"])
                if est.x_scaler.mean.shape != (est.net.n_inputs,) or est.y_scaler.mean.shape != (3,):
                    raise ValueError("scaler shapes do not match the network")
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{source}: invalid Estimator data ({exc})") from None
        return est
