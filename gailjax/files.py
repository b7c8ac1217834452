"""Reading and writing the project's files: atomically, and with errors that name the file."""

from __future__ import annotations

import json
import os
import reprlib
from pathlib import Path

import numpy as np

from gailjax.errors import GailjaxError, GailjaxFileNotFoundError


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that a reader sees the old file or the new one, never a
    half-written one (a temporary file beside it, flushed, then renamed over it)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    tmp.replace(path)


def read_json(path: Path, what: str = "file"):
    """The JSON value in ``path``; a missing, unreadable or malformed file is a
    :class:`~gailjax.errors.GailjaxError` naming it."""
    path = Path(path)
    if not path.is_file():
        raise GailjaxFileNotFoundError(f"{what}: {path} not found")
    try:
        return json.loads(path.read_bytes())
    except ValueError as err:  # JSONDecodeError, UnicodeDecodeError, an integer of 4300+ digits
        raise GailjaxError(f"{what}: {path} is not valid JSON ({err})") from err
    except RecursionError:  # arrays or objects nested deeper than Python's stack
        raise GailjaxError(
            f"{what}: {path} is nested too deeply to read (a damaged or crafted file)"
        ) from None
    except OSError as err:
        raise GailjaxError(f"{what}: cannot read {path} ({err.strerror})") from err


def prepare_output_folder(folder: Path, flag: str = "--out") -> Path:
    """Create ``folder`` (and its parents) and check it can be written, BEFORE any work: a
    bad output location is an error in seconds, not after the computation."""
    folder = Path(folder)
    try:
        if folder.exists() and not folder.is_dir():  # exists() raises for a name too long
            raise GailjaxError(
                f"{flag}: {folder} exists and is not a folder; choose another {flag}"
            )
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".gailjax-write-check-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as err:
        raise GailjaxError(
            f"{flag}: cannot write into {folder} ({err.strerror}); choose another {flag}"
        ) from err
    return folder


def prepare_output_file(path: Path, flag: str = "--out") -> Path:
    """Check, BEFORE any work, that ``path`` can be written by :func:`write_atomic`: its folder
    is made and written into (:func:`prepare_output_folder`), it is not a folder, and its name
    (with the temporary ``.tmp`` beside it) fits the file system's limit."""
    path = Path(path)
    folder = prepare_output_folder(path.parent, flag)
    longest = len(os.fsencode(path.name + ".tmp"))
    try:
        limit = os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError, AttributeError):  # not known here: 255 on every common one
        limit = 255
    if longest > limit:
        raise GailjaxError(
            f"{flag}: the file name {path.name[:40]!r}... is {len(os.fsencode(path.name))} "
            f"bytes, longer than this file system allows ({limit - 4} with the .tmp written "
            f"beside it); choose a shorter {flag}"
        )
    if path.is_dir():
        raise GailjaxError(f"{flag}: {path} is a folder; give the name of a file to write")
    return path


def shown(value) -> str:
    """A value read from a file, shortened for an error message (however long or deep)."""
    return reprlib.repr(value)


def json_int(value, what: str, bad) -> int:
    """A JSON integer (not a bool, a float or a string); ``bad(why)`` makes the error."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise bad(f"{what}: expected an integer, got {type(value).__name__} {shown(value)}")
    return value


def json_array(value, ndim: int, kinds: str, what: str, bad) -> np.ndarray:
    """A JSON list (of lists, ``ndim`` deep) of numbers of the numpy ``kinds`` ("iu": integers,
    "iuf": any number, "b": booleans); anything else (strings, nulls, ragged lists) is
    refused, ``bad(why)`` making the error."""
    if not isinstance(value, list):
        raise bad(f"{what}: expected a list, got {type(value).__name__} {shown(value)}")
    try:
        array = np.asarray(value)
    except (ValueError, OverflowError) as err:  # ragged, or a number numpy cannot hold
        raise bad(f"{what}: not a regular array of numbers ({err})") from None
    if array.ndim != ndim or array.dtype.kind not in kinds or (array.size == 0 and ndim > 1):
        expected = _KIND_WORDS.get(kinds, "numbers")
        shape = "a list of lists" if ndim == 2 else "a list"
        if array.ndim != ndim:
            found = f"a {array.ndim}-d array"
        elif array.size == 0:
            found = "an empty list"
        else:
            found = _KIND_WORDS.get(array.dtype.kind, f"{array.dtype} values")
        raise bad(f"{what}: expected {shape} of {expected}, got {found}")
    return array


_KIND_WORDS = {
    "iu": "integers",
    "iuf": "numbers",
    "b": "booleans (true, false)",
    "f": "fractional numbers",
    "U": "strings",
    "O": "nulls, mixed values or numbers too large",
}
