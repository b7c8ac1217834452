"""Action spaces: everything that differs between discrete and continuous actions, in one room.

An environment's actions are a :class:`Discrete` space (``n`` named actions; an action is an
int32 index in ``[0, n)``) or a :class:`Box` (``dim`` named dimensions; an action is a float32
vector in ``[low, high]``), small frozen (hashable, static) classes as gymnax's
``spaces.Discrete`` and ``spaces.Box``. The space decides what the two kinds decide
differently, so the code outside this module never asks which kind it holds:

==========================  ======================================  ===============================
question                    :class:`Discrete`                       :class:`Box`
==========================  ======================================  ===============================
one action                  ``()`` int32                            ``(dim,)`` float32
the tree that acts          a classifier                            a regressor, one output a dim
the action it takes         the leaf's class                        the leaf's values, clipped
an expert's function        action values; the action their argmax  the action, clipped to the box
"no action" (NaN or inf)    :data:`NONFINITE_ACTION`                any non-finite component
fidelity ("the same")       equal                                   within ``tau x range`` per dim
agreement beyond fidelity   none                                    mean abs error and R^2
the discriminator's ``a``   the index as a float                    each dim scaled to [-1, 1]
==========================  ======================================  ===============================

A new kind of space is one new class with these methods, not a branch in every room.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gailjax.errors import GailjaxError, GailjaxTypeError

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


@dataclasses.dataclass(frozen=True)
class Discrete:
    """``n`` actions, an action an int32 index in ``[0, n)``; ``names`` one per action."""

    n: int
    names: tuple[str, ...] = ()

    kind: ClassVar[str] = "discrete"
    tree_kind: ClassVar[str] = "classifier"
    fidelity_definition: ClassVar[str] = "exact"
    expert_kind: ClassVar[str] = "q_values"  # what an expert's function returns by default

    def __post_init__(self):
        n = self.n
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise GailjaxError(f"n_actions: expected an integer >= 1, got {n!r}")
        object.__setattr__(self, "n", int(n))
        object.__setattr__(self, "names", tuple(self.names))

    # --- shape --------------------------------------------------------------------------------

    @property
    def width(self) -> int:
        """How many named things make the space: actions."""
        return self.n

    @property
    def action_dim(self) -> int:
        """The width of one action's row in a data set: 1 (one index)."""
        return 1

    @property
    def shape(self) -> tuple[int, ...]:
        return ()

    @property
    def dtype(self):
        return jnp.int32

    def default_names(self) -> tuple[str, ...]:
        return tuple(f"action {i}" for i in range(self.n))

    def with_names(self, names) -> Discrete:
        return Discrete(self.n, tuple(names))

    def describe(self) -> str:
        """One line for ``gailjax envs``."""
        return ", ".join(f"{i}={a}" for i, a in enumerate(self.names))

    def check_width(self, count: int, source: str) -> None:
        if count != self.n:
            raise GailjaxError(
                f"action_names: {count} names given but {source} has {self.n} actions"
            )

    # --- acting -------------------------------------------------------------------------------

    def check_action(self, action: jax.Array, policy_name: str) -> jax.Array:
        """Trace-time check that a policy returned ONE action: a scalar integer (as int32)."""
        if jnp.shape(action) != ():
            raise GailjaxError(
                f"policy {policy_name!r} returned an action of shape {jnp.shape(action)} for one "
                "observation; act_fn(params, obs, key) must return a scalar integer action "
                "(it is vmapped over episodes by the caller)"
            )
        dtype = jnp.result_type(action)
        if not jnp.issubdtype(dtype, jnp.integer):
            raise GailjaxTypeError(
                f"policy {policy_name!r} returned an action of dtype {dtype}; actions must be "
                "integers (an index into the action space), e.g. jnp.argmax(q_values)"
            )
        return jnp.asarray(action, jnp.int32)

    def clip(self, action: jax.Array) -> jax.Array:
        """The action as the environment takes it: an index is taken as it is."""
        return action

    # --- experts ------------------------------------------------------------------------------

    expert_kinds: ClassVar[tuple[str, ...]] = ("q_values", "logits", "probabilities")
    kind_word: ClassVar[str] = "discrete"
    # where the spread of Q over the actions (VIPER's weights, GAIL's c(s)) comes from
    spread_from: ClassVar[str] = "values"

    def expert_functions(self, fn) -> tuple[Callable, Callable | None]:
        """An expert's ``(act_fn, values_fn)`` from its function, which gives action values
        here: the action is their argmax."""
        return _Greedy(fn), fn

    def expert_output_width(self) -> int:
        """The width of what an expert's function returns for one state: its action values."""
        return self.n

    @property
    def expert_output(self) -> str:
        return f"{self.n} action values per state (shape ({self.n},))"

    expert_nonfinite: ClassVar[str] = "non-finite action values"

    def check_same_kind(self, other, expert_name: str, env_name: str) -> None:
        """An expert of ``other`` (a space) can act in this environment's space."""
        if not isinstance(other, Discrete):
            raise GailjaxError(
                f"expert {expert_name!r} has {other.kind_word} actions, but {env_name} has "
                "discrete actions"
            )

    def check_same(self, other: Discrete, expert_name: str, env_name: str) -> None:
        if other.n != self.n:
            raise GailjaxError(
                f"expert {expert_name!r} has {other.n} actions, but {env_name} has {self.n}"
            )

    def missing(self, labels: jax.Array) -> jax.Array:
        """``[...]`` bool: where an expert gave no action (its values were NaN or inf). Only an
        expert's act_fn (:data:`EXPERT_ACT_FNS`) marks that; another policy's ``-1`` is an
        action outside the space (:meth:`outside`)."""
        return labels == NONFINITE_ACTION

    def not_finite(self, actions) -> np.ndarray:
        """``[...]`` bool (host): where any policy's action is not a number: never, an index
        is an integer."""
        return np.zeros(np.shape(actions), bool)

    def outside(self, actions: np.ndarray) -> np.ndarray:
        """``[N]`` bool (host): actions that are not one of the space's."""
        return (actions < 0) | (actions >= self.n)

    def describe_outside(self, action, env_name: str) -> str:
        return f"action {int(action)}, outside {env_name}'s {self.n} actions (0..{self.n - 1})"

    def check_labels(self, labels, name: str) -> np.ndarray:
        """A user's actions of this space (e.g. the expert's, given to :func:`gailjax.fidelity`)
        checked and returned as int32: integer indices in ``[0, n)``. Never cast with wrapping:
        ``2**32`` is refused, not read as 0."""
        labels = np.asarray(labels)
        if labels.dtype == bool or not np.issubdtype(labels.dtype, np.integer):
            raise GailjaxTypeError(
                f"{name}: expected integer action indices, got dtype {labels.dtype}"
            )
        if labels.size:
            low, high = int(labels.min()), int(labels.max())  # Python ints: exact for uint64
            if low < 0:
                raise GailjaxError(f"{name}: action indices are >= 0, got {low}")
            if high >= self.n:
                raise GailjaxError(f"{name}: expected indices in [0, {self.n}), got {high}")
        return labels.astype(np.int32)

    # --- data ---------------------------------------------------------------------------------

    def empty_actions(self, capacity: int) -> jax.Array:
        return jnp.zeros(capacity, jnp.int32)

    def corner_labels(self) -> np.ndarray:
        """Two distinct actions (a starting tree's two labels): 0 and 1."""
        return np.array([0, 1])

    def encode(self, actions: jax.Array) -> jax.Array:
        """The discriminator's action columns ``[N, 1]``: the index as a float."""
        return actions.astype(jnp.float32)[:, None]

    # --- agreement ----------------------------------------------------------------------------

    def absolute_tolerance(self, fraction: float) -> None:
        """The tolerance of "the same action": none, the same is equal."""
        del fraction
        return None

    def recorded_tolerance(self, fraction: float) -> None:
        return None

    def fidelity_tolerance(self, fraction, env_name: str) -> None:
        """A user's tolerance checked: none applies, the same is equal."""
        if fraction is not None:
            raise GailjaxError(
                f"tolerance: {env_name} has discrete actions; fidelity there is the exact match"
            )
        return None

    def agrees(self, predicted, labels, tolerance=None):
        """``[N]`` bool: where the actions are the same (equal); numpy or JAX."""
        del tolerance
        return predicted == labels

    def agreement(self, predicted, labels, weight, tolerance=None) -> Agreement:
        """``predicted`` and ``labels`` ``[N]``, ``weight`` ``[N]`` float or None: the fraction
        where they are equal (the exact fidelity), nothing else; jittable."""
        return Agreement(_masked_mean(self.agrees(predicted, labels.reshape(-1)), weight))

    # --- reading ------------------------------------------------------------------------------

    agreement_phrase: ClassVar[str] = "the expert chose the same action"
    state_action_map: ClassVar[str] = "classes"  # the report's map: decision regions by colour

    def action_text(self, action) -> str:
        """An action as a report writes it: its name."""
        return self.names[action]

    # --- a search over leaf actions (gailjax.refinement) --------------------------------------

    def leaf_start(self, actions: np.ndarray, margin: float) -> np.ndarray:
        """Each leaf's search parameters ``[L, n]`` at its current action: logits, ``margin``
        on the action and 0 elsewhere (the action is their argmax)."""
        logits = np.zeros((len(actions), self.n))
        logits[np.arange(len(actions)), np.asarray(actions)] = margin
        return logits

    def leaf_actions(self, current: np.ndarray, params: np.ndarray) -> np.ndarray:
        """Leaf actions ``[M, L]`` from the search parameters ``[M, L, n]``: the logits'
        argmax (``current``, the leaves' actions, does not enter)."""
        del current
        return np.argmax(params, axis=-1).astype(np.int32)

    # --- trees --------------------------------------------------------------------------------

    def check_tree(self, tree, env_name: str, source: str = "tree") -> None:
        """A fitted scikit-learn tree can act here: a classifier whose classes are actions
        (integers in ``[0, n)``), one class weight per class, all finite; ``source`` names the
        tree (a file) in the error."""
        from sklearn.tree import DecisionTreeRegressor  # scikit-learn is imported with the tree

        if isinstance(tree, DecisionTreeRegressor):
            raise GailjaxError(
                f"{source}: a {type(tree).__name__} cannot act in {env_name} (discrete actions "
                "need a DecisionTreeClassifier)"
            )
        classes = np.asarray(getattr(tree, "classes_", None))
        value = _fitted_values(tree, source)
        if classes.ndim != 1 or value.shape[1:] != (1, classes.size):
            raise GailjaxError(
                f"{source}: a classifier of one output with one class weight per class expected "
                f"(classes {_few(classes)}, node values of shape {value.shape})"
            )
        self._check_indices(classes, f"{source}: classes", env_name)

    def check_tree_arrays(self, arrays, env_name: str, source: str = "tree") -> None:
        """A compiled tree (:class:`~gailjax.trees.TreeArrays`) can act here: one integer leaf
        action per heap leaf, each in ``[0, n)``."""
        leaf = np.asarray(arrays.leaf_action)
        if leaf.ndim != 1:
            raise GailjaxError(
                f"{source}: leaf actions of shape {leaf.shape}, but {env_name} has discrete "
                "actions (one integer a leaf; a regression tree cannot act there)"
            )
        self._check_indices(leaf, f"{source}: leaf actions", env_name)

    def _check_indices(self, actions: np.ndarray, what: str, env_name: str) -> None:
        """``actions`` (a tree's classes or leaf actions) are integers in ``[0, n)``."""
        integral = actions.dtype.kind in "iu" or (
            actions.dtype.kind == "f"
            and bool(np.all(np.isfinite(actions)))
            and bool(np.all(actions == np.round(actions)))
        )
        if actions.size == 0 or not integral or np.any(actions < 0) or np.any(actions >= self.n):
            raise GailjaxError(
                f"{what} {_few(actions)} are not all actions of {env_name} (an action is an "
                f"integer in [0, {self.n})); the tree was made for other actions or the file is "
                "damaged"
            )

    def to_dict(self) -> dict:
        return {"kind": self.kind, "n": self.n, "names": list(self.names)}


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


ActionSpace = Discrete | Box


class ReadsItsSpace:
    """Read-only views of ``self.action_space`` for the holders of a space (an environment, an
    expert, an extraction), as their fields were before the spaces: for reading and printing;
    code that acts on a difference asks the space."""

    @property
    def n_actions(self) -> int:
        """Discrete: the number of actions; a box: its dimensions (the space's width)."""
        return self.action_space.width

    @property
    def action_dim(self) -> int:
        """A box's dimensions (1 for discrete actions: one index)."""
        return self.action_space.action_dim

    @property
    def action_low(self) -> tuple[float, ...] | None:
        """A box's lower bounds (None for discrete actions)."""
        return getattr(self.action_space, "low", None)

    @property
    def action_high(self) -> tuple[float, ...] | None:
        """A box's upper bounds (None for discrete actions)."""
        return getattr(self.action_space, "high", None)


SPACES = (Discrete, Box)
# the act_fns the spaces give their experts (expert_functions): the only ones whose NaN or inf
# values mean "no action" (:meth:`Discrete.missing`)
EXPERT_ACT_FNS = (_Greedy, _Clipped)

# an integer action of a discrete space whose size the caller checks (gailjax.fidelity's labels)
INDEX = Discrete(np.iinfo(np.int32).max)


def check_space(space, name: str = "action_space") -> ActionSpace:
    if not isinstance(space, SPACES):
        raise GailjaxTypeError(
            f"{name}: expected gailjax.Discrete(n) or gailjax.Box(low, high), got "
            f"{type(space).__name__}"
        )
    return space


def from_gymnax(space) -> ActionSpace:
    """The space of a gymnax (or gymnasium) action space: ``Discrete`` where it has ``n``, a
    flat ``Box`` where it has finite ``low < high``; anything else is refused."""
    n = getattr(space, "n", None)
    if n is not None:
        return Discrete(int(np.asarray(n)))
    if not hasattr(space, "low"):
        raise GailjaxError(
            f"env: gailjax needs a discrete or box action space, got {type(space).__name__}"
        )
    shape = tuple(space.shape)
    if len(shape) != 1:
        raise GailjaxError(f"env: gailjax needs a flat (vector) box of actions, got shape {shape}")
    low = np.broadcast_to(np.asarray(space.low, np.float64), shape)
    high = np.broadcast_to(np.asarray(space.high, np.float64), shape)
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(low < high)):
        raise GailjaxError(
            f"env: gailjax needs finite action bounds low < high, got {low} .. {high}"
        )
    return Box(tuple(low), tuple(high))
