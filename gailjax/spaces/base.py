"""What the spaces share: the "no action" index, the tolerance, :class:`Agreement`, the
expert act_fns each space gives, and the checks of a fitted tree's values."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gailjax.errors import GailjaxError

# what an expert "chooses" where its action values are NaN or inf: no action at all. Checked
# inside jit at no cost, and reported at the public boundary.
NONFINITE_ACTION = -1
# continuous actions: "the same action" is within this fraction of the range (gailjax.metrics)
DEFAULT_TOLERANCE = 0.1


def check_tolerance(tolerance) -> float:
    """A fidelity tolerance: a fraction of the action range in ``(0, 1]``."""
    if (
        isinstance(tolerance, bool)
        or not isinstance(tolerance, (int, float, np.floating))
        or not 0.0 < float(tolerance) <= 1.0
    ):
        raise GailjaxError(
            f"tolerance: expected a fraction of the action range in (0, 1], got {tolerance!r}"
        )
    return float(tolerance)


class Agreement(NamedTuple):
    """How close a policy's actions are to the expert's on a set of states: the fidelity, and
    where the space has them (:class:`Box`) the mean absolute action error and R^2; ``None``
    where it has not (so a pytree of one shape per space, vmapped and jitted alike)."""

    fidelity: jax.Array | float
    mean_abs_error: jax.Array | float | None = None
    r2: jax.Array | float | None = None

    def extras(self) -> dict[str, Any]:
        """The agreement numbers beyond fidelity that this space measures."""
        return {
            name: value
            for name, value in (("mean_abs_error", self.mean_abs_error), ("r2", self.r2))
            if value is not None
        }


def _masked_mean(values: jax.Array, weight: jax.Array | None) -> jax.Array:
    if weight is None:
        return values.mean()
    return jnp.sum(values * weight) / jnp.maximum(weight.sum(), 1.0)


@dataclasses.dataclass(frozen=True)
class _Greedy:
    """``act_fn`` of an expert of a :class:`Discrete` space: the argmax of its action values
    (ties to the lowest index); :data:`NONFINITE_ACTION` where any value is NaN or inf."""

    values_fn: Callable[[Any, jax.Array], jax.Array]

    def __call__(self, params, obs, key):
        del key
        values = self.values_fn(params, obs)
        action = jnp.argmax(values).astype(jnp.int32)
        return jnp.where(jnp.all(jnp.isfinite(values)), action, NONFINITE_ACTION)


@dataclasses.dataclass(frozen=True)
class _Clipped:
    """``act_fn`` of an expert of a :class:`Box`: its deterministic action, clipped to the box."""

    action_fn: Callable[[Any, jax.Array], jax.Array]
    low: tuple[float, ...]
    high: tuple[float, ...]

    def __call__(self, params, obs, key):
        del key
        action = jnp.asarray(self.action_fn(params, obs), jnp.float32)
        return jnp.clip(action, jnp.asarray(self.low), jnp.asarray(self.high))


def _few(values: np.ndarray, limit: int = 8) -> str:
    """Up to ``limit`` distinct values of an array, for an error message."""
    try:
        distinct = np.unique(values)
    except TypeError:  # values of mixed kinds
        distinct = values.reshape(-1)
    shown = ", ".join(repr(v.item() if hasattr(v, "item") else v) for v in distinct[:limit])
    return f"[{shown}{', ...' if distinct.size > limit else ''}]"


def _fitted_values(tree, source: str) -> np.ndarray:
    """A fitted scikit-learn tree's node values ``[nodes, outputs, classes]``, checked finite
    (a pickle may hold anything)."""
    value = np.asarray(getattr(getattr(tree, "tree_", None), "value", None))
    if value.ndim != 3 or value.dtype.kind != "f" or not np.all(np.isfinite(value)):
        raise GailjaxError(
            f"{source}: not a fitted tree with finite node values (a damaged file: write it "
            "again with `gailjax extract`)"
        )
    return value
