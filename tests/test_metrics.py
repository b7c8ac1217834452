"""gailjax.metrics: returns and the one fidelity function, against hand computations."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gailjax import metrics, policies, rollout, spaces, trees
from gailjax.diagnostics import count_compilations
from gailjax.errors import GailjaxError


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
    stats = metrics.episode_returns("MountainCar-v0", expert, 3, 50)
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
    # the walk form of this shape class is measured once per machine at first use (its own
    # compilations, cached in walks.json): settle it before counting fidelity_batch's
    jax.eval_shape(metrics.fidelity_batch, policies_[0], states, labels)  # traces, no compile
    with count_compilations() as compiled:
        values = [float(f(p, states, labels)) for p in policies_]
    assert compiled[0] == 1
    assert len(set(values)) > 1


def _tree_and_labels():
    rng = np.random.default_rng(2)
    X = rng.normal(size=(200, 2)).astype(np.float32)
    tree = trees.fit(X, (X[:, 0] > 0).astype(int), max_depth=2)
    return tree, X, np.asarray(tree.predict(X), np.int64)


def test_fidelity_refuses_labels_it_would_wrap():
    tree, X, labels = _tree_and_labels()
    policy = trees.as_policy(tree)
    assert metrics.fidelity(policy, X, labels) == 1.0
    wrapped = (labels + 2**32, labels.astype(np.uint64) + np.uint64(2**63), labels - 2**32)
    for bad in wrapped:  # cast to int32 these are the true labels again, or half of them
        with pytest.raises(GailjaxError, match=r"expert_actions: .* got -?\d{10,}"):
            metrics.fidelity(policy, X, bad)
    # a tree acting in an action space says how many actions there are, as an expert does
    in_space = trees.as_policy(tree, space=spaces.Discrete(2))
    assert metrics.fidelity(in_space, X, labels) == 1.0
    with pytest.raises(GailjaxError, match=r"expert_actions: expected indices in \[0, 2\), got 2"):
        metrics.fidelity(in_space, X, np.where(labels == 1, 2, 0))
    # recorded trajectories reach the same checks
    traj = rollout.Trajectories(
        obs=X[None], actions=(labels + 2**32)[None], rewards=np.zeros((1, 200), np.float32),
        terminated=np.zeros((1, 200), bool), mask=np.ones((1, 200), bool),
        final_obs=X[-1:], returns=np.zeros(1, np.float32), lengths=np.array([200]),
    )  # fmt: skip
    with pytest.raises(GailjaxError, match="expert_actions"):
        metrics.fidelity_on_trajectories(policy, traj)


def test_action_agreement_refuses_bounds_and_labels_it_would_misread():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(100, 2)).astype(np.float32)
    y = np.clip(X[:, :1], -1, 1)
    policy = trees.as_policy(
        trees.fit(X, y, max_depth=2, kind="regressor"), space=spaces.Box([-1], [1])
    )
    good = metrics.action_agreement(policy, X, y, action_low=[-1], action_high=[1])
    assert 0.5 < good.fidelity <= 1.0
    for low, high in (([1.0], [-1.0]), ([np.nan], [1.0]), ([-np.inf], [1.0])):  # were fidelity 0
        with pytest.raises(GailjaxError, match="action_low, action_high"):
            metrics.action_agreement(policy, X, y, action_low=low, action_high=high)
    for bad in (y.astype(str), y > 0, y + 0j):  # read as numbers, as 0/1, or cast to real
        with pytest.raises(GailjaxError, match="expert_actions: expected"):
            metrics.action_agreement(policy, X, bad, action_low=[-1], action_high=[1])
