"""Reading a tree: :func:`walk`, the one reading of the heap (a nested tree of its real splits
and leaves), and what is read from it: :func:`rules` (nested ``if``/``else`` text),
:func:`leaves` (each leaf with its path), the names of the split features
(:func:`split_feature_names`) and a form ``plot_tree`` draws (:func:`drawable`).
:mod:`gailjax.export` writes its Python, C and JSON from the same :func:`walk`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from sklearn.tree import DecisionTreeClassifier, DecisionTreeRegressor

from gailjax.errors import GailjaxError
from gailjax.trees.arrays import SKLEARN_TREES, TreeArrays, compile_tree, is_oblique, projection
from gailjax.trees.fit import OBLIQUE_DIGITS


class Split(NamedTuple):
    """A real split of :func:`walk`'s tree: ``x[feature] <= threshold`` goes ``left``."""

    feature: int  # the split's feature (an oblique tree's: the index of its direction)
    threshold: float  # its float32 threshold (a float32 value, as a Python float)
    left: Node
    right: Node
    depth: int  # 0 at the root


class LeafNode(NamedTuple):
    """A leaf of :func:`walk`'s tree (a scikit-learn leaf; filler splits are skipped)."""

    action: int | tuple[float, ...]  # its action (a regressor's: its values)
    heap_leaf: int  # its index into leaf_action (what leaf_indices returns)
    number: int  # 1, 2, ... left to right
    depth: int  # 0 at the root


Node = Split | LeafNode


def walk(tree: TreeArrays | DecisionTreeClassifier | DecisionTreeRegressor) -> Node:
    """The tree's real splits and leaves as a nested tree (filler splits skipped, leaves
    numbered left to right): the one reading of the heap that :func:`rules`, :func:`leaves`,
    the report and :mod:`gailjax.export` use."""
    if isinstance(tree, SKLEARN_TREES):
        tree = compile_tree(tree)
    feature = np.asarray(tree.feature)
    threshold = np.asarray(tree.threshold)
    is_split = np.asarray(tree.is_split)
    leaf_action = np.asarray(tree.leaf_action)
    n_splits = len(feature)
    n_leaves = 0

    def visit(heap: int, depth: int) -> Node:
        nonlocal n_leaves
        if heap >= n_splits or not is_split[heap]:
            while heap < n_splits:  # filler: its leftmost heap leaf stands for the leaf
                heap = 2 * heap + 1
            leaf, n_leaves = heap - n_splits, n_leaves + 1
            row = leaf_action[leaf]
            action = tuple(map(float, row)) if row.ndim else int(row)
            return LeafNode(action, leaf, n_leaves, depth)
        left = visit(2 * heap + 1, depth + 1)  # left first: it numbers the leaves
        right = visit(2 * heap + 2, depth + 1)
        return Split(int(feature[heap]), float(threshold[heap]), left, right, depth)

    return visit(0, 0)


class Leaf(NamedTuple):
    """One leaf of the tree: its number, where it sits on the heap, its action and the path."""

    number: int  # 1, 2, ... left to right, as rules(numbered=True) prints them
    heap_leaf: int  # index into TreeArrays.leaf_action (what leaf_indices returns)
    action: int | tuple[float, ...]  # a regressor's: its action values
    conditions: tuple[str, ...]  # e.g. ("pole angle <= 0.01", "cart velocity > -0.3")


def _namer(tree: TreeArrays, feature_names, action_names, precision: int):
    fnames = list(feature_names) if feature_names is not None else None
    if fnames is not None and len(fnames) != tree.n_features:
        raise GailjaxError(
            f"feature_names: {len(fnames)} names for a tree on {tree.n_features} features"
        )

    split_names = split_feature_names(tree, fnames)  # weighted sums if oblique

    def condition(split: Split, side: str) -> str:
        return f"{split_names[split.feature]} {side} {split.threshold:.{precision}g}"

    def action(a) -> str:
        if isinstance(a, tuple):  # continuous: "torque = -1.73"
            names = list(action_names) if action_names is not None else []
            if len(names) != len(a):
                names = [f"a[{i}]" for i in range(len(a))]
            return ", ".join(f"{n} = {v:.{precision}g}" for n, v in zip(names, a, strict=True))
        if action_names is not None and 0 <= a < len(action_names):
            return f"{action_names[a]} (action {a})"
        return f"action {a}"

    return condition, action


def leaves(
    tree: TreeArrays | DecisionTreeClassifier | DecisionTreeRegressor,
    feature_names: Sequence[str] | None = None,
    *,
    precision: int = 4,
) -> list[Leaf]:
    """The tree's leaves, left to right, with the conditions on the way to each."""
    if isinstance(tree, SKLEARN_TREES):
        tree = compile_tree(tree)
    condition, _ = _namer(tree, feature_names, None, precision)
    found = []

    def visit(node: Node, path: tuple[str, ...]):
        if isinstance(node, LeafNode):
            found.append(Leaf(node.number, node.heap_leaf, node.action, path))
            return
        visit(node.left, (*path, condition(node, "<=")))
        visit(node.right, (*path, condition(node, ">")))

    visit(walk(tree), ())
    return found


def rules(
    tree: TreeArrays | DecisionTreeClassifier | DecisionTreeRegressor,
    feature_names: Sequence[str] | None = None,
    action_names: Sequence[str] | None = None,
    *,
    precision: int = 4,
    numbered: bool = False,
) -> str:
    """The tree as nested ``if``/``else`` text with feature and action names; with
    ``numbered``, each leaf's line ends in ``# leaf k`` (the numbers of :func:`leaves`)."""
    if isinstance(tree, SKLEARN_TREES):
        tree = compile_tree(tree)
    condition, action = _namer(tree, feature_names, action_names, precision)
    lines = []

    def emit(node: Node):
        pad = "    " * node.depth
        if isinstance(node, LeafNode):
            number = f"  # leaf {node.number}" if numbered else ""
            lines.append(f"{pad}{action(node.action)}{number}")
            return
        lines.append(f"{pad}if {condition(node, '<=')}:")
        emit(node.left)
        lines.append(f"{pad}else:  # {condition(node, '>')}")
        emit(node.right)

    emit(walk(tree))
    return "\n".join(lines)


def split_feature_names(tree, feature_names: Sequence[str] | None) -> list[str]:
    """What each split feature of ``tree`` reads as: the raw feature names for an axis-aligned
    tree, ``"0.94 pole angle + 0.34 pole angular velocity"`` for each oblique direction."""
    n_raw = tree.n_features if isinstance(tree, TreeArrays) else tree.n_features_in_
    names = list(feature_names) if feature_names is not None else [f"x[{i}]" for i in range(n_raw)]
    if not is_oblique(tree):
        return names
    feature, weight = projection(tree)
    out = []
    for fs, ws in zip(feature, weight, strict=True):
        terms = [(float(w), names[int(f)]) for f, w in zip(fs, ws, strict=True) if w != 0]
        if len(terms) == 1 and terms[0][0] == 1.0:
            out.append(terms[0][1])
            continue
        text = ""
        for i, (w, name) in enumerate(terms):
            magnitude = f"{abs(w):.{OBLIQUE_DIGITS}g} {name}"
            if i == 0:
                text = f"-{magnitude}" if w < 0 else magnitude
            else:
                text += f" {'-' if w < 0 else '+'} {magnitude}"
        out.append(text or "0")
    return out


def drawable(tree, feature_names: Sequence[str] | None):
    """``(estimator, names)``: ``tree`` as scikit-learn's ``plot_tree`` reads it, with a name
    for each feature its splits test (:func:`split_feature_names`). An axis-aligned tree is
    itself; an oblique one (classifier or regressor) becomes a plain scikit-learn tree of the
    same nodes on its projected features, which outnumber the raw feature names."""
    names = split_feature_names(tree, feature_names)
    if not is_oblique(tree):
        return tree, names
    plain = (
        DecisionTreeRegressor if isinstance(tree, DecisionTreeRegressor) else DecisionTreeClassifier
    )
    inner = plain().set_params(**tree.get_params())
    inner.__dict__.update({**tree.__dict__, "n_features_in_": len(names)})
    return inner, names
