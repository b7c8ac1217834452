"""gailjax.trees for continuous actions: a DecisionTreeRegressor through the one compiler and
the one walk predicts exactly scikit-learn's values (as float32), edge cases included."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from sklearn.tree import DecisionTreeRegressor
from test_trees import _edge_states, _sklearn_predict

from gailjax import envs, policies, rollout, trees


def _regressors(obs_dim, rng, n_outputs=1):
    out = []
    for depth in (1, 2, 3, 5):
        X = rng.normal(size=(3000, obs_dim)).astype(np.float32)
        y = np.sin(X[:, :n_outputs] * 2) + 0.1 * rng.normal(size=(3000, n_outputs))
        out.append(trees.fit(X, y, max_depth=depth, ccp_alpha=0.0, kind="regressor"))
        w = rng.uniform(0, 2, size=3000)
        y2 = (X[:, 0] * X[:, -1])[:, None] * np.ones(n_outputs)
        out.append(
            trees.fit(X, y2, max_depth=depth, ccp_alpha=0.0, sample_weight=w, kind="regressor")
        )
    return out


@pytest.mark.parametrize("obs_dim, n_outputs", [(3, 1), (4, 2)])
def test_compiled_regressor_equals_sklearn_at_thresholds_inf_and_huge(obs_dim, n_outputs):
    rng = np.random.default_rng(obs_dim)
    for tree in _regressors(obs_dim, rng, n_outputs):
        assert isinstance(tree, DecisionTreeRegressor)
        arrays = trees.compile_tree(tree)
        assert arrays.is_regressor and arrays.leaf_action.dtype == jnp.float32
        assert arrays.leaf_action.shape == (2**tree.max_depth, n_outputs)
        states = _edge_states(tree, obs_dim, rng)
        expected = _sklearn_predict(tree, states).astype(np.float32)
        np.testing.assert_array_equal(trees.predict(arrays, states), expected)
        random = rng.uniform(-3, 3, size=(20_000, obs_dim)).astype(np.float32)
        np.testing.assert_array_equal(
            trees.predict(arrays, random), tree.predict(random).astype(np.float32)
        )


def test_regressor_thresholds_between_float32_values():
    """As for the classifier: a float64 midpoint between float32 neighbours rounds down."""
    for a in np.float32(1000.0) + np.arange(4, dtype=np.float32) * np.spacing(np.float32(1000.0)):
        b = np.nextafter(a, np.float32(np.inf))
        X = np.array([[a], [b]], np.float32)
        tree = trees.fit(X, [-1.5, 1.5], max_depth=1, ccp_alpha=0.0, kind="regressor")
        if np.float32(tree.tree_.threshold[0]) == b:
            break
    else:
        pytest.fail("no midpoint that rounds up found")
    np.testing.assert_array_equal(trees.predict(tree, X), [-1.5, 1.5])


def test_padded_regressor_walk_and_leaves_are_sklearns():
    rng = np.random.default_rng(5)
    X = rng.normal(size=(400, 3)).astype(np.float32)
    y = X[:, 0] + X[:, 1] ** 2
    tree = trees.fit(X, y, max_depth=3, ccp_alpha=0.05, kind="regressor")
    arrays = trees.compile_tree(tree, max_depth=5)  # filler splits on the way
    np.testing.assert_array_equal(trees.predict(arrays, X), tree.predict(X).astype(np.float32))
    found = trees.leaves(arrays)
    assert len(found) == tree.get_n_leaves() == arrays.n_leaves
    heap = trees.leaf_indices(arrays, X)
    by_leaf = {leaf.heap_leaf: leaf for leaf in found}
    assert set(heap) <= set(by_leaf)
    for h, x_pred in zip(heap, tree.predict(X), strict=True):
        assert by_leaf[h].action == (float(np.float32(x_pred)),)
    one = jax.jit(trees.predict_one)
    assert one(arrays, jnp.asarray(X[0])).shape == (1,)


def test_rules_print_action_values_with_names():
    X = np.linspace(-1, 1, 200, dtype=np.float32)[:, None] * np.ones((1, 3), np.float32)
    y = np.where(X[:, 2] > 0.25, -1.7312, 0.5)
    tree = trees.fit(X, y, max_depth=2, ccp_alpha=0.0, kind="regressor")
    spec = envs.make("Pendulum-v1")
    text = trees.rules(tree, spec.feature_names, spec.action_names, precision=3)
    assert "torque = -1.73" in text and "torque = 0.5" in text
    assert text.splitlines()[0].startswith("if ")
    numbered = trees.rules(tree, spec.feature_names, spec.action_names, numbered=True)
    assert "# leaf 2" in numbered
    # two outputs without names
    y2 = np.stack([y, -y], axis=1)
    two = trees.fit(X, y2, max_depth=1, ccp_alpha=0.0, kind="regressor")
    assert "a[0] = " in trees.rules(two) and "a[1] = " in trees.rules(two)


def test_tree_policy_clips_to_the_box_and_rolls_out():
    X = np.zeros((4, 3), np.float32) + np.arange(4, dtype=np.float32)[:, None]
    tree = trees.fit(X, [5.0, 5.0, -5.0, -5.0], max_depth=1, ccp_alpha=0.0, kind="regressor")
    spec = envs.make("Pendulum-v1")
    policy = trees.as_policy(tree, action_low=spec.action_low, action_high=spec.action_high)
    assert float(policy.act(jnp.zeros(3), jax.random.key(0))[0]) == 2.0
    assert float(policy.act(jnp.full(3, 3.0), jax.random.key(0))[0]) == -2.0
    traj = rollout.rollout(spec, policy, 0, 3)
    assert np.all(np.abs(np.asarray(traj.actions)) == 2.0)
    unclipped = trees.as_policy(tree)  # as the rollout would refuse it (test_envs_continuous)
    assert float(unclipped.act(jnp.zeros(3), jax.random.key(0))[0]) == 5.0
    with pytest.raises(ValueError, match="only a regression tree is clipped"):
        classifier = trees.fit(X, [0, 0, 1, 1], max_depth=1)
        trees.as_policy(classifier, action_low=(-1.0,), action_high=(1.0,))


def test_regressor_json_round_trip_predicts_the_same():
    rng = np.random.default_rng(7)
    for tree in _regressors(3, rng, 2)[:4]:
        back = trees.tree_from_json(trees.tree_to_json(tree))
        assert isinstance(back, DecisionTreeRegressor)
        X = rng.normal(size=(500, 3)).astype(np.float32)
        np.testing.assert_array_equal(back.predict(X), tree.predict(X))
        assert trees.rules(back) == trees.rules(tree)


def test_regressor_on_controller_data_same_seed_same_tree():
    data = rollout.to_dataset(
        rollout.rollout("Pendulum-v1", policies.controller("Pendulum-v1"), 0, 5)
    )
    a = trees.compile_tree(trees.fit(data.states, data.actions, max_depth=3, kind="regressor"))
    b = trees.compile_tree(trees.fit(data.states, data.actions, max_depth=3, kind="regressor"))
    for leaf_a, leaf_b in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(leaf_a, leaf_b)


def test_bad_continuous_actions():
    with pytest.raises(ValueError, match="actions: contains NaN or inf"):
        trees.fit(np.zeros((2, 3)), [0.5, np.nan], max_depth=2, kind="regressor")
    with pytest.raises(ValueError, match=r"actions: expected shape \(2,\) or \(2, action_dim\)"):
        trees.fit(np.zeros((2, 3)), np.zeros((3, 1)), max_depth=2, kind="regressor")
    with pytest.raises(ValueError, match="kind: expected one of"):
        trees.fit(np.zeros((2, 3)), [0, 1], max_depth=2, kind="forest")
