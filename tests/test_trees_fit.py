"""gailjax.trees.fit: fitting checks its data and is deterministic."""

import jax
import numpy as np
import pytest
from test_trees import _expert_data

from gailjax import trees


def test_missing_classes_single_leaf_and_labels():
    rng = np.random.default_rng(1)
    X = rng.normal(size=(500, 3)).astype(np.float32)
    y = np.where(X[:, 1] > 0, 2, 0)  # action 1 never seen
    tree = trees.fit(X, y, max_depth=2, ccp_alpha=0.0)
    np.testing.assert_array_equal(trees.predict(tree, X), tree.predict(X))
    assert set(trees.predict(tree, X)) == {0, 2}
    stump = trees.fit(X, np.full(500, 1), max_depth=3)
    arrays = trees.compile_tree(stump)
    assert arrays.n_leaves == 1
    assert np.all(trees.predict(arrays, X) == 1)
    assert trees.rules(arrays, None, ["a", "b", "c"]) == "b (action 1)"


def test_same_seed_same_tree():
    X, y = _expert_data("CartPole-v1", 3)
    a = trees.compile_tree(trees.fit(X, y, max_depth=3, random_state=7))
    b = trees.compile_tree(trees.fit(X, y, max_depth=3, random_state=7))
    for leaf_a, leaf_b in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(leaf_a, leaf_b)


@pytest.mark.parametrize("depth", [0, -1, 2.5, True, None])
def test_depth_must_be_a_positive_int(depth):
    with pytest.raises(ValueError, match="max_depth"):
        trees.fit(np.zeros((3, 2)), [0, 1, 0], max_depth=depth)


def test_empty_and_mismatched_data():
    with pytest.raises(ValueError, match="states: the data set is empty"):
        trees.fit(np.zeros((0, 4)), np.zeros(0, int), max_depth=2)
    with pytest.raises(ValueError, match="actions: expected shape"):
        trees.fit(np.zeros((5, 4)), [0, 1], max_depth=2)
    with pytest.raises(ValueError, match="sample_weight"):
        trees.fit(np.zeros((3, 4)), [0, 1, 0], max_depth=2, sample_weight=[1, -1, 1])
    with pytest.raises(ValueError, match="sample_weight: all weights are zero"):
        trees.fit(np.zeros((3, 4)), [0, 1, 0], max_depth=2, sample_weight=[0, 0, 0])
    with pytest.raises(ValueError, match="actions: expected integer"):
        trees.fit(np.zeros((2, 4)), [0.5, 1.0], max_depth=2)
    arrays = trees.compile_tree(trees.fit(np.eye(4), [0, 1, 0, 1], max_depth=2))
    with pytest.raises(
        ValueError, match="states: states have 3 features but the tree was fitted on 4"
    ):
        trees.predict(arrays, np.zeros((2, 3)))
