"""The learned measurement of the odometry filter: an SN-MNN mapping rotor speeds and
the IMU to the body-frame velocity.

Inputs at every sample k of the estimator's clock (all known without a
position fix), means over the native samples of (t_{k-1}, t_k] (the last
native sample at or before t_k when there is none):

* ``rpm``: rotor speeds over the model's omega_max (4);
* ``acc``: body specific force, m/s^2 (3);
* ``gyro``: body rates, rad/s (3);
* ``gravity``: the world's up axis in the body frame, R^T e_z (3): roll and
  pitch, not yaw.

The network's memory neurons give it the history of these (its "window").
Target: the body-frame velocity R^T v (m/s) of the training flights (the
log's velocity, else central differences of the position, smoothed by a
centred moving average of ``smooth_s``). Inputs and targets are
standardised with the training statistics, so gamma bounds the
measurement's change in standardised units: |dy / sigma_y| <= gamma
|dx / sigma_x| for a change of the current input (the memory held), which is
what keeps the measurement near the training flights' for inputs unlike
them (rotor speeds out of range, a failing motor). The output memory
feedback is off by default so that the bound also limits the response to a
persistent input change (through the memory neurons, whose Q matrices are
normalised too): measured on Blackbird, a 2 % rotor-speed scale error moved
the measurement by 0.2-0.3 m/s with gamma = 0.25, 0.7-0.8 m/s with
gamma = 1 (docs/odometry.md).

Noise: the network is first trained on part of the training flights and
its residual on the held-back part gives the measurement covariance
(:func:`snmnn.odometry.fit.white_std` per axis with the residual's offset
kept, and the residual's correlation between axes); then it is trained again on every training
flight. With one training flight the last ``holdout`` fraction of it is held
back.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from snmnn.baselines import velocity
from snmnn.estimator import prepare_log
from snmnn.features import Scaler, rotation_matrices
from snmnn.hybrid import smooth
from snmnn.mnn import SNMNN
from snmnn.odometry.fit import native_streams, white_std

if TYPE_CHECKING:
    from snmnn.logs import FlightLog

__all__ = ["INPUT_GROUPS", "LearnedStream", "LearnedVelocity", "body_velocity", "learned_inputs"]

#: Input groups and their widths.
INPUT_GROUPS: dict[str, int] = {"rpm": 4, "acc": 3, "gyro": 3, "gravity": 3}


def _interval_means(t_native: np.ndarray, values: np.ndarray, t_grid: np.ndarray) -> np.ndarray:
    """Means of native samples over (t_{k-1}, t_k] for each grid time (the last sample at or before t_k
    when the interval holds none).

    Each interval is summed on its own (not as a difference of running sums), so
    an interval of one sample is that sample exactly: on a log whose native clock
    is the estimator's the inputs are the samples, as :class:`LearnedStream`
    builds them one at a time.
    """
    hi = np.searchsorted(t_native, t_grid, side="right")  # samples with t_i <= t_k
    lo = np.concatenate([[max(hi[0] - 1, 0)], hi[:-1]])
    empty = hi <= lo
    lo = np.where(empty, np.maximum(hi - 1, 0), lo)
    hi = np.where(empty, lo + 1, hi)
    # reduceat over [lo_k, hi_k) pairs; a zero row lets hi_k reach the end; odd results unused
    padded = np.vstack([values, np.zeros((1, values.shape[1]))])
    sums = np.add.reduceat(padded, np.column_stack([lo, hi]).ravel(), axis=0)[::2]
    return sums / (hi - lo)[:, None]


def learned_inputs(log: FlightLog, t_grid: np.ndarray, omega_max: float,
                   groups: Sequence[str] = tuple(INPUT_GROUPS)) -> np.ndarray:
    """(M, n) network inputs at the grid times (module docstring).

    Raises:
        ValueError: a stream the groups need is missing (named).
    """
    s = native_streams(log)
    t = s["t"]
    assert t is not None and s["rpm"] is not None and s["acc"] is not None and s["quat"] is not None
    gyro = getattr(log, "gyro", None)
    values = _group_values(groups, omega_max, s["rpm"], s["acc"], s["quat"],
                           None if gyro is None else np.asarray(gyro, dtype=np.float64),
                           f"{log.meta.get('source', 'log')}: stream 'gyro' is missing; the learned "
                           "measurement's inputs include it")
    return np.hstack([_interval_means(t, v, t_grid) for v in values])


def _group_values(groups: Sequence[str], omega_max: float, rpm: np.ndarray, acc: np.ndarray, quat: np.ndarray,
                  gyro: np.ndarray | None, missing_gyro: str) -> list[np.ndarray]:
    """Each group's (n, width) values per sample, before any interval mean: the one
    definition of the inputs, for :func:`learned_inputs` and :class:`LearnedStream`.

    Raises:
        ValueError: ``missing_gyro`` when a group needs the gyro and it is None; an unknown group.
    """
    out = []
    for g in groups:
        if g == "rpm":
            out.append(rpm / omega_max)
        elif g == "acc":
            out.append(acc)
        elif g == "gyro":
            if gyro is None:
                raise ValueError(missing_gyro)
            out.append(gyro)
        elif g == "gravity":
            out.append(rotation_matrices(quat)[:, 2, :])  # row 2 of R = R^T e_z
        else:
            raise ValueError(f"learned inputs: unknown group {g!r}; known: {sorted(INPUT_GROUPS)}")
    return out


def body_velocity(res: Any, smooth_s: float) -> np.ndarray:
    """(M, 3) body-frame velocity R^T v of a resampled log, m/s (the training target)."""
    t = np.asarray(res.t, dtype=np.float64)
    n = max(1, round(smooth_s / float(np.median(np.diff(t)))))
    v = smooth(velocity(res), n)
    return np.einsum("nji,nj->ni", rotation_matrices(np.asarray(res.quat, dtype=np.float64)), v)


class LearnedVelocity:
    """The body-velocity network, its scalers and its measurement covariance.

    Args:
        gamma: Lipschitz bound in standardised units (None: the plain MNN).
        hidden: hidden layer widths. seed: initialisation and shuffling.
        groups: input groups (:data:`INPUT_GROUPS`).
        lr, lr_memory: SGD learning rates. smooth_s: of the target velocity.
        holdout: fraction of the training flights (or of the flight) held
            back to calibrate the covariance.
        output_memory: the network's output memory feedback y = n + c r
            (off by default: c is not normalised, and the loop it closes
            gives a persistent input change, such as a rotor-speed scale
            error, a gain the spectral normalisation does not bound).
        loss: ``"one-step"`` (one update per sample) or ``"multi-step"``
            (truncated backpropagation through time over windows of
            ``window`` samples starting every ``stride``; the network has no
            output feedback, so every step of a window sees its true inputs
            and the gradient reaches back through the memory neurons).
        window, stride: of the multi-step loss (stride None: ``window``).
    """

    def __init__(self, gamma: float | None = 1.0, hidden: Sequence[int] = (32,), seed: int = 0,
                 groups: Sequence[str] = tuple(INPUT_GROUPS), lr: float = 1e-3, lr_memory: float = 1e-4,
                 smooth_s: float = 0.1, holdout: float = 0.25, output_memory: bool = False,
                 loss: str = "one-step", window: int = 50, stride: int | None = None) -> None:
        self.groups = tuple(groups)
        for g in self.groups:
            if g not in INPUT_GROUPS:
                raise ValueError(f"learned_inputs: unknown group {g!r}; known: {sorted(INPUT_GROUPS)}")
        if not 0 < holdout < 1:
            raise ValueError(f"holdout: must be in (0, 1), got {holdout!r}")
        if loss not in ("one-step", "multi-step"):
            raise ValueError(f"learned_loss: expected 'one-step' or 'multi-step', got {loss!r}")
        for name, v in (("learned_window", window), ("learned_stride", stride)):
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1):
                raise ValueError(f"{name}: expected a positive int, got {v!r}")
        self.loss, self.window = str(loss), int(window)
        self.stride = None if stride is None else int(stride)
        self.hidden = [int(h) for h in hidden]
        self.gamma = None if gamma is None else float(gamma)
        self.seed, self.lr, self.lr_memory = int(seed), float(lr), float(lr_memory)
        self.smooth_s, self.holdout = float(smooth_s), float(holdout)
        self.output_memory = bool(output_memory)
        self.n_inputs = sum(INPUT_GROUPS[g] for g in self.groups)
        self.net = self._new_net()
        self.x_scaler: Scaler | None = None
        self.y_scaler: Scaler | None = None
        self.cov: np.ndarray | None = None
        self.omega_max = 1.0

    def _new_net(self) -> SNMNN:
        return SNMNN(n_inputs=self.n_inputs, n_outputs=3, hidden=self.hidden, gamma=self.gamma,
                     output_memory=self.output_memory, seed=self.seed)

    # -- data ----------------------------------------------------------------
    def data(self, log: FlightLog, rate_hz: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(t, X, Y) of one flight on the estimator's clock (raw units)."""
        res = prepare_log(log, rate_hz)
        t = np.asarray(res.t, dtype=np.float64)
        return t, learned_inputs(log, t, self.omega_max, self.groups), body_velocity(res, self.smooth_s)

    def _train(self, xs: list[np.ndarray], ys: list[np.ndarray], epochs: int, progress: bool,
               callback: Callable[[int, float], bool | None] | None) -> tuple[SNMNN, Scaler, Scaler, np.ndarray]:
        xsc, ysc = Scaler.fit(np.vstack(xs)), Scaler.fit(np.vstack(ys))
        net = self._new_net()
        multi: dict[str, Any] = ({"loss": "multi-step", "window": self.window, "stride": self.stride}
                                 if self.loss == "multi-step" else {})
        loss = net.fit(xsc.transform(np.vstack(xs)), ysc.transform(np.vstack(ys)), epochs=epochs, lr=self.lr,
                       lr_memory=self.lr_memory, segments=[len(x) for x in xs], callback=callback,
                       progress=progress, **multi)
        return net, xsc, ysc, loss

    def fit(self, logs: Sequence[FlightLog], rate_hz: float, omega_max: float, epochs: int, progress: bool = False,
            callback: Callable[[int, float], bool | None] | None = None) -> np.ndarray:
        """Calibrates the covariance on held-back data, then trains on every flight.

        Returns:
            (epochs_run,) loss per epoch of the final training (standardised units).
        """
        self.omega_max = float(omega_max)
        data = [self.data(log, rate_hz) for log in logs]
        if len(data) > 1:
            n_hold = max(1, round(self.holdout * len(data)))
            fit_part = [(x, y) for _, x, y in data[:-n_hold]]
            held = [(x, y) for _, x, y in data[-n_hold:]]
        else:
            _, x, y = data[0]
            cut = round((1 - self.holdout) * len(x))
            if cut < 10 or len(x) - cut < 10:
                raise ValueError("learned measurement: the training flight is too short to hold back a part")
            fit_part, held = [(x[:cut], y[:cut])], [(x[cut:], y[cut:])]
        net, xsc, ysc, _ = self._train([x for x, _ in fit_part], [y for _, y in fit_part], epochs, False, None)
        dt = 1.0 / rate_hz
        resid = []
        for x, y in held:
            net.reset()
            resid.append(ysc.inverse(net.predict(xsc.transform(x))) - y)
        # a network's error keeps its offset over a flight: it stays in the noise
        stds = np.array([white_std([r[:, j] for r in resid], [dt] * len(resid), demean=False)
                         for j in range(3)])
        allr = np.vstack(resid)
        second = allr.T @ allr / len(allr)
        corr = second / np.sqrt(np.outer(np.diag(second), np.diag(second)))
        corr = np.where(np.isfinite(corr), corr, 0.0)
        np.fill_diagonal(corr, 1.0)
        self.cov = corr * np.outer(stds, stds)
        self.net, self.x_scaler, self.y_scaler, loss = self._train(
            [x for _, x, _ in data], [y for _, _, y in data], epochs, progress, callback)
        return loss

    def measure(self, log: FlightLog, t_grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The measurement over a flight: (M, 3) body velocity, m/s, and (M, 3, 3) its covariance."""
        assert self.x_scaler is not None and self.y_scaler is not None and self.cov is not None
        x = learned_inputs(log, t_grid, self.omega_max, self.groups)
        self.net.reset()
        z = self.y_scaler.inverse(self.net.predict(self.x_scaler.transform(x)))
        return np.ascontiguousarray(z), np.ascontiguousarray(np.broadcast_to(self.cov, (len(z), 3, 3)))

    # -- persistence -------------------------------------------------------------
    def config(self) -> dict[str, Any]:
        return {"gamma": self.gamma, "hidden": self.hidden, "seed": self.seed, "groups": list(self.groups),
                "lr": self.lr, "lr_memory": self.lr_memory, "smooth_s": self.smooth_s,
                "holdout": self.holdout, "output_memory": self.output_memory, "loss": self.loss,
                "window": self.window, "stride": self.stride}

    def state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        meta = {"config": self.config(), "omega_max": self.omega_max,
                "net": {"config": self.net.config, "history": self.net.history}}
        arrays = {f"net.{k}": v for k, v in self.net.weights().items()}
        if self.x_scaler is not None and self.y_scaler is not None and self.cov is not None:
            arrays.update({"x_mean": self.x_scaler.mean, "x_std": self.x_scaler.std,
                           "y_mean": self.y_scaler.mean, "y_std": self.y_scaler.std, "cov": self.cov})
        return meta, arrays

    @classmethod
    def from_state(cls, meta: dict[str, Any], arrays: dict[str, np.ndarray], source: str) -> LearnedVelocity:
        lv = cls(**dict(meta["config"]))
        lv.omega_max = float(meta["omega_max"])
        lv.net = SNMNN._from_state(dict(meta["net"]),
                                   {k[4:]: v for k, v in arrays.items() if k.startswith("net.")}, source=source)
        if "cov" in arrays:
            lv.x_scaler = Scaler(arrays["x_mean"], arrays["x_std"])
            lv.y_scaler = Scaler(arrays["y_mean"], arrays["y_std"])
            cov = np.asarray(arrays["cov"], dtype=np.float64)
            if cov.shape != (3, 3) or lv.x_scaler.mean.shape != (lv.n_inputs,):
                raise ValueError("learned measurement: covariance or scaler shapes do not match the network")
            lv.cov = cov
        return lv


def _vector(name: str, value: Any, n: int) -> np.ndarray:
    """A (n,) float64 copy of a pushed value, or a ValueError naming it."""
    try:
        v = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"push: {name}: expected {n} numbers, got {value!r}") from None
    if v.shape != (n,):
        raise ValueError(f"push: {name}: expected shape ({n},), got {v.shape}")
    return v


class LearnedStream:
    """The learned measurement fed one sample of the estimator's clock at a time
    (the live stream's): the sample's inputs (the interval mean of
    :func:`learned_inputs` is the sample itself), a copy of the network with its
    own memory, and the calibrated covariance. On a log whose native clock is
    the estimator's it equals :meth:`LearnedVelocity.measure` bit for bit.

    Raises:
        ValueError: the measurement is not fitted.
    """

    def __init__(self, learned: LearnedVelocity) -> None:
        if learned.x_scaler is None or learned.y_scaler is None or learned.cov is None:
            raise ValueError("learned measurement: not fitted (no scalers or covariance)")
        self._lv = learned
        meta, arrays = learned.net._state()
        self._net = SNMNN._from_state(meta, arrays, source="learned measurement")
        self.cov = np.array(learned.cov, dtype=np.float64)
        self.needs_gyro = "gyro" in learned.groups

    def reset(self) -> None:
        """Clears the network's memory (a new chain)."""
        self._net.reset()

    def push(self, acc: np.ndarray, quat: np.ndarray, rpm: np.ndarray, gyro: np.ndarray | None) -> np.ndarray:
        """The body velocity (3,) m/s measured at one sample.

        Args:
            acc: (3,) body specific force, m/s^2. quat: (4,) attitude (w, x, y, z).
            rpm: (4,) rotor speeds, rev/min. gyro: (3,) body rates, rad/s
                (needed when the inputs include the gyro).

        Raises:
            ValueError: the gyro is needed and missing, or an input is not finite.
        """
        lv = self._lv
        assert lv.x_scaler is not None and lv.y_scaler is not None
        cols = [v[0] for v in _group_values(
            lv.groups, lv.omega_max, _vector("rpm", rpm, 4)[None], _vector("acc", acc, 3)[None],
            _vector("quat", quat, 4)[None], None if gyro is None else _vector("gyro", gyro, 3)[None],
            "push: the learned measurement's inputs include the gyro (gyro, body FLU rad/s) at every sample")]
        x = np.concatenate(cols)
        if not np.all(np.isfinite(x)):
            bad = [g for g, c in zip(lv.groups, cols) if not np.all(np.isfinite(c))]
            raise ValueError(f"push: the learned measurement's inputs are not finite ({', '.join(bad)})")
        z = lv.y_scaler.inverse(self._net.step(lv.x_scaler.transform(x)))
        return np.asarray(z, dtype=np.float64)
