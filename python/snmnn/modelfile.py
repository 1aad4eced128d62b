"""The model file format: a versioned, non-executable NumPy ``.npz`` archive.

A model file is a zip archive of ``.npy`` arrays (numpy's ``savez`` format),
read with ``allow_pickle=False`` so loading a file never runs code. It holds:

* ``__format__``: the string ``"snmnn"``;
* ``__kind__``: what the file holds (``"SNMNN"``, ``"Estimator"``, ...);
* ``__version__``: the integer format version (currently 1);
* ``__meta__``: a JSON object (configuration, scaler statistics, ...);
* any number of float64 / uint64 arrays named by the kind (for ``SNMNN``:
  ``W1..WL``, ``Q1..QL``, ``b1..bL``, ``a0..aL``, ``c``, the power-iteration
  vectors ``uW1..``, ``uQ1..`` and the shuffling generator's state ``rng``;
  for ``Estimator`` the same under ``net.`` plus the scaler statistics
  ``x_mean``, ``x_std``, ``y_mean``, ``y_std``; ``HybridEstimator`` adds its
  fitted physics in the header).

Anything else (a truncated archive, a missing key, an object array, a newer
version) raises ValueError naming the file.
"""

from __future__ import annotations

import json
import os
import zipfile
from typing import Any, Self

import numpy as np

FORMAT = "snmnn"
VERSION = 1

__all__ = ["FORMAT", "VERSION", "Persistent", "read_kind", "read_model_file", "write_model_file"]


def write_model_file(path: str | os.PathLike[str], kind: str, meta: dict[str, Any],
                     arrays: dict[str, np.ndarray]) -> None:
    """Writes a model file (see the module docstring)."""
    reserved = {k for k in arrays if k.startswith("__")}
    if reserved:
        raise ValueError(f"array names may not start with '__': {sorted(reserved)}")
    payload: dict[str, np.ndarray] = {
        "__format__": np.array(FORMAT),
        "__kind__": np.array(kind),
        "__version__": np.array(VERSION, dtype=np.int64),
        "__meta__": np.array(json.dumps(meta, sort_keys=True)),
    }
    payload.update({k: np.asarray(v) for k, v in arrays.items()})
    with open(path, "wb") as fh:
        np.savez(fh, **payload)  # type: ignore[arg-type]


def read_model_file(path: str | os.PathLike[str], kind: str) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Reads a model file of the given kind; returns (meta, arrays).

    Raises:
        ValueError: the file is not a readable snmnn model file of that kind.
        FileNotFoundError: the file does not exist.
    """
    name = os.fspath(path)
    if not os.path.exists(name):
        raise FileNotFoundError(f"{name}: no such model file")
    try:
        with np.load(name, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError) as exc:
        raise ValueError(f"{name}: not a readable snmnn model file ({exc})") from None
    try:
        fmt = str(arrays.pop("__format__"))
        got_kind = str(arrays.pop("__kind__"))
        version = int(arrays.pop("__version__"))
        meta = json.loads(str(arrays.pop("__meta__")))
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{name}: not an snmnn model file (missing or bad header: {exc})") from None
    if fmt != FORMAT:
        raise ValueError(f"{name}: not an snmnn model file (format {fmt!r})")
    if got_kind != kind:
        raise ValueError(f"{name}: holds a {got_kind!r}, expected a {kind!r}")
    if version > VERSION or version < 1:
        raise ValueError(f"{name}: format version {version} is not supported (this snmnn reads 1..{VERSION})")
    if not isinstance(meta, dict):
        # a malformed file is a ValueError by contract, whatever the cause
        raise ValueError(f"{name}: header __meta__ is not a JSON object")  # noqa: TRY004
    for k, v in arrays.items():
        if v.dtype.kind not in "fiu":
            raise ValueError(f"{name}: array {k!r} has dtype {v.dtype}, expected a numeric array")
    return meta, arrays


def read_kind(path: str | os.PathLike[str]) -> str:
    """The ``__kind__`` of a model file (reads only the header arrays).

    Raises:
        ValueError: not a readable snmnn model file. FileNotFoundError: no such file.
    """
    name = os.fspath(path)
    if not os.path.exists(name):
        raise FileNotFoundError(f"{name}: no such model file")
    try:
        with np.load(name, allow_pickle=False) as z:
            fmt, kind = str(z["__format__"]), str(z["__kind__"])
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError) as exc:
        raise ValueError(f"{name}: not a readable snmnn model file ({exc})") from None
    if fmt != FORMAT:
        raise ValueError(f"{name}: not an snmnn model file (format {fmt!r})")
    return kind


class Persistent:
    """Saving, loading and pickling through a model file of kind ``MODEL_KIND``.

    A class provides ``_state() -> (meta, arrays)`` and the classmethod
    ``_from_state(meta, arrays, source)`` (which raises ValueError naming
    ``source`` on bad data); pickling goes through the same two, so a pickle
    and a file always hold the same thing.
    """

    MODEL_KIND: str = ""

    def _state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        raise NotImplementedError

    @classmethod
    def _from_state(cls, meta: dict[str, Any], arrays: dict[str, np.ndarray],
                    source: str = "state") -> Self:
        raise NotImplementedError

    def save(self, path: str | os.PathLike[str]) -> None:
        """Writes this object to a model file (module docstring: the format)."""
        meta, arrays = self._state()
        write_model_file(path, self.MODEL_KIND, meta, arrays)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Self:
        """Reads an object written by :meth:`save`; ValueError if malformed."""
        meta, arrays = read_model_file(path, cls.MODEL_KIND)
        return cls._from_state(meta, arrays, source=os.fspath(path))

    def __getstate__(self) -> dict[str, Any]:
        meta, arrays = self._state()
        return {"meta": meta, "arrays": arrays}

    def __setstate__(self, state: dict[str, Any]) -> None:
        other = self._from_state(state["meta"], state["arrays"])
        self.__dict__.update(other.__dict__)
