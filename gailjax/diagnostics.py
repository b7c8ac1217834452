"""Compilation counting: the hot functions must compile once per shape, never per refit."""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator

from jax import monitoring

_BACKEND_COMPILE = "/jax/core/compile/backend_compile_duration"
_lock = threading.Lock()
_counters: list[list[int]] = []
_registered = False


def _listener(event: str, duration: float, **kwargs) -> None:
    if event == _BACKEND_COMPILE:
        with _lock:
            for counter in _counters:
                counter[0] += 1


@contextlib.contextmanager
def count_compilations() -> Iterator[list[int]]:
    """Count XLA compilations inside the block: ``with count_compilations() as n: ...; n[0]``."""
    global _registered
    with _lock:
        if not _registered:
            monitoring.register_event_duration_secs_listener(_listener)
            _registered = True
        counter = [0]
        _counters.append(counter)
    try:
        yield counter
    finally:
        with _lock:
            _counters.remove(counter)
