"""gailjax.metrics: returns and the one fidelity function, against hand computations."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gailjax import metrics, policies, rollout, trees
from gailjax.diagnostics import count_compilations


def positive_first(obs):
    return (obs[0] > 0).astype(jnp.int32)


POLICY = policies.from_function(positive_first, name="positive first")


def test_fidelity_by_hand():
    states = np.array([[1.0, 0], [-1.0, 0], [2.0, 0], [-3.0, 0]], np.float32)  # policy: 1,0,1,0
    assert metrics.fidelity(POLICY, states, [1, 0, 1, 0]) == 1.0
    assert metrics.fidelity(POLICY, states, [1, 1, 1, 0]) == 0.75
    assert metrics.fidelity(POLICY, states, [0, 1, 0, 1]) == 0.0
    # padded [E, T] layout: masked entries do not count
    padded = np.stack([states, states])
    labels = np.array([[1, 1, 1, 0], [0, 0, 0, 0]])
    mask = np.array([[True, True, False, False], [True, False, False, False]])
    assert metrics.fidelity(POLICY, padded, labels, mask) == pytest.approx(1 / 3)


def test_fidelity_vectorised_on_a_million_states_matches_numpy():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(2000, 4)).astype(np.float32)
    tree = trees.fit(X, (X[:, 1] + X[:, 3] > 0).astype(int), max_depth=3)
    states = rng.normal(size=(1_000_000, 4)).astype(np.float32)
    labels = (states[:, 1] + states[:, 3] > 0).astype(np.int32)
    expected = np.mean(tree.predict(states) == labels)
    assert metrics.fidelity(trees.as_policy(tree), states, labels) == pytest.approx(
        expected, abs=1e-6
    )


def test_fidelity_on_trajectories_expert_and_own_states():
    expert = policies.controller("CartPole-v1")
    test_set = rollout.rollout("CartPole-v1", expert, 0, 5)
    assert metrics.fidelity_on_trajectories(expert, test_set) == 1.0
    # a constant policy agrees exactly where the expert pushed right
    right = policies.from_function(lambda obs: jnp.int32(1), name="right")
    share_right = np.asarray(test_set.actions)[np.asarray(test_set.mask)].mean()
    assert metrics.fidelity_on_trajectories(right, test_set) == pytest.approx(share_right, abs=1e-6)
    own = rollout.rollout("CartPole-v1", right, 0, 5)  # always right: the expert disagrees often
    own_fid = metrics.fidelity_on_trajectories(right, own, labeller=expert)
    labels = np.asarray(
        [int(expert.act(jnp.asarray(s), None)) for s in np.asarray(own.obs)[np.asarray(own.mask)]]
    )
    assert own_fid == pytest.approx(labels.mean(), abs=1e-6)


def test_evaluate_summarises_the_rollout():
    expert = policies.controller("MountainCar-v0")
    stats = metrics.evaluate("MountainCar-v0", expert, 3, 50)
    returns = np.asarray(rollout.rollout("MountainCar-v0", expert, 3, 50).returns)
    assert stats.n_episodes == 50
    assert stats.mean == pytest.approx(returns.mean()) and stats.std == pytest.approx(returns.std())
    assert stats.min == returns.min() and stats.max == returns.max()
    assert -200 <= stats.min <= stats.mean <= stats.max < -80
    assert set(stats.to_dict()) == {"mean", "std", "min", "max", "n_episodes"}


def test_fidelity_bad_inputs():
    states = np.zeros((4, 2), np.float32)
    with pytest.raises(ValueError, match="expert_actions: expected shape \\(4,\\)"):
        metrics.fidelity(POLICY, states, [0, 1])
    with pytest.raises(ValueError, match="states: contains NaN"):
        metrics.fidelity(POLICY, np.array([[np.nan, 0.0]]), [0])
    with pytest.raises(ValueError, match="states: empty"):
        metrics.fidelity(POLICY, np.zeros((0, 2)), np.zeros(0, int))
    with pytest.raises(ValueError, match="mask: no valid state"):
        metrics.fidelity(POLICY, states, [0, 0, 0, 0], mask=[False] * 4)
    with pytest.raises(ValueError, match="states: expected shape"):
        metrics.fidelity(POLICY, np.zeros(3), [0, 0, 0])


def test_fidelity_batch_is_jittable_and_compiles_once_per_shape():
    rng = np.random.default_rng(1)
    X = rng.normal(size=(300, 4)).astype(np.float32)
    states = jnp.asarray(rng.normal(size=(1000, 4)), jnp.float32)
    labels = jnp.zeros(1000, jnp.int32)
    policies_ = [
        trees.as_policy(trees.fit(X, (X[:, i] > 0).astype(int), max_depth=2)) for i in range(4)
    ]
    f = jax.jit(metrics.fidelity_batch)
    with count_compilations() as compiled:
        values = [float(f(p, states, labels)) for p in policies_]
    assert compiled[0] == 1
    assert len(set(values)) > 1
