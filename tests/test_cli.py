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
    assert "recommended estimator" in res.stdout and "c = " in res.stdout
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
