"""Compile once, reuse everywhere: JAX's persistent compilation cache in a folder gailjax owns.

The folder is ``$GAILJAX_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/gailjax/jax-<version>``
(``~/.cache/...``), one per JAX version. :func:`enable` turns the cache on for this process
and, through the environment, for the processes it starts (sweep workers, notebook kernels).
``GAILJAX_NO_CACHE=1`` (the CLI's ``--no-cache``) turns it off.

The command line enables it by default; in Python it is opt-in:
``gailjax.cache.enable()``. :func:`stats` counts this process's hits and misses (JAX's own
monitoring events), so a cache that never hits (CPU entries rejected on reload,
jax-ml/jax#38445) is reported by :func:`warning` instead of failing silently.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import jax
from jax import monitoring

ENV_DIR = "GAILJAX_CACHE_DIR"
ENV_OFF = "GAILJAX_NO_CACHE"
# programs that compile faster than this are not worth a disk entry (a load took 30-55 ms here)
MIN_COMPILE_SECONDS = 0.1

_state = {"dir": None, "entries_at_start": 0, "hits": 0, "misses": 0, "listening": False}


def default_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "gailjax" / f"jax-{jax.__version__}"


def _count(event: str, **kwargs) -> None:
    if event == "/jax/compilation_cache/cache_hits":
        _state["hits"] += 1
    elif event == "/jax/compilation_cache/cache_misses":
        _state["misses"] += 1


def _entries(folder: Path) -> int:
    try:
        return sum(1 for p in folder.iterdir() if p.is_file())
    except OSError:
        return 0


def enable(path: str | Path | None = None) -> Path | None:
    """Turn the persistent cache on (before the first compilation); returns its folder, or
    None where it is turned off (``GAILJAX_NO_CACHE``) or the folder cannot be made."""
    if os.environ.get(ENV_OFF):
        return None
    folder = Path(path or os.environ.get(ENV_DIR) or default_dir())
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        warnings.warn(
            f"compilation cache: cannot use {folder} ({err}); compiling without it", stacklevel=2
        )
        return None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_SECONDS)
    os.environ[ENV_DIR] = str(folder)  # the processes this one starts use the same folder
    if not _state["listening"]:
        monitoring.register_event_listener(_count)
        _state["listening"] = True
    _state.update(dir=folder, entries_at_start=_entries(folder))
    return folder


def folder() -> Path | None:
    """The cache folder this process enabled, or None (not enabled, or turned off): where
    other per-machine facts (:mod:`gailjax.trees.walks`) are kept beside the programs."""
    return _state["dir"]


def disable_for_children() -> None:
    """``--no-cache``: neither this process (call before :func:`enable`) nor any it starts."""
    os.environ[ENV_OFF] = "1"


def stats() -> dict:
    """This process's use of the cache: folder, entries now and at start, hits, misses."""
    folder = _state["dir"]
    return {
        "dir": None if folder is None else str(folder),
        "entries_at_start": _state["entries_at_start"],
        "entries": 0 if folder is None else _entries(folder),
        "hits": _state["hits"],
        "misses": _state["misses"],
    }


def warning() -> str | None:
    """What to tell the user when the cache had entries but none was ever reused: on some
    CPUs JAX rejects its own CPU entries on reload (jax-ml/jax#38445)."""
    s = stats()
    # a workload new to the cache misses too, but writes new entries; entries rejected on
    # reload are rewritten under the same keys, so the folder does not grow
    rejected = s["entries"] <= s["entries_at_start"]
    if s["dir"] and s["entries_at_start"] > 0 and s["misses"] > 0 and s["hits"] == 0 and rejected:
        return (
            f"the compilation cache in {s['dir']} had {s['entries_at_start']} entries but none "
            f"was reused ({s['misses']} misses): this JAX may reject its CPU cache entries on "
            f"reload (jax-ml/jax#38445). Everything still works, compiled afresh; set "
            f"{ENV_OFF}=1 (or pass --no-cache) to stop writing entries"
        )
    return None
