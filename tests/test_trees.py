"""gailjax.trees: the compiled predictor is exactly scikit-learn's; the API checks its input."""

import jax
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
    (depth 8 on 4 or 6 features walks by gathers, the others by the path form)."""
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


def test_unfitted_tree_is_an_error():
    with pytest.raises(ValueError, match="tree: expected a fitted"):
        trees.compile_tree(DecisionTreeClassifier())
