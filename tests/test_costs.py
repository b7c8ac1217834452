"""Action costs (gailjax.costs): the three formulas by hand, and cost-weighted draws."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gailjax import costs, policies


def test_sample_with_cost_draws_with_replacement_proportional_to_cost():
    weights = jnp.array([0.0, 1.0, 3.0, 0.0, 6.0])
    draws = np.asarray(costs.draw_with_replacement(jax.random.key(0), weights, 200_000))
    freq = np.bincount(draws, minlength=5) / draws.size
    np.testing.assert_allclose(freq, [0, 0.1, 0.3, 0, 0.6], atol=0.005)
    # invalid, negative and non-finite costs never weigh; all-zero falls back to uniform
    w = costs.sampling_weights(
        jnp.array([2.0, -1.0, jnp.nan, 1.0]), jnp.array([True, True, True, False])
    )
    np.testing.assert_array_equal(w, [2.0, 0.0, 0.0, 0.0])
    w = costs.sampling_weights(jnp.array([-2.0, -1.0, 3.0]), jnp.array([True, True, False]))
    np.testing.assert_array_equal(w, [1.0, 1.0, 0.0])


def test_cost_formulas_by_hand():
    expert = policies.expert_from_function(
        lambda o: jnp.array([1.0, 3.0, 6.0]) * o[0] + o[1], obs_dim=2, n_actions=3
    )
    s = jnp.array([2.0, 0.0])  # Q = [2, 6, 12]
    assert float(costs.action_cost(expert, s, "viper")) == pytest.approx(12 - 2)
    assert float(costs.action_cost(expert, s, "paper_code")) == pytest.approx((12 - 2) / 20)
    p = jax.nn.softmax(jnp.array([2.0, 6.0, 12.0]))
    assert float(costs.action_cost(expert, s, "paper_text")) == pytest.approx(
        float(p.max() - p.min())
    )
    # the original: v = Q / sum(Q), then max(v) - min(v); never negative
    for state in ([-1.0, 0.0], [-2.0, -5.0], [1.0, -3.5], [2.0, -10.0]):
        q = np.array([1.0, 3.0, 6.0]) * state[0] + state[1]
        v = q / q.sum()
        expected = v.max() - v.min()
        got = float(costs.action_cost(expert, jnp.array(state), "paper_code"))
        assert got == pytest.approx(expected, rel=1e-6), (state, q)
        assert got >= 0
    # all negative (MountainCar, Acrobot): (max - min) / |sum|
    assert float(costs.action_cost(expert, jnp.array([-1.0, 0.0]), "paper_code")) == pytest.approx(
        5 / 10
    )
