"""The :class:`Box` space: ``dim`` named dimensions, an action a float32 vector in the box."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from gailjax.errors import GailjaxError, GailjaxTypeError
from gailjax.spaces.base import (
    DEFAULT_TOLERANCE,
    Agreement,
    _Clipped,
    _fitted_values,
    check_tolerance,
)


@dataclasses.dataclass(frozen=True)
class Box:
    """A box of continuous actions: ``dim`` dimensions, an action a float32 vector in
    ``[low, high]`` (finite bounds, ``low < high``); ``names`` one per dimension."""

    low: tuple[float, ...]
    high: tuple[float, ...]
    names: tuple[str, ...] = ()

    kind: ClassVar[str] = "box"
    tree_kind: ClassVar[str] = "regressor"
    fidelity_definition: ClassVar[str] = "tolerance"
    expert_kind: ClassVar[str] = "continuous"

    def __post_init__(self):
        low = np.atleast_1d(np.asarray(self.low, np.float64))
        high = np.atleast_1d(np.asarray(self.high, np.float64))
        if low.ndim != 1 or low.shape != high.shape or low.size < 1:
            raise GailjaxError(
                f"action_low, action_high: expected two vectors of one shape (action_dim,), got "
                f"{low.shape} and {high.shape}"
            )
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(low < high)):
            raise GailjaxError(
                f"action_low, action_high: expected finite bounds with low < high, got {low} .. "
                f"{high}"
            )
        object.__setattr__(self, "low", tuple(map(float, low)))
        object.__setattr__(self, "high", tuple(map(float, high)))
        object.__setattr__(self, "names", tuple(self.names))

    # --- shape --------------------------------------------------------------------------------

    @property
    def dim(self) -> int:
        return len(self.low)

    @property
    def width(self) -> int:
        """How many named things make the space: action dimensions."""
        return self.dim

    @property
    def action_dim(self) -> int:
        return self.dim

    @property
    def shape(self) -> tuple[int, ...]:
        return (self.dim,)

    @property
    def dtype(self):
        return jnp.float32

    @property
    def range(self) -> np.ndarray:
        """``high - low`` per dimension, float64."""
        return np.asarray(self.high, np.float64) - np.asarray(self.low, np.float64)

    def default_names(self) -> tuple[str, ...]:
        return tuple(f"a {i}" for i in range(self.dim))

    def with_names(self, names) -> Box:
        return Box(self.low, self.high, tuple(names))

    def describe(self) -> str:
        box = zip(self.names, self.low, self.high, strict=True)
        return "continuous, " + ", ".join(f"{a} in [{lo:g}, {hi:g}]" for a, lo, hi in box)

    def check_width(self, count: int, source: str) -> None:
        if count != self.dim:
            raise GailjaxError(
                f"action_names: {count} names given but {source} has {self.dim} action dimensions"
            )

    def arrays(self) -> tuple[jax.Array, jax.Array]:
        """The box as float32 arrays ``(low, high)``."""
        return jnp.asarray(self.low, jnp.float32), jnp.asarray(self.high, jnp.float32)

    # --- acting -------------------------------------------------------------------------------

    def check_action(self, action: jax.Array, policy_name: str) -> jax.Array:
        """Trace-time check that a policy returned ONE action: a float vector ``[dim]``."""
        if jnp.shape(action) != (self.dim,):
            raise GailjaxError(
                f"policy {policy_name!r} returned an action of shape {jnp.shape(action)} for one "
                f"observation; a continuous action is a vector of shape ({self.dim},) (the "
                "environment's action dimensions; it is vmapped over episodes by the caller)"
            )
        if not jnp.issubdtype(jnp.result_type(action), jnp.floating):
            raise GailjaxTypeError(
                f"policy {policy_name!r} returned an action of dtype {jnp.result_type(action)}; "
                "continuous actions are floats"
            )
        return jnp.asarray(action, jnp.float32)

    def clip(self, action: jax.Array) -> jax.Array:
        """The action clipped to the box (a regression tree's leaf values may lie outside it)."""
        return jnp.clip(action, *self.arrays())

    # --- experts ------------------------------------------------------------------------------

    expert_kinds: ClassVar[tuple[str, ...]] = ("continuous",)
    kind_word: ClassVar[str] = "continuous"
    spread_from: ClassVar[str] = "critic"  # over a grid of the box (gailjax.costs.action_grid)

    def expert_functions(self, fn) -> tuple[Callable, Callable | None]:
        """An expert's ``(act_fn, values_fn)`` from its function, which gives the action here
        (clipped to the box); a box expert has no action values."""
        return _Clipped(fn, self.low, self.high), None

    def expert_output_width(self) -> int:
        return self.dim

    @property
    def expert_output(self) -> str:
        return f"an action of shape ({self.dim},) per state"

    expert_nonfinite: ClassVar[str] = "a non-finite action"

    def check_same_kind(self, other, expert_name: str, env_name: str) -> None:
        if not isinstance(other, Box):
            raise GailjaxError(
                f"expert {expert_name!r} has {other.kind_word} actions, but {env_name} has "
                "continuous actions; use a continuous expert (e.g. --expert zoo)"
            )

    def check_same(self, other: Box, expert_name: str, env_name: str) -> None:
        if (other.low, other.high) != (self.low, self.high):
            raise GailjaxError(
                f"expert {expert_name!r} acts in [{other.low}, {other.high}], but {env_name}'s "
                f"actions are in [{self.low}, {self.high}]"
            )

    def missing(self, labels: jax.Array) -> jax.Array:
        """``[...]`` bool: where an expert's action ``[..., dim]`` has a NaN or inf."""
        return ~jnp.all(jnp.isfinite(labels), axis=-1)

    def not_finite(self, actions) -> np.ndarray:
        """``[...]`` bool (host): where any policy's action ``[..., dim]`` has a NaN or inf."""
        return ~np.all(np.isfinite(actions), axis=-1)

    def outside(self, actions: np.ndarray) -> np.ndarray:
        low, high = np.asarray(self.low), np.asarray(self.high)
        return ((actions < low) | (actions > high)).any(axis=-1)

    def describe_outside(self, action, env_name: str) -> str:
        return (
            f"action {action}, outside {env_name}'s box [{self.low}, {self.high}]; clip it "
            "(gailjax's continuous experts and trees do)"
        )

    def check_labels(self, labels, name: str) -> np.ndarray:
        """A user's actions of this space (e.g. the expert's, given to
        :func:`gailjax.metrics.action_agreement`) checked and returned as float32: real numbers
        (not booleans, strings or complex), finite in float32. The shape is the caller's."""
        labels = np.asarray(labels)
        real = np.issubdtype(labels.dtype, np.floating) or np.issubdtype(labels.dtype, np.integer)
        if labels.dtype == bool or not real:
            raise GailjaxTypeError(
                f"{name}: expected real-valued actions, got dtype {labels.dtype}"
            )
        with np.errstate(over="ignore"):
            as_float32 = labels.astype(np.float32)
        if not np.all(np.isfinite(as_float32)):
            raise GailjaxError(f"{name}: contains NaN or inf (or values beyond float32)")
        return as_float32

    # --- data ---------------------------------------------------------------------------------

    def empty_actions(self, capacity: int) -> jax.Array:
        return jnp.zeros((capacity, self.dim), jnp.float32)

    def corner_labels(self) -> np.ndarray:
        """Two distinct actions (a starting tree's two labels): the box's corners."""
        return np.array([self.low, self.high], np.float32)

    def encode(self, actions: jax.Array) -> jax.Array:
        """The discriminator's action columns ``[N, dim]``: each dimension scaled to [-1, 1]."""
        low, high = self.arrays()
        return 2.0 * (actions - low) / (high - low) - 1.0

    # --- agreement ----------------------------------------------------------------------------

    def absolute_tolerance(self, fraction: float) -> jax.Array:
        """The tolerance per dimension ``[dim]``: ``fraction`` of the range, float32."""
        return jnp.asarray(fraction * self.range, jnp.float32)

    def recorded_tolerance(self, fraction: float) -> float:
        return fraction

    def fidelity_tolerance(self, fraction, env_name: str) -> float:
        """A user's tolerance checked (None: :data:`DEFAULT_TOLERANCE`)."""
        del env_name
        return check_tolerance(DEFAULT_TOLERANCE if fraction is None else fraction)

    def agreement(self, predicted, labels, weight, tolerance=None) -> Agreement:
        """Tolerance fidelity, mean absolute error and R^2 of ``predicted`` against ``labels``
        (both ``[N, dim]``), ``weight`` ``[N]`` or None, ``tolerance`` absolute ``[dim]``;
        jittable (the definitions: :mod:`gailjax.metrics`)."""
        target = labels.reshape(-1, self.dim).astype(jnp.float32)
        weight = jnp.ones(target.shape[0], jnp.float32) if weight is None else weight
        total = jnp.maximum(weight.sum(), 1.0)
        error = jnp.abs(predicted - target)
        within = jnp.all(error <= tolerance, axis=-1)  # as agrees(), on the error kept for MAE
        fidelity = jnp.sum(within * weight) / total
        mean_abs_error = jnp.sum(error.mean(axis=-1) * weight) / total
        mean_target = jnp.sum(target * weight[:, None], axis=0) / total
        ss_tot = jnp.sum(weight[:, None] * (target - mean_target) ** 2, axis=0)
        ss_res = jnp.sum(weight[:, None] * (predicted - target) ** 2, axis=0)
        # scikit-learn's convention for a constant target: 1 if predicted exactly, else 0
        r2 = jnp.where(
            ss_tot > 0, 1.0 - ss_res / jnp.where(ss_tot > 0, ss_tot, 1.0), (ss_res == 0) * 1.0
        )
        return Agreement(fidelity, mean_abs_error, r2.mean())

    # --- a search over leaf actions (gailjax.refinement) --------------------------------------

    def leaf_start(self, actions: np.ndarray, margin: float) -> np.ndarray:
        """Each leaf's search parameters ``[L, dim]``: offsets from its values, 0 at the start."""
        del margin
        return np.zeros((len(actions), self.dim))

    def leaf_actions(self, current: np.ndarray, params: np.ndarray) -> np.ndarray:
        """Leaf values ``[M, L, dim]``: ``current [M, L, dim]`` plus the offsets ``params`` in
        units of half the range, clipped to the box (float32)."""
        low = np.asarray(self.low, np.float32)
        high = np.asarray(self.high, np.float32)
        values = current + (high - low) / 2 * params
        return np.clip(values, low, high).astype(np.float32)

    def agrees(self, predicted, labels, tolerance):
        """``[N]`` bool: where every dimension is within ``tolerance`` (absolute, ``[dim]``);
        numpy in, numpy out."""
        error = np.abs(np.asarray(labels, np.float32) - np.asarray(predicted, np.float32))
        return np.all(error <= np.asarray(tolerance, np.float32), axis=-1)

    # --- reading ------------------------------------------------------------------------------

    agreement_phrase: ClassVar[str] = "the expert's action is within the fidelity tolerance of it"
    state_action_map: ClassVar[str] = "values"  # the report's map: the action as a colour scale

    def action_text(self, action) -> str:
        """An action as a report writes it: ``torque = -1.73``."""
        return ", ".join(
            f"{name} = {value:.4g}" for name, value in zip(self.names, action, strict=True)
        )

    # --- trees --------------------------------------------------------------------------------

    def check_tree(self, tree, env_name: str, source: str = "tree") -> None:
        """A fitted scikit-learn tree can act here: a regressor with one output a dimension and
        finite values; ``source`` names the tree (a file) in the error."""
        from sklearn.tree import DecisionTreeRegressor

        if not isinstance(tree, DecisionTreeRegressor):
            raise GailjaxError(
                f"{source}: a {type(tree).__name__} cannot act in {env_name} (continuous "
                "actions need a DecisionTreeRegressor)"
            )
        value = _fitted_values(tree, source)
        if tree.n_outputs_ != self.dim or value.shape[1:] != (self.dim, 1):
            raise GailjaxError(
                f"{source}: {tree.n_outputs_} outputs (node values of shape {value.shape}), "
                f"{env_name} has {self.dim} action dimensions"
            )

    def check_tree_arrays(self, arrays, env_name: str, source: str = "tree") -> None:
        """A compiled tree (:class:`~gailjax.trees.TreeArrays`) can act here: a row of
        ``dim`` finite float action values per heap leaf (clipped to the box as it acts)."""
        leaf = np.asarray(arrays.leaf_action)
        if leaf.ndim != 2 or leaf.shape[1] != self.dim or leaf.dtype.kind != "f":
            raise GailjaxError(
                f"{source}: leaf actions of shape {leaf.shape} ({leaf.dtype}), but {env_name} "
                f"has {self.dim} continuous action dimensions (a row of {self.dim} floats a leaf)"
            )
        if not np.all(np.isfinite(leaf)):
            raise GailjaxError(f"{source}: leaf values must be finite (NaN or inf found)")

    def to_dict(self) -> dict:
        return {
            "kind": self.kind,
            "low": list(self.low),
            "high": list(self.high),
            "names": list(self.names),
        }
