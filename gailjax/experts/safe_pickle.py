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

This module holds the limits, the checked reads of files and zip members, and the bounded
unpickling every reader shares (pre-scan, walk, load); the two readers are their own modules,
:mod:`gailjax.experts.torch_state` (``read_torch_state``) and
:mod:`gailjax.experts.vecnormalize` (``read_vecnormalize``, ``Inert``), whose names are read
from here too. The readers read the limits from here when they run, so one set here holds.
"""

from __future__ import annotations

import importlib
import io
import pickletools
import reprlib
import zipfile
import zlib
from pathlib import Path
from typing import Any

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


def _whole_numbers(values) -> bool:
    return isinstance(values, (tuple, list)) and all(type(v) is int for v in values)


# the readers live in their own modules (they build on the pieces above), imported on first use:
# nothing here imports them, so this file still loads on its own
_READERS = {
    "read_torch_state": "torch_state",
    "_StorageRef": "torch_state",
    "_PendingTensor": "torch_state",
    "_check_tensors": "torch_state",
    "Inert": "vecnormalize",
    "read_vecnormalize": "vecnormalize",
}


def __getattr__(name: str):
    if name in _READERS:
        return getattr(importlib.import_module(f"gailjax.experts.{_READERS[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
