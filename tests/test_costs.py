"""Action costs (gailjax.costs): the three formulas by hand, and cost-weighted draws."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gailjax import costs, policies, rows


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


def test_costs_of_the_rows_in_use_only():
    """c(s) of a buffer's first n rows (in whole chunks) equals action_costs there and is 0
    past them, per member under vmap."""
    expert = policies.expert_from_function(
        lambda o: jnp.array([1.0, 3.0, 6.0]) * o[0] + o[1] ** 2, obs_dim=2, n_actions=3
    )
    chunk = rows.ROW_CHUNK
    states = jnp.asarray(np.random.default_rng(0).normal(size=(3, 2 * chunk + 7, 2)), jnp.float32)
    n = jnp.array([0, chunk + 1, 2 * chunk + 7])
    got = np.asarray(jax.jit(jax.vmap(costs.action_costs_of_rows))(expert, states, n))
    full = np.asarray(jax.vmap(lambda s: costs.action_costs(expert, s))(states))
    assert not got[0].any()  # no rows in use: no chunk computed
    # (equal to float32 rounding: jitted and fused, against op by op)
    np.testing.assert_allclose(got[1, : 2 * chunk], full[1, : 2 * chunk], rtol=1e-6)  # 2 chunks
    assert not got[1, 2 * chunk :].any()
    np.testing.assert_allclose(got[2], full[2], rtol=1e-6)  # the last, partial chunk too
    assert full[1, 2 * chunk :].all()  # the zeros above are not the costs themselves
