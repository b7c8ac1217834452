"""The :class:`Discrete` space: ``n`` named actions, an action an int32 index."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from gailjax.errors import GailjaxError, GailjaxTypeError
from gailjax.spaces.base import (
    NONFINITE_ACTION,
    Agreement,
    _few,
    _fitted_values,
    _Greedy,
    _masked_mean,
)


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
