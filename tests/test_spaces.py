"""The action spaces own what differs between discrete and continuous actions; one Expert and
one set of constructors for both (the old continuous names are deprecated aliases)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import gailjax as gj
from gailjax import policies, spaces
from gailjax.errors import GailjaxError


def test_envs_carry_their_space_and_the_space_their_names():
    cart, pendulum = gj.make("CartPole-v1"), gj.make("Pendulum-v1")
    assert cart.action_space == gj.Discrete(2, ("push left", "push right"))
    assert pendulum.action_space == gj.Box((-2.0,), (2.0,), ("torque",))
    assert (cart.n_actions, cart.action_dim, cart.action_low) == (2, 1, None)
    assert (pendulum.n_actions, pendulum.action_dim, pendulum.action_high) == (1, 1, (2.0,))
    assert cart.action_space.describe() == "0=push left, 1=push right"
    assert pendulum.action_space.describe() == "continuous, torque in [-2, 2]"


def test_bad_spaces_are_named_errors():
    with pytest.raises(GailjaxError, match="n_actions: expected an integer >= 1, got 0"):
        gj.Discrete(0)
    with pytest.raises(GailjaxError, match="expected finite bounds with low < high"):
        gj.Box((1.0,), (-1.0,))
    with pytest.raises(GailjaxError, match="two vectors of one shape"):
        gj.Box((0.0, 0.0), (1.0,))
    with pytest.raises(GailjaxError, match="2 names given but Pendulum-v1 has 1 action dimensions"):
        gj.make("Pendulum-v1", action_names=("a", "b"))


def test_each_space_defines_agreement_clipping_and_missing_actions():
    d = gj.Discrete(3)
    assert np.asarray(d.agrees(np.array([0, 2, 1]), np.array([0, 1, 1]))).tolist() == [
        True,
        False,
        True,
    ]
    assert np.asarray(d.missing(np.array([2, spaces.NONFINITE_ACTION]))).tolist() == [False, True]
    assert int(d.clip(jnp.int32(7))) == 7  # an index is taken as it is
    b = gj.Box((-1.0, 0.0), (1.0, 10.0))
    tol = np.asarray(b.absolute_tolerance(0.1))
    np.testing.assert_allclose(tol, [0.2, 1.0])
    got = b.agrees(np.array([[0.0, 5.0], [0.0, 5.0]]), np.array([[0.15, 5.9], [0.0, 6.1]]), tol)
    assert got.tolist() == [True, False]  # every dimension within its own tolerance
    np.testing.assert_array_equal(b.clip(jnp.array([3.0, -3.0])), [1.0, 0.0])
    assert np.asarray(b.missing(np.array([[0.0, np.nan], [0.0, 1.0]]))).tolist() == [True, False]
    assert b.outside(np.array([[0.0, 11.0], [0.5, 0.5]])).tolist() == [True, False]
    assert d.outside(np.array([3, 0, -1])).tolist() == [True, False, True]


def test_one_constructor_per_source_builds_either_space():
    discrete = gj.expert_from_function(lambda o: o[:2], obs_dim=4, n_actions=2)
    box = gj.expert_from_function(lambda o: o[:1] * 10, obs_dim=4, action_low=[-1], action_high=[1])
    same_box = gj.expert_from_function(
        lambda o: o[:1] * 10, obs_dim=4, action_space=gj.Box((-1.0,), (1.0,))
    )
    assert isinstance(discrete, gj.Expert) and isinstance(box, gj.Expert)
    assert discrete.has_values and not box.has_values and not box.has_critic
    assert (discrete.kind, box.kind) == ("q_values", "continuous")
    obs = jnp.array([0.5, -0.2, 0.1, 0.0])
    key = None
    assert int(discrete.act(obs, key)) == 0
    assert float(box.act(obs, key)[0]) == 1.0  # clipped to the box
    assert box.action_space == same_box.action_space
    with pytest.raises(GailjaxError, match="give exactly one"):
        gj.expert_from_function(lambda o: o[:2], obs_dim=4, n_actions=2, action_low=[0])
    with pytest.raises(GailjaxError, match="has no action values"):
        box.values(obs)


def test_the_continuous_names_are_deprecated_aliases_of_the_one_constructors():
    with pytest.warns(DeprecationWarning, match="use gailjax.expert_from_function"):
        old = policies.continuous_expert_from_function(
            lambda o: o[:1], obs_dim=3, action_low=(-2.0,), action_high=(2.0,)
        )
    with pytest.warns(DeprecationWarning, match="use gailjax.expert_from_numpy"):
        old_numpy = policies.continuous_expert_from_numpy(
            lambda b: b[:, :1], obs_dim=3, action_low=(-2.0,), action_high=(2.0,)
        )
    assert policies.ContinuousExpert is gj.Expert
    for expert in (old, old_numpy):
        assert isinstance(expert, gj.Expert) and expert.action_space == gj.Box((-2.0,), (2.0,))


def test_an_expert_of_the_wrong_space_is_refused_by_name():
    box = gj.expert_from_function(lambda o: o[:1], obs_dim=4, action_low=[-1], action_high=[1])
    with pytest.raises(GailjaxError, match="has continuous actions, but CartPole-v1 has discrete"):
        policies.check_expert_for_env(box, gj.make("CartPole-v1"))
    three = gj.expert_from_function(lambda o: o[:3], obs_dim=4, n_actions=3)
    with pytest.raises(GailjaxError, match="has 3 actions, but CartPole-v1 has 2"):
        policies.check_expert_for_env(three, gj.make("CartPole-v1"))
