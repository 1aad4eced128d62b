"""Training and inference give the reference build's numbers bit for bit.

``tests/data/mnn_bits.npz`` holds the results of the fixed-seed workloads of
``tests/mnn_bits.py`` as produced by the build the README and docs tables
were trained with (regenerate it with that build, see the script). Any change
of the order of floating-point operations in the core shows up here.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from mnn_bits import FULL, digest, workloads
from snmnn import SNMNN

FIXTURE = Path(__file__).resolve().parent / "data" / "mnn_bits.npz"


@pytest.fixture(scope="module")
def results() -> dict[str, np.ndarray]:
    return workloads(SNMNN)


@pytest.fixture(scope="module")
def stored() -> dict[str, np.ndarray]:
    with np.load(FIXTURE) as z:
        return {k: z[k] for k in z.files}


def test_fixture_inputs_are_the_ones_it_was_made_from(results: dict[str, np.ndarray],
                                                       stored: dict[str, np.ndarray]) -> None:
    assert np.array_equal(digest(results["inputs_digest"]), stored["inputs_digest#sha256"]), (
        "numpy draws other synthetic data than when the fixture was made; regenerate it with the "
        "reference build (tests/mnn_bits.py)")


def test_every_result_is_bit_identical(results: dict[str, np.ndarray], stored: dict[str, np.ndarray]) -> None:
    names = {k.removesuffix("#sha256") for k in stored if k.endswith("#sha256")}
    assert names == set(results), f"workloads changed: {sorted(names ^ set(results))}"
    differ = []
    for name, got in sorted(results.items()):
        if not np.array_equal(digest(got), stored[f"{name}#sha256"]):
            detail = ""
            if name in stored:
                want = stored[name]
                if want.shape == got.shape:
                    bad = np.flatnonzero(want.view(np.uint64) != got.view(np.uint64))
                    detail = f" ({bad.size} of {got.size} values, max |diff| {np.abs(want - got).max():.3e})"
            differ.append(name + detail)
    assert not differ, "results differ from the reference build: " + ", ".join(differ)


def test_full_arrays_match_their_digests(stored: dict[str, np.ndarray]) -> None:
    full = [k for k in stored if not k.endswith("#sha256")]
    assert full and all(k.startswith(FULL) for k in full)
    for k in full:
        assert np.array_equal(digest(stored[k]), stored[f"{k}#sha256"]), k


def test_a_changed_bit_is_detected(results: dict[str, np.ndarray], stored: dict[str, np.ndarray]) -> None:
    w = results["sgd/W1"].copy()
    w.view(np.uint64)[0, 0] ^= 1
    assert not np.array_equal(digest(w), stored["sgd/W1#sha256"])
    assert np.array_equal(digest(results["sgd/W1"]), stored["sgd/W1#sha256"])
