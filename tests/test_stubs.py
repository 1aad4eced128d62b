"""The type stubs of the compiled core match what it exports."""

import shutil
import subprocess
import sys

import pytest


def test_core_stubs_match_runtime():
    pytest.importorskip("mypy")
    if shutil.which(sys.executable) is None:
        pytest.skip("no python executable")
    res = subprocess.run([sys.executable, "-m", "mypy.stubtest", "snmnn._core"],
                         capture_output=True, text=True, timeout=300, check=False)
    assert res.returncode == 0, res.stdout + res.stderr
