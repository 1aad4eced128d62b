"""``snmnn live``: the estimator on a companion computer, MAVLink in, GPS_INPUT out.

* :class:`LiveEstimator` (:mod:`snmnn.live.state`): the state machine, fed
  decoded messages, returning fixes; no I/O.
* :class:`LiveLink` (:mod:`snmnn.live.link`): the pymavlink loop around it.
* :class:`AccuracyModel`, :func:`calibrate_accuracy`
  (:mod:`snmnn.live.accuracy`): the accuracy stated in each fix.

See ``docs/flying.md`` for running it beside a PX4 or ArduPilot autopilot.
"""

from snmnn.live.accuracy import AccuracyModel, calibrate_accuracy
from snmnn.live.link import GPS_INPUT_IGNORE, LiveLink, gps_time
from snmnn.live.state import Fix, LiveConfig, LiveEstimator

__all__ = ["GPS_INPUT_IGNORE", "AccuracyModel", "Fix", "LiveConfig", "LiveEstimator", "LiveLink",
           "calibrate_accuracy", "gps_time"]
