"""A restricted unpickler for the few pickled formats we must read (SMPL-X .pkl model
files, the authors' HuGe100K param .npy dicts). Only plain containers, numpy arrays and
scipy sparse matrices can be built; anything else is refused, so untrusted files cannot
run code."""
from __future__ import annotations

import io
import pickle
from pathlib import Path
from typing import Any

from ..errors import IdolError

_ALLOWED: set[tuple[str, str]] = {
    ("numpy", "ndarray"),
    ("numpy", "dtype"),
    ("numpy.core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"),
    ("numpy._core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "scalar"),
    ("_codecs", "encode"),  # protocol-2 pickles store bytes this way
    ("builtins", "set"),
    ("builtins", "frozenset"),
    ("builtins", "complex"),
    ("builtins", "slice"),
    ("collections", "OrderedDict"),
    ("scipy.sparse.csc", "csc_matrix"),
    ("scipy.sparse._csc", "csc_matrix"),
    ("scipy.sparse.csr", "csr_matrix"),
    ("scipy.sparse._csr", "csr_matrix"),
}


class UnsafePickleError(IdolError, ValueError):
    pass


class _RestrictedUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in _ALLOWED:
            return super().find_class(module, name)
        if module.startswith("chumpy"):
            raise UnsafePickleError(
                "this file stores chumpy objects; convert it to .npz first (chumpy is not supported)"
            )
        raise UnsafePickleError(f"refusing to unpickle {module}.{name}: not a plain array/container")


def safe_loads(data: bytes) -> Any:
    return _RestrictedUnpickler(io.BytesIO(data), encoding="latin1").load()


def safe_load(path: str | Path) -> Any:
    return safe_loads(Path(path).read_bytes())
