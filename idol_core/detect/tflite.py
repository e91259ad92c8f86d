"""Read a .tflite file (a FlatBuffer) into plain numpy: tensors, constants, operators.

Only what the bundled mediapipe models use is read: float32 / float16 / int32 tensors,
sparse (CSR) constants, and the builtin options of the operators the graph runner knows.
No flatbuffers package: the reader follows the FlatBuffer wire format (a root offset,
tables with vtables, vectors with a length prefix) and checks every offset against the
file size, so a damaged file raises ValueError instead of reading out of bounds.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# TensorType -> numpy dtype (the types these models hold).
_DTYPES = {0: np.float32, 1: np.float16, 2: np.int32, 3: np.uint8, 4: np.int64, 9: np.int8}

# BuiltinOperator codes -> names (schema.fbs), the ones the runner implements.
OP_NAMES = {0: "ADD", 2: "CONCATENATION", 3: "CONV_2D", 4: "DEPTHWISE_CONV_2D", 5: "DEPTH_TO_SPACE",
            6: "DEQUANTIZE", 9: "FULLY_CONNECTED", 14: "LOGISTIC", 17: "MAX_POOL_2D", 22: "RESHAPE",
            23: "RESIZE_BILINEAR", 34: "PAD", 40: "MEAN", 54: "PRELU", 124: "DENSIFY"}

# Builtin option tables: field name, scalar format, default (schema.fbs field order).
_B, _I, _BOOL = "b", "i", "?"
_OPTIONS: dict[str, tuple[tuple[str, str, object], ...]] = {
    "CONV_2D": (("padding", _B, 0), ("stride_w", _I, 0), ("stride_h", _I, 0), ("activation", _B, 0),
                ("dilation_w", _I, 1), ("dilation_h", _I, 1)),
    "DEPTHWISE_CONV_2D": (("padding", _B, 0), ("stride_w", _I, 0), ("stride_h", _I, 0),
                          ("depth_multiplier", _I, 0), ("activation", _B, 0), ("dilation_w", _I, 1),
                          ("dilation_h", _I, 1)),
    "MAX_POOL_2D": (("padding", _B, 0), ("stride_w", _I, 0), ("stride_h", _I, 0), ("filter_w", _I, 0),
                    ("filter_h", _I, 0), ("activation", _B, 0)),
    "ADD": (("activation", _B, 0),),
    "CONCATENATION": (("axis", _I, 0), ("activation", _B, 0)),
    "DEPTH_TO_SPACE": (("block_size", _I, 0),),
    "FULLY_CONNECTED": (("activation", _B, 0), ("weights_format", _B, 0), ("keep_num_dims", _BOOL, False)),
    "MEAN": (("keep_dims", _BOOL, False),),
    "RESIZE_BILINEAR": (("new_height", _I, 0), ("new_width", _I, 0), ("align_corners", _BOOL, False),
                        ("half_pixel_centers", _BOOL, False)),
}


@dataclass
class Tensor:
    name: str
    shape: tuple[int, ...]
    dtype: type
    data: np.ndarray | None  # constant value (dense, in `shape`), None for activations


@dataclass
class Operator:
    op: str  # OP_NAMES value
    inputs: tuple[int, ...]  # tensor indices, -1 = absent optional input
    outputs: tuple[int, ...]
    options: dict[str, object] = field(default_factory=dict)


@dataclass
class Model:
    tensors: list[Tensor]
    operators: list[Operator]
    inputs: tuple[int, ...]
    outputs: tuple[int, ...]


class _Reader:
    """Bounds-checked access to FlatBuffer tables and vectors in one byte buffer."""

    def __init__(self, buf: bytes):
        self.buf = buf

    def _get(self, fmt: str, pos: int):
        size = struct.calcsize(fmt)
        if pos < 0 or pos + size > len(self.buf):
            raise ValueError(f"tflite: offset {pos} outside the file ({len(self.buf)} bytes)")
        return struct.unpack_from("<" + fmt, self.buf, pos)[0]

    def root(self) -> int:
        return self._get("I", 0)

    def _field_pos(self, table: int, index: int) -> int | None:
        vtable = table - self._get("i", table)
        vt_size = self._get("H", vtable)
        slot = 4 + 2 * index
        if slot + 2 > vt_size:
            return None
        off = self._get("H", vtable + slot)
        return table + off if off else None

    def scalar(self, table: int, index: int, fmt: str, default):
        pos = self._field_pos(table, index)
        return default if pos is None else self._get(fmt, pos)

    def ref(self, table: int, index: int) -> int | None:
        """Position of the table / vector / string a field points to."""
        pos = self._field_pos(table, index)
        return None if pos is None else pos + self._get("I", pos)

    def vector(self, table: int, index: int) -> tuple[int, int]:
        """(position of the first element, length); (0, 0) when absent."""
        pos = self.ref(table, index)
        if pos is None:
            return 0, 0
        n = self._get("I", pos)
        return pos + 4, n

    def tables(self, table: int, index: int) -> list[int]:
        start, n = self.vector(table, index)
        return [start + 4 * i + self._get("I", start + 4 * i) for i in range(n)]

    def array(self, table: int, index: int, dtype) -> np.ndarray:
        start, n = self.vector(table, index)
        nbytes = n * np.dtype(dtype).itemsize
        if start + nbytes > len(self.buf):
            raise ValueError("tflite: a vector runs past the end of the file")
        return np.frombuffer(self.buf, dtype=np.dtype(dtype).newbyteorder("<"), count=n, offset=start) if n else np.zeros(0, dtype)

    def string(self, table: int, index: int) -> str:
        return bytes(self.array(table, index, np.uint8)).decode("utf-8", "replace")

    def union_array(self, table: int, type_index: int, dtype_by_type: dict[int, type]) -> np.ndarray:
        """A SparseIndexVector union: Int32Vector=1, Uint16Vector=2, Uint8Vector=3 (field 0: values)."""
        kind = self.scalar(table, type_index, "B", 0)
        value = self.ref(table, type_index + 1)
        if kind not in dtype_by_type or value is None:
            raise ValueError(f"tflite: unsupported sparse index vector type {kind}")
        return self.array(value, 0, dtype_by_type[kind]).astype(np.int64)


def _densify(r: _Reader, sparsity: int, shape: tuple[int, ...], values: np.ndarray) -> np.ndarray:
    """Sparse constant -> dense array. Supported: identity traversal order, no block map,
    leading dense dimensions and one trailing CSR dimension (what the pose detector holds)."""
    order = r.array(sparsity, 0, np.int32)
    if r.vector(sparsity, 1)[1] or list(order) != list(range(len(shape))):
        raise ValueError("tflite: block-sparse tensors are not supported")
    dims = r.tables(sparsity, 2)
    formats = [r.scalar(d, 0, "b", 0) for d in dims]  # 0 DENSE, 1 SPARSE_CSR
    if formats[:-1] != [0] * (len(shape) - 1) or formats[-1] != 1:
        raise ValueError(f"tflite: unsupported sparsity layout {formats}")
    index_types = {1: np.int32, 2: np.uint16, 3: np.uint8}
    segments = r.union_array(dims[-1], 2, index_types)  # array_segments_type / array_segments
    indices = r.union_array(dims[-1], 4, index_types)  # array_indices_type / array_indices
    rows = int(np.prod(shape[:-1]))
    if len(segments) != rows + 1 or segments[-1] != len(indices) or len(indices) != len(values) \
            or (indices >= shape[-1]).any() or (np.diff(segments) < 0).any():
        raise ValueError("tflite: inconsistent sparse tensor")
    dense = np.zeros((rows, shape[-1]), values.dtype)
    row_of = np.repeat(np.arange(rows), np.diff(segments))
    dense[row_of, indices] = values
    return dense.reshape(shape)


def load(source: str | Path | bytes) -> Model:
    """Parse a .tflite file (a path or its bytes). Raises ValueError on anything it does not
    understand."""
    buf = source if isinstance(source, bytes) else Path(source).read_bytes()
    r = _Reader(buf)
    model = r.root()
    codes = []
    for oc in r.tables(model, 1):  # operator_codes
        code = max(r.scalar(oc, 0, "b", 0), r.scalar(oc, 3, "i", 0))  # deprecated_builtin_code, builtin_code
        codes.append(code)
    buffers = r.tables(model, 4)
    subgraphs = r.tables(model, 2)
    if len(subgraphs) != 1:
        raise ValueError(f"tflite: {len(subgraphs)} subgraphs, expected 1")
    g = subgraphs[0]
    tensors = []
    for t in r.tables(g, 0):
        shape = tuple(int(s) for s in r.array(t, 0, np.int32))
        ttype = r.scalar(t, 1, "b", 0)
        if ttype not in _DTYPES:
            raise ValueError(f"tflite: unsupported tensor type {ttype}")
        dtype = _DTYPES[ttype]
        b = r.scalar(t, 2, "I", 0)
        data = None
        if 0 < b < len(buffers):
            raw = r.array(buffers[b], 0, np.uint8)
            if raw.size:
                values = raw.view(np.dtype(dtype).newbyteorder("<")).astype(dtype)
                sparsity = r.ref(t, 6)
                if sparsity is not None:
                    data = _densify(r, sparsity, shape, values)
                elif values.size == int(np.prod(shape)):
                    data = values.reshape(shape)
                else:
                    raise ValueError(f"tflite: constant {r.string(t, 3)} has {values.size} values for shape {shape}")
        tensors.append(Tensor(r.string(t, 3), shape, dtype, data))
    operators = []
    for o in r.tables(g, 3):
        code = codes[r.scalar(o, 0, "I", 0)]
        if code not in OP_NAMES:
            raise ValueError(f"tflite: unsupported operator code {code}")
        name = OP_NAMES[code]
        options: dict[str, object] = {}
        opt_table = r.ref(o, 4)  # builtin_options (the union's value)
        for i, (key, fmt, default) in enumerate(_OPTIONS.get(name, ())):
            options[key] = default if opt_table is None else r.scalar(opt_table, i, fmt, default)
        operators.append(Operator(name, tuple(int(i) for i in r.array(o, 1, np.int32)),
                                  tuple(int(i) for i in r.array(o, 2, np.int32)), options))
    return Model(tensors, operators, tuple(int(i) for i in r.array(g, 1, np.int32)),
                 tuple(int(i) for i in r.array(g, 2, np.int32)))
