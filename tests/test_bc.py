"""Behavioural cloning reaches its expert, deterministically."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gailjax import algorithms, metrics, policies, protocol, trees


def pole_velocity(obs):
    return (obs[3] > 0).astype(jnp.int32)


def test_bc_of_an_axis_aligned_controller_reaches_its_return():
    expert = policies.from_function(pole_velocity, name="pole velocity")
    extraction = algorithms.behavioural_cloning("CartPole-v1", expert, depth=2, n_expert_episodes=3)
    tree_stats = metrics.episode_returns("CartPole-v1", extraction.policy, 11, 200)
    expert_stats = metrics.episode_returns("CartPole-v1", expert, 11, 200)
    se = np.sqrt((tree_stats.std**2 + expert_stats.std**2) / 200)
    assert abs(tree_stats.mean - expert_stats.mean) <= 4 * se
    assert extraction.arrays.n_leaves == 2  # it found the one split


def test_bc_of_the_cartpole_controller_reaches_500():
    expert = policies.controller("CartPole-v1")
    extraction = algorithms.behavioural_cloning(
        "CartPole-v1", expert, depth=3, n_expert_episodes=20, ccp_alpha=0.0
    )
    m = protocol.evaluate_tree("CartPole-v1", expert, extraction, seed=2, n_episodes=100).record
    assert m.reward.mean >= 490
    assert m.fidelity_expert_states > 0.9
    assert extraction.n_expert_pairs == 20 * 500
    assert extraction.algorithm == "bc" and len(extraction.candidates) == 1


def test_bc_same_seed_same_tree():
    expert = policies.controller("MountainCar-v0")
    a = algorithms.behavioural_cloning("MountainCar-v0", expert, depth=3, seed=4)
    b = algorithms.behavioural_cloning("MountainCar-v0", expert, depth=3, seed=4)
    c = algorithms.behavioural_cloning("MountainCar-v0", expert, depth=3, seed=5)
    for x, y in zip(jax.tree.leaves(a.arrays), jax.tree.leaves(b.arrays), strict=True):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(a.tree.tree_.threshold, b.tree.tree_.threshold)
    assert not np.array_equal(a.tree.tree_.threshold, c.tree.tree_.threshold)


def test_bc_next_state_pairing_changes_the_data():
    expert = policies.controller("CartPole-v1")
    a = algorithms.behavioural_cloning("CartPole-v1", expert, depth=3, ccp_alpha=0.0)
    b = algorithms.behavioural_cloning(
        "CartPole-v1", expert, depth=3, ccp_alpha=0.0, pairing="next_state"
    )
    assert b.config["pairing"] == "next_state"
    assert not np.array_equal(a.tree.tree_.threshold, b.tree.tree_.threshold)


def test_bc_bad_inputs():
    expert = policies.controller("CartPole-v1")
    with pytest.raises(ValueError, match="depth: a tree needs depth >= 1"):
        algorithms.behavioural_cloning("CartPole-v1", expert, depth=0)
    with pytest.raises(ValueError, match="env: unknown environment"):
        algorithms.behavioural_cloning("Pong-v5", expert)
    with pytest.raises(ValueError, match="n_expert_episodes"):
        algorithms.behavioural_cloning("CartPole-v1", expert, n_expert_episodes=0)
    with pytest.raises(ValueError, match="pairing"):
        algorithms.behavioural_cloning("CartPole-v1", expert, pairing="shifted")


def test_extraction_tree_is_plain_sklearn():
    expert = policies.controller("Acrobot-v1")
    ex = algorithms.behavioural_cloning("Acrobot-v1", expert, depth=2)
    states = np.random.default_rng(0).normal(size=(1000, 6)).astype(np.float32)
    np.testing.assert_array_equal(ex.tree.predict(states), trees.predict(ex.arrays, states))
