"""A tree's parameters: where each scikit-learn node sits in the compiled heap, and writing
changed thresholds and leaf actions back into a plain estimator.

Refinement (:func:`gailjax.refinement.refine`) keeps a tree's structure and changes only its
thresholds and leaf actions in the compiled heap. These two functions map the heap back onto
the scikit-learn nodes, so the refined tree is again a plain estimator that predicts exactly as
its arrays.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from sklearn.tree import DecisionTreeClassifier, DecisionTreeRegressor

from gailjax.errors import GailjaxError, GailjaxTypeError
from gailjax.trees.arrays import TreeArrays, compile_tree, is_oblique
from gailjax.trees.io import estimator_from_state, estimator_state


class HeapLayout(NamedTuple):
    """Where the nodes of a fitted scikit-learn tree sit in its compiled heap."""

    split_node: np.ndarray  # [S] scikit-learn node id of each real split
    split_heap: np.ndarray  # [S] its heap index (``is_split`` is True there)
    leaf_node: np.ndarray  # [L] scikit-learn node id of each leaf
    leaf_owner: np.ndarray  # [2**d] for each heap leaf, the index into leaf_node above it


def heap_layout(tree: DecisionTreeClassifier, max_depth: int | None = None) -> HeapLayout:
    """The heap position of every split and leaf of ``tree`` compiled for ``max_depth`` (the
    same walk as :func:`compile_tree`)."""
    arrays = compile_tree(tree, max_depth)
    depth = arrays.max_depth
    t = tree.tree_
    n_splits = 2**depth - 1
    split_node, split_heap, leaf_node = [], [], []
    leaf_owner = np.full(2**depth, -1, np.int32)
    stack = [(0, 0, 0)]
    while stack:
        node, heap, level = stack.pop()
        if t.children_left[node] != -1:
            split_node.append(node)
            split_heap.append(heap)
            stack.append((t.children_left[node], 2 * heap + 1, level + 1))
            stack.append((t.children_right[node], 2 * heap + 2, level + 1))
        else:
            k = depth - level
            first = heap * 2**k + 2**k - 1 - n_splits
            leaf_owner[first : first + 2**k] = len(leaf_node)
            leaf_node.append(node)
    order = np.argsort(split_heap, kind="stable")
    return HeapLayout(
        split_node=np.asarray(split_node, np.int64)[order],
        split_heap=np.asarray(split_heap, np.int64)[order],
        leaf_node=np.asarray(leaf_node, np.int64),
        leaf_owner=leaf_owner,
    )


def with_parameters(tree: DecisionTreeClassifier, arrays: TreeArrays) -> DecisionTreeClassifier:
    """A copy of ``tree`` with the thresholds and leaf actions of ``arrays`` (a regressor's
    leaf values too: each leaf's value becomes its float32 action values, exactly).

    ``arrays`` must have ``tree``'s structure (the same ``feature`` and ``is_split`` once
    compiled at ``arrays.max_depth``, and one action across the heap leaves of each
    scikit-learn leaf): it is ``tree``'s compiled form with only thresholds or leaf actions
    changed. Each float32 threshold is stored exactly as a float64, so the copy predicts exactly
    as ``arrays`` (and compiles back to them). A leaf's class distribution becomes one-hot on its
    action; the node sample counts and impurities are the original fit's.
    """
    if not isinstance(arrays, TreeArrays):
        raise GailjaxTypeError(f"arrays: expected TreeArrays, got {type(arrays).__name__}")
    original = compile_tree(tree, arrays.max_depth)
    if not (
        np.array_equal(np.asarray(original.feature), np.asarray(arrays.feature))
        and np.array_equal(np.asarray(original.is_split), np.asarray(arrays.is_split))
        and original.n_features == arrays.n_features
    ):
        raise GailjaxError(
            "arrays: not the structure of tree (its features or splits differ); only "
            "thresholds and leaf actions may change"
        )
    layout = heap_layout(tree, arrays.max_depth)
    leaf_action = np.asarray(arrays.leaf_action)
    threshold = np.asarray(arrays.threshold, np.float32)
    if not np.all(np.isfinite(threshold[layout.split_heap])):
        raise GailjaxError("arrays: thresholds must be finite")
    actions_of_leaf = [leaf_action[layout.leaf_owner == i] for i in range(len(layout.leaf_node))]
    if any(np.any(a != a[0]) for a in actions_of_leaf):
        raise GailjaxError(
            "arrays: the heap leaves under one scikit-learn leaf carry different actions"
        )
    regressor = isinstance(tree, DecisionTreeRegressor)
    if regressor != arrays.is_regressor:
        raise GailjaxError("arrays: a classifier's arrays for a regressor, or the other way round")
    if regressor and not np.all(np.isfinite(leaf_action)):
        raise GailjaxError("arrays: leaf values must be finite")
    if not regressor and np.any(leaf_action < 0):
        raise GailjaxError("arrays: leaf actions must be >= 0")
    data = estimator_state(tree)
    if is_oblique(tree):  # the directions may have turned; which features they read may not
        if not np.array_equal(np.asarray(arrays.proj_feature), tree.projection_feature_):
            raise GailjaxError("arrays: the oblique splits read other features than tree's")
        data["projection"]["weight"] = np.asarray(arrays.proj_weight, np.float64).tolist()
    if regressor:  # each leaf's values are its (float32) action values, stored exactly
        values = np.asarray(data["values"], np.float64)
        for node, heap in zip(layout.split_node, layout.split_heap, strict=True):
            data["nodes"]["threshold"][node] = float(threshold[heap])
        for node, actions in zip(layout.leaf_node, actions_of_leaf, strict=True):
            values[node] = actions[0].astype(np.float64)
        data["values"] = values.tolist()
        return estimator_from_state(data, _bad)
    old_classes = np.asarray(data["classes"], np.int64)
    classes = np.union1d(old_classes, leaf_action).astype(np.int64)
    values = np.zeros((len(data["values"]), classes.size))
    values[:, np.searchsorted(classes, old_classes)] = np.asarray(data["values"])
    for node, heap in zip(layout.split_node, layout.split_heap, strict=True):
        data["nodes"]["threshold"][node] = float(threshold[heap])
    for node, actions in zip(layout.leaf_node, actions_of_leaf, strict=True):
        values[node] = 0.0
        values[node, np.searchsorted(classes, actions[0])] = 1.0
    data["classes"] = classes.tolist()
    data["values"] = values.tolist()
    return estimator_from_state(data, _bad)


def _bad(why: str) -> GailjaxError:
    return GailjaxError(f"with_parameters: not a gailjax tree file ({why})")
