"""gailjax.trees.predict: the one walk (both forms), traced or eager, and batches from numpy."""

import importlib
import json

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from sklearn.tree import DecisionTreeClassifier
from test_trees import _edge_states, _expert_data, _sklearn_predict, _trees_for

from gailjax import trees

PREDICT = importlib.import_module("gailjax.trees.predict")  # trees.predict is the function


def test_every_form_of_the_walk_reaches_the_same_leaf(monkeypatch):
    # every form of the walk (gather, select, path; forced by GAILJAX_TREE_WALK) on the same
    # trees and edge states: the same leaf for every state
    walks = importlib.import_module("gailjax.trees.walks")
    assert set(walks.FORMS) == {"select", "gather", "path"}
    rng = np.random.default_rng(11)
    for tree in _trees_for(4, rng)[:8]:
        arrays = trees.compile_tree(tree)
        states = _edge_states(tree, 4, rng)
        by_form = []
        for form in walks.FORMS:
            monkeypatch.setenv("GAILJAX_TREE_WALK", form)
            walk = jax.jit(jax.vmap(trees.leaf_index, in_axes=(None, 0)))  # a new trace
            by_form.append(np.asarray(walk(arrays, states)))
        for other in by_form[1:]:
            np.testing.assert_array_equal(by_form[0], other)
        np.testing.assert_array_equal(by_form[0], trees.leaf_indices(tree, states))


@pytest.mark.parametrize("kind", ["classifier", "regressor"])
def test_every_form_gives_sklearns_actions(monkeypatch, kind):
    # the leaf's action too: read by a gather, or picked by selection on the leaf's bits (the
    # select and path forms); a classifier's index and a two-output regressor's values, edge states
    # included, each form on a new trace
    rng = np.random.default_rng(12)
    for depth in (1, 2, 3, 5):
        X = rng.normal(size=(3000, 4)).astype(np.float32)
        y = rng.integers(0, 3, 3000) if kind == "classifier" else np.sin(X[:, :2] * 2)
        tree = trees.fit(X, y, max_depth=depth, ccp_alpha=0.0, kind=kind)
        arrays = trees.compile_tree(tree)
        states = np.concatenate([_edge_states(tree, 4, rng), X[:500]])
        expected = _sklearn_predict(tree, states)
        if kind == "regressor":
            expected = expected.astype(np.float32).reshape(len(states), -1)
        for form in ("select", "gather", "path"):
            monkeypatch.setenv("GAILJAX_TREE_WALK", form)
            got = jax.jit(trees.predict_batch)(arrays, jnp.asarray(states))
            np.testing.assert_array_equal(np.asarray(got), expected, err_msg=f"{form} {depth}")


def test_the_device_path_at_odd_and_even_counts():
    # an odd count walks as an even one and the last state on its own (XLA vectorises an odd
    # count poorly): the same actions and leaves at every count
    rng = np.random.default_rng(4)
    X = rng.normal(size=(3000, 4)).astype(np.float32)
    tree = trees.fit(X, rng.integers(0, 3, 3000), max_depth=3, ccp_alpha=0.0)
    arrays = trees.compile_tree(tree)
    for n in (1, 2, 3, 1000, 1001):
        states = jnp.asarray(X[:n])
        np.testing.assert_array_equal(trees._predict_batch_jit(arrays, states), tree.predict(X[:n]))
        np.testing.assert_array_equal(
            PREDICT._leaf_index_batch_jit(arrays, states), trees.leaf_indices(tree, X[:n])
        )
    assert trees._predict_batch_jit(arrays, jnp.zeros((0, 4), jnp.float32)).shape == (0,)
    np.testing.assert_array_equal(trees.predict_batch(arrays, X[:3]), tree.predict(X[:3]))  # eager


def test_the_walk_follows_the_rule_unless_told_otherwise(monkeypatch):
    # the default: the path form up to PATH_DEPTH_LIMIT whatever the columns, the gathers deeper
    # and for a tree of no split; a forced form where the shape allows it, the gathers elsewhere
    walks = importlib.import_module("gailjax.trees.walks")
    monkeypatch.delenv("GAILJAX_TREE_WALK", raising=False)
    limit = walks.PATH_DEPTH_LIMIT
    assert [walks.form(d, 4) for d in (0, 1, 3, limit, limit + 1, 10)] == [
        "gather", "path", "path", "path", "gather", "gather"
    ]
    assert walks.form(3, 36) == "path" and walks.form(limit, 8) == "path"
    monkeypatch.setenv("GAILJAX_TREE_WALK", "rule")
    assert walks.form(limit + 1, 2) == "gather" and walks.form(2, 2) == "path"
    monkeypatch.setenv("GAILJAX_TREE_WALK", "select")
    assert walks.form(3, 4) == "select" and walks.form(3, 36) == "gather"  # 7 x 36 > 192
    monkeypatch.setenv("GAILJAX_TREE_WALK", "path")
    assert walks.form(limit, 8) == "path" and walks.form(limit + 1, 2) == "gather"
    monkeypatch.setenv("GAILJAX_TREE_WALK", "gather")
    assert walks.form(3, 4) == "gather"
    # the compiled walk takes the rule's form: a depth-3 tree's program has no gather (forced
    # gathers do)
    tree = trees.compile_tree(_trees_for(4, np.random.default_rng(2))[4])
    states = jnp.zeros((64, 4), jnp.float32)

    def program():
        return jax.jit(jax.vmap(trees.leaf_index, in_axes=(None, 0))).lower(tree, states).as_text()

    assert tree.max_depth == 3 and "gather" in program()
    monkeypatch.delenv("GAILJAX_TREE_WALK")
    assert "gather" not in program()


def test_the_walk_is_chosen_by_measurement_and_kept_beside_the_cache(monkeypatch, tmp_path):
    walks = importlib.import_module("gailjax.trees.walks")
    cache = importlib.import_module("gailjax.cache")
    monkeypatch.setenv("GAILJAX_TREE_WALK", "measure")
    monkeypatch.setitem(cache._state, "dir", tmp_path)
    monkeypatch.setattr(walks, "_chosen", {})
    calls = []
    real = walks.time_forms

    def timed(*args, **kwargs):
        calls.append(args)
        return real(*args, **kwargs)

    monkeypatch.setattr(walks, "time_forms", timed)
    # chosen while a jit traces (the probe runs in a thread of its own), once per shape class
    tree = trees.compile_tree(_trees_for(4, np.random.default_rng(2))[3])
    states = np.random.default_rng(0).normal(size=(100, 4)).astype(np.float32)
    leaves = jax.jit(jax.vmap(trees.leaf_index, in_axes=(None, 0)))(tree, states)
    np.testing.assert_array_equal(np.asarray(leaves), trees.leaf_indices(tree, states))
    key = (tree.max_depth, 4)
    assert calls == [key] and walks.choices()[key] in walks.allowed(*key)
    stored = json.loads((tmp_path / "walks.json").read_text())[walks.machine_key()]
    entry = stored[f"{key[0]}x{key[1]}"]
    assert entry["form"] == walks.choices()[key]
    timed_forms = walks.allowed(*key)
    assert set(timed_forms) == {"select", "gather", "path"}  # a small tree: every form timed
    assert entry["form"] == min(timed_forms, key=lambda f: entry[f"{f}_seconds"])
    # a new process (forgotten choices) reads the file instead of measuring again
    walks.forget()
    assert walks.form(*key) == entry["form"] and calls == [key]
    # a forced form wins; a large tree always gathers; a wrong value is refused
    monkeypatch.setenv("GAILJAX_TREE_WALK", "select")
    assert walks.form(*key) == "select" and walks.form(8, 6) == "gather"
    monkeypatch.setenv("GAILJAX_TREE_WALK", "fast")
    with pytest.raises(ValueError, match="GAILJAX_TREE_WALK='fast': expected select, gather, path, r"):
        walks.form(*key)


def test_predict_one_under_jit_matches_batch():
    rng = np.random.default_rng(3)
    tree = _trees_for(4, rng)[4]
    arrays = trees.compile_tree(tree)
    X = rng.normal(size=(64, 4)).astype(np.float32)
    one = jax.jit(trees.predict_one)
    np.testing.assert_array_equal([int(one(arrays, jnp.asarray(x))) for x in X], tree.predict(X))
    assert trees.predict(arrays, X[0]) == tree.predict(X[:1])[0]  # a single state


def test_nan_state_is_an_error():
    X, y = _expert_data("CartPole-v1", 1)
    arrays = trees.compile_tree(trees.fit(X, y, max_depth=2))
    bad = X[:10].copy()
    bad[4, 2] = np.nan
    with pytest.raises(ValueError, match=r"states: contains NaN \(1 state\(s\), first at row 4\)"):
        trees.predict(arrays, bad)
    with pytest.raises(ValueError, match="states: contains NaN"):
        trees.fit(bad, y[:10], max_depth=2)


@pytest.mark.parametrize("kind", ["classifier", "regressor", "leaves"])
def test_nan_is_found_anywhere_in_a_large_batch(kind):
    # the checked path finds NaN in its walk (a mark in the output, then the full check for the
    # message): in the copied head, the in-place body and the copied tail of a large batch
    rng = np.random.default_rng(3)
    X = rng.normal(size=(3000, 4)).astype(np.float32)
    y = X[:, 0] if kind == "regressor" else (X[:, 1] > 0).astype(int)
    tree = trees.fit(
        X, y, max_depth=3, ccp_alpha=0.0, kind="regressor" if kind == "regressor" else "classifier"
    )
    run = trees.leaf_indices if kind == "leaves" else trees.predict
    states = rng.normal(size=(3 * PREDICT.PIECE_ROWS + 77, 4)).astype(np.float32)
    states[-5:, 0] = np.inf  # allowed
    clean = run(tree, states)
    for rows in ([0], [100_000], [len(states) - 1], [7, 150_000, 150_001]):
        bad = states.copy()
        bad[rows, 3] = np.nan
        message = rf"states: contains NaN \({len(rows)} state\(s\), first at row {rows[0]}\)"
        with pytest.raises(ValueError, match=message):
            run(tree, bad)
    np.testing.assert_array_equal(run(tree, states), clean)  # the clean batch still predicts


def test_an_action_equal_to_the_nan_mark_is_an_action():
    # a class label equal to the mark the checked program gives NaN states: told apart by the
    # full check, which finds no NaN, so the output stands
    X = np.linspace(-1, 1, 200, dtype=np.float32)[:, None] * np.ones((1, 2), np.float32)
    y = np.where(X[:, 0] > 0, PREDICT.INT_MARK, 5)
    tree = trees.fit(X, y, max_depth=1, ccp_alpha=0.0)
    np.testing.assert_array_equal(trees.predict(tree, X), tree.predict(X))
    assert (trees.predict(tree, X) == PREDICT.INT_MARK).sum() == 100
    bad = X.copy()
    bad[150, 1] = np.nan
    with pytest.raises(ValueError, match=r"contains NaN \(1 state\(s\), first at row 150\)"):
        trees.predict(tree, bad)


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
    monkeypatch.setattr(PREDICT, "PIECE_ROWS", 1024)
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
