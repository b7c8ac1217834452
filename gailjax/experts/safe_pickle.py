"""Reading PyTorch state dicts and SB3 VecNormalize statistics without running their pickles.

A pickle is a program: ``pickle.load`` imports and calls whatever the file names, so a crafted
file runs any code. The unpicklers here resolve only the few names these files legitimately
use, and map each to an inert stand-in of ours (or to numpy's array constructors); any other
name is refused with an error naming the file. Nothing from ``torch``, ``stable_baselines3`` or
``gymnasium`` is imported or called.

PyTorch's ``torch.save`` writes either a zip archive (``<prefix>/data.pkl`` whose persistent ids
name raw storage records ``<prefix>/data/<key>``) or, before PyTorch 1.6, the legacy stream:
pickles of a magic number, a protocol version, system info, the object, the storage keys, then
each storage as an int64 element count followed by its bytes. A tensor is pickled as
``torch._utils._rebuild_tensor_v2(storage, offset, size, stride, ...)``, which we rebuild as a
numpy array viewing the storage with those (element) strides.
"""

from __future__ import annotations

import collections
import io
import pickle
import struct
import zipfile
from typing import Any

import numpy as np

from gailjax.errors import GailjaxError

LEGACY_MAGIC = 0x1950A86A20F9469CFC6C
LEGACY_PROTOCOL = 1001

# torch's typed storages and dtypes -> numpy dtypes (byte order applied per file)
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


class _Refused(Exception):
    """A pickle asked for a name we do not resolve."""

    def __init__(self, module: str, name: str):
        super().__init__(f"{module}.{name}")
        self.qualified = f"{module}.{name}"


def refused_message(source: str, qualified: str, what: str) -> str:
    return (
        f"{source}: refusing to load: its pickle asks for {qualified!r}, which is not part of "
        f"{what}. gailjax reads these files without running code from them; a genuine file "
        "never needs this, so the file is damaged or crafted to run code (do not load it "
        "with pickle or torch either)"
    )


# --- PyTorch state dicts ---------------------------------------------------------------------


class _StorageType:
    """Stand-in for ``torch.FloatStorage`` and friends: only its element dtype matters."""

    def __init__(self, dtype: str):
        self.dtype = dtype


class _TorchDtype:
    """Stand-in for ``torch.float32`` and friends (``_rebuild_tensor_v3`` passes one)."""

    def __init__(self, dtype: str):
        self.dtype = dtype


class _StorageRef:
    """A storage named by a persistent id; its bytes are looked up after unpickling."""

    def __init__(self, key: str, dtype: str):
        self.key = key
        self.dtype = dtype


class _PendingTensor:
    """A tensor as pickled: storage, offset, size and stride, in elements."""

    def __init__(self, storage, offset, size, stride, dtype=None):
        if not isinstance(storage, _StorageRef):
            raise _Refused("torch._utils", "_rebuild_tensor with a non-storage argument")
        self.storage = storage
        self.offset = int(offset)
        self.size = tuple(int(s) for s in size)
        self.stride = tuple(int(s) for s in stride)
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


_TORCH_CALLABLES = {
    ("collections", "OrderedDict"): collections.OrderedDict,
    ("torch._utils", "_rebuild_tensor"): _rebuild_tensor,
    ("torch._utils", "_rebuild_tensor_v2"): _rebuild_tensor,
    ("torch._utils", "_rebuild_tensor_v3"): _rebuild_tensor_v3,
    ("torch._utils", "_rebuild_parameter"): _rebuild_parameter,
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
            raise _Refused("torch.serialization", f"persistent id {pid!r:.60}")
        storage_type, key = pid[1], pid[2]
        if not isinstance(storage_type, _StorageType):
            raise _Refused("torch.serialization", f"storage of type {storage_type!r:.60}")
        if len(pid) > 5 and pid[5] is not None:
            raise _Refused("torch.serialization", "a legacy storage view")
        return _StorageRef(str(key), storage_type.dtype)


def _materialise(obj, storages: dict[str, bytes], byteorder: str, source: str):
    """Replace every pending tensor in ``obj`` (dicts, lists, tuples) by a numpy array."""
    if isinstance(obj, _PendingTensor):
        if obj.storage.key not in storages:
            raise GailjaxError(f"{source}: storage {obj.storage.key!r} is missing (damaged file)")
        raw = storages[obj.storage.key]
        storage = np.frombuffer(raw, dtype=np.dtype(obj.storage.dtype).newbyteorder(byteorder))
        dtype = np.dtype(obj.dtype).newbyteorder(byteorder)
        if dtype != storage.dtype:  # an untyped (byte) storage viewed as `dtype`
            storage = storage[: len(storage) // dtype.itemsize * dtype.itemsize].view(dtype)
        if any(s < 0 for s in obj.size + obj.stride) or len(obj.size) != len(obj.stride):
            raise GailjaxError(f"{source}: a tensor has a negative size or stride (damaged file)")
        if 0 not in obj.size:
            last = obj.offset + sum((n - 1) * s for n, s in zip(obj.size, obj.stride, strict=True))
            if obj.offset < 0 or last >= len(storage):
                raise GailjaxError(f"{source}: a tensor reaches past its storage (damaged file)")
        base = storage[obj.offset :] if 0 not in obj.size else storage[:0]
        view = np.lib.stride_tricks.as_strided(
            base, shape=obj.size, strides=[s * dtype.itemsize for s in obj.stride], writeable=False
        )
        return np.array(view, dtype=dtype.newbyteorder("="))
    if isinstance(obj, dict):
        return type(obj)((k, _materialise(v, storages, byteorder, source)) for k, v in obj.items())
    if isinstance(obj, (list, tuple)):
        return type(obj)(_materialise(v, storages, byteorder, source) for v in obj)
    return obj


def _unpickle(data, source: str, what: str = "a PyTorch tensor"):
    file = data if hasattr(data, "read") else io.BytesIO(data)
    try:
        return _TorchUnpickler(file).load()
    except _Refused as err:
        raise GailjaxError(refused_message(source, err.qualified, what)) from None
    except GailjaxError:
        raise
    except Exception as err:  # a truncated or corrupt pickle fails in many ways
        raise GailjaxError(f"{source}: not a readable PyTorch file ({err})") from err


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
        raise GailjaxError(f"{source}: expected a state dict (names -> tensors), got {type(state)}")
    out = {}
    for key, value in state.items():
        if isinstance(key, str) and isinstance(value, np.ndarray):
            out[key] = value
    return out


def _read_zip_format(data: bytes, source: str):
    try:
        archive = zipfile.ZipFile(io.BytesIO(data))
        names = archive.namelist()
        pickles = [n for n in names if n.endswith("data.pkl") and n.count("/") == 1]
        if len(pickles) != 1:
            raise GailjaxError(f"{source}: not a PyTorch zip file (no <name>/data.pkl)")
        prefix = pickles[0][: -len("data.pkl")]
        byteorder = "<"
        if f"{prefix}byteorder" in names:
            byteorder = ">" if archive.read(f"{prefix}byteorder").strip() == b"big" else "<"
        obj = _unpickle(archive.read(pickles[0]), source)
        storage_prefix = f"{prefix}data/"
        storages = {
            n[len(storage_prefix) :]: archive.read(n) for n in names if n.startswith(storage_prefix)
        }
    except (zipfile.BadZipFile, OSError, KeyError) as err:
        raise GailjaxError(f"{source}: damaged PyTorch zip file ({err})") from err
    return _materialise(obj, storages, byteorder, source)


def _read_legacy_format(data: bytes, source: str):
    file = io.BytesIO(data)
    magic = _unpickle(file, source)
    if magic != LEGACY_MAGIC:
        raise GailjaxError(f"{source}: not a PyTorch file (neither zip nor legacy format)")
    if _unpickle(file, source) != LEGACY_PROTOCOL:
        raise GailjaxError(f"{source}: unknown legacy PyTorch protocol version")
    sys_info = _unpickle(file, source)
    little = not isinstance(sys_info, dict) or sys_info.get("little_endian", True)
    byteorder = "<" if little else ">"
    obj = _unpickle(file, source)
    keys = _unpickle(file, source)
    if not isinstance(keys, list):
        raise GailjaxError(f"{source}: damaged legacy PyTorch file (no storage keys)")
    pending: dict[str, str] = {}
    _collect_storages(obj, pending)
    storages = {}
    for key in keys:
        header = file.read(8)
        if len(header) != 8 or str(key) not in pending:
            raise GailjaxError(f"{source}: damaged legacy PyTorch file (storage {key!r})")
        (count,) = struct.unpack(f"{byteorder}q", header)
        n_bytes = count * np.dtype(pending[str(key)]).itemsize
        raw = file.read(n_bytes)
        if count < 0 or len(raw) != n_bytes:
            raise GailjaxError(f"{source}: damaged legacy PyTorch file (storage {key!r} cut)")
        storages[str(key)] = raw
    return _materialise(obj, storages, byteorder, source)


def _collect_storages(obj, out: dict[str, str]) -> None:
    if isinstance(obj, _PendingTensor):
        out[obj.storage.key] = obj.storage.dtype
    elif isinstance(obj, dict):
        for value in obj.values():
            _collect_storages(value, out)
    elif isinstance(obj, (list, tuple)):
        for value in obj:
            _collect_storages(value, out)


# --- SB3 VecNormalize statistics ---------------------------------------------------------------


class Inert:
    """Stand-in for any SB3, gym(nasium) space or numpy random object in a VecNormalize pickle:
    it keeps the arguments and state it is given and does nothing else."""

    def __new__(cls, *args, **kwargs):
        del args, kwargs
        return super().__new__(cls)

    def __init__(self, *args, **kwargs):
        self.args = args
        self.state: Any = kwargs or None

    def __setstate__(self, state):
        self.state = state

    def get(self, name: str, default=None):
        state = self.state[0] if isinstance(self.state, tuple) else self.state
        return state.get(name, default) if isinstance(state, dict) else default


def _inert_reconstructor(cls, base, state):
    del base, state
    if cls is not Inert:
        raise _Refused("copyreg", "_reconstructor of a non-stand-in class")
    return Inert()


_RECONSTRUCT = np.array(0).__reduce__()[0]  # numpy's own ndarray constructor
_SCALAR = np.float64(0).__reduce__()[0]  # numpy's own scalar constructor
_INERT_MODULES = ("stable_baselines3.", "gymnasium.spaces", "gym.spaces", "numpy.random")
_NUMPY_CALLABLES = {
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
    ("copyreg", "_reconstructor"): _inert_reconstructor,
}


class _VecNormalizeUnpickler(pickle.Unpickler):
    def find_class(self, module, name):
        if module in ("numpy.core.multiarray", "numpy._core.multiarray"):
            if name == "_reconstruct":
                return _RECONSTRUCT
            if name == "scalar":
                return _SCALAR
        if (module, name) in _NUMPY_CALLABLES:
            return _NUMPY_CALLABLES[(module, name)]
        if module.startswith(_INERT_MODULES) or module == "numpy.dtypes":
            return Inert
        raise _Refused(module, name)

    def persistent_load(self, pid):
        raise _Refused("persistent id", repr(pid)[:60])


def read_vecnormalize(data: bytes, source: str) -> Inert:
    """The unpickled VecNormalize as an :class:`Inert` record (``.get("obs_rms")`` etc.)."""
    try:
        obj = _VecNormalizeUnpickler(io.BytesIO(data)).load()
    except _Refused as err:
        raise GailjaxError(
            refused_message(source, err.qualified, "SB3's VecNormalize statistics")
        ) from None
    except Exception as err:  # a truncated or corrupt pickle fails in many ways
        raise GailjaxError(f"{source}: not a readable VecNormalize file ({err})") from err
    if not isinstance(obj, Inert):
        raise GailjaxError(f"{source}: not a VecNormalize file (got {type(obj).__name__})")
    return obj
