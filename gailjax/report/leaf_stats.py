"""Which leaf each state reaches, and what the expert does in each leaf.

Leaves are numbered 1, 2, ... from left to right, the order in which :func:`gailjax.trees.rules`
prints them. A state's leaf is found on the compiled heap (:class:`~gailjax.trees.TreeArrays`)
with the same walk as :func:`gailjax.trees.predict_one`, ``node = 2 node + 1 + (x[f] > t)``, except
that a filler split (padding below a shallow scikit-learn leaf) always goes left, so every
scikit-learn leaf has exactly one heap leaf.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from gailjax import trees
from gailjax.errors import GailjaxError
from gailjax.trees import TreeArrays


@dataclasses.dataclass(frozen=True)
class Leaf:
    """One leaf of the tree: where it sits on the heap, its action and the path to it."""

    number: int  # 1, 2, ... left to right
    heap_leaf: int  # index into TreeArrays.leaf_action
    action: int
    conditions: tuple[str, ...]  # e.g. ("pole angle <= 0.01", "cart velocity > -0.3")


def heap_leaf_index(arrays: TreeArrays, states) -> np.ndarray:
    """The heap leaf (``0 .. 2**d - 1``) each of ``states [N, n_features]`` reaches; vectorised.

    ``arrays.leaf_action[heap_leaf_index(arrays, s)]`` equals ``trees.predict(arrays, s)``.
    """
    x = trees.check_states(states, name="states", allow_inf=True, n_features=arrays.n_features)
    x = trees.project_states(arrays, np.atleast_2d(x))  # oblique trees: the projected features
    feature = np.asarray(arrays.feature)
    threshold = np.asarray(arrays.threshold)
    is_split = np.asarray(arrays.is_split)
    rows = np.arange(x.shape[0])
    node = np.zeros(x.shape[0], np.int64)
    for _ in range(arrays.max_depth):
        go_right = is_split[node] & (x[rows, feature[node]] > threshold[node])
        node = 2 * node + 1 + go_right
    return node - (2**arrays.max_depth - 1)


def leaves(arrays: TreeArrays, feature_names: Sequence[str], *, precision: int = 4) -> list[Leaf]:
    """The tree's leaves, left to right, with the conditions on the way to each."""
    feature = np.asarray(arrays.feature)
    threshold = np.asarray(arrays.threshold)
    is_split = np.asarray(arrays.is_split)
    leaf_action = np.asarray(arrays.leaf_action)
    n_splits = len(feature)
    split_names = trees.split_feature_names(arrays, feature_names)  # weighted sums if oblique
    found: list[Leaf] = []

    def visit(heap: int, conditions: tuple[str, ...]):
        if heap >= n_splits or not is_split[heap]:
            while heap < n_splits:  # filler: the leftmost heap leaf stands for the whole leaf
                heap = 2 * heap + 1
            leaf = heap - n_splits
            found.append(Leaf(len(found) + 1, leaf, int(leaf_action[leaf]), conditions))
            return
        name = split_names[int(feature[heap])]
        t = f"{float(threshold[heap]):.{precision}g}"
        visit(2 * heap + 1, (*conditions, f"{name} <= {t}"))
        visit(2 * heap + 2, (*conditions, f"{name} > {t}"))

    visit(0, ())
    return found


def leaf_statistics(arrays: TreeArrays, leaf_list: Sequence[Leaf], states, expert_actions):
    """Per leaf: how many of ``states`` reach it and how often the expert's action there is the
    leaf's action. Returns one dict per leaf (``agreement`` is None for a leaf nobody reaches)."""
    expert_actions = np.asarray(expert_actions).reshape(-1)
    reached = heap_leaf_index(arrays, states)
    if reached.shape[0] != expert_actions.shape[0]:
        raise GailjaxError(
            f"expert_actions: {expert_actions.shape[0]} actions for {reached.shape[0]} states"
        )
    total = reached.shape[0]
    out = []
    for leaf in leaf_list:
        here = reached == leaf.heap_leaf
        n_states = int(here.sum())
        n_agree = int((expert_actions[here] == leaf.action).sum())
        out.append(
            {
                "leaf": leaf.number,
                "action": leaf.action,
                "n_states": n_states,
                "share": n_states / total if total else 0.0,
                "n_agree": n_agree,
                "agreement": n_agree / n_states if n_states else None,
            }
        )
    return out


def annotated_rules(
    arrays: TreeArrays, feature_names: Sequence[str], action_names: Sequence[str]
) -> str:
    """:func:`gailjax.trees.rules` with ``# leaf k`` after each leaf's line."""
    lines = trees.rules(arrays, feature_names, action_names).splitlines()
    number = 0
    out = []
    for line in lines:
        body = line.strip()
        if body.startswith("if ") or body.startswith("else:"):
            out.append(line)
        else:
            number += 1
            out.append(f"{line}  # leaf {number}")
    return "\n".join(out)
