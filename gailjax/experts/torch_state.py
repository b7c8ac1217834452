"""PyTorch state dicts (``torch.save``'s zip and legacy formats) read without running their
pickles: tensors rebuilt as numpy arrays from whitelisted dtypes, checked against their storages
before any storage is read. The limits and the bounded unpickling are
:mod:`gailjax.experts.safe_pickle`'s."""

from __future__ import annotations

import collections
import io
import math
import pickle
import struct
import zipfile

import numpy as np

from gailjax.errors import GailjaxError
from gailjax.experts import safe_pickle
from gailjax.experts.safe_pickle import (
    LEGACY_MAGIC,
    LEGACY_PROTOCOL,
    _Callable,
    _Damaged,
    _Frozen,
    _load,
    _Refused,
    _short,
    _walk,
    _whole_numbers,
    open_zip,
    read_member,
)

_STORAGE_DTYPES = {
    "FloatStorage": "f4",
    "DoubleStorage": "f8",
    "HalfStorage": "f2",
    "LongStorage": "i8",
    "IntStorage": "i4",
    "ShortStorage": "i2",
    "CharStorage": "i1",
    "ByteStorage": "u1",
    "BoolStorage": "b1",
    "UntypedStorage": "u1",
}
_TORCH_DTYPES = {
    "float32": "f4",
    "float": "f4",
    "float64": "f8",
    "double": "f8",
    "float16": "f2",
    "half": "f2",
    "int64": "i8",
    "long": "i8",
    "int32": "i4",
    "int": "i4",
    "int16": "i2",
    "short": "i2",
    "int8": "i1",
    "uint8": "u1",
    "bool": "b1",
}


class _StorageType(_Frozen):
    """Stand-in for ``torch.FloatStorage`` and friends: only its element dtype matters."""

    __slots__ = ("dtype",)
    _what = "a storage type"

    def __init__(self, dtype: str):
        self.dtype = dtype


class _TorchDtype(_Frozen):
    """Stand-in for ``torch.float32`` and friends (``_rebuild_tensor_v3`` passes one)."""

    __slots__ = ("dtype",)
    _what = "a dtype"

    def __init__(self, dtype: str):
        self.dtype = dtype


class _StorageRef(_Frozen):
    """A storage named by a persistent id; its bytes are looked up after unpickling."""

    __slots__ = ("key", "dtype")
    _what = "a storage"

    def __init__(self, key: str, dtype: str):
        self.key = key
        self.dtype = dtype


class _PendingTensor(_Frozen):
    """A tensor as pickled: storage, offset, size and stride, in elements."""

    __slots__ = ("storage", "offset", "size", "stride", "dtype")
    _what = "a tensor's fields"

    def __init__(self, storage, offset, size, stride, dtype=None):
        if not isinstance(storage, _StorageRef):
            raise _Refused("torch._utils", "_rebuild_tensor with a non-storage argument")
        if type(offset) is not int or not _whole_numbers(size) or not _whole_numbers(stride):
            raise _Damaged("a tensor whose offset, size or stride is not whole numbers")
        limit = safe_pickle.MAX_NDIM  # read when it runs: the limits live in safe_pickle
        if len(size) > limit or len(stride) > limit:
            raise _Damaged(f"a tensor of {len(size)} dimensions (more than {limit})")
        self.storage = storage
        self.offset = offset
        self.size = tuple(size)
        self.stride = tuple(stride)
        self.dtype = dtype or storage.dtype


def _rebuild_tensor(storage, storage_offset, size, stride, *_):
    return _PendingTensor(storage, storage_offset, size, stride)


def _rebuild_tensor_v3(storage, storage_offset, size, stride, requires_grad, hooks, dtype, *_):
    del requires_grad, hooks
    if not isinstance(dtype, _TorchDtype):
        raise _Refused("torch._utils", "_rebuild_tensor_v3 with a non-dtype argument")
    return _PendingTensor(storage, storage_offset, size, stride, dtype.dtype)


def _rebuild_parameter(data, requires_grad=False, hooks=None, *_):
    del requires_grad, hooks
    return data


def _ordered_dict(*args):
    if args:  # torch writes OrderedDict() and then its items; an argument's keys are unchecked
        raise _Refused("collections.OrderedDict called with arguments")
    return collections.OrderedDict()


_TORCH_CALLABLES = {
    ("collections", "OrderedDict"): _Callable(_ordered_dict, "collections.OrderedDict"),
    ("torch._utils", "_rebuild_tensor"): _Callable(_rebuild_tensor, "_rebuild_tensor"),
    ("torch._utils", "_rebuild_tensor_v2"): _Callable(_rebuild_tensor, "_rebuild_tensor_v2"),
    ("torch._utils", "_rebuild_tensor_v3"): _Callable(_rebuild_tensor_v3, "_rebuild_tensor_v3"),
    ("torch._utils", "_rebuild_parameter"): _Callable(_rebuild_parameter, "_rebuild_parameter"),
}


class _TorchUnpickler(pickle.Unpickler):
    def find_class(self, module, name):
        if (module, name) in _TORCH_CALLABLES:
            return _TORCH_CALLABLES[(module, name)]
        if module == "torch" and name in _STORAGE_DTYPES:
            return _StorageType(_STORAGE_DTYPES[name])
        if module == "torch" and name in _TORCH_DTYPES:
            return _TorchDtype(_TORCH_DTYPES[name])
        raise _Refused(module, name)

    def persistent_load(self, pid):
        # ('storage', storage type, key, location, numel[, view metadata (legacy)])
        if not (isinstance(pid, tuple) and len(pid) >= 5 and pid[0] == "storage"):
            raise _Refused(f"a persistent id {_short.repr(pid)} (not a storage)")
        storage_type, key = pid[1], pid[2]
        if not isinstance(storage_type, _StorageType):
            raise _Refused(f"a storage of type {_short.repr(storage_type)}")
        if len(pid) > 5 and pid[5] is not None:
            raise _Refused("torch.serialization", "a legacy storage view")
        if not isinstance(key, str):
            raise _Damaged(f"a storage key {_short.repr(key)} that is not a string")
        return _StorageRef(key, storage_type.dtype)


def _unpickle(data, source: str):
    return _load(data, _TorchUnpickler, source, "a PyTorch tensor", "not a readable PyTorch file")


def _pending_tensors(obj, source: str) -> list[_PendingTensor]:
    found: list[_PendingTensor] = []

    def collect(x, visit, depth):
        del visit, depth
        if isinstance(x, _PendingTensor):
            found.append(x)
        return x

    _walk(obj, collect, source)
    return found


def _check_tensors(tensors, sizes: dict[str, int], source: str) -> None:
    """Every tensor against its storage's size in bytes (``sizes``; a key missing is a missing
    storage), and what they cost against MAX_TENSOR_BYTES: before any storage is read."""
    limit = safe_pickle.MAX_TENSOR_BYTES  # read as it runs: the one setting, in safe_pickle
    total = 0
    reach: dict[str, int] = {}
    for t in tensors:
        key = t.storage.key
        if key not in sizes:
            raise GailjaxError(f"{source}: storage {key!r} is missing (damaged file)")
        itemsize = np.dtype(t.dtype).itemsize
        available = sizes[key] // itemsize
        if len(t.size) != len(t.stride) or any(s < 0 for s in t.size + t.stride) or t.offset < 0:
            raise GailjaxError(f"{source}: a tensor has a negative size or stride (damaged file)")
        count = math.prod(t.size)
        if count:
            last = t.offset + sum((n - 1) * s for n, s in zip(t.size, t.stride, strict=True))
            if last >= available:
                raise GailjaxError(f"{source}: a tensor reaches past its storage (damaged file)")
            if count > available:  # stride 0 or overlapping strides: no state dict has them
                raise GailjaxError(
                    f"{source}: a tensor of {count} elements over a storage of {available} "
                    "(stride 0 or overlapping strides; damaged or crafted file)"
                )
            reach[key] = max(reach.get(key, 0), (last + 1) * itemsize)
        # each entry on its own too: a stride of a size-1 dimension, or any size beside a 0,
        # drops out of the reach and the count above and would reach numpy unbounded
        if any(s > limit for s in (*t.size, *t.stride, t.offset)):
            raise GailjaxError(
                f"{source}: a tensor's size, stride or offset is above {limit} "
                "(damaged or crafted file)"
            )
        total += count * itemsize
    used = {t.storage.key for t in tensors}
    stored = sum(sizes[key] for key in used)
    if max(total, stored) > limit:
        raise GailjaxError(
            f"{source}: tensors of {max(total, stored)} bytes, more than the {limit} "
            "gailjax reads of a model (safe_pickle.MAX_TENSOR_BYTES)"
        )
    for key in sorted(used):
        needed = reach.get(key, 0)
        if sizes[key] > 2 * needed + safe_pickle.STORAGE_SLACK_BYTES:
            raise GailjaxError(
                f"{source}: storage {key!r} holds {sizes[key]} bytes but its tensors need "
                f"{needed}; not a genuine state dict"
            )


def _tensor_array(t: _PendingTensor, raw: bytes, byteorder: str) -> np.ndarray:
    """The tensor ``t`` over storage bytes ``raw`` (checked by _check_tensors), as a copy."""
    dtype = np.dtype(t.dtype).newbyteorder(byteorder)
    usable = len(raw) // dtype.itemsize * dtype.itemsize  # an untyped storage viewed as `dtype`
    storage = np.frombuffer(raw, dtype=np.uint8)[:usable].view(dtype)
    base = storage[t.offset :] if 0 not in t.size else storage[:0]
    view = np.lib.stride_tricks.as_strided(
        base, shape=t.size, strides=[s * dtype.itemsize for s in t.stride], writeable=False
    )
    return np.array(view, dtype=dtype.newbyteorder("="))


def _materialise(obj, storages: dict[str, bytes], byteorder: str, source: str):
    """Replace every pending tensor in ``obj`` (dicts, lists, tuples) by a numpy array."""

    def to_array(x, visit, depth):
        del visit, depth
        if isinstance(x, _PendingTensor):
            return _tensor_array(x, storages[x.storage.key], byteorder)
        return x

    return _walk(obj, to_array, source)


def read_torch_state(data: bytes, source: str) -> dict[str, np.ndarray]:
    """The ``{name: array}`` a ``torch.save(state_dict)`` wrote, read without torch.

    ``source`` names the file in every error. Both the zip format (PyTorch >= 1.6) and the
    legacy stream are read; only tensors (and the ordered dicts holding them) are rebuilt.
    """
    if zipfile.is_zipfile(io.BytesIO(data)):
        state = _read_zip_format(data, source)
    else:
        state = _read_legacy_format(data, source)
    if not isinstance(state, dict):
        raise GailjaxError(
            f"{source}: expected a state dict (names -> tensors), got {type(state).__name__}"
        )
    out = {}
    for key, value in state.items():
        if isinstance(key, str) and isinstance(value, np.ndarray):
            out[key] = value
    return out


def _read_zip_format(data: bytes, source: str):
    try:
        with open_zip(io.BytesIO(data), source) as archive:
            names = archive.namelist()
            pickles = [n for n in names if n.endswith("data.pkl") and n.count("/") == 1]
            if len(pickles) != 1:
                raise GailjaxError(f"{source}: not a PyTorch zip file (no <name>/data.pkl)")
            prefix = pickles[0][: -len("data.pkl")]
            byteorder = "<"
            if f"{prefix}byteorder" in names:
                order = read_member(archive, f"{prefix}byteorder", 64, source, "byteorder")
                byteorder = ">" if order.strip() == b"big" else "<"
            pkl = read_member(archive, pickles[0], safe_pickle.MAX_PICKLE_BYTES, source, "data.pkl")
            obj = _unpickle(pkl, source)
            tensors = _pending_tensors(obj, source)
            members = set(names)
            sizes = {}
            for t in tensors:
                member = f"{prefix}data/{t.storage.key}"
                if member in members:
                    sizes[t.storage.key] = archive.getinfo(member).file_size
            _check_tensors(tensors, sizes, source)
            storages = {
                key: read_member(archive, f"{prefix}data/{key}", size, source, f"storage {key}")
                for key, size in sizes.items()
            }
    except (zipfile.BadZipFile, OSError, KeyError, EOFError) as err:
        raise GailjaxError(f"{source}: damaged PyTorch zip file ({err})") from err
    for key, raw in storages.items():
        if len(raw) != sizes[key]:
            raise GailjaxError(f"{source}: damaged PyTorch zip file (storage {key!r} cut)")
    return _materialise(obj, storages, byteorder, source)


def _read_legacy_format(data: bytes, source: str):
    file = io.BytesIO(data)
    magic = _unpickle(file, source)
    if type(magic) is not int or magic != LEGACY_MAGIC:
        raise GailjaxError(f"{source}: not a PyTorch file (neither zip nor legacy format)")
    if _unpickle(file, source) != LEGACY_PROTOCOL:
        raise GailjaxError(f"{source}: unknown legacy PyTorch protocol version")
    sys_info = _unpickle(file, source)
    little = not isinstance(sys_info, dict) or sys_info.get("little_endian", True)
    byteorder = "<" if little else ">"
    obj = _unpickle(file, source)
    keys = _unpickle(file, source)
    if not (isinstance(keys, list) and all(isinstance(k, str) for k in keys)):
        raise GailjaxError(f"{source}: damaged legacy PyTorch file (no storage keys)")
    tensors = _pending_tensors(obj, source)
    pending = {t.storage.key: t.storage.dtype for t in tensors}
    storages: dict[str, bytes] = {}
    for key in keys:
        header = file.read(8)
        if len(header) != 8 or key not in pending or key in storages:
            raise GailjaxError(f"{source}: damaged legacy PyTorch file (storage {key!r})")
        (count,) = struct.unpack(f"{byteorder}q", header)
        n_bytes = count * np.dtype(pending[key]).itemsize
        if count < 0 or n_bytes > len(data) - file.tell():
            raise GailjaxError(f"{source}: damaged legacy PyTorch file (storage {key!r} cut)")
        storages[key] = file.read(n_bytes)
    _check_tensors(tensors, {k: len(v) for k, v in storages.items()}, source)
    return _materialise(obj, storages, byteorder, source)
