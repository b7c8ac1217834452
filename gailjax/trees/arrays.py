"""The compiled tree: :class:`TreeArrays`, a fitted scikit-learn tree laid out as a complete
binary heap of fixed shape, and :func:`compile_tree`, which makes it.

The compiled :class:`TreeArrays` is padded to the node capacity of its *configured* maximum
depth (``2**(depth+1) - 1`` nodes), so every refit of a depth-``d`` tree has the same shapes and
reuses every compiled rollout and fidelity function.

Exactness: scikit-learn casts inputs to float32 and sends a sample left iff
``x[feature] <= threshold`` with a float64 threshold. We store, for each split, the largest
float32 not above that threshold; for every float32 ``x`` (including +-inf) the comparison in
float32 is then exactly scikit-learn's. A classifier's leaves hold ``classes_[argmax(value)]``,
as ``DecisionTreeClassifier.predict`` does; a regressor's (continuous actions) hold its leaf
values, one per output (action dimension), as float32: the prediction is
``DecisionTreeRegressor.predict`` cast to float32. Both kinds go through the one compiler, the
one heap walk (:func:`gailjax.trees.predict.leaf_index`) and the one reading
(:func:`gailjax.trees.text.walk`); which kind acts in an environment is its action space's to
say (:mod:`gailjax.spaces`).

The tree is stored as a complete binary heap (a leaf above full depth is padded with filler splits),
so prediction is ``depth`` steps of index arithmetic, ``node = 2 node + 1 + (x[f] > t)``, with no
branches and no child pointers.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from sklearn.tree import DecisionTreeClassifier, DecisionTreeRegressor

from gailjax.checks import check_depth
from gailjax.errors import GailjaxError

KINDS = ("classifier", "regressor")
SKLEARN_TREES = (DecisionTreeClassifier, DecisionTreeRegressor)


@struct.dataclass
class TreeArrays:
    """A decision tree of depth <= ``max_depth`` laid out as a complete binary heap.

    Split ``i`` (``0 <= i < 2**d - 1``) has children ``2i+1`` (taken iff ``x[feature[i]] <=
    threshold[i]``) and ``2i+2``; after exactly ``d`` steps a sample reaches heap node ``h`` and is
    given ``leaf_action[h - (2**d - 1)]``: an int32 action index (a classifier) or a float32 row of
    action values ``[action_dim]`` (a regressor). A scikit-learn leaf above depth ``d`` is padded
    with filler splits (``is_split`` False) whose descendants all carry its action, so the walk
    needs no branches and every tree of one depth has the same shapes. A filler split's threshold is
    ``+inf``: every state goes left there, so each scikit-learn leaf is reached at exactly one heap
    leaf (its leftmost), which numbers the leaves.
    """

    feature: jax.Array  # [2**d - 1] int32
    threshold: jax.Array  # [2**d - 1] float32
    is_split: jax.Array  # [2**d - 1] bool: a real scikit-learn split (not filler)
    leaf_action: jax.Array  # [2**d] int32 (classifier) or [2**d, action_dim] float32 (regressor)
    n_features: int = struct.field(pytree_node=False)
    # oblique trees only (see "oblique splits" below): `feature` indexes the projected features
    proj_feature: jax.Array | None = None  # [n_directions, k] int32
    proj_weight: jax.Array | None = None  # [n_directions, k] float32

    @property
    def max_depth(self) -> int:
        """The depth this tree was compiled for (static: from the array shape)."""
        return int(self.feature.shape[-1] + 1).bit_length() - 1

    @property
    def is_regressor(self) -> bool:
        """True where leaves hold continuous action values (static: from the dtype)."""
        return bool(jnp.issubdtype(self.leaf_action.dtype, jnp.floating))

    @property
    def n_leaves(self) -> int:
        """Number of leaves of the scikit-learn tree."""
        return int(np.asarray(self.is_split).sum()) + 1


def capacity(max_depth: int) -> int:
    """Node capacity of a binary tree of depth ``max_depth``: ``2**(max_depth+1) - 1``."""
    return 2 ** (max_depth + 1) - 1


def compile_tree(
    tree: DecisionTreeClassifier | DecisionTreeRegressor, max_depth: int | None = None
) -> TreeArrays:
    """Compile a fitted tree into :class:`TreeArrays` padded for ``max_depth``.

    ``max_depth`` defaults to the estimator's ``max_depth`` parameter (not the depth it happened
    to reach), so all refits of one configuration share shapes. A classifier's leaves get its
    classes (int32), a regressor's its values ``[n_outputs]`` (float32).
    """
    if not isinstance(tree, SKLEARN_TREES) or not hasattr(tree, "tree_"):
        raise GailjaxError(
            "tree: expected a fitted sklearn DecisionTreeClassifier or DecisionTreeRegressor"
        )
    if max_depth is None:
        max_depth = tree.max_depth if tree.max_depth is not None else max(tree.get_depth(), 1)
    max_depth = check_depth(max_depth)
    t = tree.tree_
    regressor = isinstance(tree, DecisionTreeRegressor)
    if t.n_outputs != 1 and not regressor:
        raise GailjaxError("tree: multi-output classifiers are not supported")
    if t.max_depth > max_depth:
        raise GailjaxError(f"max_depth: the tree has depth {t.max_depth} > {max_depth}")
    n_splits, n_leaves = 2**max_depth - 1, 2**max_depth
    feature = np.zeros(n_splits, np.int32)
    threshold = np.full(n_splits, np.inf, np.float32)  # filler: every state goes left
    is_split = np.zeros(n_splits, bool)
    if regressor:  # one value per output: what DecisionTreeRegressor.predict returns
        node_action = t.value[:, :, 0].astype(np.float32)
        leaf_action = np.zeros((n_leaves, t.n_outputs), np.float32)
    else:
        node_action = np.asarray(tree.classes_)[np.argmax(t.value[:, 0, :], axis=1)]
        leaf_action = np.zeros(n_leaves, np.int32)
    node_threshold = float32_floor(t.threshold)

    stack = [(0, 0, 0)]  # (sklearn node, heap index, level)
    while stack:
        node, heap, level = stack.pop()
        if t.children_left[node] != -1:
            feature[heap] = t.feature[node]
            threshold[heap] = node_threshold[node]
            is_split[heap] = True
            stack.append((t.children_left[node], 2 * heap + 1, level + 1))
            stack.append((t.children_right[node], 2 * heap + 2, level + 1))
        else:
            # Every heap leaf below this node carries its action: leaves at depth `max_depth`
            # under heap node h are the contiguous range [h * 2**k + 2**k - 1, ...) (k levels down).
            k = max_depth - level
            first = heap * 2**k + 2**k - 1 - n_splits
            leaf_action[first : first + 2**k] = node_action[node]
    # device_put, not jnp.asarray: the arrays are fresh and typed, and jnp.asarray of a numpy
    # array compiles a small copy program per shape (~10 ms each, in every process)
    return TreeArrays(
        feature=jax.device_put(feature),
        threshold=jax.device_put(threshold),
        is_split=jax.device_put(is_split),
        leaf_action=jax.device_put(leaf_action),
        n_features=int(tree.n_features_in_),
        **_projection_fields(tree),
    )


def float32_floor(threshold) -> np.ndarray:
    """The largest float32 not above each float64 threshold.

    For float32 ``x``: ``x <= t64`` iff ``x <= float32_floor(t64)``.
    """
    t64 = np.asarray(threshold, dtype=np.float64)
    t32 = t64.astype(np.float32)
    too_big = t32.astype(np.float64) > t64
    return np.where(too_big, np.nextafter(t32, np.float32(-np.inf)), t32).astype(np.float32)


def is_oblique(tree) -> bool:
    """Whether ``tree`` (estimator or :class:`TreeArrays`) splits on projected features."""
    if isinstance(tree, TreeArrays):
        return tree.proj_weight is not None
    from gailjax.trees.fit import OBLIQUE_TREES  # the estimators are fit's; they compile here

    return isinstance(tree, OBLIQUE_TREES)


def projection(tree) -> tuple[np.ndarray, np.ndarray]:
    """``(feature [n_directions, k], weight [n_directions, k])`` of an oblique tree
    (estimator or :class:`TreeArrays`): which raw features each direction weighs, and how."""
    if isinstance(tree, TreeArrays):
        return np.asarray(tree.proj_feature), np.asarray(tree.proj_weight)
    return tree.projection_feature_, tree.projection_weight_


def _projection_fields(tree) -> dict:
    """The :class:`TreeArrays` projection fields of a fitted estimator (none if axis-aligned)."""
    if not is_oblique(tree):
        return {}
    return {
        "proj_feature": jax.device_put(np.array(tree.projection_feature_, np.int32)),
        "proj_weight": jax.device_put(np.array(tree.projection_weight_, np.float32)),
    }
