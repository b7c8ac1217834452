"""What the expert does in each leaf of a tree.

Leaves are those of :func:`gailjax.trees.leaves` (numbered 1, 2, ... left to right, as
``trees.rules(..., numbered=True)`` prints them), and a state's leaf is
:func:`gailjax.trees.leaf_indices`: the one walk of the compiled heap.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from gailjax import spaces, trees
from gailjax.errors import GailjaxError
from gailjax.trees import Leaf, TreeArrays


def leaf_statistics(
    arrays: TreeArrays,
    leaf_list: Sequence[Leaf],
    states,
    expert_actions,
    tolerance=None,
    space=None,
):
    """Per leaf: how many of ``states`` reach it and how often the expert's action there is the
    leaf's action, as ``space`` (the environment's action space; default: integer actions)
    defines the same action (a box: within ``tolerance``, absolute per action dimension, in
    every dimension). Returns one dict per leaf (``agreement`` is None for a leaf nobody
    reaches)."""
    space = spaces.INDEX if space is None else space
    expert_actions = np.asarray(expert_actions).reshape(-1, *space.shape)
    reached = np.atleast_1d(trees.leaf_indices(arrays, states))
    if reached.shape[0] != expert_actions.shape[0]:
        raise GailjaxError(
            f"expert_actions: {expert_actions.shape[0]} actions for {reached.shape[0]} states"
        )
    total = reached.shape[0]
    out = []
    for leaf in leaf_list:
        here = reached == leaf.heap_leaf
        n_states = int(here.sum())
        leaf_action = np.asarray(leaf.action)
        n_agree = int(space.agrees(leaf_action, expert_actions[here], tolerance).sum())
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
