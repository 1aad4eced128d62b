"""The odometry filter (SPEC §11): IMU propagation corrected by the rotor-speed dynamics.

An extended Kalman filter in the Rust core (``snmnn._core.Odometry``) with
16 states (:data:`STATE_NAMES`: position, velocity, accelerometer bias, a
world acceleration offset, wind, drag and thrust scales, barometer offset),
propagated by every native IMU sample with the log's attitude and fused at
every sample with the multirotor's rotor drag (body x/y specific force
against the body velocity) and collective thrust (body z specific force
against the summed squared rotor speeds), the barometer, position fixes
while they are there, a velocity prior (a zero-velocity pseudo-measurement
with the low-frequency power of the training flights' velocity) and a
learned body-velocity measurement (its gamma chosen on held-back training
data by default). The wind is a random walk, or a Gauss-Markov process about
the training flights' mean wind (``wind_fit=True``). The
coefficients, priors and noise levels are fitted on training flights
(:mod:`snmnn.odometry.fit`); :class:`OdometryEstimator` puts the filter behind
the estimator contract.
"""

from snmnn.odometry.estimator import N_STATES, STATE_NAMES, OdometryEstimator, OdometryStepper
from snmnn.odometry.fit import DynamicsFit, fit_dynamics

__all__ = ["N_STATES", "STATE_NAMES", "DynamicsFit", "OdometryEstimator", "OdometryStepper",
           "fit_dynamics"]
