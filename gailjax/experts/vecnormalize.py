"""SB3's VecNormalize statistics read without running their pickle: SB3, gym(nasium) space and
numpy random objects become :class:`Inert` records, arrays are rebuilt from (shape, a plain
dtype, bytes). The limits and the bounded unpickling are :mod:`gailjax.experts.safe_pickle`'s."""

from __future__ import annotations

import math
import pickle
from typing import Any

import numpy as np

from gailjax.errors import GailjaxError
from gailjax.experts import safe_pickle
from gailjax.experts.safe_pickle import _Callable, _Damaged, _Frozen, _Refused

# the only numpy dtypes a VecNormalize pickle may name: numbers and bools, no objects, no fields
_PLAIN_DTYPES = frozenset(["f2", "f4", "f8", "i1", "i2", "i4", "i8", "u1", "u2", "u4", "u8", "b1"])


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
        raise _Refused(
            f"numpy.dtype({safe_pickle._short.repr(code)}) (only plain number and bool dtypes)"
        )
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
            raise _Refused(
                f"an array of dtype {safe_pickle._short.repr(dtype)} (not a plain numpy.dtype)"
            )
        if version != 1 or not safe_pickle._whole_numbers(shape) or type(fortran) is not bool:
            raise _Damaged("an array state that is not (1, shape, dtype, order, bytes)")
        if len(shape) > safe_pickle.MAX_NDIM or any(n < 0 for n in shape):
            raise _Damaged(f"an array of shape {safe_pickle._short.repr(shape)}")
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
        raise _Refused(f"a persistent id {safe_pickle._short.repr(pid)}")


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
    limit = safe_pickle.MAX_PICKLE_BYTES  # read as it runs: the one setting, in safe_pickle
    if len(data) > limit:
        raise GailjaxError(
            f"{source}: the file is {len(data)} bytes, more than the {limit} bytes "
            "gailjax reads of a VecNormalize file (safe_pickle.MAX_PICKLE_BYTES)"
        )
    what, unreadable = "SB3's VecNormalize statistics", "not a readable VecNormalize file"
    obj = safe_pickle._load(data, _VecNormalizeUnpickler, source, what, unreadable)
    try:
        obj = safe_pickle._walk(obj, _finish_vecnormalize, source)
    except _Damaged as err:
        raise GailjaxError(f"{source}: damaged or crafted file: {err}") from None
    if not isinstance(obj, Inert):
        raise GailjaxError(f"{source}: not a VecNormalize file (got {type(obj).__name__})")
    return obj
