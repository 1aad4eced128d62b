"""The ``snmnn`` command line: demo, simulate, train, evaluate, sweep, info, live.

Every command prints its result as a table and writes it to files; long work
shows progress bars. Bad arguments or unreadable files end with a one-line
message and exit code 2 (no traceback).
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import sys
import warnings
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, Self

__all__ = ["main"]

#: What a flight log may be, for the help texts.
_LOG_HELP = ("flight log files (PX4 .ulg, MAVLink .tlog, ArduPilot DataFlash .bin, Crazyflie "
             "uSD-deck log, CSV); the format is read from the content")


class CliError(Exception):
    """A user error: printed as one line, exit code 2."""


class _Help(argparse.ArgumentDefaultsHelpFormatter):
    """Shows "(default: ...)" for options with a default worth showing."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        d = action.default
        if d is None or d is argparse.SUPPRESS or isinstance(d, bool) or d == [] or "%(default)" in text:
            return text
        return super()._get_help_string(action) or text


class _Explicit(argparse.Action):
    """Stores the value and records that the option was given (see :func:`_given`)."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:
        setattr(namespace, self.dest, values)
        given = set(getattr(namespace, "_given", set()))
        given.add(self.dest)
        namespace._given = given


def _given(args: argparse.Namespace) -> set[str]:
    """The destinations of the :class:`_Explicit` options given on the command line."""
    return set(getattr(args, "_given", set()))


class _Notices:
    """Collects the warnings of a stretch of work; prints one summary line per flight.

    Warnings (missing barometer, a synthetic GPS fix, a truncated log ...)
    otherwise print once per call site with source lines from inside the
    package, repeat for every flight and break the progress bars. A warning
    belongs to the flight whose path it names.
    """

    def __init__(self, flights: Sequence[str] = ()) -> None:
        self.flights = sorted({str(f) for f in flights}, key=len, reverse=True)
        self._cm = warnings.catch_warnings(record=True)
        self._records: list[warnings.WarningMessage] = []

    def __enter__(self) -> Self:
        records = self._cm.__enter__()
        assert records is not None  # record=True
        self._records = records  # filled as warnings arrive: not a copy
        warnings.simplefilter("always")
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._cm.__exit__(exc_type, exc, tb)
        for line in self.summary():
            print(line, file=sys.stderr)

    def summary(self) -> list[str]:
        """One ``note:`` line per flight (and one for notices naming no flight)."""
        groups: dict[str, Counter[str]] = {}
        for w in self._records:
            text = str(w.message).strip()
            owner = next((f for f in self.flights if f in text), "")
            if owner:
                text = text.replace(f"{owner}: ", "", 1).replace(owner, "this flight")
            groups.setdefault(owner, Counter())[text] += 1
        lines = []
        for owner, counts in groups.items():
            n = sum(counts.values())
            parts = "; ".join(t + (f" (x{k})" if k > 1 else "") for t, k in counts.items())
            lines.append(f"note: {owner or 'snmnn'}: {n} notice{'s' if n > 1 else ''}: {parts}")
        return lines


def _check_input(path: str, what: str) -> None:
    """A readable file, or a CliError that says what is wrong with it."""
    p = Path(path)
    if p.is_dir():
        raise CliError(f"{path}: is a directory, not a {what}")
    if not p.exists():
        raise CliError(f"{path}: no such {'file' if what == 'flight log' else what}")
    if not os.access(p, os.R_OK):
        raise CliError(f"{path}: cannot read it (permission denied)")


def _check_output_file(path: str) -> None:
    """Fails now, before any long work, if ``path`` cannot be written."""
    p = Path(path)
    parent = p.parent if str(p.parent) else Path(".")
    if p.is_dir():
        raise CliError(f"{path}: is a directory; give a file name")
    if not parent.is_dir():
        raise CliError(f"{path}: folder {parent} does not exist" if not parent.exists()
                       else f"{path}: {parent} is not a folder")
    if not os.access(parent, os.W_OK):
        raise CliError(f"{path}: cannot write in {parent} (permission denied)")


def _check_output_dir(path: str) -> Path:
    """Creates the output folder now, before any long work; CliError if it cannot be."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise CliError(f"{path}: exists and is not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CliError(f"{path}: cannot create the output folder ({exc.strerror or exc})") from None
    if not os.access(p, os.W_OK):
        raise CliError(f"{path}: cannot write in it (permission denied)")
    return p


def _hint(message: str) -> str:
    """A loader's advice in the CLI's words ("pass omega_max" -> "give --omega-max ...")."""
    return (message.replace("pass allow_commanded=True", "give --allow-commanded")
            .replace("pass omega_max", "give --omega-max RPM (the motors' full-scale rev/min)"))


def _gamma(text: str) -> float | None:
    if text.lower() in ("none", "plain", "mnn"):
        return None
    try:
        g = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"gamma must be a positive number or 'none', got {text!r}") from None
    if not (math.isfinite(g) and g > 0):
        raise argparse.ArgumentTypeError(f"gamma must be a positive number or 'none', got {text!r}")
    return g


def _positive(kind: type) -> Any:
    def parse(text: str) -> Any:
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a positive {kind.__name__}, got {text!r}") from None
        if not v > 0:
            raise argparse.ArgumentTypeError(f"expected a positive {kind.__name__}, got {text!r}")
        return v

    return parse


def _load(paths: Sequence[str], allow_commanded: bool = False,
          omega_max: float | None = None) -> list[Any]:
    """Loads the logs; their warnings become one summary line per flight."""
    from snmnn.logs import LogError, load_log

    for p in paths:
        _check_input(p, "flight log")
    opts: dict[str, Any] = {}
    if allow_commanded:
        opts["allow_commanded"] = True
    if omega_max is not None:
        opts["omega_max"] = omega_max
    logs = []
    with _Notices(paths):
        for p in paths:
            try:
                logs.append(load_log(p, **opts))
            except LogError as exc:
                raise CliError(_hint(str(exc))) from None
    return logs


def _load_args(args: argparse.Namespace, paths: Sequence[str]) -> list[Any]:
    return _load(paths, args.allow_commanded, args.omega_max)


def _write_table(comp: Any, out: Path, stem: str) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    md, csv_path = out / f"{stem}.md", out / f"{stem}.csv"
    md.write_text(comp.to_markdown(), encoding="utf-8")
    comp.to_csv(csv_path)
    return [md, csv_path]


# -- commands ------------------------------------------------------------------
def cmd_demo(args: argparse.Namespace) -> int:
    from snmnn.demo import run_demo

    _check_output_dir(args.out)
    with _Notices():
        res = run_demo(args.out, quick=args.quick, progress=not args.no_progress)
    print(res.comparison.to_markdown())
    stages = ", ".join(f"{k} {v:.1f} s" for k, v in res.seconds.items())
    print(f"time: {stages}")
    for name, path in res.files.items():
        print(f"wrote {name}: {path}")
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    from snmnn.logs import write_tlog
    from snmnn.sim import simulate

    out = Path(args.output)
    if out.suffix.lower() not in (".csv", ".tlog"):
        raise CliError(f"{out}: choose the format by the extension, .csv or .tlog")
    _check_output_file(args.output)
    log = simulate(args.pattern, args.duration, seed=args.seed, rate_hz=args.rate)
    if out.suffix.lower() == ".csv":
        log.to_csv(out)
    else:
        write_tlog(log, out)
    print(f"simulated {args.pattern} for {log.duration:.1f} s at {args.rate:g} Hz "
          f"({len(log)} samples), wrote {out}")
    return 0


#: Options of ``snmnn train`` that an estimator kind does not use.
_UNUSED_BY = {
    "recommended": ("hidden", "features", "target", "epochs", "lr", "gamma"),
    "physics": ("gamma", "hidden", "features", "target", "rate", "epochs", "lr"),
    "hybrid": ("hidden", "features", "target", "rate", "lr"),
    "odometry": ("hidden", "features", "target", "epochs", "lr", "gamma"),
    "paper": (),
}
_WHY_UNUSED = {
    "recommended": "the odometry filter fitted by least squares, no network "
                   "(snmnn.recommended)",
    "physics": "Eq. (1) physics with no network to train",
    "hybrid": "its residual network's size, inputs, rate and learning rate are fixed "
              "(snmnn.models.hybrid)",
    "odometry": "the IMU + rotor-dynamics filter fitted by least squares, no network "
                "(snmnn.odometry.OdometryEstimator)",
}


def cmd_train(args: argparse.Namespace) -> int:
    from snmnn import models
    from snmnn.estimator import Estimator

    unused = [f"--{d}" for d in _UNUSED_BY[args.estimator] if d in _given(args)]
    if unused:
        raise CliError(f"{', '.join(unused)}: not used by --estimator {args.estimator} "
                       f"({_WHY_UNUSED[args.estimator]}); drop them, or train "
                       "--estimator paper")
    _check_output_file(args.output)
    logs = _load_args(args, args.logs)
    est: Any
    with _Notices(args.logs):
        if args.estimator == "physics":
            est = models.adaptive_physics(seed=args.seed)
            est.fit(logs, epochs=models.RECOMMENDED_EPOCHS, progress=False)
        elif args.estimator == "hybrid":
            est = models.hybrid(seed=args.seed, gamma=args.gamma)
            # the hybrid's residual network is trained HYBRID_EPOCHS unless --epochs is given
            epochs = args.epochs if "epochs" in _given(args) else models.HYBRID_EPOCHS
            loss = est.fit(logs, epochs=epochs, progress=not args.no_progress)
        elif args.estimator in ("recommended", "odometry"):
            # models.recommended() is this filter with its defaults; --rate sets its clock
            from snmnn.odometry import OdometryEstimator

            est = OdometryEstimator(rate_hz=args.rate, seed=args.seed)
            est.fit(logs, epochs=models.RECOMMENDED_EPOCHS, progress=False)
        else:
            est = Estimator(gamma=args.gamma, hidden=args.hidden, features=args.features,
                            target=args.target, rate_hz=args.rate, seed=args.seed, lr=args.lr)
            loss = est.fit(logs, epochs=args.epochs, progress=not args.no_progress)
    if args.estimator == "physics":
        p = est.physics
        print(f"fitted Eq. (1) physics with residual-offset adaptation on {len(logs)} flight(s): "
              f"c = {p.c:.4g} m/s^2, k_d = {p.k_d:.4g} 1/s")
    elif args.estimator in ("recommended", "odometry"):
        which = "the recommended estimator, " if args.estimator == "recommended" else ""
        print(f"fitted {which}the odometry filter (IMU + rotor drag + thrust + velocity prior) "
              f"on {len(logs)} flight(s)")
    elif args.estimator == "hybrid":
        print(f"trained the hybrid (physics + SN-MNN residual, gamma {args.gamma}) on {len(logs)} "
              f"flight(s) for {len(loss)} epochs")
    else:
        print(f"trained {est!r} on {len(logs)} flight(s) for {len(loss)} epochs; final loss "
              f"{loss[-1]:.4g} (standardised MSE); Lipschitz bound {est.net.lipschitz_bound():.4g}")
    est.save(args.output)
    print(f"wrote {args.output}")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from snmnn.evaluate import compare
    from snmnn.models import load_model

    _check_input(args.model, "model file")
    est: Any = load_model(args.model)
    out = _check_output_dir(args.out)
    test = _load_args(args, args.logs)
    train = _load_args(args, args.train) if args.train else []
    with _Notices([*args.logs, *args.train]):
        comp = compare(train, test, estimators={Path(args.model).stem: est}, windows=args.windows,
                       fusion=False if args.no_fusion else None, progress=not args.no_progress)
    print(comp.to_markdown())
    for p in _write_table(comp, out, "evaluation"):
        print(f"wrote {p}")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    import concurrent.futures as cf

    from snmnn.logs import split_flights
    from snmnn.sweep import sweep

    out = _check_output_dir(args.out)
    logs = _load_args(args, args.logs)
    if len(logs) < 2:
        raise CliError("sweep: need at least 2 flights (they are split 3:2 by flight)")
    train, test = split_flights(logs, ratio=(3, 2), seed=args.seed)
    executor: cf.Executor | None = None
    client = None
    if args.scheduler:
        from distributed import Client

        client = Client(args.scheduler)
        executor = client.get_executor()
    elif args.workers:
        executor = cf.ProcessPoolExecutor(max_workers=args.workers)
    try:
        with _Notices(args.logs):
            res = sweep(train, test, args.gammas, seeds=args.seeds, executor=executor,
                        epochs=args.epochs, windows=args.windows, hidden=args.hidden,
                        features=args.features, target=args.target, rate_hz=args.rate,
                        progress=not args.no_progress)
    finally:
        if client is not None:
            client.close()
        elif executor is not None:
            executor.shutdown()
    print(res.to_markdown())
    for p in _write_table(res, out, "sweep"):
        print(f"wrote {p}")
    res.plot(out / "rmse_per_gamma.png")
    print(f"wrote {out / 'rmse_per_gamma.png'}")
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    log = _load_args(args, [args.log])[0]
    rates = log.meta.get("rates", {})
    print(f"{args.log}: {log.meta.get('format', log.meta.get('source', ''))}")
    print(f"  duration   {log.duration:.3f} s, {len(log)} samples on a common clock at {log.rate_hz:.3g} Hz")
    print(f"  vehicle    {log.meta.get('vehicle', 'unknown')}")
    print(f"  rpm        {log.rpm_source}, omega_max {log.omega_max:g} rev/min")
    print(f"  origin     {log.origin if log.origin is not None else 'none (local frame only)'}")
    print(f"  {'stream':<10} {'native rate (Hz)':>16}  range")
    for name in log.streams():
        arr = getattr(log, name)
        native = rates.get(name)
        lo, hi = float(arr.min()), float(arr.max())
        rate = f"{native:.4g}" if isinstance(native, (int, float)) else "-"
        print(f"  {name:<10} {rate:>16}  {lo:.4g} .. {hi:.4g}")
    for name, arr in getattr(log, "extra", {}).items():
        print(f"  {name:<10} {'(extra)':>16}  shape {tuple(arr.shape)}")
    return 0


def cmd_live(args: argparse.Namespace) -> int:
    import signal
    import threading

    from snmnn.live import (
        AccuracyModel,
        LiveConfig,
        LiveEstimator,
        LiveLink,
        calibrate_accuracy,
        ratelimit,
    )
    from snmnn.models import load_model

    logging.basicConfig(level=getattr(logging, args.log_level.upper()), stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(message)s")
    # one line per kind of warning per status period, with a count of the rest
    ratelimit.install("snmnn.live", period_s=max(args.status_every, 1.0))
    _check_input(args.model, "model file")
    est = load_model(args.model)
    if args.calibrate:
        flights = _load(args.calibrate)
        with _Notices(args.calibrate):
            accuracy = calibrate_accuracy(est, flights)
    elif args.accuracy:
        h0, hr, v0, vr = args.accuracy
        accuracy = AccuracyModel(h0, hr, v0, vr, source="--accuracy")
    else:
        accuracy = AccuracyModel()
    recorded = getattr(est, "omega_max", None)
    omega_max = args.omega_max if args.omega_max is not None else recorded
    if omega_max is None:
        raise CliError(f"{args.model}: the model records no omega_max (its training flights "
                       "differed, or its kind does not record one); give --omega-max")
    if args.omega_max is not None and recorded is not None and args.omega_max != recorded:
        logging.getLogger("snmnn.live").warning(
            "--omega-max %g differs from the %g rev/min the model was trained with",
            args.omega_max, recorded)
    cfg = LiveConfig(omega_max=omega_max, origin=tuple(args.origin) if args.origin else None,
                     send_hz=args.send_rate, send=args.send, position=args.position,
                     max_eph=args.max_eph, gps_timeout_s=args.gps_timeout,
                     max_outage_s=args.max_outage, system_id=args.sysid, accuracy=accuracy)
    if cfg.send_hz > est.rate_hz:
        raise CliError(f"--send-rate {cfg.send_hz:g} Hz is above the model's rate {est.rate_hz:g} Hz")
    try:
        live = LiveEstimator(est, cfg)
    except (AttributeError, TypeError) as exc:
        raise CliError(f"{args.model}: the live loop cannot run a {type(est).__name__} "
                       f"({type(exc).__name__}: {exc})") from None
    if args.outage_at is not None:
        live.command_outage(True, t=args.outage_at)
    link = LiveLink(live, args.connect, baud=args.baud, gps_id=args.gps_id,
                    status_s=args.status_every)
    stop = threading.Event()
    if hasattr(signal, "SIGUSR1"):
        signal.signal(signal.SIGUSR1, lambda *_: live.command_outage(not live.commanded))
    # Ctrl-C and SIGTERM stop the loop cleanly; installed explicitly because a
    # process started in the background by a non-interactive shell inherits
    # SIGINT as ignored, and Python then never raises KeyboardInterrupt
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    if hasattr(signal, "SIGTERM"):
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
    stats = link.run(stop, duration_s=args.duration)
    print(f"live: {stats.messages} messages in, {stats.fixes} GPS_INPUT fixes sent in "
          f"{stats.wall_s:.1f} s, {stats.reconnects} reconnects")
    return 0


def _parser() -> argparse.ArgumentParser:
    from snmnn.models import HYBRID_EPOCHS

    p = argparse.ArgumentParser(prog="snmnn", description="GPS-denied position estimation with "
                                "spectrally normalised memory neuron networks.",
                                formatter_class=_Help)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def command(name: str, **kw: Any) -> argparse.ArgumentParser:
        return sub.add_parser(name, formatter_class=_Help, **kw)

    def common(sp: argparse.ArgumentParser, logs: bool = True) -> None:
        sp.add_argument("--no-progress", action="store_true", help="no progress bars")
        if logs:
            sp.add_argument("--allow-commanded", action="store_true",
                            help="accept commanded motor outputs when a log has no measured rpm")
            sp.add_argument("--omega-max", type=_positive(float), default=None, metavar="RPM",
                            help="full-scale rotor speed, rev/min, for logs whose rpm must be "
                            "derived from motor outputs (default: what each log records)")

    def model_opts(sp: argparse.ArgumentParser, explicit: bool = False) -> None:
        act: Any = _Explicit if explicit else "store"
        sp.add_argument("--hidden", type=_positive(int), nargs="+", default=[100], metavar="N",
                        help="hidden layer widths of the network", action=act)
        sp.add_argument("--features", default="paper", choices=["paper", "euler", "thrust"],
                        help="network inputs: paper = previous position, rotor speeds, attitude "
                        "quaternion; euler = roll-pitch-yaw for the quaternion; thrust = paper "
                        "plus the thrust vector",
                        action=act)
        sp.add_argument("--target", default="position", choices=["position", "delta"],
                        help="what the network predicts: the next position or its change", action=act)
        sp.add_argument("--rate", type=_positive(float), default=50.0,
                        help="sample rate the logs are resampled to, Hz", action=act)
        sp.add_argument("--epochs", type=_positive(int), default=50,
                        help="training epochs (train --estimator hybrid: "
                             f"{HYBRID_EPOCHS} unless given)", action=act)
        sp.add_argument("--seed", type=int, default=0, help="seed of the weights and the shuffling")

    windows_help = "outage window lengths, s (each tiled over every test flight)"

    sp = command("demo", help="simulate, train, fuse and evaluate (the main job)",
                 description="The paper's experiment on simulated flights: writes the "
                 "table (md, csv, json) and figures to --out.")
    sp.add_argument("--out", default="out/demo", help="output folder")
    sp.add_argument("--quick", action="store_true", help="a small run (well under 30 s)")
    common(sp, logs=False)
    sp.set_defaults(func=cmd_demo)

    sp = command("simulate", help="simulate one flight to a .csv or .tlog file")
    sp.add_argument("pattern", choices=["hover", "circle", "square", "figure8", "random"],
                    help="flight pattern")
    sp.add_argument("-o", "--output", required=True, help="output file (.csv or .tlog)")
    sp.add_argument("--duration", type=_positive(float), default=60.0, help="seconds")
    sp.add_argument("--seed", type=int, default=0, help="seed of the flight and its noise")
    sp.add_argument("--rate", type=_positive(float), default=50.0, help="log rate, Hz")
    sp.set_defaults(func=cmd_simulate)

    sp = command("train", help="train an estimator on flight logs",
                 description="Fits an estimator on flight logs and writes it as a model file. "
                 "The network options (--gamma, --hidden, --features, --target, --rate, "
                 "--epochs, --lr) apply to --estimator paper; the recommended and physics estimators "
                 "have no network and the hybrid's is fixed except --gamma and --epochs; an option "
                 "the chosen estimator does not use is refused.")
    sp.add_argument("logs", nargs="+", metavar="LOG", help=_LOG_HELP)
    sp.add_argument("--estimator", choices=["recommended", "physics", "hybrid", "odometry", "paper"],
                    default="recommended",
                    help="recommended: the odometry filter, IMU + rotor drag + thrust "
                    "(docs/odometry.md: better than the others on every data set here; needs the "
                    "IMU; snmnn live flies it without the barometer); odometry: the same; "
                    "physics: Eq. (1) physics with residual-offset adaptation (no IMU needed); "
                    "hybrid: physics with an SN-MNN residual; paper: the paper's SN-MNN")
    sp.add_argument("-o", "--output", required=True, help="model file to write")
    sp.add_argument("--gamma", type=_gamma, default=1.0, action=_Explicit,
                    help="Lipschitz bound of the network (in standardised units), or 'none' "
                    "for the plain MNN")
    sp.add_argument("--lr", type=_positive(float), default=1e-3, action=_Explicit,
                    help="learning rate of the network's weights (SGD)")
    model_opts(sp, explicit=True)
    common(sp)
    sp.set_defaults(func=cmd_train)

    sp = command("evaluate", help="evaluate a model on flights against the baselines")
    sp.add_argument("model", help="model file written by snmnn train")
    sp.add_argument("logs", nargs="+", metavar="LOG", help="test flights: " + _LOG_HELP)
    sp.add_argument("--train", nargs="+", default=[], metavar="LOG",
                    help="training flights (fits the physics baseline)")
    sp.add_argument("--windows", type=_positive(float), nargs="+", default=[2.0, 10.0, 30.0, 60.0],
                    metavar="S", help=windows_help)
    sp.add_argument("--no-fusion", action="store_true", help="skip the EKF rows")
    sp.add_argument("--out", default="out/evaluate",
                    help="output folder for evaluation.md and evaluation.csv")
    common(sp)
    sp.set_defaults(func=cmd_evaluate)

    sp = command("sweep", help="train and evaluate one model per gamma")
    sp.add_argument("logs", nargs="+", metavar="LOG",
                    help=_LOG_HELP + "; split 3:2 by flight into training and test")
    sp.add_argument("--gammas", type=_gamma, nargs="+", required=True,
                    help="Lipschitz bounds to train, e.g. 0.5 1 2 none")
    sp.add_argument("--seeds", type=int, nargs="+", default=[0], help="one training per seed")
    sp.add_argument("--windows", type=_positive(float), nargs="+", default=[2.0, 10.0, 30.0, 60.0],
                    metavar="S", help=windows_help)
    sp.add_argument("--workers", type=_positive(int), default=None,
                    help="local processes (default: one process, no pool)")
    sp.add_argument("--scheduler", default=None, help="Dask scheduler address (host:port)")
    sp.add_argument("--out", default="out/sweep",
                    help="output folder for sweep.md, sweep.csv and rmse_per_gamma.png")
    model_opts(sp)
    common(sp)
    sp.set_defaults(func=cmd_sweep)

    sp = command("info", help="what streams a log has, their rates, its duration")
    sp.add_argument("log", help="flight log file (" + _LOG_HELP.split("(", 1)[1])
    common(sp)
    sp.set_defaults(func=cmd_info)

    sp = command("live", help="run a model beside an autopilot: MAVLink in, GPS_INPUT out",
                 description="Runs the estimator on a MAVLink stream (rotor speeds, attitude, "
                 "position) and sends GPS_INPUT fixes; see docs/flying.md. Ctrl-C stops. "
                 "SIGUSR1 toggles a requested outage.")
    sp.add_argument("--model", required=True, help="model file (snmnn train)")
    sp.add_argument("--connect", required=True,
                    help="pymavlink connection: udpin:0.0.0.0:14550, tcp:HOST:PORT, /dev/serial0 ...")
    sp.add_argument("--omega-max", type=_positive(float), default=None, metavar="RPM",
                    help="rev/min the rotor speeds are divided by (default: the value the "
                    "model recorded from its training flights)")
    sp.add_argument("--baud", type=_positive(int), default=921600, help="serial baud rate")
    sp.add_argument("--origin", type=float, nargs=3, metavar=("LAT", "LON", "ALT"), default=None,
                    help="local frame origin (default: GPS_GLOBAL_ORIGIN, HOME_POSITION, first fix)")
    sp.add_argument("--send-rate", type=_positive(float), default=10.0, help="GPS_INPUT rate, Hz")
    sp.add_argument("--send", choices=["always", "outage"], default="always",
                    help="send fixes always, or only while the vehicle's GPS is lost")
    sp.add_argument("--position", choices=["local", "gps"], default="local",
                    help="teacher position: LOCAL_POSITION_NED or GPS_RAW_INT")
    sp.add_argument("--max-eph", type=_positive(float), default=200.0,
                    help="GPS_RAW_INT.eph (HDOP x 100) above which GPS counts as lost")
    sp.add_argument("--gps-timeout", type=_positive(float), default=1.0,
                    help="seconds without GPS_RAW_INT that count as lost")
    sp.add_argument("--max-outage", type=_positive(float), default=60.0,
                    help="seconds of dead reckoning after which no fix is sent")
    sp.add_argument("--accuracy", type=float, nargs=4, metavar=("H0", "HRATE", "V0", "VRATE"),
                    default=None, help="stated accuracy h0 + hrate t, v0 + vrate t (m, m/s)")
    sp.add_argument("--calibrate", nargs="+", default=[], metavar="LOG",
                    help="held-out flights to fit the accuracy envelope on")
    sp.add_argument("--gps-id", type=int, default=0, help="GPS_INPUT.gps_id")
    sp.add_argument("--sysid", type=int, default=None, help="vehicle system id (default: first seen)")
    sp.add_argument("--outage-at", type=float, default=None,
                    help="request an outage from this vehicle time (s since boot), for bench tests")
    sp.add_argument("--duration", type=_positive(float), default=None, help="stop after seconds")
    sp.add_argument("--status-every", type=_positive(float), default=10.0,
                    help="seconds between status lines (repeated warnings are summarised as "
                    "often)")
    sp.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error"],
                    help="log level")
    sp.set_defaults(func=cmd_live)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``snmnn`` command. Returns the exit code."""
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (CliError, ValueError, TypeError, OSError, RuntimeError, KeyError) as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f"snmnn {args.command}: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"snmnn {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
