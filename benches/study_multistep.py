"""Multi-step (TBPTT) training of the pure network on the real Crazyflie flights (docs/estimators.md).

    python benches/study_multistep.py

3:2 split by flight (seed 0), rpm repaired; free-mode 2 s / 10 s windows.
"""

from __future__ import annotations

import time
import warnings

import snmnn
from snmnn import study
from snmnn.estimator import Estimator


def main() -> None:
    warnings.simplefilter("ignore")
    logs = study.load_crazyflie()
    cfgs = [
        study.Config(
            "delta+thrust one-step",
            lambda s: Estimator(gamma=1.0, hidden=[100], target="delta", features="thrust", seed=s),
            50,
        ),
        study.Config(
            "delta+thrust multi-step K=50 adam",
            lambda s: Estimator(
                gamma=1.0,
                hidden=[100],
                target="delta",
                features="thrust",
                seed=s,
                loss="multi-step",
                window=50,
                optimizer="adam",
            ),
            20,
        ),
        study.Config(
            "delta+thrust multi-step K=100 adam",
            lambda s: Estimator(
                gamma=1.0,
                hidden=[100],
                target="delta",
                features="thrust",
                seed=s,
                loss="multi-step",
                window=100,
                optimizer="adam",
            ),
            20,
        ),
        study.Config(
            "delta paper multi-step K=50 adam",
            lambda s: Estimator(
                gamma=1.0,
                hidden=[100],
                target="delta",
                seed=s,
                loss="multi-step",
                window=50,
                optimizer="adam",
            ),
            20,
        ),
    ]
    seed = 0
    train, test = snmnn.split_flights(logs, ratio=(3, 2), seed=seed)
    t0 = time.time()
    cmp = study.run(train, test, cfgs, seed)
    print(cmp.to_markdown(compact=True))
    print(f"{time.time() - t0:.1f} s")


if __name__ == "__main__":
    main()
