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
from typing import TYPE_CHECKING, Any

import numpy as np

from snmnn.contract import (
    MODES,
    BaseEstimator,
    BaseStepper,
    Stream,
    Track,
    as_logs,
    check_omega_max,
    prepare_log,
    track_of,
)
from snmnn.features import (
    FeatureRow,
    Scaler,
    check_features,
    check_target,
    exogenous,
    feature_names,
    make_xy,
    n_features,
)
from snmnn.literals import Norm
from snmnn.mnn import SNMNN

if TYPE_CHECKING:
    from snmnn.logs import FlightLog

__all__ = ["MODES", "Estimator", "NetStream", "Stepper", "Track", "prepare_log", "track_of"]

Array = np.ndarray


class Stepper(BaseStepper):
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

    def __init__(self, estimator: Estimator, log: FlightLog) -> None:
        estimator._check_fitted()
        super().__init__(prepare_log(log, estimator.rate_hz))
        self._est = estimator
        self._exo = exogenous(self.log, estimator.features)
        self._net = copy.deepcopy(estimator.net)
        xs, ys = estimator.x_scaler, estimator.y_scaler
        assert xs is not None and ys is not None
        self._xm, self._xs = xs.mean, xs.std
        self._ym, self._ys = ys.mean, ys.std
        self._delta = estimator.target == "delta"
        self._net.reset()

    def _reset(self) -> None:
        self._net.reset()

    def _out(self, prev: np.ndarray, ys: np.ndarray) -> np.ndarray:
        y = ys * self._ys + self._ym
        return prev + y if self._delta else y

    def _step(self, k: int, prev: np.ndarray) -> np.ndarray:
        x = np.concatenate([prev, self._exo[k]])
        ys = self._net.step((x - self._xm) / self._xs)
        return self._out(prev, ys)

    def _free(self, j0: int, j1: int) -> np.ndarray:
        """Samples j0+1..j1 dead-reckoned in the core (:meth:`SNMNN.rollout`: the
        arithmetic of :meth:`_step` per sample, the same bits, tested)."""
        exo = (self._exo[j0 + 1 : j1 + 1] - self._xm[3:]) / self._xs[3:]
        out = self._net.rollout(np.ascontiguousarray(exo), self.truth[j0], self._xm[:3], self._xs[:3],
                                self._ym, self._ys, self._delta)
        self._k = j1 + 1
        return out

    def _warm(self, k: int) -> np.ndarray:
        """Teacher-forced samples 1..k-1, batched in the core (equal to stepping, tested)."""
        prev = self.truth[: k - 1]
        x = np.hstack([prev, self._exo[1:k]])
        ys = self._net.predict((x - self._xm) / self._xs)
        return self._out(prev, ys)


class NetStream(Stream):
    """An :class:`Estimator` fed one sample at a time (the live loop's estimator).

    The feature row is :class:`snmnn.features.FeatureRow`, the streaming form
    of :func:`snmnn.features.exogenous` (equal to it, tested), then the
    estimator's scaling and network step, as :class:`Stepper` does.
    """

    def __init__(self, estimator: Estimator, omega_max: float) -> None:
        estimator._check_fitted()
        xs, ys = estimator.x_scaler, estimator.y_scaler
        assert xs is not None and ys is not None
        self._row = FeatureRow(estimator.features, omega_max)
        self._net = copy.deepcopy(estimator.net)
        self._xs, self._ys = xs, ys
        self._delta = estimator.target == "delta"
        self._started = False

    def reset(self) -> None:
        self._row.reset()
        self._net.reset()
        self._started = False

    def push(self, t: float, quat: np.ndarray, rpm: np.ndarray, prev_pos: np.ndarray | None,
             trusted: bool, vel: np.ndarray | None = None,
             acc: np.ndarray | None = None, gyro: np.ndarray | None = None,
             baro: float | None = None) -> np.ndarray | None:
        exo = self._row.push(quat, rpm)
        if not self._started:
            self._started = True
            return None
        if prev_pos is None:
            raise ValueError("push: prev_pos is needed after the first sample of a chain")
        prev = np.asarray(prev_pos, dtype=np.float64)
        x = np.concatenate([prev, exo])
        y = self._ys.inverse(self._net.step(self._xs.transform(x)))
        return prev + y if self._delta else y


class Estimator(BaseEstimator):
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
    DEFAULT_NAME = "SN-MNN"

    def __init__(self, gamma: float | None = 1.0, hidden: Sequence[int] = (100,),
                 features: str = "paper", target: str = "position", rate_hz: float = 50.0,
                 norm: Norm = "exact", output_memory: bool = True, seed: int = 0,
                 lr: float = 1e-3, lr_memory: float = 1e-4, power_iterations: int = 1,
                 loss: str = "one-step", window: int = 50, optimizer: str = "sgd") -> None:
        self.features = check_features(features)
        self.target = check_target(target)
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
        self.net = SNMNN(n_inputs=n_features(self.features), n_outputs=3, hidden=hidden,
                         gamma=gamma, norm=norm, power_iterations=power_iterations,
                         output_memory=output_memory, seed=seed)
        self.x_scaler: Scaler | None = None
        self.y_scaler: Scaler | None = None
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
        """The network's gamma (None: the plain MNN)."""
        return self.net.gamma

    @property
    def name(self) -> str:
        """"SN-MNN", or "MNN" for the plain network (gamma None)."""
        return "MNN" if self.net.gamma is None else "SN-MNN"

    @property
    def fitted(self) -> bool:
        """True once :meth:`fit` has set the scalers (even with 0 epochs)."""
        return self.x_scaler is not None

    def __repr__(self) -> str:
        c = self.config
        return (f"Estimator(gamma={c['gamma']}, hidden={c['hidden']}, features={c['features']!r}, "
                f"target={c['target']!r}, rate_hz={c['rate_hz']}, fitted={self.fitted})")

    # -- training ------------------------------------------------------------
    def fit(self, logs: FlightLog | Sequence[FlightLog], epochs: int = 50, progress: bool = True,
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
        logs = as_logs(logs)
        xs, ys = [], []
        for log in logs:
            res = prepare_log(log, self.rate_hz)
            x, y = make_xy(res, self.features, self.target)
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
        self.x_scaler = Scaler.fit(x_all)
        self.y_scaler = Scaler.fit(y_all)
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
    def stepper(self, log: FlightLog) -> Stepper:
        """A :class:`Stepper` over ``log`` resampled to ``rate_hz``."""
        return Stepper(self, log)

    def stream(self, omega_max: float | None = None) -> NetStream:
        """A :class:`NetStream` (one sample at a time, no log; the live loop's).

        Args:
            omega_max: rev/min the rotor speeds are divided by; None: the
                training flights' (:attr:`omega_max`).

        Raises:
            RuntimeError: not fitted. ValueError: no omega_max known.
        """
        om = self.omega_max if omega_max is None else omega_max
        if om is None:
            raise ValueError("omega_max: the training flights recorded none; give the rev/min the "
                             "rotor speeds are normalised by")
        return NetStream(self, float(om))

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
        names = ", ".join(feature_names(self.features))
        return export_c(self.net, path, dtype=dtype, name=name,
                        input_mean=self.x_scaler.mean, input_std=self.x_scaler.std,
                        output_mean=self.y_scaler.mean, output_std=self.y_scaler.std,
                        output_offset_input=[0, 1, 2] if self.target == "delta" else None,
                        description=f"Estimator: features {self.features!r} at {self.rate_hz:g} Hz, "
                                    f"target {self.target!r}; x = [{names}]")

    # -- persistence -----------------------------------------------------------
    def _validate(self) -> None:
        """Checks that the parts of a loaded estimator belong together (run by ``load`` and
        :func:`snmnn.models.load_model`): the feature set gives the network's inputs, the
        network has 3 outputs, the scalers fit it (finite, positive std), omega_max is a
        positive rev/min.

        Raises:
            ValueError: naming what does not match.
        """
        n = n_features(self.features)
        if self.net.n_inputs != n:
            raise ValueError(f"features {self.features!r} give {n} inputs but the network has "
                             f"{self.net.n_inputs}")
        if self.net.n_outputs != 3:
            raise ValueError(f"the network has {self.net.n_outputs} outputs, expected 3 (a position)")
        if (self.x_scaler is None) != (self.y_scaler is None):
            raise ValueError("x_scaler and y_scaler: one is set without the other")
        if self.x_scaler is not None and self.y_scaler is not None:
            self.x_scaler.check("x_scaler", n)
            self.y_scaler.check("y_scaler", 3)
        check_omega_max(self.omega_max)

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
                est.x_scaler = Scaler(arrays["x_mean"], arrays["x_std"])
                est.y_scaler = Scaler(arrays["y_mean"], arrays["y_std"])
                if est.x_scaler.mean.shape != (est.net.n_inputs,) or est.y_scaler.mean.shape != (3,):
                    raise ValueError("scaler shapes do not match the network")
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{source}: invalid Estimator data ({exc})") from None
        return est
