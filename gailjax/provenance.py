"""Versions recorded with every result, so a number can be traced to the code that made it."""

from __future__ import annotations

import platform
from importlib import metadata


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for package in ("gailjax", "jax", "jaxlib", "flax", "optax", "gymnax", "scikit-learn", "numpy"):
        try:
            out[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            out[package] = "not installed"
    return out
