"""Reading PyTorch state dicts and SB3 VecNormalize statistics without running their pickles.

A pickle is a program: ``pickle.load`` imports and calls whatever the file names, so a crafted
file runs any code. The unpicklers here resolve only the few names these files legitimately
use, and map each to an inert stand-in of ours; any other name is refused with an error naming
the file. Nothing from ``torch``, ``stable_baselines3`` or ``gymnasium`` is imported or called,
and numpy is never handed a dtype or array state it did not get from us: arrays are rebuilt
from (shape, a plain dtype from a whitelist, bytes).

PyTorch's ``torch.save`` writes either a zip archive (``<prefix>/data.pkl`` whose persistent ids
name raw storage records ``<prefix>/data/<key>``) or, before PyTorch 1.6, the legacy stream:
pickles of a magic number, a protocol version, system info, the object, the storage keys, then
each storage as an int64 element count followed by its bytes. A tensor is pickled as
``torch._utils._rebuild_tensor_v2(storage, offset, size, stride, ...)``, which we rebuild as a
numpy array viewing the storage with those (element) strides.

What a file may cost is bounded before it is read (the limits below): zip members by their
headers' sizes, each pickle by a pre-scan of its ops (count, memo indices, dict keys: nothing
runs), the objects it builds by a walk that visits each object once (depth and count capped,
cycles refused), and tensors by their shapes and strides, checked against their storages'
sizes before a byte of a storage is read. Storages no tensor uses are never read.
"""

from __future__ import annotations

import collections
import io
import math
import pickle
import pickletools
import reprlib
import struct
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from gailjax.errors import GailjaxError

LEGACY_MAGIC = 0x1950A86A20F9469CFC6C
LEGACY_PROTOCOL = 1001

# --- what a model file may cost -----------------------------------------------------------------
# The tensors of one state dict, in bytes: 64M float32 parameters (an MlpPolicy of [256, 256]
# on 100 inputs has ~92k; a DQN file holds its network twice, q_net and q_net_target). Storages
# are read only where tensors use them, and refused if they hold more than twice the bytes
# those tensors reach (+ STORAGE_SLACK_BYTES): what is read is proportional to the parameters.
MAX_TENSOR_BYTES = 256 << 20
STORAGE_SLACK_BYTES = 1 << 20
# One pickle (data.pkl, each pickle of the legacy stream, a vecnormalize.pkl): an SB3 data.pkl
# takes ~150 bytes per tensor and a VecNormalize file ~2 KB plus 16 bytes per observation.
MAX_PICKLE_BYTES = 16 << 20
MAX_PICKLE_OPS = 500_000  # ~45 ops per tensor in data.pkl; ~300 in a VecNormalize file
MAX_JSON_BYTES = 16 << 20  # an SB3 zip's `data` entry (13 KB for CartPole)
MAX_ZIP_ENTRIES = 10_000  # torch.save writes one entry per storage, plus 6
MAX_ZIP_DIRECTORY_BYTES = 4 << 20  # the zip's central directory, read before any entry
MAX_NESTING = 32  # containers in containers: a state dict nests 1 deep, a VecNormalize 10
MAX_NDIM = 32  # numpy 1.x's own limit; a Linear layer's weight has 2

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
# the only numpy dtypes a VecNormalize pickle may name: numbers and bools, no objects, no fields
_PLAIN_DTYPES = frozenset(["f2", "f4", "f8", "i1", "i2", "i4", "i8", "u1", "u2", "u4", "u8", "b1"])
_ATOMS = (str, bytes, int, float, bool, type(None))

_short = reprlib.Repr()  # attacker-chosen values in messages: bounded, never a full repr
_short.maxlevel, _short.maxstring, _short.maxother = 2, 40, 40
_short.maxtuple = _short.maxlist = _short.maxdict = 4


class _Refused(Exception):
    """A pickle asked for a name (or a step) we do not resolve."""

    def __init__(self, module: str, name: str | None = None):
        shown = f"{module}.{name}" if name is not None else module
        super().__init__(shown)
        # a name is quoted ('posix.system'); a described step is not
        self.qualified = repr(shown) if name is not None else shown


class _Damaged(Exception):
    """A pickle that runs within its limits but describes something no genuine file holds."""


def refused_message(source: str, qualified: str, what: str) -> str:
    return (
        f"{source}: refusing to load: its pickle asks for {qualified}, which is not part of "
        f"{what}. gailjax reads these files without running code from them; a genuine file "
        "never needs this, so the file is damaged or crafted to run code (do not load it "
        "with pickle or torch either)"
    )


class _Frozen:
    """A stand-in a pickle cannot BUILD: ``BUILD`` would otherwise set its fields (a tensor's
    size after its checks, or a function's defaults for every later load in the process)."""

    __slots__ = ()
    _what = "an object"

    def __setstate__(self, state):
        del state
        raise _Refused(f"a BUILD step that rewrites {self._what}")


class _Callable(_Frozen):
    """One of our functions, as a pickle may call it (and not BUILD it)."""

    __slots__ = ("function", "described")

    def __init__(self, function, described: str):
        self.function = function
        self.described = described

    def __call__(self, *args, **kwargs):
        return self.function(*args, **kwargs)

    def __setstate__(self, state):
        del state
        raise _Refused(f"a BUILD step that rewrites {self.described}")


# --- bounded reading: files, zip archives and their members ------------------------------------


def read_file(path: Path, limit: int, source: str, what: str) -> bytes:
    """``path``'s bytes, refused before reading if it holds more than ``limit`` (``what`` names
    the limit's constant in the message)."""
    with open(path, "rb") as file:
        size = Path(path).stat().st_size
        data = file.read(limit + 1) if size <= limit else b""
    if size > limit or len(data) > limit:
        raise GailjaxError(
            f"{source}: the file is {max(size, len(data))} bytes, more than the {limit} bytes "
            f"gailjax reads of {what}; it is not a genuine one"
        )
    return data


# what zipfile raises on a damaged or unsupported archive or member beyond BadZipFile and
# EOFError (which each caller answers in its own words): a corrupt deflate stream, an encrypted
# member, an unknown compression method, a bad UTF-8 name
ZIP_ERRORS = (zlib.error, RuntimeError, NotImplementedError, UnicodeDecodeError)


def open_zip(file, source: str) -> zipfile.ZipFile:
    """A zip archive over the binary file ``file``, its central directory checked
    against MAX_ZIP_ENTRIES and MAX_ZIP_DIRECTORY_BYTES before it is read: zipfile builds an
    object per entry when it opens an archive."""
    end_record = getattr(zipfile, "_EndRecData", None)  # the end record zipfile itself reads
    if end_record is not None:
        try:
            end = end_record(file)
        except Exception:  # zipfile itself says what is wrong below
            end = None
        file.seek(0)
        if end is not None:
            entries, size = end[zipfile._ECD_ENTRIES_TOTAL], end[zipfile._ECD_SIZE]
            if entries > MAX_ZIP_ENTRIES or size > MAX_ZIP_DIRECTORY_BYTES:
                raise GailjaxError(
                    f"{source}: a zip of {entries} entries ({size} bytes of directory), more "
                    f"than {MAX_ZIP_ENTRIES} entries (safe_pickle.MAX_ZIP_ENTRIES) or "
                    f"{MAX_ZIP_DIRECTORY_BYTES} bytes; not a genuine model file"
                )
    try:
        archive = zipfile.ZipFile(file)
    except ZIP_ERRORS as err:
        raise GailjaxError(f"{source}: not a readable zip archive ({err})") from err
    if len(archive.infolist()) > MAX_ZIP_ENTRIES:
        archive.close()
        raise GailjaxError(
            f"{source}: a zip of more than {MAX_ZIP_ENTRIES} entries "
            "(safe_pickle.MAX_ZIP_ENTRIES); not a genuine model file"
        )
    return archive


def read_member(archive: zipfile.ZipFile, name: str, limit: int, source: str, what: str) -> bytes:
    """The member ``name``, refused by its header's size before it is decompressed (zipfile
    never yields more than the header says)."""
    size = archive.getinfo(name).file_size
    if size > limit:
        raise GailjaxError(
            f"{source}: its {what} is {size} bytes, more than the {limit} bytes gailjax reads "
            "of it; not a genuine model file"
        )
    try:
        return archive.read(name)
    except ZIP_ERRORS as err:
        raise GailjaxError(f"{source}: its {what} cannot be read from the zip ({err})") from err


def max_policy_bytes() -> int:
    """The largest ``policy.pth`` read: its tensors, its pickle and the zip around them."""
    return MAX_TENSOR_BYTES + MAX_PICKLE_BYTES + (1 << 20)


# --- pickles: a pre-scan of their ops, then a walk of what they built ---------------------------

_PUTS = ("PUT", "BINPUT", "LONG_BINPUT")
_GETS = ("GET", "BINGET", "LONG_BINGET")
_KEYED = {"SETITEM", "SETITEMS", "DICT", "ADDITEMS", "FROZENSET"}


def _pushes_atom(stack_object) -> bool:
    types = stack_object.obtype
    types = types if isinstance(types, tuple) else (types,)
    return all(t in _ATOMS for t in types)


class _Stack:
    """pickle's stack as the pre-scan sees it: per item, whether it is an atom (str, bytes,
    number, None); marks kept apart, as pickle keeps them, so every op costs O(its items)."""

    def __init__(self):
        self.items: list[bool] = []
        self.marks: list[int] = []

    def fence(self) -> int:
        return self.marks[-1] if self.marks else 0

    def top(self) -> bool:
        if len(self.items) <= self.fence():
            raise IndexError("an op that needs an item on an empty stack")
        return self.items[-1]

    def pop(self, n: int) -> list[bool]:
        if len(self.items) - n < self.fence():
            raise IndexError("unpickling stack underflow")
        popped = self.items[len(self.items) - n :]
        del self.items[len(self.items) - n :]
        return popped

    def pop_to_mark(self, below: int) -> list[bool]:
        """The items above the last mark (removed with it), and ``below`` items under it."""
        if not self.marks:
            raise IndexError("an op that needs a MARK without one")
        at = self.marks.pop()
        items = self.items[at:]
        del self.items[at:]
        self.pop(below)
        return items


def _prescan(file, source: str, unreadable: str) -> None:
    """Read the pickle's ops (nothing runs) and refuse, before pickle does any of it: more than
    MAX_PICKLE_OPS ops or MAX_PICKLE_BYTES bytes; a memo index no genuine pickler writes (pickle
    allocates up to it: ``N r<2**27>`` costs 2.4 GB); a dict key or set item that is not a str,
    bytes or number (pickle hashes it, and a tuple of shared tuples 80 deep hashes for ever).

    The stack is simulated with one flag per item, whether it is such an atom; the memo keeps
    those flags. ``file`` is left where it was."""
    start = file.tell()
    stack = _Stack()
    memo: dict = {}
    n_ops = 0
    try:
        for op, arg, pos in pickletools.genops(file):
            n_ops += 1
            if n_ops > MAX_PICKLE_OPS or pos - start > MAX_PICKLE_BYTES:
                raise GailjaxError(
                    f"{source}: a pickle of more than {MAX_PICKLE_OPS} pickle ops or "
                    f"{MAX_PICKLE_BYTES} bytes (safe_pickle.MAX_PICKLE_OPS, MAX_PICKLE_BYTES); "
                    "not a genuine model file"
                )
            name = op.name
            if name in _PUTS:
                if arg >= n_ops:  # a genuine pickler numbers its memo 0, 1, 2, ...
                    raise GailjaxError(
                        f"{source}: damaged or crafted pickle: memo index {arg} after only "
                        f"{n_ops} ops"
                    )
                memo[arg] = stack.top()
            elif name in _GETS:
                stack.items.append(memo[arg])
            elif name == "MEMOIZE":
                memo[len(memo)] = stack.top()
            elif name == "MARK":
                stack.marks.append(len(stack.items))
            elif name == "DUP":
                stack.items.append(stack.top())
            elif name == "POP" and len(stack.items) <= stack.fence() and stack.marks:
                stack.marks.pop()  # pickle's POP drops a mark where no item is above it
            elif name == "STOP":
                return
            else:
                _simulate(op, stack, source)
        raise ValueError("pickle exhausted before seeing STOP")
    except GailjaxError:
        raise
    except (ValueError, IndexError, KeyError) as err:  # truncated, unknown op, empty stack
        raise GailjaxError(f"{source}: {unreadable} ({_one_line(err)})") from err
    finally:
        file.seek(start)


def _one_line(err: Exception, limit: int = 200) -> str:
    text = " ".join(str(err).split())
    return text if len(text) <= limit else text[:limit] + "..."


def _simulate(op, stack: _Stack, source: str) -> None:
    """Any other op, by pickletools' description of what it pops and pushes."""
    before = op.stack_before
    if pickletools.markobject in before:
        items = stack.pop_to_mark(below=before.index(pickletools.markobject))
    else:
        items = stack.pop(len(before))
    if op.name in _KEYED:
        keys = {"SETITEM": items[1:2], "SETITEMS": items[0::2], "DICT": items[0::2]}
        if not all(keys.get(op.name, items)):
            raise GailjaxError(
                f"{source}: damaged or crafted pickle: a dict key that is not a str, bytes or "
                "number (or such a set item); no genuine file has one"
            )
    stack.items.extend(_pushes_atom(s) for s in op.stack_after)


def _walk(obj, leaf, source: str):
    """``obj`` with its dicts, lists and tuples rebuilt and every other object replaced by
    ``leaf(object, visit, depth)``. Each object is visited once however often it is referenced
    (a list of lists sharing references 80 deep has 2^80 paths); nesting deeper than
    MAX_NESTING, more objects than MAX_PICKLE_OPS (each took an op) and an object that
    contains itself are refused."""
    done: dict[int, Any] = {}
    active: set[int] = set()

    def visit(x, depth: int):
        if isinstance(x, _ATOMS):
            return x
        key = id(x)
        if key in done:
            return done[key]
        if key in active:
            raise GailjaxError(
                f"{source}: damaged or crafted file: a list, tuple, dict or object in it "
                "contains itself"
            )
        if depth > MAX_NESTING:
            raise GailjaxError(
                f"{source}: damaged or crafted file: its objects are nested more than "
                f"{MAX_NESTING} levels deep (safe_pickle.MAX_NESTING)"
            )
        if len(done) >= MAX_PICKLE_OPS:
            raise GailjaxError(f"{source}: more than {MAX_PICKLE_OPS} objects")
        active.add(key)
        try:
            if isinstance(x, dict):  # its keys are atoms (_prescan)
                out = type(x)((k, visit(v, depth + 1)) for k, v in x.items())
            elif isinstance(x, list):
                out = [visit(v, depth + 1) for v in x]
            elif isinstance(x, tuple):
                out = tuple(visit(v, depth + 1) for v in x)
            else:
                out = leaf(x, visit, depth)
        finally:
            active.discard(key)
        done[key] = out
        return out

    return visit(obj, 0)


def _load(data_or_file, unpickler, source: str, what: str, unreadable: str):
    """Pre-scan, then unpickle with ``unpickler``; every failure is one GailjaxError line:
    ``what`` the file legitimately holds, ``unreadable`` says it is damaged."""
    file = data_or_file if hasattr(data_or_file, "read") else io.BytesIO(data_or_file)
    _prescan(file, source, unreadable)
    try:
        return unpickler(file).load()
    except _Refused as err:
        raise GailjaxError(refused_message(source, err.qualified, what)) from None
    except _Damaged as err:
        raise GailjaxError(f"{source}: damaged or crafted file: {err}") from None
    except GailjaxError:
        raise
    except Exception as err:  # a truncated or corrupt pickle fails in many ways
        raise GailjaxError(f"{source}: {unreadable} ({_one_line(err)})") from err


# --- PyTorch state dicts ---------------------------------------------------------------------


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


def _whole_numbers(values) -> bool:
    return isinstance(values, (tuple, list)) and all(type(v) is int for v in values)


class _PendingTensor(_Frozen):
    """A tensor as pickled: storage, offset, size and stride, in elements."""

    __slots__ = ("storage", "offset", "size", "stride", "dtype")
    _what = "a tensor's fields"

    def __init__(self, storage, offset, size, stride, dtype=None):
        if not isinstance(storage, _StorageRef):
            raise _Refused("torch._utils", "_rebuild_tensor with a non-storage argument")
        if type(offset) is not int or not _whole_numbers(size) or not _whole_numbers(stride):
            raise _Damaged("a tensor whose offset, size or stride is not whole numbers")
        if len(size) > MAX_NDIM or len(stride) > MAX_NDIM:
            raise _Damaged(f"a tensor of {len(size)} dimensions (more than {MAX_NDIM})")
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
        if any(s > MAX_TENSOR_BYTES for s in (*t.size, *t.stride, t.offset)):
            raise GailjaxError(
                f"{source}: a tensor's size, stride or offset is above {MAX_TENSOR_BYTES} "
                "(damaged or crafted file)"
            )
        total += count * itemsize
    used = {t.storage.key for t in tensors}
    stored = sum(sizes[key] for key in used)
    if max(total, stored) > MAX_TENSOR_BYTES:
        raise GailjaxError(
            f"{source}: tensors of {max(total, stored)} bytes, more than the {MAX_TENSOR_BYTES} "
            "gailjax reads of a model (safe_pickle.MAX_TENSOR_BYTES)"
        )
    for key in sorted(used):
        needed = reach.get(key, 0)
        if sizes[key] > 2 * needed + STORAGE_SLACK_BYTES:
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
            pkl = read_member(archive, pickles[0], MAX_PICKLE_BYTES, source, "data.pkl")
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
        state = self.state[0] if isinstance(self.state, tuple) and self.state else self.state
        return state.get(name, default) if isinstance(state, dict) else default


def _inert_reconstructor(cls, base, state):
    del base, state
    if cls is not Inert:
        raise _Refused("copyreg", "_reconstructor of a non-stand-in class")
    return Inert()


class _Dtype(_Frozen):
    """``numpy.dtype(code)`` as pickled: a plain code from _PLAIN_DTYPES and a byte order from
    its state, which must be a plain dtype's (no fields, sub-array or flags). numpy trusts a
    dtype's pickled flags (an object field declared free of references reads a pointer from the
    file), so it never sees this state: it gets ``np.dtype(code)`` from us."""

    __slots__ = ("code", "byteorder")
    _what = "a dtype twice"

    def __init__(self, code: str):
        self.code = code
        self.byteorder: str | None = None

    def __setstate__(self, state):
        if self.byteorder is not None:
            super().__setstate__(state)
        plain = (
            isinstance(state, tuple)
            and len(state) == 8
            and state[0] == 3
            and type(state[1]) is str
            and state[1] in ("<", ">", "|", "=")
            and state[2:5] == (None, None, None)
            and all(type(v) is int for v in state[5:])
            and state[5:] == (-1, -1, 0)
        )
        if not plain:
            raise _Refused(
                f"numpy.dtype({self.code!r}) with fields, flags or a sub-array in its pickled state"
            )
        self.byteorder = state[1]

    def numpy(self) -> np.dtype:
        return np.dtype(self.code).newbyteorder(self.byteorder or "=")


def _dtype(code, align=False, copy=True):
    del align, copy
    if not (isinstance(code, str) and code in _PLAIN_DTYPES):
        raise _Refused(f"numpy.dtype({_short.repr(code)}) (only plain number and bool dtypes)")
    return _Dtype(code)


class _NdarrayName(_Frozen):
    """What ``numpy.ndarray`` resolves to: a name for ``_reconstruct``, never called."""

    __slots__ = ()
    _what = "numpy.ndarray"

    def __call__(self, *args, **kwargs):
        raise _Refused("numpy.ndarray called directly (an array over the file's bytes)")


_NDARRAY = _NdarrayName()


class _Array(_Frozen):
    """``numpy.core.multiarray._reconstruct(ndarray, (0,), b'b')``: an array whose BUILD state
    ``(1, shape, dtype, is_fortran, bytes)`` we check and rebuild from the bytes ourselves."""

    __slots__ = ("array",)
    _what = "an array twice"

    def __init__(self):
        self.array: np.ndarray | None = None

    def __setstate__(self, state):
        if self.array is not None:
            super().__setstate__(state)
        if isinstance(state, tuple) and len(state) == 5 and type(state[0]) is int:
            version, shape, dtype, fortran, raw = state
        elif isinstance(state, tuple) and len(state) == 4:
            version, (shape, dtype, fortran, raw) = 1, state
        else:
            raise _Damaged("an array state that is not (version, shape, dtype, order, bytes)")
        if not isinstance(dtype, _Dtype):
            raise _Refused(f"an array of dtype {_short.repr(dtype)} (not a plain numpy.dtype)")
        if version != 1 or not _whole_numbers(shape) or type(fortran) is not bool:
            raise _Damaged("an array state that is not (1, shape, dtype, order, bytes)")
        if len(shape) > MAX_NDIM or any(n < 0 for n in shape):
            raise _Damaged(f"an array of shape {_short.repr(shape)}")
        if not isinstance(raw, (bytes, bytearray)):
            raise _Refused(f"an array whose data is {type(raw).__name__}, not bytes")
        numpy_dtype = dtype.numpy()
        count = math.prod(shape)
        if count * numpy_dtype.itemsize != len(raw):
            raise _Damaged(
                f"an array has {len(raw)} bytes of data for {count} elements of {dtype.code!r}"
            )
        flat = np.frombuffer(raw, dtype=numpy_dtype)
        self.array = flat.reshape(shape, order="F" if fortran else "C").copy(order="K")


def _reconstruct(cls, shape, typecode):
    del shape, typecode
    if cls is not _NDARRAY:
        raise _Refused("numpy.core.multiarray._reconstruct of something but numpy.ndarray")
    return _Array()


def _scalar(dtype, raw):
    if not isinstance(dtype, _Dtype) or not isinstance(raw, bytes):
        raise _Refused("numpy.core.multiarray.scalar of something but a plain dtype and bytes")
    numpy_dtype = dtype.numpy()
    if len(raw) != numpy_dtype.itemsize:
        raise _Damaged(f"a scalar of {len(raw)} bytes for {dtype.code!r}")
    return np.frombuffer(raw, dtype=numpy_dtype)[0].item()  # a Python number: nothing to BUILD


_INERT_MODULES = ("stable_baselines3.", "gymnasium.spaces", "gym.spaces", "numpy.random")
_NUMPY_CALLABLES = {
    ("numpy", "ndarray"): _NDARRAY,
    ("numpy", "dtype"): _Callable(_dtype, "numpy.dtype"),
    ("copyreg", "_reconstructor"): _Callable(_inert_reconstructor, "copyreg._reconstructor"),
}
for _module in ("numpy.core.multiarray", "numpy._core.multiarray"):
    _NUMPY_CALLABLES[(_module, "_reconstruct")] = _Callable(_reconstruct, "_reconstruct")
    _NUMPY_CALLABLES[(_module, "scalar")] = _Callable(_scalar, "numpy's scalar")


class _VecNormalizeUnpickler(pickle.Unpickler):
    def find_class(self, module, name):
        if (module, name) in _NUMPY_CALLABLES:
            return _NUMPY_CALLABLES[(module, name)]
        if module.startswith(_INERT_MODULES) or module == "numpy.dtypes":
            return Inert
        raise _Refused(module, name)

    def persistent_load(self, pid):
        raise _Refused(f"a persistent id {_short.repr(pid)}")


def _finish_vecnormalize(x, visit, depth):
    """The walk's leaves: our arrays and dtypes become numpy's, each Inert a fresh one."""
    if isinstance(x, _Array):
        if x.array is None:
            raise _Damaged("an array without its data")
        return x.array
    if isinstance(x, _Dtype):
        return x.numpy()
    if isinstance(x, Inert):
        out = Inert.__new__(Inert)
        out.args = visit(getattr(x, "args", ()), depth + 1)
        out.state = visit(getattr(x, "state", None), depth + 1)
        return out
    return x


def read_vecnormalize(data: bytes, source: str) -> Inert:
    """The unpickled VecNormalize as an :class:`Inert` record (``.get("obs_rms")`` etc.)."""
    if len(data) > MAX_PICKLE_BYTES:
        raise GailjaxError(
            f"{source}: the file is {len(data)} bytes, more than the {MAX_PICKLE_BYTES} bytes "
            "gailjax reads of a VecNormalize file (safe_pickle.MAX_PICKLE_BYTES)"
        )
    what, unreadable = "SB3's VecNormalize statistics", "not a readable VecNormalize file"
    obj = _load(data, _VecNormalizeUnpickler, source, what, unreadable)
    try:
        obj = _walk(obj, _finish_vecnormalize, source)
    except _Damaged as err:
        raise GailjaxError(f"{source}: damaged or crafted file: {err}") from None
    if not isinstance(obj, Inert):
        raise GailjaxError(f"{source}: not a VecNormalize file (got {type(obj).__name__})")
    return obj
