"""The estimator contract: what every estimator of snmnn is and does (SPEC §12).

Every estimator kind (the paper's SN-MNN :class:`snmnn.Estimator`, the
physics hybrid :class:`snmnn.hybrid.HybridEstimator` and the recommended
configuration of it, the odometry filter) is a :class:`BaseEstimator`:

* ``fit(logs, epochs, progress, callback)`` trains on whole flights and
  returns the loss per epoch (an estimator without a network returns an empty
  history);
* ``stepper(log)`` returns a :class:`BaseStepper`: the estimator run one
  sample at a time over the log resampled to ``rate_hz``, fed a previous
  position at every sample. This is what :func:`track_of` (teacher and free
  modes), :func:`snmnn.fusion.replay` (the closed loop with the EKF) and
  :func:`snmnn.evaluate.compare` call;
* ``stream()`` returns a :class:`Stream`: the same estimator fed one sample
  of raw streams at a time (attitude, rotor speeds, the trusted position
  when there is one), with no log behind it. This is what the live MAVLink
  loop (:mod:`snmnn.live`) runs, and the steppers run the same per-sample
  code, so offline and live cannot drift apart;
* ``predict(log, mode, outage_start) -> Track`` (written once, here);
* ``save`` / ``load`` / pickling through the model file format
  (:mod:`snmnn.modelfile`), and :func:`snmnn.models.load_model` for any kind;
* ``export_c(path, dtype, name)``: a C99 header of the estimator's per-sample
  step, for a flight controller;
* ``config`` (the constructor arguments), ``history``, ``fitted``, ``gamma``
  and ``lipschitz_bound()`` where there is a network.

Samples and modes. A stepper's samples are those of the log resampled to the
estimator's ``rate_hz`` (:func:`prepare_log`); ``step(k, prev_pos)`` is
called for k = 1, 2, ... in order. In teacher mode the true position of
sample k - 1 is fed; in free mode (a GPS outage) the true position is fed up
to the outage start and the estimator's own last output after it.
"""

from __future__ import annotations

import abc
import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from snmnn.modelfile import Persistent

if TYPE_CHECKING:
    from snmnn.logs import FlightLog

__all__ = [
    "MODES",
    "BaseEstimator",
    "BaseStepper",
    "Mode",
    "Stepper",
    "Stream",
    "Track",
    "as_logs",
    "estimator_kinds",
    "prepare_log",
    "track_of",
]

#: Prediction modes of :meth:`BaseEstimator.predict`.
MODES: tuple[str, ...] = ("teacher", "free")
Mode = Literal["teacher", "free"]
Array = NDArray[np.float64]


def _where(log: Any) -> str:
    meta = getattr(log, "meta", None)
    src = meta.get("source") if isinstance(meta, dict) else None
    return str(src) if src else "log"


def prepare_log(log: FlightLog, rate_hz: float) -> FlightLog:
    """A log resampled to ``rate_hz`` after checking the streams estimators need.

    Args:
        log: a FlightLog.
        rate_hz: the estimator's sample rate, Hz.

    Returns:
        The resampled FlightLog (at least 3 samples).

    Raises:
        TypeError: ``log`` is not a FlightLog.
        ValueError: a needed stream is missing (the message names the log's
            source and the stream), or the log is too short at ``rate_hz``.
    """
    from snmnn.logs import FlightLog

    if not isinstance(log, FlightLog):
        raise TypeError(f"expected a snmnn.FlightLog, got {type(log).__name__}")
    for name in ("t", "pos", "rpm", "quat"):
        if getattr(log, name, None) is None:
            raise ValueError(f"{_where(log)}: stream {name!r} is missing; the estimator needs "
                             "t, pos, rpm and quat")
    res = log.resample(rate_hz)
    if len(res.t) < 3:
        raise ValueError(f"{_where(log)}: only {len(res.t)} samples at {rate_hz} Hz; need at least 3")
    return res


def check_omega_max(om: float | None) -> None:
    """ValueError unless ``om`` (a loaded estimator's omega_max) is None or a positive
    finite rev/min."""
    if om is not None and not (np.isfinite(om) and om > 0):
        raise ValueError(f"omega_max: must be a positive rev/min or absent, got {om!r}")


def as_logs(logs: FlightLog | Iterable[FlightLog]) -> list[FlightLog]:
    """A FlightLog or an iterable of them as a non-empty list.

    Raises:
        TypeError: not FlightLogs. ValueError: none given.
    """
    from snmnn.logs import FlightLog

    if isinstance(logs, FlightLog):
        return [logs]
    try:
        out = list(logs)
    except TypeError:
        raise TypeError(f"logs: expected a FlightLog or a sequence of them, got "
                        f"{type(logs).__name__}") from None
    if not out:
        raise ValueError("logs: need at least one training flight")
    for i, lg in enumerate(out):
        if not isinstance(lg, FlightLog):
            raise TypeError(f"logs[{i}]: expected a snmnn.FlightLog, got {type(lg).__name__}")
    return out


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

    t: Array
    pos: Array
    truth: Array
    mode: str
    outage_start: float | None = None

    @property
    def error(self) -> Array:
        """(M,) 3-D position error ||pos - truth||, metres."""
        return np.asarray(np.linalg.norm(self.pos - self.truth, axis=1))


@runtime_checkable
class Stepper(Protocol):
    """What the EKF's closed loop needs of a stepper (:func:`snmnn.fusion.replay`).

    Attributes:
        t: (M,) seconds, the log resampled to the estimator's rate.
        truth: (M, 3) ground-truth position on that clock, ENU metres.
    """

    t: Array
    truth: Array

    def reset(self) -> None:
        """Start again from sample 1 (memory and state cleared)."""

    def step(self, k: int, prev_pos: Array) -> Array:
        """(3,) position at sample k given the position at sample k - 1."""


class Stream(abc.ABC):
    """An estimator fed one sample of raw streams at a time (no log behind it).

    The live loop puts samples on the estimator's uniform clock and calls
    :meth:`push` once per sample; :meth:`reset` starts a new chain (the next
    push is a sample 0). Offline steppers run the same code.
    """

    @abc.abstractmethod
    def reset(self) -> None:
        """Forget every state: the next :meth:`push` is sample 0 of a new chain."""

    @abc.abstractmethod
    def push(self, t: float, quat: Array, rpm: Array, prev_pos: Array | None,
             trusted: bool, vel: Array | None = None, acc: Array | None = None,
             gyro: Array | None = None, baro: float | None = None) -> Array | None:
        """Advances by one sample.

        Args:
            t: the sample's time, seconds (uniform clock at ``rate_hz``).
            quat: (4,) attitude (w, x, y, z), body FLU -> world ENU.
            rpm: (4,) rotor speeds, rev/min.
            prev_pos: (3,) the position at the previous sample fed to the
                estimator, ENU metres: the trusted one when ``trusted``, else
                the estimator's own last output.
            trusted: whether ``prev_pos`` is a measured position (GPS /
                mocap) rather than the estimator's own output.
            vel: (3,) the measured velocity at the previous sample (ENU m/s)
                when the source has one (an autopilot's own estimate, a
                log's ``vel``); None: the stream derives what it needs from
                the trusted positions.
            acc: (3,) the accelerometer's specific force at this sample, body
                FLU m/s^2 (about +9.81 on z at rest); needed by estimators
                that propagate the IMU (the odometry filter), ignored by the
                others.
            gyro: (3,) the gyro's body rates at this sample, body FLU rad/s;
                needed by the odometry filter's learned measurement (whose
                network sees the gyro), ignored by the others.
            baro: the barometric altitude at this sample, metres (any
                constant offset), or None; fused by estimators that fuse a
                barometer (the odometry filter), ignored by the others.

        Returns:
            (3,) the estimated position at this sample, ENU metres; None for
            the first sample of a chain (it only sets references).
        """


class BaseStepper(abc.ABC):
    """An estimator run one sample at a time over one log (see the module docstring).

    Subclasses implement :meth:`_reset`, :meth:`_step` and, where a batched
    teacher-forced run is faster, :meth:`_warm`; this class checks the
    arguments and writes ``free`` once.

    Attributes:
        t: (N,) seconds, the resampled clock.
        truth: (N, 3) true positions on it, ENU metres.
        log: the resampled FlightLog.
    """

    t: Array
    truth: Array
    log: FlightLog

    def __init__(self, log: FlightLog) -> None:
        self.log = log
        self.t = np.asarray(log.t, dtype=np.float64)
        self.truth = np.asarray(log.pos, dtype=np.float64)
        self._k = 1

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def next_k(self) -> int:
        """The sample index the next :meth:`step` must be called with."""
        return self._k

    def reset(self) -> None:
        """Zeroes memory and state; the next step is k = 1."""
        self._reset()
        self._k = 1

    def step(self, k: int, prev_pos: Array) -> Array:
        """Predicted position at sample k given the previous position.

        Args:
            k: resampled sample index, 1 <= k < N, equal to :attr:`next_k`.
            prev_pos: (3,) the position at sample k - 1 to feed, ENU metres
                (true, the estimator's own, or a fused estimate).

        Returns:
            (3,) predicted position at sample k, ENU metres.

        Raises:
            ValueError: k out of order or out of range, or prev_pos not a
                finite (3,) array.
        """
        if k != self._k:
            raise ValueError(f"step: expected sample k={self._k} next (state is sequential), got {k}; "
                             "call reset() to start again")
        if k >= len(self):
            raise ValueError(f"step: k={k} is past the last sample {len(self) - 1}")
        prev = np.asarray(prev_pos, dtype=np.float64)
        if prev.shape != (3,) or not np.all(np.isfinite(prev)):
            raise ValueError(f"step: prev_pos must be a finite (3,) ENU position, got shape {prev.shape}")
        out = self._step(k, prev)
        self._k = k + 1
        return out

    def warm(self, k: int) -> Array:
        """Resets, then runs teacher-forced (true previous positions) over samples 1..k-1.

        Args:
            k: the sample the next step will be (1 <= k <= N).

        Returns:
            (k - 1, 3) teacher-forced predictions of samples 1..k-1, metres.
        """
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not (1 <= k <= len(self)):
            raise ValueError(f"warm: k must be an integer in [1, {len(self)}], got {k!r}")
        k = int(k)
        self.reset()
        if k == 1:
            return np.zeros((0, 3))
        out = self._warm(k)
        self._k = k
        return out

    def free(self, j0: int, j1: int | None = None) -> Array:
        """Dead reckoning from the true position at sample j0.

        Warms teacher-forced over samples 1..j0, then predicts samples
        j0+1..j1 feeding truth[j0] first and the estimator's own last output
        after it.

        Args:
            j0: the last sample whose true position is known (0 <= j0 < N - 1).
            j1: the last sample to predict (default N - 1).

        Returns:
            (j1 - j0, 3) predictions of samples j0+1..j1, metres.
        """
        j0, j1 = self._window(j0, j1)
        self.warm(j0 + 1)
        return self._free(j0, j1)

    def _window(self, j0: int, j1: int | None) -> tuple[int, int]:
        """free's (j0, j1) checked (j1 None: the last sample)."""
        n = len(self)
        j1 = n - 1 if j1 is None else j1
        for name, j in (("j0", j0), ("j1", j1)):
            if isinstance(j, bool) or not isinstance(j, (int, np.integer)):
                raise TypeError(f"free: {name} must be an integer sample index, got {j!r}")
        if not (0 <= j0 < j1 <= n - 1):
            raise ValueError(f"free: need 0 <= j0 < j1 <= {n - 1}, got j0={j0}, j1={j1}")
        return int(j0), int(j1)

    # -- what a kind provides ---------------------------------------------------
    @abc.abstractmethod
    def _reset(self) -> None:
        """Clear memory and state (start of the log)."""

    @abc.abstractmethod
    def _step(self, k: int, prev: Array) -> Array:
        """One checked step (k in order, prev finite (3,))."""

    def _warm(self, k: int) -> Array:
        """Teacher-forced samples 1..k-1 after a reset (default: one step each)."""
        out = np.empty((k - 1, 3))
        for j in range(1, k):
            out[j - 1] = self._step(j, self.truth[j - 1])
        return out

    def _free(self, j0: int, j1: int) -> Array:
        """Samples j0+1..j1 fed their own output after truth[j0] (after warm(j0+1))."""
        out = np.empty((j1 - j0, 3))
        prev = self.truth[j0]
        for i, k in enumerate(range(j0 + 1, j1 + 1)):
            prev = self._step(k, prev)
            out[i] = prev
        self._k = j1 + 1
        return out


def track_of(st: BaseStepper, mode: str, outage_start: float | None) -> Track:
    """The :class:`Track` of a stepper in teacher or free mode (see :meth:`BaseEstimator.predict`)."""
    if mode not in MODES:
        raise ValueError(f"mode: expected one of {list(MODES)}, got {mode!r}")
    n = len(st)
    if mode == "teacher":
        if outage_start is not None:
            raise ValueError("outage_start: only meaningful in free mode")
        pos = st.warm(n)
    else:
        j0 = 0
        if outage_start is not None:
            try:
                o = float(outage_start)
            except (TypeError, ValueError):
                raise ValueError(f"outage_start: expected seconds, got {outage_start!r}") from None
            if not (np.isfinite(o) and st.t[0] <= o < st.t[-1]):
                raise ValueError(f"outage_start: must lie in [{st.t[0]}, {st.t[-1]}) s, got "
                                 f"{outage_start!r}")
            j0 = int(np.searchsorted(st.t, o, side="right")) - 1
        pos = np.vstack([st.warm(j0 + 1), st.free(j0)])
    return Track(t=st.t[1:].copy(), pos=pos, truth=st.truth[1:].copy(), mode=mode,
                 outage_start=None if outage_start is None else float(outage_start))


_KINDS: dict[str, type[BaseEstimator]] = {}


def estimator_kinds() -> dict[str, type[BaseEstimator]]:
    """Every estimator class by its model-file kind (``MODEL_KIND``)."""
    # the kinds register themselves when their module is imported
    import snmnn.estimator
    import snmnn.hybrid

    try:
        import snmnn.odometry  # noqa: F401
    except ImportError:  # pragma: no cover - the odometry filter is optional at import
        pass
    return dict(_KINDS)


class BaseEstimator(Persistent, abc.ABC):
    """The interface every estimator implements (module docstring).

    Subclasses set ``MODEL_KIND`` (the model file's kind, which also
    registers the class for :func:`snmnn.models.load_model`) and
    ``DEFAULT_NAME`` (its row name in tables), and implement ``config``,
    ``fitted``, ``fit``, ``stepper``, ``stream``, ``export_c``, ``_state``
    and ``_from_state``.
    """

    MODEL_KIND: ClassVar[str] = ""
    #: The name of the estimator's rows in comparison tables.
    DEFAULT_NAME: ClassVar[str] = "estimator"
    #: True for an estimator that fuses the IMU (and GPS while it is there) itself: its
    #: free-mode output is already its fused estimate, and :func:`snmnn.evaluate.compare`
    #: reports that as its fused row instead of running the EKF over it.
    FUSES_IMU: ClassVar[bool] = False
    rate_hz: float

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        kind = cls.__dict__.get("MODEL_KIND")
        if kind:
            _KINDS[kind] = cls

    # -- configuration -----------------------------------------------------
    @property
    @abc.abstractmethod
    def config(self) -> dict[str, Any]:
        """The constructor arguments, as a dict (``type(self)(**config)`` rebuilds it unfitted)."""

    @property
    @abc.abstractmethod
    def fitted(self) -> bool:
        """True once :meth:`fit` has run (even with 0 epochs)."""

    @property
    def history(self) -> list[float]:
        """Training loss of every epoch so far (empty without a network)."""
        net = getattr(self, "net", None)
        return [] if net is None or not self.has_network else list(net.history)

    @property
    def has_network(self) -> bool:
        """Whether the estimator runs a (SN-)MNN."""
        return getattr(self, "net", None) is not None

    @property
    def gamma(self) -> float | None:
        """The network's Lipschitz bound gamma (None: plain MNN, or no network)."""
        net = getattr(self, "net", None)
        return None if net is None or not self.has_network else net.gamma  # type: ignore[no-any-return]

    @property
    def name(self) -> str:
        """A row name: ``DEFAULT_NAME``, or "SN-MNN" / "MNN" by gamma for network estimators."""
        return self.DEFAULT_NAME

    def lipschitz_bound(self) -> float:
        """The network's Lipschitz bound in standardised units.

        Raises:
            AttributeError: the estimator has no network.
        """
        if not self.has_network:
            raise AttributeError(f"{type(self).__name__}: this configuration has no network, so no "
                                 "Lipschitz bound")
        return float(self.net.lipschitz_bound())  # type: ignore[attr-defined]

    def spectral_norms(self) -> dict[str, float]:
        """Exact spectral norms of the network's matrices (see :meth:`snmnn.SNMNN.spectral_norms`)."""
        if not self.has_network:
            raise AttributeError(f"{type(self).__name__}: this configuration has no network")
        return dict(self.net.spectral_norms())  # type: ignore[attr-defined]

    def _check_fitted(self) -> None:
        if not self.fitted:
            raise RuntimeError(f"{type(self).__name__} is not fitted; call fit(logs) first")

    # -- training and inference ----------------------------------------------
    @abc.abstractmethod
    def fit(self, logs: FlightLog | Sequence[FlightLog], epochs: int = 50, progress: bool = True,
            callback: Callable[[int, float], bool | None] | None = None) -> Array:
        """Trains on whole flights; returns the loss per epoch run."""

    @abc.abstractmethod
    def stepper(self, log: FlightLog) -> BaseStepper:
        """A :class:`BaseStepper` over ``log`` resampled to ``rate_hz``."""

    @abc.abstractmethod
    def stream(self, omega_max: float | None = None) -> Stream:
        """A :class:`Stream` of this (fitted) estimator.

        Args:
            omega_max: rev/min the live rotor speeds are divided by; None:
                the value recorded from the training flights.
        """

    def predict(self, log: FlightLog, mode: Mode = "teacher",
                outage_start: float | None = None) -> Track:
        """Predicted trajectory of one flight.

        Args:
            log: a FlightLog (resampled to ``rate_hz`` here).
            mode: ``"teacher"`` (true previous position fed at every sample)
                or ``"free"`` (true previous position up to ``outage_start``,
                then the estimator's own output).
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

    @abc.abstractmethod
    def export_c(self, path: str | os.PathLike[str], dtype: str = "float64",
                 name: str = "snmnn") -> Any:
        """Writes the estimator's per-sample step as a C99 header (:mod:`snmnn.cexport`)."""
