"""Compilation counting (``gj.count_compilations``): the hot functions must compile once per
shape, never per refit. The tests assert it; use it to check your own loops."""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator

from jax import monitoring

_BACKEND_COMPILE = "/jax/core/compile/backend_compile_duration"
# a program read back from the persistent compilation cache (gailjax.cache) instead of compiled:
# counted too, so "compiles once" means "obtained once", with or without the cache
_CACHE_HIT = "/jax/compilation_cache/cache_hits"
_lock = threading.Lock()
_counters: list[list[int]] = []
_registered = False


def _bump() -> None:
    with _lock:
        for counter in _counters:
            counter[0] += 1


def _listener(event: str, duration: float, **kwargs) -> None:
    if event == _BACKEND_COMPILE:
        _bump()


def _hit_listener(event: str, **kwargs) -> None:
    if event == _CACHE_HIT:
        _bump()


@contextlib.contextmanager
def count_compilations() -> Iterator[list[int]]:
    """Count XLA compilations inside the block: ``with count_compilations() as n: ...; n[0]``."""
    global _registered
    with _lock:
        if not _registered:
            monitoring.register_event_duration_secs_listener(_listener)
            monitoring.register_event_listener(_hit_listener)
            _registered = True
        counter = [0]
        _counters.append(counter)
    try:
        yield counter
    finally:
        with _lock:
            _counters.remove(counter)
