"""Any estimator by its model file, and the recommended estimator."""

from __future__ import annotations

import os

from snmnn.contract import BaseEstimator, estimator_kinds
from snmnn.modelfile import read_kind

__all__ = ["HYBRID_EPOCHS", "RECOMMENDED_EPOCHS", "adaptive_physics", "hybrid", "load_model",
           "recommended"]

#: Epochs :func:`recommended` and :func:`adaptive_physics` are trained for (no network).
RECOMMENDED_EPOCHS = 0
#: Epochs of :func:`hybrid` (the residual network).
HYBRID_EPOCHS = 10


def recommended(seed: int = 0) -> BaseEstimator:
    """The recommended estimator, unfitted (chosen by the measurements of docs/odometry.md).

    Today: the odometry filter (:class:`snmnn.odometry.OdometryEstimator`
    with its defaults): the IMU propagated at its native rate, the rotor drag
    and the collective thrust from the rotor speeds as measurements, the
    barometer where the log has one, and a velocity prior, with every
    coefficient and noise level fitted on the training flights; no network
    (fitting takes :data:`RECOMMENDED_EPOCHS` epochs). It is better than the
    physics with offset adaptation (:func:`adaptive_physics`, recommended
    before it) on every held-out window of the simulated, Crazyflie and
    Blackbird flights. It needs the accelerometer: for logs without an IMU
    use :func:`adaptive_physics`. ``seed`` seeds whatever the estimator draws
    (nothing, without the learned measurement).
    """
    from snmnn.odometry import OdometryEstimator

    return OdometryEstimator(seed=seed)


def adaptive_physics(seed: int = 0) -> BaseEstimator:
    """Eq. (1) physics with residual-offset adaptation, unfitted (no IMU needed).

    Eq. (1) with c and k_d fitted on the training flights, integrating
    position and velocity, with the residual acceleration's offset measured
    over the last 6 s before the outage and held through it; no network
    (``HybridEstimator(zero_residual=True, adapt_s=6)``; fitting takes
    :data:`RECOMMENDED_EPOCHS` epochs). It uses only the rotor speeds,
    the attitude and the position before the outage. ``seed`` seeds whatever
    the estimator draws (nothing, for this one).
    """
    from snmnn.hybrid import HybridEstimator

    return HybridEstimator(zero_residual=True, adapt_s=6.0, seed=seed)


def hybrid(seed: int = 0, gamma: float | None = 1.0) -> BaseEstimator:
    """Physics in the loop with an SN-MNN residual and the offset adaptation, unfitted.

    ``HybridEstimator(gamma, hidden=[32], residual_features="vt",
    adapt_s=6, center_targets=True)``, trained :data:`HYBRID_EPOCHS` epochs
    (chosen on a validation split of the training flights of split seed 0:
    see docs/estimators.md).
    """
    from snmnn.hybrid import HybridEstimator

    return HybridEstimator(gamma=gamma, hidden=[32], residual_features="vt", adapt_s=6.0,
                           center_targets=True, seed=seed)


def load_model(path: str | os.PathLike[str]) -> BaseEstimator:
    """Loads any estimator (:class:`snmnn.contract.BaseEstimator`) from its model file.

    The kind is read from the file; the class's ``load`` rebuilds the object
    and runs its ``_validate()`` check if it has one
    (:meth:`snmnn.modelfile.Persistent.load`), so a file whose parts do not
    belong together fails here, not at the first prediction.

    Raises:
        ValueError: the file is not a readable estimator model file (the
            message names the file).
        FileNotFoundError: no such file.
    """
    kind = read_kind(path)
    kinds = estimator_kinds()
    if kind not in kinds:
        raise ValueError(f"{os.fspath(path)}: holds a {kind!r}, not an estimator "
                         f"(one of {sorted(kinds)})")
    return kinds[kind].load(path)
