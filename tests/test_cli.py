"""The snmnn command line: every command, its files, and clean errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from snmnn.cli import main


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "snmnn.cli", *args], capture_output=True,
                          text=True, timeout=600, check=False)


def _png(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", path
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def test_help_for_every_command():
    for cmd in ("demo", "simulate", "train", "evaluate", "sweep", "info"):
        res = run(cmd, "--help")
        assert res.returncode == 0 and "usage: snmnn " + cmd in res.stdout


def test_demo_quick_writes_its_files(tmp_path):
    out = tmp_path / "demo"
    res = run("demo", "--quick", "--out", str(out), "--no-progress")
    assert res.returncode == 0, res.stderr
    assert "| SN-MNN | teacher |" in res.stdout and "| EKF GPS (no outage) | fused |" in res.stdout
    for name in ("table.md", "table.csv", "results.json", "loss.png", "trajectory.png", "error.png"):
        assert (out / name).stat().st_size > 0, name
    for name in ("loss.png", "trajectory.png", "error.png"):
        w, h = _png(out / name)
        assert w >= 600 and h >= 350
    summary = json.loads((out / "results.json").read_text())
    modes = {(r["name"], r["mode"]) for r in summary["rows"]}
    assert {("SN-MNN", "teacher"), ("MNN", "free"), ("SN-MNN", "fused"), ("EKF IMU+baro", "fused"),
            ("physics dead reckoning", "free"), ("persistence", "teacher")} <= modes
    assert summary["lipschitz_bound"]["SN-MNN"] <= 1.0 + 2e-3
    assert (out / "table.md").read_text().count("\n|") == len(summary["rows"]) + 1


def test_simulate_train_evaluate_info_sweep(tmp_path):
    logs = []
    for i, pattern in enumerate(["random", "circle", "square"]):
        path = tmp_path / f"f{i}.{'tlog' if i == 0 else 'csv'}"
        res = run("simulate", pattern, "-o", str(path), "--duration", "20", "--seed", str(i))
        assert res.returncode == 0, res.stderr
        assert path.stat().st_size > 0
        logs.append(str(path))
    res = run("info", logs[0])
    assert res.returncode == 0, res.stderr
    assert "duration" in res.stdout and "rpm" in res.stdout and "acc" in res.stdout
    model = tmp_path / "m.snmnn"
    res = run("train", *logs[:2], "-o", str(model), "--estimator", "paper", "--epochs", "2",
              "--hidden", "8", "--no-progress")
    assert res.returncode == 0, res.stderr
    assert model.stat().st_size > 0 and "Lipschitz bound" in res.stdout
    rec = tmp_path / "rec.snmnn"
    res = run("train", *logs[:2], "-o", str(rec), "--no-progress")  # the recommended estimator
    assert res.returncode == 0, res.stderr
    assert "recommended estimator, the odometry filter" in res.stdout
    phys = tmp_path / "phys.snmnn"
    res = run("train", *logs[:2], "-o", str(phys), "--estimator", "physics", "--no-progress")
    assert res.returncode == 0, res.stderr
    assert "residual-offset adaptation" in res.stdout and "c = " in res.stdout
    res = run("evaluate", str(rec), logs[2], "--windows", "2", "--no-fusion", "--out",
              str(tmp_path / "ev_rec"), "--no-progress")
    assert res.returncode == 0, res.stderr
    assert "| rec | free |" in res.stdout
    out = tmp_path / "ev"
    res = run("evaluate", str(model), logs[2], "--train", *logs[:2], "--windows", "2", "--out", str(out),
              "--no-progress")
    assert res.returncode == 0, res.stderr
    assert "| m | teacher |" in res.stdout and (out / "evaluation.csv").stat().st_size > 0
    out = tmp_path / "sw"
    res = run("sweep", *logs, "--gammas", "1", "none", "--epochs", "1", "--hidden", "4", "--windows", "2",
              "--out", str(out), "--no-progress", "--workers", "1")
    assert res.returncode == 0, res.stderr
    assert "MNN seed=0" in res.stdout
    assert _png(out / "rmse_per_gamma.png")[0] > 0 and (out / "sweep.md").stat().st_size > 0


@pytest.mark.parametrize("args,words", [
    (["info", "/nonexistent/flight.ulg"], "no such file"),
    (["train", "/nonexistent.csv", "-o", "m.snmnn"], "no such file"),
    (["evaluate", "/nonexistent.snmnn", "x.csv"], "no such model file"),
    (["simulate", "circle", "-o", "x.txt"], ".csv or .tlog"),
])
def test_errors_are_one_line_exit_2(args, words, tmp_path):
    res = subprocess.run([sys.executable, "-m", "snmnn.cli", *args], capture_output=True, text=True,
                         cwd=tmp_path, timeout=120, check=False)
    assert res.returncode == 2
    assert words in res.stderr and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_unreadable_log_and_bad_arguments(tmp_path, capsys):
    bad = tmp_path / "garbage.ulg"
    bad.write_text("not a log at all\n")
    assert main(["info", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "garbage.ulg" in err and len(err.strip().splitlines()) == 1
    for args in (["sweep", "x.csv", "--gammas", "0"], ["train", "x.csv"], ["simulate", "spiral", "-o", "a.csv"]):
        with pytest.raises(SystemExit) as info:
            main(args)
        assert info.value.code == 2


# -- a new user's first hour --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def csv_logs(tmp_path_factory) -> list[str]:
    from snmnn import simulate

    d = tmp_path_factory.mktemp("logs")
    paths = []
    for i, pattern in enumerate(["random", "circle"]):
        p = d / f"f{i}.csv"
        simulate(pattern, 12.0, seed=i).to_csv(p)
        paths.append(str(p))
    return paths


def test_help_shows_defaults_and_describes_every_argument():
    res = run("train", "--help")
    assert res.returncode == 0
    text = " ".join(res.stdout.split())
    for words in ("--lr LR learning rate", "(default: 0.001)", "(default: 50)", "(default: [100])",
                  "LOG flight log files", "(default: recommended)"):
        assert words in text, words
    res = run("evaluate", "--help")
    text = " ".join(res.stdout.split())
    for words in ("model model file written by snmnn train", "--out OUT output folder",
                  "(default: out/evaluate)", "--windows S [S ...] outage window lengths",
                  "(default: [2.0, 10.0, 30.0, 60.0])"):
        assert words in text, words
    assert "--omega-max RPM" in run("info", "--help").stdout


@pytest.mark.parametrize(("estimator", "option", "value"), [
    ("recommended", "--epochs", "5"), ("recommended", "--gamma", "2"),
    ("recommended", "--hidden", "8"), ("physics", "--epochs", "5"), ("physics", "--rate", "25"),
    ("hybrid", "--hidden", "8"), ("hybrid", "--lr", "0.01")])
def test_train_refuses_options_the_estimator_does_not_use(csv_logs, tmp_path, estimator, option,
                                                          value):
    out = tmp_path / "m.snmnn"
    assert main(["train", *csv_logs, "-o", str(out), "--estimator", estimator, option, value]) == 2
    assert not out.exists()


def test_train_refusal_message(csv_logs, tmp_path, capsys):
    assert main(["train", csv_logs[0], "-o", str(tmp_path / "m"), "--epochs", "5",
                 "--hidden", "8"]) == 2
    err = capsys.readouterr().err
    assert "--hidden, --epochs: not used by --estimator recommended" in err
    assert len(err.strip().splitlines()) == 1


def test_outputs_are_checked_before_training(csv_logs, tmp_path, capsys, monkeypatch):
    import snmnn.estimator

    def no_fit(*_a, **_k):
        raise AssertionError("trained before checking the output")

    monkeypatch.setattr(snmnn.estimator.Estimator, "fit", no_fit)
    assert main(["train", *csv_logs, "-o", "/no/such/dir/m", "--estimator", "paper"]) == 2
    assert "/no/such/dir/m: folder /no/such/dir does not exist" in capsys.readouterr().err
    assert main(["train", *csv_logs, "-o", str(tmp_path), "--estimator", "paper"]) == 2
    assert "is a directory" in capsys.readouterr().err
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["evaluate", str(blocker), csv_logs[0], "--out", str(blocker / "sub")]) == 2
    assert main(["simulate", "circle", "-o", "/no/such/dir/f.csv"]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_input_errors_say_what_is_wrong(csv_logs, tmp_path, capsys):
    assert main(["info", str(tmp_path)]) == 2
    assert "is a directory, not a flight log" in capsys.readouterr().err
    assert main(["evaluate", str(tmp_path), csv_logs[0]]) == 2
    assert "is a directory, not a model file" in capsys.readouterr().err
    text = tmp_path / "model.txt"
    text.write_text("these are not weights\n")
    assert main(["evaluate", str(text), csv_logs[0]]) == 2
    err = capsys.readouterr().err
    assert "not a zip archive" in err and "allow_pickle" not in err
    assert main(["live", "--model", str(text), "--connect", "udpin:127.0.0.1:0"]) == 2
    assert "model.txt" in capsys.readouterr().err


def test_info_takes_omega_max(ardupilot_bin, capsys):
    assert main(["info", str(ardupilot_bin), "--allow-commanded"]) == 2
    err = capsys.readouterr().err
    assert "give --omega-max" in err and "pass omega_max" not in err
    assert main(["info", str(ardupilot_bin), "--allow-commanded", "--omega-max", "20000"]) == 0
    out, err = capsys.readouterr()
    assert "omega_max 20000 rev/min" in out
    notes = [line for line in err.splitlines() if line.strip()]
    assert len(notes) == 1 and notes[0].startswith(f"note: {ardupilot_bin}: ")


def test_evaluate_prints_one_notice_line_per_flight(tmp_path, crazyflie_files):
    # the Crazyflie flights have no barometer and no GNSS fix: the EKF rows warn for each
    # flight, many times (32 lines of raw UserWarnings for two test flights before)
    logs = [str(p) for p in sorted(crazyflie_files, key=lambda p: p.stat().st_size)[:3]]
    model = tmp_path / "rec.snmnn"
    assert run("train", *logs[:2], "-o", str(model), "--no-progress").returncode == 0
    res = run("evaluate", str(model), logs[2], "--train", *logs[:2], "--windows", "2",
              "--out", str(tmp_path / "ev"), "--no-progress")
    assert res.returncode == 0, res.stderr
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert "Warning" not in res.stderr and "site-packages" not in res.stderr
    assert all(line.startswith("note: ") for line in lines), lines
    owners = [line.split(": ")[1] for line in lines]
    assert len(owners) == len(set(owners)), lines  # one line per flight
    assert any("(x" in line for line in lines)  # repeats are counted, not repeated
    assert logs[2] in owners


def test_train_hybrid_defaults_to_its_own_epochs(csv_logs, tmp_path, capsys, monkeypatch):
    """--estimator hybrid trains models.HYBRID_EPOCHS epochs (what the study and
    the tables use) unless --epochs is given, not the paper network's 50."""
    from snmnn import models
    from snmnn.hybrid import HybridEstimator

    seen: list[int] = []

    def record_fit(self, logs, *, epochs, progress=True):
        seen.append(epochs)
        raise SystemExit(0)

    monkeypatch.setattr(HybridEstimator, "fit", record_fit)
    for extra, want in (([], models.HYBRID_EPOCHS), (["--epochs", "3"], 3)):
        with pytest.raises(SystemExit):
            main(["train", *csv_logs, "-o", str(tmp_path / "m"), "--estimator", "hybrid", *extra])
        assert seen[-1] == want
    assert models.HYBRID_EPOCHS != 50
