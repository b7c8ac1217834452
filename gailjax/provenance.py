"""Versions recorded with every result, so a number can be traced to the code that made it."""

from __future__ import annotations

import os
import platform
from importlib import metadata


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    packages = (
        "gailjax",
        "jax",
        "jaxlib",
        "flax",
        "optax",
        "gymnax",
        "gymnasium",
        "scikit-learn",
        "numpy",
    )
    for package in packages:
        try:
            out[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            out[package] = "not installed"
    return out


def machine_info() -> dict:
    """The machine a benchmark ran on, for its JSON."""
    import jax

    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "jax_backend": jax.default_backend(),
        "jax_devices": [str(d) for d in jax.devices()],
        "versions": versions(),
    }
