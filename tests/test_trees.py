"""gailjax.trees: the compiled predictor is exactly scikit-learn's; the API checks its input."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from sklearn.tree import DecisionTreeClassifier

from gailjax import envs, policies, rollout, trees


def _sklearn_predict(tree, states32):
    """scikit-learn's own traversal of float32 input, minus its finiteness check (so +-inf too)."""
    return tree.predict(np.ascontiguousarray(states32, dtype=np.float32), check_input=False)


def _expert_data(name, n_episodes=5):
    data = rollout.to_dataset(rollout.rollout(name, policies.controller(name), 3, n_episodes))
    return data.states, data.actions


def _trees_for(obs_dim, rng):
    """Trees with a variety of shapes: real controller data, random labels, several depths
    (depth 8 on 4 or 6 features walks by gathers, the others by selection)."""
    out = []
    for depth in (1, 2, 3, 5, 8):
        X = rng.normal(size=(3000, obs_dim)).astype(np.float32)
        y = rng.integers(0, 3, size=3000)
        out.append(trees.fit(X, y, max_depth=depth, ccp_alpha=0.0, random_state=depth))
        w = rng.uniform(0, 2, size=3000)
        y2 = (X[:, 0] * X[:, -1] > 0).astype(int)
        out.append(trees.fit(X, y2, max_depth=depth, ccp_alpha=0.0, sample_weight=w))
    return out


@pytest.mark.parametrize("name", envs.ENV_NAMES)
def test_compiled_equals_sklearn_on_100k_random_states(name):
    rng = np.random.default_rng(0)
    spec = envs.make(name)
    X, y = _expert_data(name)
    fitted = [trees.fit(X, y, max_depth=d, ccp_alpha=0.0) for d in (1, 2, 3, 4)]
    fitted += _trees_for(spec.obs_dim, rng)
    scale = np.abs(X).max(axis=0) + 1e-3
    for tree in fitted:
        arrays = trees.compile_tree(tree)
        states = (rng.uniform(-1.5, 1.5, size=(100_000, spec.obs_dim)) * scale).astype(np.float32)
        np.testing.assert_array_equal(trees.predict(arrays, states), tree.predict(states))


def _edge_states(tree, obs_dim, rng):
    """States whose coordinates sit exactly at, and one float32 step either side of, thresholds."""
    t = tree.tree_
    splits = np.flatnonzero(t.children_left != -1)
    rows = []
    for node in splits:
        t64 = t.threshold[node]
        t32 = np.float32(t64)
        for v in (
            t32,
            np.nextafter(t32, np.float32(np.inf)),
            np.nextafter(t32, np.float32(-np.inf)),
            trees.float32_floor(t64),
        ):
            base = rng.normal(size=(8, obs_dim)).astype(np.float32)
            base[:, t.feature[node]] = v
            rows.append(base)
    specials = np.array([np.inf, -np.inf, 3.4e38, -3.4e38, 0.0, -0.0, 1e-45, -1e-45], np.float32)
    for f in range(obs_dim):
        base = np.repeat(rng.normal(size=(1, obs_dim)).astype(np.float32), len(specials), axis=0)
        base[:, f] = specials
        rows.append(base)
    rows.append(np.full((1, obs_dim), np.inf, np.float32))
    rows.append(np.full((1, obs_dim), -np.inf, np.float32))
    return np.concatenate(rows)


@pytest.mark.parametrize("obs_dim", [2, 4, 6])
def test_compiled_equals_sklearn_at_thresholds_inf_and_huge(obs_dim):
    rng = np.random.default_rng(obs_dim)
    for tree in _trees_for(obs_dim, rng):
        arrays = trees.compile_tree(tree)
        states = _edge_states(tree, obs_dim, rng)
        np.testing.assert_array_equal(trees.predict(arrays, states), _sklearn_predict(tree, states))


def test_both_forms_of_the_walk_reach_the_same_leaf(monkeypatch):
    # the gather walk and the select walk (trees.SELECT_WALK_LIMIT) on the same trees and
    # edge states: the same leaf for every state
    rng = np.random.default_rng(11)
    for tree in _trees_for(4, rng)[:8]:
        arrays = trees.compile_tree(tree)
        states = _edge_states(tree, 4, rng)
        walk = jax.jit(jax.vmap(trees.leaf_index, in_axes=(None, 0)))
        by_select = np.asarray(walk(arrays, states))
        monkeypatch.setattr(trees, "SELECT_WALK_LIMIT", 0)
        walk = jax.jit(jax.vmap(trees.leaf_index, in_axes=(None, 0)))
        np.testing.assert_array_equal(np.asarray(walk(arrays, states)), by_select)
        monkeypatch.undo()


def test_huge_float64_inputs_cast_like_sklearn():
    """float64 input beyond float32 range becomes +-inf, as in scikit-learn's float32 cast."""
    rng = np.random.default_rng(5)
    tree = _trees_for(4, rng)[5]
    states = rng.normal(size=(50, 4)) * np.array([1e300, 1.0, 1e-300, 1e39])
    with np.errstate(over="ignore"):
        expected = _sklearn_predict(tree, states.astype(np.float32))
    np.testing.assert_array_equal(trees.predict(tree, states), expected)


def test_thresholds_between_float32_values():
    """A float64 midpoint between adjacent float32 values must be rounded down, never to nearest."""
    for a in np.float32(1000.0) + np.arange(4, dtype=np.float32) * np.spacing(np.float32(1000.0)):
        b = np.nextafter(a, np.float32(np.inf))
        X = np.array([[a], [b]], np.float32)
        tree = trees.fit(X, [0, 1], max_depth=1, ccp_alpha=0.0)
        t64 = tree.tree_.threshold[0]
        assert float(a) < t64 < float(b)  # really in between
        if np.float32(t64) == b:  # round-to-nearest would send b left: the case that matters
            break
    else:
        pytest.fail("no midpoint that rounds up found")
    np.testing.assert_array_equal(trees.predict(trees.compile_tree(tree), X), [0, 1])


def test_float32_floor_is_the_largest_float32_not_above():
    rng = np.random.default_rng(0)
    t64 = rng.normal(size=10_000) * 10.0 ** rng.integers(-30, 30, size=10_000)
    f = trees.float32_floor(t64)
    assert np.all(f.astype(np.float64) <= t64)
    assert np.all(np.nextafter(f, np.float32(np.inf)).astype(np.float64) > t64)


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


def test_refits_of_one_depth_share_shapes():
    rng = np.random.default_rng(2)
    shapes = set()
    for i in range(5):
        X = rng.normal(size=(200 + 50 * i, 4)).astype(np.float32)
        y = rng.integers(0, 2, size=len(X))
        arrays = trees.compile_tree(trees.fit(X, y, max_depth=3, ccp_alpha=0.01 * i))
        shapes.add(jax.tree.map(lambda a: (a.shape, a.dtype), arrays).__repr__())
    assert len(shapes) == 1
    assert arrays.max_depth == 3


def test_predict_one_under_jit_matches_batch():
    rng = np.random.default_rng(3)
    tree = _trees_for(4, rng)[4]
    arrays = trees.compile_tree(tree)
    X = rng.normal(size=(64, 4)).astype(np.float32)
    one = jax.jit(trees.predict_one)
    np.testing.assert_array_equal([int(one(arrays, jnp.asarray(x))) for x in X], tree.predict(X))
    assert trees.predict(arrays, X[0]) == tree.predict(X[:1])[0]  # a single state


def test_same_seed_same_tree():
    X, y = _expert_data("CartPole-v1", 3)
    a = trees.compile_tree(trees.fit(X, y, max_depth=3, random_state=7))
    b = trees.compile_tree(trees.fit(X, y, max_depth=3, random_state=7))
    for leaf_a, leaf_b in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(leaf_a, leaf_b)


def test_rules_use_feature_and_action_names():
    spec = envs.make("CartPole-v1")
    X, y = _expert_data("CartPole-v1", 3)
    tree = trees.fit(X, y, max_depth=2, ccp_alpha=0.0)
    text = trees.rules(tree, spec.feature_names, spec.action_names)
    t = tree.tree_
    assert text.startswith(f"if {spec.feature_names[t.feature[0]]} <= ")
    assert f"{np.float32(t.threshold[0]):.4g}"[:4] in text.splitlines()[0]
    assert "push left (action 0)" in text or "push right (action 1)" in text
    assert text.count("if ") == tree.tree_.node_count - tree.get_n_leaves()
    with pytest.raises(ValueError, match="feature_names"):
        trees.rules(tree, ["only", "two"], spec.action_names)


# --- bad input ------------------------------------------------------------------------------------


def test_nan_state_is_an_error():
    X, y = _expert_data("CartPole-v1", 1)
    arrays = trees.compile_tree(trees.fit(X, y, max_depth=2))
    bad = X[:10].copy()
    bad[4, 2] = np.nan
    with pytest.raises(ValueError, match=r"states: contains NaN \(1 state\(s\), first at row 4\)"):
        trees.predict(arrays, bad)
    with pytest.raises(ValueError, match="states: contains NaN"):
        trees.fit(bad, y[:10], max_depth=2)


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


def test_unfitted_tree_is_an_error():
    with pytest.raises(ValueError, match="tree: expected a fitted"):
        trees.compile_tree(DecisionTreeClassifier())


class TestTheWalkWithAndWithoutJit(chex.TestCase):
    """The one walk gives scikit-learn's answer traced or eager (chex variants)."""

    @chex.variants(with_jit=True, without_jit=True)
    def test_predict_one_and_leaf_index_are_sklearns(self):
        rng = np.random.default_rng(5)
        X = rng.normal(size=(300, 3)).astype(np.float32)
        y = (X[:, 0] + X[:, 1] ** 2 > 0.5).astype(int) + (X[:, 2] > 1)
        tree = trees.fit(X, y, max_depth=3, ccp_alpha=0.0)
        arrays = trees.compile_tree(tree, max_depth=4)  # padded: filler splits on the way
        predict_one = self.variant(trees.predict_one)
        leaf_index = self.variant(trees.leaf_index)
        states = X[:40]
        got = [int(predict_one(arrays, jnp.asarray(x))) for x in states]
        np.testing.assert_array_equal(got, tree.predict(states))
        heap = [int(leaf_index(arrays, jnp.asarray(x))) for x in states]
        by_leaf = {leaf.heap_leaf: leaf for leaf in trees.leaves(arrays)}
        assert set(heap) <= set(by_leaf)  # filler sends a state to its leaf's one heap leaf
        # scikit-learn's own leaf of each state, numbered left to right, is the same leaf
        sk_leaves = tree.apply(states)
        order = {node: i + 1 for i, node in enumerate(_sklearn_leaves_in_order(tree))}
        assert [by_leaf[h].number for h in heap] == [order[n] for n in sk_leaves]


def _sklearn_leaves_in_order(tree):
    t, out, stack = tree.tree_, [], [0]
    while stack:
        node = stack.pop()
        if t.children_left[node] == -1:
            out.append(node)
        else:
            stack += [t.children_right[node], t.children_left[node]]
    return out


@pytest.mark.parametrize("offset, n_features", [(0, 4), (4, 4), (16, 4), (20, 6), (8, 6)])
def test_predict_from_numpy_at_any_alignment_and_never_aliased(offset, n_features, monkeypatch):
    # a 64-byte aligned float32 array goes to the device without a copy (its memory is used
    # as is), a large unaligned one from its first aligned row, in pieces of 1024 << k rows
    # here, the rows before and after them padded; views and other dtypes are copied: the
    # same answers every way, and the returned actions never change when the caller's array
    # does
    monkeypatch.setattr(trees, "PIECE_ROWS", 1024)
    rng = np.random.default_rng(offset)
    states = rng.normal(size=(4000, n_features)).astype(np.float32)
    sk = DecisionTreeClassifier(max_depth=3, random_state=0).fit(states, states[:, 0] > 0.1)
    raw = np.empty(states.nbytes + 128, np.uint8)
    start = (-raw.ctypes.data) % 64 + offset
    placed = raw[start : start + states.nbytes].view(np.float32).reshape(states.shape)
    placed[...] = states
    assert (placed.ctypes.data % 64 == 0) == (offset == 0)
    got = trees.predict(sk, placed)
    np.testing.assert_array_equal(got, sk.predict(states))
    np.testing.assert_array_equal(trees.predict(sk, placed[::2]), sk.predict(states[::2]))
    np.testing.assert_array_equal(trees.predict(sk, placed[:999]), sk.predict(states[:999]))
    assert trees.predict(sk, placed[:0]).shape == (0,)  # an empty batch: an empty answer
    assert trees.leaf_indices(sk, placed[:0]).shape == (0,)
    np.testing.assert_array_equal(trees.leaf_indices(sk, placed), trees.leaf_indices(sk, states))
    np.testing.assert_array_equal(trees.predict(sk, states.astype(np.float64)), got)
    before = got.copy()
    placed[...] = -placed
    np.testing.assert_array_equal(got, before)
